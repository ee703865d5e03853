"""The vocabulary (detectors.vocabulary) names what the model, the detectors, the tables and the
contract actually hold: each spelling is checked against the place that uses it."""

from __future__ import annotations

import typing

from app.analysis.schemas import FaultKind
from app.models import AnalysisWindow
from detectors.vocabulary import (FAULT_PARAMETERS, PEAK_COLUMNS, RATIO_COLUMNS,
                                  SPRUNG_MASS_RATIO)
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
