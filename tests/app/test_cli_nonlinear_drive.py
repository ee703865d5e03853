"""The nonlinear options of `simulate drive` and `study bumps`: the samples a running service
stores (SQLite and PostgreSQL, uvicorn on loopback) are the nonlinear car's, the study grid's
rows are the nonlinear crossings', and values out of range are refused naming the option."""

from __future__ import annotations

import dataclasses
import io
import json

import httpx
import numpy as np
import pyarrow.compute as pc
import pyarrow.parquet as pq
import pytest
from ingest_helpers import ADMIN, ADMIN_TOKEN

from app.cli import main
from app.cli.study import study_rows
from app.main import create_app
from app.tools.demo import LoopbackServer
from app.tools.gateway_sim import DriveSpec, simulate
from model.parameters import ZAFIRA_2001
from model.roads import STUDY_BUMPS
from model.simulate import LINEAR, Nonlinear
from model.study import GridPoint, bump_metrics, simulate_bump

START = "2026-12-12T10:00:00Z"
OPTIONS = ["--tyre-contact", "one-sided", "--damper-rebound-ratio", "3",
           "--bump-stop-clearance-m", "0.02", "--bump-stop-stiffness-n-per-m", "200000",
           "--tyre-damping-ns-per-m", "300"]
#: The same options as the model takes them.
NONLINEAR = Nonlinear(damper_rebound_ratio=3.0, bump_stop_clearance_m=0.02,
                      bump_stop_stiffness_n_per_m=2e5)


def _stored(base_url: str, vehicle_id: str, node_id: str) -> np.ndarray:
    """A node's samples as the service stores them, in time order (the export API, Parquet)."""
    response = httpx.get(f"{base_url}/api/v1/vehicles/{vehicle_id}/samples", headers=ADMIN,
                         params={"from": START, "to": "2026-12-12T11:00:00Z",
                                 "format": "parquet"})
    assert response.status_code == 200, response.text
    table = pq.read_table(io.BytesIO(response.content))
    rows = table.filter(pc.equal(table["node_id"], node_id)).sort_by("timestamp")
    return rows["value"].to_numpy().astype(np.float32)


@pytest.mark.slow
def test_simulate_drive_uploads_the_nonlinear_cars_samples(cli, settings):
    """15 s on a class E road at 80 km/h with every option on: what the service stores is the
    gateway simulator's stream of that car sample for sample, not the linear car's; the JSON
    states the options and how long each tyre was off the road."""
    with LoopbackServer(create_app(settings)) as server:
        status, out, err = cli("simulate", "drive", "--url", server.url, "--register",
                               ADMIN_TOKEN, "--vehicle-id", "sim-nl-1", "--minutes", "0.25",
                               "--rate-hz", "200", "--road-class", "E", "--speed-kmh", "80",
                               "--start", START, "--json", *OPTIONS)
        assert status == 0, err
        stored = {node: _stored(server.url, "sim-nl-1", node) for node in ("vib-fl", "dtps-fl")}
    drive = json.loads(out)
    assert drive["stored"] == 2
    assert drive["tyre_contact"] == "one-sided" and drive["tyre_damping_ns_per_m"] == 300.0
    assert drive["nonlinear"] == {"damper_rebound_ratio": 3.0, "bump_stop_clearance_m": 0.02,
                                  "bump_stop_stiffness_n_per_m": 2e5, "active": True}
    spec = DriveSpec(minutes=0.25, speed_knots=((0.0, 80.0),), roads=((0.0, "E", 2.0),),
                     rate_hz=200.0, tyre_contact="one-sided", nonlinear=NONLINEAR,
                     tyre_damping_ns_per_m=300.0)
    car = simulate(spec)
    linear = simulate(dataclasses.replace(spec, tyre_contact="linear", nonlinear=LINEAR,
                                          tyre_damping_ns_per_m=None))
    assert drive["lift_off_s"] == dict(car.lift_off_s) and car.lift_off_s["front_left"] > 0
    for node, sensor in (("vib-fl", "accelerometer"), ("dtps-fl", "tyre_pressure")):
        sent = car.channel(sensor, "front_left").samples.astype(np.float32)
        np.testing.assert_array_equal(stored[node], sent)
        assert np.abs(stored[node] - linear.channel(sensor, "front_left").samples).max() > 0.1


@pytest.mark.slow
def test_study_bumps_simulates_the_grid_with_the_nonlinear_options(tmp_path, capsys):
    """The JSON states the options; a cell's row is that crossing simulated with them (RK4,
    model.study.bump_grid), and differs from the linear car's."""
    assert main(["study", "bumps", "--out", str(tmp_path), "--json", "--damper-rebound-ratio",
                 "3", "--bump-stop-clearance-m", "0.02", "--bump-stop-stiffness-n-per-m",
                 "200000"]) == 0
    captured = capsys.readouterr()
    out = json.loads(captured.out)
    assert out["nonlinear"]["active"] is True and out["tyre_contact"] == "linear"
    assert "nonlinear options" in captured.err
    row = next(r for r in out["rows"]
               if (r["bump"], r["speed_kmh"], r["reading"]) == (3, 32.0, "figures"))
    bump = dataclasses.replace(STUDY_BUMPS[3], shape="paper")
    cells = {}
    for name, nonlinear in (("nonlinear", NONLINEAR), ("linear", LINEAR)):
        sim = simulate_bump(ZAFIRA_2001, bump, 32.0, nonlinear=nonlinear, integrator="rk4")
        [cells[name]] = study_rows([GridPoint(3, bump, 32.0, sim, bump_metrics(sim))])
    assert row == cells["nonlinear"]
    assert row["suspension_travel_peak_front_left_m"] != pytest.approx(
        cells["linear"]["suspension_travel_peak_front_left_m"], rel=1e-3)


@pytest.mark.parametrize("argv, option", [
    (["simulate", "drive", "--register", "x", "--damper-rebound-ratio", "9"],
     "--damper-rebound-ratio"),
    (["simulate", "drive", "--register", "x", "--tyre-contact", "sideways"], "--tyre-contact"),
    (["simulate", "drive", "--register", "x", "--bump-stop-stiffness-n-per-m", "-1"],
     "--bump-stop-stiffness-n-per-m"),
    (["study", "bumps", "--tyre-damping-ns-per-m", "1e6"], "--tyre-damping-ns-per-m"),
    (["study", "bumps", "--bump-stop-clearance-m", "2"], "--bump-stop-clearance-m"),
])
def test_nonlinear_options_out_of_range_are_refused_naming_the_option(argv, option, capsys):
    assert main(argv) == 2
    assert f"argument {option}" in capsys.readouterr().err
