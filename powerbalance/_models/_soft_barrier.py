"""The soft-barrier density: the relative displacement of a pair whose Kelvin–Voigt contact has a
finite stiffness (``MomentModel(closure="soft")``, ``docs/model.md`` § 11.3).

The density of the relative displacement x is the Gibbs density of the total potential (exact for
an undamped contact under white noise, exact-limits note E6): a Gaussian N(m, s²) on the open
side, times the Boltzmann factor of the contact spring on the closed side,

    p(x) ∝ N(x; m, s²) · exp(−κ (x − Δ)₊² / (2s²)),

κ the contact's stiffness over the pair's own (``MomentBalance.barrier_stiffness``): in standard
units t = (x − m)/s, a = (Δ − m)/s, p(t) ∝ φ(t) exp(−κ(t − a)₊²/2). a and s are found so that p has the state's mean and variance:
(Δ − μ_x)/σ_x = h(a, κ) (one equation: h rises with a from −∞ to ∞, so every state has one root)
and s = σ_x/√Var(t). The rigid limit κ → ∞ is the Gaussian cut at the gap (the impulsive model's
``"truncated"`` closure); far from the gap, or at κ → 0, it is the Gaussian.

Everything is written through one function of a truncation point, :func:`truncated_tail`: the
log-mass and the first two moments of d = w − b for a standard normal w cut to w > b, with the
asymptotic series where the closed forms cancel (b > 15).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np
from jax.scipy.special import erfcx, log_ndtr
from jaxtyping import Array, Float

__all__ = ["truncated_tail", "standard_moments", "solve_shape", "gap_density", "KAPPA_RANGE"]

_LOG_SQRT_2PI = 0.5 * np.log(2 * np.pi)
_ASYMPTOTIC = 15.0  # beyond this truncation point the tail moments come from their series
# The distance ratio (Δ − μ_x)/σ_x is held in [_RATIO_LO, _RATIO_HI]: beyond 40 standard deviations
# the density at the gap is e^{−800} (zero); 8 standard deviations inside the contact the density
# is the Gaussian of the contact spring to 1e-15. κ is held in KAPPA_RANGE: below, the barrier is
# the Gaussian to 1e-4; above, it is the rigid barrier to 1e-4 of the penetration's scale.
_RATIO_LO, _RATIO_HI = -8.0, 40.0
_LOG_KAPPA_LO, _LOG_KAPPA_HI = float(np.log(1e-4)), float(np.log(1e8))
KAPPA_RANGE = (float(np.exp(_LOG_KAPPA_LO)), float(np.exp(_LOG_KAPPA_HI)))
_TABLE_SHAPE = (193, 49)  # (ρ, log κ) nodes of the first guess of a
# Safeguarded Newton steps from the table's guess (then the derivative of one more). Measured: the
# root to 1e-10 in ρ on 200 000 random (ρ, κ) over the whole range (worst 9e-12) and on 50 000 in
# the hardest corner, stiff barriers (κ 10³–10⁸) with the gap 0.85–1.1 σ from the mean (worst
# 1.7e-11; 8 steps left 0.5 % of those above 1e-10, worst 1.3e-5).
_NEWTON = 12


def truncated_tail(b: Array) -> tuple[Array, Array, Array]:
    """(log Φ(−b), E[d], E[d²]) of d = w − b for w standard normal cut to w > b. The inverse Mills
    ratio λ = φ(b)/Φ(−b) = √(2/π)/erfcx(b/√2) (through log Φ it lost 3e-4 of E[d²] beyond b = 20,
    where JAX's log_ndtr takes its series; JAX's erfcx overflows beyond an argument of 26.6); where
    1 − bλ + b² cancels, beyond b = 15, the series λ − b = 1/b − 2/b³ +
    10/b⁵ − 74/b⁷ + 706/b⁹ − 8162/b¹¹ and E[d²] = 2/b² − 10/b⁴ + 74/b⁶ − 706/b⁸ + 8162/b¹⁰."""
    big = b > _ASYMPTOTIC
    bb = jnp.where(big, 0.0, b)  # the closed form, where it does not cancel
    log_mass = log_ndtr(-b)
    low = bb < -30.0  # λ < 1e-190: zero (erfcx overflows below −26.6)
    lam = jnp.where(low, 0.0, np.sqrt(2 / np.pi) / erfcx(jnp.where(low, 0.0, bb) / np.sqrt(2)))
    m1 = lam - bb
    m2 = 1.0 - bb * lam + bb * bb
    inv = 1.0 / jnp.where(big, b, _ASYMPTOTIC)
    i2 = inv * inv
    m1a = inv * (1 - 2 * i2 + 10 * i2**2 - 74 * i2**3 + 706 * i2**4 - 8162 * i2**5)
    m2a = i2 * (2 - 10 * i2 + 74 * i2**2 - 706 * i2**3 + 8162 * i2**4)
    return log_mass, jnp.where(big, m1a, m1), jnp.where(big, m2a, m2)


def standard_moments(a: Array, kappa: Array) -> dict[str, Array]:
    """The soft-barrier density in standard units, p(t) ∝ φ(t) exp(−κ(t − a)₊²/2). On the closed
    side t = a + σ₂d₂ (σ₂ = 1/√(1 + κ), d₂ = w − aσ₂, w > aσ₂: completing the square, the closed
    side is N(κa/(1 + κ), σ₂²) times e^{−κa²σ₂²/2}); on the open side t = a − d₁ (d₁ = w + a,
    w > −a). Returns E[t − a] (``mean``), E[(t − a)²] (``square``) and the log-normaliser
    ``log_mass`` (log of the total weight of φ(t)e^{−κ(t − a)₊²/2}, plus a²/2)."""
    s2 = 1.0 / jnp.sqrt(1.0 + kappa)
    b2 = a * s2
    _, m11, m12 = truncated_tail(-a)
    log2, m21, m22 = truncated_tail(b2)
    # both sides' log-weights less their common −a²/2 (which is large deep in a stiff contact)
    log1 = _scaled_log_ndtr(a)
    log2 = log2 + jnp.log(s2) + 0.5 * b2 * b2
    total = jnp.logaddexp(log1, log2)
    p1, p2 = jnp.exp(log1 - total), jnp.exp(log2 - total)
    return {"mean": -p1 * m11 + p2 * s2 * m21, "square": p1 * m12 + p2 * s2 * s2 * m22, "log_mass": total}


def _scaled_log_ndtr(a: Array) -> Array:
    """log Φ(a) + a²/2, with its asymptotic series below a = −40 (where a²/2 would cancel)."""
    far = a < -40.0
    near = jnp.where(far, 0.0, a)
    af = jnp.where(far, a, -40.0)
    inv2 = 1.0 / (af * af)
    series = -_LOG_SQRT_2PI - jnp.log(-af) + jnp.log1p(-inv2 + 3 * inv2**2 - 15 * inv2**3 + 105 * inv2**4)
    return jnp.where(far, series, log_ndtr(near) + 0.5 * near * near)


def _ratio(a, kappa):
    """h(a, κ) = (a − E[t])/√Var(t): the gap's distance from the mean in standard deviations."""
    st = standard_moments(a, kappa)
    return -st["mean"] / jnp.sqrt(st["square"] - st["mean"] ** 2)


def _bracket(ratio, kappa):
    """[lo, hi] holding the root of h(a, κ) = ρ: h(a) ≥ max(a, 0) for a ≥ 0 (the barrier moves the
    mean away from the gap and narrows the density), and h ≈ aσ₂ deep in the contact."""
    return (jnp.minimum(ratio, 0.0) - 10.0) * jnp.sqrt(1.0 + kappa), jnp.maximum(ratio, 0.0) + 1e-3


@jax.jit
def _bisect(ratio, kappa):
    """a with h(a, κ) = ρ by 80 bisections of :func:`_bracket` (the table's values)."""
    lo, hi = _bracket(ratio, kappa)

    def body(i, bracket):
        lo, hi = bracket
        mid = 0.5 * (lo + hi)
        above = _ratio(mid, kappa) > ratio
        return jnp.where(above, lo, mid), jnp.where(above, mid, hi)

    lo, hi = jax.lax.fori_loop(0, 80, body, (lo, hi))
    return 0.5 * (lo + hi)


@functools.lru_cache(maxsize=1)
def _shape_table() -> np.ndarray:
    """u = a/√(1 + κ) (bounded: deep in the contact a ≈ ρ√(1 + κ)) on the (ρ, log κ) grid, by bisection."""
    ratio = np.linspace(_RATIO_LO, _RATIO_HI, _TABLE_SHAPE[0])
    log_k = np.linspace(_LOG_KAPPA_LO, _LOG_KAPPA_HI, _TABLE_SHAPE[1])
    rr, kk = np.meshgrid(ratio, log_k, indexing="ij")
    with jax.ensure_compile_time_eval():
        a = jax.vmap(_bisect)(jnp.asarray(rr.ravel()), jnp.exp(jnp.asarray(kk.ravel())))
        u = a / jnp.sqrt(1.0 + jnp.exp(jnp.asarray(kk.ravel())))
    return np.asarray(u).reshape(rr.shape)


def _interpolate(table, ratio, log_kappa):
    """Bilinear interpolation in the (ρ, log κ) table, clipped to its edges."""
    fr = (ratio - _RATIO_LO) / (_RATIO_HI - _RATIO_LO) * (_TABLE_SHAPE[0] - 1)
    fk = (log_kappa - _LOG_KAPPA_LO) / (_LOG_KAPPA_HI - _LOG_KAPPA_LO) * (_TABLE_SHAPE[1] - 1)
    i = jnp.clip(jnp.floor(fr).astype(int), 0, _TABLE_SHAPE[0] - 2)
    j = jnp.clip(jnp.floor(fk).astype(int), 0, _TABLE_SHAPE[1] - 2)
    u, w = fr - i, fk - j
    t = jnp.asarray(table)
    return (1 - u) * (1 - w) * t[i, j] + u * (1 - w) * t[i + 1, j] + (1 - u) * w * t[i, j + 1] + u * w * t[i + 1, j + 1]


def _newton(a, ratio, kappa):
    """One Newton step on h(a, κ) = ρ in a: (the new a, h at the old one)."""
    value, slope = jax.jvp(lambda a: _ratio(a, kappa), (a,), (jnp.ones_like(a),))
    return a - (value - ratio) / slope, value


def solve_shape(ratio: Float[Array, ""], kappa: Float[Array, ""]) -> Float[Array, ""]:
    """a of the soft-barrier density whose gap lies ``ratio`` = (Δ − μ_x)/σ_x standard deviations
    from its mean, at barrier stiffness κ in ``KAPPA_RANGE`` (scalars; vmap for pairs). A first
    guess from a table (bisection on a grid, once per process), Newton steps kept inside the
    bracket (a step that leaves it bisects), then the derivative of one more step, taken outside
    the ``stop_gradient``: the implicit function's da = (dρ − ∂h/∂κ dκ)/(∂h/∂a) at the root."""
    ratio = jnp.clip(ratio, _RATIO_LO, _RATIO_HI)
    r, k = jax.lax.stop_gradient(ratio), jax.lax.stop_gradient(kappa)
    root = jnp.sqrt(1.0 + k)
    lo, hi = _bracket(r, k)
    a = jnp.clip(_interpolate(_shape_table(), r, jnp.log(k)) * root, lo, hi)

    def body(i, state):
        a, lo, hi = state
        new, value = _newton(a, r, k)
        lo, hi = jnp.where(value > r, lo, a), jnp.where(value > r, a, hi)
        inside = (new >= lo) & (new <= hi) & jnp.isfinite(new)
        return jnp.where(inside, new, 0.5 * (lo + hi)), lo, hi

    a, _, _ = jax.lax.fori_loop(0, _NEWTON, body, (a, lo, hi))
    a = jax.lax.stop_gradient(a)
    new = _newton(a, ratio, kappa)[0]  # ≈ a at the root: its value is dropped, its derivative kept
    return a + (new - jax.lax.stop_gradient(new))


def gap_density(level: Float[Array, ""], variance: Float[Array, ""], kappa: Float[Array, ""]) -> Float[Array, ""]:
    """p(Δ) (1/m): the soft-barrier density at the gap, for a state whose relative displacement
    has its mean ``level`` = Δ − μ_x below the gap and variance ``variance`` σ_x², at the
    stiffness ratio ``kappa`` κ (held in ``KAPPA_RANGE``). With s = σ_x/√Var(t) and the log of
    the density's total weight less a²/2 (``log_mass``): p(Δ) = e^{−log_mass}/(√(2π) s)."""
    sd = jnp.sqrt(variance)
    kappa = jnp.clip(kappa, *KAPPA_RANGE)
    a = solve_shape(level / sd, kappa)
    st = standard_moments(a, kappa)
    scale = sd / jnp.sqrt(st["square"] - st["mean"] ** 2)
    return jnp.exp(-_LOG_SQRT_2PI - st["log_mass"]) / scale
