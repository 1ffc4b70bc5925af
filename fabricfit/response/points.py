"""Where a response is evaluated in a fit: scattered points, grouped by depth (:class:`Points`).

Measured profiles rarely share their positions: photoelastic and DEM sensors sit on grains, so the x of
every depth differs. A fit evaluates its model at the N measured points themselves, not on the tensor
grid of every distinct depth times every distinct x (whose size, depths x N, is what ran a 200-depth
photoelastic file out of memory); the distinct depths are kept apart because a layer's reflected field
is solved once per depth (:func:`fabricfit.response.stress_points`).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import numpy as np


class Points(NamedTuple):
    """N scattered points ``(x[i], depths[i_depth[i]])``, grouped by their distinct depths.

    A pytree of arrays (host or device); :func:`points_of` builds one from flat arrays.

    Attributes
    ----------
    depths : jax.Array
        The sorted distinct depths, (D,).
    x : jax.Array
        The lateral position of each point, (N,).
    i_depth : jax.Array
        Integers (N,) into ``depths``: point i lies at depth ``depths[i_depth[i]]``.
    """

    depths: jax.Array
    x: jax.Array
    i_depth: jax.Array

    @property
    def n_points(self) -> int:
        """N, the number of points."""
        return int(np.shape(self.x)[0])


def points_of(depth, x) -> Points:
    """The :class:`Points` of flat arrays ``depth`` and ``x`` (host numpy arrays, in the given order).

    Parameters
    ----------
    depth : array_like
        The depth of each point, (N,).
    x : array_like
        The lateral position of each point, (N,).

    Returns
    -------
    Points
        The points in the given order, their depths grouped into sorted distinct ``depths``.
    """
    du, i_d = np.unique(np.asarray(depth, dtype=float), return_inverse=True)
    return Points(du, np.asarray(x, dtype=float).reshape(-1), i_d.reshape(-1))


def on_device(points: Points) -> Points:
    """The points as device arrays (placed by ``device_put``: no compilation)."""
    return Points(*(jax.device_put(np.asarray(a)) for a in points))
