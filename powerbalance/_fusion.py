"""A value computed once, where the CPU's loop fusion would compute it once per element.

XLA's CPU backend fuses an elementwise producer into each consumer and evaluates it inside the
consumer's loop, once per element of the consumer's output: a phase e^{−iωτ} of the W nodes
broadcast over a (T, W) product had its sine and cosine evaluated T times over, and a closed-form
2 × 2 exponential's complex divisions alike. Measured on El Centro's delayed states (T = 321,
W = 712): a trial gap's states took 8 ms with the envelope's sub-steps in a loop, 11–16 ms with
them written as one sum but the phase and the exponential fused into it, 3–4 ms with both
computed once. An optimization barrier does not stop this (it is removed before fusion); a
product with the identity, a dot, is not fused into its consumers, so its result is kept."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from jaxtyping import Array, Complex

__all__ = ["computed_once"]


def computed_once(x: Complex[Array, "..."]) -> Complex[Array, "..."]:
    """``x`` (complex, finite), equal to it bitwise but for the sign of a zero, as a computed
    array that the consumers read rather than recompute: its real and imaginary parts through a
    product with the 2 × 2 identity (a complex product, or one with a 1 × 1 identity, is
    simplified away; an infinite part would meet a zero of the identity and give NaN)."""
    parts = jnp.stack([jnp.real(x), jnp.imag(x)], -1)
    kept = (jnp.reshape(parts, (-1, 2)) @ jnp.eye(2, dtype=parts.dtype)).reshape(parts.shape)
    return jax.lax.complex(kept[..., 0], kept[..., 1])
