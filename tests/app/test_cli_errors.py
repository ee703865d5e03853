"""One-line errors and honest exit codes of `ridewatch`, run as a real process.

A user error (argparse's, or :class:`app.cli.CLIError`) is one line on stderr and exit 2; a
bug keeps its traceback and exit 1; SIGTERM cleans up what the command started.
"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import pytest

from app.tools.postgres import find_bindir

RIDEWATCH = str(Path(sys.executable).with_name("ridewatch"))


def run(*argv: str, env: dict | None = None, stdout=subprocess.PIPE) -> subprocess.CompletedProcess:
    return subprocess.run([RIDEWATCH, *argv], env={**os.environ, **(env or {})}, stdout=stdout,
                          stderr=subprocess.PIPE, text=True, cwd=tempfile.gettempdir())


def one_line_error(result: subprocess.CompletedProcess) -> str:
    assert result.returncode == 2, result.stderr
    assert "Traceback" not in result.stderr
    (line,) = result.stderr.strip().splitlines()
    return line


@pytest.mark.slow
@pytest.mark.parametrize("url, cause", [
    ("not a url", "is not a SQLAlchemy URL"),
    ("postgres://someone:hunter2@localhost/db", "Can't load plugin"),
    ("postgresql+psycopg://someone:hunter2@127.0.0.1:1/db", "cannot reach the database"),
    ("sqlite:////nonexistent-dir/ridewatch.db", "directory /nonexistent-dir does not exist"),
], ids=["unparseable", "no-driver", "unreachable", "missing-directory"])
def test_a_bad_database_url_is_one_line_naming_the_cause(url, cause):
    for argv in (["db", "upgrade"], ["keys", "list"]):
        line = one_line_error(run(*argv, env={"RIDEWATCH_DATABASE_URL": url}))
        assert cause in line and "hunter2" not in line


@pytest.mark.slow
@pytest.mark.parametrize("argv, variable, value", [
    (["keys", "list"], "RIDEWATCH_DB_LOCK_TIMEOUT_S", "-1"),
    (["serve"], "RIDEWATCH_SESSION_SECRET", "too-short"),
    (["worker", "--until-idle"], "RIDEWATCH_WORKER_POLL_INTERVAL_S", "0"),
    (["retention", "apply"], "RIDEWATCH_RETENTION_DAYS", "many"),
], ids=["service", "dashboard", "worker", "retention"])
def test_an_invalid_setting_is_one_line_naming_the_variable(argv, variable, value):
    """Each settings class a command reads (the service's, and the dashboard's, the worker's
    and retention's own) is read through the same refusal, before any work."""
    line = one_line_error(run(*argv, env={variable: value}))
    assert line.startswith(f"ridewatch {argv[0]}: error: {variable}:")


@pytest.mark.slow
def test_serving_several_workers_without_a_shared_session_secret_is_one_line():
    env = {k: v for k, v in os.environ.items() if k != "RIDEWATCH_SESSION_SECRET"}
    result = subprocess.run([RIDEWATCH, "serve", "--workers", "2"], env=env,
                            capture_output=True, text=True, cwd=tempfile.gettempdir())
    assert "set RIDEWATCH_SESSION_SECRET (32+ characters)" in one_line_error(result)


@pytest.mark.slow
@pytest.mark.parametrize("argv, option, shown", [
    (["simulate", "bump", "--height-m", "70", "--length-m", "0.5", "--speed-kmh", "16"],
     "--height-m", "(0, 0.3] m"),
    (["simulate", "bump", "--height-m", "0.05", "--length-m", "0.5", "--speed-kmh", "900"],
     "--speed-kmh", "(0, 250] km/h"),
    (["simulate", "bump", "--height-m", "0.05", "--length-m", "0.01", "--speed-kmh", "16"],
     "--length-m", "[0.05, 50] m"),
    (["model", "frf", "--output", "heave", "--input", "all", "--n-freq", "0"], "--n-freq",
     "[2, 100000]"),
    (["model", "frf", "--output", "heave", "--input", "all", "--tyre-stiffness-scale", "1,-1"],
     "--tyre-stiffness-scale", "(0, 2]"),
    (["simulate", "bump", "--height-m", "0.05", "--length-m", "0.5", "--speed-kmh", "16",
      "--plot", "/nonexistent-dir/bump.png"], "--plot", "/nonexistent-dir does not exist"),
])
def test_a_value_out_of_range_names_the_option_and_the_range(argv, option, shown):
    line = one_line_error(run(*argv))
    assert f"argument {option}:" in line and shown in line


@pytest.mark.slow
def test_a_closed_pipe_is_one_line_not_a_traceback():
    """The reader is gone before the command writes (as `| head -c 10` is once it has its
    bytes): the write fails with EPIPE, whatever the size of the output."""
    read_end, write_end = os.pipe()
    os.close(read_end)
    try:
        result = run("model", "modes", "--json", stdout=write_end)
    finally:
        os.close(write_end)
    assert one_line_error(result) == "ridewatch model: error: output closed early (broken pipe)"


#: Bugs planted in a command: Python code run before ``main``, the command, and what the
#: traceback says was raised.
BUGS = {
    "ValueError in a command": (
        "import app.cli.model as m\n"
        "m.cmd_modes = lambda args: int('not a number')\n",
        ["model", "modes"], "ValueError: invalid literal"),
    "project error outside a service call": (
        "import app.cli.model as m\n"
        "from app.core.errors import NotFound\n"
        "def cmd_modes(args):\n"
        "    raise NotFound('no such mode')\n"
        "m.cmd_modes = cmd_modes\n",
        ["model", "modes"], "app.core.errors.NotFound: no such mode"),
    "pydantic error inside a service": (
        "from app.auth import service\n"
        "from app.vehicles.schemas import VehicleIn\n"
        "assert app.cli.main(['db', 'upgrade']) == 0\n"
        "service.issue = lambda *args, **kwargs: VehicleIn.model_validate({})\n",
        ["keys", "create", "--role", "reader"],
        "ValidationError: 2 validation errors for VehicleIn"),
}


@pytest.mark.slow
@pytest.mark.parametrize("bug", BUGS)
def test_a_bug_keeps_its_traceback_and_exit_1(bug, tmp_path):
    """An exception from inside a command is not the user's: not a ValueError, not one of
    the project's own errors that no service call raised, not a pydantic error a service
    raised (pydantic's errors are ValueErrors; only the command's own input is read as
    the user's)."""
    plant, argv, raised = BUGS[bug]
    code = f"import sys\nimport app.cli\n{plant}sys.exit(app.cli.main({argv!r}))\n"
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True,
                            env={**os.environ,
                                 "RIDEWATCH_DATABASE_URL": f"sqlite:///{tmp_path / 'bug.db'}"})
    assert result.returncode == 1, result.stderr
    assert "Traceback" in result.stderr and raised in result.stderr
    assert f"ridewatch {argv[0]}: error:" not in result.stderr


@pytest.mark.slow
@pytest.mark.skipif(find_bindir() is None and os.environ.get("CI") != "true",
                    reason="PostgreSQL binaries not found (Debian package postgresql)")
@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_a_signal_stops_the_benchmarks_postgresql_and_removes_its_directory(signum):
    """`ridewatch bench dashboard` starts a PostgreSQL server in a directory of its own; sent
    SIGTERM or SIGINT while the server is up, it stops the server and removes the directory.
    The wait is on the condition (the server's pid file), bounded by pytest-timeout."""
    tmp = Path(tempfile.mkdtemp(prefix="rw-sigterm-"))
    tmp.chmod(0o755)  # the server runs as the postgres user and must reach its directory
    process = subprocess.Popen([RIDEWATCH, "bench", "dashboard"],
                               env={**os.environ, "TMPDIR": str(tmp)},
                               stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    postmaster = None
    try:
        while (postmaster := _ready_server(tmp)) is None:
            assert process.poll() is None, process.stderr.read()
            time.sleep(0.1)
        assert _running(postmaster)
        process.send_signal(signum)
        _, err = process.communicate()
        assert process.returncode == 128 + signum, err
        assert err.strip().splitlines()[-1] == f"ridewatch bench: interrupted ({signum.name})"
        assert not _running(postmaster)
        assert list(tmp.iterdir()) == []
    finally:  # a failed run leaves nothing either
        if process.poll() is None:
            process.kill()
            process.wait()
        if postmaster is not None and _running(postmaster):
            os.kill(postmaster, signal.SIGQUIT)  # PostgreSQL's immediate shutdown
        subprocess.run(["rm", "-rf", str(tmp)], check=False)


def _ready_server(tmp: Path) -> int | None:
    """The pid of a PostgreSQL server under ``tmp`` that is accepting connections, or None.

    initdb's bootstrap backend writes a pid file too; only a postmaster's has the status
    line ``ready`` (the 8th line, written once it accepts connections)."""
    for pid_file in tmp.glob("rwpg-*/data/postmaster.pid"):
        try:
            lines = pid_file.read_text().splitlines()
        except FileNotFoundError:
            continue
        if len(lines) >= 8 and lines[7].strip() == "ready":
            return int(lines[0])
    return None


def _running(pid: int) -> bool:
    """Whether ``pid`` is a live process (a zombie waiting for a reaper that never comes, as
    an orphan is in a container whose init does not reap, has stopped: it holds nothing)."""
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except FileNotFoundError:
        return False
    return state != "Z"
