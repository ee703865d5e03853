"""The statistical scenario benchmark's arithmetic: Wilson and Garwood intervals against their
closed forms, and the table's counts, percentiles and rates from known outcomes."""

from __future__ import annotations

import numpy as np
import pytest
import scipy.stats

from app.tools.bench.statistics import (
    CASES,
    SECOND_SIM_KIND,
    Outcome,
    garwood_upper,
    report,
    table,
    wilson,
)
from detectors.vocabulary import FAULT_PARAMETERS
from tests.support import second_sim


def test_wilson_interval_matches_its_closed_form():
    """(p + z^2/2n -+ z sqrt(p(1-p)/n + z^2/4n^2)) / (1 + z^2/n); at k = 0 the upper end is
    z^2 / (n + z^2) (0.161 for 20 runs)."""
    z = scipy.stats.norm.ppf(0.975)
    for k, n in [(0, 20), (19, 20), (20, 20), (7, 13)]:
        p = k / n
        centre = (p + z**2 / (2 * n)) / (1 + z**2 / n)
        half = z * np.sqrt(p * (1 - p) / n + z**2 / (4 * n**2)) / (1 + z**2 / n)
        assert wilson(k, n) == pytest.approx((centre - half, centre + half), abs=1e-12)
    assert wilson(0, 20)[1] == pytest.approx(z**2 / (20 + z**2))


def test_garwood_upper_bound_is_the_exact_poisson_one():
    """No event in T hours: -ln(0.025) / T = 3.689 / T; and P(N <= k | upper bound) = 0.025."""
    assert garwood_upper(0, 100.0) == pytest.approx(-np.log(0.025) / 100.0)
    upper = garwood_upper(3, 50.0)
    assert scipy.stats.poisson.cdf(3, upper * 50.0) == pytest.approx(0.025)


def test_table_counts_rates_and_percentiles():
    case = CASES[1]  # tyre -20 %, target 3 min
    minutes = [1.0, 2.0, 2.5, 4.0, None]
    outcomes = [Outcome("second", case.name, m, None if m is None else 1.5, 0, 0.2)
                for m in minutes]
    outcomes += [Outcome("second", None, None, None, 1, 1.0),
                 Outcome("second", None, None, None, 0, 1.0)]
    row = table(outcomes)["second"]
    r = row["faults"][case.name]
    assert (r["runs"], r["detected"], r["within_target"]) == (5, 4, 3)
    assert r["rate_within_ci95"] == wilson(3, 5)
    assert r["median_min"] == pytest.approx(2.25)
    assert r["p95_min"] == pytest.approx(np.percentile([1, 2, 2.5, 4], 95))
    assert (row["false_alarms"], row["healthy_false_alarms"]) == (1, 1)
    assert row["monitored_vehicle_hours"] == pytest.approx(3.0)
    assert row["false_alarms_per_1000_h"] == pytest.approx(1000 / 3.0)


def test_the_monitored_windows_tails_are_summed_and_reported_against_a_gaussians():
    """Two vehicles' tail counts add up; the report gives them beside a Gaussian's expectation
    for as many windows (n Phi(-4), n Phi(-5))."""
    tails = [{"windows": 3000, "stated_below_4": 2, "stated_below_5": 1,
              "widened_below_4": 1, "widened_below_5": 0},
             {"windows": 2000, "stated_below_4": 1, "stated_below_5": 0,
              "widened_below_4": 0, "widened_below_5": 0}]
    outcomes = [Outcome("second", None, None, None, 0, 1.0, t) for t in tails]
    figures = {"simulators": table(outcomes), "runs_per_case": 0, "seed": 1, "wall_s": 60.0}
    summed = figures["simulators"]["second"]["monitored_tyre_z_tails"]
    assert summed == {"windows": 5000, "stated_below_4": 3, "stated_below_5": 1,
                      "widened_below_4": 1, "widened_below_5": 0}
    expected = f"{5000 * scipy.stats.norm.cdf(-4):.2g} and {5000 * scipy.stats.norm.cdf(-5):.2g}"
    assert ("on the stated std 3 and 1, widened by the misfit (tested) 1 and 0 (a Gaussian's: "
            f"{expected})") in report(figures)


def test_every_fault_parameter_has_its_kind_in_the_second_simulator():
    """The translation into the second simulator's names covers its kinds and the table's
    parameters, one to one."""
    assert list(SECOND_SIM_KIND) == list(FAULT_PARAMETERS)
    assert sorted(SECOND_SIM_KIND.values()) == sorted(second_sim.FAULT_KINDS)
    assert {case.parameter for case in CASES} == set(FAULT_PARAMETERS)


def test_the_bench_finds_the_second_simulator_of_its_source_checkout():
    """The bench lives in app/tools/bench; the simulator it drives is the checkout's own
    tests/support/second_sim.py, wherever the package sits inside the checkout."""
    from app.tools.bench.statistics import second_sim_modules
    simulator, adapter = second_sim_modules()
    assert simulator is second_sim
    assert adapter.__name__ == "tests.support.second_sim_stream"


def test_the_statistical_bench_takes_its_first_seed_from_the_command_line(capsys):
    """`ridewatch bench scenarios --statistical --seed N` reports from seed N (a fresh set of
    seeds for a report after development); without --seed from 10 000."""
    from app.cli.bench import run_bench
    for seed, expected in ((20_000, 20_000), (None, 10_000)):
        sizes = {} if seed is None else {"seed": seed}
        figures = run_bench("scenarios", statistical=True, runs=0, hours=0.0,
                            simulators="project", **sizes)
        assert figures["seed"] == expected and figures["simulators"] == {}
    capsys.readouterr()
