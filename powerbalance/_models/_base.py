"""The two power-balance models, as objects that carry their own options.

``simulate(scene, model=...)`` takes a name (``"paper"``, ``"moments"``) or one of these objects,
as ``diffrax.diffeqsolve`` takes a solver object with its options; ``model.bind(scene)`` gives the
right-hand side that the solvers integrate. Both bound models share the scene, the work
accumulators (collision, internal, input) and the books; their state variables differ.

Each model object also answers what the analyses (``powerbalance._analysis``) ask of it, so that
they hold no test of its type: its state size, the options and scenes it refuses, the fields its
compiled solve is specialised on, its Jacobian's structure, its regularisation widths, its domain
and the diagnosis of a failed solve.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import Any, ClassVar

import equinox as eqx
import numpy as np

from ._paper import PowerBalance, row_sparsity
from ._moments import CLOSURES, CROSSINGS, IMPACTS, INPUTS, MomentBalance, spectral_node_count
from .._scene import Scene, ValidityWarning, caller_stacklevel
from .._relations._smooth import Regularisation

__all__ = ["AbstractModel", "PaperModel", "MomentModel", "MODELS", "as_model", "FULL_BAND_WARNING"]

# State size of the second-moment model with the full band above which simulate warns that the
# solve will be long (n = 50 holds 2.0e4 values).
FULL_BAND_WARNING = 25_000


class AbstractModel(eqx.Module):
    """A power-balance model's options; :meth:`bind` makes its right-hand side for a scene. The
    other methods answer what ``simulate``, ``sweep``, ``sensitivity`` and ``steady_state`` ask of
    a model; the defaults here are those of a model without a domain, a stationary solve or a
    regularisation."""

    name: ClassVar[str]
    default_solver: ClassVar[str]
    #: whether the state holds a difference phase per pair (``sensitivity(of="phase")``)
    has_phase: ClassVar[bool] = True
    #: whether the state has a domain that a solve can leave, checked on every solve (a second
    #: moment must stay positive semi-definite, ``docs/model.md`` § 11.7)
    has_domain: ClassVar[bool] = False
    #: whether ``steady_state`` solves this model's stationary state (``docs/model.md`` § 11.8)
    has_steady_state: ClassVar[bool] = False

    def bind(self, scene: Scene):
        """The right-hand side of this model on ``scene`` (a bound model)."""
        raise NotImplementedError

    def state_size(self, n: int, breakpoints: int = 0, degrading: bool = False) -> int:
        """Values in this model's state on a row of n (``breakpoints``: the spectrum's;
        ``degrading``: a scene with damage)."""
        raise NotImplementedError

    def config_fields(self) -> dict[str, Any]:
        """The fields of the compiled solve's ``Config`` (``powerbalance._analysis._program``) that
        this model specialises it on: ``model`` (its name) and its static options."""
        raise NotImplementedError

    def widths(self) -> Regularisation | None:
        """The regularisation widths (``docs/model.md`` § 6), or None for a model without any."""
        return None

    def with_widths(self, widths: Regularisation | None) -> "AbstractModel":
        """This model with the regularisation ``widths`` (itself, for a model without any)."""
        return self

    def jacobian_sparsity(self, n: int, degrading: bool = False):
        """The structure (:class:`solvers.Sparsity`) of the Jacobian of this model's rates on a row
        of n, which the Rosenbrock methods colour, or None: they take it dense."""
        return None

    def check_options(self, solver: str, energy0: Any, phase0: Any, width_check: bool | None) -> None:
        """Refuse, with a one-line error naming it, an option of ``simulate`` (the solver's name,
        the initial state, the width check) that this model does not take."""

    def check_scene(self, scene: Scene) -> None:
        """Refuse, naming the field, a scene this model cannot solve."""

    def warn_cost(self, n: int) -> None:
        """Warn (a :class:`ValidityWarning`) before a solve on a row of n that will be long."""

    def attempts(self) -> tuple["AbstractModel", ...]:
        """The models ``simulate`` solves in turn, the next one where the previous one's solve left
        the domain (a :class:`SolveError` of reason ``"domain"``): this model alone by default."""
        return (self,)

    def for_scheme(self) -> "AbstractModel":
        """The model that the paper's fixed-step scheme (``solver="paper"``,
        :class:`solvers.PaperScheme`) steps; refused by a model that is not the paper's."""
        raise ValueError(f"solver: 'paper' is the paper model's own fixed-step scheme, not a solver of model={self.name!r}")

    def diagnose(self, model, error, method: str):
        """The :class:`SolveError` that ``simulate`` raises where the adaptive ``method`` failed with
        ``error`` on the bound ``model``: the solver's message with what this model can say of it."""
        from solvers._solution import SolveError

        return SolveError(str(error))

    def check_domain(self, model, sol) -> None:
        """Refuse (a :class:`SolveError` of reason ``"domain"``) a solution ``sol`` of the bound
        ``model`` outside this model's domain; nothing for a model without one."""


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

    def state_size(self, n: int, breakpoints: int = 0, degrading: bool = False) -> int:
        """5n − 2 (n energies, n − 1 phases, the work accumulators); ``degrading``: n more, the
        released work (``docs/model.md`` § 14)."""
        return 5 * n - 2 + (n if degrading else 0)

    def config_fields(self) -> dict[str, Any]:
        return {"model": "paper", "phase_drift": float(self.phase_drift)}

    def widths(self) -> Regularisation:
        return self.regularisation

    def with_widths(self, widths: Regularisation) -> "PaperModel":
        return PaperModel(widths, self.phase_drift)

    def jacobian_sparsity(self, n: int, degrading: bool = False):
        """Banded along the row (:meth:`PowerBalance.jacobian_sparsity`), built once per row length."""
        return row_sparsity(n, degrading)

    def for_scheme(self) -> "PaperModel":
        """This model with the drift factor f = 1 of eq. (33): the scheme applies its own f
        (``PaperScheme.phase_drift``) in eq. (65) (``docs/model.md`` § 8)."""
        return PaperModel(self.regularisation)

    def diagnose(self, model: PowerBalance, error, method: str):
        """The solver's error, and where it ran out of steps which pair's phase held it up
        (``docs/model.md`` § 8)."""
        from solvers._solution import SolveError

        from ._diagnosis import stiff_phase_diagnosis

        return SolveError(stiff_phase_diagnosis(model, error, method))


class MomentModel(AbstractModel):
    """The second-moment model: the covariance of the row's base-relative motion, drained by
    impacts at Rice's rate (``docs/model.md`` § 11). ``bandwidth``: the neighbour blocks kept
    (``None``: all, the full covariance). ``closure``: the distribution of each pair's relative
    displacement behind the impact rate, ``"truncated"`` (default: a Gaussian cut at the gap, the
    invariant measure of an elastic impact oscillator), ``"soft"`` (the Gibbs density of the pair's
    own springs and its contact spring, exact for an undamped contact of any stiffness, the cut
    Gaussian in the rigid limit: counts the direct contacts from their own moments within
    0.79–1.23 where the cut Gaussian counts 1.20–2.82, but as a model it is closer on the held-out
    rows and further on the validation set, § 11.3) or ``"gaussian"`` (uncut); the validation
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
    Kelvin–Voigt contact, a constant restitution), ``"restoring"`` (speed by speed, the loss of a
    contact of finite duration while the pair's own springs pull it out, § 11.3: closer per
    contact on the reference and per pair on the validation set, not on the presets and the
    earthquake-like scenes) or ``"contact"`` (the restoring law's loss, and a kick of the contact
    force's impulse only, the springs' share of the rebound left to the free row: closer than the
    default on the validation set, the held-out rows and in the worst pair, § 11.3); measured in
    ``benchmarks/results/moments_inputs.json``. ``crossing``: which of the pairs at the gap are
    arriving, ``"symmetric"`` (the default: the Gaussian conditional speed, half of them at zero
    conditional mean) or ``"departing"`` (a departure leaves at εV and so spends 1/ε as long at the
    gap as its arrival: counts the direct contacts from their own moments within 0.89–1.08 with
    the restoring loss on the reference's pairs and the pairs alone, where the symmetric rule
    counts 1.20–1.36, but as a model it is not closer, § 11.3)."""

    bandwidth: int | None = eqx.field(static=True, default=None)
    closure: str = eqx.field(static=True, default="truncated")
    input: str = eqx.field(static=True, default="auto")
    impact: str = eqx.field(static=True, default="free")
    crossing: str = eqx.field(static=True, default="symmetric")
    name: ClassVar[str] = "moments"
    default_solver: ClassVar[str] = "tsit5"
    has_phase: ClassVar[bool] = False
    has_domain: ClassVar[bool] = True
    has_steady_state: ClassVar[bool] = True

    def __check_init__(self):
        b = self.bandwidth
        if b is not None and (isinstance(b, bool) or not isinstance(b, int) or b < 1):
            raise ValueError(f"bandwidth: expected None or an integer >= 1, got {b!r}")
        if self.closure not in CLOSURES:
            raise ValueError(f"closure: expected one of {', '.join(repr(c) for c in CLOSURES)}, got {self.closure!r}")
        if self.impact not in IMPACTS:
            raise ValueError(f"impact: expected one of {', '.join(repr(c) for c in IMPACTS)}, got {self.impact!r}")
        if self.crossing not in CROSSINGS:
            raise ValueError(f"crossing: expected one of {', '.join(repr(c) for c in CROSSINGS)}, got {self.crossing!r}")
        if self.input not in INPUTS + ("auto",):
            raise ValueError(f"input: expected one of {', '.join(repr(c) for c in INPUTS + ('auto',))}, got {self.input!r}")

    def bind(self, scene: Scene) -> MomentBalance:
        return MomentBalance(scene, self.bandwidth, closure=self.closure,
                            input="equivalent" if self.input == "auto" else self.input, impact=self.impact,
                            crossing=self.crossing)

    def state_size(self, n: int, breakpoints: int = 0, degrading: bool = False) -> int:
        """4n(2b + 1) band entries, 2n means and 3n − 1 accumulators, and with the spectral input 4n
        values per node (``breakpoints``: the spectrum's, which add panels); ``degrading``: n more,
        the potential work (``docs/model.md`` § 14.2)."""
        b = n - 1 if self.bandwidth is None else min(self.bandwidth, n - 1)
        cross = 4 * n * spectral_node_count(n, breakpoints) if self.input == "spectral" else 0
        return 4 * n * (2 * b + 1) + 5 * n - 1 + cross + (n if degrading else 0)

    def config_fields(self) -> dict[str, Any]:
        return {"model": "moments", "bandwidth": self.bandwidth, "closure": self.closure,
                "input": "equivalent" if self.input == "auto" else self.input, "impact": self.impact,
                "crossing": self.crossing}

    def check_options(self, solver: str, energy0: Any, phase0: Any, width_check: bool | None) -> None:
        """The second-moment model starts at rest, has no fixed-step scheme and no phase width."""
        if energy0 is not None or phase0 is not None:
            raise ValueError(f"{'energy0' if energy0 is not None else 'phase0'}: the second-moment model starts at rest (its state is a covariance); not an option of model='moments'")
        if solver == "paper":
            self.for_scheme()
        if width_check:
            raise ValueError("width_check: the phase width is the paper model's; the second-moment model has none")

    def check_scene(self, scene: Scene) -> None:
        """Every oscillator damped: the input term comes from the stationary covariance of the row
        without contacts (``docs/model.md`` § 11.2)."""
        if np.any(np.asarray(scene.loss_factor) <= 0):
            undamped = [int(r) + 1 for r in np.flatnonzero(np.asarray(scene.loss_factor) <= 0)]
            raise ValueError(f"loss_factor: the second-moment model needs every oscillator damped (its input term comes from "
                             f"the stationary covariance of the row without contacts, which an undamped oscillator does not have); "
                             f"loss_factor is 0 for oscillator(s) {', '.join(map(str, undamped))}; use model='paper' or give them damping")

    def warn_cost(self, n: int) -> None:
        """The full band past :data:`FULL_BAND_WARNING` values: rates at ~n³ a step (``docs/model.md`` § 11.6)."""
        if self.bandwidth is None and self.state_size(n) > FULL_BAND_WARNING:
            warnings.warn(
                f"model: the second-moment model with the full band (bandwidth=None) on n = {n} carries "
                f"{self.state_size(n):.3g} values and its rates cost ~n^3 per step, minutes or more without a progress "
                f"report; pb.MomentModel(bandwidth=3) keeps the neighbours that matter (docs/model.md § 11.6)",
                ValidityWarning, stacklevel=caller_stacklevel())

    def attempts(self) -> tuple["MomentModel", ...]:
        """``input="auto"``: the equivalent input, then the exact spectral input where the
        equivalent input's final state is outside the domain (``docs/model.md`` § 11.7)."""
        if self.input == "auto":
            return (dataclasses.replace(self, input="equivalent"), dataclasses.replace(self, input="spectral"))
        return (self,)

    def diagnose(self, model: MomentBalance, error, method: str):
        """The solver's error, with the domain's diagnosis where the state it stopped at is not a
        covariance (:func:`._domain.domain_error`)."""
        from ._domain import domain_error

        return domain_error(model, error)

    def check_domain(self, model: MomentBalance, sol) -> None:
        """The final state in the domain (:func:`._domain.check_final_domain`)."""
        from ._domain import check_final_domain

        check_final_domain(model, sol)


MODELS = {"paper": PaperModel, "moments": MomentModel}


def as_model(model: str | AbstractModel, regularisation: Regularisation | None = None) -> AbstractModel:
    """The model object of ``model`` (a name of :data:`MODELS` or an object); ``regularisation``
    (a keyword of ``sensitivity``; ``simulate`` takes the widths on the model object only) sets the
    paper model's widths."""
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
