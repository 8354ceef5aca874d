"""The result every integrator returns, in the shape of ``scipy.integrate.solve_ivp``'s."""

from __future__ import annotations

from typing import Any

import equinox as eqx
from jaxtyping import Array, Float, PyTree

__all__ = ["Solution", "SolveError"]


class SolveError(RuntimeError):
    """A solve did not reach its final time; the message says why and where."""


class Solution(eqx.Module):
    """Saved times ``ts``, the state ``ys`` at each (leading axis = time), and counts.

    ``steps``: accepted steps; ``rejected``: rejected steps; ``nfev``: right-hand-side
    evaluations; ``status``: 0 when the final time was reached; ``message``: in words.
    """

    ts: Float[Array, " T"]
    ys: PyTree[Float[Array, " T ..."]]
    steps: int
    rejected: int
    nfev: int
    status: int
    message: str
    method: str
    stats: dict[str, Any] = eqx.field(default_factory=dict)
