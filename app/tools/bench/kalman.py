"""`ridewatch bench kalman`: the steady-state fast path against filterpy, and fleet throughput.

* One 1 kHz stream (60 s of class C road at 60 km/h, front-left accelerometer and
  DTPS, simulated): filterpy's KalmanFilter (the reference, a Python loop of
  update/predict) against the steady-state recursion on the same data and the
  same model (26 states at 1 kHz with no decimation: 14 vehicle, 12 road), per
  sample, process CPU time, best of several repeats each; filterpy is started at the steady
  state so that the two must agree from the first sample: the largest absolute
  difference of the posterior state (and relative to each state's RMS).
* A fleet batch: 1024 windows of 10 s at the detectors' 200 Hz (the decimated
  model, 32 states: 6 more for the decimator's low-pass) filtered at once:
  innovations, NIS, log-likelihood and the instrumented corner's tyre
  deflection and suspension travel; samples (time steps of one window) per CPU second.

Everything runs in a child process with one BLAS thread (OPENBLAS_NUM_THREADS=1),
so every figure is for one core.
"""

from __future__ import annotations

import json
import os
import subprocess
import sys
import time

import numpy as np

from app.tools.bench import best_of

FS_HZ = 1000.0
SPEED_KMH = 60.0
RECORD_S = 60.0
REFERENCE_S = 8.0
FLEET_WINDOWS = 1024
FLEET_WINDOW_S = 10.0


def _stream() -> np.ndarray:
    """(2, N) accelerometer (m/s^2) and DTPS (kPa) at 1 kHz with sensor noise."""
    from model.kalman import Sensors, envelope_tracks
    from model.parameters import ZAFIRA_2001
    from model.roads import distance_from_speed, road_inputs_from_tracks, synthesize_tracks
    from model.simulate import simulate

    sensors = Sensors()
    t = np.arange(int(RECORD_S * FS_HZ)) / FS_HZ
    x = distance_from_speed(t, SPEED_KMH) + ZAFIRA_2001.wheelbase_m + 1.0
    tracks = envelope_tracks(synthesize_tracks(x[-1] + 10.0, "C", seed=1, dx_m=0.005,
                                               band_cpm=(0.01, 50.0)))
    z_r, dz_r = road_inputs_from_tracks(x, tracks, ZAFIRA_2001.wheelbase_m, SPEED_KMH)
    sim = simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=sensors.measurements)
    y = np.vstack([sim[m] for m in sensors.measurements])
    return y + sensors.noise_std(FS_HZ)[:, None] * np.random.default_rng(2).standard_normal(y.shape)


def measure() -> dict:
    """The figures, measured in this process (run it with one BLAS thread)."""
    from model.kalman import (
        Sensors,
        decimate,
        filter_model,
        run_filterpy,
        run_steady_state,
        steady_state,
    )
    from model.parameters import ZAFIRA_2001

    y = _stream()
    t0 = time.process_time()
    model = filter_model(ZAFIRA_2001, Sensors(), fs_hz=FS_HZ, speed_kmh=SPEED_KMH)
    ssf = steady_state(model)
    build_s = time.process_time() - t0

    n_ref = int(REFERENCE_S * FS_HZ)
    ref_holder = []
    t_ref = best_of(lambda: ref_holder.append(run_filterpy(model, y[:, :n_ref], P0=ssf.P_prior)),
                    2, clock=time.process_time)
    ref = ref_holder[-1]
    t_fast = best_of(lambda: run_steady_state(ssf, y), 5, clock=time.process_time)
    fast = run_steady_state(ssf, y[:, :n_ref], keep_states=True)
    x_post = fast.x_prior + ssf.K @ fast.innovations
    diff = np.abs(x_post - ref.x_post)
    rms = np.sqrt(np.mean(ref.x_post**2, axis=1))
    per_sample_ref, per_sample_fast = t_ref / n_ref, t_fast / y.shape[1]

    d = decimate(y, FS_HZ)
    fleet_model = filter_model(ZAFIRA_2001, Sensors(), fs_hz=d.fs_hz, speed_kmh=SPEED_KMH,
                               anti_alias=d.anti_alias,
                               quantities=("tyre_deflection_front_left",
                                           "suspension_travel_front_left"))
    fleet_ssf = steady_state(fleet_model)
    n_win = int(FLEET_WINDOW_S * d.fs_hz)
    starts = np.random.default_rng(3).integers(0, d.y.shape[1] - n_win, FLEET_WINDOWS)
    windows = np.stack([d.y[:, s:s + n_win] for s in starts])

    def fleet():
        run = run_steady_state(fleet_ssf, windows)
        nis = np.einsum("wik,ij,wjk->wk", run.innovations, fleet_ssf.S_inv, run.innovations)
        return -0.5 * (fleet_ssf.log_det_2pi_S * n_win + nis.sum(axis=-1))

    t_fleet = best_of(fleet, 3, clock=time.process_time)
    return {
        "states": model.n_states, "model_build_s": build_s,
        "filterpy_us_per_sample": 1e6 * per_sample_ref, "fast_us_per_sample": 1e6 * per_sample_fast,
        "speedup_vs_filterpy": per_sample_ref / per_sample_fast,
        "max_abs_state_diff": float(diff.max()),
        "max_rel_state_diff": float(np.max(diff / rms[:, None])),
        "fleet_windows": FLEET_WINDOWS, "fleet_window_samples": n_win,
        "fleet_states": fleet_model.n_states,
        "fleet_cpu_s": t_fleet, "fleet_samples_per_s": FLEET_WINDOWS * n_win / t_fleet,
    }


def run(json_output: bool = False) -> dict:
    env = {**os.environ, "OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1",
           "MKL_NUM_THREADS": "1"}
    child = subprocess.run([sys.executable, "-m", "app.tools.bench.kalman"], env=env, check=True,
                           capture_output=True, text=True)
    figures = json.loads(child.stdout)
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        f = figures
        print(f"one {FS_HZ:.0f} Hz stream, {f['states']} states "
              f"(model built in {1e3 * f['model_build_s']:.0f} ms): "
              f"filterpy {f['filterpy_us_per_sample']:.1f} us/sample, "
              f"fast path {f['fast_us_per_sample']:.3f} us/sample "
              f"-> {f['speedup_vs_filterpy']:.0f}x faster")
        print(f"  same estimates: max |x+ fast - x+ filterpy| = {f['max_abs_state_diff']:.1e} "
              f"({f['max_rel_state_diff']:.1e} of the state's RMS) over {REFERENCE_S:.0f} s")
        print(f"fleet batch, {f['fleet_windows']} windows x {f['fleet_window_samples']} "
              "samples at 200 Hz, "
              f"{f['fleet_states']} states: {f['fleet_samples_per_s'] / 1e6:.1f} million samples/s "
              f"on one core ({f['fleet_cpu_s']:.2f} s CPU)")
    return figures


if __name__ == "__main__":  # the measuring child of run()
    print(json.dumps(measure()))
