"""The Rosenbrock methods (solvers/rosenbrock.py): convergence order, dense output, a stiff
classic, and the linear invariants that keep the books closed."""

import diffrax
import jax
import jax.numpy as jnp
import numpy as np
import pytest

from solvers import Rodas4, Rodas5P


def duffing(t, y, args):
    """A non-autonomous nonlinear oscillator (the time dependence tests the c and d columns)."""
    return jnp.stack([y[1], -y[0] - 0.3 * y[0] ** 3 - 0.1 * y[1] + jnp.cos(1.3 * t)])


Y0 = jnp.array([1.0, 0.0])
T1 = 2.0


def fixed_step(solver, dt, saveat=None):
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(duffing), solver, 0.0, T1, dt, Y0, stepsize_controller=diffrax.ConstantStepSize(),
        saveat=saveat or diffrax.SaveAt(t1=True), max_steps=10_000,
    )
    return sol


@pytest.fixture(scope="module")
def exact():
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(duffing), diffrax.Dopri8(), 0.0, T1, 1e-3, Y0,
        stepsize_controller=diffrax.PIDController(rtol=1e-14, atol=1e-14), saveat=diffrax.SaveAt(dense=True),
        max_steps=100_000,
    )
    return sol


# Rodas5P's: 9.3 s (the default run measured 5:49–6:09 on a clean clone, over its 5 minutes); Rodas4's order stays there
@pytest.mark.parametrize("solver, order, low", [pytest.param(Rodas5P(), 5, 4.7, marks=pytest.mark.slow), (Rodas4(), 4, 3.8)])
def test_convergence_order(solver, order, low, exact):
    """Halving the fixed step divides the error at t1 by about 2^order (measured 5.0 for
    Rodas5P, 4.4 for Rodas4 here)."""
    assert solver.order(None) == order
    errors = [float(jnp.max(jnp.abs(fixed_step(solver, dt).ys[-1] - exact.evaluate(T1)))) for dt in (0.1, 0.05, 0.025)]
    rates = np.log2(np.asarray(errors[:-1]) / np.asarray(errors[1:]))
    assert np.all(rates > low), (errors, rates)


def test_dense_output_between_steps(exact):
    """The interpolant between fixed steps of 0.05 s holds to 1e-8 (measured 4.9e-11 at the
    worst of 41 points)."""
    ts = jnp.linspace(0.0, T1, 41) + 0.0123
    ts = ts.at[-1].set(T1)
    sol = fixed_step(Rodas5P(), 0.05, diffrax.SaveAt(ts=ts))
    err = jnp.max(jnp.abs(sol.ys - jax.vmap(exact.evaluate)(ts)))
    assert float(err) < 1e-8


def robertson(t, y, args):
    k1, k2, k3 = 0.04, 3e7, 1e4
    return jnp.stack([
        -k1 * y[0] + k3 * y[1] * y[2],
        k1 * y[0] - k3 * y[1] * y[2] - k2 * y[1] ** 2,
        k2 * y[1] ** 2,
    ])


def test_robertson_stiff_and_conserving():
    """Robertson's kinetics (eigenvalues to −10⁴ and beyond, over 40 s): the adaptive Rodas5P
    finishes in a few hundred steps, where an explicit method would need millions, and keeps
    the linear invariant y1 + y2 + y3 = 1 to round-off (each stage is a linear combination of
    right-hand sides whose components sum to 0)."""
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(robertson), Rodas5P(), 0.0, 40.0, 1e-6, jnp.array([1.0, 0.0, 0.0]),
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-12), saveat=diffrax.SaveAt(t1=True),
        max_steps=5_000,
    )
    assert sol.result == diffrax.RESULTS.successful
    assert int(sol.stats["num_accepted_steps"]) < 1_000
    y = sol.ys[-1]
    assert abs(float(jnp.sum(y)) - 1.0) < 1e-14
    # the textbook value at t = 40: y1 = 0.7158271
    assert abs(float(y[0]) - 0.7158271) < 1e-6
