"""Sensitivity maps: d sigma_yy(x, depth) / d(each moment, each scene leaf, the load offset), by autodiff."""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import FIELDS, Fabric
from .api import stress, stress_points
from .points import points_of


def sensitivity(fabric: Fabric, scene, x, depth, *, rtol: float = 1e-8) -> dict:
    """{name: d sigma_yy / d name} on the grid depth x x (forward-mode jacobians).

    Names: the eight moments ``k0 .. kb4``; the scene's numeric leaves (``force``, ``angle`` and, where
    present, ``thickness``, ``width``, ``load_x``, ``load_width``, ``sensor_width``, a non-zero ``surface``);
    ``offset``, the load moved
    by x0 relative to the sensors as a fit's offset nuisance moves it (:meth:`~fabricfit.scenes.Scene.offset`:
    d/dx0 = -d/dx where the scene has no lateral bounds; a box's walls stay where they are).

    Parameters
    ----------
    fabric : Fabric
        The packing's moments.
    scene : Scene
        The scene (checked eagerly, as by :func:`fabricfit.stress`).
    x, depth : array_like
        Positions and depths (1-D).
    rtol : float, optional
        A scene with a spectral part uses the resolution it selects (:meth:`~fabricfit.scenes.Scene.resolution`).

    Returns
    -------
    dict
        name -> array of shape ``(depth.size, x.size)``.
    """
    x, depth = np.asarray(x, dtype=float), np.asarray(depth, dtype=float)
    r = scene.resolution(fabric, x, depth, rtol)
    opts = dict(n_k=r.n_k, tail=r.tail)
    stress(fabric, scene, x, depth, **opts)  # eager validation, one-line errors

    grid = points_of(np.repeat(depth, x.size), np.tile(x, depth.size))  # depth-major: reshapes to (depth, x)
    # the scene's numeric leaves its dictionary names (its base is an index: not differentiable; a surface at 0 is
    # opt-in, as in a sidecar)
    named = scene.to_dict()
    leaves = {n: jnp.asarray(getattr(scene, n), dtype=float) for n in scene.leaves if named.get(n) is not None}
    ja, js, jo = _maps(fabric.to_array(), scene, leaves, jnp.asarray(0.0), grid, r)
    shape = (depth.size, x.size)
    out = {n: ja[:, i].reshape(shape) for i, n in enumerate(FIELDS)}
    out.update({n: v.reshape(shape) for n, v in js.items()})
    out["offset"] = jo.reshape(shape)
    return out


@jax.jit
def _maps(a, scene, leaves, x0, grid, resolution):
    """The forward-mode Jacobians of sigma_yy at the points in the moments, the named leaves and the offset: one
    program per scene kind, resolution and number of points (eager, the same Jacobian compiled one small program
    per operation: 9 s on a half-plane, 25 s on a layer, against 2.5 and 17 s)."""

    def syy(a, leaves, x0):
        moved, at = dataclasses.replace(scene, **leaves).offset(grid, x0)
        return stress_points(Fabric.from_array(a), moved, at, resolution=resolution).yy

    return jax.jacfwd(syy, argnums=(0, 1, 2))(a, leaves, x0)
