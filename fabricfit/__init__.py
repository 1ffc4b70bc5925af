"""fabricfit: stress response of 2D granular packings from their contact fabric, and back.

Theory: R. da Silveira, G. Vidalenc & C. Gay, "Stress propagation in two dimensional frictional
granular matter". Float64 is switched on at import (``jax_enable_x64``); pass float32 arrays to
run in single precision.
"""

import jax as _jax

_jax.config.update("jax_enable_x64", True)

from ._admissible import (  # noqa: E402
    admissibility_margin,
    from_unconstrained,
    is_admissible,
    is_stable,
    stability_margin,
    to_unconstrained,
    toeplitz,
)
from ._fabric import Fabric, rotate  # noqa: E402
from ._families import FAMILIES  # noqa: E402
from ._fit import FitResult, IdentifiabilityWarning, Profile, fit, fit_many, profile  # noqa: E402
from ._rays import RayLimit, ray_limit, ray_slope  # noqa: E402
from ._response import PolarResponse, ResolutionWarning, Stress, fullplane_polar, halfplane_polar, sigma_yy, spectral_resolution, stress  # noqa: E402
from ._roots import upper_factor  # noqa: E402
from ._scenes import HalfPlane, Layer  # noqa: E402
from ._sensitivity import sensitivity  # noqa: E402
from ._stiffness import (  # noqa: E402
    compliance,
    fabric_tensors,
    reorientation,
    stiffness,
    strain_from_stress,
    stress_from_strain,
)

__version__ = "0.1.0"

__all__ = [
    "FAMILIES",
    "Fabric",
    "FitResult",
    "HalfPlane",
    "IdentifiabilityWarning",
    "Layer",
    "PolarResponse",
    "Profile",
    "RayLimit",
    "ResolutionWarning",
    "Stress",
    "admissibility_margin",
    "compliance",
    "fabric_tensors",
    "fit",
    "fit_many",
    "from_unconstrained",
    "fullplane_polar",
    "halfplane_polar",
    "is_admissible",
    "is_stable",
    "profile",
    "ray_limit",
    "ray_slope",
    "reorientation",
    "rotate",
    "sensitivity",
    "sigma_yy",
    "spectral_resolution",
    "stability_margin",
    "stiffness",
    "stress",
    "strain_from_stress",
    "stress_from_strain",
    "to_unconstrained",
    "toeplitz",
    "upper_factor",
]
