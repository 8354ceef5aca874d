"""Rosenbrock (linearly implicit Runge–Kutta) methods as diffrax solvers: Rodas5P and Rodas4.

A Rosenbrock step solves no nonlinear equation: each stage is one linear solve with the same
matrix σI − J, σ = 1/(hγ), J = ∂f/∂y at the start of the step (Hairer & Wanner, *Solving ODEs
II*, §IV.7, in the form with the transformed stage increments uᵢ):

    (σI − J) uᵢ = f(t₀ + cᵢh, y₀ + Σⱼ aᵢⱼuⱼ) + dᵢ h ∂f/∂t + Σⱼ (Cᵢⱼ/h) uⱼ,   i = 1 … s
    y₁ = y₀ + Σᵢ bᵢuᵢ,      error estimate Σᵢ b̃ᵢuᵢ

Both methods are stiffly accurate and L-stable, so a fast mode relaxing at rate 10⁴ costs
no more steps than a slow one. Dense output is the methods' own: y(t₀ + θh) =
(1 − θ)y₀ + θ(y₁ + (1 − θ)(k₁ + θ(k₂ + θk₃))), kⱼ = Σᵢ Hⱼᵢuᵢ.

J is built and factorised through the structure the right-hand side declares
(:class:`solvers._structure.Sparsity`): passive components (work accumulators) stay out of the
factorisation and keep the linear invariants exact; a sparse coupling costs one forward-mode
product per colour of its columns, and a banded one is factorised in time linear in its size.

Tableaus: Rodas4 from Hairer & Wanner (1996); Rodas5P from G. Steinebach, "Construction of
Rosenbrock–Wanner method Rodas5P and numerical benchmarks within the Julia Differential Equations
package", BIT Numer. Math. 63, 27 (2023).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import diffrax
import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from diffrax._local_interpolation import AbstractLocalInterpolation
from diffrax._misc import linear_rescale
from jaxtyping import Array, Float

from ._structure import Factorisation, Sparsity, linearise

__all__ = ["RosenbrockTableau", "Rodas4", "Rodas5P", "RosenbrockInterpolation", "AbstractRosenbrock"]


@dataclasses.dataclass(frozen=True)
class RosenbrockTableau:
    """Coefficients in the transformed form (``a``, ``C`` strictly lower triangular, s × s)."""

    a: np.ndarray
    C: np.ndarray
    gamma: float
    c: np.ndarray
    d: np.ndarray
    H: np.ndarray  # dense-output rows
    order: int

    @property
    def stages(self) -> int:
        return self.a.shape[0]

    @property
    def b(self) -> np.ndarray:
        """Stiffly accurate: y₁ is the last stage's argument plus its increment."""
        return np.append(self.a[-1, :-1], 1.0)



def _lower(rows: list[list[float]]) -> np.ndarray:
    s = len(rows)
    m = np.zeros((s, s))
    for i, row in enumerate(rows):
        m[i, : len(row)] = row
    return m


RODAS4 = RosenbrockTableau(
    a=_lower([
        [],
        [1.544],
        [0.9466785280815826, 0.2557011698983284],
        [3.314825187068521, 2.896124015972201, 0.9986419139977817],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895],
        [1.221224509226641, 6.019134481288629, 12.53708332932087, -0.687886036105895, 1.0],
    ]),
    C=_lower([
        [],
        [-5.6688],
        [-2.430093356833875, -0.2063599157091915],
        [-0.1073529058151375, -9.594562251023355, -20.47028614809616],
        [7.496443313967647, -10.24680431464352, -33.99990352819905, 11.7089089320616],
        [8.083246795921522, -7.981132988064893, -31.52159432874371, 16.31930543123136, -6.058818238834054],
    ]),
    gamma=0.25,
    c=np.array([0.0, 0.386, 0.21, 0.63, 1.0, 1.0]),
    d=np.array([0.25, -0.1043, 0.1035, -0.0362, 0.0, 0.0]),
    H=np.array([
        [10.12623508344586, -7.487995877610167, -34.80091861555747, -7.992771707568823, 1.025137723295662, 0.0],
        [-0.6762803392801253, 6.087714651680015, 16.43084320892478, 24.76722511418386, -6.594389125716872, 0.0],
    ]),
    order=4,
)

_R5P_LAST = [-7.502846399306121, 2.561846144803919, -11.627539656261098, -0.18268767659942256, 0.030198172008377946]
RODAS5P = RosenbrockTableau(
    a=_lower([
        [],
        [3.0],
        [2.849394379747939, 0.45842242204463923],
        [-6.954028509809101, 2.489845061869568, -10.358996098473584],
        [2.8029986275628964, 0.5072464736228206, -0.3988312541770524, -0.04721187230404641],
        _R5P_LAST,
        _R5P_LAST + [1.0],
        _R5P_LAST + [1.0, 1.0],
    ]),
    C=_lower([
        [],
        [-14.155112264123755],
        [-17.97296035885952, -2.859693295451294],
        [147.12150275711716, -1.41221402718213, 71.68940251302358],
        [165.43517024871676, -0.4592823456491126, 42.90938336958603, -5.961986721573306],
        [24.854864614690072, -3.0009227002832186, 47.4931110020768, 5.5814197821558125, -0.6610691825249471],
        [30.91273214028599, -3.1208243349937974, 77.79954646070892, 34.28646028294783, -19.097331116725623,
         -28.087943162872662],
        [37.80277123390563, -3.2571969029072276, 112.26918849496327, 66.9347231244047, -40.06618937091002,
         -54.66780262877968, -9.48861652309627],
    ]),
    gamma=0.21193756319429014,
    c=np.array([0.0, 0.6358126895828704, 0.4095798393397535, 0.9769306725060716, 0.4288403609558664, 1.0, 1.0, 1.0]),
    d=np.array([0.21193756319429014, -0.42387512638858027, -0.3384627126235924, 1.8046452872882734,
                2.325825639765069, 0.0, 0.0, 0.0]),
    H=np.array([
        [25.948786856663858, -2.5579724845846235, 10.433815404888879, -2.3679251022685204, 0.524948541321073,
         1.1241088310450404, 0.4272876194431874, -0.17202221070155493],
        [-9.91568850695171, -0.9689944594115154, 3.0438037242978453, -24.495224566215796, 20.176138334709044,
         15.98066361424651, -6.789040303419874, -6.710236069923372],
        [11.419903575922262, 2.8879645146136994, 72.92137995996029, 80.12511834622643, -52.072871366152654,
         -59.78993625266729, -0.15582684282751913, 4.883087185713722],
    ]),
    order=5,
)


class RosenbrockInterpolation(AbstractLocalInterpolation):
    """The Rodas dense output, (1 − θ)y₀ + θ(y₁ + (1 − θ)(k₁ + θ(k₂ + θ(k₃ …))))."""

    t0: Float[Array, ""]
    t1: Float[Array, ""]
    y0: Float[Array, " N"]
    y1: Float[Array, " N"]
    k: Float[Array, "m N"]

    def evaluate(self, t0, t1=None, left: bool = True):
        del left
        if t1 is not None:
            return self.evaluate(t1) - self.evaluate(t0)
        th = linear_rescale(self.t0, t0, self.t1)
        inner = self.k[-1]
        for j in range(self.k.shape[0] - 2, -1, -1):
            inner = self.k[j] + th * inner
        return (1 - th) * self.y0 + th * (self.y1 + (1 - th) * inner)


class AbstractRosenbrock(diffrax.AbstractAdaptiveSolver):
    """A Rosenbrock method on a flat state vector.

    ``sparsity``: which state components each rate depends on (default: dense); see
    :mod:`solvers._structure`.
    """

    tableau: ClassVar[RosenbrockTableau]
    sparsity: Sparsity | None = eqx.field(static=True, default=None)

    term_structure: ClassVar = diffrax.AbstractTerm
    interpolation_cls: ClassVar = RosenbrockInterpolation

    def order(self, terms) -> int:
        return self.tableau.order

    def init(self, terms, t0, t1, y0, args):
        return None

    def func(self, terms, t0, y0, args):
        return terms.vf(t0, y0, args)

    def step(self, terms, t0, t1, y0, args, solver_state, made_jump):
        del solver_state, made_jump
        y1, y_error, dense_info, _ = rosenbrock_step(self.tableau, self.sparsity, terms, t0, t1, y0, args)
        return y1, y_error, dense_info, None, diffrax.RESULTS.successful


def rosenbrock_step(tab: RosenbrockTableau, sparsity: Sparsity | None, terms, t0, t1, y0, args, spectral_radius: bool = False):
    """One step of ``tab`` from (t0, y0) to t1: the new state, the error estimate, the dense
    information of :class:`RosenbrockInterpolation` and, if ``spectral_radius``, an estimate of
    the largest |eigenvalue| of ∂f/∂y at y0 (else 0)."""
    if jnp.ndim(y0) != 1:
        raise ValueError("Rosenbrock solvers integrate a flat state vector (ravel the state first)")
    sp = Sparsity.dense(y0.shape[0]) if sparsity is None else sparsity
    if sp.size != y0.shape[0]:
        raise ValueError(f"sparsity: a pattern of size {sp.size} for a state of size {y0.shape[0]}")
    h = t1 - t0
    lin = linearise(lambda y: terms.vf(t0, y, args), y0, sp)
    _, dfdt = jax.jvp(lambda t: terms.vf(t, y0, args), (t0,), (jnp.ones_like(t0),))
    fac = Factorisation(lin, 1.0 / (h * tab.gamma))
    s = tab.stages
    us = jnp.zeros((s, y0.shape[0]), y0.dtype)
    a = jnp.asarray(tab.a, y0.dtype)
    c_over_h = jnp.asarray(tab.C, y0.dtype) / h
    fi = lin.f0
    for i in range(s):
        if i > 0 and not (i > 1 and tab.c[i] == tab.c[i - 1] and np.array_equal(tab.a[i], tab.a[i - 1])):
            fi = terms.vf(t0 + tab.c[i] * h, y0 + a[i, :i] @ us[:i], args)
        rhs = fi
        if tab.d[i] != 0:
            rhs = rhs + (tab.d[i] * h) * dfdt
        if i > 0:
            rhs = rhs + c_over_h[i, :i] @ us[:i]
        us = us.at[i].set(fac.solve(rhs))
    y1 = y0 + jnp.asarray(tab.b, y0.dtype) @ us
    y_error = us[-1]  # b_error = e_s: the embedded solution is the last stage's argument
    k = jnp.asarray(tab.H, y0.dtype) @ us
    rho = lin.spectral_radius() if spectral_radius else jnp.zeros((), y0.dtype)
    return y1, y_error, dict(y0=y0, y1=y1, k=k), rho


class Rodas5P(AbstractRosenbrock):
    """Rodas5P (Steinebach 2023): order 5, embedded order 4, 8 stages, L-stable, stiffly
    accurate, dense output of order 4."""

    tableau: ClassVar[RosenbrockTableau] = RODAS5P


class Rodas4(AbstractRosenbrock):
    """Rodas4 (Hairer & Wanner 1996): order 4, embedded order 3, 6 stages, L-stable, stiffly
    accurate, dense output of order 3."""

    tableau: ClassVar[RosenbrockTableau] = RODAS4
