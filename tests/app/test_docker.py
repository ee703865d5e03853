"""docker/ without a docker engine: the compose file's and the image's commands are real
`ridewatch` sub-commands with valid options, the RIDEWATCH_ variables they set are settings the
service reads, and the image runs as a non-root user on a slim base with the README's install."""

from __future__ import annotations

import re
import shlex
from pathlib import Path

import pytest
import yaml

from app.analysis.config import WorkerSettings
from app.cli import build_parser
from app.core.config import Settings
from app.ops.retention import RetentionSettings

DOCKER = Path(__file__).resolve().parents[2] / "docker"
COMPOSE = yaml.safe_load((DOCKER / "compose.yaml").read_text())
DOCKERFILE = (DOCKER / "Dockerfile").read_text()
SETTINGS = {f"{cls.model_config['env_prefix']}{name}".upper()
            for cls in (Settings, WorkerSettings, RetentionSettings) for name in cls.model_fields}


def _ridewatch_commands() -> list[list[str]]:
    commands = [s["command"] for s in COMPOSE["services"].values() if "command" in s]
    checks = [s["healthcheck"]["test"][1:] for s in COMPOSE["services"].values()
              if "test" in s.get("healthcheck", {})]
    shell_cmd = re.search(r'^CMD \["sh", "-c", "(.*)"\]$', DOCKERFILE, re.M).group(1)
    from_image = [shlex.split(part.replace("exec ", "")) for part in shell_cmd.split("&&")]
    return [c for c in commands + checks + from_image if c and c[0] == "ridewatch"]


@pytest.mark.parametrize("argv", _ridewatch_commands(), ids=" ".join)
def test_every_command_is_a_ridewatch_sub_command(argv):
    args = build_parser().parse_args([a.replace("${RIDEWATCH_WORKERS:-2}", "2")
                                      for a in argv[1:]])
    assert callable(args.func)


def test_every_ridewatch_variable_is_a_setting():
    names = {name for service in COMPOSE["services"].values()
             for name in (service.get("environment") or {})}
    names |= set(re.findall(r"\b(RIDEWATCH_[A-Z_]+)=", DOCKERFILE))
    ours = {n for n in names if n.startswith("RIDEWATCH_")}
    assert ours and ours <= SETTINGS | {"RIDEWATCH_WORKERS"}  # WORKERS: the image's CMD only


def test_compose_runs_migrations_once_before_the_api_and_workers():
    services = COMPOSE["services"]
    assert services["migrate"]["command"] == ["ridewatch", "db", "upgrade"]
    for name in ("api", "worker"):
        assert services[name]["depends_on"]["migrate"]["condition"] == \
            "service_completed_successfully"
        assert "test" in services[name]["healthcheck"]
    assert services["db"]["healthcheck"]["test"][:2] == ["CMD", "pg_isready"]
    assert services["api"]["environment"]["RIDEWATCH_WORKER_IN_PROCESS"] == "false"
    assert all(p.startswith("127.0.0.1:") for p in services["api"]["ports"])


def test_image_is_slim_non_root_and_installs_like_the_readme():
    assert re.search(r"^FROM python:3\.\d+-slim", DOCKERFILE, re.M)
    user = re.findall(r"^USER (\S+)", DOCKERFILE, re.M)
    assert user and user[-1] not in ("root", "0")
    assert re.search(r"pip install -c constraints\.txt \.( |$)", DOCKERFILE, re.M)
    assert re.search(r"^COPY .*constraints\.txt", DOCKERFILE, re.M)
    for package in ("app", "model", "detectors", "migrations"):
        assert re.search(rf"^COPY {package} ", DOCKERFILE, re.M)
