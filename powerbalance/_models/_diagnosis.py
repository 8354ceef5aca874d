"""Why an adaptive solve of the paper model ran out of steps: which pair's difference phase held
it up, and what to do (``docs/model.md`` § 8: a pinned phase relaxes at a rate ∝ 1/phase_width,
which sets the step of an explicit method)."""

from __future__ import annotations

import numpy as np

from solvers._solution import SolveError

__all__ = ["stiff_phase_diagnosis"]


def stiff_phase_diagnosis(model, error: SolveError, method: str) -> str:
    """The solver's message, and, where the solve ran out of steps, which pair's phase held it
    up (the largest relaxation rate at the state reached) and what to do. ``model``: the bound
    paper model (:class:`PowerBalance`); ``method``: the adaptive method's name."""
    from solvers.adaptive import is_explicit

    message = str(error)
    if error.state is None or error.reason != "max_steps" or model.scene.n < 2:
        return message
    rate = np.asarray(model.phase_relaxation_rate(error.state))
    if not np.all(np.isfinite(rate)):
        return message
    r = int(np.argmax(rate))
    omega = float(np.max(np.asarray(model.omega)))
    if rate[r] < 100 * omega:
        return message + "; no phase is stiff there: raise max_steps"
    where = f"the phase of pair {r + 1}-{r + 2} is stiff at t = {error.t_reached:.4g} s (it relaxes at {rate[r]:.3g} /s"
    if is_explicit(method):
        return message + f"; {where}, an explicit step is stable only below {3.5 / rate[r]:.2g} s): use solver='auto' (the default) or 'rodas5p'"
    return message + f"; {where}): raise max_steps, or widen Regularisation.phase_width"
