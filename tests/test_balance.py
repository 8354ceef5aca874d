"""The power balance: smoothness of the right-hand side, exact books, closed-form limits."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb
from helpers import PRESETS, adaptive

REF = pb.preset("reference")


def _finite(tree):
    return all(bool(jnp.all(jnp.isfinite(x))) for x in jax.tree_util.tree_leaves(tree))


@jax.jit
def _rhs_and_jacobian(model, y):
    f = lambda yy: model.vector_field(0.0, yy)
    return f(y), jax.jacfwd(f)(y)


SCENES = {
    "reference": REF,
    "identical (ω̂ = 0)": REF.replace(stiffness=10.0),
    "stiff contact 1e6": REF.replace(contact_stiffness=1e6),
    "soft contact 0.1": REF.replace(contact_stiffness=0.1),
    "no damping": REF.replace(loss_factor=0.0, contact_loss_factor=0.0),
    "n = 2": REF.replace(mass=[1.0, 1.0], stiffness=[10.0, 14.0], loss_factor=0.1) if False else pb.Scene(
        mass=1.0, stiffness=[10.0, 14.0], loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
        contact_loss_factor=1.0, psd=0.1, band=[0, 5], wave_speed=1.0),
}


def _onset_phase(model, e):
    """The phase at which the difference energy of every pair equals its threshold."""
    s0 = np.asarray(model.threshold)
    e = np.asarray(e)
    s = np.sqrt(e[:-1] * e[1:])
    return np.arccos(np.clip((0.5 * (e[:-1] + e[1:]) - s0) / s, -1, 1))


def _states(model):
    n = model.scene.n
    rng = np.random.default_rng(0)
    e_typ = np.full(n, 0.06)
    out = {"rest": model.initial_state()}
    for label, th in {"θ̂ = 0": 0.0, "θ̂ = π": math.pi, "θ̂ = 1e-9": 1e-9, "θ̂ = −π/2": -math.pi / 2}.items():
        out[label] = model.initial_state(e_typ * (1 + 0.3 * rng.random(n)), th)
    out["rest, θ̂ = 0"] = model.initial_state(np.zeros(n), 0.0)
    one_zero = e_typ.copy()
    one_zero[0] = 0.0
    out["E₁ = 0"] = model.initial_state(one_zero, 1.0)
    out["onset Ê = Ŝ₀"] = model.initial_state(e_typ, _onset_phase(model, e_typ))
    out["deep in contact"] = model.initial_state(e_typ * 5, math.pi)
    return out


@pytest.mark.parametrize("scene_name", list(SCENES))
def test_rhs_and_jacobian_finite_at_special_states(scene_name):
    model = pb.PowerBalance(SCENES[scene_name])
    for label, y in _states(model).items():
        f, jac = _rhs_and_jacobian(model, y)
        assert _finite(f), f"{scene_name}: non-finite right-hand side at {label}"
        assert _finite(jac), f"{scene_name}: non-finite Jacobian at {label}"


def test_rhs_is_continuously_differentiable_across_onset():
    """The Jacobian just below and just above Ê = Ŝ₀ agrees (no kink at the onset)."""
    model = pb.PowerBalance(REF)
    e = np.full(5, 0.06)
    th = _onset_phase(model, e)
    below = _rhs_and_jacobian(model, model.initial_state(e, th - 1e-7))[1]
    above = _rhs_and_jacobian(model, model.initial_state(e, th + 1e-7))[1]
    for a, b in zip(jax.tree_util.tree_leaves(below), jax.tree_util.tree_leaves(above)):
        scale = max(float(jnp.max(jnp.abs(a))), 1e-12)
        assert float(jnp.max(jnp.abs(a - b))) < 1e-3 * scale


def test_one_oscillator_has_no_pair_terms():
    one = pb.Scene(mass=2.0, stiffness=[10.0], loss_factor=0.1, gap=[], contact_stiffness=[],
                   contact_loss_factor=[], psd=0.1, band=[0, 5], wave_speed=1.0)
    model = pb.PowerBalance(one)
    y = model.initial_state([0.03])
    assert y.phase.shape == (0,) and y.collision_work.shape == (0,)
    dy = model.vector_field(0.0, y)
    p = 2.0 * 0.1 / 4
    assert math.isclose(float(dy.energy[0]), p - 0.1 * math.sqrt(5.0) * 0.03, rel_tol=1e-14)


@pytest.mark.parametrize("name", PRESETS)
def test_books_close_on_presets(name):
    r = adaptive(name)
    win = np.asarray(jnp.sum(r.input_work, axis=-1))
    assert win[-1] == pytest.approx(12.0 * 5 * 0.025, rel=1e-12)
    assert np.max(np.abs(np.asarray(r.balance_error))) <= 1e-9 * win[-1]
    assert np.all(np.asarray(r.energy) >= 0)
    # the rates are never negative; the solver's dense output between steps may dip by ~rtol
    for w in (r.collision_work, r.internal_work):
        assert np.all(np.diff(np.asarray(w), axis=0) >= -1e-9 * win[-1])


def test_books_close_at_loose_tolerance():
    """The books are a linear invariant: they close to round-off however coarse the steps."""
    r = pb.simulate(REF, 12.0, rtol=1e-3, atol=1e-6)
    assert abs(float(r.balance_error[-1])) <= 1e-12 * float(jnp.sum(r.input_work[-1]))


def test_no_collisions_gives_the_free_oscillator():
    """A gap that never closes: E(t) = (P/ηω)(1 − exp(−ηωt)), to 1e-8 relative."""
    scene = REF.replace(gap=100.0)
    r = pb.simulate(scene, 12.0, rtol=1e-12, atol=1e-15, n_save=25)
    t = np.asarray(r.ts)[1:, None]
    lam = 0.1 * np.sqrt(np.array([10.0, 14.0, 12.0, 10.0, 14.0]))
    exact = 0.025 / lam * (1 - np.exp(-lam * t))
    np.testing.assert_allclose(np.asarray(r.energy)[1:], exact, rtol=1e-8)
    np.testing.assert_allclose(exact[-1] / (1 - np.exp(-lam * 12.0)), [0.0791, 0.0668, 0.0722, 0.0791, 0.0668], atol=1e-4)
    assert float(jnp.max(r.collision_work)) < 1e-12


def test_no_excitation_decays_from_initial_energy():
    """No excitation, no collisions: Eᵣ(t) = Eᵣ(0) exp(−ηᵣωᵣt)."""
    scene = REF.replace(psd=0.0, gap=100.0)
    e0 = np.array([0.05, 0.02, 0.04, 0.01, 0.03])
    r = pb.simulate(scene, 12.0, energy0=e0, rtol=1e-12, atol=1e-15, n_save=13)
    lam = 0.1 * np.sqrt(np.array([10.0, 14.0, 12.0, 10.0, 14.0]))
    np.testing.assert_allclose(np.asarray(r.energy), e0 * np.exp(-lam * np.asarray(r.ts)[:, None]), rtol=1e-8)
    assert float(jnp.sum(r.input_work[-1])) == 0.0
    np.testing.assert_allclose(float(jnp.sum(r.internal_work[-1])), e0.sum() - float(jnp.sum(r.energy[-1])), rtol=1e-10)


def test_initial_state_defaults():
    model = pb.PowerBalance(REF)
    y = model.initial_state()
    np.testing.assert_array_equal(y.energy, 0.0)
    np.testing.assert_allclose(y.phase, np.sqrt([10.0, 14.0, 12.0, 10.0]) * 0.1)
    y = model.initial_state([0.01] * 5, [0.5] * 4)
    np.testing.assert_allclose(y.phase, 0.5)


def test_state_holds_only_what_the_scene_needs():
    r = adaptive("reference")
    n = 5
    assert r.state.energy.shape[1:] == (n,) and r.state.phase.shape[1:] == (n - 1,)
    assert r.state.collision_work.shape[1:] == (n - 1,) and r.state.internal_work.shape[1:] == (n,)
    assert len(jax.tree_util.tree_leaves(r.state)) == 5


def test_regularisation_widths_converge():
    """Total collision work changes less and less as each width shrinks (docs/model.md table)."""
    base = float(pb.simulate(REF, 12.0, rtol=1e-10, atol=1e-13, n_save=2).total_collision_work[-1])
    for field in ("onset_width", "phase_width"):
        values = []
        for w in (1e-3, 1e-4, 1e-5):
            reg = pb.Regularisation(**{field: w})
            values.append(float(pb.simulate(REF, 12.0, rtol=1e-10, atol=1e-13, n_save=2, regularisation=reg).total_collision_work[-1]))
        assert abs(values[0] - base) < 1e-9
        d1, d2 = abs(values[1] - values[0]), abs(values[2] - values[1])
        assert d2 < d1 and d1 < 2e-4 * base, (field, values)
