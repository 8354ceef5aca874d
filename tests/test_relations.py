"""Each relation of §2–§3.5 against values computed by hand for the reference scene."""

import math

import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb
from powerbalance import collision as col
from powerbalance import energy as en
from powerbalance import oscillator as osc
from powerbalance import pair

REF = pb.preset("reference")
K = np.array([10.0, 14.0, 12.0, 10.0, 14.0])
M = np.ones(5)
OMEGA = np.sqrt(K)


def test_natural_frequencies_near_half_hertz():
    f = np.asarray(osc.natural_frequency(REF.mass, REF.stiffness)) / (2 * math.pi)
    np.testing.assert_allclose(f, np.sqrt(K) / (2 * math.pi), rtol=1e-14)
    assert 0.503 < f.min() < 0.504 and 0.595 < f.max() < 0.596  # §5.1: "about 0.5 Hz"


def test_input_power_eq2_and_band():
    p = osc.input_power(REF.mass, jnp.asarray(OMEGA), REF.psd, REF.band)
    np.testing.assert_allclose(p, 0.025, rtol=1e-15)  # m G / 4 = 1·0.1/4
    # a band of 0.55-5 Hz leaves the 0.503 Hz oscillators (1 and 4) unexcited
    p = osc.input_power(REF.mass, jnp.asarray(OMEGA), REF.psd, jnp.array([0.55, 5.0]))
    np.testing.assert_allclose(p, [0, 0.025, 0.025, 0, 0.025], rtol=1e-15)


def test_free_dissipation_eq3a():
    assert math.isclose(float(osc.free_dissipation(0.1, math.sqrt(10), 0.0791)), 0.1 * math.sqrt(10) * 0.0791)


def test_pair_constants_eq9_eq12():
    m = jnp.array([1.0, 2.0, 1.0])
    k = jnp.array([10.0, 14.0, 12.0])
    np.testing.assert_allclose(pair.sum_mass(m), [3, 3])
    np.testing.assert_allclose(pair.difference_mass(m), [-1, 1])
    np.testing.assert_allclose(pair.sum_stiffness(k), [24, 26])
    np.testing.assert_allclose(pair.difference_stiffness(k), [-4, 2])
    np.testing.assert_allclose(pair.mass_ratio(m), [-1 / 3, 1 / 3])
    np.testing.assert_allclose(pair.interaction_mass(m), [2 / 3, 2 / 3])
    # notes: interaction mass 0.5 kg, stiffness 5.833, 6.462, 5.455, 5.833 N/m
    np.testing.assert_allclose(pair.interaction_mass(REF.mass), 0.5)
    np.testing.assert_allclose(pair.interaction_stiffness(REF.stiffness), [140 / 24, 168 / 26, 120 / 22, 140 / 24])
    np.testing.assert_allclose(pair.interaction_frequency(REF.mass, REF.stiffness), np.sqrt(np.array([140 / 24, 168 / 26, 120 / 22, 140 / 24]) / 0.5))


def test_interaction_loss_factor_series_springs():
    np.testing.assert_allclose(pair.interaction_loss_factor(REF.stiffness, REF.loss_factor), 0.1)
    # η_i = (η₁k₂ + η₂k₁)/(k₁ + k₂) = (0.1·30 + 0.3·10)/40
    assert math.isclose(float(pair.interaction_loss_factor(jnp.array([10.0, 30.0]), jnp.array([0.1, 0.3]))[0]), 0.15)


def test_difference_frequency_and_initial_phase_eq33_eq66():
    omega = jnp.asarray(OMEGA)
    np.testing.assert_allclose(pair.difference_frequency(omega), [-0.5794, 0.2776, 0.3018, -0.5794], atol=1e-4)
    th0 = pair.initial_phase(omega, REF.gap, REF.wave_speed)
    np.testing.assert_allclose(th0, OMEGA[:-1] * 0.1, rtol=1e-14)
    assert abs(float(th0[0]) - 0.316) < 1e-3  # §5.1: "approximately 0.3 rad"


def test_threshold_eq34():
    s0 = col.threshold_energy(pair.interaction_stiffness(REF.stiffness), REF.gap)
    assert math.isclose(float(s0[0]), 140 / 24 * 0.01 / 2, rel_tol=1e-14)
    assert abs(float(s0[0]) - 0.0292) < 1e-4  # §5.1 prints 0.028 J


def test_difference_energy_eq31_eq63_inverse():
    e_l, e_r = jnp.array([0.05, 0.02, 0.0]), jnp.array([0.03, 0.02, 0.04])
    th = jnp.array([0.7, 0.0, 2.0])
    floor = jnp.zeros(3) + 1e-30
    e_hat = en.difference_energy(e_l, e_r, th, floor)
    expected = 0.5 * (e_l + e_r) - np.sqrt(e_l * e_r) * np.cos(th)
    np.testing.assert_allclose(e_hat, expected, rtol=1e-12)
    assert float(e_hat[1]) == 0.0  # equal energies in phase: no difference energy
    # eq. (31b) with q from the energies: (E/2)(1 − q cos θ̂), q = 2√(EᵣEᵣ₊₁)/(Eᵣ + Eᵣ₊₁)
    q = 2 * np.sqrt(0.05 * 0.03) / 0.08
    assert math.isclose(float(e_hat[0]), 0.04 * (1 - q * math.cos(0.7)), rel_tol=1e-12)
    np.testing.assert_allclose(en.cos_phase(e_l[:2], e_r[:2], e_hat[:2], floor[:2]), np.cos(th[:2]), rtol=1e-10)
    np.testing.assert_allclose(en.sum_energy(e_l, e_r, th, floor) + e_hat, e_l + e_r, rtol=1e-14)


def test_cos_phase_partials_eq65_match_autodiff():
    import jax

    e_l, e_r, e_hat = 0.05, 0.03, 0.015
    floor = 1e-30
    partials = en.cos_phase_partials(jnp.array([e_l]), jnp.array([e_r]), jnp.array([e_hat]), jnp.array([floor]))
    auto = jax.grad(lambda a, b, c: en.cos_phase(a, b, c, floor), argnums=(0, 1, 2))(e_l, e_r, e_hat)
    for p, a in zip(partials, auto):
        assert math.isclose(float(p[0]), float(a), rel_tol=1e-9)


def test_energy_ratio_limits_eq57():
    b2 = jnp.array([0.0, 1.0, 1e12])
    np.testing.assert_allclose(col.energy_ratio(b2), [0.0, 0.5, 1.0], atol=1e-12)
    # eq. (58): the same number as 1 − Ŝ₀/Ê with β² = (Ê − Ŝ₀)/Ŝ₀
    s0, e_hat = 0.029, 0.05
    assert math.isclose(float(col.energy_ratio((e_hat - s0) / s0)), 1 - s0 / e_hat, rel_tol=1e-14)


def test_contact_frequency_and_time_eq38_eq39():
    k_i = jnp.asarray(140 / 24)
    omega_i = jnp.sqrt(k_i / 0.5)
    w_hat = col.contact_frequency(omega_i, 100.0, k_i)
    assert math.isclose(float(w_hat), math.sqrt((140 / 24 + 100) / 0.5), rel_tol=1e-14)
    assert abs(float(w_hat) - 14.5) < 0.1  # notes: about 14.5 rad/s
    t_max = col.max_contact_time(w_hat)
    assert abs(float(t_max) - 0.216) < 1e-3  # notes: at most about 0.216 s
    w_soft = col.contact_frequency(omega_i, 20.0, k_i)
    assert abs(float(col.max_contact_time(w_soft)) - 0.437) < 2e-3
    # eq. (39) as printed, at β̂² = 3: √(1 − 1/2)
    assert math.isclose(float(col.contact_time(t_max, 3.0)), float(t_max) * math.sqrt(0.5), rel_tol=1e-14)
    assert float(col.contact_time(t_max, 0.0)) == 0.0
    assert math.isclose(float(col.contact_time(t_max, 1e16)), float(t_max), rel_tol=1e-7)
    assert math.isclose(float(col.impact_strength_squared(2.0, 100.0, k_i)), 2 * (1 + 100 / (140 / 24)), rel_tol=1e-14)


def test_half_cycle_time_bounds_eq41():
    k_i = jnp.asarray(140 / 24)
    omega_i = jnp.sqrt(k_i / 0.5)
    w_hat = col.contact_frequency(omega_i, 100.0, k_i)
    t_max = col.max_contact_time(w_hat)
    for b2 in [0.0, 0.1, 1.0, 10.0, 1e8]:
        t_r = float(col.half_cycle_time(omega_i, w_hat, col.contact_time(t_max, b2)))
        assert math.pi / float(w_hat) - 1e-12 <= t_r <= math.pi / float(omega_i) + 1e-12
    assert math.isclose(float(col.half_cycle_time(omega_i, w_hat, 0.0)), math.pi / float(omega_i), rel_tol=1e-14)
    assert math.isclose(float(col.half_cycle_time(omega_i, w_hat, t_max)), math.pi / float(w_hat), rel_tol=1e-12)


def test_restitution_eq43():
    # ε = exp(−(η/4) ω̂_i t_c): hand value at η = 1, ω̂_i = 14.549, t_c = 0.1
    assert math.isclose(float(col.restitution(1.0, 14.549, 0.1)), math.exp(-0.25 * 14.549 * 0.1), rel_tol=1e-14)
    assert float(col.restitution(1.0, 14.549, 0.0)) == 1.0  # ε → 1 at onset
    eta = col.combined_loss_factor(0.1, 140 / 24, 1.0, 100.0)
    assert math.isclose(float(eta), (0.1 * 140 / 24 + 100) / (140 / 24 + 100), rel_tol=1e-14)


def test_collision_loss_transfer_eq49_eq59():
    assert math.isclose(float(col.collision_loss(0.01, 0.6)), 0.01 * (1 - 0.36), rel_tol=1e-14)
    # equal masses (μ = 0): X = (1 + ε) m_i β²/(1 + β²) (Eᵣ − Eᵣ₊₁)/m
    x = col.energy_transfer(0.06, 0.04, 1.0, 1.0, 0.5, 0.0, 1.0, 0.02, 0.6)
    assert math.isclose(float(x), 1.6 * 0.5 * 0.5 * 0.02, rel_tol=1e-14)
    # equal E/m: only the mass-ratio term, from the heavier (r, μ > 0) to the lighter
    x_mu = col.energy_transfer(0.1, 0.05, 2.0, 1.0, 2 / 3, 1 / 3, 1.0, 0.02, 0.6)
    assert math.isclose(float(x_mu), 1.6 * 0.5 * (1 / 3) * 0.02 * 1.6, rel_tol=1e-14)


def test_contact_share_appendix_a():
    c = col.contact_share(0.1, 140 / 24, 1.0, 100.0)
    assert math.isclose(float(c), 100 / (0.1 * 140 / 24 + 100), rel_tol=1e-14)
    assert float(col.contact_share(0.0, 5.0, 0.0, 100.0)) == 0.5
    assert float(col.contact_share(0.1, 5.0, 0.0, 100.0)) == 0.0


@pytest.mark.parametrize("b2", [1e-6, 0.3, 5.0])
def test_half_cycle_between_contact_and_free_periods_for_reference_pairs(b2):
    model = pb.PowerBalance(REF)
    omega_i = pair.interaction_frequency(REF.mass, REF.stiffness)
    k_i = pair.interaction_stiffness(REF.stiffness)
    w_hat = col.contact_frequency(omega_i, REF.contact_stiffness, k_i)
    t_c = col.contact_time(col.max_contact_time(w_hat), col.impact_strength_squared(b2, REF.contact_stiffness, k_i))
    t_r = np.asarray(col.half_cycle_time(omega_i, w_hat, t_c))
    assert np.all(t_r >= np.pi / np.asarray(w_hat)) and np.all(t_r <= np.pi / np.asarray(omega_i))
    assert model.threshold.shape == (4,)


def test_model_restitution_tends_to_one_at_onset():
    """ε of the model's pair terms as Ê → Ŝ₀ from above (tiny onset width): ε → 1, t_c → 0."""
    model = pb.PowerBalance(REF, pb.Regularisation(onset_width=1e-12, energy_floor=1e-9))
    e = np.full(5, 0.06)
    s0 = np.asarray(model.threshold)
    eps = []
    for excess in (1e-2, 1e-4, 1e-6):
        th = np.arccos((0.06 - s0 * (1 + excess)) / 0.06)
        pt = model.pair_terms(jnp.asarray(e), jnp.asarray(th))
        eps.append(np.asarray(pt.restitution))
        assert np.all(np.asarray(pt.contact_time) < 0.216 * np.sqrt(excess * 20))
    assert np.all(eps[2] > 0.995) and np.all(eps[2] > eps[1]) and np.all(eps[1] > eps[0])
