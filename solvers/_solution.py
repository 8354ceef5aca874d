"""The result every integrator returns, in the shape of ``scipy.integrate.solve_ivp``'s."""

from __future__ import annotations

from typing import Any

import equinox as eqx
from jaxtyping import Array, Float, PyTree

__all__ = ["Solution", "SolveError", "check_tolerances"]


class SolveError(RuntimeError):
    """A solve did not reach its final time; the message says why and where. ``t_reached`` and
    ``state`` (the state there), where the solver reports them, let a caller say more (which part
    of the problem held it up); ``reason`` is the solver's own word for why it stopped."""

    def __init__(self, message: str, *, t_reached: float | None = None, state: Any = None, reason: str | None = None):
        super().__init__(message)
        self.t_reached = t_reached
        self.state = state
        self.reason = reason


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


def check_tolerances(rtol: float, atol: float) -> None:
    """A ValueError naming ``rtol`` or ``atol`` unless both are finite and positive."""
    import numpy as np

    for name, value in (("rtol", rtol), ("atol", atol)):
        if not (np.isfinite(value) and value > 0):
            raise ValueError(f"{name}: must be > 0 and finite, got {value!r}")
