"""The soft-barrier density of ``closure="soft"`` (``powerbalance/_models/_soft_barrier.py``)
against numerical integration of its definition, and its two limits: the rigid barrier (the
Gaussian cut at the gap, ``truncated_density``) and the vanishing barrier (the Gaussian). All
slow: the closure is an option, and its table and compiles cost 8–10 s before the first check."""

from __future__ import annotations

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import scipy.integrate
import scipy.stats

from powerbalance._models import _soft_barrier as sb
from powerbalance._models._moments import truncated_density

pytestmark = pytest.mark.slow

gap_density = jax.jit(jax.vmap(sb.gap_density))

# (a, κ) of the shapes checked by quadrature: open and closed sides, soft to stiff barriers
SHAPES = [(1.0, 1.0), (0.5, 10.0), (2.0, 100.0), (-1.0, 0.5), (0.0, 0.2), (3.0, 1e4), (-3.0, 3.0), (0.2, 20.0)]
RIGID = [1.2, 1.5, 2.0, 3.0, 5.0]  # distance ratios checked against the cut Gaussian
SOFT = [0.5, 1.0, 2.0]  # and against the Gaussian


def _by_quadrature(a: float, kappa: float, s: float = 0.7) -> tuple[float, float, float]:
    """(mean distance below the gap, variance, density at the gap) of p(x) ∝ N(x; m, s²)
    exp(−κ(x − Δ)₊²/2s²) at Δ = 0, m = −as, by SciPy's quad of the definition."""
    m = -a * s

    def weight(x):
        return math.exp(-0.5 * ((x - m) / s) ** 2 - (0.5 * kappa * x * x / (s * s) if x > 0 else 0.0))

    lo, hi = min(m - 14 * s, -1e-3 * s), max(m + 14 * s, 14 * s / math.sqrt(1 + kappa))

    def integral(f):
        return sum(scipy.integrate.quad(f, p, q, limit=400, epsabs=0, epsrel=1e-12)[0] for p, q in ((lo, 0.0), (0.0, hi)))

    z = integral(weight)
    mean = integral(lambda x: x * weight(x)) / z
    var = integral(lambda x: (x - mean) ** 2 * weight(x)) / z
    return -mean, var, weight(0.0) / z


def test_the_density_at_the_gap_by_quadrature_and_in_its_limits():
    """For shapes (a, κ) built forwards and integrated by quadrature, the density at the gap found
    from their mean and variance alone is theirs (to 1e-8); with κ = 1e8 it is the Gaussian cut at
    the gap (``truncated_density``, to 1e-3: a penetration scale of 1e-4 σ), with κ = 1e-4 the
    uncut Gaussian's (to 1e-3). One batch, one compiled program."""
    exact = [_by_quadrature(a, kappa) for a, kappa in SHAPES]
    level = [e[0] for e in exact] + RIGID + SOFT
    variance = [e[1] for e in exact] + [1.0] * (len(RIGID) + len(SOFT))
    kappa = [k for _, k in SHAPES] + [1e8] * len(RIGID) + [1e-4] * len(SOFT)
    got = np.asarray(gap_density(jnp.asarray(level), jnp.asarray(variance), jnp.asarray(kappa)))
    n, r = len(SHAPES), len(RIGID)
    np.testing.assert_allclose(got[:n], [e[2] for e in exact], rtol=1e-8)
    np.testing.assert_allclose(got[n:n + r], np.asarray(truncated_density(jnp.asarray(RIGID), jnp.ones(r))), rtol=1e-3)
    np.testing.assert_allclose(got[n + r:], scipy.stats.norm.pdf(SOFT), rtol=1e-3)


def test_the_shape_solves_everywhere():
    """h(a, κ) = ρ is solved to 1e-10 on random (ρ, κ) over the whole range and in its hardest
    corner (stiff barriers, the gap about a standard deviation from the mean; measured worst
    9e-12 and 1.7e-11 on 50 000 each), nothing not finite."""
    rng = np.random.default_rng(0)
    ratio = np.concatenate([rng.uniform(-8.0, 40.0, 4000), rng.uniform(0.85, 1.1, 2000)])
    kappa = np.exp(np.concatenate([rng.uniform(np.log(1e-4), np.log(1e8), 4000), rng.uniform(np.log(1e3), np.log(1e8), 2000)]))
    a = jax.jit(jax.vmap(sb.solve_shape))(jnp.asarray(ratio), jnp.asarray(kappa))
    error = np.abs(np.asarray(jax.jit(jax.vmap(sb._ratio))(a, jnp.asarray(kappa))) - ratio)
    assert np.all(np.isfinite(error))
    assert error.max() < 1e-10


def test_the_tail_moments_against_high_precision():
    """truncated_tail's E[d] and E[d²] against 60-digit values (mpmath) for b from −30 to 60,
    across the switch to the series at 15 (measured worst 8e-10 and 9.2e-8, at the switch)."""
    import mpmath
    mpmath.mp.dps = 60
    b = np.concatenate([np.linspace(-30.0, 60.0, 181), [14.999, 15.001]])
    _, m1, m2 = jax.jit(sb.truncated_tail)(jnp.asarray(b))
    for x, e1, e2 in zip(b, np.asarray(m1), np.asarray(m2)):
        lam = mpmath.npdf(mpmath.mpf(x)) / mpmath.ncdf(-mpmath.mpf(x))
        assert e1 == pytest.approx(float(lam - x), rel=1e-9)
        assert e2 == pytest.approx(float(1 - x * lam + x * x), rel=2e-7)


def test_the_density_is_differentiable():
    """Its derivatives in the level, the variance and κ (the implicit function's, through the last
    Newton step) equal central differences to 1e-6."""
    f = jax.jit(lambda x: sb.gap_density(x[0], x[1], x[2]))
    gradient = jax.jit(jax.grad(f))
    for point in ([1.5, 1.0, 100.0], [0.3, 2.0, 2.0], [0.0, 0.5, 0.5], [-1.0, 1.0, 5.0]):
        x = jnp.asarray(point)
        grad = np.asarray(gradient(x))
        for i in range(3):
            h = 1e-6 * max(abs(point[i]), 1.0)
            fd = (float(f(x.at[i].add(h))) - float(f(x.at[i].add(-h)))) / (2 * h)
            assert grad[i] == pytest.approx(fd, rel=1e-6, abs=1e-9)
