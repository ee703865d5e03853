"""The `ridewatch` command line.

Each command group lives in its own module with a ``register(subparsers)``
function that adds its sub-commands; a sub-command sets ``func(args) -> int``.

Errors the user can fix print one line and exit 2: argparse's (an option's type or
range, checked where the option is declared) and :class:`CLIError`, which commands
raise for bad values, an unusable database URL or setting, a missing directory
(:mod:`app.cli.database` for the database). Anything else is a bug and keeps its
traceback (exit 1): a ``ValueError`` from deep inside is not taken for the user's.
A reader that closes the pipe early (``| head``) ends the command with one line and
exit 2. SIGTERM ends a command as Ctrl-C does, by an exception, so that what it
started (a throwaway PostgreSQL server, temporary files) is cleaned up on the way out.
"""

from __future__ import annotations

import argparse
import importlib
import importlib.metadata
import os
import signal
import sys
import threading

# The numerics are many small matrices (14 states, 2 channels): BLAS threads only contend
# with each other and with the service's workers. One thread per process unless set.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

#: Modules under app.cli that contribute command groups, in help order.
COMMAND_MODULES = ("model_commands", "service_commands", "admin_commands", "analysis_commands",
                   "ops_commands", "reanalyze_commands", "export_commands",
                   "notification_commands")


class CLIError(Exception):
    """An error the user can fix; printed as one line, exit status 2."""


class UsageError(CLIError):
    """argparse's complaint about the command line (an unknown option, a value out of range)."""


class Parser(argparse.ArgumentParser):
    """argparse, with its errors raised as :class:`UsageError` (one line, no usage dump)."""

    def error(self, message: str):
        raise UsageError(f"{message} (see {self.prog} --help)")


def build_parser() -> argparse.ArgumentParser:
    parser = Parser(
        prog="ridewatch",
        description="Condition monitoring of suspensions and tyres on a 7-DOF ride model.",
    )
    parser.add_argument("--version", action="version",
                        version=f"ridewatch {importlib.metadata.version('ridewatch')}")
    subparsers = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    for name in COMMAND_MODULES:
        importlib.import_module(f"app.cli.{name}").register(subparsers)
    return parser


class Terminated(KeyboardInterrupt):
    """SIGTERM or SIGINT, raised in the main thread so that ``with`` blocks and ``finally``
    clauses run; ``signum`` is which."""

    def __init__(self, signum: int):
        super().__init__(signal.Signals(signum).name)
        self.signum = signal.Signals(signum)


#: The signals that end a command, each recorded when it arrives (:func:`_terminate`).
STOP_SIGNALS = (signal.SIGTERM, signal.SIGINT)
_received: list[signal.Signals] = []


def _terminate(signum, _frame) -> None:
    """Record the signal, then raise it. The record holds even where a library turns the
    exception into one of its own and carries on (a PostgreSQL driver cancels the query in
    flight on KeyboardInterrupt and raises a query-cancelled error): the command still ends
    as interrupted, with its cleanup done."""
    _received.append(signal.Signals(signum))
    raise Terminated(signum)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except UsageError as exc:
        print(f"ridewatch: error: {exc}", file=sys.stderr)
        return 2
    in_main_thread = threading.current_thread() is threading.main_thread()
    previous = ({s: signal.signal(s, _terminate) for s in STOP_SIGNALS} if in_main_thread
                else {})
    _received.clear()
    try:
        status = int(args.func(args) or 0)
        sys.stdout.flush()  # a closed pipe shows here, not at exit
        if _received:  # raised, and swallowed by a library on its way up
            raise Terminated(_received[0])
        return status
    except CLIError as exc:
        print(f"ridewatch {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except BrokenPipeError:
        # Python flushes stdout again at exit: point it at /dev/null so that nothing is left
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        print(f"ridewatch {args.command}: error: output closed early (broken pipe)",
              file=sys.stderr)
        return 2
    except KeyboardInterrupt as exc:
        signum = exc.signum if isinstance(exc, Terminated) else signal.SIGINT
        print(f"ridewatch {args.command}: interrupted ({signum.name})", file=sys.stderr)
        return 128 + signum
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
