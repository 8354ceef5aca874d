"""Integrators for the power balance: adaptive diffrax solves (explicit, Rosenbrock, and the
stiffness-switching default), host solvers (SciPy, SUNDIALS), and the paper's fixed-step scheme.

Each returns a :class:`Solution`; none knows anything about collisions.
"""

from ._solution import Solution as Solution, SolveError as SolveError
from .adaptive import METHODS as METHODS, SOLVERS as SOLVERS, final_state_adaptive as final_state_adaptive
from .adaptive import is_explicit as is_explicit, solve_adaptive as solve_adaptive
from .paper import PaperScheme as PaperScheme, final_state_paper as final_state_paper, solve_paper as solve_paper
from .scipy_ivp import SCIPY_METHODS as SCIPY_METHODS, solve_scipy as solve_scipy
from .cvode import CVODE_METHODS as CVODE_METHODS, solve_cvode as solve_cvode
from ._structure import Sparsity as Sparsity
from .auto import solve_auto as solve_auto
from .rosenbrock import Rodas4 as Rodas4, Rodas5P as Rodas5P
