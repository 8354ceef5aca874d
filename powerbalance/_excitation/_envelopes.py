"""Envelopes of uniformly modulated ground motion, a(t) = e(t)·x(t) with x stationary.

Each envelope is a small ``equinox.Module`` whose call is a pure JAX function of time (s),
zero before the motion starts at t = 0 (except the stationary one, e = 1 at every time). At a
base the wave reaches τᵣ late, the motion is e(t − τᵣ)·x(t − τᵣ). ``docs/model.md`` § 12.
"""

from __future__ import annotations

from typing import Any

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array, ArrayLike, Float

from ._spectra import _positive

__all__ = ["Envelope", "Stationary", "RiseHoldDecay", "DifferenceOfExponentials", "ENVELOPES", "intensity"]


class Envelope(eqx.Module):
    """e(t) ≥ 0, with max e = 1."""

    name = "envelope"

    def __call__(self, t: Float[ArrayLike, "*t"]) -> Float[Array, "*t"]:
        raise NotImplementedError

    def breakpoints(self) -> tuple[float, ...]:
        """Times (s) where e or its derivative jumps."""
        return ()

    def energy(self) -> Float[Array, ""]:
        """∫₀^∞ e² dt (s)."""
        return jnp.asarray(jnp.inf)

    def to_dict(self) -> dict[str, Any]:
        return {"shape": self.name}


class Stationary(Envelope):
    """e = 1: stationary motion (the default)."""

    name = "stationary"

    def __call__(self, t):
        return jnp.ones_like(jnp.asarray(t, dtype=float))


class RiseHoldDecay(Envelope):
    """Jennings-type: e = (t/t_r)² over the ``rise`` t_r (s), 1 over the ``hold`` t_h (s), then
    exp(−(t − t_r − t_h)/t_d) with the ``decay`` time constant t_d (s); 0 before t = 0."""

    rise: Float[Array, ""]
    hold: Float[Array, ""]
    decay: Float[Array, ""]
    name = "rise-hold-decay"

    def __init__(self, rise: Any, hold: Any, decay: Any):
        self.rise = _positive("rise-hold-decay", "rise", rise)
        self.hold = _positive("rise-hold-decay", "hold", hold, strict=False)
        self.decay = _positive("rise-hold-decay", "decay", decay)

    def __call__(self, t):
        t = jnp.asarray(t, dtype=float)
        up = jnp.clip(t / self.rise, 0.0, 1.0) ** 2
        down = jnp.exp(-jnp.maximum(t - self.rise - self.hold, 0.0) / self.decay)
        return up * down

    def breakpoints(self):
        return (0.0, float(self.rise), float(self.rise + self.hold))

    def energy(self):
        """t_r/5 + t_h + t_d/2."""
        return self.rise / 5 + self.hold + self.decay / 2

    def to_dict(self):
        return {"shape": self.name, "rise": float(self.rise), "hold": float(self.hold), "decay": float(self.decay)}


class DifferenceOfExponentials(Envelope):
    """Shinozuka–Sato: e = (exp(−αt) − exp(−βt))/c for t ≥ 0, β > α > 0 (1/s), c the peak value
    (at t* = ln(β/α)/(β − α)), so that max e = 1."""

    decay_rate: Float[Array, ""]
    rise_rate: Float[Array, ""]
    name = "exponentials"

    def __init__(self, decay_rate: Any, rise_rate: Any):
        self.decay_rate = _positive("exponentials", "decay_rate", decay_rate)
        self.rise_rate = _positive("exponentials", "rise_rate", rise_rate)
        concrete = not isinstance(self.rise_rate, jax.core.Tracer) and not isinstance(self.decay_rate, jax.core.Tracer)
        if concrete and not float(self.rise_rate) > float(self.decay_rate):
            raise ValueError(
                f"exponentials rise_rate: must exceed decay_rate = {float(self.decay_rate)!r}, got {float(self.rise_rate)!r}"
            )

    def __call__(self, t):
        t = jnp.asarray(t, dtype=float)
        a, b = self.decay_rate, self.rise_rate
        peak_time = jnp.log(b / a) / (b - a)
        peak = jnp.exp(-a * peak_time) - jnp.exp(-b * peak_time)
        tt = jnp.maximum(t, 0.0)
        return jnp.where(t > 0, (jnp.exp(-a * tt) - jnp.exp(-b * tt)) / peak, 0.0)

    def breakpoints(self):
        return (0.0,)

    def energy(self):
        """(1/(2α) − 2/(α + β) + 1/(2β))/c²."""
        a, b = self.decay_rate, self.rise_rate
        t = jnp.log(b / a) / (b - a)
        peak = jnp.exp(-a * t) - jnp.exp(-b * t)
        return (1 / (2 * a) - 2 / (a + b) + 1 / (2 * b)) / peak**2

    def to_dict(self):
        return {"shape": self.name, "decay_rate": float(self.decay_rate), "rise_rate": float(self.rise_rate)}


ENVELOPES: dict[str, tuple[type, tuple[str, ...]]] = {
    "stationary": (Stationary, ()),
    "rise-hold-decay": (RiseHoldDecay, ("rise", "hold", "decay")),
    "exponentials": (DifferenceOfExponentials, ("decay_rate", "rise_rate")),
}


def intensity(envelope: Envelope, t: Float[ArrayLike, ""], delays: Float[Array, " n"]) -> Float[Array, " n"]:
    """e(t − τᵣ)² of every base: the factor on the stationary input power (and on the input term
    of the second-moment model) of the oscillators under uniformly modulated motion."""
    return envelope(t - delays) ** 2
