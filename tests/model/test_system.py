"""The 7-DOF model against closed forms, limiting cases and symmetry."""

import numpy as np
import pytest

from model.frf import frequency_response
from model.modal import modes, normal_modes, undamped_modes
from model.parameters import (
    CORNERS,
    G_MS2,
    ZAFIRA_2001,
    Faults,
    ParameterError,
    apply_faults,
    load_profile,
    pressure_drop_pct,
    tyre_stiffness_ratio,
)
from model.system import OUTPUTS, second_order, state_space


def quarter_car_params():
    """Zafira with pitch dynamic index 1: the symmetric half car splits into quarter cars.

    With I_p = m_s l1 l2 the body's mass acts as two point masses over the axles,
    m_s l2 / L front and m_s l1 / L rear; under in-phase left/right input (no roll)
    each corner then moves as a quarter car with half of its axle's share.
    """
    p = ZAFIRA_2001
    return p.replace(I_p=p.m_s * p.l1 * p.l2)


def quarter_car_sprung_mass(p, corner: int) -> float:
    share = p.l2 if corner < 2 else p.l1
    return p.m_s * share / (2 * p.wheelbase_m)


def test_static_deflection_under_gravity_matches_lever_rule():
    """K q = gravity loads; each tyre carries the lever-rule corner load (statics by hand)."""
    p = ZAFIRA_2001
    sys2 = second_order(p)
    f = -G_MS2 * np.array([p.m_s, 0, 0, *p.m_u])
    q = np.linalg.solve(sys2.K, f)
    tyre_compression = -q[3:]
    assert tyre_compression == pytest.approx(p.static_tyre_deflection_m, rel=1e-12)
    # spec: about 22 mm at the front
    assert 0.021 < tyre_compression[0] < 0.023
    sprung_load = p.static_corner_load_n - G_MS2 * p.corner_array("m_u")
    suspension_compression = (sys2.T @ q[:3]) - q[3:]
    assert -suspension_compression == pytest.approx(sprung_load / p.corner_array("k"), rel=1e-12)


def test_mass_stiffness_matrices_symmetric_positive_definite():
    sys2 = second_order(ZAFIRA_2001)
    for m in (sys2.M, sys2.K, sys2.C):
        assert np.allclose(m, m.T)
    assert np.all(np.linalg.eigvalsh(sys2.K) > 0)
    assert np.all(np.linalg.eigvalsh(sys2.C) >= -1e-9)


def test_decoupled_quarter_car_frequencies_closed_form():
    """With dynamic index 1 the symmetric (no-roll) modes are the quarter cars' (quartic roots)."""
    p = quarter_car_params()
    expected = []
    for i in (0, 2):
        ms, mu = quarter_car_sprung_mass(p, i), p.m_u[i]
        k, kt = p.k[i], p.k_t[i]
        # ms mu w^4 - (ms (k + kt) + mu k) w^2 + k kt = 0
        w2 = np.roots([ms * mu, -(ms * (k + kt) + mu * k), k * kt])
        expected += list(np.sqrt(w2) / (2 * np.pi))
    f_hz, phi = undamped_modes(p)
    symmetric = (np.abs(phi[2]) < 1e-9) & np.isclose(phi[3], phi[4]) & np.isclose(phi[5], phi[6])
    assert symmetric.sum() == 4
    assert np.sort(f_hz[symmetric]) == pytest.approx(np.sort(expected), rel=1e-9)


def test_decoupled_quarter_car_frequency_response_closed_form():
    """Body above FL / front axle input equals the quarter car's transfer function."""
    p = quarter_car_params()
    f = np.linspace(0.2, 20, 200)
    w = 2 * np.pi * f
    ms, mu, k, c, kt = quarter_car_sprung_mass(p, 0), p.m_u[0], p.k[0], p.c[0], p.k_t[0]
    ks = k + 1j * w * c
    den = (ks - ms * w**2) * (ks + kt - mu * w**2) - ks**2
    h_body = ks * kt / den
    h_wheel = (ks - ms * w**2) * kt / den
    r = frequency_response(state_space(p), f, ["z_s1", "z_u1", "z_s3"], ["front_axle"])
    assert r("z_s1", "front_axle") == pytest.approx(h_body, rel=1e-9)
    assert r("z_u1", "front_axle") == pytest.approx(h_wheel, rel=1e-9)
    assert np.max(np.abs(r("z_s3", "front_axle"))) < 1e-9  # the rear axle is decoupled


def test_full_width_input_excites_no_roll():
    """Left-right symmetry: in-phase left and right inputs give zero roll at every frequency."""
    f = np.logspace(-1, 1.5, 100)
    r = frequency_response(state_space(ZAFIRA_2001), f, ["roll", "heave"],
                           ["front_axle", "rear_axle", "all", "road"], speed_kmh=24)
    assert np.max(np.abs(r.H[0, :, 0, :])) < 1e-12
    assert np.max(np.abs(r.H[0, :, 1, :])) > 0.1


def test_static_gain_unity_for_heave_input():
    """At 0 Hz all bodies follow a uniform road lift: unit gain, zero deflections."""
    r = frequency_response(state_space(ZAFIRA_2001), [1e-6],
                           ["heave", "z_u3", "tyre_deflection_front_left",
                            "suspension_travel_rear_right", "pitch"], ["all"])
    assert np.abs(r.H[0, 0, :, 0]) == pytest.approx([1, 1, 0, 0, 0], abs=1e-6)


def test_zero_damping_modes_equal_undamped_eigenproblem():
    """Limiting case: without damping |lambda| are the roots of det(K - w^2 M) = 0."""
    p = ZAFIRA_2001.replace(c=(0.0,) * 4)
    damped = sorted(m.natural_frequency_hz for m in modes(p))
    f_hz, _ = undamped_modes(p)
    assert damped == pytest.approx(np.sort(f_hz), rel=1e-9)
    assert all(abs(m.damping_ratio) < 1e-9 for m in modes(p))


def test_modes_of_study_vehicle_are_labelled_and_in_expected_bands():
    """Spec: body modes 0.5-1.7 Hz, undamped wheel hop about sqrt((k_f + k_tf) / m_uf) / 2 pi."""
    ms = normal_modes(ZAFIRA_2001)
    assert len(ms) == 7
    body = [m for m in ms if m.label in ("heave", "pitch", "roll")]
    assert [m.label for m in body] == ["roll", "pitch", "heave"]
    assert all(0.5 < m.frequency_hz < 1.7 for m in body)
    p = ZAFIRA_2001
    f_hop_front = np.sqrt((p.k[0] + p.k_t[0]) / p.m_u[0]) / (2 * np.pi)
    assert 7.8 < f_hop_front < 7.9
    front = [m for m in ms if m.label.startswith("front_axle")]
    assert len(front) == 2
    # the body's inertia lowers the front axle-hop mode below the fixed-body value
    assert all(0.85 * f_hop_front < m.frequency_hz < 1.01 * f_hop_front for m in front)


def test_undamped_modes_are_the_eigenvalues_of_k_and_m_not_the_damped_modulus():
    """Undamped: the roots of det(K - w^2 M) = 0, here as the eigenvalues of the unsymmetric
    M^-1 K by the general solver; the study's 0.582, 1.111, 1.507 and 7.76-7.88 Hz.

    The damped modes' |lambda| / 2 pi is another number: heavy, non-proportional damping
    moves the heave mode's from 1.507 to 1.664 Hz.
    """
    sys2 = second_order(ZAFIRA_2001)
    normal = normal_modes(ZAFIRA_2001)
    w2 = np.sort(np.linalg.eigvals(np.linalg.solve(sys2.M, sys2.K)).real)
    assert [m.frequency_hz for m in normal] == pytest.approx(np.sqrt(w2) / (2 * np.pi), rel=1e-9)
    for m in normal:
        assert m.shape @ sys2.M @ m.shape == pytest.approx(1.0)
    f = [round(m.frequency_hz, 3) for m in normal]
    assert f[:3] == [0.582, 1.111, 1.507]
    assert 7.76 < f[3] < f[6] < 7.88
    damped = {m.label: m.natural_frequency_hz for m in modes(ZAFIRA_2001)}
    assert damped["heave"] == pytest.approx(1.664, abs=1e-3)
    assert damped["heave"] > 1.1 * next(m.frequency_hz for m in normal if m.label == "heave")


def test_a_single_soft_tyre_localises_wheel_hop_at_its_corner():
    p = apply_faults(ZAFIRA_2001, Faults(tyre_pressure_drop_pct={"front_left": 35}))
    labels = [m.label for m in modes(p)]
    assert "wheel_hop_front_left" in labels and "wheel_hop_front_right" in labels
    fl = next(m for m in modes(p) if m.label == "wheel_hop_front_left")
    fr = next(m for m in modes(p) if m.label == "wheel_hop_front_right")
    assert fl.natural_frequency_hz < fr.natural_frequency_hz


def test_pressure_stiffness_relation_of_the_spec():
    """Spec section 7: a 20 % pressure drop is a 14 % stiffness drop (alpha = 0.3)."""
    assert tyre_stiffness_ratio(20.0) == pytest.approx(0.86)
    assert pressure_drop_pct(0.86) == pytest.approx(20.0)
    assert tyre_stiffness_ratio(100.0) == pytest.approx(0.3)


def test_payload_parallel_axis_and_static_balance():
    """Payload at x_p: total static load grows by m_p g and moments balance about the new CG."""
    p0 = ZAFIRA_2001
    p = apply_faults(p0, Faults(payload_kg=200.0, payload_x_m=-1.0))
    assert p.m_s == 1490.0
    assert p.wheelbase_m == pytest.approx(p0.wheelbase_m)
    added_n = p.static_corner_load_n.sum() - p0.static_corner_load_n.sum()
    assert added_n == pytest.approx(200 * G_MS2)
    # moment of the masses about the old CG is unchanged by where we put the origin
    dx = p0.l1 - p.l1
    assert p.m_s * dx == pytest.approx(200.0 * -1.0)
    assert p.I_p == pytest.approx(p0.I_p + p0.m_s * dx**2 + 200.0 * (-1.0 - dx) ** 2)


def test_outputs_are_named_with_units_for_every_corner():
    assert {f"tyre_deflection_{c}" for c in CORNERS} <= set(OUTPUTS)
    assert {"heave", "pitch", "roll"} <= set(OUTPUTS)
    ss = state_space(ZAFIRA_2001)
    assert ss.C.shape == (len(OUTPUTS), 14) and ss.inputs == ("z_r1", "z_r2", "z_r3", "z_r4")
    assert state_space(ZAFIRA_2001.replace(c_t=(50.0,) * 4)).has_rate_inputs


@pytest.mark.parametrize("overrides, field", [
    ({"m_s": -1.0}, "m_s"),
    ({"k_tf": 0.0}, "k_t[front_left]"),
    ({"c_3": -5.0}, "c[rear_left]"),
    ({"k_fr": 1.0}, "k_fr"),
    ({"m_s": "heavy"}, "m_s"),
    ({"m_s": float("nan")}, "m_s"),
])
def test_unphysical_or_unknown_parameters_are_refused_naming_the_field(overrides, field):
    with pytest.raises(ParameterError) as err:
        load_profile("vauxhall-zafira-2001", overrides)
    assert err.value.field == field
    assert field in str(err.value)


def test_unknown_profile_refused():
    with pytest.raises(ParameterError, match="profile"):
        load_profile("trabant-601")


def test_overrides_by_axle_and_corner():
    p = load_profile("vauxhall-zafira-2001", {"k_tf": 150000, "c_4": 100.0, "m_s": 1300})
    assert p.k_t == (150000.0, 150000.0, 182470.0, 182470.0)
    assert p.c[3] == 100.0 and p.m_s == 1300.0
