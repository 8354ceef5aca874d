"""First passage of a Gaussian displacement over a barrier (``docs/model.md`` § 13): the rate of
up-crossings (Rice), the hazard of the first one (Poisson crossings, or Vanmarcke's correction for
narrow-band motion, whose crossings come in clumps), and the correlation of two oscillators
under white noise (Der Kiureghian), behind the double-difference separation rule."""

from __future__ import annotations

import jax.numpy as jnp
from jax.scipy.special import ndtr
from jaxtyping import Array, ArrayLike, Float

__all__ = ["FIRST_PASSAGE_RULES", "HAZARD_RULES", "INTEGRAL_RULES", "upcrossing_rate", "first_passage_hazard", "der_kiureghian_correlation"]

# The hazard rules (a hazard of the first crossing from the moments at each time alone); the
# integral equation of :mod:`._first_passage`, which carries the motion's memory, is "integral"
# (its kernel qualified by the motion a mean period before the crossing) or "madsen_krenk"
# (Rice's joint rate alone, the closure of Madsen & Krenk 1984).
HAZARD_RULES = ("vanmarcke", "poisson")
INTEGRAL_RULES = ("integral", "madsen_krenk")
FIRST_PASSAGE_RULES = INTEGRAL_RULES + HAZARD_RULES

_INV_SQRT_2PI = 0.3989422804014327


def _pdf(x):
    return _INV_SQRT_2PI * jnp.exp(-0.5 * x * x)


def upcrossing_rate(
    level: Float[ArrayLike, "..."], variance: Float[ArrayLike, "..."], velocity_variance: Float[ArrayLike, "..."],
    covariance: Float[ArrayLike, "..."] = 0.0,
) -> Float[Array, "..."]:
    """ν⁺(b) = ∫₀^∞ v p(b, v) dv (1/s), Rice's rate of up-crossings of ``level`` b by a zero-mean
    Gaussian x with E[x²] = ``variance``, E[ẋ²] = ``velocity_variance`` and E[xẋ] =
    ``covariance`` (nonzero while the motion builds up):

        ν⁺ = φ(b/σₓ)/σₓ · [s φ(μ/s) + μ Φ(μ/s)],  μ = (E[xẋ]/σₓ²) b,  s² = σᵥ² − E[xẋ]²/σₓ²,

    which is (1/2π)(σᵥ/σₓ) exp(−b²/2σₓ²) for stationary motion. Zero where σₓ = 0."""
    var = jnp.asarray(variance, float)
    # at rest (σₓ = 0) a stand-in of 1 where the rate is 0 anyway: with a floor of 1e-300 the
    # discarded branch's derivative was 0·∞ (exp(−b²/2σ²)·b²/2σ⁴), a NaN in a reverse-mode gradient
    safe = jnp.where(var > 0, jnp.maximum(var, 1e-300), 1.0)
    sx = jnp.sqrt(safe)
    mu = jnp.asarray(covariance, float) / safe * level
    s2 = jnp.maximum(jnp.asarray(velocity_variance, float) - jnp.asarray(covariance, float) ** 2 / safe, 0.0)
    s = jnp.sqrt(jnp.maximum(s2, 1e-300))
    inner = s * _pdf(mu / s) + mu * ndtr(mu / s)
    return jnp.where(var > 0, _pdf(level / sx) / sx * inner, 0.0)


def first_passage_hazard(
    level, variance, velocity_variance, covariance, moment1, rule: str = "vanmarcke"
) -> Float[Array, "..."]:
    """The hazard h(t) (1/s) of the first up-crossing of ``level``, P(none by t) = exp(−∫h dt)
    from rest. ``"poisson"``: h = ν⁺ (independent crossings). ``"vanmarcke"``: a narrow-band
    motion crosses in clumps, one envelope excursion giving several; Vanmarcke (1975) counts the
    excursions of the envelope instead. The envelope up-crosses b at the rate
    ν_E = √(2π) q (b/σ) ν⁺ for small q; for a barrier on one side (a gap closes one way) the
    fraction of the crossings of b that begin a clump is 1 − exp(−ν_E/ν⁺), so

        h = ν⁺ [1 − exp(−√(2π) q^1.2 b/σ)] / [1 − exp(−b²/2σ²)],  q = √(1 − λ₁²/(λ₀λ₂)),

    (the double barrier |x| > b has √(π/2): its crossings of +b and −b count together), with
    q^1.2 Vanmarcke's empirical exponent, and λₖ the spectral moments of the motion (its evolutionary ones while it builds up): λ₀ =
    ``variance``, λ₁ = ``moment1``, λ₂ = ``velocity_variance``."""
    nu = upcrossing_rate(level, variance, velocity_variance, covariance)
    if rule == "poisson":
        return nu
    if rule != "vanmarcke":
        raise ValueError(f"rule: expected one of {', '.join(HAZARD_RULES)}, got {rule!r}")
    moving = (jnp.asarray(variance, float) > 0) & (jnp.asarray(velocity_variance, float) > 0)
    var = jnp.where(moving, jnp.asarray(variance, float), 1.0)
    l2 = jnp.where(moving, jnp.asarray(velocity_variance, float), 1.0)
    q2 = jnp.where(moving, jnp.clip(1.0 - jnp.asarray(moment1, float) ** 2 / (var * l2), 0.0, 1.0), 1.0)
    positive = q2 > 0
    q_e = jnp.where(positive, jnp.where(positive, q2, 1.0) ** 0.6, 0.0)  # q^1.2 (a finite derivative where q = 0)
    r = level / jnp.sqrt(var)
    numerator = -jnp.expm1(-jnp.sqrt(2 * jnp.pi) * q_e * r)
    denominator = -jnp.expm1(-0.5 * r * r)
    return jnp.where(moving & (denominator > 1e-300), nu * numerator / jnp.maximum(denominator, 1e-300), 0.0)


def der_kiureghian_correlation(
    omega_1: Float[ArrayLike, "..."], omega_2: Float[ArrayLike, "..."], zeta_1: Float[ArrayLike, "..."], zeta_2: Float[ArrayLike, "..."]
) -> Float[Array, "..."]:
    """ρ₁₂, the correlation coefficient of the displacements of two oscillators (frequencies ωᵢ,
    damping ratios ζᵢ) on one base under stationary white noise (Der Kiureghian 1981, the CQC
    rule's coefficient), with β = ω₂/ω₁:

        ρ = 8√(ζ₁ζ₂)(ζ₁ + βζ₂)β^{3/2} / [(1 − β²)² + 4ζ₁ζ₂β(1 + β²) + 4(ζ₁² + ζ₂²)β²]."""
    beta = jnp.asarray(omega_2, float) / jnp.asarray(omega_1, float)
    z1, z2 = jnp.asarray(zeta_1, float), jnp.asarray(zeta_2, float)
    num = 8 * jnp.sqrt(z1 * z2) * (z1 + beta * z2) * beta**1.5
    den = (1 - beta**2) ** 2 + 4 * z1 * z2 * beta * (1 + beta**2) + 4 * (z1**2 + z2**2) * beta**2
    return num / den
