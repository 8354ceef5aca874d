"""The second-moment model's domain: a second moment must stay positive semi-definite
(``docs/model.md`` § 11.7). The tolerance on it, the message that says where a state left it, and
the checks that refuse such a state; the paper model's state has no such domain."""

from __future__ import annotations

import jax

from solvers._solution import SolveError

__all__ = ["DOMAIN_TOLERANCE", "domain_message", "check_final_domain", "domain_error"]

# The second moment must stay positive semi-definite; a variance below -DOMAIN_TOLERANCE of the
# largest of its kind means the model has left its domain (docs/model.md § 11.7), and the solve
# is refused rather than returned (simulate), or its lane marked (sweep).
DOMAIN_TOLERANCE = 1e-8


def domain_message(model, y, t: float | None) -> str | None:
    """What says that the state ``y`` of the bound second-moment ``model`` (at time ``t``, s) is
    outside its domain, or None where it is inside (to ``DOMAIN_TOLERANCE``)."""
    worst, where = model.negative_variance(y)
    if worst >= -DOMAIN_TOLERANCE:
        return None
    when = "" if t is None else f" at t = {t:.4g} s"
    return (f"the second-moment model left its domain{when}: {where} is negative ({worst:.2g} of the largest); "
            f"its input term is not positive on this scene's band, or a pair sticks (docs/model.md § 11.7)")


def check_final_domain(model, sol) -> None:
    """The final state only: the Lyapunov transient from rest under an input term that is not
    positive can dip below zero early and recover (docs/model.md § 11.7); a final second moment
    that is not positive is not a result."""
    final = jax.tree_util.tree_map(lambda a: a[-1], sol.ys)
    message = domain_message(model, final, float(sol.ts[-1]))
    if message is not None:
        raise SolveError(message, reason="domain")


def domain_error(model, error: SolveError) -> SolveError:
    """The solver's error, with the domain's diagnosis where the state it stopped at is not a
    covariance (then of reason ``"domain"``, which ``input="auto"`` answers with the spectral input)."""
    if error.state is not None:
        message = domain_message(model, error.state, error.t_reached)
        if message is not None:
            return SolveError(f"{error}; {message}", t_reached=error.t_reached, reason="domain")
    return SolveError(str(error), t_reached=error.t_reached, reason=error.reason)
