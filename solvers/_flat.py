"""The right-hand side of a pytree state, on one flat vector."""

from __future__ import annotations

from typing import Any, Callable

import jax
from jax.flatten_util import ravel_pytree
from jaxtyping import Array, Float, PyTree

__all__ = ["flat_field"]


def flat_field(
    vector_field: Callable[[Any, PyTree, Any], PyTree], unravel: Callable[[Float[Array, " D"]], PyTree]
) -> Callable[[Any, Float[Array, " D"], Any], Float[Array, " D"]]:
    """``vector_field(t, y, args)`` on the flat vector of ``y`` (``unravel`` from
    ``jax.flatten_util.ravel_pytree``): the Runge–Kutta stage combinations then act on one array,
    not on every leaf of the state. Same arithmetic, same steps (diffrax's RMS norm spans all
    leaves either way); measured 1.8x faster on a 50-oscillator row."""

    def field(t, y, args):
        return ravel_pytree(vector_field(t, unravel(y), args))[0]

    # Jitted, so that the dozens of places a solve evaluates it (every stage of both methods of
    # solver="auto", the Jacobian's products, the stiffness probe) trace it once: tracing the
    # paper model's rates took 0.14 s each time, 38 times in one solve, 5 of its 11 s of tracing.
    # The compiled program is the same (XLA inlines the call).
    return jax.jit(field)
