"""Option types that refuse a value where it is declared, so argparse names the option.

``bounded(low, high, unit)`` takes a number in a physically meaningful range: argparse then
answers ``argument --height-m: 70 is outside (0, 0.3] m`` and exits 2 before any work.
``output_file``, ``output_directory`` and ``input_file`` check the directory or the file;
``assignment`` reads ``NAME=NUMBER`` (``--param k_f=36000``). The ``--json`` options' help texts
are here too, so that every command says the same of the same output.
"""

from __future__ import annotations

import argparse
import datetime as dt
import math
from collections.abc import Callable
from pathlib import Path

#: Help of a ``--json`` that prints one JSON object, or one per line for a list.
JSON_OBJECT_HELP = "the result as one JSON object"
JSON_LINES_HELP = "one JSON object per line"


def bounded(low: float, high: float, unit: str = "", *, low_open: bool = True,
            integer: bool = False) -> Callable[[str], float]:
    """A type for a finite number in ``(low, high]`` (``[low, high]`` if not ``low_open``)."""
    kind = int if integer else float
    shown = f"{'(' if low_open else '['}{low:g}, {high:g}]" + (f" {unit}" if unit else "")

    def parse(text: str) -> float:
        try:
            value = kind(text)
        except ValueError:
            raise argparse.ArgumentTypeError(
                f"{text!r} is not {'an integer' if integer else 'a number'}") from None
        inside = (low < value if low_open else low <= value) and value <= high
        if not (math.isfinite(value) and inside):
            raise argparse.ArgumentTypeError(f"{text} is outside {shown}")
        return value

    parse.__name__ = f"number in {shown}"
    return parse


def number_list(low: float, high: float, unit: str = "") -> Callable[[str], list[float]]:
    """Comma-separated numbers, each in ``(low, high]``."""
    one = bounded(low, high, unit)

    def parse(text: str) -> list[float]:
        values = [one(x.strip()) for x in text.split(",") if x.strip()]
        if not values:
            raise argparse.ArgumentTypeError("expected comma-separated numbers")
        return values

    return parse


#: The contract's range of a node's sample rate (``simulate drive``, ``demo``).
NODE_RATE_HZ = bounded(100.0, 10_000.0, "Hz", low_open=False)


def assignment(text: str) -> tuple[str, float]:
    """``NAME=NUMBER`` -> (NAME, NUMBER): a parameter override or a node's sensitivity."""
    name, sep, value = text.partition("=")
    if not sep:
        raise argparse.ArgumentTypeError(f"expected NAME=NUMBER, got {text!r}")
    return name.strip(), number(value, name.strip())


def number(text: str, what: str) -> float:
    """``text`` as a float; ``what`` names it in the refusal."""
    try:
        return float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"{what} {text!r} is not a number") from None


def output_file(text: str) -> Path:
    """A file to write, in a directory that exists."""
    path = Path(text)
    directory = path.expanduser().resolve().parent
    if not directory.is_dir():
        raise argparse.ArgumentTypeError(f"directory {directory} does not exist")
    return path


def output_directory(text: str) -> Path:
    """A directory to write into (created with its parents if missing), not a file."""
    path = Path(text)
    if path.exists() and not path.is_dir():
        raise argparse.ArgumentTypeError(f"{path} exists and is not a directory")
    return path


def input_file(text: str) -> Path:
    """A file to read, which exists."""
    path = Path(text)
    if not path.is_file():
        raise argparse.ArgumentTypeError(f"no file {path}")
    return path


def aware_time(text: str) -> dt.datetime:
    """An ISO 8601 time with a zone (2026-12-12T10:00:00Z)."""
    try:
        value = dt.datetime.fromisoformat(text)
    except ValueError:
        raise argparse.ArgumentTypeError(
            f"{text!r} is not an ISO 8601 time (e.g. 2026-12-12T10:00:00Z)") from None
    if value.tzinfo is None:
        raise argparse.ArgumentTypeError(f"{text!r} has no time zone (e.g. 2026-12-12T10:00:00Z)")
    return value
