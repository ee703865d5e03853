"""The physics command line: machine-readable output, figures, one-line errors."""

import csv
import json

import numpy as np
import pytest

from app.cli import main
from model.modal import modes
from model.parameters import ZAFIRA_2001


def run_json(capsys, argv):
    assert main(argv) == 0
    return json.loads(capsys.readouterr().out)


def test_model_modes_json_sorted_and_equal_to_the_library(capsys):
    out = run_json(capsys, ["model", "modes", "--json"])
    freqs = [m["undamped_frequency_hz"] for m in out["modes"]]
    assert freqs == sorted(freqs)
    assert {m["label"] for m in out["modes"]} >= {"heave", "pitch", "roll"}
    assert freqs == pytest.approx([m.undamped_frequency_hz for m in modes(ZAFIRA_2001)])


def test_model_modes_param_override_moves_wheel_hop(capsys):
    base = run_json(capsys, ["model", "modes", "--json"])
    soft = run_json(capsys, ["model", "modes", "--json", "--param", "k_t1=100000"])
    labels = [m["label"] for m in soft["modes"]]
    assert "wheel_hop_front_left" in labels
    assert min(m["undamped_frequency_hz"] for m in soft["modes"] if "hop" in m["label"]) < min(
        m["undamped_frequency_hz"] for m in base["modes"] if "hop" in m["label"])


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


def test_frf_json_peaks_fall_with_tyre_stiffness(capsys):
    out = run_json(capsys, ["model", "frf", "--output", "tyre_deflection_front_left", "--input", "front_axle",
                            "--tyre-stiffness-scale", "1,0.8,0.65", "--f-min-hz", "3",
                            "--f-max-hz", "15", "--json"])
    peaks = [c["peak_frequency_hz"] for c in out["curves"]]
    assert peaks[0] > peaks[1] > peaks[2]
    assert len(out["curves"][0]["magnitude"]) == len(out["frequency_hz"])


@pytest.mark.slow
def test_study_bumps_writes_table_and_figures(tmp_path, capsys):
    assert main(["study", "bumps", "--out", str(tmp_path)]) == 0
    rows = list(csv.DictReader(open(tmp_path / "bump_study.csv")))
    assert len(rows) == 15
    assert {r["bump"] for r in rows} == {"1", "2", "3"}
    assert sorted({float(r["speed_kmh"]) for r in rows}) == [8, 11, 16, 24, 32]
    pngs = sorted(p.name for p in tmp_path.glob("*.png"))
    assert {"road_profiles.png", "body_displacement.png", "wheel_displacements.png",
            "wheel_deflection.png", "suspension_travel.png", "body_acceleration.png",
            "rms_body_acceleration_vs_speed.png", "transfer_functions_tyre_stiffness.png"} <= set(pngs)


def test_validate_bump_on_a_model_made_record(tmp_path, capsys):
    from model.roads import Bump
    from model.study import simulate_bump
    sim = simulate_bump(ZAFIRA_2001, Bump(0.05, 0.5), 8.0, outputs=("body_acceleration_front_left",))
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
