"""The vehicle page's charts in a real headless Chromium, measured as drawn: over every range
preset and resolution, no two x tick labels overlap and none is cut off at the chart's edge
(the label boxes as the browser lays them out), no two y tick labels read the same, every
trend point has its marker and the stds their band; faults are annotated; a window's spectra
are drawn against the fit from samples a real analysis stored."""

from __future__ import annotations

import datetime as dt
import gzip
import json

import httpx
import pytest
from test_dashboard_page import sign_in

from app.analysis.config import WorkerSettings
from app.analysis.worker import AnalysisWorker
from app.tools.gateway_sim import DEFAULT_NODES, stream_batches
from app.web.view import PRESETS
from model.parameters import load_profile
from model.sensors import simulate_drive

pytestmark = [pytest.mark.timeout(240), pytest.mark.slow]
#: Every label's box as Chromium lays it out, per chart, and the chart's box.
MEASURE = """() => [...document.querySelectorAll('svg.chart')].map(svg => ({
  title: svg.getAttribute('aria-label'),
  trend: svg.closest('.trends') !== null,
  box: svg.getBoundingClientRect().toJSON(),
  x: [...svg.querySelectorAll('text.xtick')].map(t => ({text: t.textContent,
                                                     ...t.getBoundingClientRect().toJSON()})),
  y: [...svg.querySelectorAll('text.ytick')].map(t => t.textContent),
  points: svg.querySelectorAll('circle.point').length,
  bands: svg.querySelectorAll('path.band').length,
  faults: svg.querySelectorAll('line.annotation-fault').length}))"""


def _check_ticks(charts: list[dict], where: str) -> None:
    for chart in charts:
        boxes = sorted(chart["x"], key=lambda b: b["left"])
        assert len(boxes) >= 2, (where, chart["title"], boxes)
        for a, b in zip(boxes, boxes[1:]):
            assert a["right"] <= b["left"], (where, chart["title"], a["text"], b["text"])
        assert boxes[0]["left"] >= chart["box"]["left"], (where, chart["title"], boxes[0])
        assert boxes[-1]["right"] <= chart["box"]["right"], (where, chart["title"], boxes[-1])
        assert len(set(chart["y"])) == len(chart["y"]) >= 2, (where, chart["title"], chart["y"])


def test_trend_ticks_never_overlap_and_every_point_is_marked(page, served, screenshots):
    sign_in(page, served, served["reader"])
    base = f"{served['base']}/dashboard/vehicles/zafira-001?position=front_left"
    for preset in PRESETS:
        for resolution in ("auto", "10min", "hour", "day"):
            page.goto(f"{base}&range={preset}&resolution={resolution}")
            charts = page.evaluate(MEASURE)
            _check_ticks(charts, f"{preset}/{resolution}")
            for chart in (c for c in charts if c["trend"]):
                assert chart["points"] >= 1 and chart["bands"] >= 1, chart["title"]
            if resolution == "auto":
                page.screenshot(path=screenshots / f"vehicle-{preset}.png", full_page=True)
    # the seeded tyre fault, detected two days before the latest data, is marked on the trends
    page.goto(f"{base}&range=7d")
    assert [c["faults"] for c in page.evaluate(MEASURE) if c["trend"]] == [1, 1, 1]
    # the steady damper and spring: no rate, what the windows support instead
    for row in page.locator("table.prognosis tr.prognosis-no_trend").all():
        assert "any steady change is slower than" in row.inner_text()
        assert "±" not in row.locator("td").nth(3).inner_text()
    assert page.locator("table.prognosis tr.prognosis-no_trend").count() == 2
    assert page.errors == [] and page.foreign == []


def test_a_range_picked_by_hand_and_auto_refresh(page, served):
    sign_in(page, served, served["reader"])
    page.goto(f"{served['base']}/dashboard/vehicles/zafira-001?position=front_left&range=30d")
    midnight = page.input_value("input[name=to]")[:10] + "T00:00"
    page.fill("input[name=from]", midnight)
    page.select_option("select[name=refresh]", "60")
    page.click("form.range button[type=submit]")
    page.wait_for_selector("svg.chart")
    assert page.locator("meta[http-equiv=refresh]").get_attribute("content") == "60"
    assert f"{midnight.replace('T', ' ')} UTC –" in page.locator("p.shown").inner_text()
    _check_ticks(page.evaluate(MEASURE), "from midnight")
    assert page.errors == [] and page.foreign == []


@pytest.fixture(scope="module")
def driven(served):
    """A car with real samples in the served database: 2 minutes uploaded as a gateway does,
    analysed by a worker."""
    with httpx.Client(base_url=served["base"],
                      headers={"Authorization": f"Bearer {served['admin']}"}) as admin:
        token = admin.post("/api/v1/vehicles", json={
            "vehicle_id": "drive-001", "profile": "vauxhall-zafira-2001",
            "nodes": list(DEFAULT_NODES)}).json()["device_token"]
        stream = simulate_drive(load_profile(), 120.0, 60.0, rate_hz=200.0, seed=12)
        start = dt.datetime(2026, 12, 12, 10, 0, tzinfo=dt.UTC)
        for batch in stream_batches(stream, "drive-001", start):
            response = admin.post("/api/v1/ingest/batches",
                                  content=gzip.compress(json.dumps(batch).encode()),
                                  headers={"Authorization": f"Bearer {token}",
                                           "Content-Type": "application/json",
                                           "Content-Encoding": "gzip"})
            assert response.status_code == 201, response.text
    worker = AnalysisWorker(served["database"], WorkerSettings(in_process=False), "w")
    assert sum(o.windows for o in worker.run_until_idle()) == 4
    return "drive-001"


def test_a_windows_spectra_against_its_fit(page, served, driven, screenshots):
    """A two-minute drive: the trend shows its four windows as one-minute points (auto), and a
    window's page draws each channel's measured PSD, a dot per frequency, with the fit."""
    sign_in(page, served, served["reader"])
    page.goto(f"{served['base']}/dashboard/vehicles/{driven}?range=24h")
    charts = page.evaluate(MEASURE)
    assert "1min buckets (auto)" in page.locator("p.shown").inner_text()
    assert [c["points"] for c in charts if c["trend"]][1:] == [2, 2]  # 4 windows, 2 a minute
    page.screenshot(path=screenshots / "vehicle-drive.png", full_page=True)
    page.locator("a.spectrum-link").first.click()
    page.wait_for_selector("svg.chart")
    spectra = page.evaluate(MEASURE)
    spectrum = httpx.get(served["base"] + page.url.removeprefix(served["base"]).replace(
        "/dashboard/", "/api/v1/", 1) + "/spectrum",
        headers={"Authorization": f"Bearer {served['reader']}"}).json()
    assert len(spectra) == 2 and all(c["points"] == len(spectrum["f_hz"]) for c in spectra)
    _check_ticks(spectra, "spectra")
    page.screenshot(path=screenshots / "window.png", full_page=True)
    assert page.errors == [] and page.foreign == []
