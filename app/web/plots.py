"""Line charts as inline SVG, built on the server: axes with units, ticks, a legend, a marker on
every data point, error bands, annotations.

Only presentation attributes (no inline ``style``), so the page's CSP (``default-src 'self'``)
needs no exception. Tick positions come from matplotlib's locators (``MaxNLocator`` for linear
axes, ``AutoDateLocator`` for times, labelled by ``ConciseDateFormatter``: times of day, the
date where the day changes); log axes tick at 1-2-5 per decade, or at powers of ten over many
decades. A tick label is never drawn over another or past the chart's edge: the densest set of
ticks whose labels fit (estimated at :data:`CHAR_W` per character) is taken, and a label that
would still collide is left out. Numeric labels carry as many decimals as the tick step needs,
so no two read the same.
"""

from __future__ import annotations

import datetime as dt
import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from html import escape

from markupsafe import Markup
from matplotlib.dates import AutoDateLocator, ConciseDateFormatter, date2num, num2date
from matplotlib.ticker import MaxNLocator

WIDTH, HEIGHT = 560, 270
LEFT, RIGHT, TOP, BOTTOM = 66, 24, 48, 48
TICK_FONT_PX = 11
#: Width of one character of a tick label, px: DejaVu Sans digits are 0.64 em, rounded up so
#: that the estimate errs towards fewer labels.
CHAR_W = 0.66 * TICK_FONT_PX
#: Least gap between two tick labels, px.
LABEL_GAP = 8
MARKER_R = 2.6
#: Annotation colours by kind (anything else is grey).
ANNOTATION_COLOURS = {"fault": "#c62828", "resolved": "#78909c", "maintenance": "#2e7d32"}
#: Rows of annotation labels at the plot's top before a label is left to its tooltip.
ANNOTATION_ROWS = 3
_DATE_FORMATS = dict(
    formats=["%Y", "%b %Y", "%d %b", "%H:%M", "%H:%M", "%H:%M:%S"],
    zero_formats=["", "%Y", "%b %Y", "%d %b", "%H:%M", "%H:%M"],
    offset_formats=["", "%Y", "%Y", "%d %b %Y", "%d %b %Y", "%d %b %Y"])


@dataclass(frozen=True)
class Series:
    """One line: x (floats or UTC datetimes) and y (None breaks the line); ``std``: a band of
    y -+ std; ``markers``: a dot on every point (data, not a model's curve)."""

    label: str
    x: Sequence
    y: Sequence[float | None]
    colour: str
    dashed: bool = False
    std: Sequence[float | None] | None = None
    markers: bool = False


@dataclass(frozen=True)
class Annotation:
    """A vertical line at ``at`` with a label: a fault detected, a maintenance event, ...;
    ``kind`` picks its colour (:data:`ANNOTATION_COLOURS`), ``detail`` its tooltip."""

    at: dt.datetime | float
    label: str
    kind: str
    detail: str = ""


@dataclass(frozen=True)
class Tick:
    value: float
    label: str


def label_width(label: str) -> float:
    """Estimated width of a tick label, px."""
    return CHAR_W * len(label)


def fit_x_ticks(candidates: Sequence[Sequence[Tick]], px: Callable[[float], float],
                lo_px: float, hi_px: float) -> list[Tick]:
    """The first tick set of ``candidates`` (densest first) whose labels, centred on their
    ticks, neither overlap (by :data:`LABEL_GAP`) nor cross [``lo_px``, ``hi_px``]; of the last
    set, if none fits, the labels that do (greedy from the left)."""
    for ticks in candidates:
        kept = _non_overlapping(ticks, px, lo_px, hi_px)
        if len(kept) == len(ticks):
            return kept
    return _non_overlapping(candidates[-1], px, lo_px, hi_px) if candidates else []


def _non_overlapping(ticks: Sequence[Tick], px, lo_px: float, hi_px: float) -> list[Tick]:
    kept, right = [], -math.inf
    for t in ticks:
        half = label_width(t.label) / 2
        x = px(t.value)
        if x - half >= max(lo_px, right + LABEL_GAP) and x + half <= hi_px:
            kept.append(t)
            right = x + half
    return kept


def _decimals(step: float) -> int:
    return max(0, -math.floor(math.log10(step) + 1e-9)) if step > 0 else 0


def numeric_ticks(values: Sequence[float]) -> list[Tick]:
    """Ticks at ``values`` (evenly spaced), labelled with the decimals their step needs."""
    values = list(values)
    step = min((b - a for a, b in zip(values, values[1:])), default=0.0)
    if any(abs(v) >= 1e5 for v in values) or 0 < step < 1e-4:
        return [Tick(v, f"{v:.2g}") for v in values]
    d = _decimals(step)
    return [Tick(v, f"{v:.{d}f}".replace("-", "\u2212")) for v in values]


def log_ticks(lo: float, hi: float) -> list[Tick]:
    """1-2-5 per decade over up to three decades, else the powers of ten."""
    e0, e1 = math.floor(math.log10(lo)), math.ceil(math.log10(hi))
    mantissas = (1, 2, 5) if e1 - e0 <= 3 else (1,)
    ticks = [m * 10.0**e for e in range(e0, e1 + 1) for m in mantissas if lo <= m * 10.0**e <= hi]
    return [Tick(t, f"{t:g}" if -3 <= math.log10(t) < 5 else f"1e{round(math.log10(t))}")
            for t in ticks]


def time_ticks(x0: float, x1: float) -> tuple[list[list[Tick]], str]:
    """Candidate time tick sets, densest first, and the axis offset (the date, or the year)."""
    out, offset = [], ""
    for n in (9, 7, 5, 4, 3):
        locator = AutoDateLocator(minticks=2, maxticks=n)
        values = [v for v in locator.tick_values(num2date(x0), num2date(x1)) if x0 <= v <= x1]
        formatter = ConciseDateFormatter(locator, **_DATE_FORMATS)
        labels = formatter.format_ticks(values) if values else []
        offset = offset or formatter.get_offset()
        out.append([Tick(v, label) for v, label in zip(values, labels)])
    return out, offset


def _y_ticks(lo: float, hi: float, log_y: bool, y_min: float | None) -> list[Tick]:
    if log_y:
        return log_ticks(lo, hi)
    for n in (6, 5, 4, 3):
        ticks = numeric_ticks([t for t in MaxNLocator(n).tick_values(lo, hi)
                               if y_min is None or t >= y_min])
        if len({t.label for t in ticks}) == len(ticks):
            return ticks
    return ticks


def _finite(v) -> bool:
    return v is not None and math.isfinite(v)


def line_chart(series: Sequence[Series], *, title: str, x_label: str, y_label: str,
               log_x: bool = False, log_y: bool = False,
               annotations: Sequence[Annotation] = (), y_min: float | None = None,
               x_pad: float = 0.0) -> Markup:
    """An SVG chart of ``series``; ``annotations``: labelled vertical lines (those outside the
    data's x range are left out); ``y_min``: the lowest value the y axis may show (0 for
    magnitudes); ``x_pad``: room left of the first and right of the last point, a fraction
    of the x span (so that a bucket's dot is not drawn on the frame)."""
    times = any(isinstance(x, dt.datetime) for s in series for x in s.x)
    to_num = (lambda x: float(date2num(x))) if times else float
    pts = [[(to_num(x), y, (s.std[k] if s.std is not None else None))
            for k, (x, y) in enumerate(zip(s.x, s.y))] for s in series]
    xs = [x for p in pts for x, y, _ in p if _finite(y)]
    ys = [v for p in pts for _, y, sd in p if _finite(y)
          for v in ((y, y - sd, y + sd) if _finite(sd) else (y,))]
    if log_y:
        ys = [v for v in ys if v > 0]
    if not xs or not ys:
        return Markup(f'<p class="empty">{escape(title)}: no data in this range</p>')
    x0, x1 = min(xs), max(xs)
    if x1 == x0:
        half = 1 / 48 if times else 0.5  # a lone point: half an hour (or 0.5) either side
        x0, x1 = x0 - half, x1 + half
    elif x_pad:
        x0, x1 = x0 - x_pad * (x1 - x0), x1 + x_pad * (x1 - x0)
    y0, y1 = min(ys), max(ys)
    if log_y:
        y0, y1 = 10 ** math.floor(math.log10(y0)), 10 ** math.ceil(math.log10(y1))
    else:
        pad = 0.08 * (y1 - y0) if y1 > y0 else max(abs(y0) * 0.05, 1e-3)
        y0 = y0 - pad if y_min is None else max(y_min, y0 - pad)
        y1 = y1 + pad
    y_ticks = _y_ticks(y0, y1, log_y, y_min)
    if not log_y and y_ticks:
        y0, y1 = min(y_ticks[0].value, y0), max(y_ticks[-1].value, y1)
    fx = math.log10 if log_x else (lambda x: x)
    fy = math.log10 if log_y else (lambda y: y)
    pw, ph = WIDTH - LEFT - RIGHT, HEIGHT - TOP - BOTTOM

    def px(x: float) -> float:
        return LEFT + pw * (fx(x) - fx(x0)) / (fx(x1) - fx(x0))

    def py(y: float) -> float:
        return TOP + ph * (1 - (fy(y) - fy(y0)) / (fy(y1) - fy(y0)))

    out = [f'<svg class="chart" viewBox="0 0 {WIDTH} {HEIGHT}" role="img" '
           f'xmlns="http://www.w3.org/2000/svg" aria-label="{escape(title)}">',
           f'<title>{escape(title)}</title>',
           f'<text x="{LEFT}" y="16" font-size="13" font-weight="bold" fill="#212121">'
           f'{escape(title)}</text>',
           f'<rect x="{LEFT}" y="{TOP}" width="{pw}" height="{ph}" fill="#ffffff" '
           f'stroke="#9e9e9e"/>']
    for t in y_ticks:
        if y0 <= t.value <= y1:
            out.append(f'<line x1="{LEFT}" x2="{LEFT + pw}" y1="{py(t.value):.1f}" '
                       f'y2="{py(t.value):.1f}" stroke="#e0e0e0"/><text class="ytick" '
                       f'x="{LEFT - 6}" y="{py(t.value) + 4:.1f}" text-anchor="end" '
                       f'font-size="{TICK_FONT_PX}" fill="#424242">{escape(t.label)}</text>')
    offset = ""
    if times:
        candidates, offset = time_ticks(x0, x1)
    elif log_x:
        candidates = [log_ticks(x0, x1)]
    else:
        candidates = [numeric_ticks([v for v in MaxNLocator(n).tick_values(x0, x1)
                                     if x0 <= v <= x1]) for n in (7, 5, 3)]
    for t in fit_x_ticks(candidates, px, 2.0, WIDTH - 2.0):
        out.append(f'<line x1="{px(t.value):.1f}" x2="{px(t.value):.1f}" y1="{TOP}" '
                   f'y2="{TOP + ph}" stroke="#eeeeee"/><text class="xtick" '
                   f'x="{px(t.value):.1f}" y="{TOP + ph + 15}" text-anchor="middle" '
                   f'font-size="{TICK_FONT_PX}" fill="#424242">{escape(t.label)}</text>')
    out += _annotations(annotations, to_num, x0, x1, px, ph)
    for s, p in zip(series, pts):
        out += _series(s, p, px, py, log_y)
    out += _legend(series)
    axis = f"{x_label}, {offset}" if offset else x_label
    out.append(f'<text x="{LEFT + pw / 2}" y="{HEIGHT - 8}" text-anchor="middle" font-size="12" '
               f'fill="#212121">{escape(axis)}</text>')
    out.append(f'<text transform="translate(14 {TOP + ph / 2}) rotate(-90)" text-anchor="middle" '
               f'font-size="12" fill="#212121">{escape(y_label)}</text>')
    out.append("</svg>")
    return Markup("".join(out))


def _runs(p: list[tuple], log_y: bool) -> list[list[tuple]]:
    """The points split where y is missing (or not positive on a log axis)."""
    runs, current = [], []
    for point in p:
        if _finite(point[1]) and (point[1] > 0 or not log_y):
            current.append(point)
        elif current:
            runs, current = runs + [current], []
    return runs + [current] * bool(current)


def _series(s: Series, p: list[tuple], px, py, log_y: bool) -> list[str]:
    out = []
    for run in _runs(p, log_y):
        band = [(x, y, sd) for x, y, sd in run if _finite(sd)]
        if band:
            upper = [f"{px(x):.1f},{py(y + sd):.1f}" for x, y, sd in band]
            lower = [f"{px(x):.1f},{py(max(y - sd, 1e-300) if log_y else y - sd):.1f}"
                     for x, y, sd in reversed(band)]
            out.append(f'<path class="band" d="M{" L".join(upper + lower)} Z" '
                       f'fill="{s.colour}" fill-opacity="0.16" stroke="none"/>')
        if len(run) > 1:
            d = "M" + " L".join(f"{px(x):.1f},{py(y):.1f}" for x, y, _ in run)
            dash = ' stroke-dasharray="6 4"' if s.dashed else ""
            out.append(f'<path d="{d}" fill="none" stroke="{s.colour}" stroke-width="2"'
                       f'{dash} stroke-linecap="round"><title>{escape(s.label)}</title></path>')
        if s.markers or len(run) == 1:
            out += [f'<circle class="point" cx="{px(x):.1f}" cy="{py(y):.1f}" r="{MARKER_R}" '
                    f'fill="{s.colour}"><title>{escape(s.label)}: {y:.4g}'
                    f'{f" ± {sd:.2g}" if _finite(sd) else ""}</title></circle>'
                    for x, y, sd in run]
    return out


def _annotations(annotations: Sequence[Annotation], to_num, x0: float, x1: float, px,
                 ph: float) -> list[str]:
    """Dashed vertical lines; labels on up to :data:`ANNOTATION_ROWS` rows at the plot's top,
    each on the first row where it clears the labels before it (else only in the tooltip)."""
    out, row_right = [], [-math.inf] * ANNOTATION_ROWS
    for a in sorted(annotations, key=lambda a: to_num(a.at)):
        x = to_num(a.at)
        if not x0 <= x <= x1:
            continue
        colour = ANNOTATION_COLOURS.get(a.kind, "#616161")
        tip = escape(a.detail or a.label)
        out.append(f'<line class="annotation annotation-{escape(a.kind)}" x1="{px(x):.1f}" '
                   f'x2="{px(x):.1f}" y1="{TOP}" y2="{TOP + ph}" stroke="{colour}" '
                   f'stroke-width="1.5" stroke-dasharray="3 3"><title>{tip}</title></line>')
        width = 6.0 * len(a.label)
        left_px = px(x) + 3 if px(x) + 3 + width <= LEFT + (WIDTH - LEFT - RIGHT) \
            else px(x) - 3 - width
        row = next((r for r, right in enumerate(row_right) if left_px >= right + 4), None)
        if row is None:
            continue
        row_right[row] = left_px + width
        out.append(f'<text x="{left_px:.1f}" y="{TOP + 12 + 12 * row}" font-size="10" '
                   f'fill="{colour}"><title>{tip}</title>{escape(a.label)}</text>')
    return out


def _legend(series: Sequence[Series]) -> list[str]:
    """Top left, inside the title band; a band's meaning once if any series has one."""
    out, lx = [], LEFT + 8
    for s in series:
        dash = ' stroke-dasharray="6 4"' if s.dashed else ""
        out.append(f'<line x1="{lx}" x2="{lx + 18}" y1="{TOP - 10}" y2="{TOP - 10}" '
                   f'stroke="{s.colour}" stroke-width="2"{dash}/>'
                   + (f'<circle cx="{lx + 9}" cy="{TOP - 10}" r="{MARKER_R}" '
                      f'fill="{s.colour}"/>' if s.markers else "")
                   + f'<text x="{lx + 22}" y="{TOP - 6}" font-size="11" fill="#212121">'
                   f'{escape(s.label)}</text>')
        lx += 30 + 6.2 * len(s.label)
    if any(s.std is not None for s in series):
        out.append(f'<text x="{WIDTH - RIGHT}" y="{TOP - 6}" text-anchor="end" font-size="10" '
                   f'fill="#616161">band: ± 1 std</text>')
    return out
