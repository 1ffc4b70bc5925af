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

from . import _fullplane, _halfplane, _layer, _potentials
from ._admissible import check_fabric, is_admissible, is_stable
from ._fabric import Fabric, is_concrete
from ._scenes import HalfPlane, Layer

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


METHODS = ("closed", "radial", "spectral")
DEFAULT_N_WINDOW = 8


class Stress(NamedTuple):
    """In-plane stress components, compression positive, each of shape ``depth.shape + x.shape``."""

    xx: jax.Array
    yy: jax.Array
    xy: jax.Array


class ResolutionWarning(UserWarning):
    """A spectral solve was asked for a resolution its error model says is too coarse."""


def _widths(scene):
    return tuple(w for w in (scene.load_width, scene.sensor_width) if w is not None)


def _spectral_scale_ratio(scene, x, depth):
    """max(|x| + window half-widths) / scale, with scale = min depth (half-plane) or h (layer)."""
    half = sum(float(np.max(np.asarray(w))) for w in _widths(scene)) / 2
    reach = float(np.max(np.abs(np.asarray(x, dtype=float)))) + half
    if isinstance(scene, Layer):
        return reach / float(np.min(np.asarray(scene.thickness)))
    d = np.atleast_1d(np.asarray(depth, dtype=float))
    d = d[d > 0]
    return reach / float(d.min()) if d.size else 0.0


MAX_TAIL = 40.0  # e^-40 = 4e-18: beyond float64's reach


def spectral_resolution(fabric: Fabric, scene, x, depth, rtol: float) -> tuple[int, float]:
    """(n_k, tail) that the error model says reach ``rtol`` (relative to the profile maximum).

    tail >= ln(1/rtol) + 2 decay lengths of the slowest mode (the truncated tail is below
    e^-tail); n_k from :func:`fabricfit._halfplane.spectral_nodes_needed`, rounded up to a power
    of two (similar calls share one compilation); then the tail is lengthened to the longest the
    error model lets those n_k nodes integrate (the cost is set by n_k, not by the tail:
    measured, ``python benchmarks/run.py``, the error at the same cost falls from 3e-8 to ~7e-13
    at rtol 1e-6), 3 % short of the model's edge and capped at 40. Concrete inputs only; pass the result to :func:`stress` as
    ``n_k=..., tail=...`` to jit, vmap or grad.
    """
    if not is_concrete(fabric, scene, x, depth):
        raise ValueError("spectral_resolution chooses resolutions from concrete inputs: call it outside jit/vmap/grad")
    if not (0 < rtol < 1):
        raise ValueError(f"rtol must lie in (0, 1), got {rtol}")
    ratio = _spectral_scale_ratio(scene, x, depth)
    tail = float(max(np.log(1.0 / rtol) + 2.0, 8.0))
    fabrics = [Fabric.from_array(a) for a in np.asarray(fabric.to_array()).reshape(-1, 8)]
    need = max(_halfplane.spectral_nodes_needed(f, ratio, tail) for f in fabrics)
    n_k = int(2 ** np.ceil(np.log2(need)))
    # the longest tail these n_k nodes still integrate: spectral_nodes_needed = ceil(c tail) + 32
    c = max((_halfplane.spectral_nodes_needed(f, ratio, 1e9) - 32) / 1e9 for f in fabrics)
    longest = 0.97 * (n_k - 32) / c if c > 0 else MAX_TAIL  # 3 % short of the edge: float32 roots differ slightly
    return n_k, float(min(max(tail, longest), MAX_TAIL))


def _resolve_spectral(fabric, scene, x, depth, n_k, tail, rtol):
    """Pick (n_k, tail) from ``rtol`` or check the given ones against the error model (eager only)."""
    if not is_concrete(fabric, scene, x, depth) or np.ndim(fabric.k0) != 0:
        if rtol is not None:
            raise ValueError("rtol mode chooses resolutions from concrete inputs: call it outside jit/vmap, or pass n_k and tail")
        return n_k, tail
    if rtol is not None:
        return spectral_resolution(fabric, scene, x, depth, rtol)
    ratio = _spectral_scale_ratio(scene, x, depth)
    need = _halfplane.spectral_nodes_needed(fabric, ratio, tail)
    if n_k < need:
        warnings.warn(
            f"spectral quadrature under-resolved for |x|/scale up to {ratio:.3g}: n_k={n_k} < {need} needed "
            f"(pass n_k={need} or more, rtol=..., or method='closed' for a half-plane)",
            ResolutionWarning,
            stacklevel=4,
        )
    return n_k, tail


def _check_radial(fabric, n_theta):
    """Warn (eager calls only) when the radial route's n_theta is below what 1e-12 needs (low friction)."""
    if not is_concrete(fabric) or np.ndim(fabric.k0) != 0:
        return
    need = _halfplane.radial_nodes_needed(fabric, 1e-12)
    if n_theta < need:
        warnings.warn(
            f"radial route under-resolved (rays: the fabric is near the low-friction limit): n_theta={n_theta} < {need} "
            f"needed for 1e-12 (pass n_theta={need}, or use method='closed')",
            ResolutionWarning,
            stacklevel=3,
        )


@functools.partial(jax.jit, static_argnames=("method", "n_theta", "n_k", "tail", "n_window"))
def _stress(fabric, scene, x, depth, method, n_theta, n_k, tail, n_window):
    widths = _widths(scene)
    if isinstance(scene, Layer):
        out = _layer.layer_stress(fabric, scene, x, depth, n_k, tail, n_window)
        inside = (depth >= 0) & (depth <= scene.thickness)
    elif method == "radial":
        out = _halfplane.stress_radial(fabric, scene.force, scene.angle, x, depth, n_theta)
        inside = depth >= 0
    elif method == "spectral":
        out = _halfplane.stress_spectral(fabric, scene.force, scene.angle, x, depth, widths, n_k, tail)
        inside = depth >= 0
    else:
        S = _halfplane.compliance(fabric)
        s, q = _halfplane.upper_factor(S)
        beta, _, _ = _halfplane.slowest_decay(S)
        b0, b1 = _potentials.halfplane_coefficients(s, *scene.force_vector())
        out = tuple(-v for v in _potentials.window_stress(s, q, b0, b1, x, depth, widths, beta, n_window))
        inside = depth >= 0
    if not widths and method != "spectral":  # the delta itself, at x = y = 0
        at_load = (x[None, :] == 0) & (depth[:, None] == 0)
        out = (out[0], jnp.where(at_load, jnp.inf, out[1]), out[2])
    ok = _valid(fabric) & jnp.all(jnp.isfinite(x)) & inside[:, None]
    return Stress(*(jnp.where(ok, v, jnp.nan) for v in out))


def _check_scene(scene):
    if not isinstance(scene, (HalfPlane, Layer)):
        raise TypeError(f"scene must be fabricfit.HalfPlane or fabricfit.Layer, got {type(scene).__name__}")
    names = ["force", "angle"] + (["thickness"] if isinstance(scene, Layer) else []) + ["load_width", "sensor_width"]
    for name in names:
        v = getattr(scene, name)
        if v is None or not is_concrete(v):
            continue
        a = np.asarray(v, dtype=float)
        if not np.all(np.isfinite(a)):
            raise ValueError(f"scene.{name} must be finite, got {a.ravel()[:3].tolist()}")
        if name in ("thickness", "load_width", "sensor_width") and np.any(a <= 0):
            raise ValueError(f"scene.{name} must be positive (use None for a point), got {a.ravel()[:3].tolist()}")
        if name == "angle" and np.any(np.abs(a) >= np.pi / 2):
            raise ValueError(f"scene.angle must lie in (-pi/2, pi/2) so the force pushes into the packing, got {a.ravel()[:3].tolist()}")


def stress(
    fabric: Fabric,
    scene,
    x,
    depth,
    *,
    method: str = "closed",
    n_theta: int = _halfplane.DEFAULT_N_THETA,
    n_k: int = _halfplane.DEFAULT_N_K,
    tail: float = _halfplane.DEFAULT_TAIL,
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
        sensor only) or ``"spectral"`` (Fourier modes). A layer always adds the spectrally
        integrated field reflected by its base to the closed-form half-plane.
      n_theta: trapezoid nodes of the radial route's force-balance integrals; an eager call warns
        (``ResolutionWarning``) below what 1e-12 needs (:func:`fabricfit._halfplane.radial_nodes_needed`).
      n_k, tail: Gauss-Legendre nodes and truncation (in decay lengths of the slowest mode) of
        spectral quadratures; an eager call warns (``ResolutionWarning``) when n_k is below what
        the error model needs.
      n_window: Gauss-Legendre nodes for windows narrower than y min Im p / 4.
      rtol: if given (eager calls only), choose n_k and tail from this requested accuracy.

    Returns:
      ``Stress(xx, yy, xy)``; int sigma_yy dx = P cos(angle) at every depth.
    """
    if method not in METHODS:
        raise ValueError(f"method must be one of {METHODS}, got {method!r}")
    _check_scene(scene)
    if method == "radial" and (isinstance(scene, Layer) or _widths(scene)):
        raise ValueError("method='radial' is the point-load half-plane route; use method='closed' for widths or layers")
    _check_fabric_eager(fabric)
    _check_array("x", x)
    _check_array("depth", depth, nonnegative=True)
    if isinstance(scene, Layer) and is_concrete(depth, scene.thickness):
        h = float(np.min(np.asarray(scene.thickness)))
        if np.any(np.asarray(depth) > h * (1 + 1e-12)):
            raise ValueError(f"depth must lie in [0, thickness={h:g}], got {float(np.max(depth)):g}")
    if method == "radial":
        _check_radial(fabric, int(n_theta))
    if isinstance(scene, Layer) or method == "spectral":
        n_k, tail = _resolve_spectral(fabric, scene, x, depth, int(n_k), float(tail), rtol)
    dt = _dtype(fabric)
    xa, da = jnp.asarray(x, dtype=dt), jnp.asarray(depth, dtype=dt)
    scene = jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dt), scene)
    out = _stress(fabric, scene, jnp.atleast_1d(xa), jnp.atleast_1d(da), method, int(n_theta), int(n_k), float(tail), int(n_window))
    return Stress(*(v.reshape(da.shape + xa.shape) for v in out))


def sigma_yy(fabric: Fabric, scene, x, depth, **options):
    """Vertical stress sigma_yy (compression positive), shape ``depth.shape + x.shape``.

    ``stress(fabric, scene, x, depth, **options).yy``; see :func:`stress` for the scenes, routes
    and resolution options. int sigma_yy dx = P cos(angle) at every depth.
    """
    return stress(fabric, scene, x, depth, **options).yy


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
    _check_radial(fabric, int(n_theta))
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
