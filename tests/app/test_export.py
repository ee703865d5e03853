"""Export of samples, windows and faults on SQLite and PostgreSQL, and its memory bound on a
real `ridewatch serve`.

The samples read back are the uploaded ones (the batches' own numbers, their own times),
clipped to the range to the sample; CSV and Parquet hold the same rows; errors name the
parameter. The memory test streams an hour of two 1 kHz channels (7.2 million rows) and
measures the server process's peak resident memory (Linux's VmHWM, reset just before).
"""

from __future__ import annotations

import csv
import datetime as dt
import io
import uuid
from pathlib import Path

import httpx
import numpy as np
import psutil
import pyarrow.parquet as pq
import pytest
from ingest_helpers import (
    ADMIN,
    FIRST_STARTED_AT,
    ZAFIRA,
    error_of,
    make_batch,
    post_batch,
)
from sqlalchemy import select
from test_server import serving

from app.models import AnalysisWindow, Fault
from app.tools.bench.dashboard import seed_example

VEHICLE = ZAFIRA["vehicle_id"]
URL = f"/api/v1/vehicles/{VEHICLE}"
COLUMNS = ["timestamp", "node_id", "sensor", "position", "unit", "value"]


def _iso(t: dt.datetime) -> str:
    return t.isoformat(timespec="microseconds").replace("+00:00", "Z")


def _csv(response) -> list[dict]:
    assert response.status_code == 200, response.text
    return list(csv.DictReader(io.StringIO(response.text)))


def test_samples_are_the_uploaded_ones_clipped_to_the_range(client, device_token):
    batches = [make_batch(sequence=s, duration_s=2.0, seed=s) for s in (1, 2, 3)]
    for b in batches:
        assert post_batch(client, device_token, b).status_code == 201
    since = FIRST_STARTED_AT + dt.timedelta(seconds=1.5)  # half way into batch 1 ...
    until = FIRST_STARTED_AT + dt.timedelta(seconds=5.25)  # ... a quarter into batch 3
    params = {"from": _iso(since), "to": _iso(until)}
    response = client.get(f"{URL}/samples", params=params, headers=ADMIN)
    assert response.headers["content-type"].startswith("text/csv")
    assert ".csv" in response.headers["content-disposition"]
    rows = _csv(response)
    assert list(rows[0]) == COLUMNS
    expected = []
    for b in batches:
        start = dt.datetime.fromisoformat(b["started_at"])
        for c in b["channels"]:
            for k, value in enumerate(c["samples"]):
                t = start + dt.timedelta(seconds=k / c["sample_rate_hz"])
                if since <= t < until:
                    expected.append((_iso(t), c["node_id"], c.get("position") or "", value))
    got = [(r["timestamp"], r["node_id"], r["position"], float(r["value"])) for r in rows]
    assert len(got) == len(expected) == 2 * 3750 + 38
    assert sorted(g[:3] for g in got) == sorted(e[:3] for e in expected)
    by_key = {e[:3]: e[3] for e in expected}
    np.testing.assert_allclose([g[3] for g in got], [by_key[g[:3]] for g in got], rtol=1e-6)
    assert rows[0]["timestamp"] == "2026-12-12T10:15:31.500000Z"  # microseconds, UTC
    assert {r["unit"] for r in rows} == {"m/s2", "kPa", "km/h"}
    for node in ("vib-fl", "dtps-fl", "can"):  # batch by batch in data time
        times = [r["timestamp"] for r in rows if r["node_id"] == node]
        assert times == sorted(times)
    table = pq.read_table(io.BytesIO(client.get(f"{URL}/samples", headers=ADMIN, params={
        **params, "format": "parquet"}).content))
    assert table.column_names == COLUMNS
    assert [_iso(t) for t in table.column("timestamp").to_pylist()] == [
        r["timestamp"] for r in rows]
    assert table.column("value").to_pylist() == [float(np.float32(r["value"])) for r in rows]


def test_bad_ranges_and_formats_name_the_parameter(client, device_token):
    t = FIRST_STARTED_AT
    cases = [({"from": _iso(t), "to": _iso(t - dt.timedelta(seconds=1))}, "from", "before"),
             ({"from": _iso(t), "to": _iso(t + dt.timedelta(hours=25))}, "from", "24 h"),
             ({"from": t.replace(tzinfo=None).isoformat(), "to": _iso(t)}, "from", "time zone"),
             ({"from": _iso(t)}, "query.to", "required"),
             ({"from": _iso(t), "to": _iso(t), "format": "xlsx"}, "query.format", "csv")]
    for params, field, words in cases:
        response = client.get(f"{URL}/samples", params=params, headers=ADMIN)
        assert response.status_code == 422, (params, response.text)
        assert error_of(response)["field"] == field and words in error_of(response)["message"]
    wide = {"from": _iso(t), "to": _iso(t + dt.timedelta(days=401))}
    assert error_of(client.get(f"{URL}/windows", params=wide, headers=ADMIN))["field"] == "from"
    ok = {"from": _iso(t), "to": _iso(t + dt.timedelta(hours=1))}
    assert client.get("/api/v1/vehicles/nope/samples", params=ok,
                      headers=ADMIN).status_code == 404
    assert client.get(f"{URL}/samples", params=ok).status_code == 401


def test_windows_and_faults_as_files(client, database):
    """The seeded fleet (app.tools.bench.dashboard): every window of the range, a row each with the
    table's values; the two faults with their sizes in the contract's quantities."""
    now = dt.datetime(2026, 12, 17, 13, 0, tzinfo=dt.UTC)
    seeded = seed_example(database, now=now)
    params = {"from": _iso(now - dt.timedelta(days=15)), "to": _iso(now)}
    rows = _csv(client.get(f"{URL}/windows", params=params, headers=ADMIN))
    with database.read() as session:
        stored = session.scalars(select(AnalysisWindow).where(
            AnalysisWindow.vehicle_id == VEHICLE).order_by(AnalysisWindow.started_at,
                                                           AnalysisWindow.position)).all()
    assert len(rows) == len(stored) == 14 * 12 * 4
    assert [(r["started_at"], r["position"]) for r in rows] == [
        (_iso(w.started_at), w.position) for w in stored]
    np.testing.assert_allclose([float(r["tyre_stiffness_ratio"]) for r in rows],
                               [w.tyre_stiffness_ratio for w in stored], rtol=1e-12)
    assert "identification" not in rows[0] and rows[0]["usable"] == "true"
    table = pq.read_table(io.BytesIO(client.get(f"{URL}/windows", headers=ADMIN, params={
        **params, "format": "parquet"}).content))
    assert table.num_rows == len(rows) and table.column_names == list(rows[0])
    faults = _csv(client.get(f"{URL}/faults/export", params=params, headers=ADMIN))
    assert {(f["fault_id"], f["kind"], f["status"], f["quantity"]) for f in faults} == {
        (seeded["open_fault_id"], "tyre_under_inflation", "open", "pressure_drop_pct"),
        (seeded["resolved_fault_id"], "damper_wear", "resolved", "damping_change_pct")}
    damper = next(f for f in faults if f["kind"] == "damper_wear")
    assert (float(damper["size"]), float(damper["size_std"])) == (-30.0, 5.0)
    assert damper["resolution"] == "returned_to_baseline" and damper["resolved_at"].endswith("Z")


def test_faults_export_carries_the_apis_severity(client, database):
    """Each exported fault's severity is the one `GET .../faults` gives it, in CSV and Parquet:
    the seeded damper (-30 % damping) is critical; the tyre, its drop set to 12 % (below the
    20 % limit), a warning."""
    now = dt.datetime(2026, 12, 17, 13, 0, tzinfo=dt.UTC)
    seeded = seed_example(database, now=now)
    with database.write() as session:
        tyre = session.get(Fault, uuid.UUID(seeded["open_fault_id"]))
        tyre.estimate = {**tyre.estimate, "pressure_drop_pct": 12.0}
    params = {"from": _iso(now - dt.timedelta(days=15)), "to": _iso(now)}
    api = client.get(f"{URL}/faults", headers=ADMIN).json()["items"]
    expected = {f["fault_id"]: f["severity"] for f in api}
    assert set(expected.values()) == {"warning", "critical"}
    rows = _csv(client.get(f"{URL}/faults/export", params=params, headers=ADMIN))
    assert list(rows[0])[:5] == ["fault_id", "kind", "position", "status", "severity"]
    assert {r["fault_id"]: r["severity"] for r in rows} == expected
    table = pq.read_table(io.BytesIO(client.get(f"{URL}/faults/export", headers=ADMIN, params={
        **params, "format": "parquet"}).content))
    assert dict(zip(table.column("fault_id").to_pylist(),
                    table.column("severity").to_pylist())) == expected


def _server_process(port: int) -> psutil.Process:
    """The child process listening on ``port`` (the `ridewatch serve` under test)."""
    for child in psutil.Process().children(recursive=True):
        if any(c.status == psutil.CONN_LISTEN and c.laddr.port == port
               for c in child.net_connections(kind="tcp")):
            return child
    raise AssertionError(f"no process of ours listens on {port}")


def _peak_growth_bytes(pid: int, run) -> int:
    """Peak resident memory of ``pid`` while ``run()`` runs, above its resident memory before:
    Linux's high-water mark (VmHWM), reset to the current size first (clear_refs 5)."""
    status = Path(f"/proc/{pid}/status")

    def kib(field: str) -> int:
        line = next(x for x in status.read_text().splitlines() if x.startswith(field))
        return int(line.split()[1])

    try:
        Path(f"/proc/{pid}/clear_refs").write_text("5")
    except OSError as exc:
        pytest.skip(f"cannot reset the peak resident memory of a process: {exc}")
    before = kib("VmRSS:")
    run()
    return (kib("VmHWM:") - before) * 1024


#: What the server may hold at once on top of its resident size, whatever the range: a page
#: of 64 Ki samples is about 15 MiB at its peak (the chunks, Arrow columns, the CSV text and
#: its copy on the way out); 64 MiB leaves room for the allocator's slack and is a ninth of
#: the hour's CSV (570 MiB), which holding the export whole would far exceed.
MAX_GROWTH_BYTES = 64 * 1024 * 1024


@pytest.mark.slow
@pytest.mark.parametrize("database_url", ["sqlite"], indirect=True)
def test_an_hour_of_two_1khz_channels_streams_in_bounded_memory(database_url):
    rate = {"RIDEWATCH_RATE_LIMIT_PER_S": "10000", "RIDEWATCH_RATE_LIMIT_BURST": "10000"}
    with serving(database_url, extra_env=rate) as base, \
            httpx.Client(base_url=base, timeout=120) as http:
        token = http.post("/api/v1/vehicles", json=ZAFIRA, headers=ADMIN).json()["device_token"]
        for s in range(1, 361):  # 360 x 10 s: one hour of two 1 kHz channels and 10 Hz speed
            batch = make_batch(sequence=s, duration_s=10.0, seed=s)
            assert post_batch(http, token, batch).status_code == 201
        pid = _server_process(int(base.rsplit(":", 1)[1])).pid
        hour = {"from": _iso(FIRST_STARTED_AT), "to": _iso(FIRST_STARTED_AT
                                                          + dt.timedelta(hours=1))}
        for fmt in ("csv", "parquet"):  # warm up: pyarrow imported, its pools set up
            minute = {"from": hour["from"], "to": _iso(FIRST_STARTED_AT
                                                       + dt.timedelta(minutes=1))}
            assert http.get(f"{URL}/samples", params={**minute, "format": fmt},
                            headers=ADMIN).status_code == 200
        received = {}

        def export(fmt: str):
            def run():
                size = lines = 0
                with http.stream("GET", f"{URL}/samples", params={**hour, "format": fmt},
                                 headers=ADMIN) as response:
                    assert response.status_code == 200
                    for part in response.iter_bytes():
                        size, lines = size + len(part), lines + part.count(b"\n")
                received[fmt] = (size, lines)
            return run

        csv_growth = _peak_growth_bytes(pid, export("csv"))
        parquet_growth = _peak_growth_bytes(pid, export("parquet"))
    size, lines = received["csv"]
    assert lines == 1 + 360 * (2 * 10_000 + 100)  # the header and every sample
    assert csv_growth < min(MAX_GROWTH_BYTES, size / 4), (csv_growth, size)
    assert parquet_growth < MAX_GROWTH_BYTES, parquet_growth
    print(f"\nCSV {size / 2**20:.0f} MiB, server peak +{csv_growth / 2**20:.1f} MiB; "
          f"Parquet {received['parquet'][0] / 2**20:.0f} MiB, +{parquet_growth / 2**20:.1f} MiB")
