"""Sensitivity maps: d sigma_yy(x, depth) / d(each moment, each scene leaf, the load offset), by autodiff."""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import FIELDS, Fabric
from .api import stress
from .quadrature import spectral_resolution


def sensitivity(fabric: Fabric, scene, x, depth, *, rtol: float = 1e-8) -> dict:
    """{name: d sigma_yy / d name} on the grid depth x x (forward-mode jacobians).

    Names: the eight moments ``k0 .. kb4``; the scene's leaves (``force``, ``angle``, and
    ``thickness``, ``load_width``, ``sensor_width`` where present); ``offset``, a lateral shift x0
    of the load (d/dx0 = -d/dx). Layers use the resolution that ``rtol`` selects.
    """
    x, depth = np.asarray(x, dtype=float), np.asarray(depth, dtype=float)
    n_k, tail = spectral_resolution(fabric, scene, x, depth, rtol) if scene.has_base else (0, 0.0)
    opts = dict(n_k=n_k, tail=tail)
    stress(fabric, scene, x, depth, **opts)  # eager validation, one-line errors

    def syy(a, scn, x0):
        return stress(Fabric.from_array(a), scn, jnp.asarray(x) - x0, jnp.asarray(depth), **opts).yy

    ja, js, jo = jax.jacfwd(syy, argnums=(0, 1, 2))(fabric.to_array(), scene, jnp.asarray(0.0))
    out = {n: ja[..., i] for i, n in enumerate(FIELDS)}
    for name in ("force", "angle", "thickness", "load_width", "sensor_width"):
        v = getattr(js, name, None)
        if v is not None:
            out[name] = v
    out["offset"] = jo
    return out
