"""`ridewatch bench detectors`: CPU cost of the detectors per window and per vehicle-hour.

20 minutes of a simulated drive (one instrumented corner, 1 kHz nodes, class B-D roads,
30-80 km/h) through windows, Whittle identification and CUSUM + scan decisions, process CPU time.
Baselines measured in the same run: the data's own duration (real time) and the CPU time of
simulating that stream (model.sensors).
"""

from __future__ import annotations

import json
import time


def run(json_output: bool = False) -> dict:
    from detectors.identification import identify_window
    from detectors.pipeline import analyse_stream
    from detectors.windows import analysis_windows
    from model.parameters import ZAFIRA_2001
    from model.sensors import RoadSegment, simulate_drive

    duration_s = 1200.0
    c0 = time.process_time()
    stream = simulate_drive(ZAFIRA_2001, duration_s, ([0, 400, 800, 1200], [30, 80, 50, 60]),
                            rate_hz=1000.0,
                            roads=[RoadSegment(0, "B"), RoadSegment(600, "D", 2.5, 1)])
    sim_cpu = time.process_time() - c0
    c0 = time.process_time()
    windows = analysis_windows(stream)
    windows_cpu = time.process_time() - c0
    c0 = time.process_time()
    for w in windows:
        identify_window(w, ZAFIRA_2001)
    ident_cpu = time.process_time() - c0
    c0 = time.process_time()
    analyse_stream(stream, ZAFIRA_2001)
    total_cpu = time.process_time() - c0
    per_hour = total_cpu * 3600.0 / duration_s
    figures = {
        "windows": len(windows), "window_s": windows[0].end_s - windows[0].start_s,
        "window_split_cpu_s_per_window": windows_cpu / len(windows),
        "identification_cpu_s_per_window_corner": ident_cpu / len(windows),
        "pipeline_cpu_s_per_vehicle_hour": per_hour,
        "pipeline_vs_real_time": per_hour / 3600.0,
        "pipeline_vs_simulating_the_data": total_cpu / sim_cpu,
    }
    if json_output:
        print(json.dumps(figures, indent=2))
    else:
        print(f"{len(windows)} windows of {windows[0].end_s - windows[0].start_s:g} s "
              f"(1 kHz, one corner): split+decimate "
              f"{1e3 * figures['window_split_cpu_s_per_window']:.1f} ms, identification "
              f"{1e3 * figures['identification_cpu_s_per_window_corner']:.0f} ms per window")
        print(f"whole pipeline: {per_hour:.1f} CPU s per vehicle-hour = "
              f"{figures['pipeline_vs_real_time']:.4f} x real time, "
              f"{figures['pipeline_vs_simulating_the_data']:.2f} x the CPU of simulating the data")
    return figures
