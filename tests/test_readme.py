"""The README reads once through: every heading and every paragraph of some length appears
once (an edit that pasted a section twice would leave the copy behind, out of step)."""

from __future__ import annotations

import collections
import re
import tomllib
from pathlib import Path

README = (Path(__file__).resolve().parents[1] / "README.md").read_text()


def repeated(text: str) -> list[str]:
    """Headings, and paragraphs of 120 characters or more, that occur more than once."""
    headings = [line for line in text.splitlines() if line.startswith("#")]
    paragraphs = [p.strip() for p in text.split("\n\n") if len(p.strip()) >= 120]
    counts = collections.Counter(headings + paragraphs)
    return [item[:80] for item, n in counts.items() if n > 1]


def test_readme_has_no_repeated_sections():
    assert repeated(README) == []


def test_a_pasted_copy_is_found():
    section = README[README.index("## Detection"):README.index("## Analysis workers")]
    assert repeated(README + "\n\n" + section)


ROOT = Path(__file__).resolve().parents[1]


def _pins() -> dict[str, str]:
    """constraints.txt as {canonical name: version}; every line is ``name==version``."""
    pins = {}
    for line in (ROOT / "constraints.txt").read_text().splitlines():
        if line.strip() and not line.startswith("#"):
            name, version = line.split("==")
            pins[re.sub(r"[-_.]+", "-", name).lower()] = version
    return pins


def test_the_readme_commands_and_ci_install_the_pinned_versions():
    """Command 2 of the README is .ci/run's last line; both install with constraints.txt, which
    pins every dependency that pyproject.toml names (runtime and dev) to one version."""
    commands = re.findall(r"^python3 -m venv .*$", README, re.M)
    ci_last = (ROOT / ".ci" / "run").read_text().strip().splitlines()[-1]
    assert len(commands) == 2 and commands[1] == ci_last
    assert all("-c constraints.txt" in c for c in commands)
    project = tomllib.loads((ROOT / "pyproject.toml").read_text())["project"]
    named = project["dependencies"] + project["optional-dependencies"]["dev"]
    pins = _pins()
    for requirement in named:
        name = re.sub(r"[-_.]+", "-", re.match(r"[A-Za-z0-9_.-]+", requirement).group()).lower()
        assert name in pins, f"{name} is not pinned in constraints.txt"
