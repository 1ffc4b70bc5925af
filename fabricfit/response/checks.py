"""The eager checks of a response's input: a one-line ``ValueError`` naming the problem (under ``jax.jit`` nothing
can be raised: :mod:`fabricfit.response.api` masks the result with NaN instead)."""

from __future__ import annotations

import jax
import numpy as np

from ..fabric import Fabric, check_fabric
from ..guards import is_concrete

ADMISSIBLE_TOL = 1e-9


def check_array(name, v, nonnegative=False):
    """``v`` (concrete: a traced value is not checked) a finite scalar or 1-D array, ``>= 0`` if ``nonnegative``."""
    if not is_concrete(v):
        return
    a = np.asarray(v)
    if a.ndim > 1:
        raise ValueError(f"{name} must be a scalar or 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(
            f"{name} contains NaN or inf (first bad index {int(np.flatnonzero(~np.isfinite(a.ravel()))[0])})"
        )
    if nonnegative and np.any(a < 0):
        raise ValueError(f"{name} must be >= 0 (y points down into the packing), got {float(a.min())}")


def check_fabric_eager(fabric):
    """``fabric`` a :class:`~fabricfit.Fabric`, admissible and stable when concrete."""
    if not isinstance(fabric, Fabric):
        raise TypeError(f"fabric must be a fabricfit.Fabric, got {type(fabric).__name__}")
    if is_concrete(fabric):
        try:
            check_fabric(fabric, ADMISSIBLE_TOL)
        except jax.errors.TracerArrayConversionError:  # a concrete fabric closed over by a jitted caller
            with jax.ensure_compile_time_eval():  # (eager op by op: only where the check itself was traced)
                check_fabric(fabric, ADMISSIBLE_TOL)


def check_grid(fabric, scene, x, depth, method: str = "closed") -> None:
    """What :func:`~fabricfit.response.stress` checks of a grid's fabric, positions and depths in ``scene`` for
    route ``method`` (its concrete values): the fabric (:func:`check_fabric_eager`, the scene's own rule), x and the
    depths finite scalars or 1-D arrays, the depths in [0, the scene's depth limit] and the sensor's rules."""
    check_fabric_eager(fabric)
    if is_concrete(fabric):
        scene.check_fabric(fabric)
    check_array("x", x)
    check_array("depth", depth, nonnegative=True)
    if is_concrete(depth, scene.depth_limit):
        h = float(np.min(np.asarray(scene.depth_limit)))
        if np.any(np.asarray(depth) > h * (1 + 1e-12)):
            raise ValueError(f"depth must lie in [0, thickness={h:g}], got {float(np.max(depth)):g}")
    if is_concrete(depth):
        scene.check_sensor(np.asarray(depth, dtype=float), lambda i: "depth", method)
