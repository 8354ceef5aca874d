"""Integrators for the power balance: an adaptive diffrax solve and the paper's fixed-step scheme.

Each returns a :class:`Solution`; none knows anything about collisions.
"""

from ._solution import Solution as Solution, SolveError as SolveError
from .adaptive import SOLVERS as SOLVERS, solve_adaptive as solve_adaptive
from .paper import solve_paper as solve_paper
