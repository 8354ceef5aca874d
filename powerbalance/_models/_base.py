"""The two power-balance models, as objects that carry their own options.

``simulate(scene, model=...)`` takes a name (``"paper"``, ``"moments"``) or one of these objects,
as ``diffrax.diffeqsolve`` takes a solver object with its options; ``model.bind(scene)`` gives the
right-hand side that the solvers integrate. Both bound models share the scene, the work
accumulators (collision, internal, input) and the books; their state variables differ.
"""

from __future__ import annotations

from typing import ClassVar

import equinox as eqx

from ._paper import PowerBalance
from ._moments import CLOSURES, IMPACTS, INPUTS, MomentBalance
from .._scene import Scene
from .._relations._smooth import Regularisation

__all__ = ["AbstractModel", "PaperModel", "MomentModel", "MODELS", "as_model"]


class AbstractModel(eqx.Module):
    """A power-balance model's options; :meth:`bind` makes its right-hand side for a scene."""

    name: ClassVar[str]
    default_solver: ClassVar[str]

    def bind(self, scene: Scene):
        raise NotImplementedError


class PaperModel(AbstractModel):
    """The paper's model: one cycle-averaged energy per oscillator and one difference phase per
    pair (``docs/model.md`` §§ 2–8). ``regularisation``: its widths; ``phase_drift``: the factor on
    ω̂ in the phase drift (1 as eq. 33; 2 as printed in eqs. 64–65)."""

    regularisation: Regularisation = Regularisation()
    phase_drift: float = eqx.field(static=True, default=1.0)
    name: ClassVar[str] = "paper"
    default_solver: ClassVar[str] = "auto"

    def bind(self, scene: Scene) -> PowerBalance:
        return PowerBalance(scene, self.regularisation, phase_drift=float(self.phase_drift))


class MomentModel(AbstractModel):
    """The second-moment model: the covariance of the row's base-relative motion, drained by
    impacts at Rice's rate (``docs/model.md`` § 11). ``bandwidth``: the neighbour blocks kept
    (``None``: all, the full covariance). ``closure``: the distribution of each pair's relative
    displacement behind the impact rate, ``"truncated"`` (default: a Gaussian cut at the gap, the
    invariant measure of an elastic impact oscillator) or ``"gaussian"`` (uncut); the validation
    benchmark measured the typical per-pair factor 1.40 against 1.72 (``docs/model.md`` § 11.5).
    ``input``: how the base motion drives the moments (``docs/model.md`` § 11.7):
    ``"equivalent"`` (the constant input term that makes the contact-free stationary covariance
    the fixed point: cheap, but indefinite, so that on scenes whose band misses a resonance the
    transient from rest leaves the domain), ``"spectral"`` (the cross-moments of the state with the
    input's spectral components: the exact response to the coloured, delayed, modulated input,
    positive by construction, at 10–40× the cost) or ``"auto"`` (the default: ``"equivalent"``,
    and in :func:`powerbalance.simulate` ``"spectral"`` where the equivalent input's final state is
    outside the domain, which it refused before; ``result.model.input`` says which ran).
    ``impact``: the loss per impact, ``"free"`` (the default: the free two-mass impact on the
    Kelvin–Voigt contact, a constant restitution) or ``"restoring"`` (speed by speed, the loss of a
    contact of finite duration while the pair's own springs pull it out, § 11.3: closer per
    contact on the reference and per pair on the validation set, not on the presets and the
    earthquake-like scenes; measured in ``benchmarks/results/moments_inputs.json``)."""

    bandwidth: int | None = eqx.field(static=True, default=None)
    closure: str = eqx.field(static=True, default="truncated")
    input: str = eqx.field(static=True, default="auto")
    impact: str = eqx.field(static=True, default="free")
    name: ClassVar[str] = "moments"
    default_solver: ClassVar[str] = "tsit5"

    def __check_init__(self):
        b = self.bandwidth
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or b < 1):
            raise ValueError(f"bandwidth: expected None or an integer >= 1, got {b!r}")
        if self.closure not in CLOSURES:
            raise ValueError(f"closure: expected one of {', '.join(repr(c) for c in CLOSURES)}, got {self.closure!r}")
        if self.impact not in IMPACTS:
            raise ValueError(f"impact: expected one of {', '.join(repr(c) for c in IMPACTS)}, got {self.impact!r}")
        if self.input not in INPUTS + ("auto",):
            raise ValueError(f"input: expected one of {', '.join(repr(c) for c in INPUTS + ('auto',))}, got {self.input!r}")

    def bind(self, scene: Scene) -> MomentBalance:
        return MomentBalance(scene, self.bandwidth, closure=self.closure,
                            input="equivalent" if self.input == "auto" else self.input, impact=self.impact)


MODELS = {"paper": PaperModel, "moments": MomentModel}


def as_model(model: str | AbstractModel, regularisation: Regularisation | None = None) -> AbstractModel:
    """The model object of ``model`` (a name of :data:`MODELS` or an object); ``regularisation``
    (the former keyword of ``simulate``) sets the paper model's widths."""
    if isinstance(model, str):
        if model not in MODELS:
            raise ValueError(f"model: unknown {model!r}; choose one of {', '.join(repr(m) for m in MODELS)} or a model object")
        if regularisation is not None:
            if model != "paper":
                raise ValueError(f"regularisation: an option of the paper model, not of model={model!r}")
            return PaperModel(regularisation)
        return MODELS[model]()
    if not isinstance(model, AbstractModel):
        raise TypeError(f"model: expected a name or a powerbalance model object (PaperModel, MomentModel), got {type(model).__name__}")
    if regularisation is not None:
        raise ValueError("regularisation: give the widths on the model object (PaperModel(regularisation=...)), not both")
    return model
