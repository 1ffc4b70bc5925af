"""Public point-force responses: validation at the edge, jit-compiled physics inside.

Eager calls (concrete arrays) check their input and raise a one-line ``ValueError`` naming the
problem. Under ``jax.jit``/``vmap``/``grad`` nothing can be raised; instead the result is NaN
wherever the fabric is inadmissible or unstable, or a depth is negative or NaN.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..cache import traced_once
from ..fabric import Fabric, axis_asymmetry, is_admissible, is_stable
from ..fabric.admissible import rounding_tol
from ..guards import is_concrete
from ..scenes import Resolution, check_scene
from . import fullplane, halfplane
from .checks import ADMISSIBLE_TOL, check_array, check_fabric_eager, check_grid
from .halfplane import HalfPlane
from .points import Points
from .quadrature import DEFAULT_N_K, DEFAULT_N_THETA, DEFAULT_TAIL, check_radial


class PolarResponse(NamedTuple):
    """r times the polar stresses (compression positive) and r times the grain reorientation.

    Attributes
    ----------
    sigma_rr, sigma_tt, sigma_rt, omega : jax.Array
        r sigma_rr, r sigma_tt, r sigma_rt and r omega, of the shape of theta.
    """

    sigma_rr: jax.Array
    sigma_tt: jax.Array
    sigma_rt: jax.Array
    omega: jax.Array


def _dtype(fabric):
    """Working precision: float64 unless every moment is float32 (by their dtypes, not JAX's weak-type promotion,
    which ran ``Fabric(k0=2.0, ...)`` in single precision)."""
    dts = [np.dtype(getattr(v, "dtype", None) or np.result_type(v)) for v in jax.tree_util.tree_leaves(fabric)]
    return jnp.float32 if dts and all(d == np.float32 for d in dts) else jnp.float64


def _valid(fabric):
    return is_admissible(fabric, rounding_tol(_dtype(fabric), ADMISSIBLE_TOL)) & is_stable(fabric)


METHODS = ("closed", "radial", "spectral", "orthotropic")
ORTHOTROPIC_TOL = 1e-12  # |k2|, |kb2|, |kb4| (relative to k0 + kb0) an eager orthotropic call accepts
DEFAULT_N_WINDOW = 8
MAX_N_WINDOW = 64  # Gauss-Legendre nodes of a narrow window; a mixed sensor takes twice as many (finite to 128)


class Stress(NamedTuple):
    """In-plane stress components, compression positive, each of shape ``depth.shape + x.shape``.

    Attributes
    ----------
    xx, yy, xy : jax.Array
        sigma_xx, sigma_yy, sigma_xy.
    """

    xx: jax.Array
    yy: jax.Array
    xy: jax.Array


#: the stress components a measurement may be of: the three in-plane components and the pressure (sigma_xx +
#: sigma_yy)/2 (what a photoelastic G^2 calibration measures); a base's load cells measure sigma_yy at the base
COMPONENTS = ("sigma_yy", "sigma_xx", "sigma_xy", "pressure")


def component_of(stress, component: str):
    """The ``component`` of a :class:`Stress` (or any (xx, yy, xy) triple), compression positive.

    Parameters
    ----------
    stress : Stress or sequence
        (xx, yy, xy).
    component : str
        One of :data:`COMPONENTS` (``"pressure"`` is (xx + yy)/2); ValueError otherwise.

    Returns
    -------
    array
    """
    xx, yy, xy = stress[0], stress[1], stress[2]
    if component == "sigma_yy":
        return yy
    if component == "sigma_xx":
        return xx
    if component == "sigma_xy":
        return xy
    if component == "pressure":
        return 0.5 * (xx + yy)
    raise ValueError(f"unknown stress component {component!r}: choose one of {', '.join(COMPONENTS)}")


def _masked(fabric, scene, out, x, y, method):
    """The field, inf at a point load, NaN for an invalid packing, non-finite x or a point outside the scene."""
    if not scene.windowed and method != "spectral":  # the delta itself
        out = (out[0], jnp.where(scene.at_load(x, y), jnp.inf, out[1]), out[2])
    ok = _valid(fabric) & jnp.all(jnp.isfinite(x)) & scene.inside(x, y)
    return Stress(*(jnp.where(ok, v, jnp.nan) for v in out))


@traced_once(static_argnames=("method", "n_theta", "n_window"))
def _stress(fabric, scene, x, depth, method, n_theta, resolution, n_window):
    scene, depth = scene.surfaced(depth)  # from the continuum's free surface: the field, its masks
    out = scene.stress_grid(fabric, x, depth, resolution, method, n_theta, n_window)
    return _masked(fabric, scene, out, x[None, :], depth[:, None], method)


def stress_points(fabric, scene, points, *, method="closed", n_theta=DEFAULT_N_THETA, resolution=None,
                  n_window=DEFAULT_N_WINDOW) -> Stress:  # fmt: skip
    """The stress at scattered points (x_i, depths[i_depth_i]): what a fit evaluates at its data points.

    By :meth:`~fabricfit.scenes.Scene.stress_points`; unchecked, inside the fit's jit (:func:`stress` checks).

    Parameters
    ----------
    fabric, scene, method, n_theta, n_window
        As for :func:`stress`.
    points : Points
        The points (:class:`~fabricfit.response.Points`).
    resolution : Resolution, optional
        The spectral resolution (a :class:`~fabricfit.scenes.Resolution`; default none).

    Returns
    -------
    Stress
        Each component of shape (N,).
    """
    dt = _dtype(fabric)
    resolution = Resolution() if resolution is None else resolution
    scene, depths = scene.with_dtype(dt).surfaced(jnp.asarray(points.depths, dtype=dt))  # from the free surface
    points = Points(depths, jnp.asarray(points.x, dtype=dt), i_depth := jnp.asarray(points.i_depth))
    out = scene.stress_points(fabric, points, resolution, method, n_theta, n_window)
    return _masked(fabric, scene, out, points.x, depths[i_depth], method)


def _check_orthotropic(fabric, scene):
    """Eager calls of the orthotropic route: the fabric symmetric about both axes, the load vertical."""
    if is_concrete(scene.angle) and np.any(np.asarray(scene.angle) != 0):
        raise ValueError("method='orthotropic' needs a vertical load (angle 0); use method='closed'")
    if is_concrete(fabric):
        off = float(np.max(axis_asymmetry(fabric)))
        if off > ORTHOTROPIC_TOL:
            raise ValueError(
                f"method='orthotropic' needs k2 = kb2 = kb4 = 0 (an orthotropic fabric in the x, y axes), got "
                f"{off:.3g} of the scale; use method='closed'"
            )


def stress(
    fabric: Fabric,
    scene,
    x,
    depth,
    *,
    method: str = "closed",
    n_theta: int = DEFAULT_N_THETA,
    n_k: int = DEFAULT_N_K,
    tail: float = DEFAULT_TAIL,
    n_window: int = DEFAULT_N_WINDOW,
    rtol: float | None = None,
) -> Stress:
    """In-plane stress (compression positive) below a force on the surface, shape ``depth.shape + x.shape``.

    Parameters
    ----------
    fabric, scene : Fabric, Scene
        The packing's moments; :class:`~fabricfit.HalfPlane`, :class:`~fabricfit.Layer` or :class:`~fabricfit.Box`.
    x : float or array_like
        Horizontal positions (scalar or 1-D), same length unit as depth.
    depth : float or array_like
        Depths y >= 0 (and <= thickness in a layer or box), scalar or 1-D.
    method : str, optional
        Half-plane route: ``"closed"`` (complex potentials with exact window averages, the default), ``"radial"``
        (the root-free simple radial distribution; point load and sensor only), ``"spectral"`` (Fourier modes) or
        ``"orthotropic"`` (the real closed form of an orthotropic fabric, kb2 = kb4 = k2 = 0, under a vertical point
        load with point sensors: no roots, no complex arithmetic; the fitter's fast path for the orthotropic
        families). Bounded scenes take ``"closed"`` only (a closed-form half-plane part + the reflected field).
    n_theta : int, optional
        Trapezoid nodes of the radial route's force-balance integrals; an eager call warns
        (``ResolutionWarning``) below what 1e-12 needs (:func:`fabricfit.response.quadrature.radial_nodes_needed`).
    n_k, tail : int, float, optional
        The spectral resolution (a layer's Gauss-Legendre nodes and truncation in decay lengths of the slowest
        mode, a box's modes); an eager call warns (``ResolutionWarning``) below what the error model needs.
        Ignored by the routes without a spectral part, so a caller may always pass the resolution it holds.
    n_window : int, optional
        Gauss-Legendre nodes for windows narrower than y min Im p / 4, in [1, 64].
    rtol : float, optional
        If given (eager calls only), the resolution for this accuracy (:meth:`~fabricfit.scenes.Scene.resolution`).

    Returns
    -------
    Stress
        ``Stress(xx, yy, xy)``; int sigma_yy dx = P cos(angle) at every depth; inf at a point load itself.

    Raises
    ------
    ValueError
        One line: a route the scene lacks, inadmissible or unstable moments, bad positions, depths or n_window.
    """
    check_scene(scene)
    if method not in scene.routes:
        hint = "" if method in METHODS else f" (the routes: {', '.join(METHODS)})"
        raise ValueError(
            f"method={method!r} is not a route of a {scene.kind}: choose {', '.join(scene.routes)}{hint}; "
            "'radial' and 'orthotropic' are point-load half-plane routes"
        )
    if method in ("radial", "orthotropic") and scene.windowed:
        raise ValueError(f"method={method!r} is a point-load half-plane route; use method='closed' for widths")
    if method == "orthotropic":
        _check_orthotropic(fabric, scene)
    check_grid(fabric, scene, x, depth, method)
    if isinstance(n_window, bool) or not isinstance(n_window, (int, np.integer)) or not 1 <= n_window <= MAX_N_WINDOW:
        raise ValueError(f"n_window must be an integer in [1, {MAX_N_WINDOW}], got {n_window!r}")
    if method == "radial":
        check_radial(fabric, int(n_theta))
    else:  # n_theta is the radial route's only: one compile key for every other value
        n_theta = DEFAULT_N_THETA
    eager = is_concrete(fabric, scene, x, depth) and np.ndim(fabric.k0) == 0
    if rtol is not None:
        if not is_concrete(fabric, scene, x, depth):
            raise ValueError(
                "rtol mode chooses resolutions from concrete inputs: call it outside jit/vmap, or pass n_k and tail"
            )
        resolution = scene.resolution(fabric, x, depth, rtol, method=method)
    else:
        resolution = scene.resolution_for(int(n_k), tail, method=method)
        if eager and resolution.n_k:
            scene.check_resolution(fabric, x, depth, resolution, method=method)
    dt = _dtype(fabric)
    scene = scene.with_dtype(dt)
    if is_concrete(resolution.tail):  # a traced value: no compile key
        resolution = dataclasses.replace(resolution, tail=np.asarray(resolution.tail, dtype=dt))
    if not is_concrete(fabric, scene, x, depth, resolution):  # inside the caller's jit/vmap/grad: the caller's shapes
        xa, da = jnp.asarray(x, dtype=dt), jnp.asarray(depth, dtype=dt)
        out = _stress(
            fabric, scene, jnp.atleast_1d(xa), jnp.atleast_1d(da), method, int(n_theta), resolution, int(n_window)
        )
        return Stress(*(v.reshape(da.shape + xa.shape) for v in out))
    # eager: pad points and depths to bucket sizes (repeating the last value), so a new grid of a
    # similar size reuses a compiled program; the padding is cut off again on the host
    xn, dn = np.asarray(x, dtype=dt), np.asarray(depth, dtype=dt)
    x1, d1 = np.atleast_1d(xn), np.atleast_1d(dn)
    xp, dp = pad_to_bucket(x1), pad_to_bucket(d1)
    out = _stress(fabric, scene, xp, dp, method, int(n_theta), resolution, int(n_window))
    cut = lambda v: jax.device_put(
        np.ascontiguousarray(np.asarray(v)[: d1.size, : x1.size]).reshape(dn.shape + xn.shape)
    )
    return Stress(*(cut(v) for v in out))


def bucket_size(n: int) -> int:
    """The smallest of 1, 2, 3, 4, 6, 8, 12, ... (2^k and 3 * 2^k) >= ``n``: at most a third is padding."""
    if n <= 2:
        return max(n, 1)
    p = 1 << (int(n - 1).bit_length() - 1)  # the largest power of two below n
    return 3 * p // 2 if n <= 3 * p // 2 else 2 * p


def pad_to_bucket(a: np.ndarray) -> np.ndarray:
    """``a`` (1-D, non-empty) padded to :func:`bucket_size` by repeating its last entry."""
    n = bucket_size(a.size)
    return a if n == a.size or a.size == 0 else np.concatenate([a, np.full(n - a.size, a[-1], dtype=a.dtype)])


def sigma_yy(fabric: Fabric, scene, x, depth, **options):
    """Vertical stress sigma_yy (compression positive), shape ``depth.shape + x.shape``.

    Parameters
    ----------
    fabric, scene, x, depth, **options
        As for :func:`stress` (its routes and resolution keywords).

    Returns
    -------
    jax.Array
        ``stress(fabric, scene, x, depth, **options).yy``; int sigma_yy dx = P cos(angle) at every depth.
    """
    return stress(fabric, scene, x, depth, **options).yy


@functools.partial(jax.jit, static_argnames=("n_theta",))
def _halfplane_polar(fabric, theta, force, angle, n_theta):
    srr, om = halfplane.polar_radial(fabric, theta, force, angle, n_theta)
    ok = _valid(fabric)
    z = jnp.zeros_like(srr)
    return PolarResponse(*(jnp.where(ok, v, jnp.nan) for v in (srr, z, z, om)))


def halfplane_polar(fabric: Fabric, theta, force=1.0, angle=0.0, *, n_theta: int = DEFAULT_N_THETA) -> PolarResponse:
    """Half-plane response in polar form: r sigma_rr(theta), r omega(theta) (sigma_tt = sigma_rt = 0).

    r sigma_rr = (A cos theta + B sin theta) / s(theta) with s the directional compliance.

    Parameters
    ----------
    fabric : Fabric
        The packing's moments (admissible and stable: ValueError otherwise).
    theta : float or array_like
        Measured from the downward vertical (+y), positive towards +x, |theta| <= pi/2.
    force, angle, n_theta : float, float, int, optional
        P and its angle, as in :class:`~fabricfit.HalfPlane`; the force-balance integrals' trapezoid nodes.

    Returns
    -------
    PolarResponse
        sigma_tt and sigma_rt are zeros.
    """
    check_fabric_eager(fabric)
    check_scene(HalfPlane(force, angle))
    check_array("theta", theta)
    check_radial(fabric, int(n_theta))
    dt = _dtype(fabric)
    return _halfplane_polar(
        fabric, jnp.asarray(theta, dtype=dt), jnp.asarray(force, dtype=dt), jnp.asarray(angle, dtype=dt), int(n_theta)
    )


@jax.jit
def _fullplane_polar(fabric, theta, force, angle):
    out = fullplane.polar(fabric, theta, force, angle)
    ok = _valid(fabric)
    return PolarResponse(*(jnp.where(ok, v, jnp.nan) for v in out))


def fullplane_polar(fabric: Fabric, theta, force=1.0, angle=0.0) -> PolarResponse:
    """Infinite-plane point-force response (paper eq. d_j sigma_ij = f_i delta), compression positive.

    r sigma_rr, r sigma_tt, r sigma_rt, r omega; exact at and near isotropy (divided-difference potentials).

    Parameters
    ----------
    fabric : Fabric
        The packing's moments (admissible and stable: ValueError otherwise).
    theta : float or array_like
        From +y (the direction of a vertical force f = P (sin angle, cos angle)), positive towards +x.
    force, angle : float, optional
        P and its angle (finite).

    Returns
    -------
    PolarResponse
    """
    check_fabric_eager(fabric)
    check_array("theta", theta)
    if is_concrete(force, angle) and not (np.isfinite(force) and np.isfinite(angle)):
        raise ValueError("force and angle must be finite")
    dt = _dtype(fabric)
    return _fullplane_polar(
        fabric, jnp.asarray(theta, dtype=dt), jnp.asarray(force, dtype=dt), jnp.asarray(angle, dtype=dt)
    )
