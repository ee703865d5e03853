"""Figures of model results (matplotlib, written to PNG or SVG files)."""

from __future__ import annotations

import textwrap
from collections.abc import Sequence
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from scipy.signal import find_peaks  # noqa: E402

from model.frf import FrequencyResponse  # noqa: E402
from model.parameters import CORNERS, pressure_drop_pct  # noqa: E402
from model.simulate import Simulation  # noqa: E402
from model.study import BUMP_READINGS, GridPoint  # noqa: E402
from model.system import OUTPUT_UNITS  # noqa: E402

_CORNER_LABEL = {"front_left": "front left", "front_right": "front right",
                 "rear_left": "rear left", "rear_right": "rear right"}
#: Right-hand corners dashed, so that equal left and right traces both show.
_CORNER_STYLE = {"front_left": "-", "front_right": "--", "rear_left": "-", "rear_right": "--"}


def _save(fig, path: Path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _mm(x):
    return 1e3 * np.asarray(x)


def plot_bump_response(sim: Simulation, title: str, path: Path) -> Path:
    """Road, body, wheels, deflections and body acceleration of one crossing."""
    t = sim.t_s
    fig, ax = plt.subplots(3, 2, figsize=(11, 9), sharex=True)
    ax[0, 0].plot(t, _mm(sim.z_r[0]), label="front axle")
    ax[0, 0].plot(t, _mm(sim.z_r[2]), "--", label="rear axle")
    ax[0, 0].set(ylabel="road displacement z_r [mm]", title="road input")
    ax[0, 1].plot(t, _mm(sim["heave"]), label="heave z_s (CG)")
    ax[0, 1].plot(t, 1e3 * sim["pitch"], label="pitch theta [mrad]")
    ax[0, 1].set(ylabel="[mm] / [mrad]", title="body")
    for c in CORNERS:
        style = dict(ls=_CORNER_STYLE[c], label=_CORNER_LABEL[c])
        ax[1, 0].plot(t, _mm(sim[f"wheel_displacement_{c}"]), **style)
        ax[1, 1].plot(t, _mm(sim[f"tyre_deflection_{c}"]), **style)
        ax[2, 0].plot(t, _mm(sim[f"suspension_travel_{c}"]), **style)
    ax[1, 0].set(ylabel="wheel displacement z_u [mm]", title="wheels")
    ax[1, 1].set(ylabel="z_u - z_r [mm]", title="wheel (tyre) deflection")
    ax[2, 0].set(ylabel="z_s - z_u [mm]", title="suspension travel", xlabel="time [s]")
    ax[2, 1].plot(t, sim["heave_acceleration"], label="CG")
    ax[2, 1].plot(t, sim["body_acceleration_front_left"], alpha=0.7, label="strut top front left")
    ax[2, 1].set(ylabel="body acceleration [m/s²]", title="body acceleration", xlabel="time [s]")
    for a in ax.flat:
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(title)
    return _save(fig, path)


def tyre_scale_label(scale: float, carcass_share: float) -> str:
    """``k_t x 0.65 (50 % pressure drop)``: a stiffness scale and the pressure drop k_t(p) maps
    to it, so that a curve says which "under-inflation" it is."""
    drop = float(pressure_drop_pct(scale, carcass_share))
    return f"k_t x {scale:.3g}" + (f" ({drop:.0f} % pressure drop)" if abs(drop) > 1e-9 else "")


#: Lowest frequency of a marked wheel-hop peak, Hz (the body modes lie below 2 Hz).
_HOP_PEAK_MIN_HZ = 3.0


def plot_frf(fr: FrequencyResponse, labels: Sequence[str], path: Path, title: str = "",
             note: str = "") -> Path:
    """|H| of each output (one panel each) for each parameter set (one line each).

    The wheel-hop peak of each curve (the highest local maximum at 3 Hz or above) is
    marked and its frequency given in the legend; ``note`` goes under the title.
    """
    n_out = len(fr.outputs)
    fig, axes = plt.subplots(n_out, 1, figsize=(8, 2.8 * n_out + 0.4 * bool(note)), sharex=True,
                             squeeze=False)
    for j, (name, ax) in enumerate(zip(fr.outputs, axes[:, 0])):
        for s, label in enumerate(labels):
            mag = np.abs(fr.H[s, :, j, 0])
            peaks, _ = find_peaks(mag)
            peaks = peaks[fr.f_hz[peaks] >= _HOP_PEAK_MIN_HZ]
            if peaks.size:
                k = peaks[np.argmax(mag[peaks])]
                label = f"{label}: peak {fr.f_hz[k]:.2f} Hz"
            line, = ax.plot(fr.f_hz, mag, label=label)
            if peaks.size:
                ax.plot(fr.f_hz[k], mag[k], "o", ms=4, color=line.get_color())
        ax.set(ylabel=f"|{name}| / |{fr.inputs[0]}|\n[{OUTPUT_UNITS[name]}/m]")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=7)
    axes[-1, 0].set(xlabel="frequency [Hz]")
    axes[0, 0].set_title(title + (f"\n{textwrap.fill(note, 100)}" if note else ""),
                         fontsize=9 if note else None)
    return _save(fig, path)


#: Time axis of the study's time histories, s: the crossing at 8 km/h and its decay.
_STUDY_TIME_AXIS_S = (-0.3, 3.5)


def _per_bump(grid: list[GridPoint], reading: str) -> dict[int, list[GridPoint]]:
    out: dict[int, list[GridPoint]] = {}
    for g in grid:
        if g.reading == reading:
            out.setdefault(g.bump_id, []).append(g)
    return out


def _reading_title(reading: str) -> str:
    return f"bump equation read as {reading}: {BUMP_READINGS[reading][1]}"


def study_figures(grid: list[GridPoint], frf: FrequencyResponse, frf_labels: Sequence[str],
                  out_dir: Path, frf_note: str = "") -> list[Path]:
    """Every picture of the study from a bump grid and the tyre-stiffness FRF.

    Time histories show the ``figures`` reading of the bump equation (peak a/2, what the
    study's figures show); the RMS against speed shows every reading in the grid side by side.
    """
    out_dir = Path(out_dir)
    by_bump = _per_bump(grid, "figures")
    suptitle = _reading_title("figures")
    paths = []
    # road profiles, front and rear, at the slowest speed of each bump
    fig, ax = plt.subplots(1, len(by_bump), figsize=(4.5 * len(by_bump), 3.8), squeeze=False)
    for a, (b, pts) in zip(ax[0], by_bump.items()):
        g = pts[0]
        a.plot(g.simulation.t_s, _mm(g.simulation.z_r[0]), label="front wheels")
        a.plot(g.simulation.t_s, _mm(g.simulation.z_r[2]), "--", label="rear wheels")
        a.set(title=f"bump {b}: {g.bump.length_m} m x {g.bump.height_m * 1e3:.0f} mm, "
                    f"{g.speed_kmh:g} km/h", xlabel="time [s]", ylabel="road z_r [mm]",
              xlim=_STUDY_TIME_AXIS_S)
        a.grid(alpha=0.3)
        a.legend(fontsize=8)
    fig.suptitle(suptitle, fontsize=9)
    paths.append(_save(fig, out_dir / "road_profiles.png"))
    # per-bump time histories against speed
    series = [("body_displacement", "heave", "body displacement z_s (CG) [mm]", 1e3),
              ("body_acceleration", "heave_acceleration", "body acceleration (CG) [m/s²]", 1.0)]
    for stem, output, ylabel, scale in series:
        fig, ax = plt.subplots(1, len(by_bump), figsize=(4.5 * len(by_bump), 3.8), squeeze=False)
        for a, (b, pts) in zip(ax[0], by_bump.items()):
            for g in pts:
                a.plot(g.simulation.t_s, scale * g.simulation[output],
                       label=f"{g.speed_kmh:g} km/h")
            a.set(title=f"bump {b}", xlabel="time [s]", ylabel=ylabel, xlim=_STUDY_TIME_AXIS_S)
            a.grid(alpha=0.3)
            a.legend(fontsize=7)
        fig.suptitle(suptitle, fontsize=9)
        paths.append(_save(fig, out_dir / f"{stem}.png"))
    # the four wheel displacements, deflections and travel, per bump
    for stem, quantity, ylabel in [("wheel_displacements", "wheel_displacement", "z_u [mm]"),
                                   ("wheel_deflection", "tyre_deflection", "z_u - z_r [mm]"),
                                   ("suspension_travel", "suspension_travel", "z_s - z_u [mm]")]:
        fig, ax = plt.subplots(len(by_bump), 4, figsize=(16, 3.2 * len(by_bump) + 0.4),
                               squeeze=False, sharex=True)
        for row, (b, pts) in zip(ax, by_bump.items()):
            for a, c in zip(row, CORNERS):
                for g in pts:
                    a.plot(g.simulation.t_s, _mm(g.simulation[f"{quantity}_{c}"]),
                           label=f"{g.speed_kmh:g} km/h")
                a.set(title=f"bump {b}, {_CORNER_LABEL[c]}", ylabel=ylabel, xlim=_STUDY_TIME_AXIS_S)
                a.grid(alpha=0.3)
            row[0].legend(fontsize=7)
        for a in ax[-1]:
            a.set(xlabel="time [s]")
        fig.suptitle(suptitle, fontsize=9)
        paths.append(_save(fig, out_dir / f"{stem}.png"))
    paths.append(_plot_rms_vs_speed(grid, out_dir / "rms_body_acceleration_vs_speed.png"))
    paths.append(plot_frf(frf, frf_labels, out_dir / "transfer_functions_tyre_stiffness.png",
                          title="amplitude-frequency curves, all four wheels lifted in phase",
                          note=frf_note))
    return paths


def _plot_rms_vs_speed(grid: list[GridPoint], path: Path) -> Path:
    """RMS body acceleration against speed, one panel per reading of the bump equation:
    unweighted and W_k-weighted at the CG, W_k-weighted at the seat."""
    readings = list(dict.fromkeys(g.reading for g in grid))
    fig, axes = plt.subplots(1, len(readings), figsize=(7 * len(readings), 5), squeeze=False,
                             sharey=True)
    for ax, reading in zip(axes[0], readings):
        for i, (b, pts) in enumerate(_per_bump(grid, reading).items()):
            v = [g.speed_kmh for g in pts]
            ax.plot(v, [g.metrics.comfort.rms_ms2 for g in pts], "o-", color=f"C{i}",
                    label=f"bump {b}, CG unweighted")
            ax.plot(v, [g.metrics.comfort.wk_rms_ms2 for g in pts], "s--", color=f"C{i}",
                    label=f"bump {b}, CG W_k")
            ax.plot(v, [g.metrics.seat_comfort.wk_rms_ms2 for g in pts], "^:", color=f"C{i}",
                    label=f"bump {b}, {pts[0].metrics.seat.name} W_k")
        ax.axhline(0.315, color="k", lw=0.8, ls=":", label="0.315 m/s² (ISO 2631-1 comfort limit)")
        ax.set(xlabel="speed [km/h]")
        ax.set_title(textwrap.fill(_reading_title(reading), 60), fontsize=10)
        ax.grid(alpha=0.3)
    axes[0, 0].legend(fontsize=7, loc="upper left")
    w0, w1 = grid[0].metrics.window_s
    axes[0, 0].set(ylabel="RMS body acceleration [m/s²]")
    needing = sum(g.metrics.seat_comfort.additional_methods_required for g in grid)
    fig.suptitle(f"RMS over {w1 - w0:.1f} s from the front wheels reaching the bump; ISO 2631-1 "
                 f"says the basic method (RMS) is not enough at the seat in {needing} of "
                 f"{len(grid)} cells (MTVV, VDV in bump_study.csv)", fontsize=10)
    return _save(fig, path)


def plot_validation(t_s: np.ndarray, measured: np.ndarray, predicted: np.ndarray, title: str,
                    path: Path) -> Path:
    """Measured against predicted strut-top acceleration, after alignment."""
    fig, ax = plt.subplots(figsize=(9, 4))
    ax.plot(t_s, measured, label="measured", lw=1)
    ax.plot(t_s, predicted, label="predicted (7-DOF model)", lw=1.2)
    ax.set(xlabel="time [s]", ylabel="strut-top acceleration [m/s²]", title=title)
    ax.grid(alpha=0.3)
    ax.legend()
    return _save(fig, path)
