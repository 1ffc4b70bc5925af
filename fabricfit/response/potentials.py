"""Point-force stress fields from Lekhnitskii complex potentials, and their exact window averages.

With F_j'(z_j) = A_j ln z_j, z_j = x + p_j y, and the double-root-safe coefficients
A_{1,2} = B0 +- B1/(p1 - p2), every tension-positive stress component is
    sigma_c = 2 Re[(alpha_c x + beta_c y) / Z],  Z = z1 z2 = x^2 + s x y + q y^2,
with (alpha_c, beta_c) linear in (B0, B1) (see :func:`components`). Averages over a window in x
(a uniform load footprint, a sensor of finite width) use the exact antiderivatives
    F  = (alpha/2) sum_j ln z_j - (beta - alpha s/2) L,   L = (ln z1 - ln z2)/(p1 - p2),
    G  = (alpha/2) sum_j h(z_j) - (beta - alpha s/2) h[p1, p2],   h(z) = z ln z - z,
(dF/dx = (alpha x + beta y)/Z, dG/dx = F), each symmetric function of the roots evaluated by a
series in zeta^2 = (y w / z_m)^2 near the double root (w^2 = s^2/4 - q, z_m = x + s y/2), so the
values and gradients are exact at isotropy. Branches: Im z_j >= 0 for y >= 0, so the principal
logarithms are continuous in x and ln z1 - ln z2 = ln(z1/z2).
"""

from __future__ import annotations

import itertools

import jax
import jax.numpy as jnp
import numpy as np

from .roots import abs2, root_gap

_SMALL = 0.1  # |zeta^2| below which the series are used (terms fall by 10x each)
_TERMS = 17


def halfplane_coefficients(s, fx, fy):
    """(B0, B1) of the half-plane with a free surface y = 0 and force (fx, fy) at the origin.

    Traction-free surface: Re(A1 + A2) = Re(p1 A1 + p2 A2) = 0; force balance on a half circle:
    Im(A1 + A2) = -fy/(2 pi), Im(p1 A1 + p2 A2) = fx/(2 pi).
    """
    b0 = -1j * fy / (4 * jnp.pi)
    b1 = 1j * fx / (2 * jnp.pi) - s * b0
    return b0, b1


def components(s, q, b0, b1):
    """{(alpha, beta)} of sigma_xx, sigma_yy, sigma_xy (tension-positive) = 2 Re[(alpha x + beta y)/Z]."""
    return {
        "xx": (b0 * (s * s - 2 * q) + b1 * s, (b0 * s + b1) * q),
        "yy": (2 * b0, b0 * s - b1),
        "xy": (-(b0 * s + b1), -2 * q * b0),
    }


def homogeneous_scale(x, y):
    """rho = max(|x|, |y|) (1 at the load point x = y = 0): a point-load field of degree -1 is evaluated
    as sigma(x, y) = sigma(x/rho, y/rho)/rho, so neither x^2 + y^2 underflows (depth 1e-160) nor
    overflows (1e160) on the way to a representable answer."""
    rho = jnp.maximum(jnp.abs(x), jnp.abs(y))
    return jnp.where(rho > 0, rho, 1.0)


def point_values(s, q, comps, x, y):
    """Re[(alpha x + beta y)/Z] of each component at (x, y), Z = x^2 + s x y + q y^2, in real
    arithmetic: (N_r Z_r + N_i Z_i)/(Z_r^2 + Z_i^2), at the scaled point (x, y)/rho
    (:func:`homogeneous_scale`), so Z is of order one and its square neither under- nor overflows
    (XLA's complex division is several times slower than these real operations)."""
    rho = homogeneous_scale(x, y)
    x, y = x / rho, y / rho
    xx, xy, yy = x * x, x * y, y * y
    zr = xx + jnp.real(s) * xy + jnp.real(q) * yy
    zi = jnp.imag(s) * xy + jnp.imag(q) * yy
    scale = 1.0 / ((zr * zr + zi * zi) * rho)
    out = {}
    for c, (a, b) in comps.items():
        nr = jnp.real(a) * x + jnp.real(b) * y
        ni = jnp.imag(a) * x + jnp.imag(b) * y
        out[c] = (nr * zr + ni * zi) * scale
    return out


def stress_tension(s, q, b0, b1, x, y):
    """(sxx, syy, sxy) tension-positive at (x, y): 2 Re[(alpha x + beta y)/Z], Z = x^2 + s x y + q y^2,
    evaluated at the scaled point (x, y)/rho (:func:`homogeneous_scale`)."""
    v = point_values(s, q, components(s, q, b0, b1), x, y)
    return 2 * v["xx"], 2 * v["yy"], 2 * v["xy"]


def _series(zeta2, coef):
    """sum_{k>=1} coef(k) zeta2^k by Horner."""
    acc = jnp.zeros_like(zeta2)
    for k in range(_TERMS, 0, -1):
        acc = (acc + coef(k)) * zeta2
    return acc


def _root_functions(s, q, x, y):
    """(sum ln z_j, L, sum h(z_j), h[p1, p2]) at (x, y), exact at and near p1 = p2."""
    m = 0.5 * s
    w2 = 0.25 * s * s - q
    zm = x + m * y
    zm_safe = jnp.where(zm == 0, 1.0, zm)
    zeta2 = y * y * w2 / (zm_safe * zm_safe)
    small = abs2(zeta2) < _SMALL**2
    # series branch
    z2s = jnp.where(small, zeta2, 0.0)
    lnzm = jnp.log(zm_safe)
    hm = jnp.where(zm == 0, 0.0, zm * lnzm - zm)
    sum_ln_s = 2 * lnzm + jnp.log1p(-z2s)
    l_s = (y / zm_safe) * (1.0 + _series(z2s, lambda k: 1.0 / (2 * k + 1)))
    sum_h_s = 2 * hm + 2 * zm * _series(z2s, lambda k: 1.0 / ((2 * k) * (2 * k - 1)))
    dh_s = y * lnzm - y * _series(z2s, lambda k: 1.0 / ((2 * k) * (2 * k + 1)))
    # direct branch (double-where keeps sqrt away from w2 = 0; the sqrt of the roots' w2 once, not per point)
    w = jnp.where(small, 1.0, root_gap(w2))
    z1 = zm + y * w
    z2 = zm - y * w
    z1s, z2s_ = jnp.where(z1 == 0, 1.0, z1), jnp.where(z2 == 0, 1.0, z2)
    ln1, ln2 = jnp.log(z1s), jnp.log(z2s_)
    h1 = jnp.where(z1 == 0, 0.0, z1 * ln1 - z1)
    h2 = jnp.where(z2 == 0, 0.0, z2 * ln2 - z2)
    sum_ln_d = ln1 + ln2
    l_d = (ln1 - ln2) / (2 * w)
    sum_h_d = h1 + h2
    dh_d = (h1 - h2) / (2 * w)
    pick = lambda a, b: jnp.where(small, a, b)
    return pick(sum_ln_s, sum_ln_d), pick(l_s, l_d), pick(sum_h_s, sum_h_d), pick(dh_s, dh_d)


def antiderivatives(s, alpha, beta, x, y, q):
    """(F, G): first and second x-antiderivatives of (alpha x + beta y)/Z (complex; take 2 Re)."""
    sum_ln, l, sum_h, dh = _root_functions(s, q, x, y)
    c = beta - 0.5 * alpha * s
    return 0.5 * alpha * sum_ln - c * l, 0.5 * alpha * sum_h - c * dh


# ---------------------------------------------------------------- window averages
def _level_values(s, q, comps, level, X, y):
    """Complex values (before 2 Re) of each component's level-0 field, F or G at (X, y)."""
    if level == 0:  # the point field, degree -1: at the scaled point (homogeneous_scale)
        return point_values(s, q, comps, X, y)
    sum_ln, l, sum_h, dh = _root_functions(s, q, X, y)
    out = {}
    for c, (a, b) in comps.items():
        cc = b - 0.5 * a * s
        out[c] = 0.5 * a * sum_ln - cc * l if level == 1 else 0.5 * a * sum_h - cc * dh
    return out


def _window_terms(width, large, nodes, weights):
    """(coefs, shifts, dlevel) of the average over [x - width/2, x + width/2]."""
    if large:
        return jnp.stack([1.0 / width, -1.0 / width]), jnp.stack([0.5 * width, -0.5 * width]), 1
    return 0.5 * jnp.asarray(weights), 0.5 * width * jnp.asarray(nodes), 0


def window_stress(s, q, b0, b1, x, y, widths, beta, n_gl: int = 8):
    """Tension-positive (xx, yy, xy) at (x, y) averaged over successive uniform windows in x; ``x`` and
    ``y`` broadcast against each other (a grid ``x[None, :], y[:, None]``, or flat points).

    ``widths`` is a tuple of window widths (load footprint, sensor). A window narrower than
    y min(Im p)/4 is averaged by ``n_gl``-point Gauss-Legendre (error ~ (width/(y Im p))^(2 n_gl));
    a wider one exactly, by differences of antiderivatives. A branch no point takes is skipped
    (``lax.cond``; under a vmap over scenes both run); the right one is selected per point (no NaN leaks
    into gradients).
    """
    nodes, weights = (v.astype(x.dtype) for v in np.polynomial.legendre.leggauss(n_gl))  # keep float32 float32
    comps = components(s, q, b0, b1)
    ndim = max(jnp.ndim(x), jnp.ndim(y))
    X, Y = (
        jnp.reshape(x, (1,) * (ndim + 1 - jnp.ndim(x)) + jnp.shape(x)),
        jnp.reshape(y, (1,) * (ndim + 1 - jnp.ndim(y)) + jnp.shape(y)),
    )
    lead = (-1,) + (1,) * ndim  # the window terms' axis before the points' axes (x and y keep their own shapes)
    total = {c: 0.0 for c in comps}
    real = jnp.finfo(jnp.result_type(s, q, b0, b1, x, y)).dtype  # a branch's own dtype (2 Re of complex)
    zero = {c: jnp.zeros(jnp.broadcast_shapes(jnp.shape(x), jnp.shape(y)), real) for c in comps}  # a skipped branch
    for flags in itertools.product((False, True), repeat=len(widths)):
        coefs, shifts, level = jnp.ones(1, dtype=x.dtype), jnp.zeros(1, dtype=x.dtype), 0
        choose = jnp.ones_like(y, dtype=bool)
        for width, large in zip(widths, flags):
            is_large = width >= 0.25 * y * beta
            choose = choose & (is_large if large else ~is_large)
            wsafe = jnp.where(jnp.any(is_large), width, 1.0) if large else width
            c1, t1, l1 = _window_terms(wsafe, large, nodes, weights)
            coefs = (coefs[:, None] * c1[None, :]).ravel()
            shifts = (shifts[:, None] + t1[None, :]).ravel()
            level += l1

        def branch(coefs=coefs, shifts=shifts, level=level, choose=choose):
            vals = _level_values(s, q, comps, level, X + shifts.reshape(lead), Y)
            return {c: jnp.where(choose, 2 * jnp.real(jnp.tensordot(coefs.astype(vals[c].dtype), vals[c], axes=1)),
                                 0.0) for c in comps}  # fmt: skip

        # a branch no point takes is skipped (lax.cond: a scalar predicate stays a branch under jvp and vmap over
        # tangents; batched over scenes it becomes a select, both evaluated)
        part = jax.lax.cond(jnp.any(choose), branch, lambda: zero)
        total = {c: total[c] + part[c] for c in comps}
    return total["xx"], total["yy"], total["xy"]
