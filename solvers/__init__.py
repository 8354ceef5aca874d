"""Integrators for the power balance: adaptive diffrax solves (explicit, Rosenbrock, and the
stiffness-switching default), host solvers (SciPy, SUNDIALS), and the paper's fixed-step scheme.

Each returns a :class:`Solution`; none knows anything about collisions. The names below are
imported from their modules at first use (PEP 562): a caller of the paper scheme does not pay
for diffrax, nor one of diffrax for SciPy.
"""

import importlib as _importlib

_PUBLIC = {
    "Solution": "._solution",
    "SolveError": "._solution",
    "METHODS": "._methods",
    "SOLVERS": ".adaptive",
    "final_state_adaptive": ".adaptive",
    "is_explicit": "._methods",
    "solve_adaptive": ".adaptive",
    "PaperScheme": ".paper",
    "final_state_paper": ".paper",
    "solve_paper": ".paper",
    "SCIPY_METHODS": ".scipy_ivp",
    "solve_scipy": ".scipy_ivp",
    "CVODE_METHODS": ".cvode",
    "solve_cvode": ".cvode",
    "Sparsity": "._structure",
    "solve_auto": ".auto",
    "PseudoTransient": ".steady",
    "SteadyStats": ".steady",
    "solve_steady": ".steady",
    "Rodas4": ".rosenbrock",
    "Rodas5P": ".rosenbrock",
}

__all__ = sorted(_PUBLIC)


def __getattr__(name: str):
    try:
        module = _PUBLIC[name]
    except KeyError:
        raise AttributeError(f"module 'solvers' has no attribute {name!r}") from None
    value = getattr(_importlib.import_module(module, __name__), name)
    globals()[name] = value
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_PUBLIC))
