"""Line charts as inline SVG, built on the server: axes with units, ticks, a legend.

Only presentation attributes (no inline ``style``), so the page's CSP (``default-src 'self'``)
needs no exception. Tick positions come from matplotlib's locators (``MaxNLocator`` for linear
axes, ``AutoDateLocator`` for times); log axes tick at 1-2-5 per decade.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Sequence
from dataclasses import dataclass
from html import escape

from markupsafe import Markup
from matplotlib.dates import AutoDateLocator, date2num, num2date
from matplotlib.ticker import MaxNLocator

WIDTH, HEIGHT = 560, 260
LEFT, RIGHT, TOP, BOTTOM = 62, 24, 48, 44


@dataclass(frozen=True)
class Series:
    """One line: x (floats or UTC datetimes) and y (None breaks the line)."""

    label: str
    x: Sequence
    y: Sequence[float | None]
    colour: str
    dashed: bool = False


def _fmt(v: float) -> str:
    return f"{v:.3g}" if abs(v) < 1e4 else f"{v:.0f}"


def _log_ticks(lo: float, hi: float) -> list[float]:
    ticks = []
    for e in range(math.floor(math.log10(lo)), math.ceil(math.log10(hi)) + 1):
        ticks += [m * 10.0**e for m in (1, 2, 5) if lo <= m * 10.0**e <= hi]
    return ticks


def line_chart(series: Sequence[Series], *, title: str, x_label: str, y_label: str,
               log_x: bool = False, markers: Sequence[tuple] = (),
               y_min: float | None = None) -> Markup:
    """An SVG chart of ``series``; ``markers``: vertical dotted lines (x, label); ``y_min``: the
    lowest value the y axis may show (0 for magnitudes)."""
    times = any(isinstance(x, dt.datetime) for s in series for x in s.x)
    to_num = (lambda x: float(date2num(x))) if times else float
    pts = [[(to_num(x), y) for x, y in zip(s.x, s.y)] for s in series]
    xs = [x for p in pts for x, _ in p]
    ys = [y for p in pts for _, y in p if y is not None and math.isfinite(y)]
    if not xs or not ys:
        return Markup(f'<p class="empty">{escape(title)}: no data yet</p>')
    x0, x1 = min(xs), max(xs)
    if x1 == x0:
        x0, x1 = x0 - 0.5, x1 + 0.5
    y0, y1 = min(ys), max(ys)
    pad = 0.08 * (y1 - y0) if y1 > y0 else max(abs(y0) * 0.05, 1e-3)
    lo = y0 - pad if y_min is None else max(y_min, y0 - pad)
    y_ticks = [t for t in MaxNLocator(5).tick_values(lo, y1 + pad)
               if y_min is None or t >= y_min]
    y0, y1 = min(y_ticks[0], lo), max(y_ticks[-1], y1 + pad)
    fx = (lambda x: math.log10(x)) if log_x else (lambda x: x)
    pw, ph = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM

    def px(x: float) -> float:
        return LEFT + pw * (fx(x) - fx(x0)) / (fx(x1) - fx(x0))

    def py(y: float) -> float:
        return TOP + ph * (1 - (y - y0) / (y1 - y0))

    out = [f'<svg class="chart" viewBox="0 0 {WIDTH} {HEIGHT}" role="img" '
           f'xmlns="http://www.w3.org/2000/svg" aria-label="{escape(title)}">',
           f'<title>{escape(title)}</title>',
           f'<text x="{LEFT}" y="16" font-size="13" font-weight="bold" fill="#212121">'
           f'{escape(title)}</text>',
           f'<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="#ffffff" '
           f'stroke="#9e9e9e"/>']
    for t in y_ticks:
        if y0 <= t <= y1:
            out.append(f'<line x1="{LEFT}" x2="{LEFT + pw}" y1="{py(t):.1f}" y2="{py(t):.1f}" '
                       f'stroke="#e0e0e0"/><text x="{LEFT - 6}" y="{py(t) + 4:.1f}" '
                       f'text-anchor="end" font-size="11" fill="#424242">{_fmt(t)}</text>')
    if times:
        ticks = AutoDateLocator().tick_values(num2date(x0), num2date(x1))
        span_days = x1 - x0
        form = "%d %b" if span_days > 2 else "%d %b %H:%M"
        x_ticks = [(t, num2date(t).strftime(form)) for t in ticks if x0 <= t <= x1]
    else:
        values = _log_ticks(x0, x1) if log_x else MaxNLocator(6).tick_values(x0, x1)
        x_ticks = [(t, _fmt(t)) for t in values if x0 <= t <= x1]
    for t, label in x_ticks:
        out.append(f'<line x1="{px(t):.1f}" x2="{px(t):.1f}" y1="{TOP}" y2="{TOP + ph}" '
                   f'stroke="#eeeeee"/><text x="{px(t):.1f}" y="{TOP + ph + 15}" '
                   f'text-anchor="middle" font-size="11" fill="#424242">{escape(label)}</text>')
    for x, label in ((to_num(x), label) for x, label in markers):
        if x0 <= x <= x1:
            right = px(x) > LEFT + pw / 2  # label on the side with room
            out.append(f'<line x1="{px(x):.1f}" x2="{px(x):.1f}" y1="{TOP}" y2="{TOP + ph}" '
                       f'stroke="#616161" stroke-dasharray="2 3"/><text x="'
                       f'{px(x) - 3 if right else px(x) + 3:.1f}" y="{TOP + 12}" font-size="10" '
                       f'text-anchor="{"end" if right else "start"}" fill="#616161">'
                       f'{escape(label)}</text>')
    for s, p in zip(series, pts):
        segments, current = [], []
        for x, y in p:
            if y is None or not math.isfinite(y):
                segments, current = segments + [current] * bool(current), []
            else:
                current.append(f"{px(x):.1f},{py(y):.1f}")
        segments += [current] * bool(current)
        dash = ' stroke-dasharray="6 4"' if s.dashed else ""
        for seg in segments:
            d = "M" + " L".join(seg) if len(seg) > 1 else f"M{seg[0]} l0.1,0"
            out.append(f'<path d="{d}" fill="none" stroke="{s.colour}" stroke-width="2"'
                       f'{dash} stroke-linecap="round"><title>{escape(s.label)}</title></path>')
    lx = LEFT + 8
    for s in series:  # legend, top left, inside the title band
        dash = ' stroke-dasharray="6 4"' if s.dashed else ""
        out.append(f'<line x1="{lx}" x2="{lx + 18}" y1="{TOP - 10}" y2="{TOP - 10}" '
                   f'stroke="{s.colour}" stroke-width="2"{dash}/>'
                   f'<text x="{lx + 22}" y="{TOP - 6}" font-size="11" fill="#212121">'
                   f'{escape(s.label)}</text>')
        lx += 30 + 6.2 * len(s.label)
    out.append(f'<text x="{LEFT + pw / 2}" y="{HEIGHT - 8}" text-anchor="middle" font-size="12" '
               f'fill="#212121">{escape(x_label)}</text>')
    out.append(f'<text transform="translate(14 {TOP + ph / 2}) rotate(-90)" text-anchor="middle" '
               f'font-size="12" fill="#212121">{escape(y_label)}</text>')
    out.append("</svg>")
    return Markup("".join(out))
