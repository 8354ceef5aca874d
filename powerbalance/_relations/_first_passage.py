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
substitution (a unit lower-triangular system), or at coarse times only (:func:`first_passage_coarse`).

The default kernel is qualified (:class:`Qualification`): the rate at t given an up-crossing at s
*and* the motion below the barrier one mean period before s, W = x(s − T̄(s)) < b, which a
clumped crossing, a period after another, seldom is; over the share of the crossings at s so
qualified. With ``qualified`` None (rule ``"madsen_krenk"``) the kernel is ν₂ alone."""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfc
from jaxtyping import Array, Float

__all__ = ["Conditioning", "conditioning", "positive_part_product", "joint_rate_at", "joint_upcrossing_rate",
           "first_passage_integral", "first_passage_probability", "coarse_times", "coarse_conditioning", "first_passage_coarse",
           "Earlier", "earlier_point", "earlier_of_covariances", "Qualification", "qualification", "EARLIER_PERIODS"]

_INV_SQRT_2PI = 0.3989422804014327
_INV_SQRT_2 = 0.7071067811865476
# Gauss–Legendre nodes of each of the two panels of E[X⁺Y⁺]'s integral (split where E[Y⁺ | X]
# has its knee, or halved where the knee is outside). Measured against SciPy's adaptive
# quadrature on 1000 random (m₁, s₁, m₂, s₂, ρ), the error in units of (|m₁| + s₁)(|m₂| + s₂):
# median 3e-12, largest 8e-4 with 2 × 12 nodes (3e-5 with 2 × 16, 3e-6 with 2 × 24; one panel of
# 24 left 9e-3), the largest where |ρ| → 1 and the value itself is small. What it moves: the
# probabilities of six isolated pairs with 2 × 12 and 2 × 24 nodes agree to 1e-6 (2 × 8: 1.7e-4):
# ``_panel``'s default count.
# the standard deviations of X the integral spans on either side of its mean
_SPAN = 8.0


def _panel(lo, hi, f, count: int = 12):
    """Gauss–Legendre on [lo, hi] of f, ``count`` nodes on the leading axis (the sum a dot
    product: a reduction over a short trailing axis is several times slower on the CPU)."""
    x, w = np.polynomial.legendre.leggauss(count)  # NumPy: constants of the program
    half, mid = 0.5 * (hi - lo), 0.5 * (hi + lo)
    nodes = jnp.reshape(x, (-1,) + (1,) * jnp.ndim(mid))
    return half * jnp.tensordot(w, f(mid[None] + half[None] * nodes), axes=1)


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


class _Gains(NamedTuple):
    """The conditioning of a pair's velocities (ẋⱼ, ẋᵢ) on its displacements (xⱼ, xᵢ): ``ok``,
    ``det`` and the inverse (``i11``, ``i22``, ``i12``) of the displacements' covariance, the
    velocities' gains ``k`` on them, the conditional covariance ``c11``, ``c22``, ``c12``."""

    ok: Array
    det: Array
    i11: Array
    i22: Array
    i12: Array
    k11: Array
    k12: Array
    k21: Array
    k22: Array
    c11: Array
    c22: Array
    c12: Array


def _gains(var, vvar, own, i, j, a12, b12, b21, v12) -> _Gains:
    """:class:`_Gains` of the pairs of times (tᵢ later, tⱼ earlier) from their equal-time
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
    return _Gains(ok, det, i11, i22, i12, k11, k12, k21, k22, c11, c22, c12)


def _conditioned(g: _Gains) -> Conditioning:
    """:class:`Conditioning` of the pairs of :class:`_Gains`."""
    ok = g.ok
    s1 = jnp.sqrt(jnp.maximum(jnp.where(ok, g.c11, 1.0), 1e-300))
    s2 = jnp.sqrt(jnp.maximum(jnp.where(ok, g.c22, 1.0), 1e-300))
    rho = jnp.clip(jnp.where(ok, g.c12, 0.0) / (s1 * s2), -1.0, 1.0)
    return Conditioning(ok, 1.0 / (2.0 * jnp.pi * jnp.sqrt(g.det)), g.i11 + g.i22 + 2.0 * g.i12,
                        jnp.where(ok, g.k11 + g.k12, 0.0), jnp.where(ok, g.k21 + g.k22, 0.0), s1, s2, rho)


# The closure's qualification (docs/model.md § 13.2): the kernel ν⁺(t | first up-crossing at s)
# is taken as the rate at t given an up-crossing at s *and* the motion below the barrier one
# mean period T̄(s) = 2πσₓ(s)/σᵥ(s) earlier, x(s − T̄) < b (a crossing a period after another is
# seldom the first). EARLIER_PERIODS is that lag in mean periods (evidence: docs/model.md § 13.2).
EARLIER_PERIODS = 1.0


class Earlier(NamedTuple):
    """The earlier point W = x(tⱼ − τⱼ) of the closure's qualification at each grid time tⱼ,
    τⱼ = ``EARLIER_PERIODS``·2πσₓ(tⱼ)/σᵥ(tⱼ), as the cubic Hermite interpolant of x between
    the grid times k and k + 1 around it: W = Σ ``weights``·(x_k, ẋ_k, x_{k+1}, ẋ_{k+1})
    (continuous in τ with its derivative: the lag moves with the motion, smoothly); ``index``
    k (T,); ``ok`` (T,) where tⱼ − τⱼ ≥ 0 (else the kernel is unqualified); and its moments
    ``cx`` = E[W xⱼ], ``cv`` = E[W ẋⱼ], ``var`` = E[W²] (T,)."""

    index: Array
    weights: Float[Array, "T 4"]
    ok: Array
    cx: Float[Array, " T"]
    cv: Float[Array, " T"]
    var: Float[Array, " T"]


def earlier_point(var: Float[Array, " T"], vvar: Float[Array, " T"], dt: float):
    """``index``, ``weights`` and ``ok`` of :class:`Earlier` from the equal-time moments
    E[x²], E[ẋ²] on the grid tⱼ = j·``dt``."""
    count = var.shape[0]
    moving = (var > 0) & (vvar > 0)
    period = 2.0 * jnp.pi * jnp.sqrt(jnp.where(moving, var / jnp.where(moving, vvar, 1.0), 1.0))
    at = jnp.arange(count) - EARLIER_PERIODS * period / dt  # in grid steps
    ok = moving & (at >= 0.0)
    k = jnp.clip(jnp.floor(at), 0, count - 2).astype(int)
    a = jnp.clip(at - k, 0.0, 1.0)
    b = 1.0 - a
    weights = jnp.stack([(1.0 + 2.0 * a) * b * b, dt * a * b * b, a * a * (3.0 - 2.0 * a), -dt * a * a * b], -1)
    return k, weights, ok


def earlier_of_covariances(cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"], dt: float) -> Earlier:
    """:class:`Earlier` from the whole grid's two-time covariances (those of
    :func:`joint_upcrossing_rate`)."""
    var, vvar = jnp.diagonal(cxx), jnp.diagonal(cvv)
    k, h, ok = earlier_point(var, vvar, dt)
    k1, j = k + 1, jnp.arange(var.shape[0])
    with_x = jnp.stack([cxx[k, j], cxv[j, k], cxx[k1, j], cxv[j, k1]], -1)  # (x_k, ẋ_k, x_k1, ẋ_k1) with xⱼ
    with_v = jnp.stack([cxv[k, j], cvv[k, j], cxv[k1, j], cvv[k1, j]], -1)  # … with ẋⱼ
    among = jnp.stack([jnp.stack(row, -1) for row in (
        (cxx[k, k], cxv[k, k], cxx[k, k1], cxv[k, k1]),
        (cxv[k, k], cvv[k, k], cxv[k1, k], cvv[k, k1]),
        (cxx[k1, k], cxv[k1, k], cxx[k1, k1], cxv[k1, k1]),
        (cxv[k, k1], cvv[k1, k], cxv[k1, k1], cvv[k1, k1]))], -2)
    return Earlier(k, h, ok, jnp.sum(h * with_x, -1), jnp.sum(h * with_v, -1), jnp.einsum("ta,tab,tb->t", h, among, h))


class Qualification(NamedTuple):
    """The level-free part of the qualified kernel (:data:`EARLIER_PERIODS`) on the pairs of
    :class:`Conditioning` and at the grid times. The earlier point W is Gaussian given the
    displacements at b and the velocities: per pair (P,), given xⱼ = xᵢ = b and ẋⱼ = X, ẋᵢ = Y,
    P(W < b) = Φ(b·``level`` + ``on_j``·X + ``on_i``·Y), where ``ok`` (else the kernel is ν₂
    alone); per grid time (T,), given xⱼ = b and ẋⱼ = X, P(W < b) = Φ(b·``time_level`` +
    ``time_on``·X), where ``time_ok``, and the velocity's mean b·``velocity_mean`` and deviation
    ``velocity_sd`` there."""

    ok: Array
    level: Float[Array, " P"]
    on_j: Float[Array, " P"]
    on_i: Float[Array, " P"]
    time_ok: Array
    time_level: Float[Array, " T"]
    time_on: Float[Array, " T"]
    velocity_mean: Float[Array, " T"]
    velocity_sd: Float[Array, " T"]


# W's deviation left by the velocities is floored at this fraction of its deviation given the
# displacements alone (a W the velocities fix is a step in them, which the quadrature blurs)
_RESIDUAL_FLOOR = 1e-3


def _qualified(var, vvar, own, j, g: _Gains, wx_i, wv_i, earlier: Earlier) -> Qualification:
    """:class:`Qualification` of the pairs (tᵢ later, tⱼ earlier) of :class:`_Gains` ``g``, with
    E[Wⱼxᵢ] = ``wx_i`` and E[Wⱼẋᵢ] = ``wv_i`` per pair (Wⱼ the earlier point of tⱼ,
    :class:`Earlier`) and the equal-time moments of :func:`_gains`."""
    wx_j, wv_j, ww = earlier.cx[j], earlier.cv[j], earlier.var[j]
    g1, g2 = wx_j * g.i11 + wx_i * g.i12, wx_j * g.i12 + wx_i * g.i22  # W's gain on (xⱼ, xᵢ)
    sww = ww - (g1 * wx_j + g2 * wx_i)  # Var(W | xⱼ, xᵢ)
    cj = wv_j - (g.k11 * wx_j + g.k12 * wx_i)  # Cov(W, ẋⱼ | xⱼ, xᵢ)
    ci = wv_i - (g.k21 * wx_j + g.k22 * wx_i)
    det = g.c11 * g.c22 - g.c12 * g.c12  # of the velocities' conditional covariance
    live = g.ok & earlier.ok[j] & (sww > 1e-10 * jnp.maximum(ww, 1e-300)) & (det > 1e-12 * jnp.abs(g.c11 * g.c22))
    det = jnp.where(live, det, 1.0)
    bj = jnp.where(live, (cj * g.c22 - ci * g.c12) / det, 0.0)  # W's regression on (ẋⱼ, ẋᵢ)
    bi = jnp.where(live, (ci * g.c11 - cj * g.c12) / det, 0.0)
    sww = jnp.where(live, sww, 1.0)
    rest = jnp.sqrt(jnp.maximum(sww - (bj * cj + bi * ci), _RESIDUAL_FLOOR**2 * sww))
    mean_j, mean_i = g.k11 + g.k12, g.k21 + g.k22  # the velocities' means over b
    level = (1.0 - (g1 + g2) + bj * mean_j + bi * mean_i) / rest
    # at the grid times, given x(tⱼ) = b alone
    moving = (var > 0) & earlier.ok
    safe = jnp.where(moving, var, 1.0)
    svv = vvar - own * own / safe
    sw2 = earlier.var - earlier.cx * earlier.cx / safe
    cv = earlier.cv - own * earlier.cx / safe
    time_ok = moving & (sw2 > 1e-10 * jnp.maximum(earlier.var, 1e-300)) & (svv > 0)
    svv, sw2 = jnp.where(time_ok, svv, 1.0), jnp.where(time_ok, sw2, 1.0)
    beta = jnp.where(time_ok, cv / svv, 0.0)
    time_rest = jnp.sqrt(jnp.maximum(sw2 - beta * cv, _RESIDUAL_FLOOR**2 * sw2))
    velocity_mean = jnp.where(time_ok, own / safe, 0.0)
    time_level = (1.0 - jnp.where(time_ok, earlier.cx / safe, 0.0) + beta * velocity_mean) / time_rest
    return Qualification(live & time_ok[j], jnp.where(live, level, 0.0), -bj / rest, -bi / rest,
                         time_ok, jnp.where(time_ok, time_level, 0.0), -beta / time_rest, velocity_mean, jnp.sqrt(svv))


def _normal_parts(a):
    """φ(a) and Φ(a) by one erfc (Φ(a) = Q(−a), as :func:`_ramp_expectation`)."""
    x = jnp.abs(a)
    pdf = _INV_SQRT_2PI * jnp.exp(-0.5 * x * x)
    tail = 0.5 * erfc(x * _INV_SQRT_2)
    return pdf, x, tail, jnp.where(a >= 0, 1.0 - tail, tail)


# the standardised mean of Y below which :func:`qualified_product` takes the tilted Y at 0
_TILT_FLOOR = 12.0
# The share of qualified crossings at a time below which the qualification is not applied there
# (the kernel is ν₂'s): so few of its crossings are qualified that almost none is a first one,
# and what follows them does not count; the ratio N/share of two vanishing numbers had a
# derivative of 1/share² that overflowed (NaN, a decaying motion 29σ below the gap).
_SHARE_FLOOR = 1e-30
# Gauss–Legendre nodes of each of :func:`qualified_product`'s two panels: 8, not E[X⁺Y⁺]'s 12.
# Measured: twelve probabilities (the reference's pairs 3-4 at 60 s and 1-2 at 20 s, Kanai-Tajimi's
# 1-2 at 60 s; 1.5-3σ) move by at most 7.1e-5 from 12 nodes (6 nodes: 2.2e-3), and an evaluation
# takes 0.73 of the time (35 against 48 ms, same process).
QUALIFIED_NODES = 8


def qualified_product(
    m1: Float[Array, "..."], s1: Float[Array, "..."], m2: Float[Array, "..."], s2: Float[Array, "..."], rho: Float[Array, "..."],
    w0: Float[Array, "..."], w1: Float[Array, "..."], w2: Float[Array, "..."],
) -> tuple[Float[Array, "..."], Float[Array, "..."]]:
    """E[X⁺Y⁺] (as :func:`positive_part_product`, on ``QUALIFIED_NODES`` nodes a panel) and E[X⁺Y⁺Φ(w₀ + w₁X + w₂Y)]
    of the bivariate Gaussian (X, Y): at each node x of X the inner expectation is
    E[Y⁺ | x]·E*[Φ(w₀ + w₁x + w₂Y)], the second over Y tilted by Y⁺ (its density times y⁺,
    normalised) taken Gaussian with the tilted mean μ* and variance v* (closed forms of the
    truncated moments E[(Y⁺)ᵏ | x], k = 1, 2, 3), so Φ((w₀ + w₁x + w₂μ*)/√(1 + w₂²v*)): exact
    where w₂ = 0 (docs/model.md § 13.2 measures it against the two-dimensional quadrature)."""
    c = jnp.maximum(s2 * jnp.sqrt(jnp.maximum(1.0 - rho * rho, 1e-30)), 1e-300)
    slope = rho * s2
    inverse = 1.0 / c

    def integrand(u):
        x = m1 + s1 * u
        a = (m2 + slope * u) * inverse
        pdf, ax, tail, cdf = _normal_parts(a)
        e1 = jnp.maximum(a, 0.0) + pdf - ax * tail  # E[(a + Z)⁺]
        square = a * a + 1.0
        e2 = jnp.where(a >= 0, square * cdf + a * pdf, square * tail - ax * pdf)  # E[((a + Z)⁺)²]
        e3 = jnp.where(a >= 0, (a * a + 3.0) * a * cdf + (a * a + 2.0) * pdf, (a * a + 2.0) * pdf - (ax * ax + 3.0) * ax * tail)
        some = a > -_TILT_FLOOR  # below, Y⁺ is 1e-33 of its scale or less: its tilt counts zero (and 1/e1² stays finite)
        e1s = jnp.where(some, e1, 1.0)
        tilted = jnp.where(some, c * e2 / e1s, 0.0)
        spread = jnp.where(some, jnp.maximum(e3 / e1s - (e2 / e1s) ** 2, 0.0), 0.0) * c * c
        below = _normal_parts((w0 + w1 * x + w2 * tilted) / jnp.sqrt(1.0 + w2 * w2 * spread))[3]
        weight = x * jnp.exp(-0.5 * u * u) * e1
        return jnp.stack([weight, weight * below], 1)  # (nodes, 2, …)

    lo = jnp.maximum(-m1 / s1, -_SPAN)
    hi = jnp.maximum(lo, _SPAN)
    flat = jnp.abs(slope) < 1e-100  # as where it is 0 (and m₂/slope², the split's derivative, stays finite)
    knee = -m2 / jnp.where(flat, 1.0, slope)
    knee = jnp.where(flat, lo, jnp.clip(knee, lo, hi))
    knee = jnp.where((knee <= lo) | (knee >= hi), 0.5 * (lo + hi), knee)
    both = _INV_SQRT_2PI * c * (_panel(lo, knee, integrand, QUALIFIED_NODES) + _panel(knee, hi, integrand, QUALIFIED_NODES))
    return both[0], both[1]


def _qualified_share(m, s, w0, w1):
    """E[X⁺Φ(w₀ + w₁X)]/E[X⁺] of X ~ N(m, s²): Gauss–Legendre on X's standardised value over
    [max(−m/s, −8), 8] in two panels split where the argument of Φ is 0 (halves where it is
    outside)."""
    def integrand(u):
        weight = (m + s * u) * jnp.exp(-0.5 * u * u)
        return jnp.stack([weight, weight * _normal_parts(w0 + w1 * (m + s * u))[3]], 1)  # (nodes, 2, …)

    lo = jnp.maximum(-m / s, -_SPAN)
    hi = jnp.maximum(lo, _SPAN)
    flat = jnp.abs(w1) < 1e-100  # no step inside (and w₀/w₁², the split's derivative, stays finite)
    step = (-w0 / jnp.where(flat, 1.0, w1) - m) / s
    step = jnp.where(flat | (step <= lo) | (step >= hi), 0.5 * (lo + hi), step)
    both = _panel(lo, step, integrand) + _panel(step, hi, integrand)
    some = both[0] > 1e-100 * s  # below, X⁺ is nil (no crossing): a share of 1, and a derivative that stays finite
    return jnp.where(some, both[1] / jnp.where(some, both[0], 1.0), 1.0)


def _qualified_density(level, given: Conditioning, q: Qualification, j):
    """The qualified kernel of each pair of :class:`Conditioning` at ``level`` (its grid index
    ``j`` of the earlier time): the joint rate with the crossing at tⱼ qualified by Wⱼ < b,
    p(b, b)·E[ẋⱼ⁺ẋᵢ⁺ 1{Wⱼ < b} | xⱼ = xᵢ = b], over the share E[ẋⱼ⁺ 1{Wⱼ < b} | xⱼ = b]/E[ẋⱼ⁺ | xⱼ = b]
    of the crossings at tⱼ so qualified: ν⁺(tⱼ) times the rate at tᵢ given such a crossing
    (ν₂ of :func:`_pair_density` where the qualification does not apply)."""
    density = given.norm * jnp.exp(-0.5 * level * level * given.exponent)
    plain, qualified = qualified_product(level * given.mean_j, given.s_j, level * given.mean_i, given.s_i, given.rho,
                                         level * q.level, q.on_j, q.on_i)
    share = _qualified_share(level * q.velocity_mean, q.velocity_sd, level * q.time_level, q.time_on)  # (T,)
    share = jnp.where(q.time_ok, share, 1.0)[j]
    live = q.ok & (share > _SHARE_FLOOR)  # else ν₂ (_SHARE_FLOOR)
    kernel = jnp.where(live, qualified / jnp.where(live, share, 1.0), plain)
    return jnp.where(given.ok, density * kernel, 0.0)


def conditioning(cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"]) -> Conditioning:
    """The level-free part of :func:`joint_upcrossing_rate` (:class:`Conditioning`): computed
    once where only the level changes (a building's own peak, whose covariances are fixed)."""
    return _conditioned(_whole_gains(cxx, cxv, cvv))


def _whole_gains(cxx, cxv, cvv):
    i, j = _lower_pairs(cxx.shape[0])
    return _gains(jnp.diagonal(cxx), jnp.diagonal(cvv), jnp.diagonal(cxv), i, j, cxx[i, j], cxv[i, j], cxv[j, i], cvv[i, j])


def _with_earlier(i, j, k, h, xx, xv, vx, vv):
    """E[Wⱼxᵢ] and E[Wⱼẋᵢ] per pair from the rows i of E[xᵢx], E[xᵢẋ], E[ẋᵢx], E[ẋᵢẋ] at the
    earlier point's grid times k and k + 1 (``xx``(i, k) …: gathers), Wⱼ's Hermite weights ``h``."""
    kj, hj = k[j], h[j]
    wx = hj[:, 0] * xx(i, kj) + hj[:, 1] * xv(i, kj) + hj[:, 2] * xx(i, kj + 1) + hj[:, 3] * xv(i, kj + 1)
    wv = hj[:, 0] * vx(i, kj) + hj[:, 1] * vv(i, kj) + hj[:, 2] * vx(i, kj + 1) + hj[:, 3] * vv(i, kj + 1)
    return wx, wv


def qualification(cxx: Float[Array, "T T"], cxv: Float[Array, "T T"], cvv: Float[Array, "T T"], dt: float) -> Qualification:
    """The level-free part of the qualified kernel (:class:`Qualification`) on the whole grid
    tⱼ = j·``dt``, from the covariances of :func:`joint_upcrossing_rate`."""
    earlier = earlier_of_covariances(cxx, cxv, cvv, dt)
    i, j = _lower_pairs(cxx.shape[0])
    wx, wv = _with_earlier(i, j, earlier.index, earlier.weights, lambda a, b: cxx[a, b], lambda a, b: cxv[a, b],
                           lambda a, b: cxv[b, a], lambda a, b: cvv[a, b])
    return _qualified(jnp.diagonal(cxx), jnp.diagonal(cvv), jnp.diagonal(cxv), j, _whole_gains(cxx, cxv, cvv), wx, wv, earlier)


def _pair_density(level, given: Conditioning):
    """ν₂ of each pair of :class:`Conditioning` at ``level`` (zero where it counts zero)."""
    density = given.norm * jnp.exp(-0.5 * level * level * given.exponent)
    product = positive_part_product(level * given.mean_j, given.s_j, level * given.mean_i, given.s_i, given.rho)
    return jnp.where(given.ok, density * product, 0.0)


def joint_rate_at(level: Float[Array, ""], given: Conditioning, count: int,
                  qualified: Qualification | None = None) -> Float[Array, "T T"]:
    """ν₂(tⱼ, tᵢ) (T, T; zero on and above the diagonal) at ``level`` from its level-free part,
    or with ``qualified`` the qualified kernel (:func:`_qualified_density`) in its place."""
    i, j = _lower_pairs(count)
    joint = _pair_density(level, given) if qualified is None else _qualified_density(level, given, qualified, j)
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
    dt: float, rate: Float[Array, " T"], qualified: bool = True,
) -> Float[Array, " T"]:
    """P(first up-crossing of ``level`` by tᵢ) on the even grid tᵢ = i·``dt`` from rest, from
    the integral equation (module docstring) with the two-time covariances of
    :func:`joint_upcrossing_rate` and Rice's single rate ``rate`` ν⁺(tᵢ) at the same level:
    fᵢ + dt Σ_{j<i} ν₂(tⱼ, tᵢ)/ν⁺(tⱼ) fⱼ = ν⁺(tᵢ) (the trapezoidal rule: f₀ = 0 and
    ν₂(t, t⁻) = 0), ν₂ the qualified kernel (:func:`qualification`) unless not ``qualified``,
    then P the trapezoidal integral of f, clipped to [0, 1] and made
    non-decreasing: the closure's density can dip below zero (by 4e-5 of P on the reference at
    its own gaps) and overshoot where the level is below about one standard deviation."""
    count = cxx.shape[0]
    given = conditioning(cxx, cxv, cvv)
    q = qualification(cxx, cxv, cvv, dt) if qualified else None
    return first_passage_probability(joint_rate_at(level, given, count, q), rate, dt)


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
    earlier: Earlier | None = None,
) -> tuple[Conditioning, Qualification | None]:
    """:class:`Conditioning` of the pairs (coarse time c, earlier grid time j) of
    :func:`_coarse_pairs`, from the equal-time moments E[x²], E[ẋ²], E[xẋ] on the grid and the
    two-time ones between the coarse times (rows) and the grid (columns): ``cxx``[c, j] =
    E[x(t_c)x(tⱼ)], ``cxv`` = E[x(t_c)ẋ(tⱼ)], ``cvx`` = E[ẋ(t_c)x(tⱼ)], ``cvv`` = E[ẋ(t_c)ẋ(tⱼ)];
    and with the ``earlier`` points (:class:`Earlier`) the :class:`Qualification` of the same
    pairs (else None)."""
    c, j = _coarse_pairs(rows)
    i = jnp.asarray(rows)[c]
    g = _gains(var, vvar, own, i, j, cxx[c, j], cxv[c, j], cvx[c, j], cvv[c, j])
    if earlier is None:
        return _conditioned(g), None
    wx, wv = _with_earlier(c, j, earlier.index, earlier.weights, lambda a, b: cxx[a, b], lambda a, b: cxv[a, b],
                           lambda a, b: cvx[a, b], lambda a, b: cvv[a, b])
    return _conditioned(g), _qualified(var, vvar, own, j, g, wx, wv, earlier)


def first_passage_coarse(
    level: Float[Array, ""], given: Conditioning, rate: Float[Array, " T"], dt: float, rows: np.ndarray,
    qualified: Qualification | None = None,
) -> Float[Array, " T"]:
    """P(first up-crossing of ``level`` by tᵢ) on the grid tᵢ = i·``dt``, the equation imposed
    at the coarse times ``rows`` only (:func:`coarse_conditioning`; concrete NumPy indices, not
    traced). With f = ν⁺g, the equation at t_c divided by ν⁺(t_c) is

        g_c + dt Σ_{j < i_c} ν₂(tⱼ, t_c)/ν⁺(t_c) g(tⱼ) = 1,

    g(tⱼ) linear between the coarse values: a lower-triangular system of the coarse times (rows
    where ν⁺(t_c) is below 1e-100 count no kernel, as the whole grid's columns there). Then P is
    the trapezoidal integral of f = ν⁺g on the grid, clipped to [0, 1] and made non-decreasing
    (as :func:`first_passage_probability`). With ``qualified`` (:func:`coarse_conditioning`'s)
    the qualified kernel takes ν₂'s place."""
    count = rate.shape[0]
    c, j = _coarse_pairs(rows)
    a, r = (jnp.asarray(x) for x in _interpolation(rows, count))
    at = rate[jnp.asarray(rows)]
    moving = at > 1e-100
    joint = _pair_density(level, given) if qualified is None else _qualified_density(level, given, qualified, j)
    kernel = dt * joint / jnp.where(moving, at, 1.0)[c] * moving[c]
    system = jnp.eye(rows.size).at[c, a[j]].add(kernel * (1.0 - r[j])).at[c, a[j] + 1].add(kernel * r[j])
    share = jax.scipy.linalg.solve_triangular(system, jnp.ones(rows.size), lower=True)
    density = rate * (share[a] * (1.0 - r) + share[a + 1] * r)
    probability = dt * (jnp.cumsum(density) - 0.5 * density - 0.5 * density[0])
    return jax.lax.cummax(jnp.clip(probability, 0.0, 1.0))
