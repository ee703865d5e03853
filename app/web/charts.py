"""The page's charts: a corner's trends, its transfer functions (baseline against current) and
one window's spectra (measured against the fitted model)."""

from __future__ import annotations

from collections.abc import Sequence

from markupsafe import Markup

from app.analysis.schemas import FaultOut
from app.dashboard.schemas import TransferFunctions, Trend, WindowSpectrum
from app.maintenance.schemas import MaintenanceEventOut
from app.web.plots import Annotation, Series, line_chart
from detectors.vocabulary import FAULT_PARAMETERS

BASELINE, CURRENT, MEASURED = "#37474f", "#c62828", "#1565c0"
#: Each fault parameter's ratio column -> its trend's label and colour.
RATIO_COLOURS = {p.ratio_column: (p.name.replace("_", " "), colour)
                 for p, colour in zip(FAULT_PARAMETERS, ("#1565c0", "#ef6c00", "#2e7d32"),
                                      strict=True)}
OUTPUT_TITLES = {"body_displacement": "Body displacement above the wheel",
                 "tyre_deflection": "Tyre deflection"}
#: Room either side of a trend's first and last bucket, a fraction of the time span.
TREND_X_PAD = 0.03


def _corner(position: str) -> str:
    return position.replace("_", " ")


def fault_annotations(faults: Sequence[FaultOut]) -> list[Annotation]:
    """A line where each fault was detected and, once resolved, where it was (data times)."""
    out = []
    for f in faults:
        kind = f.kind.replace("_", " ")
        out.append(Annotation(f.detected_at, f"{kind} ({f.status})", "fault",
                              f"{kind} detected {f.detected_at:%Y-%m-%d %H:%M} UTC, "
                              f"evidence from {f.evidence_from:%H:%M}"))
        if f.resolved_at is not None:
            out.append(Annotation(f.resolved_at, f"{kind} resolved", "resolved",
                                  f"{kind} resolved ({(f.resolution or '').replace('_', ' ')})"
                                  f" {f.resolved_at:%Y-%m-%d %H:%M} UTC"))
    return out


def event_annotations(events: Sequence[MaintenanceEventOut]) -> list[Annotation]:
    """A line at each maintenance event (a tyre inflated, a damper replaced, ...)."""
    out = []
    for e in events:
        what = e.kind.replace("_", " ") + (f" {_corner(e.position)}" if e.position else "")
        out.append(Annotation(e.at, what, "maintenance",
                              f"{what} {e.at:%Y-%m-%d %H:%M} UTC" + (f": {e.note}" if e.note
                                                                     else "")))
    return out


def trend_charts(trend: Trend, annotations: Sequence[Annotation]) -> list[Markup]:
    """Parameter ratios, wheel-hop and body frequencies of a corner over data time: a dot per
    bucket (the mean of its usable windows), a band of -+ the windows' typical std, and the
    ``annotations`` (faults, maintenance events) as vertical lines."""
    t = [p.bucket_start for p in trend.points]
    corner = _corner(trend.position)

    def series(quantity: str, label: str, colour: str) -> Series:
        return Series(label, t, [p.mean[quantity] for p in trend.points], colour,
                      std=[p.mean_std[quantity] for p in trend.points], markers=True)

    common = dict(x_label="data time (UTC)", annotations=annotations, x_pad=TREND_X_PAD)
    return [
        line_chart([series(q, label, colour) for q, (label, colour) in RATIO_COLOURS.items()],
                   title=f"Parameter ratios, {corner} (mean per {trend.resolution})",
                   y_label="ratio to nominal (1 = as built)", **common),
        line_chart([series("wheel_hop_frequency_hz", "wheel-hop peak", "#6a1b9a")],
                   title=f"Wheel-hop frequency, {corner}", y_label="frequency, Hz", **common),
        line_chart([series("body_frequency_hz", "body peak", "#00838f")],
                   title=f"Body frequency, {corner}", y_label="frequency, Hz", **common)]


def transfer_charts(tf: TransferFunctions, current_label: str) -> list[Markup]:
    """|H| per metre of road under the wheel, baseline (solid) against current (dashed)."""
    out = []
    for curve in tf.curves:
        quantity = next(q for q in OUTPUT_TITLES if curve.output.startswith(q))
        position = curve.output[len(quantity) + 1:]
        out.append(line_chart(
            [Series("healthy baseline", tf.f_hz, curve.baseline, BASELINE),
             Series(f"current ({current_label})", tf.f_hz, curve.current, CURRENT, dashed=True)],
            title=f"{OUTPUT_TITLES[quantity]}, {_corner(position)}, per road input {tf.input}",
            x_label="frequency, Hz (log scale)", y_label=f"|H|, {curve.unit}", log_x=True,
            y_min=0.0))
    return out


def spectrum_charts(spectrum: WindowSpectrum) -> list[Markup]:
    """Each channel's power spectral density: Welch's estimate of the window (dots) against the
    model's S(f; theta) at the window's fit and at the corner's baseline (same road)."""
    out = []
    for channel in spectrum.channels:
        series = [Series("measured (Welch)", spectrum.f_hz, channel.measured, MEASURED,
                         markers=True),
                  Series("fitted model", spectrum.f_hz, channel.fitted, CURRENT)]
        if channel.baseline is not None:
            series.append(Series("baseline model", spectrum.f_hz, channel.baseline, BASELINE,
                                 dashed=True))
        out.append(line_chart(series, title=f"{channel.title}, {_corner(spectrum.position)}",
                              x_label="frequency, Hz (log scale)",
                              y_label=f"PSD, {channel.unit}", log_x=True, log_y=True))
    return out
