"""The Lekhnitskii characteristic quartic and its upper quadratic factor, computed stably.

For compliance S (Voigt xx, yy, shear) the Airy modes F(x + p y) satisfy
    S11 p^4 - 2 S13 p^3 + (2 S12 + S33) p^2 - 2 S23 p + S22 = 0.
For a stable material the roots are two conjugate pairs; the pair with Im p > 0 is
p^2 - s p + q. Individual roots are only good to sqrt(eps) at a double root (isotropy),
but s = p1 + p2 and q = p1 p2 are smooth there: every response in fabricfit is written in
(s, q) and in divided differences of p -> e^{lambda p}, which stay exact at p1 = p2.

(s, q) come from the companion-matrix eigenvalues, polished by Newton on the factorisation
equations; the derivative is the implicit-function derivative of those equations (a 4x4 real
solve, non-singular while the upper and lower root pairs are distinct, i.e. while M > 0).
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp


def quartic(S):
    """Monic coefficients (a3, a2, a1, a0) of p^4 + a3 p^3 + a2 p^2 + a1 p + a0 (divided by S11)."""
    s11 = S[..., 0, 0]
    a3 = -2 * S[..., 0, 2] / s11
    a2 = (2 * S[..., 0, 1] + S[..., 2, 2]) / s11
    a1 = -2 * S[..., 1, 2] / s11
    a0 = S[..., 1, 1] / s11
    return jnp.stack([a3, a2, a1, a0], -1)


def _factor_residual(v, a):
    """(p^2 - s p + q)(p^2 - conj(s) p + conj(q)) minus the monic quartic, v = (sr, si, qr, qi)."""
    sr, si, qr, qi = v[0], v[1], v[2], v[3]
    return jnp.stack(
        [
            -2 * sr - a[0],
            2 * qr + sr**2 + si**2 - a[1],
            -2 * (sr * qr + si * qi) - a[2],
            qr**2 + qi**2 - a[3],
        ]
    )


def _factor_jacobian(v):
    sr, si, qr, qi = v[0], v[1], v[2], v[3]
    z = jnp.zeros_like(sr)
    return jnp.stack(
        [
            jnp.stack([-2 + z, z, z, z]),
            jnp.stack([2 * sr, 2 * si, 2 + z, z]),
            jnp.stack([-2 * qr, -2 * qi, -2 * sr, -2 * si]),
            jnp.stack([z, z, 2 * qr, 2 * qi]),
        ]
    )


def _factor_solve(v, r):
    """dv with J(v) dv = r for :func:`_factor_jacobian` (r: (4,) or (4, k)), by its structure: row 0
    gives dsr, the rest is a 3x3 system in (dsi, dqr, dqi) solved by cofactors (closed form, no
    LAPACK call; det J = -2 det A is nonzero while the upper and lower root pairs are distinct)."""
    sr, si, qr, qi = v[0], v[1], v[2], v[3]
    d0 = -0.5 * r[0]
    b1 = r[1] - 2 * sr * d0
    b2 = r[2] + 2 * qr * d0
    b3 = r[3]
    # A = [[2 si, 2, 0], [-2 qi, -2 sr, -2 si], [0, 2 qr, 2 qi]]
    a00, a01, a10, a11, a12, a21, a22 = 2 * si, 2.0, -2 * qi, -2 * sr, -2 * si, 2 * qr, 2 * qi
    c00, c01 = a11 * a22 - a12 * a21, -(a10 * a22)
    det = a00 * c00 + a01 * c01
    d1 = (b1 * c00 - a01 * (b2 * a22 - a12 * b3)) / det
    d2 = (a00 * (b2 * a22 - a12 * b3) - b1 * (a10 * a22)) / det
    d3 = (a00 * (a11 * b3 - b2 * a21) - a01 * (a10 * b3) + b1 * (a10 * a21)) / det
    return jnp.stack([d0, d1, d2, d3])


@jax.custom_jvp
def _upper_factor_real(a):
    """(sr, si, qr, qi) of the upper factor of one monic real quartic ``a = (a3, a2, a1, a0)``."""
    a = jax.lax.stop_gradient(a)
    comp = jnp.array([[0.0, 0.0, 0.0, 0.0]] * 4, dtype=a.dtype)
    comp = comp.at[0, :].set(-a).at[1, 0].set(1.0).at[2, 1].set(1.0).at[3, 2].set(1.0)
    roots = jnp.linalg.eigvals(comp)
    order = jnp.argsort(-jnp.imag(roots))
    p1, p2 = roots[order[0]], roots[order[1]]
    s, q = p1 + p2, p1 * p2
    v = jnp.stack([jnp.real(s), jnp.imag(s), jnp.real(q), jnp.imag(q)]).astype(a.dtype)
    for _ in range(3):  # Newton polish: quadratic convergence, the factorisation is well conditioned
        v = v - _factor_solve(v, _factor_residual(v, a))
    return v


@_upper_factor_real.defjvp
def _upper_factor_real_jvp(primals, tangents):
    (a,), (da,) = primals, tangents
    v = _upper_factor_real(a)
    # F(v) = a  =>  J dv = da
    return v, _factor_solve(v, da)


def upper_factor(S):
    """(s, q): p^2 - s p + q is the factor of the Lekhnitskii quartic with roots in Im p > 0.

    Works on batches (leading axes of S). Isotropic: s = 2i, q = -1 (double root p = i).

    Parameters
    ----------
    S : jax.Array
        Compliances ``[..., 3, 3]`` (Voigt xx, yy, shear), e.g. :func:`fabricfit.fabric.compliance`.

    Returns
    -------
    s, q : jax.Array
        Complex, of S's leading shape: s = p1 + p2 and q = p1 p2 of the upper roots (smooth at p1 = p2;
        differentiable through the implicit-function derivative).
    """
    a = quartic(S)
    flat = a.reshape(-1, 4)
    v = jax.vmap(_upper_factor_real)(flat).reshape(a.shape)
    return v[..., 0] + 1j * v[..., 1], v[..., 2] + 1j * v[..., 3]


def roots(S):
    """The two upper roots (p1, p2) = s/2 +- sqrt(s^2/4 - q). Only sqrt(eps)-accurate near p1 = p2."""
    s, q = upper_factor(S)
    w = jnp.sqrt(s * s / 4 - q)
    return s / 2 + w, s / 2 - w


def decay_of(s, q):
    """(min Im p, max |Re p|, max |p|) of the upper roots of p^2 - s p + q (no gradient: they only set
    resolutions)."""
    s, q = jax.lax.stop_gradient(s), jax.lax.stop_gradient(q)
    w = jnp.sqrt(s * s / 4 - q)
    p = jnp.stack([s / 2 + w, s / 2 - w])
    return jnp.min(jnp.imag(p)), jnp.max(jnp.abs(jnp.real(p))), jnp.max(jnp.abs(p))


def slowest_decay(S):
    """(min Im p, max |Re p|, max |p|) of the upper roots (no gradient: they only set resolutions)."""
    return decay_of(*upper_factor(jax.lax.stop_gradient(S)))


class Factor(NamedTuple):
    """A compliance S, the upper factor (s, q) of its quartic, its roots' summary (:func:`decay_of`) and their
    half-difference w (:func:`root_gap`): what the bounded scenes' routes share, factorised once per evaluation
    (:func:`factorise`) instead of once per route and wavenumber."""

    S: jax.Array
    s: jax.Array
    q: jax.Array
    beta: jax.Array  # min Im p
    re_max: jax.Array  # max |Re p|
    p_max: jax.Array  # max |p|
    w: jax.Array  # root_gap(s^2/4 - q)


def factorise(S) -> Factor:
    """:class:`Factor` of the compliance ``S``: :func:`upper_factor` once, its summary from the same roots."""
    s, q = upper_factor(S)
    return Factor(S, s, q, *decay_of(s, q), root_gap(0.25 * s * s - q))


# ------------------------------------------------------- exponential divided differences
_SERIES_RADIUS = 1.0  # |zeta| below which the Taylor series is used
_N_TERMS = 12  # 1/(2*12+1)! < 1e-25: series exact to rounding for |zeta| <= 1


def _cosh_sinhc_series(zeta):
    """cosh(sqrt(zeta)) and sinh(sqrt(zeta))/sqrt(zeta) by Horner on their Taylor series in zeta (a loop
    of _N_TERMS steps: one step in the compiled program)."""

    def body(j, cs):
        n = _N_TERMS - j
        c, sh = cs
        return 1 + zeta * c / ((2 * n) * (2 * n - 1)), 1 + zeta * sh / ((2 * n + 1) * (2 * n))

    one = jnp.ones_like(zeta)
    return jax.lax.fori_loop(0, _N_TERMS, body, (one, one))


def abs2(z):
    """|z|^2 of a complex array without the square root (a branch test needs no sqrt in the compiled program)."""
    return jnp.real(z) ** 2 + jnp.imag(z) ** 2


def root_gap(w2):
    """w = sqrt(w2), the half-difference (p1 - p2)/2 of a root pair (w2 = s^2/4 - q), with 1 at the double root
    w2 = 0 (where every caller takes its series branch): finite with a finite derivative everywhere."""
    return jnp.sqrt(jnp.where(w2 == 0, 1.0, w2))


def exp_pair(lam, m, w2, w=None):
    """Symmetric functions of the two exponentials e1 = e^{lam p1}, e2 = e^{lam p2}, p = m +- w.

    Returns (EC, ES) = (e^{lam m} cosh(lam w), e^{lam m} sinh(lam w) / (lam w)), i.e.
    EC = (e1 + e2)/2 and lam * ES = (e1 - e2)/(p1 - p2) (the divided difference of p -> e^{lam p}),
    with w^2 = w2 = s^2/4 - q. Exact and with exact gradients at w2 = 0 (series in lam^2 w2), and
    free of overflow for large |lam w| (direct exponentials, each |e_j| <= 1 when Re(lam p_j) <= 0).
    ``w``: :func:`root_gap` of ``w2`` when the caller has it (computed once outside a loop over wavenumbers).
    """
    zeta = lam * lam * w2
    small = abs2(zeta) < _SERIES_RADIUS**2
    # series branch
    zs = jnp.where(small, zeta, 0.0)
    c, sh = _cosh_sinhc_series(zs)
    em = jnp.exp(lam * m)
    ec_s, es_s = em * c, em * sh
    # direct branch (double-where keeps it away from w = 0); sqrt of the roots' w2 once, not per element: a
    # complex sqrt and its derivative are dozens of operations in the compiled program
    lamd = jnp.where(small, 1.0, lam)
    w = jnp.where(small, 1.0, root_gap(w2) if w is None else w)
    e1 = jnp.exp(lamd * (m + w))
    e2 = jnp.exp(lamd * (m - w))
    ec_d = 0.5 * (e1 + e2)
    es_d = (e1 - e2) / (2 * lamd * w)
    return jnp.where(small, ec_s, ec_d), jnp.where(small, es_s, es_d)
