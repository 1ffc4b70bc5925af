"""Point force on the free surface of an anisotropic half-plane: two independent routes.

**Radial route** (no roots). The response is a simple radial distribution,
    r sigma_rr = (A cos t + B sin t) / s(t),   sigma_tt = sigma_rt = 0,
t measured from the downward vertical, s(t) = v.S.v with v = (nx^2, ny^2, nx ny) and
n = (sin t, cos t) the directional compliance along the ray. A and B follow from force balance
on a half circle, P (sin psi, cos psi) = int_{-pi/2}^{pi/2} r sigma_rr n dt, whose integrands are
pi-periodic: the periodic trapezoid rule with ``n_theta`` nodes converges exponentially. In
Cartesian form sigma_yy = (A y + B x) y^2 / H(x, y), H = r^4 s(t) a homogeneous quartic.

**Spectral route** (Lekhnitskii roots). Fourier in x: two decaying modes per wavenumber,
    hat sigma_yy(k, y) = P cos psi (EC - lam m ES) - P sin psi lam ES,  lam = i k y,
with (EC, ES) from :func:`fabricfit._roots.exp_pair` (exact at the isotropic double root).
Scale-free in u = k y: sigma_yy = (1/(pi y)) Re int_0^U hat g(u) e^{i u x / y} du, integrated by
Gauss-Legendre with ``n_k`` nodes up to U = ``tail`` / min Im p_j.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ._fabric import Fabric
from ._roots import exp_pair, upper_factor
from ._stiffness import compliance, reorientation

DEFAULT_N_THETA = 256
DEFAULT_N_K = 512
DEFAULT_TAIL = 36.0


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
    return (S[0, 0] * x**4 + 2 * S[0, 2] * x**3 * y + (2 * S[0, 1] + S[2, 2]) * x**2 * y**2
            + 2 * S[1, 2] * x * y**3 + S[1, 1] * y**4)


def sigma_yy_radial(fabric: Fabric, force, angle, x, depth, n_theta: int = DEFAULT_N_THETA):
    """sigma_yy = (A y + B x) y^2 / H(x, y) on the grid depth x x (compression positive)."""
    S = compliance(fabric)
    a, b = radial_coefficients(S, force, angle, n_theta)
    y, xx = depth[:, None], x[None, :]
    h = _quartic_form(S, xx, y)
    at_load = h == 0  # x = y = 0: the delta itself
    hs = jnp.where(at_load, 1.0, h)
    return jnp.where(at_load, jnp.inf, (a * y + b * xx) * y * y / hs)


def polar_radial(fabric: Fabric, theta, force, angle, n_theta: int = DEFAULT_N_THETA):
    """r sigma_rr(t) and r omega(t) of the half-plane (sigma_tt = sigma_rt = 0)."""
    S = compliance(fabric)
    a, b = radial_coefficients(S, force, angle, n_theta)
    srr = (a * jnp.cos(theta) + b * jnp.sin(theta)) / directional_compliance(S, theta)
    # physical strain of the tension-positive stress -srr n n
    strain = jnp.einsum("ij,...j->...i", S, -srr[..., None] * ray_vector(theta))
    return srr, reorientation(fabric, strain)


@functools.lru_cache(maxsize=32)
def _gauss_legendre01(n: int):
    x, w = np.polynomial.legendre.leggauss(n)
    return 0.5 * (x + 1.0), 0.5 * w


def spectral_kernel(fabric: Fabric, force, angle, n_k: int = DEFAULT_N_K, tail: float = DEFAULT_TAIL):
    """Nodes u, weights w (on [0, U]) and hat g(u) of the scale-free half-plane transform."""
    S = compliance(fabric)
    s, q = upper_factor(S)
    m, w2 = 0.5 * s, 0.25 * s * s - q
    # decay rate of the slowest mode; U only sets the truncation (no gradient needed through it)
    wr = jnp.sqrt(jax.lax.stop_gradient(w2))
    beta = jnp.minimum(jnp.imag(jax.lax.stop_gradient(m) + wr), jnp.imag(jax.lax.stop_gradient(m) - wr))
    umax = tail / beta
    xg, wg = _gauss_legendre01(int(n_k))
    u = umax * jnp.asarray(xg, dtype=umax.dtype)
    wu = umax * jnp.asarray(wg, dtype=umax.dtype)
    lam = 1j * u
    ec, es = exp_pair(lam, m, w2)
    g = force * jnp.cos(angle) * (ec - lam * m * es) - force * jnp.sin(angle) * lam * es
    return u, wu, g


def spectral_nodes_needed(fabric: Fabric, x_over_y_max: float, tail: float = DEFAULT_TAIL) -> int:
    """Gauss-Legendre nodes the spectral route needs for |x|/y <= x_over_y_max (error model).

    The integrand oscillates as e^{i u (x/y + Re p)} over [0, U], U = tail / min Im p; measured
    (benchmarks/halfplane_accuracy.py): the route is accurate to ~1e-12 of the profile maximum once
    n_k >= 0.35 U (x_over_y_max + max |Re p|) + 32.
    """
    S = compliance(fabric)
    s, q = upper_factor(S)
    w = jnp.sqrt(s * s / 4 - q)
    p = jnp.stack([s / 2 + w, s / 2 - w])
    umax = tail / float(jnp.min(jnp.imag(p)))
    return int(np.ceil(0.35 * umax * (x_over_y_max + float(jnp.max(jnp.abs(jnp.real(p)))))) + 32)


def sigma_yy_spectral(fabric: Fabric, force, angle, x, depth, n_k: int = DEFAULT_N_K, tail: float = DEFAULT_TAIL):
    """sigma_yy by the Fourier route on the grid depth x x (at depth 0: 0 off the load, inf on it)."""
    u, wu, g = spectral_kernel(fabric, force, angle, n_k, tail)
    y = depth[:, None]
    ys = jnp.where(y > 0, y, 1.0)
    phase = jnp.exp(1j * (x[None, :] / ys)[..., None] * u)  # (nd, nx, nk)
    val = jnp.real(phase @ (wu * g)) / (jnp.pi * ys)
    surface = jnp.where(x[None, :] == 0, jnp.inf, 0.0)  # y = 0: the delta itself, zero elsewhere
    return jnp.where(y > 0, val, surface)
