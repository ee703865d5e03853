"""Calibration (detectors.calibration) against independent references: simulated cars whose true
parameters are known (the project simulator, model.sensors, and the second simulator,
tests/support/second_sim.py, which shares none of the detectors' model), the fit itself for the
held parameters' first-order shift, and the detectors' own decisions for the re-referenced
state."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest

from app.tools.bench.calibration import off_profile_car
from detectors.calibration import (
    MIN_WINDOWS,
    CalibrationError,
    calibrate,
    held_names,
    held_sensitivity,
    prior_ranges,
    reference_shifts,
    rereference,
)
from detectors.identification import (
    BAND_HZ,
    CornerModel,
    Spectra,
    Theta,
    fit_corner,
    model_spectrum,
)
from detectors.pipeline import analyse_stream
from detectors.wheelbase import delay_speeds, wheelbase_from_speeds
from detectors.windows import ANALYSIS_RATE_HZ
from model.parameters import (
    CORNERS,
    Faults,
    VehicleParameters,
    load_profile,
)
from model.sensors import Phase, RoadSegment, simulate_drive
from tests.support import second_sim as ss
from tests.support.second_sim_stream import to_sensor_stream

PROFILE = "generic-compact-mpv"
#: The parameters the front-left nodes observe, and their model attribute.
FITTED = {"k_t1": "k_t", "c_1": "c", "k_1": "k", "m_s": "m_s"}


def true_car(seed: int) -> VehicleParameters:
    """A car registered as ``PROFILE`` that is not its nominal car: every parameter the nodes
    do not observe within the class's plausible range, the four they do 20-30 % off
    (:func:`app.tools.bench.calibration.off_profile_car`)."""
    return off_profile_car(seed, PROFILE)


def true_value(car: VehicleParameters, name: str) -> float:
    values = getattr(car, FITTED[name])
    return float(values[0] if isinstance(values, tuple) else values)


def project_drive(car: VehicleParameters, seed: int, minutes: float = 15.0):
    """Front-left nodes on a drive at 40-100 km/h over class B and C roads (model.sensors)."""
    rng = np.random.default_rng(seed + 100)
    knots_min = np.linspace(0.0, minutes, 6)
    speeds = rng.uniform(40.0, 100.0, knots_min.size)
    return simulate_drive(car, 60.0 * minutes, (60.0 * knots_min, speeds),
                          roads=(RoadSegment(0.0, "C", 2.0, seed), RoadSegment(420.0, "B", 2.2,
                                                                               seed + 1)),
                          rate_hz=500.0, seed=seed)


def second_sim_car(car: VehicleParameters) -> ss.CarParameters:
    """The car in the second simulator's own terms (its fields, its units)."""
    return ss.CarParameters(
        m_s_kg=car.m_s, I_p_kg_m2=car.I_p, I_r_kg_m2=car.I_r, l1_m=car.l1, l2_m=car.l2,
        w_f_m=car.w_f, w_r_m=car.w_r, m_u_kg=car.m_u, k_n_per_m=car.k, c_ns_per_m=car.c,
        k_t_n_per_m=car.k_t, c_t_ns_per_m=car.c_t, tyre_pressure_kpa=100 * car.tyre_pressure_bar,
        carcass_share=car.tyre_carcass_share, dtps_gain_kpa_per_mm=car.dtps_gain_kpa_per_mm)


def second_drives(cars: list[VehicleParameters], seeds: list[int], minutes: float = 15.0):
    """The cars on mixed drives of the second simulator: class C road of another coherence law,
    Hann envelopment, potholes and joints, a DTPS gain 20 % off, no payload."""
    road = ss.RoadConfig(segments=(ss.RoadSegment(iso_class="C", waviness=2.0),),
                         coherence=0.5, coherence_corner_cpm=1.0,
                         envelopment=ss.Envelopment("hann", 0.2), potholes_per_km=1.0,
                         joints_per_km=0.5)
    vehicles = [ss.VehicleConfig(seed=seed, params=second_sim_car(car),
                                 speed=ss.random_drive("rural", 60.0 * minutes,
                                                       np.random.default_rng(seed)),
                                 road=road, sensors=ss.SensorConfig(dtps_gain_factor=0.8))
                for car, seed in zip(cars, seeds)]
    chunks = list(ss.simulate_batch(vehicles, 60.0 * minutes, chunk_s=60.0))
    return [to_sensor_stream([c.vehicles[i] for c in chunks]) for i in range(len(cars))]


def front_left_results(stream, reference: VehicleParameters):
    analysis = analyse_stream(stream, reference, ride=False)
    return [r["front_left"] for r in analysis.results]


def coverage(pairs) -> tuple[int, int, list[str]]:
    """(covered, total, misses) of (car, calibration) pairs over the fitted parameters."""
    hits, misses = 0, []
    for car, cal in pairs:
        for name in FITTED:
            p = cal.parameters[name]
            low, high = p.interval
            truth = true_value(car, name)
            if low <= truth <= high:
                hits += 1
            else:
                misses.append(f"{name}: {truth:.1f} outside [{low:.1f}, {high:.1f}]")
    return hits, len(pairs) * len(FITTED), misses


@pytest.mark.slow
def test_project_simulator_cars_are_recovered_within_their_stated_intervals():
    """Six cars of the class, 20-30 % off the profile where the nodes see and anywhere within
    the class elsewhere; each calibrated from 15 minutes of driving against the nominal profile.
    Seen: 24 of 24 intervals cover the truth, while the pooled (statistical) stds alone, 0.2-2.5 %,
    would cover 1: the held parameters' allowance (5-50 %; the wheelbase split and the unsprung
    mass move k_t, k and m_s most) is what makes the stated intervals honest. The calibrated
    values are nearer the truth than the profile (mean log error 0.14 against 0.27), the damper
    within 12 % in every car, but k_t, k or m_s can end farther off than the profile was (on
    two cars of six): what the nodes cannot see bounds them."""
    reference = load_profile(PROFILE)
    pairs = []
    for seed in range(6):
        car = true_car(seed)
        cal = calibrate(front_left_results(project_drive(car, seed), reference), reference,
                        prior_ranges(PROFILE))
        pairs.append((car, cal))
    hits, total, misses = coverage(pairs)
    assert hits >= total - 2, misses
    statistical = sum(abs(math.log(cal.parameters[n].value / true_value(car, n)))
                      <= 1.96 * cal.parameters[n].statistical_std
                      for car, cal in pairs for n in FITTED)
    assert statistical < total / 2
    errors = {n: [abs(math.log(cal.parameters[n].value / true_value(car, n))) for car, cal in pairs]
              for n in FITTED}
    before = [abs(math.log(cal.parameters[n].reference / true_value(car, n)))
              for car, cal in pairs for n in FITTED]
    assert np.mean(sum(errors.values(), [])) < 0.6 * np.mean(before)
    assert max(errors["c_1"]) < 0.15  # the damper, which the held parameters move least


@pytest.mark.slow
def test_second_simulator_cars_are_recovered_within_their_stated_intervals():
    """The same with the second simulator's drives of four cars. Seen: 16 of 16 covered."""
    reference = load_profile(PROFILE)
    seeds = [40, 41, 42, 43]
    cars = [true_car(seed) for seed in seeds]
    pairs = [(car, calibrate(front_left_results(stream, reference), reference,
                             prior_ranges(PROFILE)))
             for car, stream in zip(cars, second_drives(cars, seeds))]
    hits, total, misses = coverage(pairs)
    assert hits >= total - 1, misses


@pytest.mark.slow
def test_the_pooled_std_falls_as_one_over_the_root_of_the_windows():
    """A stationary drive (60 km/h, one class C road): the pooled std of 40 windows is half
    that of the first 10 (1/sqrt(4)) within 30 %. Seen: 2.14 (k_t), 2.48 (c), 2.34 (m_s) times
    smaller; the between-window scatter tau is estimated again from each set."""
    reference = load_profile(PROFILE)
    car = true_car(7)
    stream = simulate_drive(car, 1200.0, 60.0, roads=(RoadSegment(0.0, "C", 2.0, 7),),
                            rate_hz=500.0, seed=7)
    results = [r for r in front_left_results(stream, reference) if r.usable]
    assert len(results) >= 38
    few = calibrate(results[:10], reference, min_windows=10)
    many = calibrate(results[:40], reference, min_windows=10)
    for name in ("k_t1", "c_1", "m_s"):
        ratio = few.parameters[name].statistical_std / many.parameters[name].statistical_std
        assert ratio == pytest.approx(2.0, rel=0.3), name


def test_held_sensitivity_is_the_shift_of_the_fit_itself():
    """The first-order shift F^-1 G of the fitted ratios when a held parameter is 1 % off equals
    the shift fit_corner finds on the exact spectrum of such a car (the fit's own optimiser,
    the misspecified model), within 10 % of each ratio's shift or 5 % of the largest. It is a
    linearisation: at 5 % the fit's nuisance parameters (noise levels) bend it, the m_s ratio's
    shift then 1.5 times the linear one."""
    reference = load_profile(PROFILE)
    theta = np.zeros(len(Theta))
    theta[Theta.LOG_ROAD_GD_N0_M3] = np.log(64e-6)
    theta[Theta.WAVINESS] = 2.0
    theta[Theta.LOG_DTPS_GAIN_KPA_PER_M] = np.log(300.0)
    theta[Theta.COHERENCE_SLOPE] = 1.0
    f_hz = np.arange(BAND_HZ[0], BAND_HZ[1] + 1e-9, 0.25)
    held = ("m_u1", "l1", "k_t3")
    sensitivity = held_sensitivity(CornerModel(reference, "front_left"), theta, 60.0, held,
                                   dof=1e4)
    for j, name in enumerate(held):
        truth = load_profile(PROFILE, {name: 1.01 * _attribute(reference, name)})
        spectra = Spectra(f_hz=f_hz, S_hat=np.empty(0), dof=1e4, speeds_kmh=np.array([60.0]),
                          duration_s=0.0, S_segments=np.empty(0),
                          segment_starts=np.zeros(1, int), rate_hz=ANALYSIS_RATE_HZ)
        S = model_spectrum(CornerModel(truth, "front_left"), theta, spectra)
        spectra = dataclasses.replace(spectra, S_hat=S, S_segments=S[None])
        fit = fit_corner(CornerModel(reference, "front_left"), spectra, theta)
        expected = sensitivity[:, j] * math.log(1.01)
        np.testing.assert_allclose(fit.theta[:4], expected, rtol=0.1,
                                   atol=0.05 * np.abs(expected).max(), err_msg=name)


def _attribute(params: VehicleParameters, name: str) -> float:
    return {"m_u1": params.m_u[0], "l1": params.l1, "k_t3": params.k_t[2]}[name]


def test_parameters_no_node_observes_stay_at_the_prior_with_the_class_range():
    reference = load_profile(PROFILE)
    cal = calibrate(_synthetic_results(reference, MIN_WINDOWS), reference, prior_ranges(PROFILE))
    assert set(cal.overrides()) == set(FITTED)
    for name in ("I_p", "I_r", "l1", "m_u1", "k_t2", "c_3", "k_4"):
        p = cal.parameters[name]
        assert (p.source, p.value, p.reference) == ("prior", p.reference, p.value)
        low, high = p.prior_range
        assert p.std == pytest.approx(p.value * math.log(high / low) / math.sqrt(12))
    assert held_names(reference, ["front_left"]).count("k_t1") == 0
    # the study's table states no range: its priors carry none, its fits the data's std alone
    study = load_profile()
    cal = calibrate(_synthetic_results(study, MIN_WINDOWS), study, prior_ranges(study.name))
    assert cal.parameters["I_p"].std is None
    assert cal.parameters["k_t1"].held_allowance == 0.0


def test_too_few_windows_are_refused_naming_them():
    reference = load_profile(PROFILE)
    with pytest.raises(CalibrationError) as caught:
        calibrate(_synthetic_results(reference, MIN_WINDOWS - 1), reference)
    assert caught.value.field == "windows"
    assert f"front_left {MIN_WINDOWS - 1}" in str(caught.value)


def test_a_fitted_value_outside_the_class_range_is_flagged():
    """A tyre whose stiffness is 55 % below the profile's over the span is fitted as this car's
    tyre, and flagged as outside what the class allows; at 40 % below it is not: the class's
    spread and the held parameters' allowance (18 % on k_t) cover it."""
    reference = load_profile(PROFILE)
    results = _synthetic_results(reference, MIN_WINDOWS, log_tyre=math.log(0.6))
    assert not calibrate(results, reference, prior_ranges(PROFILE)).parameters["k_t1"].outside_prior
    results = _synthetic_results(reference, MIN_WINDOWS, log_tyre=math.log(0.45))
    cal = calibrate(results, reference, prior_ranges(PROFILE))
    assert cal.parameters["k_t1"].outside_prior
    assert not cal.parameters["c_1"].outside_prior


def _synthetic_results(reference: VehicleParameters, n: int, log_tyre: float = 0.0):
    """n usable front-left identifications scattered about theta (k_t at ``log_tyre``)."""
    from detectors.identification import CornerIdentification
    rng = np.random.default_rng(3)
    theta0 = np.zeros(len(Theta))
    theta0[Theta.LOG_TYRE_STIFFNESS_RATIO] = log_tyre
    theta0[Theta.LOG_ROAD_GD_N0_M3] = np.log(64e-6)
    theta0[Theta.WAVINESS] = 2.0
    theta0[Theta.LOG_DTPS_GAIN_KPA_PER_M] = np.log(300.0)
    theta0[Theta.COHERENCE_SLOPE] = 1.0
    cov = np.diag(np.full(len(Theta), 0.03**2))
    return [CornerIdentification(position="front_left", start_s=30.0 * k, end_s=30.0 * (k + 1),
                                 usable=True, reason="ok", mean_speed_kmh=60.0,
                                 theta=tuple(theta0 + rng.normal(0, 0.03, len(Theta))),
                                 covariance=tuple(map(tuple, cov)))
            for k in range(n)]


@pytest.mark.slow
def test_rereferencing_leaves_every_decision_as_it_was():
    """A car drives 14 minutes healthy (the baseline learns on the nominal profile), is
    calibrated from them and its state re-referenced, then a front-left tyre loses 35 %: the
    analysis on the calibrated parameters from the re-referenced state opens the same fault at
    the same window with the same size as the analysis on the profile that never calibrated,
    and its baseline's levels are the old ones moved by the calibration."""
    reference = load_profile(PROFILE)
    car = true_car(11)
    phases = (Phase(0.0), Phase(900.0, Faults(tyre_pressure_drop_pct={"front_left": 35.0})))
    stream = simulate_drive(car, 1200.0, 70.0, roads=(RoadSegment(0.0, "C", 2.0, 11),),
                            phases=phases, rate_hz=500.0, seed=11)
    first = analyse_stream(stream.part(0.0, 840.0), reference, ride=False)
    assert first.state.baseline.ready
    cal = calibrate([r["front_left"] for r in first.results], reference, prior_ranges(PROFILE))
    calibrated = cal.apply(reference)
    rest = stream.part(840.0, 1200.0)
    plain = analyse_stream(rest, reference, first.state, first.warm_start, ride=False)
    moved = rereference(first.state, cal.shifts())
    for key, chain in first.state.chains.items():  # every deviation from the baseline kept
        if not chain.recent:  # a chain with its fault open keeps no scan windows
            continue
        position, name = key.split("/")
        old, new = (state.baseline.levels[position][name].log_ratio
                    for state in (first.state, moved))
        recent = [(sum(r[1] * r[2] for r in c.recent[-n:]) / sum(r[1] for r in c.recent[-n:]))
                  for c in (chain, moved.chains[key]) for n in (1, len(chain.recent))]
        assert recent[0] - old == pytest.approx(recent[2] - new, abs=1e-12)
        assert recent[1] - old == pytest.approx(recent[3] - new, abs=1e-12)
        assert chain.tails  # the onset tests' tails move as the windows do
        for (_, _, x), (_, _, x_moved) in zip(chain.tails, moved.chains[key].tails, strict=True):
            assert x - old == pytest.approx(x_moved - new, abs=1e-12)
    after = analyse_stream(rest, calibrated, moved, first.warm_start, ride=False)
    opened = [[(f.kind, f.detected_at_s) for s in a.steps for f in s.opened]
              for a in (plain, after)]
    assert opened[0] == opened[1] and opened[0][0][0] == "tyre_under_inflation"
    sizes = [a.state.open_faults[0].estimate["pressure_drop_pct"] for a in (plain, after)]
    assert sizes[1] == pytest.approx(sizes[0], abs=0.3)
    shift = cal.shifts()["front_left"]["tyre_stiffness"]
    assert shift != 0.0
    assert (moved.baseline.levels["front_left"]["tyre_stiffness"].log_ratio
            == pytest.approx(first.state.baseline.levels["front_left"]["tyre_stiffness"].log_ratio
                             - shift))
    assert calibrated.k_t[0] == pytest.approx(cal.parameters["k_t1"].value)
    assert calibrated.k_t[1:] == reference.k_t[1:] and calibrated.I_p == reference.I_p
    # retiring the calibration moves the state back: there and back is the state as it was
    # (to rounding: each log ratio is shifted and shifted back, 1e-12 of values of order 1)
    back = rereference(moved, reference_shifts(calibrated, reference))
    flat = [_numbers(state.to_dict()) for state in (first.state, back)]
    assert len(flat[0]) == len(flat[1]) > 100
    assert np.allclose(flat[1], flat[0], rtol=1e-12, atol=1e-12)


def _numbers(tree) -> list[float]:
    """Every number of a JSON-like tree, in order."""
    if isinstance(tree, dict):
        return [x for k in sorted(tree) for x in _numbers(tree[k])]
    if isinstance(tree, list | tuple):
        return [x for v in tree for x in _numbers(v)]
    return [float(tree)] if isinstance(tree, int | float) and not isinstance(tree, bool) else []


def test_calibrations_apply_per_corner_and_scalar():
    reference = load_profile(PROFILE)
    cal = calibrate(_synthetic_results(reference, MIN_WINDOWS), reference, prior_ranges(PROFILE))
    applied = cal.apply(reference)
    for name in FITTED:
        assert true_value(applied, name) == pytest.approx(cal.parameters[name].value)
    assert applied.m_u == reference.m_u and applied.k_t[1:] == reference.k_t[1:]
    assert set(cal.shifts()) == {"front_left"} and set(CORNERS) > set(cal.positions)


def test_reference_shifts_are_the_calibrations_own_and_antisymmetric():
    """The shifts between two references (what retiring a calibration moves the state by) are,
    from the profile to the calibrated car, the calibration's own (a second route: the fitted
    values' log ratios), zero at the corners it did not fit, and reversed going back."""
    reference = load_profile(PROFILE)
    cal = calibrate(_synthetic_results(reference, MIN_WINDOWS), reference, prior_ranges(PROFILE))
    there = reference_shifts(reference, cal.apply(reference))
    back = reference_shifts(cal.apply(reference), reference)
    assert set(there) == set(CORNERS)
    for position, by_name in there.items():
        for name, d in by_name.items():
            assert d == pytest.approx(cal.shifts().get(position, {}).get(name, 0.0), abs=1e-12)
            assert back[position][name] == pytest.approx(-d, abs=1e-12)
    assert there["front_left"]["tyre_stiffness"] != 0.0


def test_a_wheel_hop_above_15_hz_is_found_where_the_quarter_car_puts_it():
    """A generic car with a stiff tyre (k_t twice the class's) hops above 15 Hz, where the
    peak search once ran off its grid: the peak lies within 10 % of the wheel's frequency on a
    fixed body, sqrt((k + k_t) / m_u) / 2 pi (16.2 Hz)."""
    from detectors.identification import corner_peaks
    params = load_profile(PROFILE, {"k_t1": 420_000.0})
    on_fixed_body = math.sqrt((params.k[0] + params.k_t[0]) / params.m_u[0]) / (2 * math.pi)
    assert on_fixed_body > 15.0
    frequency_hz, _, _ = corner_peaks(params, "front_left")["wheel_hop"]
    assert frequency_hz == pytest.approx(on_fixed_body, rel=0.1)


def test_corners_are_fitted_each_and_the_sprung_mass_pooled_over_them():
    """Windows at the front left (30) and rear right (25): each corner's k_t, c, k are its
    own windows' pool, m_s pools all 55, a corner with fewer than the minimum (front right, 5)
    stays at the prior, and neither fitted corner's parameters are held for the other."""
    reference = load_profile(PROFILE)
    results = (_synthetic_results(reference, 30)
               + [dataclasses.replace(r, position="rear_right")
                  for r in _synthetic_results(reference, 25, log_tyre=math.log(1.2))]
               + [dataclasses.replace(r, position="front_right")
                  for r in _synthetic_results(reference, 5)])
    cal = calibrate(results, reference, prior_ranges(PROFILE))
    assert cal.positions == ("front_left", "rear_right") and cal.windows == 55
    assert cal.parameters["k_t4"].value == pytest.approx(1.2 * reference.k_t[3], rel=0.03)
    assert cal.parameters["k_t1"].value == pytest.approx(reference.k_t[0], rel=0.03)
    assert cal.parameters["k_t2"].source == "prior" and cal.parameters["m_s"].n_windows == 55
    assert set(cal.shifts()) == {"front_left", "rear_right"}
    held = held_names(reference, cal.positions)
    assert not {"k_t1", "c_1", "k_1", "k_t4", "c_4", "k_4", "m_s"} & set(held)
    assert {"k_t2", "m_u1", "m_u4", "I_p", "l1"} <= set(held)


@pytest.mark.slow
def test_the_wheelbase_is_read_from_the_rear_wheels_delay_on_both_simulators():
    """Cars anywhere within the compact-MPV class, read against its nominal car (wheelbase
    2.70 m), on 10-minute drives of each simulator: the wheelbase their rear wheels' delay
    shows is within 3 % of the truth and its stated 95 % interval covers it; the nominal
    wheelbase lies outside the interval for the car 9 % shorter and inside for those within
    1 %. Seen: errors -1.3 to +1.1 %; the second simulator's car 44, whose delay fits mostly
    fell in other phase wraps, gives none (7 of 16 windows plausible) rather than a wrong
    one."""
    reference, ranges = load_profile(PROFILE), prior_ranges(PROFILE)
    project_seeds, second_seeds = [3, 7], [44, 45, 46]
    cars = {seed: true_car(seed) for seed in project_seeds + second_seeds}
    streams = {seed: project_drive(cars[seed], seed, 10.0) for seed in project_seeds}
    streams.update(zip(second_seeds, second_drives([cars[s] for s in second_seeds],
                                                   second_seeds, 10.0)))
    found = {}
    for seed, stream in streams.items():
        est = wheelbase_from_speeds(delay_speeds(stream, reference), reference, ranges)
        truth = cars[seed].l1 + cars[seed].l2
        if est is None:
            found[seed] = None
            continue
        low, high = est.interval_m
        found[seed] = round(100 * (est.value_m / truth - 1), 2)
        assert low <= truth <= high and abs(est.value_m / truth - 1) < 0.03, (seed, est, truth)
        off = abs(truth / est.reference_m - 1)
        if off > 0.08 or off < 0.01:
            assert est.reference_outside == (off > 0.08), (seed, est, truth)
    assert found[44] is None and sum(v is not None for v in found.values()) == 4, found
