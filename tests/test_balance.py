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
    "n = 2": pb.Scene(mass=1.0, stiffness=[10.0, 14.0], loss_factor=0.1, gap=0.1, contact_stiffness=100.0,
                      contact_loss_factor=1.0, psd=0.1, band=[0, 5], wave_speed=1.0),
    "gap 1e-4": REF.replace(gap=1e-4),
    "gap 1e3": REF.replace(gap=1e3),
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


def _random_scene(rng, n):
    mass = rng.uniform(0.8, 1.2, n)
    return pb.Scene(
        mass=mass, stiffness=mass * rng.uniform(8.0, 16.0, n), loss_factor=rng.choice([0.0, 0.05, 0.2], n),
        gap=rng.choice([1e-4, 0.01, 0.1, 1.0], n - 1), contact_stiffness=10.0 ** rng.uniform(-1, 6, n - 1),
        contact_loss_factor=rng.choice([0.0, 0.1, 1.0, 10.0], n - 1), psd=rng.choice([0.0, 0.1]),
        band=rng.choice([[0.0, 5.0], [0.55, 5.0]]), wave_speed=rng.uniform(0.5, 5.0),
    )


@pytest.mark.slow  # 9.8 s (the default run measured 5:49–6:09 on a clean clone, over its 5 minutes): the books and the Jacobian at the special states stay there
def test_rhs_smooth_and_books_exact_at_random_states_and_scenes():
    """Random admissible scenes (unequal masses, zero loss factors, no excitation, a band that
    leaves some oscillators out, gaps 1e-4 to 1 m, contacts 0.1 to 1e6 N/m) and states: the
    right-hand side and its Jacobian are finite, every rate of work is non-negative, an empty
    oscillator never loses energy, and the books close at each state to round-off."""
    rng = np.random.default_rng(7)
    for _ in range(12):
        n = int(rng.choice([2, 3, 7]))
        model = pb.PowerBalance(_random_scene(rng, n))
        for _ in range(6):
            e = rng.choice([0.0, 1e-12, 0.01, 0.1, 10.0], n) * rng.uniform(0.5, 1.5, n)
            th = rng.choice([0.0, np.pi, -np.pi, 1e-9, rng.uniform(-4, 4)], n - 1)
            f, jac = _rhs_and_jacobian(model, model.initial_state(e, th))
            assert _finite(f) and _finite(jac), (model.scene, e, th)
            books = f.input_work.sum() - f.energy.sum() - f.internal_work.sum() - f.collision_work.sum()
            scale = float(jnp.abs(f.energy).sum() + f.input_work.sum() + f.internal_work.sum()) + 1e-30
            assert abs(float(books)) <= 1e-12 * scale
            assert np.all(np.asarray(f.collision_work) >= 0) and np.all(np.asarray(f.internal_work) >= 0)
            assert np.all(np.asarray(f.energy)[e == 0] >= 0)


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


@pytest.mark.slow  # 24 s (its own compile); the books are checked at the default tolerance on every preset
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
    assert float(jnp.max(r.collision_work)) < 1e-12


@pytest.mark.slow  # a 150 s solve: with the closed form above 23 s of the default suite
def test_no_collisions_reaches_the_notes_steady_energies():
    """The notes' steady energies P/(ηω), reached by a long solve (n_save as above: the same
    compiled program, the implicit default's step budget does not depend on t1)."""
    scene = REF.replace(gap=100.0)
    late = pb.simulate(scene, 150.0, n_save=25)
    np.testing.assert_allclose(late.energy[-1], [0.0791, 0.0668, 0.0722, 0.0791, 0.0668], atol=1e-4)


def test_one_oscillator_solve_is_the_free_oscillator():
    one = pb.Scene(mass=2.0, stiffness=[18.0], loss_factor=0.05, gap=[], contact_stiffness=[],
                   contact_loss_factor=[], psd=0.2, band=[0, 5], wave_speed=1.0)
    r = pb.simulate(one, 20.0, rtol=1e-12, atol=1e-15, n_save=11)
    lam = 0.05 * 3.0
    exact = (2.0 * 0.2 / 4) / lam * (1 - np.exp(-lam * np.asarray(r.ts)[1:]))
    np.testing.assert_allclose(np.asarray(r.energy)[1:, 0], exact, rtol=1e-8)
    assert r.phase.shape == (11, 0) and r.collision_work.shape == (11, 0)
    assert abs(float(r.balance_error[-1])) < 1e-13


@pytest.mark.slow  # over 12 s on 2 cores: the default suite stays within 5 minutes
def test_random_scenes_solve_with_energies_non_negative_and_books_closed():
    rng = np.random.default_rng(3)
    for _ in range(4):
        scene = _random_scene(rng, int(rng.choice([2, 3])))
        r = pb.simulate(scene, 6.0, solver="kvaerno5", rtol=1e-6, atol=1e-10, n_save=61, max_steps=50_000)
        scale = float(jnp.sum(r.input_work[-1])) + 1e-12
        assert float(jnp.min(r.energy)) >= -1e-12 * max(scale, 1.0), scene
        assert abs(float(r.balance_error[-1])) <= 1e-9 * max(scale, 1e-3)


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


def _collision_work_at(**widths):
    reg = pb.Regularisation(**widths)
    return float(pb.simulate(REF, 12.0, solver="dopri8", rtol=1e-10, atol=1e-13, n_save=2, model=pb.PaperModel(reg),
                             max_steps=300_000).total_collision_work[-1])


@pytest.mark.slow  # 6.6 s (the default run measured 5:49–6:09 on a clean clone, over its 5 minutes)
def test_regularisation_widths_plateau():
    """Total collision work changes less and less as the onset width and energy floor shrink,
    and by under 3e-4 as the phase width goes from 1e-3 to 1e-7 (docs/model.md table)."""
    for field, values in (("onset_width", (1e-3, 1e-4, 1e-5)), ("energy_floor", (1e-6, 1e-7, 1e-8))):
        w = [_collision_work_at(**{field: v}) for v in values]
        assert abs(w[2] - w[1]) <= abs(w[1] - w[0]) + 1e-12 and abs(w[1] - w[0]) < 1e-5 * w[0], (field, w)
    phase = [_collision_work_at(phase_width=v) for v in (1e-3, 1e-5, 1e-7)]
    assert max(phase) - min(phase) < 3e-4 * phase[0], phase


@pytest.mark.xfail(strict=True, reason="measured: with phase_width 1e-9 (Kvaerno5) the collision work is 0.0 J, "
                   "against 0.5556 J at the default 1e-3: in the zero-width limit the phase equation of eqs. "
                   "(63)-(65) pins every phase at 0 from rest (energy enters unequal oscillators in phase) "
                   "and no collision ever happens")
@pytest.mark.slow  # Kvaerno5's program of its own (11-17 s): the default suite stays within 5 minutes
def test_zero_phase_width_limit_keeps_the_collisions():
    reg = pb.Regularisation(phase_width=1e-9)
    r = pb.simulate(REF, 12.0, solver="kvaerno5", rtol=1e-7, atol=1e-10, n_save=2, model=pb.PaperModel(reg), max_steps=300_000)
    assert float(r.total_collision_work[-1]) > 0.5 * _collision_work_at()
