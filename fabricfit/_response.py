"""Public point-force responses: validation at the edge, jit-compiled physics inside.

Eager calls (concrete arrays) check their input and raise a one-line ``ValueError`` naming the
problem. Under ``jax.jit``/``vmap``/``grad`` nothing can be raised; instead the result is NaN
wherever the fabric is inadmissible or unstable, or a depth is negative or NaN.
"""

from __future__ import annotations

import functools
import warnings
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from . import _fullplane, _halfplane
from ._admissible import check_fabric, is_admissible, is_stable
from ._fabric import Fabric, is_concrete
from ._scenes import HalfPlane

ADMISSIBLE_TOL = 1e-9


class PolarResponse(NamedTuple):
    """r times the polar stresses (compression positive) and r times the grain reorientation."""

    sigma_rr: jax.Array
    sigma_tt: jax.Array
    sigma_rt: jax.Array
    omega: jax.Array


def _dtype(fabric):
    """Working precision: that of the fabric's moments (float64 unless they are all float32)."""
    return jnp.result_type(*jax.tree_util.tree_leaves(fabric), jnp.float32)


def _valid(fabric):
    return is_admissible(fabric, ADMISSIBLE_TOL) & is_stable(fabric)


def _check_array(name, v, nonnegative=False):
    if not is_concrete(v):
        return
    a = np.asarray(v)
    if a.ndim > 1:
        raise ValueError(f"{name} must be a scalar or 1-D array, got shape {a.shape}")
    if not np.all(np.isfinite(a)):
        raise ValueError(f"{name} contains NaN or inf (first bad index {int(np.flatnonzero(~np.isfinite(a.ravel()))[0])})")
    if nonnegative and np.any(a < 0):
        raise ValueError(f"{name} must be >= 0 (y points down into the packing), got {float(a.min())}")


def _check_fabric_eager(fabric):
    if not isinstance(fabric, Fabric):
        raise TypeError(f"fabric must be a fabricfit.Fabric, got {type(fabric).__name__}")
    if is_concrete(fabric):
        check_fabric(fabric, ADMISSIBLE_TOL)


def _check_scene(scene):
    if is_concrete(scene.force, scene.angle):
        f, a = np.asarray(scene.force, dtype=float), np.asarray(scene.angle, dtype=float)
        if not (np.all(np.isfinite(f)) and np.all(np.isfinite(a))):
            raise ValueError("scene.force and scene.angle must be finite")
        if np.any(np.abs(a) >= np.pi / 2):
            raise ValueError(f"scene.angle must lie in (-pi/2, pi/2) so the force pushes into the packing, got {float(a)}")


METHODS = ("radial", "spectral")


class ResolutionWarning(UserWarning):
    """A spectral solve was asked for a resolution its error model says is too coarse."""


def _check_spectral_resolution(fabric, x, depth, n_k, tail):
    d = np.atleast_1d(np.asarray(depth, dtype=float))
    d = d[d > 0]
    if d.size == 0 or np.ndim(fabric.k0) != 0:
        return
    ratio = float(np.max(np.abs(np.asarray(x, dtype=float)))) / float(d.min())
    need = _halfplane.spectral_nodes_needed(fabric, ratio, tail)
    if n_k < need:
        warnings.warn(
            f"spectral route under-resolved for |x|/y up to {ratio:.3g}: n_k={n_k} < {need} needed "
            "(pass n_k={need} or more, or use method='radial')".replace("{need}", str(need)),
            ResolutionWarning,
            stacklevel=3,
        )


@functools.partial(jax.jit, static_argnames=("method", "n_theta", "n_k", "tail"))
def _sigma_yy_halfplane(fabric, scene, x, depth, method, n_theta, n_k, tail):
    if method == "radial":
        out = _halfplane.sigma_yy_radial(fabric, scene.force, scene.angle, x, depth, n_theta)
    else:
        out = _halfplane.sigma_yy_spectral(fabric, scene.force, scene.angle, x, depth, n_k, tail)
    ok = _valid(fabric) & jnp.all(jnp.isfinite(x)) & (depth >= 0)[:, None]
    return jnp.where(ok, out, jnp.nan)


def sigma_yy(
    fabric: Fabric,
    scene,
    x,
    depth,
    *,
    method: str = "radial",
    n_theta: int = _halfplane.DEFAULT_N_THETA,
    n_k: int = _halfplane.DEFAULT_N_K,
    tail: float = _halfplane.DEFAULT_TAIL,
):
    """Vertical stress sigma_yy (compression positive) below a point force, shape ``depth.shape + x.shape``.

    Args:
      fabric: the packing's moments.
      scene: ``HalfPlane(force, angle)``.
      x: horizontal positions (scalar or 1-D), same length unit as depth.
      depth: depths y >= 0 below the surface (scalar or 1-D).
      method: ``"radial"`` (closed-form simple radial distribution, sigma_yy = (A y + B x) y^2 / H)
        or ``"spectral"`` (Fourier modes with the Lekhnitskii roots).
      n_theta: trapezoid nodes of the radial route's force-balance integrals.
      n_k, tail: Gauss-Legendre nodes and truncation (in decay lengths of the slowest mode) of the
        spectral route.

    Returns:
      sigma_yy with int sigma_yy dx = P cos(angle) at every depth. ``inf`` at the load point.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    if not isinstance(scene, HalfPlane):
        raise TypeError(f"scene must be fabricfit.HalfPlane, got {type(scene).__name__}")
    _check_fabric_eager(fabric)
    _check_scene(scene)
    _check_array("x", x)
    _check_array("depth", depth, nonnegative=True)
    if method == "spectral" and is_concrete(fabric, x, depth):
        _check_spectral_resolution(fabric, x, depth, n_k, tail)
    dt = _dtype(fabric)
    xa, da = jnp.asarray(x, dtype=dt), jnp.asarray(depth, dtype=dt)
    scene = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dt), scene)
    out = _sigma_yy_halfplane(fabric, scene, jnp.atleast_1d(xa), jnp.atleast_1d(da), method, int(n_theta), int(n_k), float(tail))
    return out.reshape(da.shape + xa.shape)


@functools.partial(jax.jit, static_argnames=("n_theta",))
def _halfplane_polar(fabric, theta, force, angle, n_theta):
    srr, om = _halfplane.polar_radial(fabric, theta, force, angle, n_theta)
    ok = _valid(fabric)
    z = jnp.zeros_like(srr)
    return PolarResponse(*(jnp.where(ok, v, jnp.nan) for v in (srr, z, z, om)))


def halfplane_polar(fabric: Fabric, theta, force=1.0, angle=0.0, *, n_theta: int = _halfplane.DEFAULT_N_THETA) -> PolarResponse:
    """Half-plane response in polar form: r sigma_rr(theta), r omega(theta) (sigma_tt = sigma_rt = 0).

    theta is measured from the downward vertical (+y), positive towards +x, |theta| <= pi/2.
    r sigma_rr = (A cos theta + B sin theta) / s(theta) with s the directional compliance.
    """
    _check_fabric_eager(fabric)
    _check_scene(HalfPlane(force, angle))
    _check_array("theta", theta)
    dt = _dtype(fabric)
    return _halfplane_polar(fabric, jnp.asarray(theta, dtype=dt), jnp.asarray(force, dtype=dt), jnp.asarray(angle, dtype=dt), int(n_theta))


@jax.jit
def _fullplane_polar(fabric, theta, force, angle):
    out = _fullplane.polar(fabric, theta, force, angle)
    ok = _valid(fabric)
    return PolarResponse(*(jnp.where(ok, v, jnp.nan) for v in out))


def fullplane_polar(fabric: Fabric, theta, force=1.0, angle=0.0) -> PolarResponse:
    """Infinite-plane point-force response (paper eq. d_j sigma_ij = f_i delta): r sigma_rr, r sigma_tt, r sigma_rt, r omega.

    theta from +y (the direction of a vertical force f = P (sin angle, cos angle)), positive
    towards +x; compression positive; exact at and near isotropy (divided-difference potentials).
    """
    _check_fabric_eager(fabric)
    _check_array("theta", theta)
    if is_concrete(force, angle) and not (np.isfinite(force) and np.isfinite(angle)):
        raise ValueError("force and angle must be finite")
    dt = _dtype(fabric)
    return _fullplane_polar(fabric, jnp.asarray(theta, dtype=dt), jnp.asarray(force, dtype=dt), jnp.asarray(angle, dtype=dt))
