"""Vehicle profiles: physical sanity of every designed car against closed forms.

Independent references: the 2-DOF quarter car's characteristic quartic
``m_s m_u w^4 - (m_s (k + k_t) + m_u k) w^2 + k k_t = 0``, the uncoupled wheel hop
``sqrt((k + k_t) / m_u)``, the lever rule for static loads, and the general
(unsymmetric) eigenvalue solver on ``M^-1 K``.
"""

import dataclasses

import numpy as np
import pytest

from model.modal import modes, normal_modes
from model.parameters import (
    DEFAULT_PROFILE,
    G_MS2,
    PROFILE_DESCRIPTIONS,
    PROFILES,
    ZAFIRA_2001,
    ParameterError,
    designed_parameters,
    load_profile,
)
from model.profiles import DESIGNED_PROFILES, ZAFIRA_A, design, parameter_ranges
from model.system import second_order, state_space

BODY = ("heave", "pitch", "roll")


def test_the_default_is_the_study_table_unchanged():
    """Spec section 3, number for number: the detectors and the study reproduction use it."""
    p = load_profile()
    assert DEFAULT_PROFILE == "vauxhall-zafira-2001" and p is ZAFIRA_2001
    assert (p.m_s, p.I_p, p.I_r, p.l1, p.l2, p.w_f, p.w_r) == (1290, 6430, 5340, 2.13, 2.0, 1.74,
                                                               1.70)
    assert p.m_u == (90, 90, 85, 85) and p.k == (36297, 36297, 19620, 19620)
    assert p.c == (3924, 3924, 2943, 2943) and p.k_t == (182470,) * 4 and p.c_t == (0,) * 4
    assert p.tyre_pressure_bar == 2.3


def test_the_study_table_is_not_a_plausible_car():
    """Why the other profiles exist: the study's wheelbase and roll mode are out of any car's."""
    assert ZAFIRA_2001.wheelbase_m == pytest.approx(4.13)
    roll = next(m for m in normal_modes(ZAFIRA_2001) if m.label == "roll")
    assert roll.frequency_hz < 0.8


def test_every_profile_is_listed_described_and_loadable():
    assert set(PROFILES) == {"vauxhall-zafira-2001", "opel-zafira-a-2001", "generic-small-car",
                             "generic-compact-mpv", "generic-suv", "generic-light-van"}
    assert set(PROFILE_DESCRIPTIONS) == set(PROFILES)
    for name in PROFILES:
        assert load_profile(name).name == name
        assert load_profile(name, {"k_tf": 150000.0}).k_t[:2] == (150000.0, 150000.0)
    with pytest.raises(ParameterError, match="generic-suv") as err:
        load_profile("generic-lorry")
    assert err.value.field == "profile"


def test_zafira_a_has_its_public_dimensions():
    p = PROFILES["opel-zafira-a-2001"]
    assert p.wheelbase_m == pytest.approx(2.694)
    assert (p.w_f, p.w_r) == (1.470, 1.485)
    assert 1350 <= p.m_s + sum(p.m_u) <= 1500


@pytest.mark.parametrize("spec", DESIGNED_PROFILES, ids=lambda s: s.name)
def test_designed_car_is_physically_sane(spec):
    """The nominal car and every corner of its design box: (K, M) eigenvalues give three
    body modes at 0.8-1.8 Hz and four wheel modes at 8-14 Hz; static tyre deflection
    8-35 mm; the static corner loads add up to the kerb weight and split between the axles
    as the design says (lever rule, by hand)."""
    for targets in [spec.nominal] + spec.corners():
        check_sane(designed_parameters(targets, spec.name), targets)


def check_sane(p, targets):
    """The sanity checks of one car designed to ``targets``."""
    normal = normal_modes(p)
    assert sorted(m.label for m in normal[:3]) == sorted(BODY)
    assert all(0.8 <= m.frequency_hz <= 1.8 for m in normal[:3])
    assert all(8.0 <= m.frequency_hz <= 14.0 for m in normal[3:])
    assert np.all((0.008 < p.static_tyre_deflection_m) & (p.static_tyre_deflection_m < 0.035))
    loads = p.static_corner_load_n
    assert loads.sum() == pytest.approx(targets.kerb_mass_kg * G_MS2, rel=1e-12)
    assert loads[:2].sum() / loads.sum() == pytest.approx(targets.front_axle_share, rel=1e-12)
    # the body's CG lies between the axles and its sprung load splits by l2 : l1
    assert 0 < p.l1 < p.wheelbase_m and p.l1 + p.l2 == pytest.approx(targets.wheelbase_m)
    sprung = loads - G_MS2 * p.corner_array("m_u")
    assert sprung[0] / sprung[2] == pytest.approx(p.l2 / p.l1)


@pytest.mark.parametrize("spec", DESIGNED_PROFILES, ids=lambda s: s.name)
def test_quarter_cars_closed_form_when_dynamic_index_is_one(spec):
    """With DI = 1 the symmetric (no-roll) (K, M) modes are the front and rear 2-DOF quarter
    cars' quartic roots; the body roots lie within 4 % below the target ride frequency (the
    ride-rate rule neglects the wheel's mass) and the hop roots within 4 % of
    sqrt((k + k_t) / m_u) / 2 pi."""
    targets = dataclasses.replace(spec.nominal, dynamic_index=1.0)
    p = designed_parameters(targets)
    expected_body, expected_hop = [], []
    for i, f_target in ((0, targets.body_frequency_front_hz), (2, targets.body_frequency_rear_hz)):
        arm = p.l2 if i == 0 else p.l1
        ms, mu, k, kt = p.m_s * arm / (2 * p.wheelbase_m), p.m_u[i], p.k[i], p.k_t[i]
        w2 = np.sort(np.roots([ms * mu, -(ms * (k + kt) + mu * k), k * kt]).real)
        f_body, f_hop = np.sqrt(w2) / (2 * np.pi)
        assert 0.96 * f_target < f_body <= f_target
        assert f_hop == pytest.approx(np.sqrt((k + kt) / mu) / (2 * np.pi), rel=0.04)
        expected_body.append(f_body)
        expected_hop.append(f_hop)
    sys2 = second_order(p)
    w2, phi = np.linalg.eig(np.linalg.solve(sys2.M, sys2.K))
    symmetric = np.abs(phi[2]) < 1e-9 * np.abs(phi).max(axis=0)
    got = np.sort(np.sqrt(w2[symmetric].real) / (2 * np.pi))
    assert got == pytest.approx(np.sort(expected_body + expected_hop), rel=1e-9)


@pytest.mark.parametrize("spec", DESIGNED_PROFILES, ids=lambda s: s.name)
def test_damped_quarter_cars_closed_form_and_the_damping_asked_for(spec):
    """With DI = 1 the damped poles of the car include each quarter car's, the roots of
    (m_s s^2 + c s + k)(m_u s^2 + c s + k + k_t) - (c s + k)^2; the body pole's zeta lies
    within 25 % below the target (c = 2 zeta sqrt(k m) counts the spring, not the softer
    ride rate with the tyre in series). The full car's heave and pitch modes likewise."""
    targets = dataclasses.replace(spec.nominal, dynamic_index=1.0)
    p = designed_parameters(targets)
    poles = np.linalg.eigvals(state_space(p).A)
    for i in (0, 2):
        arm = p.l2 if i == 0 else p.l1
        ms, mu, k, c, kt = p.m_s * arm / (2 * p.wheelbase_m), p.m_u[i], p.k[i], p.c[i], p.k_t[i]
        roots = np.roots(np.polysub(np.polymul([ms, c, k], [mu, c, k + kt]),
                                    np.polymul([c, k], [c, k])))
        for r in roots:
            assert np.min(np.abs(poles - r)) < 1e-9 * abs(r)
        body = min(roots, key=abs)
        assert 0.75 * targets.damping_ratio < -body.real / abs(body) <= targets.damping_ratio
    zeta = {m.label: m.damping_ratio for m in modes(PROFILES[spec.name])}
    for label in ("heave", "pitch"):
        assert 0.75 * spec.nominal.damping_ratio < zeta[label] <= spec.nominal.damping_ratio


@pytest.mark.parametrize("spec", DESIGNED_PROFILES, ids=lambda s: s.name)
def test_ranges_hold_the_nominal_and_every_corner(spec):
    ranges = parameter_ranges(spec)
    nominal = design(spec.nominal)
    assert set(ranges) == set(nominal)
    for name, (low, high) in ranges.items():
        assert low <= nominal[name] <= high, name
    for t in spec.corners()[:: max(1, len(spec.corners()) // 16)]:
        for name, value in design(t).items():
            assert ranges[name][0] <= value <= ranges[name][1], name
    for name, (low, high) in spec.ranges.items():
        assert low < getattr(spec.nominal, name) < high, name
    assert len(spec.corners()) == 2 ** len(spec.ranges)


def test_heavier_car_of_a_class_gets_stiffer_springs_for_the_same_frequency():
    """k_ride = m (2 pi f)^2: ranges of springs follow the mass range of the class."""
    heavy = dataclasses.replace(ZAFIRA_A.nominal, kerb_mass_kg=1500.0)
    light = dataclasses.replace(ZAFIRA_A.nominal, kerb_mass_kg=1350.0)
    assert design(heavy)["k_f"] > design(ZAFIRA_A.nominal)["k_f"] > design(light)["k_f"]
