"""Scenes: where the point force acts and what bounds the packing.

Coordinates: x horizontal, y vertical **pointing down** into the packing (depth). The force
P acts at the origin, at ``angle`` radians from the downward vertical (positive towards +x):
f = P (sin angle, cos angle). Stresses are reported compression-positive.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HalfPlane:
    """Semi-infinite packing y >= 0 with a free surface y = 0 and a point force on it.

    ``force`` (P, force per unit length) and ``angle`` (radians from the downward vertical,
    positive towards +x; |angle| < pi/2 pushes into the packing) are differentiable leaves.
    """

    force: jax.Array = 1.0
    angle: jax.Array = 0.0

    def force_vector(self):
        """f = P (sin angle, cos angle) in (x, y), y down."""
        return self.force * jnp.sin(self.angle), self.force * jnp.cos(self.angle)
