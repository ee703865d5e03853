"""What a car's sensor nodes send: strut-top accelerometers, dynamic tyre-pressure sensors, speed.

A drive is a speed profile ``v(t)`` (km/h, may vary and stop) over ISO 8608 roads that change
class and waviness over time, and a vehicle whose payload and faults change over time. For each
instrumented corner i the nodes send, at ``rate_hz`` (200-1000 Hz; spec section 6):

* accelerometer: ``a_i = ddz_si + n_a``  (m/s^2), the body's vertical acceleration above corner i;
* DTPS: ``dp_i = g_p(p_i) (z_ri - z_ui) + n_p``  (kPa), ``g_p`` from
  :meth:`VehicleParameters.dtps_gain_kpa_per_m` at the tyre's actual pressure, so it falls a
  little with pressure loss; with one-sided tyres a wheel in the air reads its free tyre,
  ``z_ui - z_ri`` at most the static deflection ``F_static / k_t``;

and the CAN speed at 10 Hz (km/h). Sensor noise is white with the one-sided densities of
:class:`SensorNoise`, and every channel clips at its full scale.

**Tyre envelopment.** A tyre does not follow road waves shorter than its contact patch: it
averages the profile over the patch length ``L_p`` (about 0.2 m). We model this as a moving
average along the road, whose transfer function on a spatial frequency ``n`` (cycles/m) is
``sinc(n L_p) = sin(pi n L_p) / (pi n L_p)``, so the road that reaches the tyre has the PSD
``G_d(n) sinc^2(n L_p)`` (:func:`envelopment_gain`). At walking pace (5 km/h = 1.4 m/s) the
wheel-hop frequency of 7-8 Hz lies at ``n`` = 5.5 cycles/m, beyond the patch's first zero at
``1 / L_p`` = 5 cycles/m: the wheel hop is barely excited, which is why tyre decisions need
speed. At 50 km/h the same mode sits at 0.55 cycles/m, where the filter passes 98 %.

**Changes over time.** Roads are given per time segment (:class:`RoadSegment`); at a boundary
the two profiles are blended with complementary cosine ramps over ``blend_m`` of road, so the
road stays continuous (no step). Payload and faults are given per time phase (:class:`Phase`);
the state carries over from one phase to the next (static offsets of a heavier body are not
seen by piezoelectric sensors and are not modelled).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field, replace

import numpy as np
from scipy import fft

from .parameters import CORNERS, Faults, VehicleParameters, apply_faults
from .roads import KMH_TO_MS, RoadTracks, distance_from_speed, synthesize_tracks
from .simulate import LINEAR, Nonlinear, TyreContact, simulate
from .system import second_order

#: Contact-patch length of the tyre's envelopment filter, m.
CONTACT_PATCH_M = 0.2
#: Rate of the CAN speed channel, Hz.
SPEED_RATE_HZ = 10.0
#: Longest stretch simulated in one piece (bounds memory on long drives), s: the linear
#: recursion's cost is per sample; the nonlinear integration's is mostly per chunk of
#: :mod:`model.fixed_step` (a pass costs about as much for 20 minutes as for 5), so its pieces
#: are longer: 20 minutes at 1 kHz peak at 1.0 GB resident.
_CHUNK_S = 300.0
_NONLINEAR_CHUNK_S = 1200.0


@dataclass(frozen=True)
class SensorNoise:
    """Sensor noise (white, one-sided PSD densities) and full-scale ranges.

    Densities: accelerometer ``accelerometer_ms2_rthz`` (m/s^2/sqrt(Hz)), DTPS
    ``dtps_kpa_rthz`` (kPa/sqrt(Hz)); a channel sampled at ``fs`` gets an RMS noise of
    ``density sqrt(fs / 2)``. Samples beyond the full scale are clipped to it.
    """

    accelerometer_ms2_rthz: float = 2e-3
    dtps_kpa_rthz: float = 2e-3
    accelerometer_full_scale_ms2: float = 50.0
    dtps_full_scale_kpa: float = 60.0


@dataclass(frozen=True)
class RoadSegment:
    """From ``start_s`` of the drive on, an ISO 8608 road of ``road_class`` (A-H or G_d(n0) in m^3),
    left and right tracks of coherency ``exp(-n / coherence_cutoff_cpm)`` (model.roads)."""

    start_s: float
    road_class: str | float = "C"
    waviness: float = 2.0
    seed: int = 0
    coherence_cutoff_cpm: float = 0.1


@dataclass(frozen=True)
class Phase:
    """From ``start_s`` of the drive on, the vehicle carries ``faults`` (payload included)."""

    start_s: float
    faults: Faults = field(default_factory=Faults)


@dataclass(frozen=True, eq=False)
class Channel:
    """One node's samples as the gateway sends them: sensor, position, rate, unit, samples (n,)."""

    sensor: str  #: "accelerometer" | "tyre_pressure" | "speed"
    position: str | None
    sample_rate_hz: float
    unit: str
    samples: np.ndarray

    @property
    def duration_s(self) -> float:
        return self.samples.size / self.sample_rate_hz


@dataclass(frozen=True, eq=False)
class SensorStream:
    """A vehicle's channels, all starting at the data time ``start_s`` (s, any epoch), and how
    long each tyre was off the road (contact force ``F_static + F_t <= 0``; a linear tyre
    pulls then, a one-sided one flies), s by corner (:class:`model.simulate.LiftOff`)."""

    start_s: float
    channels: tuple[Channel, ...]
    lift_off_s: Mapping[str, float] = field(default_factory=dict)

    def channel(self, sensor: str, position: str | None = None) -> Channel:
        """The channel of ``sensor`` at ``position``; KeyError if the car has none."""
        for ch in self.channels:
            if ch.sensor == sensor and ch.position == position:
                return ch
        raise KeyError(f"no {sensor} channel at {position}")

    @property
    def positions(self) -> tuple[str, ...]:
        """Corners with an accelerometer or a tyre-pressure channel, in CORNERS order."""
        have = {c.position for c in self.channels}
        return tuple(p for p in CORNERS if p in have)

    def part(self, from_s: float, to_s: float) -> SensorStream:
        """The stream's samples from ``from_s`` to ``to_s`` after its start (s), every channel
        cut at the same times; its start moved to ``start_s + from_s``."""
        return replace(self, start_s=self.start_s + from_s, channels=tuple(
            replace(c, samples=c.samples[round(from_s * c.sample_rate_hz):
                                         round(to_s * c.sample_rate_hz)])
            for c in self.channels))


def envelopment_gain(n_cpm, contact_patch_m: float = CONTACT_PATCH_M) -> np.ndarray:
    """Transfer of the tyre's moving average over the contact patch: sinc(n L_p) (numpy's sinc)."""
    return np.sinc(np.asarray(n_cpm, dtype=float) * contact_patch_m)


def enveloped_tracks(tracks: RoadTracks, contact_patch_m: float = CONTACT_PATCH_M) -> RoadTracks:
    """The tracks as the tyre feels them: Z(n) sinc(n L_p), slopes i 2 pi n Z(n) (periodic,
    exact)."""
    n_points = tracks.z_m.shape[1]
    n_k = fft.rfftfreq(n_points, tracks.dx_m)
    Z = fft.rfft(tracks.z_m, axis=1) * envelopment_gain(n_k, contact_patch_m)
    return RoadTracks(dx_m=tracks.dx_m, z_m=fft.irfft(Z, n=n_points, axis=1),
                      dz_dx=fft.irfft(2j * np.pi * n_k * Z, n=n_points, axis=1))


def speed_profile_kmh(t_s: np.ndarray, knots_s: Sequence[float],
                      speeds_kmh: Sequence[float]) -> np.ndarray:
    """Speed at ``t_s`` (n,) by linear interpolation between knots (km/h); constant beyond them."""
    return np.interp(t_s, np.asarray(knots_s, float), np.asarray(speeds_kmh, float))


@dataclass(frozen=True, eq=False)
class DriveRoad:
    """Road segments as distance intervals [x0, x1) with their enveloped tracks (origin at
    ``lo``)."""

    segments: tuple[tuple[RoadTracks, float, float, float], ...]  #: (tracks, lo, x0, x1)
    blend_m: float

    def inputs(self, x_m: np.ndarray, v_kmh: np.ndarray, wheelbase_m: float):
        """z_r, dz_r (4, n): front axle at x, rear at x - wheelbase, blended segments."""
        x_axle = np.stack([x_m, x_m - wheelbase_m])  # (axle, n)
        z = np.zeros((2, 2, x_m.size))  # (track, axle, n)
        dz = np.zeros_like(z)
        for tracks, lo, x0, x1 in self.segments:
            weight = _ramp(x_axle - x0, self.blend_m) * (1.0 - _ramp(x_axle - x1, self.blend_m))
            if weight.any():
                zs, slope = tracks.at(x_axle - lo)
                z += weight * zs
                dz += weight * slope
        corners = lambda a: a.transpose(1, 0, 2).reshape(4, -1)  # noqa: E731 - (track, axle) -> corners
        return corners(z), np.asarray(v_kmh) * KMH_TO_MS * corners(dz)


def drive_road(t_s, x_m, roads: Sequence[RoadSegment], wheelbase_m: float, contact_patch_m: float,
               blend_m: float) -> DriveRoad:
    """Synthesise each segment's tracks over the distance it covers (plus the blends)."""
    roads = sorted(roads, key=lambda r: r.start_s)
    bounds = [float(np.interp(r.start_s, t_s, x_m)) for r in roads[1:]]
    lo_all, hi_all = -wheelbase_m - blend_m, float(x_m[-1]) + blend_m
    segments = []
    for road, x0, x1 in zip(roads, [-np.inf] + bounds, bounds + [np.inf]):
        lo, hi = max(x0 - blend_m, lo_all), min(x1 + blend_m, hi_all)
        if hi > lo:
            tracks = synthesize_tracks(hi - lo + 1.0, road.road_class, road.waviness,
                                       seed=road.seed,
                                       coherence_cutoff_cpm=road.coherence_cutoff_cpm)
            segments.append((enveloped_tracks(tracks, contact_patch_m), lo, x0, x1))
    return DriveRoad(tuple(segments), blend_m)


def _ramp(s_m: np.ndarray, blend_m: float) -> np.ndarray:
    """0 before -blend/2, 1 after +blend/2, a cosine ramp between (weights of two roads sum
    to 1)."""
    u = np.clip(s_m / blend_m + 0.5, 0.0, 1.0)
    return 0.5 - 0.5 * np.cos(np.pi * u)


def simulate_drive(params: VehicleParameters, duration_s: float,
                   speed_kmh: float | tuple[Sequence[float], Sequence[float]] = 50.0, *,
                   roads: Sequence[RoadSegment] = (RoadSegment(0.0),),
                   phases: Sequence[Phase] = (Phase(0.0),),
                   positions: Sequence[str] = ("front_left",), rate_hz: float = 1000.0,
                   noise: SensorNoise = SensorNoise(), contact_patch_m: float = CONTACT_PATCH_M,
                   blend_m: float = 10.0, seed: int = 0, start_s: float = 0.0,
                   tyre_contact: TyreContact = "linear",
                   nonlinear: Nonlinear = LINEAR) -> SensorStream:
    """Simulate the sensor stream of a drive (module docstring).

    ``speed_kmh``: a constant, or knots ``(times_s, speeds_kmh)`` interpolated linearly.
    ``roads``/``phases``: piecewise over drive time (the first should start at 0).
    ``positions``: instrumented corners (an accelerometer and a DTPS each).
    ``tyre_contact``, ``nonlinear``: the options of :func:`model.simulate.simulate`; with
    either on, the drive is integrated by fixed-step RK4 (``integrator="rk4"``), else by the
    exact linear recursion. Tyre damping is the profile's ``c_t``. Returns a
    :class:`SensorStream` with channels in m/s2, kPa and km/h; data time starts at ``start_s``.
    """
    if not 100.0 <= rate_hz <= 10000.0:
        raise ValueError(f"rate_hz must lie in [100, 10000], got {rate_hz!r}")
    for p in positions:
        if p not in CORNERS:
            raise ValueError(f"positions: unknown corner {p!r}; known: {', '.join(CORNERS)}")
    n = int(round(duration_s * rate_hz))
    t = np.arange(n) / rate_hz
    v = (np.full(n, float(speed_kmh)) if isinstance(speed_kmh, int | float | np.number)
         else speed_profile_kmh(t, *speed_kmh))
    x = distance_from_speed(t, v)
    road = drive_road(t, x, roads, params.wheelbase_m, contact_patch_m, blend_m)

    idx = [CORNERS.index(p) for p in positions]
    acc = np.empty((len(idx), n))
    dtps = np.empty((len(idx), n))
    outputs = ([f"body_acceleration_{p}" for p in positions]
               + [f"tyre_deflection_{p}" for p in positions])
    phases = sorted(phases, key=lambda ph: ph.start_s)
    cuts = [0] + [min(n, int(round(ph.start_s * rate_hz))) for ph in phases[1:]] + [n]
    lift_off_s = dict.fromkeys(CORNERS, 0.0)  # pieces share a sample: counted twice, 1/rate_hz
    state = None  # set at the first sample: at rest on the road (q = K^-1 K_r z_r(0)), no step
    piece = int((_CHUNK_S if tyre_contact == "linear" and not nonlinear.active
                 else _NONLINEAR_CHUNK_S) * rate_hz)
    for ph, a, b in zip(phases, cuts[:-1], cuts[1:]):
        if a >= b:  # a phase that starts at or after the end of the drive
            continue
        vehicle = apply_faults(params, ph.faults)
        drop = np.array([ph.faults.tyre_pressure_drop_pct.get(p, 0.0) for p in positions])
        g_p = np.array([params.dtps_gain_kpa_per_m(params.tyre_pressure_bar * (1 - d / 100))
                        for d in drop])
        # z_u - z_r of an unloaded tyre: its static deflection F_static / k_t
        free_m = (vehicle.static_corner_load_n / vehicle.corner_array("k_t"))[idx]
        for c0 in range(a, b, piece):  # pieces share their boundary sample
            c1 = min(c0 + piece, b)
            sl = slice(c0, c1 + 1 if c1 < n else c1)
            z_r, dz_r = road.inputs(x[sl], v[sl], vehicle.wheelbase_m)
            if state is None:
                sys2 = second_order(vehicle)
                state = np.concatenate([np.linalg.solve(sys2.K, sys2.K_r @ z_r[:, 0]), np.zeros(7)])
            sim = simulate(vehicle, t[sl], z_r, dz_r, outputs=outputs, x0=state,
                           tyre_contact=tyre_contact, nonlinear=nonlinear, integrator="rk4")
            acc[:, sl] = [sim[f"body_acceleration_{p}"] for p in positions]
            deflection = np.array([sim[f"tyre_deflection_{p}"] for p in positions])
            if tyre_contact == "one-sided":  # a tyre in the air keeps its free shape
                deflection = np.minimum(deflection, free_m[:, None])
            dtps[:, sl] = -g_p[:, None] * deflection
            state = sim.x[:, -1] if c1 < n else state
            for c in CORNERS:
                lift_off_s[c] += sim.lift_off[c].time_without_contact_s

    rng = np.random.default_rng(seed)
    sd = np.sqrt(rate_hz / 2.0)
    acc = np.clip(acc + noise.accelerometer_ms2_rthz * sd * rng.standard_normal(acc.shape),
                  -noise.accelerometer_full_scale_ms2, noise.accelerometer_full_scale_ms2)
    dtps = np.clip(dtps + noise.dtps_kpa_rthz * sd * rng.standard_normal(dtps.shape),
                   -noise.dtps_full_scale_kpa, noise.dtps_full_scale_kpa)
    t_speed = np.arange(int(round(duration_s * SPEED_RATE_HZ))) / SPEED_RATE_HZ
    speed_samples_kmh = np.round(np.interp(t_speed, t, v), 1)
    channels = [Channel("speed", None, SPEED_RATE_HZ, "km/h", speed_samples_kmh)]
    for k, p in enumerate(positions):
        channels += [Channel("accelerometer", p, rate_hz, "m/s2", acc[k]),
                     Channel("tyre_pressure", p, rate_hz, "kPa", dtps[k])]
    return SensorStream(start_s=start_s, channels=tuple(channels), lift_off_s=lift_off_s)
