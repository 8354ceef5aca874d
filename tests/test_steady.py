"""The stationary solve of the second-moment model (``pb.steady_state``, docs/model.md § 11.8):
its powers against the late rates of a long integration, its books, the contact-free limit, the
linearised lag against a 60 s integration, derivatives against central differences, the
Jacobian's pattern, and its refusals."""

from __future__ import annotations

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import powerbalance as pb
from powerbalance._analysis._steady import _sparsity
from powerbalance._models import _moments_steady as ms


@functools.lru_cache(maxsize=None)
def _steady(name: str = "reference") -> pb.SteadyState:
    return pb.steady_state(pb.preset(name))


@functools.lru_cache(maxsize=None)
def _integrated(t1: float) -> pb.Result:
    return pb.simulate(pb.preset("reference"), t1, model="moments")


@pytest.mark.slow  # a 120 s integration of its own (its step budget is a program of its own)
def test_powers_are_the_late_rates_of_a_long_integration():
    s = _steady()
    r = _integrated(120.0)
    ts = np.asarray(r.ts)
    k = int(np.searchsorted(ts, 100.0))
    span = ts[-1] - ts[k]
    rate_c = (np.asarray(r.collision_work[-1]) - np.asarray(r.collision_work[k])) / span
    rate_i = (np.asarray(r.internal_work[-1]) - np.asarray(r.internal_work[k])) / span
    np.testing.assert_allclose(np.asarray(s.collision_power), rate_c, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s.internal_power), rate_i, rtol=1e-6)
    np.testing.assert_allclose(np.asarray(s.energy), np.asarray(r.energy[-1]), rtol=1e-6)
    assert int(s.iterations) < 30


def test_books_close_and_the_lagged_works_keep_them():
    s = _steady()
    put_in = float(jnp.sum(s.input_power))
    assert abs(float(s.balance_error)) <= 1e-13 * put_in
    for t in (30.0, 60.0, 600.0):
        w = s.work(t)
        books = float(jnp.sum(w["input"]) - jnp.sum(w["stored"]) - jnp.sum(w["internal"]) - jnp.sum(w["collision"]))
        assert abs(books) <= 1e-12 * float(jnp.sum(w["input"]))


@pytest.mark.slow  # a 60 s integration of its own
def test_lag_gives_the_work_at_60_s_within_3_percent():
    # measured: 0.8-2.7 % per pair on the reference (the transient from rest is not linear: no
    # impacts until the variance builds), docs/model.md § 11.8
    s = _steady()
    r = _integrated(60.0)
    rel = np.asarray(s.work(60.0)["collision"]) / np.asarray(r.collision_work[-1]) - 1
    assert np.max(np.abs(rel)) < 0.03
    assert np.all(np.asarray(s.collision_lag) > 0)


def test_a_time_within_the_lag_is_warned_of():
    # the reference's lags are 4.2-5.4 s: at 1 s the lagged collision works are negative
    s = _steady()
    with pytest.warns(pb.ValidityWarning, match=r"t = 1 s is shorter than pair 2-3's linearised lag \(5.35 s\)"):
        w = s.work(1.0)
    assert np.all(np.asarray(w["collision"]) < 0)
    import warnings

    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s.work(60.0)


def test_without_contacts_the_stationary_covariance():
    scene = pb.preset("reference").replace(gap=np.full(4, 50.0))
    s = pb.steady_state(scene)
    c = pb.MomentModel().bind(scene).stationary
    np.testing.assert_allclose(np.asarray(s.second_moment), np.asarray(c), rtol=0, atol=1e-12 * float(jnp.max(jnp.abs(c))))
    assert np.all(np.asarray(s.collision_power) == 0.0)
    np.testing.assert_allclose(np.asarray(s.internal_power), np.asarray(s.input_power), rtol=1e-12)
    assert np.all(np.asarray(s.mean) == 0.0)


@pytest.mark.slow  # its own compile of the tangent program (about a minute)
def test_derivative_matches_central_differences():
    base = pb.preset("reference")

    def total(gap):
        return jnp.sum(pb.steady_state(eqx.tree_at(lambda s: s.gap, base, gap)).collision_power)

    g0 = base.gap
    direction = jnp.asarray([1.0, -0.5, 0.3, 0.8])
    _, tangent = jax.jvp(total, (g0,), (direction,))
    h = 1e-5
    fd = (float(total(g0 + h * direction)) - float(total(g0 - h * direction))) / (2 * h)
    assert float(tangent) == pytest.approx(fd, rel=1e-6)


@pytest.mark.slow  # a dense Jacobian of its own row (about 45 s of compiling)
def test_pattern_holds_the_jacobian():
    scene = pb.Scene(mass=[1.0, 1.4, 0.8, 1.1, 0.9, 1.2], stiffness=[10.0, 14.0, 8.0, 12.0, 9.0, 11.0],
                     loss_factor=0.1, gap=0.01, contact_stiffness=300.0, contact_loss_factor=0.8, psd=0.1,
                     band=[0.0, 5.0], wave_speed=2.0, name="row")
    balance = pb.MomentModel(bandwidth=2).bind(scene)
    layout = ms.steady_layout(6, 2)
    x = ms.initial_guess(layout, balance)
    rng = np.random.default_rng(0)
    x = x * (1 + 0.02 * rng.standard_normal(x.shape)) + 0.1 * ms.scale_of(layout, balance) * (np.arange(x.size) >= layout.blocks)
    jac = np.asarray(jax.jacfwd(lambda y: ms.residual(layout, balance, y))(x))
    pattern = layout.pattern().toarray()
    assert not np.any((jac != 0) & ~pattern)
    assert np.count_nonzero(jac) > 500  # the impacts are on: not only the Lyapunov part (about 260)
    # the colouring's size stays put as the row grows: the cost of a Jacobian is linear in n
    assert _sparsity(40, 2).n_colours == _sparsity(20, 2).n_colours < ms.steady_layout(20, 2).size / 2


def test_a_solve_that_does_not_settle_says_so():
    with pytest.raises(pb.SolveError, match=r"iteration limit .* \(after 2 iterations"):
        pb.steady_state(pb.preset("reference"), max_iterations=2)


@pytest.mark.parametrize("call, match", [
    (lambda: pb.steady_state("reference"), "scene: expected a Scene, got the string 'reference'"),
    (lambda: pb.steady_state(pb.preset("reference"), model="paper"), "model: the stationary solve is the second-moment"),
    (lambda: pb.steady_state(eqx.tree_at(lambda s: s.envelope, pb.preset("kanai_tajimi"), pb.RiseHoldDecay(1.0, 2.0, 3.0))),
     "envelope: RiseHoldDecay is not stationary"),
    (lambda: pb.steady_state(pb.preset("el_centro")), "scene: a recorded motion is not stationary"),
    (lambda: pb.steady_state(pb.preset("reference"), tol=-1.0), "tol: expected a positive number, got -1.0"),
    (lambda: pb.steady_state(pb.preset("reference"), max_iterations=0), "max_iterations: expected a positive integer, got 0"),
    (lambda: pb.steady_state(pb.preset("reference"), model=pb.MomentModel(input="spectral")),
     "input: the stationary solve takes the equivalent input"),
])
def test_bad_input_is_refused_before_any_solve(call, match):
    with pytest.raises((ValueError, TypeError), match=match):
        call()


def test_cli_prints_the_powers_and_the_works(capsys):
    from powerbalance._cli import main

    assert main(["steady", "--t1", "60", "--json"]) == 0
    out = __import__("json").loads(capsys.readouterr().out)
    s = _steady()
    assert out["collision_power"] == pytest.approx(np.asarray(s.collision_power).tolist(), rel=1e-12)
    assert out["collision_work"] == pytest.approx(np.asarray(s.work(60.0)["collision"]).tolist(), rel=1e-12)
    assert main(["steady", "--t1", "-1"]) == 1
    assert "--t1: expected a positive number of seconds, got -1.0" in capsys.readouterr().err
