"""Stage 3, the response: the stress below a point force on a scene, for a fabric; the scene kinds themselves
(:class:`HalfPlane`, :class:`Layer`, :class:`Box`: each beside its physics, each answering the protocol of
:class:`fabricfit.scenes.Scene`).

``api`` is the entry point (:func:`stress`, :func:`sigma_yy`, the polar responses; :func:`stress_points` at a
fit's scattered :class:`Points`; ``checks`` its eager input checks); the routes
behind it are ``potentials`` (closed form, window averages), ``halfplane`` (radial and spectral
routes), ``layer`` (the field reflected by a base), ``fullplane`` (infinite plane) and ``rays``
(the low-friction limit), built on ``roots`` (the Lekhnitskii factor), ``modes`` (Fourier modes)
and ``quadrature`` (rules and their error models).
"""

from .api import (
    COMPONENTS,
    PolarResponse,
    Stress,
    component_of,
    fullplane_polar,
    halfplane_polar,
    sigma_yy,
    stress,
    stress_points,
)
from .box import Box
from .halfplane import HalfPlane
from .layer import Layer
from .points import Points, points_of
from .quadrature import ResolutionWarning, radial_nodes_needed, spectral_nodes_needed, spectral_resolution
from .rays import RayLimit, ray_limit, ray_slope
from .roots import upper_factor
from .sensitivity import sensitivity

__all__ = [
    "Box",
    "COMPONENTS",
    "HalfPlane",
    "Layer",
    "Points",
    "PolarResponse",
    "RayLimit",
    "ResolutionWarning",
    "Stress",
    "component_of",
    "fullplane_polar",
    "halfplane_polar",
    "points_of",
    "radial_nodes_needed",
    "ray_limit",
    "ray_slope",
    "sensitivity",
    "sigma_yy",
    "spectral_nodes_needed",
    "spectral_resolution",
    "stress",
    "stress_points",
    "upper_factor",
]
