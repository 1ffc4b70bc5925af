"""Stage 4, the inverse problem: fabric moments (and nuisances) from measured sigma_yy profiles.

``model`` (what is fitted, the residuals) -> ``solvers`` (objects) -> ``batching`` (vmapped batch
solves, passes, sharding) -> ``analysis`` (covariance, delta method, identifiability) -> ``result``
(:class:`FitResult`); ``api`` holds :func:`fit` and :func:`fit_many`, ``profile`` the profile
likelihood, ``sampling`` the posterior sampler :func:`sample` (NUTS) in the ``coordinates`` where the
admissible set is the whole space, and ``posterior`` its :class:`Posterior`;
``problem`` builds the model and data arrays a fit or a sampler solves.
"""

from .analysis import FitFailedWarning, IdentifiabilityWarning
from .api import fit, fit_many
from .borrowed import LBFGS, Adam, OptimistixLM, ProjectedAdam
from .model import Model, build_model
from .params import NUISANCES
from .posterior import Posterior
from .profile import LikelihoodProfile, profile
from .result import FitResult
from .sampling import sample
from .solvers import RESULTS, SOLVERS, LevenbergMarquardt, Solver, as_solver

__all__ = [
    "LBFGS",
    "NUISANCES",
    "SOLVERS",
    "Adam",
    "FitFailedWarning",
    "FitResult",
    "IdentifiabilityWarning",
    "LevenbergMarquardt",
    "LikelihoodProfile",
    "Model",
    "OptimistixLM",
    "Posterior",
    "ProjectedAdam",
    "RESULTS",
    "Solver",
    "as_solver",
    "build_model",
    "fit",
    "fit_many",
    "profile",
    "sample",
]
