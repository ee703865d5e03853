"""How commands print what they did: a result as text or, with ``--json``, as one JSON object;
a list as an aligned table or one JSON object per line; a secret alone on stdout.

One helper per shape, so that every command of a shape prints it the same way, and ``--json``
always means the same: the figures on stdout, machine-readable, and nothing else there.
"""

from __future__ import annotations

import datetime as dt
import json
import sys
from collections.abc import Callable

from pydantic import BaseModel


def print_result(args, result: BaseModel | dict, text: str, *, indent: int | None = None) -> None:
    """``result`` as one JSON object (``--json``; ``indent`` spaces a level, none: one line)
    or ``text``."""
    if not args.json:
        print(text)
    elif isinstance(result, BaseModel):
        print(result.model_dump_json(indent=indent))
    else:
        print(json.dumps(result, indent=indent))


def print_table(args, items: list[BaseModel], columns: dict[str, Callable]) -> None:
    """``items`` as JSON lines (``--json``) or an aligned table of ``columns``, each a header
    and how to show an item's cell."""
    if args.json:
        for item in items:
            print(item.model_dump_json())
        return
    rows = [list(columns)] + [[str(show(item)) for show in columns.values()] for item in items]
    widths = [max(len(row[i]) for row in rows) for i in range(len(columns))]
    for row in rows:
        print("  ".join(cell.ljust(width) for cell, width in zip(row, widths)).rstrip())


def print_secret(args, issued: BaseModel, secret: str, what: str) -> None:
    """``secret`` alone on stdout, so that ``$(ridewatch keys create ...)`` captures it, and
    on stderr that ``what`` it is is shown only now (with ``--json``: ``issued`` as JSON)."""
    if args.json:
        print(issued.model_dump_json())
        return
    print(secret)
    print(f"({what}: shown only now, stored as a hash)", file=sys.stderr)


def when(value: dt.datetime | None) -> str:
    """A time to the second, or ``-`` for none."""
    return value.isoformat(timespec="seconds") if value else "-"
