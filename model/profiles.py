"""Plausible vehicle profiles designed from public dimensions and rules of thumb.

The study's own table (``vauxhall-zafira-2001`` in :mod:`model.parameters`) is
kept as it is for the study reproduction; it is not a plausible car (a 4.13 m
wheelbase for a 2.69 m car, pitch and roll radii of gyration of 2.2 and 2.0 m,
the 1.74 m body width given as the track). The profiles here are built instead
from what a car's data sheet says (kerb mass, wheelbase, track, axle load
split) and from the design targets a ride engineer would start from (body
frequencies, damping ratios), with every number that is a rule of thumb named
as such beside its value.

Design rules (:func:`design`), per axle ``a`` (f front, r rear), ``L`` the wheelbase::

    m_s    = m_kerb - 2 m_uf - 2 m_ur                    sprung mass
    l2     = L (m_kerb s_f - 2 m_uf) / m_s,  l1 = L - l2  lever rule on the sprung load
    I_p    = DI m_s l1 l2                                 dynamic index DI = k_y^2 / (l1 l2)
    I_r    = m_s (r_x (w_f + w_r) / 2)^2                   roll radius of gyration r_x x track
    m_sa   = m_s l_other / (2 L)                          sprung mass over one corner
    k_ride = m_sa (2 pi f_a)^2                            ride rate for body frequency f_a
    k_a    = k_ride k_ta / (k_ta - k_ride)                spring in series with the tyre
    c_a    = 2 zeta_a sqrt(k_a m_sa)                      damping ratio of the corner

``s_f`` is the front axle's share of the kerb weight. With DI = 1 the body's
pitch inertia is that of two point masses over the axles, so heave and pitch
split into a front and a rear quarter car; cars lie near it (0.8-1.2 is the
usual spread; Gillespie, *Fundamentals of Vehicle Dynamics*, ch. 5). The model
has no anti-roll bars: its roll stiffness is the springs' alone, which puts
the roll mode near the body modes rather than above them.

A profile is a nominal :class:`DesignTargets` and a range (min, max) for some
design inputs (for a generic class the spread of the class, for a real car the
uncertainty of the rules of thumb); :func:`parameter_ranges` gives the range of
every derived parameter over the corners of that box (each rule above is
monotone in each input, so the extremes lie on corners).
"""

from __future__ import annotations

import dataclasses
import itertools
import math
from collections.abc import Mapping
from dataclasses import dataclass, field


@dataclass(frozen=True)
class DesignTargets:
    """What a profile is designed from (SI units)."""

    kerb_mass_kg: float  #: car ready to drive, no occupants
    wheelbase_m: float
    track_front_m: float
    track_rear_m: float
    front_axle_share: float  #: s_f: front axle's share of the kerb weight
    unsprung_front_kg: float  #: per corner: wheel + tyre + brake + hub + half the links
    unsprung_rear_kg: float
    body_frequency_front_hz: float  #: f_f: quarter-car ride frequency over the front axle
    body_frequency_rear_hz: float  #: f_r: higher at the rear for a flat ride (Olley)
    damping_ratio: float  #: zeta of each corner's body motion
    tyre_stiffness_n_per_m: float  #: k_t of each tyre at the nominal pressure
    dynamic_index: float = 1.0  #: DI = k_y^2 / (l1 l2)
    roll_gyration_per_track: float = 0.40  #: r_x = k_x / mean track
    tyre_pressure_bar: float = 2.3  #: nominal gauge pressure p0


@dataclass(frozen=True)
class ProfileSpec:
    """A named profile: what it is, its nominal design and, per design input, its range."""

    name: str
    description: str
    nominal: DesignTargets
    ranges: Mapping[str, tuple[float, float]] = field(default_factory=dict)

    def corners(self) -> list[DesignTargets]:
        """The 2^n corners of the design box, n the number of ranged inputs (nominal elsewhere)."""
        return [dataclasses.replace(self.nominal, **dict(zip(self.ranges, values)))
                for values in itertools.product(*self.ranges.values())]


def design(t: DesignTargets) -> dict[str, float]:
    """The model's parameters by spec name (``m_s``, ``l1``, ``k_f``, ``c_tr`` ...) from ``t``.

    Axle values per corner (``m_uf``, ``k_f``, ``c_f``, ``k_tf``, ``c_tf`` and the
    rear ones); equations in the module docstring. The
    rules are in masses, so the static corner loads of the result are the kerb
    weight split as ``s_f`` says: front m_kerb s_f g / 2 per corner.
    """
    m_s = t.kerb_mass_kg - 2 * t.unsprung_front_kg - 2 * t.unsprung_rear_kg
    # front sprung load m_s l2 / L = front axle load / g - 2 m_uf
    l2 = t.wheelbase_m * (t.kerb_mass_kg * t.front_axle_share - 2 * t.unsprung_front_kg) / m_s
    l1 = t.wheelbase_m - l2
    k_t = t.tyre_stiffness_n_per_m
    out: dict[str, float] = {
        "m_s": m_s, "l1": l1, "l2": l2, "w_f": t.track_front_m, "w_r": t.track_rear_m,
        "I_p": t.dynamic_index * m_s * l1 * l2,
        "I_r": m_s * (t.roll_gyration_per_track * (t.track_front_m + t.track_rear_m) / 2) ** 2,
        "m_uf": t.unsprung_front_kg, "m_ur": t.unsprung_rear_kg,
        "k_tf": k_t, "k_tr": k_t, "c_tf": 0.0, "c_tr": 0.0,  # no tyre damping: as the study
        "tyre_pressure_bar": t.tyre_pressure_bar,
    }
    for axle, other_arm, f_hz in (("f", l2, t.body_frequency_front_hz),
                                  ("r", l1, t.body_frequency_rear_hz)):
        m_corner = m_s * other_arm / (2 * t.wheelbase_m)
        k_ride = m_corner * (2 * math.pi * f_hz) ** 2
        k = k_ride * k_t / (k_t - k_ride)
        out[f"k_{axle}"] = k
        out[f"c_{axle}"] = 2 * t.damping_ratio * math.sqrt(k * m_corner)
    return out


def parameter_ranges(spec: ProfileSpec) -> dict[str, tuple[float, float]]:
    """(min, max) of every derived parameter over the corners of the spec's design box."""
    derived = [design(t) for t in spec.corners()]
    return {k: (float(min(d[k] for d in derived)), float(max(d[k] for d in derived)))
            for k in derived[0]}


# --- the profiles -------------------------------------------------------------------

#: A 2001 Opel/Vauxhall Zafira A as its data sheet and rules of thumb put it.
ZAFIRA_A = ProfileSpec(
    name="opel-zafira-a-2001",
    description="2001 Opel/Vauxhall Zafira A 1.8 16V (compact MPV, MacPherson front, "
                "torsion-beam rear), from public dimensions and stated rules of thumb",
    nominal=DesignTargets(
        kerb_mass_kg=1420.0,  # data sheets: 1.35 t (1.6) to 1.5 t (2.0 DTI); 1.8 16V about 1.42 t
        wheelbase_m=2.694,  # data sheet
        track_front_m=1.470,  # data sheet
        track_rear_m=1.485,  # data sheet
        front_axle_share=0.58,  # front-drive, transverse engine: 57-60 % on the front axle
        # front corner: steel 15" wheel 8.5 + 195/65 R15 tyre 9 + vented disc and caliper 10
        # + hub, knuckle, bearing 8 + half the lower arm 2 + half the strut and spring 3
        # + half the drive shaft 2.5 = 43 kg
        unsprung_front_kg=43.0,
        # rear corner: wheel 8.5 + tyre 9 + brake 7 + hub and bearing 4 + half of the
        # beam's side 5 + half the damper and spring 2.5 = 36 kg
        unsprung_rear_kg=36.0,
        body_frequency_front_hz=1.20,  # comfort-tuned family car: 1.0-1.3 Hz
        body_frequency_rear_hz=1.35,  # about 10-20 % above the front (Olley's flat ride)
        damping_ratio=0.30,  # passenger cars 0.2-0.4
        tyre_stiffness_n_per_m=200_000.0,  # 195/65 R15 at 2.3 bar; passenger tyres 150-250 kN/m
        dynamic_index=0.95,  # Gillespie: cars 0.8-1.2, most near 1
        roll_gyration_per_track=0.40,  # sprung-body k_x of 0.55-0.65 m on a 1.48 m track
        tyre_pressure_bar=2.3,  # the study's nominal pressure (Zafira placard 2.2-2.5 bar)
    ),
    ranges={"kerb_mass_kg": (1350.0, 1500.0), "front_axle_share": (0.56, 0.60),
            "unsprung_front_kg": (38.0, 48.0), "unsprung_rear_kg": (33.0, 40.0),
            "body_frequency_front_hz": (1.1, 1.3), "body_frequency_rear_hz": (1.25, 1.42),
            "damping_ratio": (0.25, 0.40), "tyre_stiffness_n_per_m": (180_000.0, 220_000.0),
            "dynamic_index": (0.85, 1.05), "roll_gyration_per_track": (0.38, 0.43)},
)

#: Generic classes: a nominal car of the class and the spread of the class.
GENERIC_CLASSES: tuple[ProfileSpec, ...] = (
    ProfileSpec(
        name="generic-small-car",
        description="B-segment hatchback (Corsa, Fiesta, Polo class)",
        nominal=DesignTargets(
            kerb_mass_kg=1100.0, wheelbase_m=2.47, track_front_m=1.45, track_rear_m=1.43,
            front_axle_share=0.62, unsprung_front_kg=36.0, unsprung_rear_kg=31.0,
            body_frequency_front_hz=1.30, body_frequency_rear_hz=1.45, damping_ratio=0.30,
            tyre_stiffness_n_per_m=180_000.0, tyre_pressure_bar=2.2),
        ranges={"kerb_mass_kg": (950.0, 1250.0), "wheelbase_m": (2.40, 2.55),
                "front_axle_share": (0.58, 0.65), "unsprung_front_kg": (33.0, 40.0),
                "unsprung_rear_kg": (29.0, 34.0), "body_frequency_front_hz": (1.15, 1.40),
                "body_frequency_rear_hz": (1.30, 1.48), "damping_ratio": (0.25, 0.40),
                "tyre_stiffness_n_per_m": (160_000.0, 195_000.0)},
    ),
    ProfileSpec(
        name="generic-compact-mpv",
        description="compact MPV (Zafira, Touran, C4 Picasso class)",
        nominal=DesignTargets(
            kerb_mass_kg=1480.0, wheelbase_m=2.70, track_front_m=1.52, track_rear_m=1.52,
            front_axle_share=0.58, unsprung_front_kg=43.0, unsprung_rear_kg=37.0,
            body_frequency_front_hz=1.20, body_frequency_rear_hz=1.35, damping_ratio=0.30,
            tyre_stiffness_n_per_m=210_000.0, tyre_pressure_bar=2.4),
        ranges={"kerb_mass_kg": (1300.0, 1700.0), "wheelbase_m": (2.60, 2.80),
                "front_axle_share": (0.55, 0.62), "unsprung_front_kg": (40.0, 50.0),
                "unsprung_rear_kg": (35.0, 44.0), "body_frequency_front_hz": (1.05, 1.35),
                "body_frequency_rear_hz": (1.20, 1.50), "damping_ratio": (0.25, 0.40),
                "tyre_stiffness_n_per_m": (180_000.0, 230_000.0)},
    ),
    ProfileSpec(
        name="generic-suv",
        description="mid-size SUV (RAV4, Tiguan, Sportage class)",
        nominal=DesignTargets(
            kerb_mass_kg=1700.0, wheelbase_m=2.69, track_front_m=1.58, track_rear_m=1.58,
            front_axle_share=0.56, unsprung_front_kg=52.0, unsprung_rear_kg=47.0,
            body_frequency_front_hz=1.15, body_frequency_rear_hz=1.30, damping_ratio=0.30,
            tyre_stiffness_n_per_m=250_000.0, tyre_pressure_bar=2.5),
        ranges={"kerb_mass_kg": (1500.0, 2000.0), "wheelbase_m": (2.60, 2.85),
                "front_axle_share": (0.52, 0.60), "unsprung_front_kg": (47.0, 60.0),
                "unsprung_rear_kg": (43.0, 55.0), "body_frequency_front_hz": (1.00, 1.30),
                "body_frequency_rear_hz": (1.15, 1.45), "damping_ratio": (0.25, 0.40),
                "tyre_stiffness_n_per_m": (220_000.0, 280_000.0)},
    ),
    ProfileSpec(
        name="generic-light-van",
        description="light van, unladen (Transit Connect, Berlingo, Caddy class; rigid or "
                    "beam rear axle, stiff rear springs for the payload)",
        nominal=DesignTargets(
            kerb_mass_kg=1500.0, wheelbase_m=2.80, track_front_m=1.53, track_rear_m=1.55,
            front_axle_share=0.60, unsprung_front_kg=45.0, unsprung_rear_kg=52.0,
            body_frequency_front_hz=1.25, body_frequency_rear_hz=1.45, damping_ratio=0.28,
            tyre_stiffness_n_per_m=260_000.0, tyre_pressure_bar=3.0),
        ranges={"kerb_mass_kg": (1300.0, 1750.0), "wheelbase_m": (2.65, 3.05),
                "front_axle_share": (0.55, 0.63), "unsprung_front_kg": (43.0, 52.0),
                "unsprung_rear_kg": (45.0, 62.0), "body_frequency_front_hz": (1.10, 1.35),
                "body_frequency_rear_hz": (1.35, 1.52), "damping_ratio": (0.22, 0.38),
                "tyre_stiffness_n_per_m": (230_000.0, 270_000.0)},
    ),
)

#: Every designed profile, in listing order.
DESIGNED_PROFILES: tuple[ProfileSpec, ...] = (ZAFIRA_A,) + GENERIC_CLASSES
