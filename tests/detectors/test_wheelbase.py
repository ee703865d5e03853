"""A class-profile car learning its wheelbase before its baseline (detectors.wheelbase), against
independent references: the simulators' own wheelbase (the truth), the same drive analysed
without the learning (the moving time and readiness it must not change), and the rules of who
learns."""

from __future__ import annotations

import dataclasses
import json

import numpy as np
import pytest

from detectors.baseline import BASELINE_MIN_WINDOWS
from detectors.calibration import prior_ranges
from detectors.decision import DetectorState
from detectors.pipeline import analyse_stream
from detectors.wheelbase import (
    LEARN_WINDOWS,
    LEARNED,
    LEARNING,
    NOT_SHOWN,
    WheelbaseEstimate,
    WheelbaseLearning,
    in_force,
    learning_band_m,
    wheelbase_m,
    with_wheelbase,
)
from model.parameters import load_profile
from model.sensors import RoadSegment, simulate_drive
from tests.detectors.test_calibration import second_drives, true_car

PROFILE = "generic-compact-mpv"


def test_only_a_class_profile_car_without_a_registered_wheelbase_learns_it():
    generic, ranges = load_profile(PROFILE), prior_ranges(PROFILE)
    low, high = learning_band_m(PROFILE, generic, ())
    assert (low, high) == pytest.approx((ranges["l1"][0] + ranges["l2"][0],
                                         ranges["l1"][1] + ranges["l2"][1]))
    assert low < wheelbase_m(generic) < high
    assert learning_band_m(PROFILE, generic, ("k_t1", "m_s")) == (low, high)
    assert learning_band_m(PROFILE, generic, ("l1",)) is None  # registered: the registration's
    assert learning_band_m(PROFILE, generic, ("l2",)) is None
    for stated in ("vauxhall-zafira-2001", "opel-zafira-a-2001"):  # the study's, a data sheet's
        assert learning_band_m(stated, load_profile(stated), ()) is None, stated
    assert prior_ranges("opel-zafira-a-2001")["l1"]  # its axle split is a range, not its length
    for profile in ("generic-small-car", "generic-suv", "generic-light-van"):
        assert learning_band_m(profile, load_profile(profile), ()) is not None, profile


@pytest.mark.parametrize("factor", [0.93, 1.05, 1.08])
def test_a_learned_wheelbase_applies_keeping_the_split(factor):
    generic = load_profile(PROFILE)
    learned = WheelbaseLearning(status=LEARNED, windows=6, estimate=WheelbaseEstimate(
        factor * wheelbase_m(generic), 0.05, wheelbase_m(generic), 6, 6))
    once = learned.apply(generic)
    assert wheelbase_m(once) == pytest.approx(factor * wheelbase_m(generic), rel=1e-12)
    assert once.l1 / once.l2 == pytest.approx(generic.l1 / generic.l2, rel=1e-12)
    assert dataclasses.replace(once, l1=generic.l1, l2=generic.l2) == generic  # nothing else
    assert in_force(generic, learned, (2.0, 3.5)) == once
    assert in_force(generic, learned, None) == generic  # registered since: the registration's
    assert WheelbaseLearning().apply(generic) == generic  # still learning: the profile's


def test_the_learning_is_stored_and_older_states_keep_the_wheelbase_they_had():
    learned = DetectorState(wheelbase=WheelbaseLearning(
        status=LEARNED, log_ratios=(0.01, 0.02), log_stds=(0.003, 0.004), refitted=3, windows=2,
        estimate=WheelbaseEstimate(2.73, 0.06, 2.7, 2, 3), learned_s=300.0))
    assert DetectorState.from_dict(learned.to_dict()) == learned
    assert DetectorState.from_dict(json.loads(json.dumps(learned.to_dict()))) == learned
    stored = DetectorState().to_dict()
    del stored["wheelbase"]  # a state stored before detector version 12
    assert DetectorState.from_dict(stored).wheelbase.status == LEARNING
    stored["baseline"]["status"] = "ready"
    assert DetectorState.from_dict(stored).wheelbase.status == NOT_SHOWN


def _drive(car, seed: int, minutes: float):
    """Front-left nodes at 200 Hz on a drive at 40-90 km/h over a class C road (model.sensors)."""
    rng = np.random.default_rng(seed)
    knots_min = np.linspace(0.0, minutes, 5)
    return simulate_drive(car, 60.0 * minutes, (60.0 * knots_min,
                                                rng.uniform(40.0, 90.0, knots_min.size)),
                          roads=(RoadSegment(0.0, "C", 2.0, seed),), rate_hz=200.0, seed=seed)


@pytest.fixture(scope="module")
def longer_car_drive():
    """(stream, its analysis without the learning) of the class's nominal car with a wheelbase
    8 % longer on an 11-minute drive (:func:`_drive`)."""
    generic = load_profile(PROFILE)
    stream = _drive(with_wheelbase(generic, 1.08 * wheelbase_m(generic)), 31, 11.0)
    return stream, analyse_stream(stream, generic, ride=False)


def test_a_car_learns_its_wheelbase_first_and_its_baseline_against_it(longer_car_drive):
    """The class's nominal car with a wheelbase 8 % longer, registered as the nominal one: the
    learned wheelbase is within 2.5 % of the truth (the allowance for what the fit holds is
    2.1 % at 1 std, the held parameters' 1.5 % with the speed channel's) and its 95 % interval
    covers it; the baseline keeps every moving second, learns only from the windows after it,
    and is ready when the same drive analysed without the learning is (its 10 minutes, not the
    windows, decide). A car whose wheelbase is registered learns nothing."""
    generic = load_profile(PROFILE)
    car = with_wheelbase(generic, 1.08 * wheelbase_m(generic))
    stream, held = longer_car_drive
    band = learning_band_m(PROFILE, generic, ())
    learning = analyse_stream(stream, generic, ride=False, wheelbase_band_m=band)
    wheelbase = learning.state.wheelbase
    truth = wheelbase_m(car)
    assert wheelbase.status == LEARNED and wheelbase.windows >= LEARN_WINDOWS
    estimate = wheelbase.estimate
    assert estimate.windows >= LEARN_WINDOWS
    low, high = estimate.interval_m
    assert abs(estimate.value_m / truth - 1) < 0.025 and low <= truth <= high, estimate
    assert estimate.reference_m == pytest.approx(wheelbase_m(generic))
    baseline = learning.state.baseline
    usable_after = sum(r.usable for w, results in zip(learning.windows, learning.results)
                       for r in results.values()
                       if wheelbase.learned_s <= w.start_s and w.end_s <= baseline.ready_s)
    assert baseline.ready and baseline.windows == usable_after >= BASELINE_MIN_WINDOWS
    assert baseline.started_s >= wheelbase.learned_s
    assert baseline.progress_s == held.state.baseline.progress_s
    assert baseline.ready_s == held.state.baseline.ready_s
    assert held.state.wheelbase == WheelbaseLearning()  # no band: never touched


@pytest.mark.slow
def test_cars_of_the_class_learn_their_wheelbase_on_the_second_simulator():
    """Cars anywhere within the compact-MPV class on 16-minute drives of the second simulator
    (another coherence law, envelopment, potholes, a DTPS gain 20 % off), registered as the
    nominal car: a learned wheelbase is within 3 % of the car's and its interval covers it, or
    none is learned and the profile's stays (``not_shown``), never a wrong one; the baseline is
    ready, learned from the windows after the wheelbase alone.
    Seen: all four learned after 2-2.5 minutes of windows, within -1.8 to +0.2 % (car 44, 8 %
    shorter than the nominal car, whose delay fits fall mostly in other phase wraps later in
    the drive, -0.4 %), their baselines ready at 10.5 minutes."""
    generic, seeds = load_profile(PROFILE), [44, 45, 46, 47]
    cars = [true_car(seed) for seed in seeds]
    band = learning_band_m(PROFILE, generic, ())
    outcome = {}
    for seed, car, stream in zip(seeds, cars, second_drives(cars, seeds, 16.0)):
        analysis = analyse_stream(stream, generic, ride=False, wheelbase_band_m=band)
        wheelbase, baseline = analysis.state.wheelbase, analysis.state.baseline
        truth = wheelbase_m(car)
        assert baseline.ready, seed
        if wheelbase.status == NOT_SHOWN:
            outcome[seed] = None
            continue
        assert wheelbase.status == LEARNED, (seed, wheelbase)
        low, high = wheelbase.estimate.interval_m
        error = wheelbase.estimate.value_m / truth - 1
        outcome[seed] = round(100 * error, 2)
        assert abs(error) < 0.03 and low <= truth <= high, (seed, truth)
        assert baseline.started_s >= wheelbase.learned_s, seed  # learned against it alone
    assert sum(v is not None for v in outcome.values()) >= 3, outcome


def test_a_wheelbase_the_data_do_not_show_before_the_baseline_leaves_the_registered_one(
        longer_car_drive):
    """The drive above with a plausible band that excludes the car's wheelbase (every fit read
    as another phase wrap): nothing is learned, the baseline is the one the drive makes without
    the learning (the same samples and levels) and the wheelbase stays the registered one
    (``not_shown``), also when a registration dropped later brings the learning back over a
    ready baseline."""
    generic = load_profile(PROFILE)
    stream, held = longer_car_drive
    narrow = (0.99 * wheelbase_m(generic), 1.01 * wheelbase_m(generic))
    shown_none = analyse_stream(stream, generic, ride=False, wheelbase_band_m=narrow)
    assert shown_none.state.wheelbase.status == NOT_SHOWN
    assert shown_none.state.wheelbase.log_ratios == () and shown_none.state.wheelbase.refitted > 0
    assert shown_none.state.baseline == held.state.baseline
    assert in_force(generic, shown_none.state.wheelbase, narrow) == generic
    band = learning_band_m(PROFILE, generic, ())
    later = analyse_stream(stream.part(600.0, 660.0), generic, held.state, held.warm_start,
                           ride=False, wheelbase_band_m=band)
    assert later.state.wheelbase.status == NOT_SHOWN and later.state.wheelbase.refitted == 0
    assert later.state.baseline.levels == held.state.baseline.levels


def test_a_late_batch_teaches_no_wheelbase():
    generic = load_profile(PROFILE)
    stream = _drive(with_wheelbase(generic, 1.08 * wheelbase_m(generic)), 31, 5.0)
    band = learning_band_m(PROFILE, generic, ())
    late = analyse_stream(stream, generic, ride=False, wheelbase_band_m=band,
                          learn_wheelbase=False)
    assert late.state.wheelbase == WheelbaseLearning()
    assert late.state.baseline == analyse_stream(stream, generic, ride=False).state.baseline
