"""A window's spectra from a real analysis on SQLite and PostgreSQL: a simulated drive is
uploaded as contract batches, the worker analyses it, and the spectrum read back is checked
against scipy.signal.welch on the same samples (the measured PSD, an independent
computation), against the window's stored fit (its model PSD follows the measured one, as a
maximum-likelihood fit must) and for its errors."""

from __future__ import annotations

import datetime as dt

import numpy as np
import pytest
import scipy.signal
from ingest_helpers import ADMIN, error_of, upload_all
from test_analysis import T0, VEHICLE, _float32, _worker

from app.tools.gateway_sim import stream_batches
from detectors.identification import BAND_HZ
from detectors.windows import ANALYSIS_RATE_HZ, SEGMENT_S, WINDOW_S
from model.parameters import load_profile
from model.sensors import simulate_drive

WINDOW = 2  #: the window read back (the third, 60-90 s)


@pytest.fixture(scope="module")
def drive():
    """2 min at 200 Hz (the analysis rate: no decimation), 60 km/h, healthy."""
    return _float32(simulate_drive(load_profile(), 120.0, 60.0, rate_hz=ANALYSIS_RATE_HZ,
                                   seed=11))


@pytest.mark.slow
def test_the_spectrum_is_welchs_of_the_stored_samples_against_the_fit(client, device_token,
                                                                      settings, drive):
    upload_all(client, device_token, stream_batches(drive, VEHICLE, T0))
    worker = _worker(settings.database_url, "w")
    worker.run_until_idle()
    worker.database.dispose()
    started = T0 + dt.timedelta(seconds=WINDOW * WINDOW_S)
    url = f"/api/v1/vehicles/{VEHICLE}/windows/front_left/{started.isoformat()}/spectrum"
    response = client.get(url, headers=ADMIN)
    assert response.status_code == 200, response.text
    out = response.json()
    f = np.array(out["f_hz"])
    assert BAND_HZ[0] <= f.min() and f.max() <= BAND_HZ[1] and out["segments"] == 6
    # Welch by scipy over the same 30 s: Hann 8 s segments every 4 s (six), the same bins
    k = int(WINDOW * WINDOW_S * ANALYSIS_RATE_HZ)
    n = int(WINDOW_S * ANALYSIS_RATE_HZ)
    for channel, sensor in zip(out["channels"], ("accelerometer", "tyre_pressure")):
        x = drive.channel(sensor, "front_left").samples[k:k + n]
        f_ref, p_ref = scipy.signal.welch(x, fs=ANALYSIS_RATE_HZ, window="hann",
                                          nperseg=int(SEGMENT_S * ANALYSIS_RATE_HZ))
        ref = np.interp(f, f_ref, p_ref)
        np.testing.assert_allclose(channel["measured"], ref, rtol=2e-3)
        # the fit's PSD follows the data: their log ratio scatters about 0 as a six-segment
        # average's does (about 0.4 in log per bin), with no offset
        log_ratio = np.log(np.array(channel["measured"]) / np.array(channel["fitted"]))
        assert abs(np.median(log_ratio)) < 0.2 and np.std(log_ratio) < 0.6
        assert channel["baseline"] is None  # 2 minutes: the baseline is still learning


def test_spectrum_errors_name_the_window(client, device_token):
    base = f"/api/v1/vehicles/{VEHICLE}/windows/front_left"
    missing = client.get(f"{base}/2026-12-12T10:00:00Z/spectrum", headers=ADMIN)
    assert missing.status_code == 404 and error_of(missing)["field"] == "started_at"
    naive = client.get(f"{base}/2026-12-12T10:00:00/spectrum", headers=ADMIN)
    assert naive.status_code == 422 and error_of(naive)["field"] == "started_at"
    unknown = client.get("/api/v1/vehicles/nope/windows/front_left/2026-12-12T10:00:00Z/"
                         "spectrum", headers=ADMIN)
    assert unknown.status_code == 404
