"""docker/ without a docker engine: the compose file's and the image's commands are real
`ridewatch` sub-commands with valid options, the RIDEWATCH_ variables they set are settings the
service reads, the image runs as a non-root user on a slim base with the README's install, and
the compose api's own command and environment serve two workers on real PostgreSQL."""

from __future__ import annotations

import contextlib
import datetime as dt
import os
import re
import secrets
import shlex
import subprocess
from pathlib import Path

import httpx
import pytest
import yaml
from ingest_helpers import ADMIN_TOKEN, ZAFIRA, make_batch
from test_server import RIDEWATCH, serving

from app.analysis.config import WorkerSettings
from app.cli import build_parser
from app.core.config import Settings
from app.ops.retention import RetentionSettings
from app.web.session import LOGIN_COOKIE, SESSION_COOKIE

DOCKER = Path(__file__).resolve().parents[2] / "docker"
COMPOSE = yaml.safe_load((DOCKER / "compose.yaml").read_text())
DOCKERFILE = (DOCKER / "Dockerfile").read_text()
SETTINGS = {f"{cls.model_config['env_prefix']}{name}".upper()
            for cls in (Settings, WorkerSettings, RetentionSettings) for name in cls.model_fields}
#: Variables compose itself reads (interpolated into the file), not the service.
COMPOSE_INPUTS = {"RIDEWATCH_DB_PASSWORD"}


def _ridewatch_commands() -> list[list[str]]:
    commands = [s["command"] for s in COMPOSE["services"].values() if "command" in s]
    checks = [s["healthcheck"]["test"][1:] for s in COMPOSE["services"].values()
              if "test" in s.get("healthcheck", {})]
    shell_cmd = re.search(r'^CMD \["sh", "-c", "(.*)"\]$', DOCKERFILE, re.M).group(1)
    from_image = [shlex.split(part.replace("exec ", "")) for part in shell_cmd.split("&&")]
    return [c for c in commands + checks + from_image if c and c[0] == "ridewatch"]


@pytest.mark.parametrize("argv", _ridewatch_commands(), ids=" ".join)
def test_every_command_is_a_ridewatch_sub_command(argv):
    args = build_parser().parse_args([a.replace("${RIDEWATCH_WORKERS:-1}", "1")
                                      for a in argv[1:]])
    assert callable(args.func)


def test_every_ridewatch_variable_is_a_setting():
    names = {name for service in COMPOSE["services"].values()
             for name in (service.get("environment") or {})}
    names |= set(re.findall(r"\b(RIDEWATCH_[A-Z_]+)=", DOCKERFILE))
    ours = {n for n in names if n.startswith("RIDEWATCH_")}
    assert ours and ours <= SETTINGS | {"RIDEWATCH_WORKERS", "RIDEWATCH_SESSION_SECRET"}
    # WORKERS: the image's CMD only; SESSION_SECRET: the dashboard's own setting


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


def interpolate(value: str, env: dict[str, str]) -> str:
    """Compose's substitution in ``value``: ``${NAME}``, ``${NAME:-default}`` and
    ``${NAME:?error}`` (unset or empty is an error, as compose makes it)."""

    def substitute(match: re.Match) -> str:
        name, operator, argument = match.groups()
        if env.get(name):
            return env[name]
        if operator == ":?":
            raise KeyError(f"{name}: {argument}")
        return argument or ""

    return re.sub(r"\$\{(\w+)(?:(:[-?])([^}]*))?\}", substitute, value)


def test_no_secret_is_written_in_the_compose_file():
    """Every password, token and secret the services get is a required ${VARIABLE}."""
    for service in COMPOSE["services"].values():
        for name, value in (service.get("environment") or {}).items():
            if re.search(r"PASSWORD|TOKEN|SECRET", name):
                assert re.fullmatch(r"\$\{\w+:\?[^}]+\}", value), (name, value)
                with pytest.raises(KeyError):
                    interpolate(value, {})
    url = COMPOSE["services"]["api"]["environment"]["RIDEWATCH_DATABASE_URL"]
    assert ":" not in url.split("://", 1)[1].split("@")[0]  # no password in the URL


@contextlib.contextmanager
def compose_database(cluster, user: str, password: str, database: str):
    """The db service's role and database on the test's PostgreSQL, the role's password
    checked (scram-sha-256 over the Unix socket) rather than trusted like the tests' own."""
    cluster.execute(f"DROP DATABASE IF EXISTS {database} WITH (FORCE)")
    cluster.execute(f"DROP ROLE IF EXISTS {user}")
    cluster.execute(f"CREATE ROLE {user} LOGIN PASSWORD '{password}'")
    cluster.execute(f"CREATE DATABASE {database} OWNER {user}")
    hba = cluster.data / "pg_hba.conf"
    trusted = hba.read_text()
    hba.write_text(f"local all {user} scram-sha-256\n{trusted}")
    cluster.execute("SELECT pg_reload_conf()")
    try:
        yield
    finally:
        hba.write_text(trusted)
        cluster.execute("SELECT pg_reload_conf()")
        cluster.execute(f"DROP DATABASE IF EXISTS {database} WITH (FORCE)")
        cluster.execute(f"DROP ROLE IF EXISTS {user}")


def service_env(name: str, inputs: dict[str, str], cluster) -> dict[str, str]:
    """A service's environment as compose would give it, its database host ``db`` mapped to
    the test cluster's socket directory (the only change: there is no compose network here),
    on top of this machine's environment without any RIDEWATCH_ or PG variable of its own."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("RIDEWATCH_", "PG"))}
    env |= {k: interpolate(str(v), inputs)
            for k, v in COMPOSE["services"][name]["environment"].items()}
    url = env["RIDEWATCH_DATABASE_URL"]
    assert "@db/" in url
    env["RIDEWATCH_DATABASE_URL"] = url.replace("@db/", "@/") + f"?host={cluster.root}"
    return env


def _sign_in(base: str) -> bool:
    """One dashboard sign-in, each step on a fresh connection (so any worker may answer it):
    True if the session it yields opens the fleet page."""
    form = httpx.get(f"{base}/dashboard/login")
    login_token = re.search(r'name="login_token" value="([^"]+)"', form.text).group(1)
    signed_in = httpx.post(f"{base}/dashboard/login",
                           data={"login_token": login_token, "api_key": ADMIN_TOKEN},
                           cookies={LOGIN_COOKIE: form.cookies[LOGIN_COOKIE]})
    if SESSION_COOKIE not in signed_in.cookies:
        return False
    page = httpx.get(f"{base}/dashboard", cookies={SESSION_COOKIE: signed_in.cookies[
        SESSION_COOKIE]})
    return page.status_code == 200


def _upload_within_the_default_clock_window(base: str) -> None:
    """A car registered, a batch of a minute ago stored, one a day ahead refused: the service
    runs with the default clock window, not the suite's widened one."""
    admin = {"Authorization": f"Bearer {ADMIN_TOKEN}"}
    registered = httpx.post(f"{base}/api/v1/vehicles", json=ZAFIRA, headers=admin)
    assert registered.status_code == 201, registered.text
    device = {"Authorization": f"Bearer {registered.json()['device_token']}"}
    now = dt.datetime.now(dt.UTC)
    for sequence, (started_at, status) in enumerate(((now - dt.timedelta(minutes=1), 201),
                                                     (now + dt.timedelta(days=1), 422)), 1):
        body = make_batch(sequence=sequence,
                          started_at=started_at.isoformat(timespec="milliseconds"))
        response = httpx.post(f"{base}/api/v1/ingest/batches", json=body, headers=device)
        assert response.status_code == status, response.text
    assert response.json()["error"]["field"] == "started_at"


@pytest.mark.slow
def test_compose_api_serves_two_workers_that_share_sign_ins_on_postgresql(pg_cluster):
    """compose.yaml's migrate and api commands, with their environments alone (secrets given
    as compose would take them from the shell), against real PostgreSQL: the database
    password is the environment's (a wrong one is refused), the api's two workers accept each
    other's sessions: 20 of 20 sign-ins work (17 of 20 failed when each worker drew its own
    secret), and uploads meet the default clock window. Without the secret, serving two
    workers is refused with one line naming it."""
    inputs = {"RIDEWATCH_ADMIN_TOKEN": ADMIN_TOKEN,
              "RIDEWATCH_DB_PASSWORD": secrets.token_hex(16),
              "RIDEWATCH_SESSION_SECRET": secrets.token_hex(32)}
    db = COMPOSE["services"]["db"]["environment"]
    password = interpolate(db["POSTGRES_PASSWORD"], inputs)
    with compose_database(pg_cluster, db["POSTGRES_USER"], password, db["POSTGRES_DB"]):
        migrate_env = service_env("migrate", inputs, pg_cluster)
        wrong = {**migrate_env, "PGPASSWORD": "not-the-password"}
        migrate = [RIDEWATCH, *COMPOSE["services"]["migrate"]["command"][1:]]
        refused = subprocess.run(migrate, env=wrong, capture_output=True, text=True)
        assert refused.returncode != 0 and "password authentication failed" in refused.stderr
        subprocess.run(migrate, env=migrate_env, check=True, capture_output=True)

        api_env = service_env("api", inputs, pg_cluster)
        assert api_env["RIDEWATCH_SESSION_SECRET"] == inputs["RIDEWATCH_SESSION_SECRET"]
        command = COMPOSE["services"]["api"]["command"]
        assert command[:2] == ["ridewatch", "serve"]
        options = command[2:]
        for bound in ("--host", "--port"):  # loopback and a free port here
            i = options.index(bound)
            del options[i:i + 2]
        assert options[options.index("--workers") + 1] == "2"
        with serving(api_env["RIDEWATCH_DATABASE_URL"], "--host", "127.0.0.1", *options,
                     env=api_env) as base:
            assert sum(_sign_in(base) for _ in range(20)) == 20
            _upload_within_the_default_clock_window(base)

        unshared = {k: v for k, v in api_env.items() if k != "RIDEWATCH_SESSION_SECRET"}
        alone = subprocess.run([RIDEWATCH, "serve", *options], capture_output=True, text=True,
                               env=unshared)
        assert alone.returncode == 2
        assert alone.stderr.count("\n") == 1 and "RIDEWATCH_SESSION_SECRET" in alone.stderr
