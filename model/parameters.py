"""Vehicle parameters of the 7-DOF ride model: profiles, overrides, faults.

A :class:`VehicleParameters` holds one vehicle's physical constants. Axle-level
values of the spec (``k_f``, ``k_r``, ``c_tf`` ...) expand into per-corner
tuples, indexed by :data:`CORNERS` (1 = front left, 2 = front right, 3 = rear
left, 4 = rear right), because every fault is a change at one corner.

Tyre stiffness follows inflation pressure as (spec section 7)::

    k_t(p) = k_t0 (alpha + (1 - alpha) p / p0)

with ``alpha`` the share of stiffness the carcass keeps at zero gauge pressure.

Profiles: the study's table (:data:`ZAFIRA_2001`, the default) and the profiles
designed in :mod:`model.profiles` from public dimensions and rules of thumb,
all in :data:`PROFILES` with a line each in :data:`PROFILE_DESCRIPTIONS`.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

from .profiles import DESIGNED_PROFILES, DesignTargets, design

#: Corner names in the order of the model's coordinates z_u1..z_u4.
CORNERS: tuple[str, str, str, str] = ("front_left", "front_right", "rear_left", "rear_right")
_CORNER_INDEX = {corner: i for i, corner in enumerate(CORNERS)}
FRONT = (0, 1)
REAR = (2, 3)
#: Standard gravity, m/s^2.
G_MS2 = 9.80665

Quad = tuple[float, float, float, float]


class ParameterError(ValueError):
    """A parameter set or override is unphysical or unknown; names the field."""

    def __init__(self, field_name: str, message: str):
        super().__init__(f"{field_name}: {message}")
        self.field = field_name


@dataclass(frozen=True)
class VehicleParameters:
    """Physical constants of the full-vehicle model (SI units).

    Per-corner quantities are 4-tuples in :data:`CORNERS` order.
    """

    m_s: float  #: sprung mass, kg
    I_p: float  #: pitch inertia about the CG, kg m^2
    I_r: float  #: roll inertia about the CG, kg m^2
    l1: float  #: CG to front axle, m
    l2: float  #: CG to rear axle, m
    w_f: float  #: front track width, m
    w_r: float  #: rear track width, m
    m_u: Quad  #: unsprung masses, kg
    k: Quad  #: suspension spring stiffness, N/m
    c: Quad  #: suspension damping, N s/m
    k_t: Quad  #: tyre vertical stiffness, N/m
    c_t: Quad  #: tyre vertical damping, N s/m
    tyre_pressure_bar: float = 2.3  #: nominal gauge inflation pressure p0, bar
    tyre_carcass_share: float = 0.3  #: alpha: share of k_t kept at zero gauge pressure
    dtps_gain_kpa_per_mm: float = 0.3  #: g_p at nominal pressure, kPa per mm of tyre deflection
    name: str = field(default="custom", compare=False)

    def __post_init__(self) -> None:
        for f in ("m_s", "I_p", "I_r", "l1", "l2", "w_f", "w_r", "tyre_pressure_bar"):
            _require_positive(f, getattr(self, f))
        for f in ("m_u", "k", "k_t"):
            for corner, value in zip(CORNERS, getattr(self, f)):
                _require_positive(f"{f}[{corner}]", value)
        for f in ("c", "c_t"):
            for corner, value in zip(CORNERS, getattr(self, f)):
                _require_non_negative(f"{f}[{corner}]", value)
        if not 0.0 <= self.tyre_carcass_share < 1.0:
            raise ParameterError("tyre_carcass_share", "must lie in [0, 1)")
        _require_non_negative("dtps_gain_kpa_per_mm", self.dtps_gain_kpa_per_mm)

    # --- geometry -----------------------------------------------------------------
    @property
    def wheelbase_m(self) -> float:
        """l1 + l2, m."""
        return self.l1 + self.l2

    @property
    def corner_x_m(self) -> np.ndarray:
        """Longitudinal position of each corner from the CG, forward positive, m."""
        return np.array([self.l1, self.l1, -self.l2, -self.l2])

    @property
    def corner_y_m(self) -> np.ndarray:
        """Lateral position of each corner from the CG, left positive, m."""
        return np.array([self.w_f / 2, -self.w_f / 2, self.w_r / 2, -self.w_r / 2])

    def corner_array(self, name: str) -> np.ndarray:
        """A per-corner quantity (``"k"``, ``"c"``, ``"k_t"``, ``"c_t"``, ``"m_u"``) as an array."""
        return np.asarray(getattr(self, name), dtype=float)

    # --- statics ------------------------------------------------------------------
    @property
    def static_corner_load_n(self) -> np.ndarray:
        """Static tyre load per corner, N: sprung weight split by the lever rule plus wheel weight.

        F_front = m_s g l2 / (2 (l1 + l2)) + m_uf g,  F_rear = m_s g l1 / (2 (l1 + l2)) + m_ur g.
        """
        axle_share = np.array([self.l2, self.l2, self.l1, self.l1]) / (2 * self.wheelbase_m)
        return G_MS2 * (self.m_s * axle_share + self.corner_array("m_u"))

    @property
    def static_tyre_deflection_m(self) -> np.ndarray:
        """Static tyre compression per corner, m: load / k_t."""
        return self.static_corner_load_n / self.corner_array("k_t")

    # --- sensors ------------------------------------------------------------------
    def dtps_gain_kpa_per_m(self, pressure_bar: float | None = None) -> float:
        """g_p in kPa per metre of tyre deflection, scaled with absolute pressure.

        g_p(p) = g_p0 (p + p_atm) / (p0 + p_atm),  p_atm = 1.01325 bar.
        """
        p = self.tyre_pressure_bar if pressure_bar is None else pressure_bar
        p_atm = 1.01325
        return 1e3 * self.dtps_gain_kpa_per_mm * (p + p_atm) / (self.tyre_pressure_bar + p_atm)

    def replace(self, **changes) -> VehicleParameters:
        """A copy with some fields changed (validated again). What :func:`dataclasses.replace`
        does, without its keyword ``__init__``: the fit scales a corner (a copy) some 70 times a
        window, and this takes 8 us where that takes 11 (6 of them the validation)."""
        unknown = changes.keys() - _FIELD_NAMES
        if unknown:
            raise TypeError(f"VehicleParameters has no field {', '.join(sorted(unknown))}")
        new = object.__new__(VehicleParameters)
        new.__dict__.update(self.__dict__)
        new.__dict__.update(changes)
        new.__post_init__()
        return new


_FIELD_NAMES = frozenset(f.name for f in dataclasses.fields(VehicleParameters))


def _require_positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ParameterError(name, f"must be a finite positive number, got {value!r}")


def _require_non_negative(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value >= 0):
        raise ParameterError(name, f"must be a finite number >= 0, got {value!r}")


# --- profiles and overrides ---------------------------------------------------------

#: The study's test vehicle (spec section 3).
ZAFIRA_2001 = VehicleParameters(
    m_s=1290.0,
    I_p=6430.0,
    I_r=5340.0,
    l1=2.13,
    l2=2.0,
    w_f=1.74,
    w_r=1.70,
    m_u=(90.0, 90.0, 85.0, 85.0),
    k=(36297.0, 36297.0, 19620.0, 19620.0),
    c=(3924.0, 3924.0, 2943.0, 2943.0),
    k_t=(182470.0, 182470.0, 182470.0, 182470.0),
    c_t=(0.0, 0.0, 0.0, 0.0),
    tyre_pressure_bar=2.3,
    name="vauxhall-zafira-2001",
)



def designed_parameters(targets: DesignTargets, name: str = "custom") -> VehicleParameters:
    """The parameters of a car designed to ``targets`` (:func:`model.profiles.design`)."""
    v = design(targets)

    def axles(stem: str) -> Quad:
        return (v[f"{stem}f"],) * 2 + (v[f"{stem}r"],) * 2

    return VehicleParameters(
        m_s=v["m_s"], I_p=v["I_p"], I_r=v["I_r"], l1=v["l1"], l2=v["l2"], w_f=v["w_f"],
        w_r=v["w_r"], m_u=axles("m_u"), k=axles("k_"), c=axles("c_"), k_t=axles("k_t"),
        c_t=axles("c_t"), tyre_pressure_bar=v["tyre_pressure_bar"], name=name)


PROFILES: Mapping[str, VehicleParameters] = {
    ZAFIRA_2001.name: ZAFIRA_2001,
    **{spec.name: designed_parameters(spec.nominal, spec.name) for spec in DESIGNED_PROFILES}}
PROFILE_DESCRIPTIONS: Mapping[str, str] = {
    ZAFIRA_2001.name: "the study's parameter table for its 2001 Vauxhall Zafira, as published "
                      "(wheelbase 4.13 m, pitch/roll radii of gyration 2.2/2.0 m: not a plausible "
                      "Zafira; the study reproduction's default)",
    **{spec.name: spec.description for spec in DESIGNED_PROFILES}}
DEFAULT_PROFILE = ZAFIRA_2001.name

_SCALARS = ("m_s", "I_p", "I_r", "l1", "l2", "w_f", "w_r", "tyre_pressure_bar",
            "tyre_carcass_share", "dtps_gain_kpa_per_mm")
#: Per-corner override names of the spec -> (field, corner indices).
_PER_CORNER: dict[str, tuple[str, tuple[int, ...]]] = {}
for _field, _axle_stem, _corner_stem in (("m_u", "m_u", "m_u"), ("k", "k_", "k_"),
                                         ("c", "c_", "c_"), ("k_t", "k_t", "k_t"),
                                         ("c_t", "c_t", "c_t")):
    _PER_CORNER[f"{_axle_stem}f"] = (_field, FRONT)
    _PER_CORNER[f"{_axle_stem}r"] = (_field, REAR)
    for _i in range(4):
        _PER_CORNER[f"{_corner_stem}{_i + 1}"] = (_field, (_i,))
#: Every parameter name :func:`load_profile` accepts as an override.
OVERRIDE_NAMES: tuple[str, ...] = _SCALARS + tuple(_PER_CORNER)


def corner_override_name(symbol: str, corner: str) -> str:
    """The override name of one corner's per-corner parameter: ``("k_t", "front_left")`` ->
    ``"k_t1"``, ``("c", "rear_right")`` -> ``"c_4"``."""
    return next(name for name, (fld, idx) in _PER_CORNER.items()
                if fld == symbol and idx == (_CORNER_INDEX[corner],))


def override_target(name: str) -> tuple[str, tuple[str, ...]]:
    """(field, corners) an override name sets: ``"k_tf"`` -> ``("k_t", ("front_left",
    "front_right"))``; a scalar (``"m_s"``) sets itself at no corner, ``("m_s", ())``."""
    if name in _SCALARS:
        return name, ()
    fld, idx = _PER_CORNER[name]
    return fld, tuple(CORNERS[i] for i in idx)


def load_profile(name: str = DEFAULT_PROFILE,
                 overrides: Mapping[str, float] | None = None) -> VehicleParameters:
    """A built-in profile with optional overrides by spec name.

    Overrides use the spec's names: scalars (``m_s``, ``I_p``, ``l1`` ...),
    axle values (``k_f``, ``k_r``, ``c_f``, ``c_r``, ``k_tf``, ``k_tr``,
    ``c_tf``, ``c_tr``, ``m_uf``, ``m_ur``) or single corners (``k_1``..``k_4``,
    ``c_1``.., ``k_t1``.., ``c_t1``.., ``m_u1``..). Raises :class:`ParameterError`
    naming the offending field.
    """
    if name not in PROFILES:
        raise ParameterError("profile", f"unknown profile {name!r}; known: {', '.join(PROFILES)}")
    params = PROFILES[name]
    if not overrides:
        return params
    scalars: dict[str, float] = {}
    corners = {fld: list(getattr(params, fld)) for fld in ("m_u", "k", "c", "k_t", "c_t")}
    for key, value in overrides.items():
        if key not in OVERRIDE_NAMES:
            raise ParameterError(key, f"unknown parameter; known: {', '.join(OVERRIDE_NAMES)}")
        if isinstance(value, bool) or not isinstance(value, (int, float)):
            raise ParameterError(key, f"must be a number, got {value!r}")
        if key in _SCALARS:
            scalars[key] = float(value)
        else:
            fld, idx = _PER_CORNER[key]
            for i in idx:
                corners[fld][i] = float(value)
    return params.replace(**scalars, **{fld: tuple(v) for fld, v in corners.items()})


# --- tyre pressure and faults -------------------------------------------------------

def tyre_stiffness_ratio(pressure_drop_pct: float | np.ndarray, carcass_share: float = 0.3):
    """k_t / k_t0 for a gauge-pressure drop in percent: alpha + (1 - alpha)(1 - drop/100)."""
    return carcass_share + (1.0 - carcass_share) * (1.0 - np.asarray(pressure_drop_pct) / 100.0)


def pressure_drop_pct(stiffness_ratio: float | np.ndarray, carcass_share: float = 0.3):
    """Inverse of :func:`tyre_stiffness_ratio`: 100 (1 - (k_t/k_t0 - alpha) / (1 - alpha))."""
    return 100.0 * (1.0 - (np.asarray(stiffness_ratio) - carcass_share) / (1.0 - carcass_share))


@dataclass(frozen=True)
class Faults:
    """Changes to a healthy vehicle, per corner (keys of :data:`CORNERS`) and payload.

    ``tyre_pressure_drop_pct`` maps through the stiffness-pressure relation;
    ``tyre_stiffness_scale``, ``damper_scale`` and ``spring_scale`` multiply
    ``k_t``, ``c`` and ``k`` directly. Payload of mass ``payload_kg`` sits on
    the centre line at ``payload_x_m`` forward of the unladen CG.
    """

    tyre_pressure_drop_pct: Mapping[str, float] = field(default_factory=dict)
    tyre_stiffness_scale: Mapping[str, float] = field(default_factory=dict)
    damper_scale: Mapping[str, float] = field(default_factory=dict)
    spring_scale: Mapping[str, float] = field(default_factory=dict)
    payload_kg: float = 0.0
    payload_x_m: float = 0.0

    def __post_init__(self) -> None:
        for name in ("tyre_pressure_drop_pct", "tyre_stiffness_scale", "damper_scale",
                     "spring_scale"):
            _check_corners(name, getattr(self, name))


def _check_corners(what: str, corners) -> None:
    for corner in corners:
        if corner not in _CORNER_INDEX:
            raise ParameterError(what, f"unknown corner {corner!r}; known: {', '.join(CORNERS)}")


def scale_parameters(params: VehicleParameters,
                     scales: Mapping[str, Mapping[str, float] | float]) -> VehicleParameters:
    """``params`` with parameters multiplied, ``scales`` keyed by the attribute (symbol): for a
    per-corner one (``k_t``, ``c``, ``k``, ``c_t``, ``m_u``) a mapping of corners
    (:data:`CORNERS`) to factors, for a scalar one (``m_s``, ...) one factor.

    The one place a vehicle's parameters are scaled: faults (:func:`apply_faults`), a corner's
    identified ratios (the detectors' fit and the dashboard's transfer functions, through the
    fault parameters' symbols of ``detectors.vocabulary``) and a profile off its nominal values.
    """
    changes = {}
    for symbol, scale in scales.items():
        values = getattr(params, symbol)
        if type(values) is tuple:  # per corner (type(), not isinstance: the fit's inner loop)
            if isinstance(scale, int | float):
                raise ParameterError(symbol, "a parameter per corner: give a factor by corner, "
                                             f"not one number ({scale!r})")
            _check_corners(symbol, scale)
            out = list(values)
            for corner, factor in scale.items():
                out[_CORNER_INDEX[corner]] *= factor
            changes[symbol] = tuple(out)
        else:
            changes[symbol] = values * scale
    return params.replace(**changes)


def apply_faults(params: VehicleParameters, faults: Faults) -> VehicleParameters:
    """The parameters of ``params`` with ``faults`` applied.

    Payload m_p at x_p moves the CG by dx = m_p x_p / (m_s + m_p); the axle
    distances become l1 - dx, l2 + dx, and pitch inertia gains, by the
    parallel-axis theorem, m_s dx^2 + m_p (x_p - dx)^2 (a point mass adds no
    roll inertia on the centre line).
    """
    tyre_scale = {c: float(tyre_stiffness_ratio(d, params.tyre_carcass_share))
                  for c, d in faults.tyre_pressure_drop_pct.items()}
    params = scale_parameters(scale_parameters(params, {"k_t": tyre_scale}), {
        "k_t": faults.tyre_stiffness_scale, "c": faults.damper_scale, "k": faults.spring_scale})
    if not faults.payload_kg:
        return params
    m_p, x_p = faults.payload_kg, faults.payload_x_m
    if m_p < 0:
        raise ParameterError("payload_kg", "must be >= 0")
    dx = m_p * x_p / (params.m_s + m_p)
    return params.replace(m_s=params.m_s + m_p, l1=params.l1 - dx, l2=params.l2 + dx,
                          I_p=params.I_p + params.m_s * dx**2 + m_p * (x_p - dx) ** 2)
