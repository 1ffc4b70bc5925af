"""Public point-force responses: validation at the edge, jit-compiled physics inside.

Eager calls (concrete arrays) check their input and raise a one-line ``ValueError`` naming the
problem. Under ``jax.jit``/``vmap``/``grad`` nothing can be raised; instead the result is NaN
wherever the fabric is inadmissible or unstable, or a depth is negative or NaN.
"""

from __future__ import annotations

import functools
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric, check_fabric, compliance, is_admissible, is_stable
from ..fabric.admissible import rounding_tol
from ..guards import is_concrete
from ..scenes import HalfPlane, check_scene
from . import fullplane, halfplane, layer, potentials
from .quadrature import DEFAULT_N_K, DEFAULT_N_THETA, DEFAULT_TAIL, check_radial, resolve_spectral, uses_spectral
from .roots import slowest_decay, upper_factor

ADMISSIBLE_TOL = 1e-9


class PolarResponse(NamedTuple):
    """r times the polar stresses (compression positive) and r times the grain reorientation."""

    sigma_rr: jax.Array
    sigma_tt: jax.Array
    sigma_rt: jax.Array
    omega: jax.Array


def _dtype(fabric):
    """Working precision: that of the fabric's moments (float64 unless they are all float32). By the
    moments' dtypes, not JAX's promotion: a weakly typed moment (a Python float, ``jnp.asarray(0.2)``)
    promotes with float32 to float32, which ran ``Fabric(k0=2.0, ...)`` in single precision."""
    dts = [np.dtype(getattr(v, "dtype", None) or np.result_type(v)) for v in jax.tree_util.tree_leaves(fabric)]
    return jnp.float32 if dts and all(d == np.float32 for d in dts) else jnp.float64


def _valid(fabric):
    return is_admissible(fabric, rounding_tol(_dtype(fabric), ADMISSIBLE_TOL)) & is_stable(fabric)


def _check_array(name, v, nonnegative=False):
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


def _check_fabric_eager(fabric):
    if not isinstance(fabric, Fabric):
        raise TypeError(f"fabric must be a fabricfit.Fabric, got {type(fabric).__name__}")
    if is_concrete(fabric):
        check_fabric(fabric, ADMISSIBLE_TOL)


METHODS = ("closed", "radial", "spectral", "orthotropic")
ORTHOTROPIC_TOL = 1e-12  # |k2|, |kb2|, |kb4| (relative to k0 + kb0) an eager orthotropic call accepts
DEFAULT_N_WINDOW = 8


class Stress(NamedTuple):
    """In-plane stress components, compression positive, each of shape ``depth.shape + x.shape``."""

    xx: jax.Array
    yy: jax.Array
    xy: jax.Array


def _halfplane_route(fabric, scene, x, y, method, n_theta, n_k, tail, n_window):
    """(sxx, syy, sxy) of a half-plane route at (x, y), broadcast against each other (a grid or points)."""
    if method == "radial":
        return halfplane.stress_radial(fabric, scene.force, scene.angle, x, y, n_theta)
    if method == "orthotropic":
        return halfplane.stress_orthotropic(fabric, scene.force, x, y)
    if method == "spectral":
        return halfplane.stress_spectral(fabric, scene.force, scene.angle, x, y, scene.widths, n_k, tail)
    S = compliance(fabric)
    s, q = upper_factor(S)
    beta, _, _ = slowest_decay(S)
    b0, b1 = potentials.halfplane_coefficients(s, *scene.force_vector())
    return tuple(-v for v in potentials.window_stress(s, q, b0, b1, x, y, scene.widths, beta, n_window))


def _masked(fabric, scene, out, x, y, method):
    """The field with inf at the point load itself and NaN where the fabric is not a valid packing, x is not
    finite or a depth lies outside the scene (x and y broadcast against the field)."""
    inside = (y >= 0) & (y <= scene.depth_limit)
    if not scene.widths and method != "spectral":  # the delta itself, at x = y = 0
        at_load = (x == 0) & (y == 0)
        out = (out[0], jnp.where(at_load, jnp.inf, out[1]), out[2])
    ok = _valid(fabric) & jnp.all(jnp.isfinite(x)) & inside
    return Stress(*(jnp.where(ok, v, jnp.nan) for v in out))


@functools.partial(jax.jit, static_argnames=("method", "n_theta", "n_k", "n_window", "n_transfer"))
def _stress(fabric, scene, x, depth, method, n_theta, n_k, tail, n_window, n_transfer=None):
    X, Y = x[None, :], depth[:, None]
    if scene.has_base:
        out = layer.layer_stress(fabric, scene, x, depth, n_k, tail, n_window, n_transfer)
    else:
        out = _halfplane_route(fabric, scene, X, Y, method, n_theta, n_k, tail, n_window)
    return _masked(fabric, scene, out, X, Y, method)


def stress_points(fabric, scene, points, *, method="closed", n_theta=DEFAULT_N_THETA, n_k=DEFAULT_N_K,
                  tail=DEFAULT_TAIL, n_window=DEFAULT_N_WINDOW, n_transfer=None) -> Stress:  # fmt: skip
    """The stress at scattered points (x_i, depths[i_depth_i]) (:class:`~fabricfit.response.Points`), each
    component of shape (N,): what a fit evaluates at its data points. Unchecked (it runs inside the fit's jit;
    :func:`stress` is the checked, eager entry) with :func:`stress`'s routes and resolution options. A layer's
    reflected field is solved at the distinct depths only (:func:`fabricfit.response.layer.layer_stress_points`):
    nothing of size N x (distinct positions) is formed."""
    dt = _dtype(fabric)
    scene = scene.with_dtype(dt)
    depths, i_depth = jnp.asarray(points.depths, dtype=dt), jnp.asarray(points.i_depth)
    x = jnp.asarray(points.x, dtype=dt)
    y = depths[i_depth]
    if scene.has_base:
        if n_transfer is None and is_concrete(tail):
            n_transfer = layer.transfer_nodes(int(n_k), float(tail))
        out = layer.layer_stress_points(fabric, scene, x, depths, i_depth, int(n_k), tail, n_window, n_transfer)
    else:
        out = _halfplane_route(fabric, scene, x, y, method, n_theta, n_k, tail, n_window)
    return _masked(fabric, scene, out, x, y, method)


def _check_orthotropic(fabric, scene):
    """Eager calls of the orthotropic route: the fabric symmetric about both axes, the load vertical."""
    if is_concrete(scene.angle) and np.any(np.asarray(scene.angle) != 0):
        raise ValueError("method='orthotropic' needs a vertical load (angle 0); use method='closed'")
    if is_concrete(fabric):
        scale = np.abs(np.asarray(fabric.k0)) + np.abs(np.asarray(fabric.kb0))
        off = max(float(np.max(np.abs(np.asarray(getattr(fabric, k))) / scale)) for k in ("k2", "kb2", "kb4"))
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

    Args:
      fabric: the packing's moments.
      scene: ``HalfPlane(force, angle, load_width, sensor_width)`` or
        ``Layer(thickness, base, force, angle, load_width, sensor_width)``.
      x: horizontal positions (scalar or 1-D), same length unit as depth.
      depth: depths y >= 0 (and <= thickness in a layer), scalar or 1-D.
      method: half-plane route: ``"closed"`` (complex potentials with exact window averages,
        the default), ``"radial"`` (the root-free simple radial distribution; point load and
        sensor only), ``"spectral"`` (Fourier modes) or ``"orthotropic"`` (the real closed form of an
        orthotropic fabric, kb2 = kb4 = k2 = 0, under a vertical point load with point sensors: no
        roots, no complex arithmetic; the fitter's fast path for the orthotropic families). A layer
        always adds the spectrally integrated field reflected by its base to the closed-form half-plane.
      n_theta: trapezoid nodes of the radial route's force-balance integrals; an eager call warns
        (``ResolutionWarning``) below what 1e-12 needs (:func:`fabricfit.response.quadrature.radial_nodes_needed`).
      n_k, tail: Gauss-Legendre nodes and truncation (in decay lengths of the slowest mode) of
        spectral quadratures; an eager call warns (``ResolutionWarning``) when n_k is below what
        the error model needs. Ignored by the routes without a wavenumber integral (a closed or
        radial half-plane), so a caller may always pass the resolution it holds.
      n_window: Gauss-Legendre nodes for windows narrower than y min Im p / 4.
      rtol: if given (eager calls only), choose n_k and tail from this requested accuracy.

    Returns:
      ``Stress(xx, yy, xy)``; int sigma_yy dx = P cos(angle) at every depth.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    check_scene(scene)
    if method in ("radial", "orthotropic") and (scene.has_base or scene.widths):
        raise ValueError(
            f"method={method!r} is a point-load half-plane route; use method='closed' for widths or layers"
        )
    if method == "orthotropic":
        _check_orthotropic(fabric, scene)
    _check_fabric_eager(fabric)
    _check_array("x", x)
    _check_array("depth", depth, nonnegative=True)
    if scene.has_base and is_concrete(depth, scene.thickness):
        h = float(np.min(np.asarray(scene.thickness)))
        if np.any(np.asarray(depth) > h * (1 + 1e-12)):
            raise ValueError(f"depth must lie in [0, thickness={h:g}], got {float(np.max(depth)):g}")
    if method == "radial":
        check_radial(fabric, int(n_theta))
    else:  # n_theta is the radial route's only: one compile key for every other value
        n_theta = DEFAULT_N_THETA
    n_transfer = None  # a layer's transfer solver on every node (the half-plane routes have none)
    if uses_spectral(scene, method):
        n_k, tail = resolve_spectral(fabric, scene, x, depth, int(n_k), float(tail), rtol)
        n_transfer = layer.transfer_nodes(n_k, tail) if scene.has_base else None
    else:  # n_k and tail do not enter the closed and radial routes: any value may be passed
        n_k, tail = DEFAULT_N_K, DEFAULT_TAIL
    dt = _dtype(fabric)
    scene = scene.with_dtype(dt)
    tail = tail if not is_concrete(tail) else np.asarray(tail, dtype=dt)  # a traced value: no compile key
    if not is_concrete(fabric, scene, x, depth, tail):  # inside the caller's jit/vmap/grad: the caller's shapes
        xa, da = jnp.asarray(x, dtype=dt), jnp.asarray(depth, dtype=dt)
        out = _stress(
            fabric, scene, jnp.atleast_1d(xa), jnp.atleast_1d(da), method, int(n_theta), int(n_k), tail, int(n_window),
            n_transfer,
        )  # fmt: skip
        return Stress(*(v.reshape(da.shape + xa.shape) for v in out))
    # eager: pad points and depths to bucket sizes (repeating the last value), so a new grid of a
    # similar size reuses a compiled program; the padding is cut off again on the host
    xn, dn = np.asarray(x, dtype=dt), np.asarray(depth, dtype=dt)
    x1, d1 = np.atleast_1d(xn), np.atleast_1d(dn)
    xp, dp = pad_to_bucket(x1), pad_to_bucket(d1)
    out = _stress(fabric, scene, xp, dp, method, int(n_theta), int(n_k), tail, int(n_window), n_transfer)
    cut = lambda v: jax.device_put(
        np.ascontiguousarray(np.asarray(v)[: d1.size, : x1.size]).reshape(dn.shape + xn.shape)
    )
    return Stress(*(cut(v) for v in out))


def bucket_size(n: int) -> int:
    """The smallest of 1, 2, 3, 4, 6, 8, 12, 16, 24, ... (2^k and 3 * 2^k) that holds ``n``: at most
    a third of a padded axis is padding, and a handful of sizes cover every grid."""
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

    ``stress(fabric, scene, x, depth, **options).yy``; see :func:`stress` for the scenes, routes
    and resolution options. int sigma_yy dx = P cos(angle) at every depth.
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

    theta is measured from the downward vertical (+y), positive towards +x, |theta| <= pi/2.
    r sigma_rr = (A cos theta + B sin theta) / s(theta) with s the directional compliance.
    """
    _check_fabric_eager(fabric)
    check_scene(HalfPlane(force, angle))
    _check_array("theta", theta)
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
    """Infinite-plane point-force response (paper eq. d_j sigma_ij = f_i delta): r sigma_rr, r sigma_tt,
    r sigma_rt, r omega.

    theta from +y (the direction of a vertical force f = P (sin angle, cos angle)), positive
    towards +x; compression positive; exact at and near isotropy (divided-difference potentials).
    """
    _check_fabric_eager(fabric)
    _check_array("theta", theta)
    if is_concrete(force, angle) and not (np.isfinite(force) and np.isfinite(angle)):
        raise ValueError("force and angle must be finite")
    dt = _dtype(fabric)
    return _fullplane_polar(
        fabric, jnp.asarray(theta, dtype=dt), jnp.asarray(force, dtype=dt), jnp.asarray(angle, dtype=dt)
    )
