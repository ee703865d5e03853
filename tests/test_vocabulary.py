"""The vocabulary (detectors.vocabulary) names what the model, the detectors, the tables and the
contract actually hold: each spelling is checked against the place that uses it."""

from __future__ import annotations

import ast
import typing
from pathlib import Path

import numpy as np

from app.analysis.schemas import BaselineWarningOut, FaultKind, FaultOut, PrognosisOut
from app.models import AnalysisWindow
from detectors.identification import MONITORED, CornerIdentification, Theta, ratio_index
from detectors.vocabulary import (
    FAULT_KIND_NAMES,
    FAULT_PARAMETERS,
    PARAMETER_NAMES,
    PEAK_COLUMNS,
    QUANTITY_NAMES,
    RATIO_COLUMNS,
    SPRUNG_MASS_RATIO,
)
from model.parameters import CORNERS, ZAFIRA_2001


def test_each_symbol_is_a_per_corner_parameter_of_the_model():
    for p in FAULT_PARAMETERS:
        assert len(getattr(ZAFIRA_2001, p.symbol)) == len(CORNERS)


def test_the_fault_kinds_are_the_contracts():
    assert {p.kind for p in FAULT_PARAMETERS} == set(typing.get_args(FaultKind))


def test_the_window_columns_exist_with_their_stds():
    columns = set(AnalysisWindow.__table__.columns.keys())
    for p in FAULT_PARAMETERS:
        assert {p.ratio_column, p.ratio_std_column} <= columns
    assert set(PEAK_COLUMNS) | {f"{c}_std" for c in PEAK_COLUMNS} <= columns
    assert SPRUNG_MASS_RATIO in columns and set(RATIO_COLUMNS) <= columns


def test_every_spelling_is_unique():
    for field in ("name", "symbol", "kind", "quantity", "short", "label"):
        values = [getattr(p, field) for p in FAULT_PARAMETERS]
        assert len(set(values)) == len(values), field


def test_a_loss_reads_towards_its_limit():
    """Each quantity's limit lies on its loss's side, and the page reads a size as a change
    of what it measures (a tyre +35 % low: pressure -35 %; a damper -30 %: damping -30 %)."""
    for p in FAULT_PARAMETERS:
        assert np.sign(p.limit_pct) == p.loss_sign
        assert p.change_pct(p.loss_sign * 35.0) == -35.0


def test_theta_and_the_monitored_vector_follow_the_table():
    """The identification's log ratios sit in theta, and in the monitored vector, in the
    table's order, so that a name reads its own entry."""
    theta = np.arange(len(Theta), dtype=float)
    result = CornerIdentification(position="front_left", start_s=0.0, end_s=30.0, usable=True,
                                  reason="ok", theta=tuple(theta),
                                  covariance=tuple(map(tuple, np.eye(len(Theta)))))
    v, _ = result.monitored()
    for k, p in enumerate(FAULT_PARAMETERS):
        assert ratio_index(p.name) == k and v[k] == theta[k]
        assert result.log_ratio(p.name)[0] == theta[k] and MONITORED[k] == p.name


def test_the_api_enums_are_the_tables():
    """The OpenAPI schema's enums of kinds, quantities and parameters are the table's."""
    schema = FaultOut.model_json_schema()
    assert schema["properties"]["kind"]["enum"] == list(FAULT_KIND_NAMES)
    prognosis = PrognosisOut.model_json_schema()["properties"]["quantity"]
    assert prognosis["enum"] == list(QUANTITY_NAMES)
    warning = BaselineWarningOut.model_json_schema()["properties"]["parameter"]
    assert warning["enum"] == list(PARAMETER_NAMES)


# --- nothing else spells the table -----------------------------------------------------------

ROOT = Path(__file__).resolve().parents[1]
#: Names only the table may spell: kinds, quantities and their stds, ratio columns.
SPELLINGS = {s for p in FAULT_PARAMETERS for s in (p.kind, p.quantity, p.quantity_std,
                                                   p.ratio_column, p.ratio_std_column)}
#: Names whose lists only the table may write out: the parameters and their short names.
LISTED = {s for p in FAULT_PARAMETERS for s in (p.name, p.short)}


def _docs(tree: ast.AST) -> set[int]:
    """ids of the strings that document: docstrings (also after an assignment) and pydantic
    ``description=`` texts."""
    out = set()
    for node in ast.walk(tree):
        for stmt in getattr(node, "body", ()) if isinstance(getattr(node, "body", None),
                                                                 list) else ():
            if isinstance(stmt, ast.Expr) and isinstance(stmt.value, ast.Constant):
                out.add(id(stmt.value))
        if isinstance(node, ast.keyword) and node.arg == "description":
            out.update(id(n) for n in ast.walk(node.value))
    return out


def _spelled(path: Path) -> list[str]:
    """Where a source file spells the table: a string that is one of :data:`SPELLINGS`, or a
    tuple, list, set or dict literal holding two or more of :data:`LISTED`."""
    if path.suffix == ".html":
        return [f"{path.name}:{i}: {s}" for i, line in enumerate(path.read_text().splitlines(), 1)
                for s in sorted(SPELLINGS) if s in line]
    tree = ast.parse(path.read_text(), str(path))
    docs, found = _docs(tree), []
    for node in ast.walk(tree):
        if (isinstance(node, ast.Constant) and node.value in SPELLINGS
                and id(node) not in docs):
            found.append(f"{path.name}:{node.lineno}: {node.value!r}")
        elements = (node.keys if isinstance(node, ast.Dict)
                    else node.elts if isinstance(node, (ast.Tuple, ast.List, ast.Set)) else [])
        listed = [e.value for e in elements if isinstance(e, ast.Constant) and e.value in LISTED]
        if len(listed) >= 2:
            found.append(f"{path.name}:{node.lineno}: {listed}")
    return found


SOURCES = sorted(p for package in ("app", "detectors", "model") for pattern in ("*.py", "*.html")
                 for p in (ROOT / package).rglob(pattern) if p.name != "vocabulary.py")


def test_the_scan_finds_a_spelling(tmp_path):
    """The scan sees what it is for (a scan that found nothing would pass the rule below), and
    not in a docstring."""
    source = tmp_path / "spells.py"
    source.write_text('"""damper_wear in a docstring is fine."""\n'
                      'KIND = "damper_wear"\nNAMES = ("tyre_stiffness", "spring")\n')
    assert [line.split(": ")[0] for line in _spelled(source)] == ["spells.py:2", "spells.py:3"]


def test_only_the_table_spells_the_vocabulary():
    """Every module and template takes the kinds, quantities, ratio columns and the lists of
    parameters from detectors.vocabulary (docstrings and API descriptions may name them)."""
    spelled = {str(p.relative_to(ROOT)): _spelled(p) for p in SOURCES}
    assert {p: found for p, found in spelled.items() if found} == {}
