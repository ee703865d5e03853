"""A vehicle's own parameters from its first drives: what the nodes observe, pooled over windows.

**What is identifiable, and from which sensors.** A window's fit at corner i
(:mod:`detectors.identification`) sees the corner's strut-top acceleration ``a_i`` and tyre
deflection ``g_p (z_ri - z_ui)`` (DTPS, gain ``g_p`` fitted) in response to a road whose level
``G_d`` is fitted too. It scales four of the model's parameters, theta[:4]:

    k_t,i = k_t,i^ref e^theta_0,   c_i = c_i^ref e^theta_1,   k_i = k_i^ref e^theta_2,
    m_s = m_s^ref e^theta_3

and holds every other one at the reference (profile, overrides, latest calibration). Why the
rest cannot be fitted from these nodes:

* **One overall scale is never seen.** The equations of motion ``M q'' + C q' + K q = K_r z_r +
  C_r z_r'`` give displacements and accelerations per metre of road that depend only on
  ``M^-1 K``, ``M^-1 C``, ``M^-1 K_r``: all masses, inertias, stiffnesses and dampers times one
  factor give the same transfer functions. The DTPS would fix it through the tyre's force, but
  its gain is unknown (fitted per window, the baseline's prior u only relates it to k_t), and
  its static level (the static load over k_t) is filtered out by the piezo sensor. So one
  parameter must be held: the fit holds the unsprung masses ``m_u``, and a k_t, c, k or m_s
  fitted here is relative to the profile's m_u (in the quarter-car limit, m_u off by x % moves
  all four by x %).
* **Inertias and geometry from one corner.** Above corner i the body moves as
  ``z_s,i = z_s - x_i theta + y_i phi``; heave, pitch and roll inertias act on it only through
  the corner's effective mass ``1 / (1/m_s + x_i^2/I_p + y_i^2/I_r)`` (at low frequency),
  one number: m_s, I_p and I_r are not separated by one corner's nodes, and the fit attributes
  the effective mass to m_s. Separating them needs corners at different x_i and y_i in one fit
  (the fit is per corner), so I_p, I_r, l1, l2 and the tracks stay at the prior.
* **The wheelbase is seen, through the rear wheels' delay** (:mod:`detectors.wheelbase`): a
  window fitted again with the speed free reads ``L / L_ref = v / v_delay``. A calibration
  reports it, and does not apply it: a change of geometry is not a scaling of what the fit
  scales, so the baseline cannot be moved onto it (:func:`rereference`) and must be learned
  again. A car registered with a class profile learns its wheelbase before its baseline
  (:class:`detectors.wheelbase.WheelbaseLearning`); for one registered otherwise, registering
  the reported value is the operator's call (the split l1 : l2, the CG's place, stays unseen).
* **Corners without nodes.** The other corners reach corner i's nodes only through the body
  (their wheel modes appear as small side peaks): their k_t, c, k stay at the prior.
* **Sprung mass and payload.** theta_3 is the window's sprung mass, payload included (the fit
  reads a payload as a heavier body at the CG). Its pooled value is the sprung mass as driven
  over the span (kerb plus the mean payload); payload that changes between drives shows as its
  between-window scatter tau (reported), and the kerb mass cannot be told apart from a payload
  that never leaves the car.

**Pooled estimate.** Per corner and fitted parameter, the windows' log ratios ``x_n`` with
their stds ``sigma_n`` are pooled as the baseline pools its levels
(:func:`detectors.baseline.robust_level`: outliers trimmed, DerSimonian-Laird scatter tau,
``x_w = sum w* x / sum w*``, ``w* = 1 / (sigma_n^2 + tau^2)``, std ``1 / sqrt(sum w*)``, which
falls as 1/sqrt(windows) on a stationary drive); m_s pools every instrumented corner's windows.

**Uncertainty from what is held.** A held parameter p_j off its reference by ``d_j`` (log) moves
the fit to its pseudo-true value (the optimum of the expected Whittle likelihood under the
misspecified model), to first order

    d theta = F^-1 G d,  F_kl = sum_f Re tr(S^-1 dS_k S^-1 dS_l),  G_kj = sum_f Re tr(S^-1 dS_k
    S^-1 dS_j)

(S the model's spectrum at the calibrated parameters, the windows' median speed and road,
dS/dtheta_k and dS/dlog p_j by central differences, the fit's nuisance priors on F's diagonal;
:func:`held_sensitivity`). Each fitted parameter's stated std adds, in quadrature to the pooled
one, ``sqrt(sum_j (dtheta_k/dlog p_j s_j)^2)`` with ``s_j = log(hi_j / lo_j) / sqrt(12)`` (the
std of a log-uniform prior over the profile class's plausible range, :func:`prior_ranges`).
A profile without ranges (the study's table) states none, and its intervals are the data's
alone. Every parameter no node observes is reported as ``prior``: the reference's value, with
the class's range and that std.
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass

import numpy as np
import scipy.signal

from model.parameters import (
    CORNERS,
    OVERRIDE_NAMES,
    VehicleParameters,
    corner_override_name,
    override_target,
    scale_parameters,
)
from model.profiles import DESIGNED_PROFILES, parameter_ranges
from model.sensors import SensorNoise

from .baseline import BASELINE_MOVING_S, ParameterBaseline, robust_level
from .decision import Chain, DetectorState
from .identification import (
    BAND_HZ,
    HELD_STD,
    N_PHYSICAL,
    NUISANCE_PRIOR,
    Z95,
    CornerIdentification,
    CornerModel,
    Spectra,
    Theta,
    model_spectrum,
    segments_dof,
)
from .vocabulary import BY_NAME, FAULT_PARAMETERS, PARAMETER_NAMES, TYRE
from .windows import ANALYSIS_RATE_HZ, SEGMENT_HOP_S, SEGMENT_S, SENSORS, WINDOW_S

#: Usable windows a corner needs before its parameters are fitted: as many as the baseline's
#: 10 minutes of moving data fill.
MIN_WINDOWS = int(BASELINE_MOVING_S / WINDOW_S)
#: The parameters a corner's fit scales, by theta index: (model symbol, theta index).
FITTED_AT_CORNER = tuple((p.symbol, int(Theta[f"LOG_{p.name.upper()}_RATIO"]))
                         for p in FAULT_PARAMETERS)
_SPRUNG_MASS = int(Theta.LOG_SPRUNG_MASS_RATIO)
#: Parameters with no bearing on the ride dynamics' spectra (sensor and pressure constants).
_NOT_DYNAMIC = ("tyre_pressure_bar", "tyre_carcass_share", "dtps_gain_kpa_per_mm")
#: Bins the sensitivity is evaluated on: the fit's (every second bin of SEGMENT_S, in the band).
_F_HZ = np.arange(math.ceil(BAND_HZ[0] * SEGMENT_S / 2) * 2 / SEGMENT_S, BAND_HZ[1] + 1e-9,
                  2 / SEGMENT_S)
_FD_STEP = 1e-3


def _window_dof() -> float:
    """Equivalent independent segments K of a whole window (its segments at SEGMENT_HOP_S):
    the likelihood's weight against the fit's priors."""
    n_seg = int(round(SEGMENT_S * ANALYSIS_RATE_HZ))
    hop = int(round(SEGMENT_HOP_S * ANALYSIS_RATE_HZ))
    starts = np.arange(0, int(round(WINDOW_S * ANALYSIS_RATE_HZ)) - n_seg + 1, hop)
    return segments_dof(starts, scipy.signal.get_window("hann", n_seg))


#: K of a whole window (:func:`_window_dof`).
WINDOW_DOF = _window_dof()


class CalibrationError(ValueError):
    """Too little data to calibrate: names what is short (``field``)."""

    def __init__(self, field_name: str, message: str):
        super().__init__(field_name, message)  # both in args: it pickles (process pools)
        self.field = field_name

    def __str__(self) -> str:
        return self.args[1]


@dataclass(frozen=True)
class CalibratedParameter:
    """One model parameter after calibration, by its override name (``k_t1``, ``m_s``).

    ``source``: ``fitted`` (pooled from the windows) or ``prior`` (no node observes it: the
    reference's value). ``std``: the stated std (SI); for a fitted one the pooled std and the
    held parameters' allowance in quadrature (``statistical_std`` and ``held_allowance`` as
    std of the log), for a prior the log-uniform std of ``prior_range`` (None: the profile
    states no range). ``tau``: the between-window scatter (log), ``n_windows`` the windows pooled.
    """

    name: str
    value: float
    std: float | None
    source: str
    reference: float
    prior_range: tuple[float, float] | None = None
    statistical_std: float | None = None
    held_allowance: float | None = None
    tau: float | None = None
    n_windows: int = 0

    @property
    def log_shift(self) -> float:
        """log(value / reference): how far the calibration moves the reference."""
        return math.log(self.value / self.reference)

    @property
    def interval(self) -> tuple[float, float] | None:
        """95 % interval, log-normal, of a fitted value; a prior's is its class's range (None
        where the profile states none)."""
        if self.source == "prior" or self.std is None:
            return self.prior_range
        log_std = self.std / self.value
        return (self.value * math.exp(-Z95 * log_std), self.value * math.exp(Z95 * log_std))

    @property
    def outside_prior(self) -> bool:
        """A fitted value whose whole 95 % interval lies outside the class's plausible range:
        the car differs from its class, or a fault was present during the span (a tyre already
        low when the car was registered is fitted as this car's tyre)."""
        band = self.interval
        if self.source != "fitted" or band is None or self.prior_range is None:
            return False
        return band[0] > self.prior_range[1] or band[1] < self.prior_range[0]


@dataclass(frozen=True)
class Calibration:
    """Every override-able parameter after calibration (``parameters`` by name), the corners
    fitted and the windows pooled."""

    parameters: Mapping[str, CalibratedParameter]
    positions: tuple[str, ...]
    windows: int

    def overrides(self) -> dict[str, float]:
        """The fitted values in the form :func:`model.parameters.load_profile` takes."""
        return {n: p.value for n, p in self.parameters.items() if p.source == "fitted"}

    def stds(self) -> dict[str, float | None]:
        return {n: p.std for n, p in self.parameters.items() if p.source == "fitted"}

    def apply(self, reference: VehicleParameters) -> VehicleParameters:
        """The reference with the fitted values."""
        return scale_parameters(reference, self.scales())

    def shifts(self) -> dict[str, dict[str, float]]:
        """position -> fault parameter name -> log(calibrated / reference): what every log
        ratio to the reference at that corner moves by (:func:`rereference`)."""
        return {p: {fp.name: self.parameters[corner_override_name(fp.symbol, p)].log_shift
                    for fp in FAULT_PARAMETERS} for p in self.positions}

    def scales(self) -> dict:
        """The fitted parameters as :func:`model.parameters.scale_parameters` factors."""
        return scales_of({n: math.exp(p.log_shift) for n, p in self.parameters.items()
                          if p.source == "fitted"})


def scales_of(factors: Mapping[str, float]) -> dict:
    """Override names -> factors as :func:`model.parameters.scale_parameters` takes them."""
    out: dict = {}
    for name, factor in factors.items():
        symbol, corners = override_target(name)
        if corners:
            out.setdefault(symbol, {}).update(dict.fromkeys(corners, factor))
        else:
            out[symbol] = factor
    return out


def prior_ranges(profile: str) -> dict[str, tuple[float, float]]:
    """The plausible range (min, max) of each override-able parameter of a designed profile, per
    corner (``k_t1``..) and scalar (:func:`model.profiles.parameter_ranges` over the class's
    design box); empty for a profile without ranges (the study's table)."""
    spec = next((s for s in DESIGNED_PROFILES if s.name == profile), None)
    if spec is None:
        return {}
    out = {}
    for axle_name, band in parameter_ranges(spec).items():
        symbol, corners = override_target(axle_name)
        for corner in corners:
            out[corner_override_name(symbol, corner)] = band
        if not corners:
            out[axle_name] = band
    return out


def _log_uniform_std(band: tuple[float, float] | None) -> float:
    """std of log p for p log-uniform over ``band`` (0 without a range, or a zero one)."""
    if band is None or band[0] <= 0 or band[1] <= band[0]:
        return 0.0
    return math.log(band[1] / band[0]) / math.sqrt(12.0)


def held_names(reference: VehicleParameters, positions: Sequence[str]) -> tuple[str, ...]:
    """Every override name with a bearing on the ride that the corners' fits hold: all but the
    instrumented corners' k_t, c, k and m_s, and per-corner names only (no axle aliases)."""
    fitted = {corner_override_name(symbol, p) for p in positions for symbol, _ in FITTED_AT_CORNER}
    return tuple(n for n in OVERRIDE_NAMES
                 if n not in fitted and n != "m_s" and n not in _NOT_DYNAMIC
                 and (override_target(n)[1] == () or len(override_target(n)[1]) == 1)
                 and _value(reference, n) > 0)


def _value(params: VehicleParameters, name: str) -> float:
    symbol, corners = override_target(name)
    values = getattr(params, symbol)
    return float(values[CORNERS.index(corners[0])] if corners else values)


def held_sensitivity(model: CornerModel, theta: np.ndarray, speed_kmh: float,
                     held: Sequence[str], dof: float = WINDOW_DOF) -> np.ndarray:
    """d theta[:N_PHYSICAL] / d log p_j (N_PHYSICAL, n_held): the first-order shift of the fitted
    log ratios when a held parameter is off (module docstring, ``F^-1 G``). ``theta``
    (len(Theta),) where to evaluate (the calibrated ratios and the windows' nuisance values),
    ``model`` the corner's (its sensors' rows only), ``dof`` the windows' K, which weighs the
    likelihood against the fit's priors (:func:`detectors.identification.fit_corner`)."""
    spectra = Spectra(f_hz=_F_HZ, S_hat=np.empty(0), dof=1.0, speeds_kmh=np.array([speed_kmh]),
                      duration_s=0.0, S_segments=np.empty(0),
                      segment_starts=np.empty(0, int), rate_hz=ANALYSIS_RATE_HZ)

    def spectrum(m: CornerModel, th: np.ndarray) -> np.ndarray:
        return model_spectrum(m, th, spectra)

    eye = np.eye(theta.size)
    d_theta = [(spectrum(model, theta + _FD_STEP * e) - spectrum(model, theta - _FD_STEP * e))
               / (2 * _FD_STEP) for e in eye]
    d_held = []
    for name in held:
        up, down = (CornerModel(scale_parameters(model.params, scales_of({name: math.exp(s)})),
                                model.position, model.noise, model.contact_patch_m, model.sensors)
                    for s in (_FD_STEP, -_FD_STEP))
        d_held.append((spectrum(up, theta) - spectrum(down, theta)) / (2 * _FD_STEP))
    S_inv = np.linalg.inv(spectrum(model, theta))
    A = [S_inv @ d for d in d_theta]  # S^-1 dS_k, (n_f, r, r)
    B = [S_inv @ d for d in d_held]
    info = lambda X, Y: float(np.real(np.einsum("fij,fji->", X, Y)))  # noqa: E731
    F = dof * np.array([[info(a, b) for b in A] for a in A])
    G = dof * np.array([[info(a, b) for b in B] for a in A]).reshape(theta.size, len(held))
    # the fit's weak priors keep F invertible where a window barely sees a nuisance parameter
    for k, (_, std) in NUISANCE_PRIOR.items():
        F[k, k] += 1.0 / std**2
    for k in model.held:
        F[k, k] += 1.0 / HELD_STD**2
    return np.linalg.solve(F, G)[:N_PHYSICAL]


def calibrate(results: Sequence[CornerIdentification], reference: VehicleParameters,
              ranges: Mapping[str, tuple[float, float]] | None = None,
              sensors: Mapping[str, tuple[str, ...]] | None = None,
              noise: SensorNoise = SensorNoise(), min_windows: int = MIN_WINDOWS) -> Calibration:
    """The calibrated parameters of a vehicle (module docstring) from its windows' results.

    ``results``: identifications of any corners (unusable ones are skipped), their ratios to
    ``reference`` (the parameters they were computed against); ``ranges``: override name ->
    plausible (min, max) (:func:`prior_ranges`); ``sensors``: position -> its nodes
    (default both). Raises :class:`CalibrationError` (``field`` the corner) when no corner has
    ``min_windows`` usable windows.
    """
    ranges = ranges or {}
    by_corner: dict[str, list[CornerIdentification]] = {}
    for r in results:
        if r.usable and r.theta is not None:
            by_corner.setdefault(r.position, []).append(r)
    positions = tuple(p for p in CORNERS if len(by_corner.get(p, ())) >= min_windows)
    if not positions:
        counts = ", ".join(f"{p} {len(rs)}" for p, rs in sorted(by_corner.items())) or "none"
        raise CalibrationError("windows", f"calibration needs {min_windows} usable windows at a "
                               f"corner ({min_windows * WINDOW_S / 60:g} minutes of moving "
                               f"data); the span has {counts}")
    held = held_names(reference, positions)
    out: dict[str, CalibratedParameter] = {}
    mass_x, mass_sd, mass_allowance = [], [], []
    for position in positions:
        rs = by_corner[position]
        theta = np.array([r.theta for r in rs])
        sd = np.sqrt(np.array([np.diag(np.asarray(r.covariance, float)) for r in rs]))
        levels = {k: robust_level(theta[:, k], sd[:, k]) for _, k in FITTED_AT_CORNER}
        levels[_SPRUNG_MASS] = robust_level(theta[:, _SPRUNG_MASS], sd[:, _SPRUNG_MASS])
        at = np.median(theta, axis=0)
        at[:N_PHYSICAL] = [levels[k].log_ratio for k in range(N_PHYSICAL)]
        model = CornerModel(reference, position, noise,
                            sensors=(sensors or {}).get(position, SENSORS))
        speed = float(np.median([r.mean_speed_kmh for r in rs]))
        sens = held_sensitivity(model, at, speed, held)
        s = np.array([_log_uniform_std(ranges.get(n)) for n in held])
        allowance = np.sqrt((sens * s) ** 2 @ np.ones(len(held)))  # (N_PHYSICAL,)
        for symbol, k in FITTED_AT_CORNER:
            name = corner_override_name(symbol, position)
            out[name] = _fitted(name, reference, levels[k], float(allowance[k]), ranges)
        mass_x.append(theta[:, _SPRUNG_MASS])
        mass_sd.append(sd[:, _SPRUNG_MASS])
        mass_allowance.append(float(allowance[_SPRUNG_MASS]) ** 2)
    mass = robust_level(np.concatenate(mass_x), np.concatenate(mass_sd))
    out["m_s"] = _fitted("m_s", reference, mass, math.sqrt(float(np.mean(mass_allowance))),
                         ranges)
    for name in OVERRIDE_NAMES:
        if name in out or len(override_target(name)[1]) > 1:
            continue
        value = _value(reference, name)
        band = ranges.get(name)
        out[name] = CalibratedParameter(
            name=name, value=value, source="prior", reference=value, prior_range=band,
            std=value * _log_uniform_std(band) if band else None)
    return Calibration(parameters=out, positions=positions,
                       windows=sum(len(by_corner[p]) for p in positions))


def _fitted(name: str, reference: VehicleParameters, level, allowance: float,
            ranges: Mapping[str, tuple[float, float]]) -> CalibratedParameter:
    ref = _value(reference, name)
    value = ref * level.ratio
    return CalibratedParameter(
        name=name, value=value, std=value * math.hypot(level.std, allowance), source="fitted",
        reference=ref, prior_range=ranges.get(name), statistical_std=level.std,
        held_allowance=allowance, tau=level.tau, n_windows=level.n_windows)


def rereference(state: DetectorState, shifts: Mapping[str, Mapping[str, float]]) -> DetectorState:
    """The detector state with every stored log ratio moved to the calibrated reference.

    A window's fit scales the reference's k_t, c, k (and m_s) by e^theta, so the same data
    fitted against a reference moved by ``d`` (log) gives ``theta' = theta - d`` and the same
    likelihood: the shift is exact for the parameters theta scales. So the baseline's levels
    (those of the single-fault estimates too: ``q_f`` moves with ``x_f``, ``x_o - mu_o`` stays)
    and samples, its DTPS gain level (u = log g_p - log k_t ratio: ``u' = u + d_k_t``), the
    chains' running sums (``sum w x' = sum w x - d sum w``), the scan's recent windows' x, the
    onset tests' tails' x and the evidence ratios move by ``d``; the decisions' ``x - mu_b``,
    and so every fault, CUSUM and scan, stay as they were. ``shifts``: position -> parameter
    name -> d (:meth:`Calibration.shifts`); the warm start only seeds the next fit's search
    and is left as it is."""
    def moved(position: str) -> np.ndarray:
        return np.array([shifts.get(position, {}).get(n, 0.0) for n in PARAMETER_NAMES])

    b = state.baseline
    samples = {}
    for position, ps in b.samples.items():
        d = np.append(moved(position), -moved(position)[PARAMETER_NAMES.index(TYRE.name)])
        samples[position] = tuple((tuple(map(float, np.asarray(v) - d)), c) for v, c in ps)
    levels, single_fault_levels = ({p: {n: _moved_level(level, moved(p)[PARAMETER_NAMES.index(n)])
                                        for n, level in corner.items()}
                                    for p, corner in by_corner.items()}
                                   for by_corner in (b.levels, b.single_fault_levels))
    gain_levels = {p: _moved_level(level, -moved(p)[PARAMETER_NAMES.index(TYRE.name)])
                   for p, level in b.gain_levels.items()}
    chains = {}
    for key, chain in state.chains.items():
        position, name = key.split("/")
        chains[key] = _moved_chain(chain, name, float(moved(position)[PARAMETER_NAMES.index(name)]))
    baseline = dataclasses.replace(b, samples=samples, levels=levels,
                                   single_fault_levels=single_fault_levels, gain_levels=gain_levels)
    return dataclasses.replace(state, baseline=baseline, chains=chains)


def reference_shifts(old: VehicleParameters, new: VehicleParameters) -> dict[str, dict[str, float]]:
    """position -> fault parameter name -> ``log(new / old)`` of the corner's value: the shifts
    :func:`rereference` takes when a vehicle's reference moves from ``old`` to ``new`` other
    than by a fit (retiring a calibration: back to the values in force before it)."""
    def shift(symbol: str, i: int) -> float:
        was, now = getattr(old, symbol)[i], getattr(new, symbol)[i]
        return math.log(now / was) if was > 0 and now > 0 else 0.0  # a zero has no ratio

    return {position: {fp.name: shift(fp.symbol, i) for fp in FAULT_PARAMETERS}
            for i, position in enumerate(CORNERS)}


def _moved_level(level: ParameterBaseline, d: float) -> ParameterBaseline:
    return dataclasses.replace(level, log_ratio=level.log_ratio - float(d))


def _moved_chain(chain: Chain, name: str, d: float) -> Chain:
    """A chain's run sums of w x, the scan's recent windows' x and the onset tests' tails' x moved
    by -d, and its fault's evidence ratios with them."""
    fault = chain.fault
    if fault is not None:
        column = BY_NAME[name].ratio_column
        evidence = {k: v * math.exp(-d) if k in (f"baseline_{column}", f"current_{column}") else v
                    for k, v in fault.evidence.items()}
        fault = dataclasses.replace(fault, evidence=evidence)
    return dataclasses.replace(chain, run_sum_wx=chain.run_sum_wx - d * chain.run_sum_w,
                               first_wx=chain.first_wx - d * chain.first_w, fault=fault,
                               recent=tuple((t, w, x - d) for t, w, x in chain.recent),
                               tails=tuple((t, w, x - d) for t, w, x in chain.tails))

