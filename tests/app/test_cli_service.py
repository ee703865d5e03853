"""`ridewatch db|keys|vehicles` against a real database file."""

from __future__ import annotations

import pytest
from fastapi.testclient import TestClient
from ingest_helpers import make_batch, post_batch

from app.cli import main
from app.core.config import Settings, get_settings
from app.main import create_app


@pytest.fixture
def url(tmp_path, monkeypatch) -> str:
    database_url = f"sqlite:///{tmp_path / 'cli.db'}"
    monkeypatch.setenv("RIDEWATCH_DATABASE_URL", database_url)
    get_settings.cache_clear()
    yield database_url
    get_settings.cache_clear()


def test_db_keys_and_vehicles_commands(url, capsys):
    assert main(["db", "current"]) == 1
    assert "run `ridewatch db upgrade`" in capsys.readouterr().out
    assert main(["keys", "create", "--role", "reader"]) == 2  # schema behind: refused
    assert "ridewatch db upgrade" in capsys.readouterr().err
    assert main(["db", "upgrade"]) == 0
    assert main(["db", "current"]) == 0
    capsys.readouterr()
    assert main(["keys", "create", "--role", "reader"]) == 0
    reader = capsys.readouterr().out.strip()
    assert main(["vehicles", "add", "zafira-001", "--node", "vib-fl:accelerometer:front_left:3.77",
                 "--node", "dtps-fl:tyre_pressure:front_left:11.43", "--node", "can:speed",
                 "--param", "k_f=30000"]) == 0
    device = capsys.readouterr().out.strip()
    assert main(["vehicles", "add", "zafira-001", "--node", "can:speed"]) == 2
    assert "already registered" in capsys.readouterr().err
    assert main(["vehicles", "add", "bad-1", "--node", "can:speed", "--param", "k_f=-1"]) == 2
    assert "parameters.k_f" in capsys.readouterr().err
    with TestClient(create_app(Settings(database_url=url))) as client:
        assert post_batch(client, device, make_batch()).status_code == 201
        vehicle = client.get("/api/v1/vehicles/zafira-001",
                             headers={"Authorization": f"Bearer {reader}"})
        assert vehicle.status_code == 200 and vehicle.json()["parameters"] == {"k_f": 30000.0}
        assert client.post("/api/v1/vehicles", json={},
                           headers={"Authorization": f"Bearer {reader}"}).status_code == 403


def test_every_command_but_serve_offers_json():
    """Every command prints a result (serve runs the service and prints none), so each takes
    --json: a command added without it fails here."""
    import argparse

    from app.cli import build_parser

    def leaves(parser, path):
        groups = [a for a in parser._actions if isinstance(a, argparse._SubParsersAction)]
        if not groups:
            yield " ".join(path), {o for a in parser._actions for o in a.option_strings}
        for group in groups:
            for name, sub in group.choices.items():
                yield from leaves(sub, [*path, name])

    commands = dict(leaves(build_parser(), []))
    assert len(commands) > 30
    assert [name for name, options in commands.items() if "--json" not in options] == ["serve"]


def test_each_top_level_command_has_a_module_named_after_it():
    """``COMMAND_MODULES`` in help order, each module registering exactly its own command (a
    group spread over modules, or a module holding two, fails here), and no module under
    app/cli registers a command unlisted; modules share public names only."""
    import ast
    import importlib
    from pathlib import Path

    import app.cli
    from app.cli import COMMAND_MODULES, Parser, build_parser

    for name in COMMAND_MODULES:
        subparsers = Parser(prog="ridewatch").add_subparsers()
        importlib.import_module(f"app.cli.{name}").register(subparsers)
        assert list(subparsers.choices) == [name]
    (top,) = [a for a in build_parser()._actions if a.dest == "command"]
    assert list(top.choices) == list(COMMAND_MODULES)
    sources = {path.stem: ast.parse(path.read_text())
               for path in Path(app.cli.__file__).parent.glob("*.py")}
    registering = {name for name, tree in sources.items()
                   if any(isinstance(node, ast.FunctionDef) and node.name == "register"
                          for node in tree.body)}
    assert registering == set(COMMAND_MODULES)
    private = [f"{name}: from {node.module} import {alias.name}"
               for name, tree in sources.items() for node in ast.walk(tree)
               if isinstance(node, ast.ImportFrom) and (node.module or "").startswith("app.")
               for alias in node.names if alias.name.startswith("_")]
    assert private == []
