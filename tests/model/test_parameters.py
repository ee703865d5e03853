"""Scaling a vehicle's parameters (model.parameters.scale_parameters, the one place it happens)
and the faults applied through it, against the products written out entry by entry."""

from __future__ import annotations

import dataclasses

import pytest

from model.parameters import (
    CORNERS,
    ZAFIRA_2001,
    Faults,
    ParameterError,
    apply_faults,
    scale_parameters,
    tyre_stiffness_ratio,
)


def _by_hand(params, symbol: str, factors: dict[str, float]) -> tuple:
    values = list(getattr(params, symbol))
    for corner, factor in factors.items():
        values[CORNERS.index(corner)] *= factor
    return tuple(values)


def test_only_the_named_entries_are_multiplied():
    scales = {"k_t": {"rear_left": 0.8}, "c": {"front_right": 0.7, "rear_right": 1.1},
              "m_u": {"front_left": 1.2}, "m_s": 1.05}
    got = scale_parameters(ZAFIRA_2001, scales)
    for f in dataclasses.fields(ZAFIRA_2001):
        want = getattr(ZAFIRA_2001, f.name)
        if f.name == "m_s":
            want = want * 1.05
        elif f.name in scales:
            want = _by_hand(ZAFIRA_2001, f.name, scales[f.name])
        assert getattr(got, f.name) == want, f.name


def test_faults_are_the_pressure_then_the_scales_at_each_corner():
    """k_t: the pressure drop's k_t(p) ratio, then the stiffness scale; c, k their scales."""
    faults = Faults(tyre_pressure_drop_pct={"front_left": 35.0, "rear_right": 10.0},
                    tyre_stiffness_scale={"front_left": 0.9}, damper_scale={"rear_left": 0.7},
                    spring_scale={"front_right": 0.75, "rear_left": 0.8})
    got = apply_faults(ZAFIRA_2001, faults)
    alpha = ZAFIRA_2001.tyre_carcass_share
    pressure = {c: float(tyre_stiffness_ratio(d, alpha))
                for c, d in faults.tyre_pressure_drop_pct.items()}
    k_t = _by_hand(ZAFIRA_2001.replace(k_t=_by_hand(ZAFIRA_2001, "k_t", pressure)), "k_t",
                   faults.tyre_stiffness_scale)
    assert got.k_t == k_t
    assert got.c == _by_hand(ZAFIRA_2001, "c", faults.damper_scale)
    assert got.k == _by_hand(ZAFIRA_2001, "k", faults.spring_scale)
    assert got.replace(k_t=ZAFIRA_2001.k_t, c=ZAFIRA_2001.c, k=ZAFIRA_2001.k) == ZAFIRA_2001


def test_an_unknown_corner_is_refused_naming_the_field():
    with pytest.raises(ParameterError, match="^c: unknown corner 'front_middle'"):
        scale_parameters(ZAFIRA_2001, {"c": {"front_middle": 0.5}})
    with pytest.raises(ParameterError, match="^damper_scale: unknown corner 'rear'"):
        Faults(damper_scale={"rear": 0.5})


def test_one_number_for_a_parameter_per_corner_is_refused_naming_the_field():
    """Not a TypeError from iterating a float: the field and what it takes."""
    with pytest.raises(ParameterError, match=r"^k_t: a parameter per corner: .*\(0\.9\)"):
        scale_parameters(ZAFIRA_2001, {"k_t": 0.9})


def test_a_copy_is_dataclasses_replace_validated_again():
    changes = {"k_t": (1.5e5,) * 4, "m_s": 1200.0, "name": "copy"}
    assert ZAFIRA_2001.replace(**changes) == dataclasses.replace(ZAFIRA_2001, **changes)
    assert ZAFIRA_2001.replace().name == ZAFIRA_2001.name
    with pytest.raises(ParameterError, match=r"^k\[rear_left\]: "):
        ZAFIRA_2001.replace(k=(1.0, 1.0, -1.0, 1.0))
    with pytest.raises(TypeError, match="no field k_tf"):
        ZAFIRA_2001.replace(k_tf=1.0)
