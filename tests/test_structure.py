"""The row's Jacobian structure (solvers/_structure.py, solvers/_banded.py): the sparsity pattern
the model declares, the compressed Jacobian, the banded LU and the exact solve of the
accumulators' rows."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jax.flatten_util import ravel_pytree

import powerbalance as pb
from solvers import Sparsity
from solvers import _banded
from solvers._structure import Factorisation, linearise


def _flat_field(model, y):
    flat, unravel = ravel_pytree(y)
    return (lambda x: ravel_pytree(model.vector_field(0.0, unravel(x)))[0]), flat


def _busy_state(n, seed=0):
    """A state with every collision on (energies above the thresholds, phases away from 0 and π)."""
    scene = pb.Scene(
        mass=np.ones(n), stiffness=np.linspace(8, 14, n), loss_factor=np.full(n, 0.1), gap=np.full(n - 1, 0.05),
        contact_stiffness=np.full(n - 1, 100.0), contact_loss_factor=np.ones(n - 1), psd=0.1, band=[0.0, 5.0],
        wave_speed=1.0, name="busy",
    )
    model = pb.PowerBalance(scene)
    rng = np.random.default_rng(seed)
    s0 = float(np.max(np.asarray(model.threshold))) if n > 1 else 1.0
    y = model.initial_state(rng.uniform(5, 20, n) * s0, rng.uniform(0.5, 2.5, n - 1))
    return model, y


# n = 1, 2, 5 with the slow tests: a dense Jacobian program each (7-14 s), n = 3 and 12 cover the pattern
@pytest.mark.parametrize("n", [pytest.param(1, marks=pytest.mark.slow), pytest.param(2, marks=pytest.mark.slow), 3,
                               pytest.param(5, marks=pytest.mark.slow), 12])
def test_declared_pattern_is_the_jacobians(n):
    """PowerBalance.jacobian_sparsity() holds every non-zero of the Jacobian at a busy state and
    nothing more than the stated reach (measured: 0 missing, 0 extra for these n)."""
    model, y = _busy_state(n)
    fn, flat = _flat_field(model, y)
    numeric = np.abs(np.asarray(jax.jit(jax.jacfwd(fn))(flat))) > 0  # compiled: op by op took 10 s at n = 12
    declared = model.jacobian_sparsity()
    assert not np.any(numeric & ~declared), "a dependence the pattern does not declare"
    assert np.sum(declared & ~numeric) == 0


def test_compressed_jacobian_reproduces_the_dense_one():
    model, y = _busy_state(12)
    fn, flat = _flat_field(model, y)
    sp = Sparsity(model.jacobian_sparsity())
    assert sp.n_colours == 11 and sp.n_colours < sp.coupled.size  # band ±5 in the interleaved order
    # compiled, not op by op: 13 s eagerly at n = 12
    lin = jax.jit(lambda x: linearise(fn, x, sp))(flat)
    dense = np.asarray(jax.jit(jax.jacfwd(fn))(flat))
    np.testing.assert_allclose(np.asarray(lin.coupled_block()), dense[np.ix_(sp.coupled, sp.coupled)], rtol=1e-12, atol=1e-12 * np.abs(dense).max())
    np.testing.assert_allclose(np.asarray(lin.passive_block()), dense[np.ix_(sp.passive, sp.coupled)], rtol=1e-12, atol=1e-12 * np.abs(dense).max())


@pytest.mark.parametrize("n", [5, pytest.param(60, marks=pytest.mark.slow)])  # n = 60: 15 s
def test_factorised_solve_matches_a_dense_solve(n):
    """(σI − J)x = r, dense inverse (n = 5) or banded LU (n = 60), with the accumulators' rows
    solved exactly: agrees with numpy's dense solve, and the residual is round-off."""
    model, y = _busy_state(n)
    fn, flat = _flat_field(model, y)
    sp = Sparsity(model.jacobian_sparsity())
    assert sp.use_band == (n == 60)
    sigma = jnp.asarray(7.0)
    rhs = jnp.asarray(np.random.default_rng(1).normal(size=flat.size))
    # compiled: op by op the linearisation, factorisation and dense Jacobian took 20 s at n = 5
    x = np.asarray(jax.jit(lambda f, s, b: Factorisation(linearise(fn, f, sp), s).solve(b))(flat, sigma, rhs))
    a = 7.0 * np.eye(flat.size) - np.asarray(jax.jit(jax.jacfwd(fn))(flat))
    np.testing.assert_allclose(x, np.linalg.solve(a, np.asarray(rhs)), rtol=1e-10, atol=1e-12)
    assert np.max(np.abs(a @ x - np.asarray(rhs))) < 1e-10 * np.max(np.abs(a)) * np.max(np.abs(x))


def test_banded_lu_pivots():
    """A band matrix that needs row exchanges (zero diagonal): LU with partial pivoting solves it."""
    rng = np.random.default_rng(2)
    m, lo, up = 40, 3, 2
    band = rng.normal(size=(m, lo + up + 1))
    band[:, lo] = 0.0  # zero diagonal
    dense = np.asarray(_banded.to_dense(jnp.asarray(band), lo, up))
    b = rng.normal(size=m)
    x = np.asarray(_banded.lu_solve(_banded.lu_factor(jnp.asarray(band), lo, up), jnp.asarray(b), lo, up))
    np.testing.assert_allclose(dense @ x, b, atol=1e-10)
