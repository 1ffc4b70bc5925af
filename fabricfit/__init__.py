"""fabricfit: stress response of 2D granular packings from their contact fabric, and back.

Theory: R. da Silveira, G. Vidalenc & C. Gay, "Stress propagation in two dimensional frictional
granular matter". Float64 is switched on at import (``jax_enable_x64``); pass float32 arrays to
run in single precision.

The pipeline, one subpackage a stage (imports flow one way, docs/design.md)::

    fabric     Fabric, stiffness M, admissibility, families
    scenes     the scene protocol (Scene, Base, Resolution; the kinds HalfPlane, Layer, Box live in response)
    response   stress / sigma_yy, polar responses, resolutions, rays, sensitivity
    inverse    fit, fit_many, profile likelihood, solvers, FitResult; sample (NUTS), Posterior
    io         Profiles (CSV + JSON sidecar), bundled examples
    planning   design: the D-optimal next experiment for a prior fabric
    validation finite elements, grain networks, accuracy audit
    plot, cli  at the edges

This namespace holds what a user needs first; the subpackages hold the rest.
"""

import sys as _sys

_cmd = getattr(_sys, "orig_argv", [])
if _sys.argv[:1] == ["-m"] and any(a == "-m" and b in ("fabricfit", "fabricfit.cli") for a, b in zip(_cmd, _cmd[1:])):
    # ``python -m fabricfit``: runpy imports the package (JAX, ~1 s) before __main__ runs; the console script's
    # early signal handlers (one line, nothing written), for this command only
    import fabricfit_launch as _launch

    _launch.install()

import jax as _jax  # noqa: E402

_jax.config.update("jax_enable_x64", True)

from .cache import enable_compilation_cache  # noqa: E402

enable_compilation_cache()  # on by default ($FABRICFIT_CACHE, "off" to disable): a second session starts warm

from .dispatch import sequential_cpu_scheduler, synchronous_cpu_dispatch  # noqa: E402

sequential_cpu_scheduler()  # XLA:CPU's concurrent scheduler deadlocked joint layer fits (fabricfit.dispatch)
synchronous_cpu_dispatch()  # small programs read at once: no thread hand-off ($FABRICFIT_ASYNC_DISPATCH=on keeps it)

from . import fabric, inverse, io, planning, response, scenes, validation  # noqa: E402,F401  (the stages, as namespaces)
from .fabric import FAMILIES, Fabric, is_admissible, stiffness  # noqa: E402
from .inverse import FitResult, IdentifiabilityWarning, LikelihoodProfile, fit, fit_many, profile, sample  # noqa: E402
from .io import Profiles, load_example  # noqa: E402
from .planning import Design, design  # noqa: E402
from .response import (  # noqa: E402
    Box,
    HalfPlane,
    Layer,
    ResolutionWarning,
    fullplane_polar,
    halfplane_polar,
    sensitivity,
    sigma_yy,
    spectral_resolution,
    stress,
)
from .version import __version__ as __version__  # noqa: E402  (fabricfit/version.py)

__all__ = [
    "Box",
    "Design",
    "FAMILIES",
    "Fabric",
    "FitResult",
    "HalfPlane",
    "IdentifiabilityWarning",
    "Layer",
    "LikelihoodProfile",
    "Profiles",
    "ResolutionWarning",
    "design",
    "fit",
    "fit_many",
    "fullplane_polar",
    "halfplane_polar",
    "is_admissible",
    "load_example",
    "profile",
    "sample",
    "sensitivity",
    "sigma_yy",
    "spectral_resolution",
    "stiffness",
    "stress",
]
