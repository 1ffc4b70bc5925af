"""Achieved accuracy of the forward model, measured: the extremes table, and a check for your own scene.

:func:`audit` evaluates sigma_yy with the resolution a requested ``rtol`` selects (in float64 or
float32), compares it with a float64 reference computed at a far tighter tolerance, and checks that
the value and its gradient with respect to all eight moments and every scene leaf (force, angle,
thickness, widths) are finite. :data:`EXTREME_FABRICS` are the fabrics of the extremes
table (``python benchmarks/extremes.py``).
"""

from __future__ import annotations

import functools
from typing import Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric
from ..response import stress

REFERENCE_RTOL = 1e-12


def _mix(a: Fabric, b: Fabric, eps: float) -> Fabric:
    """(1 - eps) a + eps b: a point a fraction eps of the way from a to b (moments are linear)."""
    return Fabric.from_array((1 - eps) * a.to_array() + eps * b.to_array())


def _square(r: float) -> Fabric:
    return Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=r)


EXTREME_FABRICS: dict[str, Callable[[], Fabric]] = {
    "isotropic": lambda: Fabric.isotropic(),
    "1e-8 from isotropic": lambda: Fabric.incompressible(kb1=1e-8, kb2=1e-8, kb3=-1e-8),
    # a 45-degree square lattice (on the admissible boundary) moved 1e-6 towards isotropy
    "1e-6 from boundary": lambda: _mix(_square(2 / 3), Fabric.isotropic(), 1e-6),
    "1e-6 from boundary, rotated": lambda: _mix(_square(2 / 3), Fabric.isotropic(), 1e-6).rotate(0.3),
    # vertical contacts only, plus 1 % of an isotropic fabric (pure columns have no stiffness in x)
    "columnar-like": lambda: _mix(Fabric.lattice([np.pi / 2]), Fabric.isotropic(), 1e-2),
    "square 45°, r = 0.1": lambda: _square(0.1),
    "square 45°, r = 0.01": lambda: _square(0.01),
    "square 45°, r = 0.001": lambda: _square(0.001),
}


class Audit(NamedTuple):
    """Outcome of :func:`audit`: ``error[d]`` = max_x |sigma - reference| / max_x |reference| at depth d."""

    error: np.ndarray
    value_finite: bool
    grad_finite: bool
    n_k: int
    tail: float


@functools.partial(jax.jit, static_argnames="n_k")
def _value_and_gradient(fabric, scene, x, depth, keep, tail, n_k):
    """sigma_yy and the gradient of its sum over ``keep`` with respect to the moments and the scene's leaves."""

    def total(fab, scn):
        s = stress(fab, scn, x, depth, n_k=n_k, tail=tail).yy
        return jnp.sum(jnp.where(keep, s, 0.0)), s

    (_, value), g = jax.value_and_grad(total, argnums=(0, 1), has_aux=True)(fabric, scene)
    return value, g


def _cast(tree, dtype):
    return jax.tree_util.tree_map(lambda v: None if v is None else jnp.asarray(v, dtype=dtype), tree)


def audit(fabric: Fabric, scene, x, depth, *, rtol: float = 1e-6, dtype=jnp.float64, gradient: bool = True) -> Audit:
    """Error of ``sigma_yy(..., rtol=rtol)`` in ``dtype`` against a float64 reference at REFERENCE_RTOL.

    Half-plane scenes use the closed route (no resolution: the error is rounding); a scene with a spectral part
    uses its resolution for ``rtol`` (:meth:`~fabricfit.scenes.Scene.resolution`). With ``gradient`` the
    gradient of sum(sigma_yy) with respect to the moments and the scene leaves is checked finite.
    """
    x, depth = np.asarray(x, dtype=float), np.asarray(depth, dtype=float)
    r = scene.resolution(fabric, x, depth, rtol)  # none for a scene without a spectral part
    n_k, tail = r.n_k, float(r.tail)
    opts = dict(n_k=n_k, tail=tail)
    f, sc = _cast(fabric, dtype), _cast(scene, dtype)
    xs, ds = jnp.asarray(x, dtype=dtype), jnp.asarray(depth, dtype=dtype)
    ref_r = scene.resolution(fabric, x, depth, REFERENCE_RTOL)
    ref = np.asarray(stress(fabric, scene, x, depth, n_k=ref_r.n_k, tail=ref_r.tail).yy)
    finite = np.isfinite(ref)  # the delta itself (x = depth = 0, point load) is inf in both
    grad_ok = True
    if gradient:  # the value and its gradient from one compiled program
        value, g = _value_and_gradient(f, sc, xs, ds, jnp.asarray(finite), jnp.asarray(tail, dtype=dtype), n_k=n_k)
        grad_ok = all(bool(jnp.all(jnp.isfinite(v))) for v in jax.tree_util.tree_leaves(g))
    else:
        value = stress(f, sc, xs, ds, **opts).yy
    value = np.asarray(value, dtype=float)
    err = np.where(finite, np.abs(value - ref), 0.0).max(-1) / np.where(finite, np.abs(ref), 0.0).max(-1)
    value_ok = bool(np.all(np.isfinite(value[finite])) and np.all(np.isinf(value[~finite])))
    return Audit(err, value_ok, grad_ok, int(n_k), float(tail))
