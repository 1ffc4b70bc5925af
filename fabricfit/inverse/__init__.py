"""Stage 4, the inverse problem: fabric moments (and nuisances) from measured sigma_yy profiles.

``model`` (what is fitted, the residuals) -> ``solvers`` (objects) -> ``batching`` (vmapped batch
solves, passes, sharding) -> ``analysis`` (covariance, delta method, identifiability) -> ``result``
(:class:`FitResult`, its curves drawn by the fit's own program in ``curves``); ``api`` holds :func:`fit` and
:func:`fit_many`, ``profile`` the profile likelihood, ``sampling`` the posterior sampler :func:`sample` (NUTS) in
the ``coordinates`` where the admissible set is the whole space, and ``posterior`` its :class:`Posterior`;
``problem`` builds the model and data arrays a fit or a sampler solves; ``discreteness`` the continuum's own error
on grain packings (from the network study) and ``continuum`` the second experiments that would test it
(:func:`continuum_tests`).
"""

from .analysis import FitFailedWarning, IdentifiabilityWarning
from .api import fit, fit_many
from .borrowed import LBFGS, Adam, OptimistixLM, ProjectedAdam
from .continuum import ContinuumTest, continuum_tests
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
    "ContinuumTest",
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
    "continuum_tests",
    "fit",
    "fit_many",
    "profile",
    "sample",
]
