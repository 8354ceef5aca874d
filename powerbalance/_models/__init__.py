"""The two power-balance models: the paper's (``_paper``: energies and difference phases) and the
second-moment model (``_moments``: the row's covariance drained by impacts), and the model
objects that carry their options (``_base``)."""

from ._base import MODELS as MODELS, AbstractModel as AbstractModel, MomentModel as MomentModel
from ._base import PaperModel as PaperModel, as_model as as_model
from ._moments import MomentBalance as MomentBalance, MomentState as MomentState
from ._paper import PairTerms as PairTerms, PowerBalance as PowerBalance, State as State
