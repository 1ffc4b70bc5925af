"""Scenes: where the point force acts, what bounds the packing, how the load and the sensors are spread.

Coordinates: x horizontal, y vertical **pointing down** into the packing (depth). The force
P acts at the origin, at ``angle`` radians from the downward vertical (positive towards +x):
f = P (sin angle, cos angle). Stresses are reported compression-positive.

Optional widths (``None`` = a point; a number, possibly 0, = a window of that width):
``load_width`` a: the force is spread uniformly over |x| <= a/2 (e.g. one grain);
``sensor_width`` d: the reported stress is the average of the field over [x - d/2, x + d/2]
(a sensor, or a grain of diameter d). Their Fourier factors are sinc(k a/2) and sinc(k d/2).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp

BASES = ("no-slip", "frictionless")


def _force_vector(scene):
    return scene.force * jnp.sin(scene.angle), scene.force * jnp.cos(scene.angle)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HalfPlane:
    """Semi-infinite packing y >= 0 with a free surface y = 0 and a force on it.

    ``force`` (P, per unit length) and ``angle`` (radians from the downward vertical, towards +x;
    |angle| < pi/2) are differentiable leaves, as are the optional ``load_width`` and
    ``sensor_width``.
    """

    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None

    def force_vector(self):
        """f = P (sin angle, cos angle) in (x, y), y down."""
        return _force_vector(self)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Layer:
    """A layer 0 <= y <= ``thickness`` with a free top surface, resting on a rigid base.

    ``base`` (static): ``"no-slip"`` (u = 0 at y = h) or ``"frictionless"`` (u_y = 0 and
    sigma_xy = 0 at y = h). ``thickness``, ``force``, ``angle``, ``load_width`` and
    ``sensor_width`` are differentiable leaves (see :class:`HalfPlane`).
    """

    thickness: jax.Array = 1.0
    base: str = dataclasses.field(default="no-slip", metadata=dict(static=True))
    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None

    def __post_init__(self):
        if self.base not in BASES:
            raise ValueError(f"unknown base {self.base!r}: choose one of {BASES}")

    def force_vector(self):
        """f = P (sin angle, cos angle) in (x, y), y down."""
        return _force_vector(self)
