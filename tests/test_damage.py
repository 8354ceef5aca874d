"""Damage that changes the row (docs/model.md § 14): the laws, their checks, the books with
degradation on, a closed-form oscillator, derivatives through the laws, and the direct ensembles."""

from __future__ import annotations

import math
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from scipy.integrate import solve_ivp

import powerbalance as pb
from powerbalance import Damage, ExponentialLaw, TabulatedLaw


def _row_damage(**overrides):
    laws = dict(stiffness=ExponentialLaw(0.3, 0.5), loss_factor=ExponentialLaw(-0.5, 0.5),
                contact_stiffness=ExponentialLaw(0.5, 0.05), contact_loss_factor=ExponentialLaw(-1.0, 0.5),
                capacity=2.0, contact_capacity=0.3)
    laws.update(overrides)
    return Damage(**laws)


@pytest.fixture(scope="module")
def reference():
    return pb.preset("reference")


# -- the laws ------------------------------------------------------------------------------------
def test_exponential_law_by_hand():
    law = ExponentialLaw(0.3, 2.0)
    w = jnp.array([0.0, 2.0, 1e6])
    np.testing.assert_allclose(law.factor(w), [1.0, 1 - 0.3 * (1 - math.exp(-1)), 0.7], rtol=1e-15)
    lossier = ExponentialLaw(-0.5, 1.0)
    np.testing.assert_allclose(lossier.factor(jnp.array([1.0])), [1 + 0.5 * (1 - math.exp(-1))], rtol=1e-15)


def test_tabulated_law_by_hand():
    law = TabulatedLaw([0.0, 1.0, 3.0], [1.0, 0.5, 0.25])
    np.testing.assert_allclose(law.factor(jnp.array([0.0, 0.5, 2.0, 10.0])), [1.0, 0.75, 0.375, 0.25], rtol=1e-15)
    per = TabulatedLaw([[0.0, 1.0], [0.0, 2.0]], [[1.0, 0.5], [1.0, 0.9]])
    np.testing.assert_allclose(per.factor(jnp.array([0.5, 1.0])), [0.75, 0.95], rtol=1e-15)
    # a history (T, m): the element is the last axis
    np.testing.assert_allclose(per.factor(jnp.array([[0.5, 1.0], [2.0, 4.0]])), [[0.75, 0.95], [0.5, 0.9]], rtol=1e-15)


@pytest.mark.parametrize("build, message", [
    (lambda: ExponentialLaw(1.0, 1.0), "loss: must be < 1"),
    (lambda: ExponentialLaw(0.2, 0.0), "reference_work: must be > 0"),
    (lambda: ExponentialLaw("a", 1.0), "loss: expected numbers"),
    (lambda: TabulatedLaw([0.1, 1.0], [1.0, 0.5]), "work: the table starts at W = 0"),
    (lambda: TabulatedLaw([0.0, 1.0], [0.9, 0.5]), "factor: the table starts at 1"),
    (lambda: TabulatedLaw([0.0, 1.0, 1.0], [1.0, 0.5, 0.4]), "work: must increase strictly"),
    (lambda: TabulatedLaw([0.0, 1.0], [1.0, 0.0]), "factor: must be > 0"),
    (lambda: Damage(stiffness=ExponentialLaw(-0.2, 1.0)), "damage.stiffness.loss: a negative loss would raise the stiffness"),
    (lambda: Damage(contact_stiffness=TabulatedLaw([0.0, 1.0], [1.0, 1.2])), "damage.contact_stiffness.factor: a contact_stiffness may only fall"),
    (lambda: Damage(capacity=0.0), "damage.capacity: expected capacities > 0"),
    (lambda: Damage(stiffness="soft"), "damage.stiffness: expected a degradation law"),
])
def test_bad_laws_are_refused_by_name(build, message):
    with pytest.raises(ValueError, match=message):
        build()


def test_a_law_for_another_row_length_is_refused(reference):
    with pytest.raises(ValueError, match="damage.stiffness: parameters for 3 elements, the row has 5 oscillators"):
        reference.replace(damage=Damage(stiffness=ExponentialLaw([0.1, 0.2, 0.3], 1.0)))
    with pytest.raises(ValueError, match="damage.contact_capacity: 5 values, the row has 4 pairs"):
        reference.replace(damage=Damage(contact_capacity=[1.0] * 5))
    with pytest.raises(ValueError, match="damage: expected a Damage"):
        reference.replace(damage={"stiffness": 0.1})


def test_the_damage_table_of_a_scene_file_round_trips(reference):
    scene = reference.replace(damage=_row_damage(contact_loss_factor=TabulatedLaw([0, 0.1, 1.0], [1.0, 1.5, 2.0])))
    again = pb.parse_scene(scene.to_dict())
    assert again.damage.to_dict() == scene.damage.to_dict()
    assert jax.tree.structure(again.damage) == jax.tree.structure(scene.damage)
    data = reference.to_dict()
    data["damage"] = {"stiffness": {"law": "exponential", "loss": 0.2}}
    with pytest.raises(ValueError, match=r"damage.stiffness: a exponential law takes loss, reference_work; missing \['reference_work'\]"):
        pb.parse_scene(data)
    data["damage"] = {"stiffnes": {"law": "exponential", "loss": 0.2, "reference_work": 1.0}}
    with pytest.raises(ValueError, match="damage: unknown key"):
        pb.parse_scene(data)


def test_sweep_axes_over_the_laws_are_refused_by_name_before_any_solve(reference):
    """A grid over a damage parameter: each value built into a Damage of its own (its checks and
    messages, with the axis index), before anything is traced."""
    scene = reference.replace(damage=_row_damage())
    with pytest.raises(ValueError, match="damage.capacity: the base scene 'reference' has no damage to sweep"):
        pb.sweep(reference, 12.0, **{"damage.capacity": [1.0, 2.0]})
    with pytest.raises(ValueError, match=r"damage.stiffness.los: not a parameter of the base scene's damage; its parameters: damage.stiffness.loss, "):
        pb.sweep(scene, 12.0, **{"damage.stiffness.los": [0.1]})
    with pytest.raises(ValueError, match=r"damage.stiffness.loss\[1\] of the sweep: damage.stiffness.loss: must be < 1"):
        pb.sweep(scene, 12.0, **{"damage.stiffness.loss": [0.1, 1.2]})
    with pytest.raises(ValueError, match=r"damage.stiffness.loss\[0\] of the sweep: damage.stiffness.loss: a negative loss would raise the stiffness"):
        pb.sweep(scene, 12.0, **{"damage.stiffness.loss": [-0.1]})
    with pytest.raises(ValueError, match=r"damage.contact_capacity\[1\] of the sweep: damage.contact_capacity: .*> 0"):
        pb.sweep(scene, 12.0, **{"damage.contact_capacity": [1.0, 0.0]})
    with pytest.raises(ValueError, match=r"damage.capacity: expected a non-empty list of values \(or of lists of 5 values\), got shape \(1, 4\)"):
        pb.sweep(scene, 12.0, **{"damage.capacity": [[1.0, 2.0, 3.0, 4.0]]})
    tabulated = reference.replace(damage=_row_damage(stiffness=TabulatedLaw([0.0, 1.0], [1.0, 0.5])))
    with pytest.raises(ValueError, match="damage.stiffness.factor: a table is not swept value by value"):
        pb.sweep(tabulated, 12.0, **{"damage.stiffness.factor": [0.5]})
    # each lane's scene: the base's damage with the lane's values, every other law as it was
    from powerbalance._analysis._lanes import lanes_of
    grid = lanes_of(scene, {"damage.stiffness.loss": [0.1, 0.4], "damage.contact_capacity": [[0.1, 0.2, 0.3, 0.4]]})
    lane = grid.scene(1)
    np.testing.assert_array_equal(np.asarray(lane.damage.stiffness.loss), 0.4)
    np.testing.assert_array_equal(np.asarray(lane.damage.stiffness.reference_work), 0.5)
    np.testing.assert_array_equal(np.asarray(lane.damage.contact_capacity), [0.1, 0.2, 0.3, 0.4])
    assert lane.damage.loss_factor == scene.damage.loss_factor


@pytest.mark.slow
def test_a_sweep_over_the_laws_equals_simulate(reference):
    """Each lane of a grid over a law's parameter and the capacities equals pb.simulate of the
    scene with that damage (steps included)."""
    from powerbalance._damage._damage import with_parameter

    scene = reference.replace(damage=_row_damage())
    losses, capacities = [0.1, 0.6], [[1.0, 2.0, 3.0, 4.0, 5.0], [2.0] * 5]
    ds = pb.sweep(scene, 20.0, model="moments", progress=False, **{"damage.stiffness.loss": losses, "damage.capacity": capacities})
    assert ds["damage.stiffness.loss"].attrs["units"] == "1" and ds["damage.capacity_values"].dims == ("damage.capacity", "oscillator")
    for i, loss in enumerate(losses):
        for j, capacity in enumerate(capacities):
            damage = with_parameter(with_parameter(scene.damage, "damage.stiffness.loss", loss), "damage.capacity", capacity)
            one = pb.simulate(scene.replace(damage=damage), 20.0, model="moments", solver="tsit5", n_save=2)
            np.testing.assert_allclose(ds.collision_work.values[i, j], np.asarray(one.collision_work[-1]), rtol=1e-12)
            np.testing.assert_allclose(ds.damage_index.values[i, j], np.asarray(one.damage_index[-1]), rtol=1e-12)
            assert int(ds.steps.values[i, j]) == one.steps
    # the softer law does more damage (a check that the axis reached the solve)
    assert np.all(ds.damage_index.values[1, 1] != ds.damage_index.values[0, 1])


def test_velocity_correlation_square_integral_equals_quadrature():
    """∫₀^∞ (e_vᵀ e^{Aτ} C e_v)² dτ by the Kronecker sum (§ 14.3) against quadrature of expm."""
    from scipy.integrate import quad
    from scipy.linalg import expm

    from powerbalance._models._moments import velocity_correlation_square_integral

    for omega, rate, cov in ((3.2, 0.32, [[0.007, 0.001], [0.001, 0.08]]), (1.0, 2.5, [[1.0, -0.3], [-0.3, 0.9]])):
        a, c = np.array([[0.0, 1.0], [-omega**2, -rate]]), np.array(cov)
        r2 = lambda tau: float(np.array([0.0, 1.0]) @ expm(a * tau) @ c @ np.array([0.0, 1.0])) ** 2  # noqa: E731
        expected = quad(r2, 0.0, np.inf, limit=400)[0]
        assert float(velocity_correlation_square_integral(jnp.asarray(a), jnp.asarray(c))) == pytest.approx(expected, rel=1e-7)


def test_direct_amplitudes_are_refused_by_name():
    with pytest.raises(ValueError, match="amplitudes: expected one of 'auto', 'gaussian', 'fixed', got 'rayleigh'"):
        pb.simulate_direct(pb.preset("reference"), 1.0, 2, amplitudes="rayleigh", progress=False)
    with pytest.raises(ValueError, match="amplitudes: the recorded motion is the record's own"):
        pb.simulate_direct(pb.preset("el_centro"), 1.0, amplitudes="gaussian", progress=False)


def test_direct_default_draw_is_gaussian():
    """The default draw of random motion is the Gaussian one (bitwise the explicit
    ``amplitudes="gaussian"``; not the fixed amplitudes'); a record's own motion has no draw and
    says "fixed"."""
    scene = pb.preset("reference")
    default = pb.simulate_direct(scene, 2.0, 3, progress=False)
    gaussian = pb.simulate_direct(scene, 2.0, 3, progress=False, amplitudes="gaussian")
    fixed = pb.simulate_direct(scene, 2.0, 3, progress=False, amplitudes="fixed")
    assert default.amplitudes == "gaussian" and fixed.amplitudes == "fixed"
    np.testing.assert_array_equal(np.asarray(default.internal_work), np.asarray(gaussian.internal_work))
    assert not np.allclose(np.asarray(default.internal_work), np.asarray(fixed.internal_work), rtol=1e-3)
    assert pb.simulate_direct(pb.preset("el_centro"), 1.0, progress=False).amplitudes == "fixed"
    assert pb.simulate_direct(pb.preset("el_centro"), 1.0, progress=False, amplitudes="fixed").amplitudes == "fixed"
    assert pb.simulate_direct(pb.preset("el_centro"), 1.0, 2, progress=False, motion="random").amplitudes == "gaussian"


def test_every_draw_of_random_motion_defaults_to_the_same():
    """The sample functions (and so the OpenSees cross-check) draw what simulate_direct draws
    by default, realisation for realisation; an unknown draw is refused by name there too."""
    from powerbalance._direct._ground_motion import BaseMotion, sample_base_motion

    scene = pb.preset("reference")
    default = sample_base_motion(scene, 0.01, 100, 0, [2], 256)[0]
    gaussian = sample_base_motion(scene, 0.01, 100, 0, [2], 256, amplitudes="gaussian")[0]
    fixed = sample_base_motion(scene, 0.01, 100, 0, [2], 256, amplitudes="fixed")[0]
    np.testing.assert_array_equal(default, gaussian)
    assert not np.allclose(default, fixed)
    with pytest.raises(ValueError, match="amplitudes: expected one of 'auto', 'gaussian', 'fixed', got 'Gaussian'"):
        BaseMotion(scene, 0.01, 100, 256, amplitudes="Gaussian")


@pytest.mark.slow
def test_work_variance_follows_a_gaussian_ensemble(reference):
    """Without contacts (gap 10 m) the variance across realisations of each oscillator's internal
    work grows as the moments model's work_variance says, against 2000 direct realisations with
    Gaussian amplitudes (measured within 2-8 %; the sampling error of a variance here is about
    3 %); the fixed amplitudes' ensemble spreads less (0.65 of it at 120 s, the reason the
    Gaussian one is the reference for failures); and the failure probability is the Gamma
    survival of the capacity at the model's mean and variance."""
    from scipy.stats import gamma

    capacity = np.array([3.0, 2.9, 2.8, 3.1, 2.7])
    free = reference.replace(gap=np.full(4, 10.0), damage=Damage(capacity=capacity, contact_capacity=1.0))
    r = pb.simulate(free, 120.0, model="moments", n_save=121)
    variance = r.work_variance["oscillator"][-1]
    gaussian = np.asarray(pb.simulate_direct(free, 120.0, 2000, progress=False).internal_work)
    fixed = np.asarray(pb.simulate_direct(free, 120.0, 2000, progress=False, amplitudes="fixed").internal_work)
    np.testing.assert_allclose(variance, gaussian.var(0), rtol=0.12)
    assert np.all(fixed.var(0) < 0.8 * gaussian.var(0))
    mean = np.asarray(r.internal_work[-1])
    np.testing.assert_allclose(r.failure_probability["oscillator"][-1], gamma.sf(capacity, mean**2 / variance, scale=variance / mean), rtol=1e-10)
    np.testing.assert_allclose(r.failure_probability["oscillator"][-1], np.mean(gaussian >= capacity, 0), atol=0.05)
    np.testing.assert_array_equal(r.failure_probability["contact"], 0.0)  # no contact, no collision work


def test_paths_with_constant_properties_refuse_a_degrading_scene(reference):
    scene = reference.replace(damage=_row_damage())
    with pytest.raises(ValueError, match="pounding: the pounding statistics are of the contact-free, undamaged row"):
        pb.sweep(scene, 12.0, gap=[0.1, 0.2], pounding=0.1)
    with pytest.raises(ValueError, match="damage: the stationary solve"):
        pb.steady_state(scene)
    with pytest.raises(ValueError, match="damage: the pounding statistics"):
        pb.pounding_probability(scene, 12.0)
    with pytest.raises(ValueError, match="integrator: a scene with damage runs on the split loop only"):
        pb.simulate_direct(scene, 1.0, 2, integrator="newmark", progress=False)


# -- the models ----------------------------------------------------------------------------------
def test_without_damage_the_state_is_today_s(reference):
    """No damage, no new state component or Jacobian entry: the programs of a constant scene are
    the ones they were (the accumulators decouple, the pattern is the original)."""
    model = pb.PowerBalance(reference)
    assert model.initial_state().released_work is None
    assert len(jax.tree.leaves(model.initial_state())) == 5
    from powerbalance._models._paper import row_pattern
    works = 5 + 4  # the first column after the energies and the phases
    assert not row_pattern(5)[:, works:].any()  # no rate depends on a work accumulator
    assert row_pattern(5, True)[:, works:works + 4 + 5].any()


def test_one_oscillator_softening_under_stationary_input_follows_its_own_ode():
    """The closed-form case: one oscillator, no pairs, white noise (input P = mG/4), stiffness and
    loss factor following the internal work W: dE/dt = P − η(W)ω(W)E + E k̇/(2k), Ẇ = ηωE, the
    released power −E k̇/(2k); integrated by SciPy's DOP853 at rtol 1e-12 (docs/model.md § 14)."""
    m, k0, eta0, psd = 1.0, 10.0, 0.1, 0.05
    damage = Damage(stiffness=ExponentialLaw(0.4, 0.3), loss_factor=ExponentialLaw(-0.6, 0.5))
    scene = pb.Scene(m, k0, eta0, [], [], [], psd, [0.0, 10.0], 100.0, n=1, damage=damage)
    result = pb.simulate(scene, 30.0, rtol=1e-10, atol=1e-13)
    power = m * psd / 4

    def rhs(t, y):
        e, w, _ = y
        f_k, slope = 1 - 0.4 * (1 - math.exp(-w / 0.3)), -0.4 / 0.3 * math.exp(-w / 0.3)
        eta = eta0 * (1 + 0.6 * (1 - math.exp(-w / 0.5)))
        internal = eta * math.sqrt(k0 * f_k / m) * e
        released = -0.5 * e * slope / f_k * internal
        return [power - internal - released, internal, released]

    exact = solve_ivp(rhs, (0.0, 30.0), [0.0, 0.0, 0.0], method="DOP853", rtol=1e-12, atol=1e-15).y[:, -1]
    got = [float(result.energy[-1, 0]), float(result.internal_work[-1, 0]), float(result.released_work[-1, 0])]
    np.testing.assert_allclose(got, exact, rtol=1e-7)
    assert exact[2] > 0.01 * exact[1]  # the released work is not negligible: the case tests it
    assert abs(float(result.balance_error[-1])) <= 1e-12 * float(result.input_work[-1, 0])


# -- the direct simulator ----------------------------------------------------------------------------
def test_direct_books_close_with_degradation_and_zero_loss_laws_change_nothing(reference):
    plain = pb.simulate_direct(reference, 20.0, 8, progress=False)
    zero = Damage(stiffness=ExponentialLaw(0.0, 1.0), loss_factor=ExponentialLaw(0.0, 1.0),
                  contact_stiffness=ExponentialLaw(0.0, 1.0), contact_loss_factor=ExponentialLaw(0.0, 1.0))
    same = pb.simulate_direct(reference.replace(damage=zero), 20.0, 8, progress=False)
    np.testing.assert_allclose(same.collision_work, plain.collision_work, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(same.internal_work, plain.internal_work, rtol=1e-9)
    np.testing.assert_array_equal(same.released_work, 0.0)
    degrading = pb.simulate_direct(reference.replace(damage=_row_damage(stiffness=ExponentialLaw(0.3, 0.2))), 20.0, 8,
                                   progress=False)
    assert float(jnp.max(jnp.abs(degrading.relative_books_defect))) <= 1e-12
    assert np.all(np.asarray(degrading.released_work) > 0)
    k = np.asarray(degrading.stiffness_history)
    assert np.all(np.diff(k, axis=1) <= 0)  # a stiffness only falls
    expected = np.asarray(reference.stiffness) * (1 - 0.3 * (1 - np.exp(-np.asarray(degrading.internal_work) / 0.2)))
    np.testing.assert_allclose(k[:, -1], expected, rtol=1e-3)  # set from the work one step before t1


# -- the models, the row (each its own compiled program: slow) ---------------------------------------
@pytest.mark.slow
@pytest.mark.parametrize("model", ["paper", "moments", pb.MomentModel(input="spectral")], ids=["paper", "moments", "spectral"])
def test_books_close_with_degradation_on(reference, model):
    scene = reference.replace(damage=_row_damage())
    result = pb.simulate(scene, 60.0, model=model)
    total = float(jnp.sum(result.input_work[-1]))
    assert float(jnp.max(jnp.abs(result.balance_error))) <= 1e-12 * total
    assert np.all(np.asarray(result.released_work[-1]) > 0)
    assert np.all(np.isfinite(np.asarray(result.damage_index)))


@pytest.mark.slow
@pytest.mark.parametrize("model", ["paper", "moments"])
def test_zero_loss_laws_equal_the_constant_scene(reference, model):
    zero = _row_damage(stiffness=ExponentialLaw(0.0, 0.5), loss_factor=ExponentialLaw(0.0, 0.5),
                       contact_stiffness=ExponentialLaw(0.0, 0.05), contact_loss_factor=ExponentialLaw(0.0, 0.5))
    plain = pb.simulate(reference, 60.0, model=model)
    same = pb.simulate(reference.replace(damage=zero), 60.0, model=model)
    np.testing.assert_allclose(same.collision_work[-1], plain.collision_work[-1], rtol=1e-6)
    np.testing.assert_allclose(same.internal_work[-1], plain.internal_work[-1], rtol=1e-6)


@pytest.mark.slow
@pytest.mark.parametrize("model", ["paper", "moments"])
def test_derivatives_through_the_laws_equal_central_differences(reference, model):
    scene = reference.replace(damage=_row_damage())
    wrt = ("gap", "contact_stiffness", "damage.stiffness.loss", "damage.contact_stiffness.reference_work")
    sens = pb.sensitivity(scene, 12.0, of="total_collision_work", wrt=wrt, model=model, solver="tsit5")

    def total(**laws):
        s = scene.replace(damage=_row_damage(**laws))
        return float(jnp.sum(pb.simulate(s, 12.0, model=model, solver="tsit5", rtol=1e-10, atol=1e-13).collision_work[-1]))

    h = 1e-4
    fd_loss = (total(stiffness=ExponentialLaw(0.3 + h, 0.5)) - total(stiffness=ExponentialLaw(0.3 - h, 0.5))) / (2 * h)
    ref = 0.05
    fd_ref = (total(contact_stiffness=ExponentialLaw(0.5, ref * (1 + h))) - total(contact_stiffness=ExponentialLaw(0.5, ref * (1 - h)))) / (2 * h * ref)
    np.testing.assert_allclose(float(np.ravel(sens.jacobian["damage.stiffness.loss"])[0]), fd_loss, rtol=1e-5)
    np.testing.assert_allclose(float(np.ravel(sens.jacobian["damage.contact_stiffness.reference_work"])[0]), fd_ref, rtol=1e-5)
    gaps = np.asarray(scene.gap)
    up, down = gaps.copy(), gaps.copy()
    up[1] *= 1 + h
    down[1] *= 1 - h
    fd_gap = (float(jnp.sum(pb.simulate(scene.replace(gap=up), 12.0, model=model, solver="tsit5", rtol=1e-10, atol=1e-13).collision_work[-1]))
              - float(jnp.sum(pb.simulate(scene.replace(gap=down), 12.0, model=model, solver="tsit5", rtol=1e-10, atol=1e-13).collision_work[-1]))) / (2 * h * gaps[1])
    np.testing.assert_allclose(float(sens.jacobian["gap"][1]), fd_gap, rtol=1e-5)
    index = pb.sensitivity(scene, 12.0, of="damage_index", wrt=("damage.capacity", "damage.stiffness.loss"), model=model,
                           solver="tsit5")
    np.testing.assert_allclose(index.jacobian["damage.capacity"].ravel(), -np.asarray(index.value) / 2.0, rtol=1e-12)

    def damage_index(loss):
        s = scene.replace(damage=_row_damage(stiffness=ExponentialLaw(loss, 0.5)))
        return np.asarray(pb.simulate(s, 12.0, model=model, solver="tsit5", rtol=1e-10, atol=1e-13).damage_index[-1])

    fd_index = (damage_index(0.3 + h) - damage_index(0.3 - h)) / (2 * h)
    np.testing.assert_allclose(np.ravel(index.jacobian["damage.stiffness.loss"]), fd_index, rtol=1e-5, atol=1e-9)


@pytest.mark.slow
def test_the_paper_model_s_pattern_holds_the_degrading_jacobian(reference):
    scene = reference.replace(damage=_row_damage())
    model = pb.PowerBalance(scene)
    result = pb.simulate(scene, 20.0)
    y = jax.tree.map(lambda a: a[-1], result.state)
    flat, unravel = jax.flatten_util.ravel_pytree(y)
    jac = jax.jacfwd(lambda x: jax.flatten_util.ravel_pytree(model.vector_field(0.0, unravel(x)))[0])(flat)
    declared = model.jacobian_sparsity()
    assert declared.shape == jac.shape
    assert not np.any((np.abs(np.asarray(jac)) > 0) & ~declared)


@pytest.mark.slow
def test_the_moments_model_s_damage_indices_against_the_direct_ensemble(reference):
    """The mean damage index per oscillator within 15 % of 1000 direct realisations (measured
    0.4–6.4 %, docs/model.md § 14), and the released work within 15 %."""
    scene = reference.replace(damage=_row_damage())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        model = pb.simulate(scene, 60.0, model="moments")
    direct = pb.simulate_direct(scene, 60.0, 1000, progress=False)
    np.testing.assert_allclose(model.damage_index[-1], np.mean(direct.damage_index, 0), rtol=0.15)
    np.testing.assert_allclose(model.released_work[-1], np.mean(direct.released_work, 0), rtol=0.15)


@pytest.mark.slow
def test_run_prints_damage_and_draws_it(tmp_path, capsys):
    from powerbalance._cli import main

    out = tmp_path / "damage.png"
    assert main(["run", "--preset", "rc_frames", "--t1", "10", "--model", "moments", "--plot-damage", str(out)]) == 0
    text = capsys.readouterr().out
    assert "damage index" in text and "released work" in text and "failed at" in text
    assert out.stat().st_size > 10_000
    assert main(["run", "--preset", "reference", "--plot-damage", str(out)]) == 1  # no [damage] table
    assert "--plot-damage: the scene 'reference' has no [damage] table" in capsys.readouterr().err


@pytest.mark.slow
def test_validate_compares_damage(reference):
    scene = reference.replace(damage=_row_damage())
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", pb.ValidityWarning)
        v = pb.validate(scene, realizations=200, t1=30.0, model="moments", progress=False)
    d = v.work["damage_index"]
    assert np.all(np.abs(d.ratio - 1) < 0.2)
    assert np.all(np.asarray(v.work["released_work"].model) > 0)


@pytest.mark.slow
def test_a_sweep_of_a_degrading_scene_equals_simulate(reference):
    """Each lane of a sweep over the gaps of a degrading scene equals pb.simulate of that scene
    (the damage's laws carried by the lanes), with its damage indices and released work."""
    scene = reference.replace(damage=_row_damage())
    gaps = [0.05, 0.1, 0.2]
    ds = pb.sweep(scene, 20.0, model="moments", gap=gaps, progress=False)
    assert float(np.max(np.abs(ds.balance_error.values))) <= 1e-12 * float(np.max(ds.input_work.values.sum(-1)))
    for i, g in enumerate(gaps):
        one = pb.simulate(scene.replace(gap=g), 20.0, model="moments", solver="tsit5", n_save=2)
        np.testing.assert_allclose(ds.collision_work.values[i], np.asarray(one.collision_work[-1]), rtol=1e-10)
        np.testing.assert_allclose(ds.damage_index.values[i], np.asarray(one.damage_index[-1]), rtol=1e-10)
        np.testing.assert_allclose(ds.released_work.values[i], np.asarray(one.released_work[-1]), rtol=1e-9)
        assert int(ds.steps.values[i]) == one.steps
    mixed = pb.sweep([scene, reference], 20.0, model="moments", progress=False)  # grouped by damage structure
    np.testing.assert_array_equal(mixed.damage_index.values[1], 0.0)
    np.testing.assert_allclose(mixed.damage_index.values[0], ds.damage_index.values[1], rtol=1e-10)
