"""The `ridewatch` command line.

Each top-level command or group has its own module, named after it (``app.cli.model`` holds
``ridewatch model ...``), with a ``register(subparsers)`` function that adds it; a command sets
``func(args) -> int``. What several share is in small modules of their own: option types
(:mod:`app.cli.options`), opening the database and calling a service on it
(:mod:`app.cli.database`), printing a result, a table or a secret (:mod:`app.cli.output`) and
the physics commands' vehicle and bump options (:mod:`app.cli.physics`). A module imports what
a command needs inside the command, so that ``ridewatch --help`` loads little.

Errors the user can fix print one line and exit 2: argparse's (an option's type or
range, checked where the option is declared) and :class:`CLIError`, which commands
raise for bad values, an unusable database URL or setting, a missing directory, or a
service's refusal (:mod:`app.cli.database`). Anything else is a bug and keeps its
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
from collections.abc import Callable

# The numerics are many small matrices (14 states, 2 channels): BLAS threads only contend
# with each other and with the service's workers. One thread per process unless set.
os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")
os.environ.setdefault("OMP_NUM_THREADS", "1")
os.environ.setdefault("MKL_NUM_THREADS", "1")

#: The modules under app.cli of the top-level commands, each named after its command, in help
#: order.
COMMAND_MODULES = ("model", "simulate", "study", "validate", "bench", "serve", "db", "keys",
                   "vehicles", "worker", "demo", "retention", "reanalyze", "export", "webhooks")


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


def run_until_stopped(run_forever: Callable[[threading.Event], object]) -> None:
    """``run_forever(stop)`` until SIGINT or SIGTERM sets ``stop``: a long-running loop (a
    worker, a deliverer) ends after the step it is in, committed, instead of being interrupted
    inside it."""
    stop = threading.Event()
    for s in STOP_SIGNALS:
        signal.signal(s, lambda *_: stop.set())
    run_forever(stop)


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
