"""The page's charts: a corner's trends and its transfer functions, baseline against current."""

from __future__ import annotations

from collections.abc import Sequence

from markupsafe import Markup

from app.analysis.schemas import FaultOut
from app.dashboard.schemas import TransferFunctions, Trend
from app.maintenance.schemas import MaintenanceEventOut
from app.web.plots import Series, line_chart

BASELINE, CURRENT = "#37474f", "#c62828"
RATIO_COLOURS = {"tyre_stiffness_ratio": ("tyre stiffness", "#1565c0"),
                 "damper_ratio": ("damper", "#ef6c00"), "spring_ratio": ("spring", "#2e7d32")}
OUTPUT_TITLES = {"body_displacement": "Body displacement above the wheel",
                 "tyre_deflection": "Tyre deflection"}


def _corner(position: str) -> str:
    return position.replace("_", " ")


def trend_charts(trend: Trend, faults: list[FaultOut],
                 events: Sequence[MaintenanceEventOut] = ()) -> list[Markup]:
    """Parameter ratios, wheel-hop and body frequencies of a corner over data time, with its
    faults' detections and the vehicle's maintenance events marked."""
    t = [p.bucket_start for p in trend.points]
    corner = _corner(trend.position)
    markers = [(f.detected_at, f"{f.kind.replace('_', ' ')} detected") for f in faults]
    markers += [(e.at, e.kind.replace("_", " ") + (f" {_corner(e.position)}" if e.position
                                                  else "")) for e in events]
    ratio = line_chart([Series(label, t, [p.mean[q] for p in trend.points], colour)
                        for q, (label, colour) in RATIO_COLOURS.items()],
                       title=f"Parameter ratios, {corner} (mean per {trend.resolution})",
                       x_label="data time (UTC)", y_label="ratio to nominal (1 = as built)",
                       markers=markers)
    wheel = line_chart([Series("wheel-hop peak", t,
                               [p.mean["wheel_hop_frequency_hz"] for p in trend.points],
                               "#6a1b9a")],
                       title=f"Wheel-hop frequency, {corner}", x_label="data time (UTC)",
                       y_label="frequency, Hz", markers=markers)
    body = line_chart([Series("body peak", t, [p.mean["body_frequency_hz"] for p in trend.points],
                              "#00838f")],
                      title=f"Body frequency, {corner}", x_label="data time (UTC)",
                      y_label="frequency, Hz", markers=markers)
    return [ratio, wheel, body]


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
