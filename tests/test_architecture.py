"""The import arrows of the layout: ``app -> detectors -> model``, and inside ``app`` a service
core that imports neither the command line (``app.cli``) nor the tooling wing (``app.tools``).

Read from the source with :mod:`ast` (every ``import`` and ``from ... import``, at any depth, so
a deferred import inside a function counts too), not by importing the modules."""

from __future__ import annotations

import ast
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("app", "model", "detectors", "migrations")


def _module_name(path: Path) -> str:
    parts = path.relative_to(ROOT).with_suffix("").parts
    return ".".join(parts[:-1] if parts[-1] == "__init__" else parts)


def _imports(path: Path) -> set[str]:
    """The absolute module names ``path`` imports (relative imports resolved)."""
    package = _module_name(path).split(".")
    if path.name != "__init__.py":
        package = package[:-1]
    found = set()
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            found.update(alias.name for alias in node.names)
        elif isinstance(node, ast.ImportFrom):
            base = package[:len(package) - node.level + 1] if node.level else []
            module = ".".join([*base, node.module] if node.module else base)
            found.add(module)
            found.update(f"{module}.{alias.name}" for alias in node.names)
    return found


IMPORTS = {_module_name(path): _imports(path)
           for package in PACKAGES for path in sorted((ROOT / package).rglob("*.py"))}


def _inside(module: str, package: str) -> bool:
    return module == package or module.startswith(package + ".")


def _arrows(source: str, target: str) -> list[str]:
    """Imports from modules under ``source`` of modules under ``target``."""
    return sorted(f"{module} -> {name}" for module, names in IMPORTS.items()
                  if _inside(module, source) for name in names if _inside(name, target))


def test_the_scan_sees_the_imports_it_checks():
    """The scan finds known arrows (a scan that read nothing would pass every rule below)."""
    assert "model.parameters" in IMPORTS["detectors.identification"]
    assert any(_inside(name, "app.tools") for name in IMPORTS["app.cli.model"])
    assert "app.core.errors" in IMPORTS["app.api.errors"]


@pytest.mark.parametrize(("source", "target"), [
    ("model", "detectors"), ("model", "app"), ("detectors", "app"),
    ("app.tools", "app.cli"), ("migrations", "app.tools"), ("migrations", "app.cli")])
def test_no_arrow_against_the_layers(source, target):
    assert _arrows(source, target) == []


SERVICE_CORE = sorted({module.split(".")[1] for module in IMPORTS
                       if _inside(module, "app") and module.count(".") >= 1}
                      - {"cli", "tools"})


@pytest.mark.parametrize("package", SERVICE_CORE)
def test_the_service_core_imports_neither_the_cli_nor_the_tools(package):
    assert _arrows(f"app.{package}", "app.cli") == []
    assert _arrows(f"app.{package}", "app.tools") == []


def test_the_app_package_itself_and_string_imports_keep_the_rule():
    """``app/__init__.py`` imports neither; no service module imports by name at run time
    (``importlib.import_module``), which the scan above could not see."""
    assert [name for name in IMPORTS["app"] if _inside(name, "app.cli")
            or _inside(name, "app.tools")] == []
    by_name = sorted(module for module, names in IMPORTS.items()
                     if _inside(module, "app") and not _inside(module, "app.cli")
                     and not _inside(module, "app.tools")
                     and ("importlib" in names or "importlib.import_module" in names))
    assert by_name == []


def test_building_the_command_line_loads_no_tooling():
    """``ridewatch serve`` and ``worker`` build the whole parser: it must not import
    app.tools (each command imports what it runs when it runs)."""
    probe = ("import sys; from app.cli import build_parser; build_parser(); "
             "print(sorted(m for m in sys.modules if m.startswith('app.tools')))")
    out = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True,
                         check=True, cwd=ROOT).stdout
    assert out.strip() == "[]"


def test_the_service_core_is_what_the_layout_names():
    """Every package of the service core the layout names exists (the rule above covers it)."""
    named = {"core", "api", "auth", "vehicles", "ingest", "work", "analysis", "jobs",
             "dashboard", "web", "ops"}
    assert named <= set(SERVICE_CORE)
