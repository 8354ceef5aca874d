"""powerbalance: where the energy goes when a row of buildings pounds together.

A collision-averaged power balance (one oscillator per building; the oscillator energies and the
difference phases of neighbouring pairs as the only dynamic variables), after "Energy dissipation
prediction in a line of colliding oscillators" (``model="paper"``, the default), and a second
model, the row's second moment drained by impacts (``model="moments"``), much closer to direct
time histories (``docs/model.md`` § 11.5). Equations: ``docs/model.md``.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._relations import _collision as collision  # noqa: E402
from ._relations import _energy as energy  # noqa: E402
from ._relations import _oscillator as oscillator  # noqa: E402
from ._relations import _pair as pair  # noqa: E402
from ._models._paper import PairTerms as PairTerms, PowerBalance as PowerBalance, State as State  # noqa: E402
from ._io import load_scene as load_scene, parse_scene as parse_scene, preset as preset  # noqa: E402
from ._io import preset_names as preset_names  # noqa: E402
from ._result import Result as Result  # noqa: E402
from ._scene import Scene as Scene, ValidityWarning as ValidityWarning  # noqa: E402
from ._analysis._simulate import DEFAULT_SOLVER as DEFAULT_SOLVER, WIDTH_TOLERANCE as WIDTH_TOLERANCE, simulate as simulate  # noqa: E402
from ._analysis._simulate import step_budget as step_budget  # noqa: E402
from ._analysis._sweep import sweep as sweep  # noqa: E402
from ._analysis._sensitivity import Sensitivity as Sensitivity, sensitivity as sensitivity  # noqa: E402
from ._analysis._design import Design as Design, design as design  # noqa: E402
from ._cases import HardCase as HardCase, hard_cases as hard_cases  # noqa: E402
from ._random import RANGES as RANGES, random_case as random_case, random_scene as random_scene  # noqa: E402
from ._random import VALIDATION_RANGES as VALIDATION_RANGES, validation_scene as validation_scene  # noqa: E402
from ._relations._smooth import Regularisation as Regularisation  # noqa: E402
from ._models._base import AbstractModel as AbstractModel, MODELS as MODELS, MomentModel as MomentModel  # noqa: E402
from ._models._base import PaperModel as PaperModel  # noqa: E402
from ._models._moments import MomentBalance as MomentBalance, MomentState as MomentState  # noqa: E402
from ._direct import DirectResult as DirectResult, mean_and_ci as mean_and_ci  # noqa: E402
from ._direct import simulate_direct as simulate_direct  # noqa: E402
from ._direct._opensees import simulate_opensees as simulate_opensees  # noqa: E402
from ._analysis._validate import Comparison as Comparison, Validation as Validation, trend as trend  # noqa: E402
from ._analysis._validate import validate as validate  # noqa: E402
from ._plot import plot_history as plot_history, plot_result as plot_result, plot_sweep as plot_sweep  # noqa: E402
from ._plot import plot_validation as plot_validation  # noqa: E402
from solvers import PaperScheme as PaperScheme, SolveError as SolveError  # noqa: E402
from ._excitation import CloughPenzien as CloughPenzien, KanaiTajimi as KanaiTajimi, Spectrum as Spectrum  # noqa: E402
from ._excitation import TableSpectrum as TableSpectrum, WhiteNoise as WhiteNoise  # noqa: E402
from ._excitation import DifferenceOfExponentials as DifferenceOfExponentials, Envelope as Envelope  # noqa: E402
from ._excitation import RiseHoldDecay as RiseHoldDecay, Stationary as Stationary  # noqa: E402
from ._excitation import Record as Record, arias_intensity as arias_intensity, read_at2 as read_at2  # noqa: E402
from ._excitation import read_record as read_record, read_two_column as read_two_column  # noqa: E402
from ._excitation import record_excitation as record_excitation, resonant_input_power as resonant_input_power  # noqa: E402
from ._excitation import stationary_input_power as stationary_input_power  # noqa: E402

__all__ = [
    "AbstractModel",
    "CloughPenzien",
    "DifferenceOfExponentials",
    "Envelope",
    "KanaiTajimi",
    "Record",
    "RiseHoldDecay",
    "Spectrum",
    "Stationary",
    "TableSpectrum",
    "WhiteNoise",
    "arias_intensity",
    "read_at2",
    "read_record",
    "read_two_column",
    "record_excitation",
    "resonant_input_power",
    "stationary_input_power",
    "MODELS",
    "MomentBalance",
    "MomentModel",
    "MomentState",
    "PaperModel",
    "PaperScheme",
    "Comparison",
    "DEFAULT_SOLVER",
    "DirectResult",
    "Design",
    "HardCase",
    "PairTerms",
    "PowerBalance",
    "Regularisation",
    "Result",
    "Scene",
    "Sensitivity",
    "Validation",
    "SolveError",
    "State",
    "ValidityWarning",
    "collision",
    "design",
    "energy",
    "hard_cases",
    "load_scene",
    "mean_and_ci",
    "oscillator",
    "pair",
    "parse_scene",
    "plot_history",
    "plot_result",
    "plot_sweep",
    "plot_validation",
    "preset",
    "preset_names",
    "random_case",
    "random_scene",
    "sensitivity",
    "simulate",
    "sweep",
    "simulate_direct",
    "simulate_opensees",
    "trend",
    "validate",
    "validation_scene",
    "VALIDATION_RANGES",
]
