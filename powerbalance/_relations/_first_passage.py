"""First passage of a Gaussian displacement over a barrier by the integral equation of the
first-passage density (Madsen & Krenk 1984; ``docs/model.md`` § 13.2): the rate of up-crossings
at t is the density of the first one at t plus that of every later one after a first at s < t,

    ν⁺(t) = f(t) + ∫₀ᵗ f(s) ν⁺(t | s) ds,

exact with ν⁺(t | s) the rate at t given the *first* up-crossing at s, and closed by taking it as
the rate given *an* up-crossing at s, ν⁺(t | s) = ν₂(s, t)/ν⁺(s), where ν₂ is Rice's joint rate
of up-crossings at s and at t,

    ν₂(s, t) = p_{x(s), x(t)}(b, b) · E[ẋ(s)⁺ ẋ(t)⁺ | x(s) = x(t) = b],

a four-variate Gaussian expectation of the motion's two-time covariances. The memory this
carries (a crossing just made makes the next one unlikely for part of a cycle and likely a
period later; a beating motion's crossings come in clumps a beat apart) is what the hazard
rules approximate with one number. The equation is solved on an even grid by forward
substitution (a unit lower-triangular system), or at coarse times only (:func:`first_passage_coarse`)."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfc
from jaxtyping import Array, Float

__all__ = ["Conditioning", "conditioning", "positive_part_product", "joint_rate_at", "joint_upcrossing_rate",
           "first_passage_integral", "first_passage_probability", "coarse_times", "coarse_conditioning", "first_passage_coarse"]

_INV_SQRT_2PI = 0.3989422804014327
_INV_SQRT_2 = 0.7071067811865476
# Gauss–Legendre nodes of each of the two panels of E[X⁺Y⁺]'s integral (split where E[Y⁺ | X]
# has its knee, or halved where the knee is outside). Measured against SciPy's adaptive
# quadrature on 1000 random (m₁, s₁, m₂, s₂, ρ), the error in units of (|m₁| + s₁)(|m₂| + s₂):
# median 3e-12, largest 8e-4 with 2 × 12 nodes (3e-5 with 2 × 16, 3e-6 with 2 × 24; one panel of
# 24 left 9e-3), the largest where |ρ| → 1 and the value itself is small. What it moves: the
# probabilities of six isolated pairs with 2 × 12 and 2 × 24 nodes agree to 1e-6 (2 × 8: 1.7e-4).
_NODES, _WEIGHTS = (jnp.asarray(v) for v in np.polynomial.legendre.leggauss(12))
# the standard deviations of X the integral spans on either side of its mean
_SPAN = 8.0


def _panel(lo, hi, f):
    """Gauss–Legendre on [lo, hi] of f, the nodes on the leading axis (the sum a dot product: a
    reduction over a short trailing axis is several times slower on the CPU)."""
    half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
    nodes = jnp.reshape(_NODES, (-1,) + (1,) * jnp.ndim(mid))
    return half * jnp.tensordot(_WEIGHTS, f(mid[None] + half[None] * nodes), axes=1)


def _ramp_expectation(a: Float[Array, "..."]) -> Float[Array, "..."]:
    """E[(a + Z)⁺] = φ(a) + aΦ(a) of a standard Gaussian Z, as (a)⁺ + φ(|a|) − |a| Q(|a|), with
    Q(x) = erfc(x/√2)/2 the upper tail: one erfc (``ndtr`` evaluates erf and erfc both, six
    times the cost here). Relative error against the exact value: 1.4e-12 on [−10, 10], 5e-11
    at a = −30, 3e-10 at −36.5 (the cancellation of φ − xQ ≈ φ/x² costs x² ulps); 0 for a > 0
    beyond 20."""
    x = jnp.abs(a)
    return jnp.maximum(a, 0.0) + _INV_SQRT_2PI * jnp.exp(-0.5 * x * x) - 0.5 * x * erfc(x * _INV_SQRT_2)


def positive_part_product(
    m1: Float[Array, "..."], s1: Float[Array, "..."], m2: Float[Array, "..."], s2: Float[Array, "..."], rho: Float[Array, "..."]
) -> Float[Array, "..."]:
    """E[X⁺Y⁺] of a bivariate Gaussian (X, Y) with means m₁, m₂, standard deviations s₁, s₂ > 0
    and correlation ρ: ∫ x⁺ E[Y⁺ | X = x] p(x) dx over X = m₁ + s₁u, the inner expectation in
    closed form (c E[(μ/c + Z)⁺], μ = m₂ + ρ s₂ u, c = s₂√(1 − ρ²)), the outer by
    Gauss–Legendre quadrature on u ∈ [max(−m₁/s₁, −8), 8], in two panels split at μ = 0 (where
    the inner expectation bends sharply as |ρ| → 1), or in halves where μ = 0 lies outside."""
    c = jnp.maximum(s2 * jnp.sqrt(jnp.maximum(1.0 - rho * rho, 1e-30)), 1e-300)  # a floor: a finite slope at |ρ| = 1
    slope = rho * s2
    inverse = 1.0 / c

    def integrand(u):
        return (m1 + s1 * u) * jnp.exp(-0.5 * u * u) * _ramp_expectation((m2 + slope * u) * inverse)

    lo = jnp.maximum(-m1 / s1, -_SPAN)
    hi = jnp.maximum(lo, _SPAN)
    knee = -m2 / jnp.where(slope == 0, 1.0, slope)
    knee = jnp.where(slope == 0, lo, jnp.clip(knee, lo, hi))
    knee = jnp.where((knee <= lo) | (knee >= hi), 0.5 * (lo + hi), knee)  # no knee inside: two halves
    return _INV_SQRT_2PI * c * (_panel(lo, knee, integrand) + _panel(knee, hi, integrand))


def _lower_pairs(count: int):
    """(i, j) of the pairs below the diagonal of a count × count matrix, row by row (those of
    ``np.tril_indices(count, -1)``), computed in the program from the pair's number
    p = i(i − 1)/2 + j: as constants they are megabytes of the compiled program's text for every
    evaluation it traces, and seconds of its compile."""
    p = jnp.arange(count * (count - 1) // 2)
    i = jnp.floor(0.5 * (1.0 + jnp.sqrt(1.0 + 8.0 * p))).astype(p.dtype)
    i = i - (i * (i - 1) // 2 > p) + ((i + 1) * i // 2 <= p)  # the square root's rounding, either way
    return i, p - i * (i - 1) // 2


class Conditioning(NamedTuple):
    """What ν₂ needs of the two-time covariances, on the T(T − 1)/2 pairs (tᵢ, tⱼ) below the
    diagonal, at any level b: ν₂ = ``norm``·exp(−b²``exponent``/2)·E[X⁺Y⁺] with X, Y the
    velocities ẋ(tⱼ), ẋ(tᵢ) given x(tⱼ) = x(tᵢ) = b, of means b·``mean_j``, b·``mean_i``,
    standard deviations ``s_j``, ``s_i`` and correlation ``rho`` (none depends on b); ``ok``
    false where the pair counts zero (:func:`joint_upcrossing_rate`)."""

    ok: Float[Array, " P"]
    norm: Float[Array, " P"]
    exponent: Float[Array, " P"]
    mean_j: Float[Array, " P"]
    mean_i: Float[Array, " P"]
    s_j: Float[Array, " P"]
    s_i: Float[Array, " P"]
    rho: Float[Array, " P"]


def _conditioned(var, vvar, own, i, j, a12, b12, b21, v12) -> Conditioning:
    """:class:`Conditioning` of the pairs of times (tᵢ later, tⱼ earlier) from their equal-time
    moments ``var`` = E[x²], ``vvar`` = E[ẋ²], ``own`` = E[xẋ] (indexed by ``i`` and ``j``) and
    their two-time ones per pair: ``a12`` = E[x(tᵢ)x(tⱼ)], ``b12`` = E[x(tᵢ)ẋ(tⱼ)], ``b21`` =
    E[ẋ(tᵢ)x(tⱼ)], ``v12`` = E[ẋ(tᵢ)ẋ(tⱼ)]."""
    a11, a22 = var[j], var[i]  # E[x(tⱼ)²], E[x(tᵢ)²]
    det = a11 * a22 - a12 * a12
    ok = (a11 > 0) & (a22 > 0) & (det > 1e-12 * a11 * a22)
    det = jnp.where(ok, det, 1.0)
    a11, a22, a12 = jnp.where(ok, a11, 1.0), jnp.where(ok, a22, 1.0), jnp.where(ok, a12, 0.0)
    i11, i22, i12 = a22 / det, a11 / det, -a12 / det  # the inverse of [[a11, a12], [a12, a22]]
    # Cov(velocities (ẋⱼ, ẋᵢ), displacements (xⱼ, xᵢ)): rows ẋ, columns x
    b11, b22 = own[j], own[i]  # E[ẋⱼxⱼ], E[ẋᵢxᵢ]
    k11, k12 = b11 * i11 + b12 * i12, b11 * i12 + b12 * i22
    k21, k22 = b21 * i11 + b22 * i12, b21 * i12 + b22 * i22
    c11 = vvar[j] - (k11 * b11 + k12 * b12)
    c22 = vvar[i] - (k21 * b21 + k22 * b22)
    c12 = v12 - (k11 * b21 + k12 * b22)
    s1 = jnp.sqrt(jnp.maximum(jnp.where(ok, c11, 1.0), 1e-300))
    s2 = jnp.sqrt(jnp.maximum(jnp.where(ok, c22, 1.0), 1e-300))
    rho = jnp.clip(jnp.where(ok, c12, 0.0) / (s1 * s2), -1.0, 1.0)
    return Conditioning(ok, 1.0 / (2.0 * jnp.pi * jnp.sqrt(det)), i11 + i22 + 2.0 * i12,
                        jnp.where(ok, k11 + k12, 0.0), jnp.where(ok, k21 + k22, 0.0), s1, s2, rho)


def conditioning(cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"]) -> Conditioning:
    """The level-free part of :func:`joint_upcrossing_rate` (:class:`Conditioning`): computed
    once where only the level changes (a building's own peak, whose covariances are fixed)."""
    i, j = _lower_pairs(cxx.shape[0])
    return _conditioned(jnp.diagonal(cxx), jnp.diagonal(cvv), jnp.diagonal(cxv), i, j,
                        cxx[i, j], cxv[i, j], cxv[j, i], cvv[i, j])


def _pair_density(level, given: Conditioning):
    """ν₂ of each pair of :class:`Conditioning` at ``level`` (zero where it counts zero)."""
    density = given.norm * jnp.exp(-0.5 * level * level * given.exponent)
    product = positive_part_product(level * given.mean_j, given.s_j, level * given.mean_i, given.s_i, given.rho)
    return jnp.where(given.ok, density * product, 0.0)


def joint_rate_at(level: Float[Array, ""], given: Conditioning, count: int) -> Float[Array, "T T"]:
    """ν₂(tⱼ, tᵢ) (T, T; zero on and above the diagonal) at ``level`` from its level-free part."""
    i, j = _lower_pairs(count)
    joint = _pair_density(level, given)
    return jnp.zeros((count, count), joint.dtype).at[i, j].set(joint)


def joint_upcrossing_rate(
    level: Float[Array, ""], cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"]
) -> Float[Array, "T T"]:
    """ν₂(tⱼ, tᵢ) (1/s²) at i > j (zero on and above the diagonal): the joint rate of
    up-crossings of ``level`` at tⱼ and at tᵢ by a zero-mean Gaussian x with two-time covariances
    ``cxx``[i, j] = E[x(tᵢ)x(tⱼ)], ``cxv``[i, j] = E[x(tᵢ)ẋ(tⱼ)], ``cvv``[i, j] = E[ẋ(tᵢ)ẋ(tⱼ)]
    (module docstring), evaluated on the T(T − 1)/2 pairs below the diagonal. Pairs of times
    where x is still at rest, or so close that x(tᵢ) and x(tⱼ) are one variable to 1e-12, count
    zero (an up-crossing is not followed by another within a vanishing time)."""
    return joint_rate_at(level, conditioning(cxx, cxv, cvv), cxx.shape[0])


def first_passage_integral(
    level: Float[Array, ""], cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"],
    dt: float, rate: Float[Array, " T"],
) -> Float[Array, " T"]:
    """P(first up-crossing of ``level`` by tᵢ) on the even grid tᵢ = i·``dt`` from rest, from
    the integral equation (module docstring) with the two-time covariances of
    :func:`joint_upcrossing_rate` and Rice's single rate ``rate`` ν⁺(tᵢ) at the same level:
    fᵢ + dt Σ_{j<i} ν₂(tⱼ, tᵢ)/ν⁺(tⱼ) fⱼ = ν⁺(tᵢ) (the trapezoidal rule: f₀ = 0 and
    ν₂(t, t⁻) = 0), then P the trapezoidal integral of f, clipped to [0, 1] and made
    non-decreasing: the closure's density can dip below zero (by 4e-5 of P on the reference at
    its own gaps) and overshoot where the level is below about one standard deviation."""
    return first_passage_probability(joint_upcrossing_rate(level, cxx, cxv, cvv), rate, dt)


def first_passage_probability(joint: Float[Array, "T T"], rate: Float[Array, " T"], dt: float) -> Float[Array, " T"]:
    """:func:`first_passage_integral` from the joint rates ν₂ (:func:`joint_rate_at`)."""
    moving = rate > 1e-100  # below, the rate counts zero (and its square stays finite in the derivative)
    kernel = joint / jnp.where(moving, rate, 1.0)[None, :] * moving[None, :]
    system = jnp.eye(rate.shape[0]) + dt * kernel
    density = jax.scipy.linalg.solve_triangular(system, rate, lower=True, unit_diagonal=True)
    probability = dt * (jnp.cumsum(density) - 0.5 * density - 0.5 * density[0])
    return jax.lax.cummax(jnp.clip(probability, 0.0, 1.0))


# The coarse-time solution (docs/model.md § 13.2): the equation is imposed at coarse times only
# (every ``stride``-th of the grid after a dense start, and the last), its integral over s still
# taken on the whole grid. The unknown is g = f/ν⁺, the share of the up-crossings at t that are
# first ones: f itself rises as steeply as ν⁺ while the motion builds up from rest, but g is
# smooth in t, so it is linear between the coarse times. The kernel ν₂(s, t) is sharp in s (the
# return a period after a crossing) and keeps the whole grid.


def coarse_times(count: int, stride: int, dense: int = 0) -> np.ndarray:
    """The grid indices of the coarse times: the first ``dense`` of ``count``, then every
    ``stride``-th, and the last."""
    return np.unique(np.r_[np.arange(min(dense, count)), np.arange(0, count, stride), count - 1])


def _coarse_pairs(rows: np.ndarray):
    """(c, j) of the pairs of a coarse time c (grid index ``rows``[c]) and an earlier grid time
    j < ``rows``[c], row by row, computed in the program from the pair's number (a search in
    the rows' cumulative counts: constants of the size of the rows, not of the pairs)."""
    ends = np.cumsum(rows)
    p = jnp.arange(int(ends[-1]))
    c = jnp.searchsorted(jnp.asarray(ends), p, side="right")
    return c, p - jnp.asarray(ends - rows)[c]


def _interpolation(rows: np.ndarray, count: int):
    """Per grid time, the coarse interval it lies in and its weight on the interval's end."""
    t = np.arange(count)
    a = np.clip(np.searchsorted(rows, t, side="right") - 1, 0, rows.size - 2)
    return a, (t - rows[a]) / (rows[a + 1] - rows[a])


def coarse_conditioning(
    var: Float[Array, " T"], vvar: Float[Array, " T"], own: Float[Array, " T"],
    cxx: Float[Array, "C T"], cxv: Float[Array, "C T"], cvx: Float[Array, "C T"], cvv: Float[Array, "C T"], rows: np.ndarray,
) -> Conditioning:
    """:class:`Conditioning` of the pairs (coarse time c, earlier grid time j) of
    :func:`_coarse_pairs`, from the equal-time moments E[x²], E[ẋ²], E[xẋ] on the grid and the
    two-time ones between the coarse times (rows) and the grid (columns): ``cxx``[c, j] =
    E[x(t_c)x(tⱼ)], ``cxv`` = E[x(t_c)ẋ(tⱼ)], ``cvx`` = E[ẋ(t_c)x(tⱼ)], ``cvv`` = E[ẋ(t_c)ẋ(tⱼ)]."""
    c, j = _coarse_pairs(rows)
    i = jnp.asarray(rows)[c]
    return _conditioned(var, vvar, own, i, j, cxx[c, j], cxv[c, j], cvx[c, j], cvv[c, j])


def first_passage_coarse(
    level: Float[Array, ""], given: Conditioning, rate: Float[Array, " T"], dt: float, rows: np.ndarray
) -> Float[Array, " T"]:
    """P(first up-crossing of ``level`` by tᵢ) on the grid tᵢ = i·``dt``, the equation imposed
    at the coarse times ``rows`` only (:func:`coarse_conditioning`; concrete NumPy indices, not
    traced). With f = ν⁺g, the equation at t_c divided by ν⁺(t_c) is

        g_c + dt Σ_{j < i_c} ν₂(tⱼ, t_c)/ν⁺(t_c) g(tⱼ) = 1,

    g(tⱼ) linear between the coarse values: a lower-triangular system of the coarse times (rows
    where ν⁺(t_c) is below 1e-100 count no kernel, as the whole grid's columns there). Then P is
    the trapezoidal integral of f = ν⁺g on the grid, clipped to [0, 1] and made non-decreasing
    (as :func:`first_passage_probability`)."""
    count = rate.shape[0]
    c, j = _coarse_pairs(rows)
    a, r = (jnp.asarray(x) for x in _interpolation(rows, count))
    at = rate[jnp.asarray(rows)]
    moving = at > 1e-100
    kernel = dt * _pair_density(level, given) / jnp.where(moving, at, 1.0)[c] * moving[c]
    system = jnp.eye(rows.size).at[c, a[j]].add(kernel * (1.0 - r[j])).at[c, a[j] + 1].add(kernel * r[j])
    share = jax.scipy.linalg.solve_triangular(system, jnp.ones(rows.size), lower=True)
    density = rate * (share[a] * (1.0 - r) + share[a + 1] * r)
    probability = dt * (jnp.cumsum(density) - 0.5 * density - 0.5 * density[0])
    return jax.lax.cummax(jnp.clip(probability, 0.0, 1.0))
