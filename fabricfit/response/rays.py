"""The singular, hyperbolic limit r = k_perp/k_par -> 0 of an n = 2 lattice: force along rays.

For a packing symmetric about the x and y axes with contacts at +-alpha0 the closure becomes
(d_xx - c0^-2 d_yy)(s_xx - c0^2 s_yy) = 0 with (paper eq. "hyperbolicclosure")
    c0^-2 = (kb0 - kb1) / (kb0/4 - kb3) - 1 = tan^2 alpha0,
and a vertical force P travels down the two rays x = +-c0 y, each carrying P/2 of the vertical
load: sigma_yy(x, y) -> (P/2) [delta(x - c0 y) + delta(x + c0 y)].
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric
from ..guards import is_concrete


class RayLimit(NamedTuple):
    """sigma_yy in the hyperbolic limit: deltas at ``positions`` (x) with vertical loads ``weights``.

    Attributes
    ----------
    positions : jax.Array
        The x of the two rays at each depth, ``[..., 2]``: -c0 y and +c0 y.
    weights : jax.Array
        The vertical load each ray carries, P/2, broadcast to the shape of ``positions``.
    """

    positions: jax.Array
    weights: jax.Array


def ray_slope(fabric: Fabric):
    """c0 with rays along x = +-c0 y: c0^-2 = (kb0 - kb1)/(kb0/4 - kb3) - 1 (= tan^2 alpha0).

    For a lattice with contacts at +-alpha0 (symmetric about both axes; eager calls check it).

    Parameters
    ----------
    fabric : Fabric
        A two-direction (n = 2) lattice: kb2 = kb4 = 0 and 4 kb3/kb0 = 2 (kb1/kb0)^2 - 1, with c0^-2 > 0.

    Returns
    -------
    jax.Array
        c0, the slope of the rays (1/tan alpha0).

    Raises
    ------
    ValueError
        On a concrete fabric that is not such a lattice, or has no ray limit (c0^-2 <= 0).
    """
    f = fabric
    if is_concrete(f):
        if abs(float(f.kb2)) > 1e-12 * float(f.kb0) or abs(float(f.kb4)) > 1e-12 * float(f.kb0):
            raise ValueError("ray_slope needs a fabric symmetric about the x and y axes (kb2 = kb4 = 0)")
        rho1, rho2 = float(f.kb1) / float(f.kb0), 4 * float(f.kb3) / float(f.kb0)
        if abs(rho2 - (2 * rho1**2 - 1)) > 1e-9:
            raise ValueError(
                "ray_slope needs a two-direction (n = 2) lattice, on the admissible boundary "
                f"4 kb3/kb0 = 2 (kb1/kb0)^2 - 1; got {rho2:.6g} against {2 * rho1**2 - 1:.6g}"
            )
        inv = (float(f.kb0) - float(f.kb1)) / (float(f.kb0) / 4 - float(f.kb3)) - 1
        if not inv > 0:
            raise ValueError(f"no hyperbolic ray limit for these moments (c0^-2 = {inv:.3g} <= 0)")
    return 1.0 / jnp.sqrt((f.kb0 - f.kb1) / (0.25 * f.kb0 - f.kb3) - 1.0)


def ray_limit(fabric: Fabric, depth, force=1.0) -> RayLimit:
    """Limiting sigma_yy below a vertical force at ``depth`` (array): rays at x = -+c0 y, P/2 each.

    Parameters
    ----------
    fabric : Fabric
        A two-direction lattice (:func:`ray_slope`).
    depth : array_like
        Depths y >= 0 (any shape).
    force : float or array_like
        The vertical force P.

    Returns
    -------
    RayLimit
        The rays' positions ``[..., 2]`` (-c0 y, +c0 y) and their loads P/2.
    """
    c0 = ray_slope(fabric)
    d = jnp.asarray(depth, dtype=float)
    if is_concrete(d) and np.any(np.asarray(d) < 0):
        raise ValueError("depth must be >= 0")
    pos = jnp.stack([-c0 * d, c0 * d], -1)
    return RayLimit(pos, jnp.broadcast_to(0.5 * jnp.asarray(force, dtype=float), pos.shape))
