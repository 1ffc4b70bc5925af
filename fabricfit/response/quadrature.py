"""Quadrature rules and their error models: how many nodes a requested accuracy needs.

* Gauss-Legendre on [0, 1] (composite for many nodes) for the spectral integrals over u = k y;
* the Fourier factor of uniform windows (load footprint, sensor);
* error models: :func:`spectral_nodes_needed` (Gauss-Legendre over an oscillating, decaying
  integrand), :func:`radial_nodes_needed` (the radial route's periodic trapezoid rule), and
  :func:`spectral_resolution`, which turns a requested ``rtol`` into ``(n_k, tail)``.
"""

from __future__ import annotations

import functools
import warnings

import jax
import jax.numpy as jnp
import numpy as np

from ..cache import traced_once
from ..fabric import Fabric, compliance
from ..guards import is_concrete
from ..kernels import fourier_factor
from ..scenes import ResolutionWarning  # noqa: F401  (defined with the scenes, raised here and there)
from .roots import slowest_decay

DEFAULT_N_THETA = 256
DEFAULT_N_K = 512
DEFAULT_TAIL = 36.0
MAX_TAIL = 40.0  # e^-40 = 4e-18: beyond float64's reach
MAX_RTOL_N_K = 2**17  # the most nodes rtol= picks by itself (memory and time grow linearly in n_k)


GL_PANEL = 1024  # nodes per panel above which the rule is composite


@functools.lru_cache(maxsize=32)
def gauss_legendre01(n: int):
    """Gauss-Legendre nodes and weights on [0, 1] (n of them, or a few more when composite); composite
    (equal panels of <= GL_PANEL nodes) for large n.

    Nodes from scipy.special.roots_legendre (accurate weights; numpy's leggauss loses ~1e-6
    relative at n = 4096 and costs O(n^3)). Panels of >= 512 nodes integrate oscillations with
    the same node density as one global rule, so the error model does not change, and the cost
    of making the rule stays O(n).
    """
    from scipy.special import roots_legendre

    panels = -(-int(n) // GL_PANEL)
    m = -(-int(n) // panels)
    t, w = roots_legendre(m)
    t, w = 0.5 * (t + 1.0), 0.5 * w
    x = ((np.arange(panels)[:, None] + t[None, :]) / panels).ravel()
    return x, np.tile(w / panels, panels)


SENSOR_REACH = {"gaussian": 3.0, "lucy": 1.0, "disk": 1.0}  # a mixed sensor's reach in its widths (:func:`reach`)


def window_factor(k, windows):
    """Fourier factor of successive windows: a number w is a box, sinc(k w / 2); a pair (shape, w) a sensor kernel
    of :data:`fabricfit.kernels.SHAPES` but the disk (the table of :mod:`fabricfit.kernels`)."""
    out = jnp.ones_like(k)
    for window in windows:
        shape, w = window if isinstance(window, tuple) else ("box", window)
        out = out * fourier_factor(shape, k * w, jnp)
    return out


def radial_nodes_needed(fabric: Fabric, rtol: float = 1e-12) -> int:
    """Trapezoid nodes the radial route needs to reach ``rtol``.

    Its pi-periodic integrands 1/s(t) are analytic in the strip |Im t| < d, d = min_j Im arctan p_j (s vanishes
    where tan t = p_j, the roots of H(p, 1) = 0), so the rule's error falls as e^{-2 n d}:
    n >= (ln(1/rtol) + 2) / (2 d). Low friction (r -> 0) brings the roots to the real axis (rays) and d -> 0.
    Concrete inputs (numpy roots).

    Parameters
    ----------
    fabric : Fabric
        One concrete fabric.
    rtol : float
        The relative accuracy asked for.

    Returns
    -------
    int
        The number of nodes n (2**31 - 1 when a root is real, d = 0).
    """
    S = np.asarray(_compliance(fabric.host_array()), dtype=float)
    p = np.roots([S[0, 0], 2 * S[0, 2], 2 * S[0, 1] + S[2, 2], 2 * S[1, 2], S[1, 1]])
    d = float(np.min(np.abs(np.imag(np.arctan(p.astype(complex))))))
    return int(np.ceil((np.log(1.0 / rtol) + 2.0) / (2.0 * max(d, 1e-300)))) if d > 0 else 2**31 - 1


@jax.jit
def _compliance(moments):
    return compliance(Fabric.from_array(moments))


@traced_once
def _root_summary(moments):
    """(min Im p, max |Re p|, max |p|) of one fabric's upper roots, in one compiled call (the error
    models run on concrete fabrics before every eager spectral solve)."""
    return jnp.stack(slowest_decay(compliance(Fabric.from_array(moments))))


@functools.lru_cache(maxsize=1024)
def _summary_of(dtype: str, moments: tuple) -> tuple[float, float, float]:
    """:func:`_root_summary` of the moments (eight host floats) in ``dtype``, remembered: a resolution is chosen,
    refined and checked on the same fabrics several times in a fit and its figure."""
    return tuple(float(v) for v in np.asarray(_root_summary(np.asarray(moments, dtype=dtype))))


def _summaries(fabric: Fabric) -> list[tuple[float, float, float]]:
    """:func:`_root_summary` of each fabric of a concrete (batch of) fabric(s), in the fabric's own dtype."""
    a = fabric.host_array()
    return [_summary_of(a.dtype.str, tuple(row)) for row in a.reshape(-1, 8).tolist()]


def root_summary(moments) -> tuple[float, float, float]:
    """(min Im p, max |Re p|, max |p|) of one fabric's upper Lekhnitskii roots (eight moments; host floats)."""
    a = np.asarray(moments, dtype=float)
    if a.shape != (8,):
        raise ValueError(f"root_summary needs eight moments, got shape {a.shape}")
    return _summary_of(a.dtype.str, tuple(a.tolist()))


def _nodes_needed(summary, x_over_scale: float, tail: float) -> int:
    """:func:`spectral_nodes_needed` of a fabric whose :func:`_root_summary` is ``summary``."""
    beta, re_max, _ = summary
    umax = tail / beta
    return int(np.ceil(0.35 * umax * (x_over_scale + re_max))) + 32


def spectral_nodes_needed(fabric: Fabric, x_over_scale: float, tail: float = DEFAULT_TAIL) -> int:
    """Gauss-Legendre nodes a spectral quadrature needs for |x| (plus window half-widths) <= x_over_scale * scale.

    The integrand oscillates as e^{i u (x/scale + Re p)} over [0, U], U = tail / min Im p (scale = y
    for the half-plane route, h for the field reflected by a layer's base). The model,
    n_k >= 0.35 U (x_over_scale + max |Re p|) + 32 for ~1e-12 of the profile maximum, is calibrated
    by ``benchmarks/halfplane_accuracy.py`` (its numbers are in docs/accuracy.md).

    Parameters
    ----------
    fabric : Fabric
        One concrete fabric.
    x_over_scale : float
        The reach |x| (plus the windows' half-widths) in units of the length scale.
    tail : float
        The truncation U min Im p of the integral, in decay lengths of the slowest mode.

    Returns
    -------
    int
        The number of Gauss-Legendre nodes n_k.
    """
    summaries = _summaries(fabric)
    if len(summaries) != 1:
        raise ValueError(f"spectral_nodes_needed takes one fabric, got a batch of {len(summaries)}")
    return _nodes_needed(summaries[0], x_over_scale, tail)


def reach(scene, x) -> float:
    """max |x| plus the windows' half-widths (a gaussian sensor's 3 deviations, a Lucy kernel's or a disk's
    radius): how far from the load the field is needed."""
    half = sum(float(np.max(np.asarray(w))) for w in scene.widths) / 2
    if scene.sensor_width is not None and scene.sensor_kernel in SENSOR_REACH:
        half += SENSOR_REACH[scene.sensor_kernel] * float(np.max(np.asarray(scene.sensor_width)))
    return float(np.max(np.abs(np.asarray(x, dtype=float)))) + half


def nodes_for(fabric: Fabric, ratio: float, rtol: float, scale_words: str) -> tuple[int, float]:
    """(n_k, tail) that the error model says reach ``rtol`` (relative to the profile maximum) for positions up to
    ``ratio`` times the spectral integral's length scale (a scene's choice: the shallowest depth of a half-plane,
    a layer's thickness; ``scale_words`` names it in the error).

    tail >= ln(1/rtol) + 2 decay lengths of the slowest mode (the truncated tail is below
    e^-tail); n_k from :func:`spectral_nodes_needed`, rounded up to a power
    of two (similar calls share one compilation); then the tail is lengthened to the longest the
    error model lets those n_k nodes integrate (the cost is set by n_k, not by the tail; the
    docs/performance.md gives the measured gain), 3 % short of the model's edge and capped
    at 40. A batch of fabrics takes the finest any needs. Concrete inputs only.
    """
    if not is_concrete(fabric):
        raise ValueError("spectral_resolution chooses resolutions from concrete inputs: call it outside jit/vmap/grad")
    if not (0 < rtol < 1):
        raise ValueError(f"rtol must lie in (0, 1), got {rtol}")
    tail = float(max(np.log(1.0 / rtol) + 2.0, 8.0))
    summaries = _summaries(fabric)
    need = max(_nodes_needed(s, ratio, tail) for s in summaries)
    n_k = int(2 ** np.ceil(np.log2(need)))
    if n_k > MAX_RTOL_N_K:
        raise ValueError(
            f"positions reach {ratio:.3g} {scale_words}: rtol={rtol:g} would need n_k = {n_k} wavenumber nodes "
            f"(more than {MAX_RTOL_N_K}); keep x where the data are, or pass n_k= and tail= yourself"
        )
    # the longest tail these n_k nodes still integrate: spectral_nodes_needed = ceil(c tail) + 32
    c = max((_nodes_needed(s, ratio, 1e9) - 32) / 1e9 for s in summaries)
    longest = 0.97 * (n_k - 32) / c if c > 0 else MAX_TAIL  # 3 % short of the edge: float32 roots differ slightly
    return n_k, float(min(max(tail, longest), MAX_TAIL))


def check_nodes(fabric, ratio: float, n_k: int, tail: float, stacklevel: int = 4) -> None:
    """Warn (``ResolutionWarning``) when ``n_k`` nodes are below what the error model needs for positions up to
    ``ratio`` length scales (concrete, single fabrics only)."""
    if not is_concrete(fabric) or np.ndim(fabric.k0) != 0:
        return
    need = spectral_nodes_needed(fabric, ratio, tail)
    if n_k < need:
        warnings.warn(
            f"spectral quadrature under-resolved for |x|/scale up to {ratio:.3g}: n_k={n_k} < {need} needed "
            f"(pass n_k={need} or more, rtol=..., or method='closed' for a half-plane)",
            ResolutionWarning,
            stacklevel=stacklevel,
        )


def spectral_resolution(fabric: Fabric, scene, x, depth, rtol: float) -> tuple[int, float]:
    """(n_k, tail) that the error model says reach ``rtol`` for ``scene``'s spectral part.

    The scene's :meth:`~fabricfit.scenes.Scene.resolution`, for the spectral route of a half-plane; concrete
    inputs only; pass the result to :func:`fabricfit.stress` as ``n_k=..., tail=...`` to jit, vmap or grad.

    Parameters
    ----------
    fabric, scene, x, depth
        As for :func:`fabricfit.stress` (concrete).
    rtol : float
        The requested relative accuracy.

    Returns
    -------
    n_k : int
        Wavenumber nodes (a box: modes).
    tail : float
        Truncation, in decay lengths of the slowest mode.

    Raises
    ------
    ValueError
        Under a trace (jit, vmap, grad).
    """
    if not is_concrete(fabric, scene, x, depth):
        raise ValueError("spectral_resolution chooses resolutions from concrete inputs: call it outside jit/vmap/grad")
    r = scene.resolution(fabric, x, depth, rtol, method="spectral")
    return int(r.n_k), float(r.tail)


def check_radial(fabric, n_theta):
    """Warn (eager calls only) when the radial route's n_theta is below what 1e-12 needs (low friction)."""
    if not is_concrete(fabric) or np.ndim(fabric.k0) != 0:
        return
    need = radial_nodes_needed(fabric, 1e-12)
    if n_theta < need:
        warnings.warn(
            f"radial route under-resolved (rays: the fabric is near the low-friction limit): n_theta={n_theta} < "
            f"{need} "
            f"needed for 1e-12 (pass n_theta={need}, or use method='closed')",
            ResolutionWarning,
            stacklevel=3,
        )
