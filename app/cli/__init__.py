"""The `ridewatch` command line.

Each command group lives in its own module with a ``register(subparsers)``
function that adds its sub-commands; a sub-command sets ``func(args) -> int``.
Errors the user can fix (bad arguments, bad values) print one line and exit 2.
"""

from __future__ import annotations

import argparse
import importlib
import os
import sys

# The numerics are many small matrices (14 states, 2 channels): BLAS threads only contend
# with each other and with the service's workers. One thread per process unless set.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

#: Modules under app.cli that contribute command groups, in help order.
COMMAND_MODULES = ("model_commands", "service_commands", "analysis_commands", "ops_commands",
                   "reanalyze_commands")


class CLIError(Exception):
    """An error the user can fix; printed as one line, exit status 2."""


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="ridewatch",
        description="Condition monitoring of suspensions and tyres on a 7-DOF ride model.",
    )
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"app.cli.{name}").register(subparsers)
    return parser


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return int(args.func(args) or 0)
    except (CLIError, ValueError, FileNotFoundError) as exc:
        print(f"ridewatch {args.command}: error: {exc}", file=sys.stderr)
        return 2


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
