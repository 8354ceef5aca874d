"""Smooth stand-ins for the kinks and singularities of the paper's relations.

Each has a named width; ``docs/model.md`` shows the solution converging as the widths shrink.
"""

from __future__ import annotations

import math

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

__all__ = ["Regularisation", "smooth_positive_part", "floored_sqrt"]


class Regularisation(eqx.Module):
    """Widths of the smooth regularisations, dimensionless: the onset width relative to the
    pair's threshold energy Ŝ₀, the other two relative to its energy scale
    (:attr:`powerbalance.PowerBalance.energy_scale`, the free steady energy), so that neither a
    wide gap (large Ŝ₀) nor a narrow one (small Ŝ₀) makes them large or small against the
    energies the pair actually holds.

    - ``onset_width``: the collision onset max(Ê − Ŝ₀, 0) is replaced by the softplus
      smooth maximum of width ``onset_width·Ŝ₀`` (notes, item 4).
    - ``phase_width``: the phase equation's 1/(s·sin θ̂) is replaced by
      s·sin θ̂ / ((s·sin θ̂)² + w²) with w = ``phase_width`` × energy scale (notes, item 5).
    - ``energy_floor``: √(EᵣEᵣ₊₁) is replaced by √(EᵣEᵣ₊₁ + e²) − e with
      e = ``energy_floor`` × energy scale, so that it and its gradient are finite at rest
      (notes, item 6).

    All three vanish in the limit of zero width; none is a tolerance of the integrator.
    """

    onset_width: float = 1e-3
    phase_width: float = 1e-3
    energy_floor: float = 1e-6

    def __check_init__(self):
        # Traced widths (built inside `jit`, `vmap` or `grad`) are checked where they were made
        # concrete; only concrete values can be checked here.
        values = [getattr(self, name) for name in ("onset_width", "phase_width", "energy_floor")]
        if any(isinstance(v, jax.core.Tracer) for v in values):
            return
        for name, value in zip(("onset_width", "phase_width", "energy_floor"), values):
            try:
                x = float(value)
            except (TypeError, ValueError):
                raise ValueError(f"Regularisation.{name}: expected a number, got {value!r}") from None
            if not (x > 0 and math.isfinite(x)):
                raise ValueError(f"Regularisation.{name}: must be > 0 and finite, got {value!r}")
        w, e = float(self.onset_width), float(self.energy_floor)
        # At rest the smooth collision energy is w·Ŝ₀·log(1 + e^{-1/w}); the internal-dissipation
        # share stays below what an oscillator holds only while that is below the energy floor.
        if w * math.log1p(math.exp(-1.0 / w)) > e:
            raise ValueError(
                f"Regularisation.onset_width: {w!r} is too wide for energy_floor = {e!r}: the smooth "
                "collision energy at rest, onset_width·log(1 + exp(-1/onset_width))·Ŝ₀, must not exceed "
                "energy_floor·Ŝ₀ (keep onset_width below about 0.05)"
            )


def smooth_positive_part(x: Float[ArrayLike, "..."], width: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """w·softplus(x/w) = w·log(1 + eˣᐟʷ): a smooth max(x, 0), above it everywhere, w·log 2 at 0.

    Its tail for x → −∞ is w·e^{−|x|/w}: below the threshold by more than a few widths there is
    no collision at all, whatever the threshold's size. (An algebraic tail such as
    (x + √(x² + w²))/2 leaves w²/4|x|, which for a gap that never closes is a spurious collision
    energy growing with the threshold.) The square root of the result, used by the contact time,
    behaves as e^{x/2w} and is smooth; where the tail underflows to 0 its gradient is guarded in
    :func:`powerbalance.collision.contact_time`.
    """
    return width * jax.nn.softplus(x / width)


def floored_sqrt(x: Float[ArrayLike, "..."], floor: Float[ArrayLike, "..."]) -> Float[Array, "..."]:
    """√(x + e²) − e for x ≥ 0: zero at zero, with slope at most 1/(2e), and ≤ √x."""
    return jnp.sqrt(x + floor * floor) - floor
