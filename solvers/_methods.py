"""The adaptive methods by name, and what a step of each costs, without importing diffrax.

A caller that only checks a method's name or counts a finished solve's right-hand-side
evaluations (a solve served from disk, ``powerbalance._analysis._exported``) need not import
diffrax (0.4–0.7 s of a new process). :mod:`solvers.adaptive` builds its solver classes from
this table, and ``tests/test_solvers.py`` checks the table against diffrax's own tableaux.
"""

from __future__ import annotations

from typing import Any, Callable

__all__ = ["METHODS", "TABLE", "evaluations", "is_explicit"]

# name: (class, in diffrax or solvers.rosenbrock; explicit Runge–Kutta; right-hand-side
# evaluations per attempted step, FSAL counted once (the implicit diffrax methods: per stage,
# their own iterations aside); Rosenbrock: stages, the Jacobian's products apart)
TABLE: dict[str, tuple[str, bool, int]] = {
    "bosh3": ("Bosh3", True, 3),
    "dopri5": ("Dopri5", True, 6),
    "dopri8": ("Dopri8", True, 13),
    "heun": ("Heun", True, 2),
    "impliciteuler": ("ImplicitEuler", False, 1),
    "kvaerno3": ("Kvaerno3", False, 3),
    "kvaerno4": ("Kvaerno4", False, 4),
    "kvaerno5": ("Kvaerno5", False, 6),
    "midpoint": ("Midpoint", True, 2),
    "ralston": ("Ralston", True, 2),
    "reversibleheun": ("ReversibleHeun", True, 1),
    "tsit5": ("Tsit5", True, 6),
    "rodas5p": ("Rodas5P", False, 8),
    "rodas4": ("Rodas4", False, 6),
}
ROSENBROCK = ("rodas5p", "rodas4")

# Every adaptive method by name: the diffrax and Rosenbrock solvers, and "auto", which switches
# between Tsit5 and Rodas5P as the problem stiffens and relaxes (:mod:`solvers.auto`).
METHODS: tuple[str, ...] = ("auto", *TABLE)


def is_explicit(method: str) -> bool:
    """Whether ``method`` (a name of :data:`METHODS`, or any other) is an explicit Runge–Kutta
    method, whose step is bounded by the fastest mode's stability rather than by accuracy."""
    entry = TABLE.get(method)
    return entry is not None and entry[1]


def evaluations(method: str, stats: dict, sparsity: Any, size: int) -> int:
    """Right-hand-side evaluations of a solve of a state of ``size`` components, a Jacobian
    counted as its forward-mode products (one per colour of ``sparsity``, one per component
    without it; a stiffness probe of ``auto`` as one evaluation). ``sparsity``: a
    :class:`solvers.Sparsity`, ``None``, or a function returning either, called only where a
    Jacobian was formed (building a pattern costs SciPy's import)."""

    def implicit(name: str) -> int:
        pattern = sparsity() if isinstance(sparsity, Callable) else sparsity
        return TABLE[name][2] + (pattern.n_colours if pattern is not None else size)

    if method == "auto":
        stiff = stats["num_stiff_attempted"]
        explicit_steps = stats["num_steps"] - stiff
        return explicit_steps * (TABLE["tsit5"][2] + 1) + (stiff * implicit("rodas5p") if stiff else 0) + 2
    if method in ROSENBROCK:
        return stats["num_steps"] * implicit(method)
    return stats["num_steps"] * TABLE[method][2] + 1
