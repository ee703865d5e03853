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
def test_an_invalid_setting_is_one_line_naming_the_variable():
    line = one_line_error(run("keys", "list", env={"RIDEWATCH_DB_LOCK_TIMEOUT_S": "-1"}))
    assert line.startswith("ridewatch keys: error: RIDEWATCH_DB_LOCK_TIMEOUT_S:")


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


@pytest.mark.slow
def test_a_bug_keeps_its_traceback_and_exit_1():
    """A ValueError from inside a command is not the user's: it is not dressed as a usage
    error."""
    code = ("import sys, app.cli.model_commands as m\n"
            "m.cmd_modes = lambda args: int('not a number')\n"
            "import app.cli\n"
            "sys.exit(app.cli.main(['model', 'modes']))\n")
    result = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert result.returncode == 1
    assert "Traceback" in result.stderr and "ValueError: invalid literal" in result.stderr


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
