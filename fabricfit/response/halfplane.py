"""Point force on the free surface of an anisotropic half-plane: the :class:`HalfPlane` scene and its routes.

**Radial route** (no roots). The response is a simple radial distribution,
    r sigma_rr = (A cos t + B sin t) / s(t),   sigma_tt = sigma_rt = 0,
t measured from the downward vertical, s(t) = v.S.v with v = (nx^2, ny^2, nx ny) and
n = (sin t, cos t) the directional compliance along the ray. A and B follow from force balance
on a half circle, P (sin psi, cos psi) = int_{-pi/2}^{pi/2} r sigma_rr n dt, whose integrands are
pi-periodic: the periodic trapezoid rule with ``n_theta`` nodes converges exponentially. In
Cartesian form sigma_yy = (A y + B x) y^2 / H(x, y), H = r^4 s(t) a homogeneous quartic.

**Spectral route** (Lekhnitskii roots). Fourier in x: two decaying modes per wavenumber,
    hat sigma_yy(k, y) = P cos psi (EC - lam m ES) - P sin psi lam ES,  lam = i k y,
with (EC, ES) from :func:`fabricfit.response.roots.exp_pair` (exact at the isotropic double root).
Scale-free in u = k y: sigma_yy = (1/(pi y)) Re int_0^U hat g(u) e^{i u x / y} du, integrated by
Gauss-Legendre with ``n_k`` nodes up to U = ``tail`` / min Im p_j.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric, compliance, reorientation
from ..guards import is_concrete
from ..kernels import SHAPES
from ..scenes import SENSOR_FLAG, SENSOR_KERNEL, WIDTHS, Resolution, Scene, disk_averaged
from .modes import halfplane_amplitudes
from .potentials import halfplane_coefficients, homogeneous_scale, window_stress
from .quadrature import (
    DEFAULT_N_K,
    DEFAULT_N_THETA,
    DEFAULT_TAIL,
    check_nodes,
    gauss_legendre01,
    nodes_for,
    reach,
    window_factor,
)
from .roots import factorise, slowest_decay, upper_factor


def ray_vector(theta):
    """Voigt dyad v = (nx^2, ny^2, nx ny) of the unit ray n = (sin t, cos t)."""
    nx, ny = jnp.sin(theta), jnp.cos(theta)
    return jnp.stack([nx * nx, ny * ny, nx * ny], -1)


def directional_compliance(S, theta):
    """s(t) = v.S.v: the axial compliance along the ray at angle t from the downward vertical."""
    v = ray_vector(theta)
    return jnp.einsum("...i,ij,...j->...", v, S, v)


def radial_coefficients(S, force, angle, n_theta: int = DEFAULT_N_THETA):
    """(A, B) of r sigma_rr = (A cos t + B sin t)/s(t) from force balance (trapezoid, n_theta nodes)."""
    t = -0.5 * jnp.pi + jnp.pi * (jnp.arange(n_theta, dtype=S.dtype) + 0.5) / n_theta
    inv_s = 1.0 / directional_compliance(S, t)
    w = jnp.pi / n_theta
    c, sn = jnp.cos(t), jnp.sin(t)
    icc = w * jnp.sum(c * c * inv_s)
    ics = w * jnp.sum(c * sn * inv_s)
    iss = w * jnp.sum(sn * sn * inv_s)
    fx, fy = force * jnp.sin(angle), force * jnp.cos(angle)
    det = icc * iss - ics * ics
    # [icc ics; ics iss] [A; B] = [fy; fx]
    a = (iss * fy - ics * fx) / det
    b = (icc * fx - ics * fy) / det
    return a, b


def _quartic_form(S, x, y):
    """H(x, y) = S11 x^4 + 2 S13 x^3 y + (2 S12 + S33) x^2 y^2 + 2 S23 x y^3 + S22 y^4 = r^4 s(t)."""
    return (
        S[0, 0] * x**4
        + 2 * S[0, 2] * x**3 * y
        + (2 * S[0, 1] + S[2, 2]) * x**2 * y**2
        + 2 * S[1, 2] * x * y**3
        + S[1, 1] * y**4
    )


def stress_radial(fabric: Fabric, force, angle, x, y, n_theta: int = DEFAULT_N_THETA):
    """(sxx, syy, sxy), compression positive, at (x, y) (broadcast against each other: a grid
    ``x[None, :], y[:, None]`` or flat points): sigma = (A y + B x) n n r^2/H."""
    S = compliance(fabric)
    a, b = radial_coefficients(S, force, angle, n_theta)
    xx = x
    h = _quartic_form(S, xx, y)
    at_load = h == 0  # x = y = 0: the delta itself
    amp = (a * y + b * xx) / jnp.where(at_load, 1.0, h)
    out = (amp * xx * xx, amp * y * y, amp * xx * y)
    return tuple(jnp.where(at_load, jnp.inf, v) for v in out)


def stress_orthotropic(fabric: Fabric, force, x, y):
    """(sxx, syy, sxy), compression positive, at (x, y) (broadcast: a grid or flat points) for an
    orthotropic fabric (S13 = S23 = 0) under a vertical point force: the radial route with its
    force-balance integral in closed form,

        sigma_yy = (P/pi) Pr sqrt(S + 2 Pr) y^3 / (x^4 + S x^2 y^2 + Pr^2 y^4),

    S = (2 S12 + S33)/S11, Pr = sqrt(S22/S11) (int du/(u^4 + S u^2 + Pr^2) = pi/(Pr sqrt(S + 2 Pr))),
    and sigma_xx, sigma_xy the same amplitude times x^2/y^2 and x/y. Real arithmetic, no roots; the
    caller guarantees the symmetry (a fit's orthotropic family) and the vertical load."""
    S = compliance(fabric)
    b = (2 * S[0, 1] + S[2, 2]) / S[0, 0]
    pr = jnp.sqrt(S[1, 1] / S[0, 0])
    amp = force / jnp.pi * pr * jnp.sqrt(b + 2 * pr)
    xx = x
    rho = homogeneous_scale(xx, y)  # degree -1: evaluated at (x, y)/rho, then / rho
    y, xx = y / rho, xx / rho
    h = xx**4 + b * xx**2 * y**2 + pr**2 * y**4
    at_load = h == 0  # x = y = 0: the delta itself
    a = amp * y / jnp.where(at_load, 1.0, h) / rho
    out = (a * xx * xx, a * y * y, a * xx * y)
    return tuple(jnp.where(at_load, jnp.inf, v) for v in out)


def polar_radial(fabric: Fabric, theta, force, angle, n_theta: int = DEFAULT_N_THETA):
    """r sigma_rr(t) and r omega(t) of the half-plane (sigma_tt = sigma_rt = 0)."""
    S = compliance(fabric)
    a, b = radial_coefficients(S, force, angle, n_theta)
    srr = (a * jnp.cos(theta) + b * jnp.sin(theta)) / directional_compliance(S, theta)
    # physical strain of the tension-positive stress -srr n n
    strain = jnp.einsum("ij,...j->...i", S, -srr[..., None] * ray_vector(theta))
    return srr, reorientation(fabric, strain)


def stress_spectral(fabric: Fabric, force, angle, x, y, widths=(), n_k: int = DEFAULT_N_K, tail: float = DEFAULT_TAIL):
    """(sxx, syy, sxy), compression positive, at (x, y) (broadcast: a grid or flat points) by the
    Fourier route, scale-free in u = k y; ``widths`` the windows of
    :func:`~fabricfit.response.quadrature.window_factor` (a number: a box; (shape, width): a sensor kernel).

    sigma(x, y) = (1/(pi y)) Re int_0^U hat sigma(u) Khat(u/y) e^{i u x/y} du. At depth 0 the
    field is returned as 0 off the load and inf on it (point load only).
    """
    S = compliance(fabric)
    s, q = upper_factor(S)
    beta, _, _ = slowest_decay(S)
    umax = tail / beta
    xg, wg = gauss_legendre01(int(n_k))
    u = umax * jnp.asarray(xg, dtype=umax.dtype)
    wu = umax * jnp.asarray(wg, dtype=umax.dtype)
    tx0, ty0 = -force * jnp.sin(angle), -force * jnp.cos(angle)
    amps = jax.vmap(
        lambda uu: jnp.stack(halfplane_amplitudes(S, s, q, uu, jnp.ones(1, dtype=u.dtype), tx0, ty0))[:, 0]
    )(u)
    x, y = jnp.broadcast_arrays(x, y)
    ys = jnp.where(y > 0, y, 1.0)
    kern = window_factor(u / ys[..., None], widths) * wu  # (..., nk)
    phase = jnp.exp(1j * (x / ys)[..., None] * u)  # (..., nk)
    out = []
    for c in range(3):
        val = -jnp.real(jnp.sum(phase * (kern * amps[:, c]), axis=-1)) / (jnp.pi * ys)
        surface = jnp.where(x == 0, jnp.inf, 0.0) if c == 1 else jnp.zeros_like(val)
        out.append(jnp.where(y > 0, val, surface))
    return tuple(out)


# ----------------------------------------------------------------------------- the scene
def route_stress(fabric: Fabric, scene, x, y, method, n_theta, resolution, n_window, factor=None):
    """(sxx, syy, sxy), compression positive, of the half-plane route ``method`` at (x, y) (broadcast):
    ``"closed"`` (complex potentials with exact window averages), ``"radial"``, ``"spectral"`` or
    ``"orthotropic"``; the closed-form half-plane part of every bounded scene too (``scene`` gives the force
    and the widths; ``factor``: the fabric's :class:`~fabricfit.response.roots.Factor` when the caller has it)."""
    if method == "radial":
        return stress_radial(fabric, scene.force, scene.angle, x, y, n_theta)
    if method == "orthotropic":
        return stress_orthotropic(fabric, scene.force, x, y)
    if method == "spectral":
        return stress_spectral(fabric, scene.force, scene.angle, x, y, scene.windows, resolution.n_k, resolution.tail)
    S, s, q, beta, _, _, _ = factor if factor is not None else factorise(compliance(fabric))
    b0, b1 = halfplane_coefficients(s, *scene.force_vector())
    mixture = scene.sensor_mixture(2 * n_window)  # a gaussian or Lucy sensor: a mixture of exact box averages
    if mixture is None:
        return tuple(-v for v in window_stress(s, q, b0, b1, x, y, scene.widths, beta, n_window))
    weights, widths, _ = mixture
    boxes = jax.vmap(lambda d: jnp.stack(window_stress(s, q, b0, b1, x, y, (*scene.widths, d), beta, n_window)))
    return tuple(-jnp.tensordot(weights, boxes(widths), axes=1))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HalfPlane(Scene):
    """Semi-infinite packing y >= 0 with a free surface y = 0 and a force on it at x = 0.

    Every field is a differentiable leaf. Routes (``method=``): ``"closed"`` (complex potentials, the default),
    ``"radial"`` and ``"orthotropic"`` (point load and sensors), ``"spectral"`` (Fourier modes: the one route
    with a resolution).

    Attributes
    ----------
    force : float or jax.Array
        P (per unit length), > 0.
    angle : float or jax.Array
        Radians from the downward vertical, towards +x; |angle| < pi/2.
    load_width : float, jax.Array or None
        None (a point force) or the width a > 0 of a uniform footprint.
    sensor_width : float, jax.Array or None
        None (point sensors) or the width d > 0 each value is averaged over.
    sensor_kernel : str
        The sensor's weight (static; :data:`fabricfit.kernels.SHAPES`, default ``"box"``: uniform over
        [x - d/2, x + d/2]); ``sensor_width`` is its width (:mod:`fabricfit.scenes`).
    surface : float or jax.Array
        Where the continuum's free surface (and the force) lies above the data's depth origin (default 0; a leaf):
        the field at depth y is the unmoved scene's at y + surface (a layer's base stays put:
        :meth:`~fabricfit.scenes.Scene.surfaced`); every depth + surface must be > 0. A grain network's surface row
        bonded in-row is a stiffer skin: ~0.3 grain diameters above the top row's centres (docs/discreteness.md).
    """

    kind: ClassVar[str] = "halfplane"
    leaves: ClassVar[tuple[str, ...]] = ("force", "angle", *WIDTHS, "surface")
    keys: ClassVar[tuple[str, ...]] = (*leaves, SENSOR_KERNEL)
    flags: ClassVar[dict] = {
        "force": "nominal force P",
        "angle": "force angle from the vertical (radians)",
        "load_width": "load footprint width",
        "sensor_width": "sensor (grain) width",
        **SENSOR_FLAG,
        "surface": "the continuum's free surface this far above the data's depth origin (a stiff surface row of "
        "grains: ~0.3 grain diameters; docs/discreteness.md)",
    }
    choices: ClassVar[dict] = {SENSOR_KERNEL: SHAPES}
    routes: ClassVar[tuple[str, ...]] = ("closed", "radial", "spectral", "orthotropic")

    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None
    sensor_kernel: str = dataclasses.field(default="box", metadata=dict(static=True))
    surface: jax.Array = 0.0

    @property
    def depth_limit(self):
        """The deepest admissible depth: none."""
        return jnp.inf

    def check_points(self, depth, x, loc, scene_src: str = "") -> None:
        """A half-plane takes every depth >= 0 (checked by every scene's rules) below a moved surface, a disk sensor
        a radius below the surface."""
        self.check_sensor(depth, lambda i: f"{loc(i)}: column depth")

    def route_for(self, family) -> str:
        """The real orthotropic closed form (:func:`stress_orthotropic`) for a family symmetric about the axes
        under a vertical point load with point sensors, else the general closed form."""
        vertical = is_concrete(self.angle) and bool(np.all(np.asarray(self.angle) == 0))
        return "orthotropic" if family.axis_symmetric and not self.windowed and vertical else "closed"

    def kernel_form(self, route: str):
        """One program for every half-plane fit question on point data, and one for windowed data: the general
        closed route (any fabric, any force angle), so a family, a free set, a nuisance or a force angle compiles
        nothing; every tangent and the offset derivative always (a fraction of a millisecond). Point data do not
        pay for window averages. One window of traced width, whichever it is: in a half-plane the point field
        averaged over the sensor window [x - a/2, x + a/2] is the field of a uniform load over [-a/2, a/2] at x, so
        a sensor width and a footprint width share one program; both together keep their own (two windows)."""
        w = self.widths
        one_box = len(w) == 1 and len(self.windows) == 1 and self.sensor_kernel == "box"
        scene = dataclasses.replace(self, load_width=None, sensor_width=w[0]) if one_box else self
        return scene, "closed", True

    @disk_averaged
    def stress_grid(self, fabric, x, depth, resolution, method, n_theta, n_window):
        return route_stress(fabric, self, x[None, :], depth[:, None], method, n_theta, resolution, n_window)

    @disk_averaged
    def stress_points(self, fabric, points, resolution, method, n_theta, n_window):
        x, y = points.x, points.depths[points.i_depth]
        return route_stress(fabric, self, x, y, method, n_theta, resolution, n_window)

    def _ratio(self, x, depth) -> float:
        d = np.atleast_1d(np.asarray(depth, dtype=float))
        d = d[d > 0]
        return reach(self, x) / float(d.min()) if d.size else 0.0

    def resolution(self, fabric, x, depth, rtol: float, method: str | None = None) -> Resolution:
        """The spectral route's (n_k, tail) for ``rtol``, scaled by the shallowest depth; none for the others."""
        if method != "spectral":
            return Resolution()
        return Resolution(*nodes_for(fabric, self._ratio(x, depth), rtol, "times the shallowest depth"))

    def check_resolution(self, fabric, x, depth, resolution: Resolution, method: str | None = None) -> None:
        if method == "spectral":
            check_nodes(fabric, self._ratio(x, depth), resolution.n_k, float(resolution.tail), stacklevel=6)

    def resolution_for(self, n_k: int, tail, method: str | None = None) -> Resolution:
        return Resolution(int(n_k), tail) if method == "spectral" else Resolution()

    def noun(self) -> str:
        return "half-plane"
