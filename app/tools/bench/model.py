"""`ridewatch bench model`: frequency response against python-control, and a long simulation.

* FRF: every output of the 7-DOF model to the four road inputs at 2000
  frequencies, ours against ``control.frequency_response`` on the same state
  space, best of several repeats each; the largest difference relative to each
  output/input pair's peak magnitude.
* Simulation: 10 minutes of ISO 8608 class C road at 1 kHz and 50 km/h
  (road synthesis included), process CPU time.
"""

from __future__ import annotations

import json
import time

import numpy as np

from app.tools.bench import best_of


def run(json_output: bool = False) -> dict:
    import control

    from model.frf import frequency_response
    from model.parameters import ZAFIRA_2001
    from model.roads import distance_from_speed, road_inputs_from_tracks, synthesize_tracks
    from model.simulate import simulate
    from model.system import state_space

    ss = state_space(ZAFIRA_2001)
    f_hz = np.logspace(-1, 2, 2000)
    ours = frequency_response(ss, f_hz).H[0]  # (f, out, in)
    ref_sys = control.ss(ss.A, ss.B, ss.C, ss.D)
    ref = np.moveaxis(control.frequency_response(ref_sys, 2 * np.pi * f_hz).frdata, -1, 0)
    scale = np.max(np.abs(ref), axis=0, keepdims=True)
    scale[scale == 0] = 1.0
    max_rel = float(np.max(np.abs(ours - ref) / scale))
    t_ours = best_of(lambda: frequency_response(ss, f_hz))
    t_ref = best_of(lambda: control.frequency_response(ref_sys, 2 * np.pi * f_hz))

    fs_hz, duration_s, speed_kmh = 1000.0, 600.0, 50.0

    def long_simulation():
        t = np.arange(0.0, duration_s, 1.0 / fs_hz)
        x = distance_from_speed(t, speed_kmh)
        tracks = synthesize_tracks(x[-1] + 10.0, "C", 2.0, seed=1)
        z_r, dz_r = road_inputs_from_tracks(x + ZAFIRA_2001.wheelbase_m, tracks,
                                            ZAFIRA_2001.wheelbase_m, speed_kmh)
        return simulate(ZAFIRA_2001, t, z_r, dz_r, outputs=["body_acceleration_front_left",
                                                              "dtps_pressure_front_left"])

    long_simulation()  # warm-up
    cpu = []
    for _ in range(3):
        c0 = time.process_time()
        long_simulation()
        cpu.append(time.process_time() - c0)
    figures = {
        "frf_outputs": len(ss.outputs), "frf_inputs": len(ss.inputs), "frf_frequencies": f_hz.size,
        "frf_ours_s": t_ours, "frf_python_control_s": t_ref,
        "frf_speedup_vs_python_control": t_ref / t_ours, "frf_max_rel_diff": max_rel,
        "sim_10min_cpu_s": min(cpu),
    }
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(f"FRF, {len(ss.outputs)} outputs x {len(ss.inputs)} inputs x {f_hz.size} "
              f"frequencies: ours {1e3 * t_ours:.2f} ms, python-control {1e3 * t_ref:.2f} ms -> "
              f"{t_ref / t_ours:.1f}x faster; max difference {max_rel:.1e} of each pair's peak")
        print(f"simulation of 10 min ISO 8608 class C at 1 kHz (road synthesis included): "
              f"{min(cpu):.3f} s CPU (best of 3)")
    return figures
