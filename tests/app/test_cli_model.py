"""The physics command line: machine-readable output, figures, one-line errors."""

import csv
import json
from pathlib import Path

import numpy as np
import pytest

from app.cli import main
from app.cli.study import study_rows
from app.cli.validate import read_record
from model.modal import modes, normal_modes
from model.parameters import PROFILES, ZAFIRA_2001
from model.study import bump_grid


def run_json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_model_modes_json_labels_each_column_for_what_it_is(capsys):
    """Undamped = eigenvalues of (K, M) (0.582, 1.111, 1.507, 7.76-7.88 Hz for the study's
    table); the damped modes' |lambda| / 2 pi is reported apart, under its own name."""
    out = run_json(capsys, ["model", "modes", "--json"])
    undamped = [m["frequency_hz"] for m in out["undamped_modes"]]
    assert [round(f, 3) for f in undamped[:3]] == [0.582, 1.111, 1.507]
    assert 7.76 < undamped[3] and undamped[-1] < 7.88
    assert undamped == pytest.approx([m.frequency_hz for m in normal_modes(ZAFIRA_2001)])
    damped = out["damped_modes"]
    assert [m["natural_frequency_hz"] for m in damped] == pytest.approx(
        [m.natural_frequency_hz for m in modes(ZAFIRA_2001)])
    assert {m["label"] for m in damped} >= {"heave", "pitch", "roll"}
    assert "K phi = w^2 M phi" in out["definitions"]["undamped_modes.frequency_hz"]
    assert main(["model", "modes"]) == 0
    text = capsys.readouterr().out
    assert "eigenvalues of (K, M)" in text and "|lambda|/2pi [Hz]" in text


def test_model_modes_param_override_moves_wheel_hop(capsys):
    base = run_json(capsys, ["model", "modes", "--json"])
    soft = run_json(capsys, ["model", "modes", "--json", "--param", "k_t1=100000"])
    labels = [m["label"] for m in soft["undamped_modes"]]
    assert "wheel_hop_front_left" in labels
    assert min(m["frequency_hz"] for m in soft["undamped_modes"] if "hop" in m["label"]) < min(
        m["frequency_hz"] for m in base["undamped_modes"] if "hop" in m["label"])


def test_model_profiles_lists_every_profile_with_key_numbers_and_ranges(capsys):
    out = run_json(capsys, ["model", "profiles", "--json"])
    by_name = {p["name"]: p for p in out["profiles"]}
    assert set(by_name) == set(PROFILES)
    assert [n for n, p in by_name.items() if p["default"]] == ["vauxhall-zafira-2001"]
    zafira_a = by_name["opel-zafira-a-2001"]
    assert zafira_a["key_numbers"]["wheelbase_m"] == pytest.approx(2.694)
    assert 1350 <= zafira_a["key_numbers"]["kerb_mass_kg"] <= 1500
    for name, p in by_name.items():
        body = p["key_numbers"]["undamped_body_modes_hz"]
        assert body == pytest.approx({m.label: m.frequency_hz
                                      for m in normal_modes(PROFILES[name])[:3]})
        if name != "vauxhall-zafira-2001":
            low, high = p["parameter_ranges"]["k_f"]
            assert low < PROFILES[name].k[0] < high
            assert p["design_ranges"]
    assert by_name["vauxhall-zafira-2001"]["parameter_ranges"] == {}
    assert main(["model", "profiles"]) == 0
    text = capsys.readouterr().out
    assert all(name in text for name in PROFILES) and "ranges: m_s" in text


@pytest.mark.parametrize("profile", ["opel-zafira-a-2001", "generic-light-van"])
def test_model_commands_take_every_profile(capsys, profile):
    out = run_json(capsys, ["model", "modes", "--json", "--profile", profile])
    assert out["profile"] == profile
    assert out["undamped_modes"][0]["frequency_hz"] > 0.8


@pytest.mark.slow
def test_simulate_bump_json_keys_and_plot(capsys, tmp_path):
    png = tmp_path / "bump.png"
    out = run_json(capsys, ["simulate", "bump", "--height-m", "0.1", "--length-m", "0.5",
                            "--speed-kmh", "32", "--json", "--plot", str(png)])
    for key in ("wheel_deflection_peak_m", "suspension_travel_peak_m", "lift_off"):
        assert set(out[key]) == {"front_left", "front_right", "rear_left", "rear_right"}
    assert out["body_acceleration_rms_ms2"] > out["body_acceleration_wk_rms_ms2"] > 0
    assert out["rms_window_s"] == pytest.approx(6.0, abs=0.01)
    assert out["lift_off"]["front_left"] is True
    assert png.stat().st_size > 10_000 and png.read_bytes()[:4] == b"\x89PNG"
    for where in ("comfort_cg", "comfort_seat"):
        c = out[where]
        assert c["additional_methods_required"] is (c["mtvv_ratio"] > 1.5 or c["vdv_ratio"] > 1.75
                                                    or c["crest_factor"] > 9)
        assert c["wk_vdv_ms175"] > 0
    assert out["comfort_seat"]["x_m"] == pytest.approx(ZAFIRA_2001.l1 - 1.4)


def test_simulate_bump_says_when_iso2631_wants_more_than_rms_and_where_the_seat_is(capsys):
    assert main(["simulate", "bump", "--height-m", "0.05", "--length-m", "0.5", "--speed-kmh",
                 "16", "--seat-x-m", "-0.5", "--seat-y-m", "0.37"]) == 0
    text = capsys.readouterr().out
    assert "x -0.50 m, y +0.37 m" in text
    assert "MTVV/a_w" in text and "additional methods are required" in text
    assert main(["simulate", "bump", "--height-m", "0.05", "--length-m", "0.5", "--speed-kmh",
                 "16", "--seat-x-m", "9"]) == 2
    assert "--seat-x-m" in capsys.readouterr().err


def test_frf_json_peaks_fall_with_tyre_stiffness(capsys):
    out = run_json(capsys, ["model", "frf", "--output", "tyre_deflection_front_left",
                            "--input", "front_axle", "--tyre-stiffness-scale", "1,0.8,0.65",
                            "--f-min-hz", "3", "--f-max-hz", "15", "--json"])
    peaks = [c["peak_frequency_hz"] for c in out["curves"]]
    assert peaks[0] > peaks[1] > peaks[2]
    assert [round(c["pressure_drop_pct"], 1) for c in out["curves"]] == [0.0, 28.6, 50.0]
    assert "k_t x 0.755" in out["under_inflation"] and "k_t x 0.65" in out["under_inflation"]
    assert len(out["curves"][0]["magnitude"]) == len(out["frequency_hz"])


@pytest.mark.slow
def test_study_bumps_writes_table_and_figures(tmp_path, capsys):
    assert main(["study", "bumps", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "bump_study.csv")))
    assert len(rows) == 30
    assert {r["bump"] for r in rows} == {"1", "2", "3"}
    by_reading = {(r["bump"], r["speed_kmh"], r["reading"]): r for r in rows}
    for (bump, speed, reading), r in by_reading.items():
        if reading == "text":  # peak a against peak a/2, linear tyres: twice the response
            half = by_reading[(bump, speed, "figures")]
            assert float(r["road_peak_m"]) == pytest.approx(2 * float(half["road_peak_m"]), 1e-3)
            assert float(r["seat_wk_rms_ms2"]) == pytest.approx(2 * float(half["seat_wk_rms_ms2"]))
    assert all(r["seat_additional_methods_required"] == "True" for r in rows)
    header = capsys.readouterr().out.splitlines()[0]
    assert "peak a/2 (the figures)" in header and "peak a (the text)" in header
    assert sorted({float(r["speed_kmh"]) for r in rows}) == [8, 11, 16, 24, 32]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert {"road_profiles.png", "body_displacement.png", "wheel_displacements.png",
            "wheel_deflection.png", "suspension_travel.png", "body_acceleration.png",
            "rms_body_acceleration_vs_speed.png",
            "transfer_functions_tyre_stiffness.png"} <= set(pngs)


@pytest.mark.slow
def test_study_bumps_json_holds_the_grids_rows_and_the_files(tmp_path, capsys):
    """The JSON's rows are study_rows of model.study.bump_grid run here, and the CSV's; the
    table goes nowhere on stdout but the JSON; the files it names exist."""
    assert main(["study", "bumps", "--out", str(tmp_path), "--json"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert "simulating the study grid" in captured.err
    assert out["rows"] == study_rows(bump_grid(ZAFIRA_2001))
    with open(out["table"]) as fh:
        table = list(csv.DictReader(fh))
    assert [{k: str(v) for k, v in r.items()} for r in out["rows"]] == table
    assert len(out["figures"]) == 8 and all(Path(p).stat().st_size > 0 for p in out["figures"])
    assert Path(out["transfer_functions"]).exists()


def test_validate_bump_on_a_model_made_record(tmp_path, capsys):
    from model.roads import Bump
    from model.study import simulate_bump
    from model.validation import compare
    sim = simulate_bump(ZAFIRA_2001, Bump(0.05, 0.5), 8.0,
                        outputs=("body_acceleration_front_left",))
    rec = tmp_path / "rec.csv"
    a = sim["body_acceleration_front_left"]
    with open(rec, "w") as fh:
        fh.write("time_s,acceleration_ms2\n")
        for t, v in zip(sim.t_s[::2] + 3.0, a[::2]):
            fh.write(f"{t:.4f},{v:.6f}\n")
    out = run_json(capsys, ["validate", "bump", "--record", str(rec), "--height-m", "0.05",
                            "--length-m", "0.5", "--speed-kmh", "8", "--json",
                            "--plot", str(tmp_path / "v.png")])
    assert out["correlation"] > 0.999
    assert out["rms_error_ms2"] < 0.01 * np.max(np.abs(a))
    t_meas, a_meas = read_record(rec)
    cmp = compare(t_meas, a_meas, sim.t_s, a)  # the command's own comparison, called directly
    assert out == {"rms_error_ms2": cmp.rms_error, "correlation": cmp.correlation,
                   "peak_error_ms2": cmp.peak_error, "peak_measured_ms2": cmp.peak_measured,
                   "peak_predicted_ms2": cmp.peak_predicted, "lag_s": cmp.lag_s}
    assert (tmp_path / "v.png").exists()


@pytest.mark.parametrize("argv, needle", [
    (["model", "modes", "--param", "m_s=-3"], "m_s"),
    (["model", "modes", "--profile", "nope"], "profile"),
    (["simulate", "bump", "--height-m", "-0.1", "--length-m", "0.5", "--speed-kmh", "8"],
     "--height-m"),
    (["simulate", "bump", "--height-m", "0.1", "--length-m", "0.5", "--speed-kmh", "0"], "speed"),
    (["model", "frf", "--output", "nonsense", "--input", "all"], "unknown output"),
    (["validate", "bump", "--record", "/nonexistent.csv", "--height-m", "0.05", "--length-m", "0.5",
      "--speed-kmh", "8"], "nonexistent"),
])
def test_bad_arguments_exit_nonzero_with_one_line(argv, needle, capsys):
    assert main(argv) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and needle in err and "Traceback" not in err


def test_bad_record_columns(tmp_path, capsys):
    rec = tmp_path / "r.csv"
    rec.write_text("t,a\n0,1\n")
    assert main(["validate", "bump", "--record", str(rec), "--height-m", "0.05",
                 "--length-m", "0.5", "--speed-kmh", "8"]) == 2
    assert "time_s" in capsys.readouterr().err


def test_vehicles_register_with_every_profile_and_refuse_an_unknown_one(database_url, monkeypatch,
                                                                        capsys):
    """Registration checks the profile against the catalogue (SQLite and PostgreSQL)."""
    from app.core.config import get_settings
    monkeypatch.setenv("RIDEWATCH_DATABASE_URL", database_url)
    get_settings.cache_clear()
    try:
        for i, profile in enumerate(PROFILES):
            assert main(["vehicles", "add", f"car-{i}", "--profile", profile,
                         "--node", "vib-fl:accelerometer:front_left:3.77"]) == 0
        capsys.readouterr()
        assert main(["vehicles", "list", "--json"]) == 0
        listed = [json.loads(line) for line in capsys.readouterr().out.splitlines()]
        assert sorted(v["profile"] for v in listed) == sorted(PROFILES)
        assert main(["vehicles", "add", "car-x", "--profile", "generic-lorry",
                     "--node", "vib-fl:accelerometer:front_left:3.77"]) == 2
        assert "profile: unknown profile 'generic-lorry'" in capsys.readouterr().err
    finally:
        get_settings.cache_clear()


@pytest.mark.slow
def test_simulate_bump_nonlinear_options_off_equal_the_linear_run_and_on_change_it(capsys):
    """Each option at its neutral value gives the default run's numbers exactly; each switched
    on changes them (the physics of each is tested in tests/model/test_simulate.py)."""
    bump = ["simulate", "bump", "--height-m", "0.1", "--length-m", "0.5", "--speed-kmh", "16",
            "--json", "--fs-hz", "500"]
    base = run_json(capsys, bump)
    assert base["nonlinear"]["active"] is False and base["tyre_damping_ns_per_m"] == 0.0
    for off in (["--damper-rebound-ratio", "1"], ["--bump-stop-stiffness-n-per-m", "0"],
                ["--tyre-damping-ns-per-m", "0"]):
        got = run_json(capsys, bump + off)
        assert got["suspension_travel_peak_m"] == base["suspension_travel_peak_m"]
        assert got["comfort_seat"] == base["comfort_seat"]
    travel = base["suspension_travel_peak_m"]["front_left"]
    stop = run_json(capsys, bump + ["--bump-stop-clearance-m", f"{travel / 2:.4f}",
                                    "--bump-stop-stiffness-n-per-m", "200000"])
    assert stop["nonlinear"]["active"] is True
    assert stop["suspension_travel_peak_m"]["front_left"] != pytest.approx(travel, rel=1e-3)
    for on in (["--damper-rebound-ratio", "3"], ["--tyre-damping-ns-per-m", "300"]):
        got = run_json(capsys, bump + on)
        assert got["suspension_travel_peak_m"]["front_left"] != pytest.approx(travel, rel=1e-3)
    assert main(bump + ["--damper-rebound-ratio", "9"]) == 2
    assert "--damper-rebound-ratio" in capsys.readouterr().err
