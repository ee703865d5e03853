"""What span of data time a vehicle page shows, at what resolution, and how often it reloads.

A preset (``1h`` ... ``365d``) ends at the vehicle's latest analysed data time, so a page left
open with auto-refresh follows the data as it arrives; ``from``/``to`` (the form's
``datetime-local`` fields, read as UTC) fix a span. The resolution ``auto`` is the finest
trend bucket that gives at most :data:`MAX_POINTS` points over the span the corner's windows
actually cover (a 16-minute drive is 16 one-minute points, not two hourly ones).
"""

from __future__ import annotations

import datetime as dt
from dataclasses import dataclass

from app.dashboard.schemas import RESOLUTIONS_S

PRESETS = {"1h": dt.timedelta(hours=1), "6h": dt.timedelta(hours=6),
           "24h": dt.timedelta(days=1), "7d": dt.timedelta(days=7),
           "30d": dt.timedelta(days=30), "365d": dt.timedelta(days=365)}
DEFAULT_PRESET = "7d"
#: Auto-refresh periods offered, s (0: off).
REFRESH_S = (0, 30, 60, 300)
#: Most trend points ``auto`` gives.
MAX_POINTS = 400
AUTO = "auto"
FORM_TIME = "%Y-%m-%dT%H:%M"


@dataclass(frozen=True)
class Span:
    """[since, until) of data time; ``preset`` when it came from one; ``error``: why the
    asked-for span was not taken (the default is shown instead)."""

    since: dt.datetime
    until: dt.datetime
    preset: str | None
    error: str | None = None

    @property
    def form_from(self) -> str:
        return self.since.strftime(FORM_TIME)

    @property
    def form_to(self) -> str:
        return self.until.strftime(FORM_TIME)


def _form_time(text: str, name: str) -> dt.datetime:
    try:
        value = dt.datetime.fromisoformat(text)
    except ValueError:
        raise ValueError(f"{name} is not a time (YYYY-MM-DDTHH:MM, UTC)") from None
    return value.replace(tzinfo=dt.UTC) if value.tzinfo is None else value


def span(latest: dt.datetime, preset: str | None, from_text: str | None, to_text: str | None,
         max_span: dt.timedelta) -> Span:
    """The span asked for: ``from``/``to`` when both are given, else the preset ending just
    after ``latest`` (the vehicle's latest data time)."""
    end = latest + dt.timedelta(seconds=1)
    default = Span(end - PRESETS[DEFAULT_PRESET], end, DEFAULT_PRESET)
    if from_text and to_text:
        try:
            since, until = _form_time(from_text, "from"), _form_time(to_text, "to")
        except ValueError as exc:
            return Span(default.since, default.until, default.preset, str(exc))
        if not since < until:
            return Span(default.since, default.until, default.preset, "from must be before to")
        if until - since > max_span:
            return Span(default.since, default.until, default.preset,
                        f"a span of at most {max_span.days} days")
        return Span(since, until, None)
    if preset in PRESETS:
        return Span(end - PRESETS[preset], end, preset)
    return default


def auto_resolution(extent: dt.timedelta) -> str:
    """The finest resolution with at most :data:`MAX_POINTS` buckets over ``extent``."""
    return next((r for r, width_s in RESOLUTIONS_S.items()
                 if extent.total_seconds() / width_s <= MAX_POINTS), list(RESOLUTIONS_S)[-1])


def refresh_s(value: int | None) -> int:
    return value if value in REFRESH_S else 0
