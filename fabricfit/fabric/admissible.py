"""Admissibility (some non-negative density has these moments) and stability (M positive definite).

mu_P: its harmonics in the variable 2 alpha, c0 = 2 kb0, c1 = 2 (kb1 + i kb2), c2 = 8 (kb3 + i kb4),
must form a positive semidefinite Hermitian Toeplitz matrix (Caratheodory-Toeplitz); orthotropic
case: |kb1| <= kb0 and 2 (kb1/kb0)^2 - 1 <= 4 kb3/kb0 <= 1 (the paper's bound).
mu_Q: only c0, c1 enter M, so the condition is k1^2 + k2^2 <= k0^2.

The interior is parametrised smoothly by unconstrained reals through the Schur (Verblunsky)
recursion: rho1 = c1/c0 with |rho1| < 1, then rho2 = c2/c0 = rho1^2 + (1 - |rho1|^2) a1 with |a1| < 1.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..cache import traced_once
from .core import CHECKS, Fabric
from .stiffness import stiffness


def toeplitz(fabric: Fabric):
    """The Hermitian Toeplitz matrix [[c0, c1*, c2*], [c1, c0, c1*], [c2, c1, c0]] of mu_P.

    Parameters
    ----------
    fabric : Fabric
        The moments: c0 = 2 kb0, c1 = 2 (kb1 + i kb2), c2 = 8 (kb3 + i kb4).

    Returns
    -------
    jax.Array
        Complex, shape ``batch + (3, 3)``.
    """
    f = fabric
    c0 = (2 * f.kb0) + 0j
    c1 = 2 * (f.kb1 + 1j * f.kb2)
    c2 = 8 * (f.kb3 + 1j * f.kb4)
    c0, c1, c2 = jnp.broadcast_arrays(c0, c1, c2)
    cc1, cc2 = jnp.conj(c1), jnp.conj(c2)
    rows = [jnp.stack([c0, cc1, cc2], -1), jnp.stack([c1, c0, cc1], -1), jnp.stack([c2, c1, c0], -1)]
    return jnp.stack(rows, -2)


def orthotropic_rho2_range(rho1):
    """(lo, hi) of rho2 = 4 kb3/kb0 for an orthotropic mu_P (kb2 = kb4 = 0) with rho1 = kb1/kb0.

    2 rho1^2 - 1 <= rho2 <= 1 (the Toeplitz matrix is then positive semidefinite; the lower face
    holds the two-direction lattices).

    Parameters
    ----------
    rho1 : float or array
        kb1/kb0; elementwise on arrays, numpy or jax.

    Returns
    -------
    lo, hi : array
        The bounds of rho2, of the shape of ``rho1``.
    """
    return 2.0 * rho1 * rho1 - 1.0, 1.0 + 0.0 * rho1


def admissibility_margin(fabric: Fabric):
    """Signed, scale-free distance to the admissible boundary: >= 0 inside, < 0 outside.

    margin = min(lambda_min(T)/2, k0 - |k1 + i k2|) / (|k0| + |kb0|), with T the Toeplitz
    matrix of mu_P. lambda_min(T)/2 is the spectral-norm distance of T/2 to the PSD cone, in
    units of the moments. Not differentiable where the minimum switches or eigenvalues coincide.

    Parameters
    ----------
    fabric : Fabric
        The moments (any: no check).

    Returns
    -------
    jax.Array
        The margin, of the fabric's batch shape.
    """
    f = fabric
    lam = jnp.linalg.eigvalsh(toeplitz(f))[..., 0]
    q = f.k0 - jnp.hypot(f.k1, f.k2)
    scale = jnp.abs(f.k0) + jnp.abs(f.kb0)
    scale = jnp.where(scale > 0, scale, 1.0)
    return jnp.minimum(0.5 * lam, q) / scale


def _psd_3x3(d, a10, a20, a21):
    """Whether the Hermitian 3x3 matrix with real diagonal d (all three equal) and lower entries
    a10, a20, a21 (complex) is positive semidefinite: the pivots of its LDL^H factorisation, in
    closed form. Such pivots are backward stable (each exact for a matrix within a few eps of the
    given one), unlike a determinant by cofactors, which cancels to eps |A|^3 at the rank-deficient
    corners of the admissible set."""
    s1 = jnp.where(d > 0, d, 1.0)
    d2 = d - jnp.abs(a10) ** 2 / s1
    b21 = a21 - a20 * jnp.conj(a10) / s1
    s2 = jnp.where(d2 > 0, d2, 1.0)
    d3 = d - jnp.abs(a20) ** 2 / s1 - jnp.where(d2 > 0, jnp.abs(b21) ** 2 / s2, 0.0)
    d2_ok = (d2 > 0) | ((d2 == 0) & (b21 == 0))
    return (d >= 0) & d2_ok & (d3 >= 0)


def is_admissible(fabric: Fabric, tol: float = 1e-9):
    """True where some non-negative contact density has these moments (margin >= -tol).

    Equivalent to :func:`admissibility_margin` >= -tol without its eigensolver: T + 2 tol scale I
    is positive semidefinite (LDL pivots of the Hermitian Toeplitz matrix, :func:`_psd_3x3`) and
    k0 + tol scale >= |k1 + i k2|.

    Parameters
    ----------
    fabric : Fabric
        The moments (any: no check; NaN moments are not admissible).
    tol : float, optional
        The tolerance, relative to the scale |k0| + |kb0|.

    Returns
    -------
    jax.Array
        bool, of the fabric's batch shape.
    """
    f = fabric
    scale = jnp.abs(f.k0) + jnp.abs(f.kb0)
    scale = jnp.where(scale > 0, scale, 1.0)
    eps = tol * scale
    c0, c1, c2 = jnp.broadcast_arrays(2 * f.kb0 + 2 * eps, 2 * (f.kb1 + 1j * f.kb2), 8 * (f.kb3 + 1j * f.kb4))
    q_ok = f.k0 + eps >= jnp.hypot(f.k1, f.k2)
    finite = jnp.isfinite(f.k0 + f.k1 + f.k2 + f.kb0 + f.kb1 + f.kb2 + f.kb3 + f.kb4)
    return finite & _psd_3x3(c0, c1, c2, c1) & q_ok


def stability_margin(fabric: Fabric):
    """lambda_min(M) / tr(M): positive exactly when M is positive definite (stable).

    Parameters
    ----------
    fabric : Fabric
        The moments (any: M is built with ``check=False``).

    Returns
    -------
    jax.Array
        The margin, of the fabric's batch shape.
    """
    m = stiffness(fabric, check=False)  # a predicate: any moments
    lam = jnp.linalg.eigvalsh(m)[..., 0]
    tr = jnp.trace(m, axis1=-2, axis2=-1)
    return lam / jnp.where(tr > 0, tr, 1.0)


STABILITY_TOL = 1e-12


def is_stable(fabric: Fabric, tol: float = STABILITY_TOL):
    """True where M is positive definite beyond rounding: lambda_min(M)/tr(M) > tol.

    That is, M - tol tr(M) I positive definite (its LDL pivots > 0, :func:`_psd_3x3`; no eigensolver).

    Parameters
    ----------
    fabric : Fabric
        The moments (any: M is built with ``check=False``).
    tol : float, optional
        The threshold on lambda_min(M)/tr(M).

    Returns
    -------
    jax.Array
        bool, of the fabric's batch shape (False where tr M is not finite and positive).
    """
    m = stiffness(fabric, check=False)  # a predicate: any moments
    tr = jnp.trace(m, axis1=-2, axis2=-1)
    d = tol * tr
    pivots = _ldl_pivots_real(m - d[..., None, None] * jnp.eye(3, dtype=m.dtype))
    return jnp.isfinite(tr) & (tr > 0) & pivots


def _ldl_pivots_real(a):
    """All three LDL^T pivots of a (batch of) real symmetric 3x3 matrices positive (definite)."""
    d1 = a[..., 0, 0]
    s1 = jnp.where(d1 > 0, d1, 1.0)
    l10, l20 = a[..., 1, 0] / s1, a[..., 2, 0] / s1
    d2 = a[..., 1, 1] - l10 * a[..., 1, 0]
    b21 = a[..., 2, 1] - l20 * a[..., 1, 0]
    s2 = jnp.where(d2 > 0, d2, 1.0)
    d3 = a[..., 2, 2] - l20 * a[..., 2, 0] - b21 * b21 / s2
    return (d1 > 0) & (d2 > 0) & (d3 > 0)


# ------------------------------------------------------------------- the bijection
def _to_disc(x, y):
    """R^2 -> open unit disc, (x + i y) / sqrt(1 + x^2 + y^2); smooth everywhere, no overflow."""
    return (x + 1j * y) / jnp.hypot(1.0, jnp.hypot(x, y))


def _from_disc(a):
    """Inverse of :func:`_to_disc`: a / sqrt(1 - |a|^2) split into (re, im)."""
    v = a / jnp.sqrt((1.0 - jnp.abs(a)) * (1.0 + jnp.abs(a)))
    return jnp.real(v), jnp.imag(v)


def softplus_inverse(v):
    """Inverse of softplus, stable for small and large v > 0."""
    return v + jnp.log(-jnp.expm1(-v))


def from_unconstrained(z) -> Fabric:
    """Map unconstrained reals ``z[..., 8]`` onto the interior of the admissible set.

    kb0 = softplus(z0), k0 = kb0 softplus(z1), (k1 + i k2)/k0 = D(z2, z3), rho1 = D(z4, z5),
    rho2 = rho1^2 + (1 - |rho1|^2) D(z6, z7), kb1 + i kb2 = kb0 rho1, kb3 + i kb4 = kb0 rho2 / 4,
    with D(x, y) = (x + i y)/sqrt(1 + x^2 + y^2). Smooth with a finite Jacobian everywhere;
    z = 0 is the isotropic fabric with k0 = kb0 = softplus(0).

    Parameters
    ----------
    z : array_like
        Shape ``batch + (8,)``.

    Returns
    -------
    Fabric
        An admissible fabric of shape ``batch``.

    Raises
    ------
    ValueError
        When the trailing axis of ``z`` is not of length 8.
    """
    z = jnp.asarray(z)
    if z.shape[-1:] != (8,):
        raise ValueError(f"from_unconstrained needs a trailing axis of length 8, got shape {z.shape}")
    kb0 = jax.nn.softplus(z[..., 0])
    k0 = kb0 * jax.nn.softplus(z[..., 1])
    b = k0 * _to_disc(z[..., 2], z[..., 3])
    rho1 = _to_disc(z[..., 4], z[..., 5])
    rho2 = rho1**2 + (1.0 - jnp.abs(rho1) ** 2) * _to_disc(z[..., 6], z[..., 7])
    c1 = kb0 * rho1
    c2 = 0.25 * kb0 * rho2
    return Fabric(k0, jnp.real(b), jnp.imag(b), kb0, jnp.real(c1), jnp.imag(c1), jnp.real(c2), jnp.imag(c2))


def to_unconstrained(fabric: Fabric):
    """Inverse of :func:`from_unconstrained` for a fabric strictly inside the admissible set.

    Parameters
    ----------
    fabric : Fabric
        The moments (kb0 > 0, k0 > 0).

    Returns
    -------
    jax.Array
        z, shape ``batch + (8,)``.
    """
    f = fabric
    z0 = softplus_inverse(f.kb0)
    z1 = softplus_inverse(f.k0 / f.kb0)
    z2, z3 = _from_disc((f.k1 + 1j * f.k2) / f.k0)
    rho1 = (f.kb1 + 1j * f.kb2) / f.kb0
    rho2 = 4 * (f.kb3 + 1j * f.kb4) / f.kb0
    z4, z5 = _from_disc(rho1)
    z6, z7 = _from_disc((rho2 - rho1**2) / (1.0 - jnp.abs(rho1) ** 2))
    return jnp.stack(jnp.broadcast_arrays(z0, z1, z2, z3, z4, z5, z6, z7), -1)


# ------------------------------------------------------------------- eager checks
@traced_once
def _margins(fabric):
    """(admissibility margin, stability margin) in one compiled call."""
    return admissibility_margin(fabric), stability_margin(fabric)


def _host_margins(vals):
    """:func:`_margins` of the moments ``vals`` (a NumPy array [..., 8]) as NumPy arrays: the leaves are passed as
    NumPy arrays of one dtype, so a fabric of Python floats and one of arrays share one compiled program, and
    always under ``jax.ensure_compile_time_eval`` (as :func:`~fabricfit.fabric.core.validate` calls it: a jitted
    function compiles again in another such context)."""
    with jax.ensure_compile_time_eval():
        return tuple(np.asarray(v) for v in _margins(Fabric(*np.moveaxis(vals, -1, 0))))


def check_fabric(fabric: Fabric, tol: float = 1e-9, where: str = "fabric") -> None:
    """Raise a one-line ValueError if a concrete fabric is non-finite, inadmissible or unstable.

    Parameters
    ----------
    fabric : Fabric
        Concrete moments.
    tol : float, optional
        The admissibility tolerance (on :func:`admissibility_margin`).
    where : str, optional
        What the message starts with.

    Raises
    ------
    ValueError
        Non-finite moments, an admissibility margin below -tol, or a stiffness M not positive definite.
    """
    vals = fabric.host_array()
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{where}: moments must be finite, got {vals.astype(float).reshape(-1, 8)[0].tolist()}")
    margin, smargin = _host_margins(vals)
    if np.any(~(margin >= -tol)):
        raise ValueError(
            f"{where}: inadmissible moments (no non-negative contact density has them; "
            f"admissibility margin {float(np.min(margin)):.3g} < -{tol:g}; need k1^2+k2^2 <= k0^2 and a "
            "positive semidefinite Toeplitz matrix of mu_P, e.g. 2(kb1/kb0)^2-1 <= 4kb3/kb0 <= 1)"
        )
    if np.any(~(smargin > STABILITY_TOL)):
        raise ValueError(
            f"{where}: unstable fabric (stiffness M is not positive definite, "
            f"lambda_min/tr = {float(np.min(smargin)):.3g}); columnar or frictionless two-direction packings have no "
            "elastic response"
        )


def rounding_tol(dtype, tol: float = 1e-9) -> float:
    """The admissibility tolerance a fabric of this precision can resolve: max(tol, 64 eps)
    (1e-9 in float64, ~8e-6 in float32, where moments on the boundary round to either side)."""
    return max(tol, 64 * float(np.finfo(dtype).eps))


def check_moments(fabric: Fabric, where: str = "fabric") -> None:
    """One-line ValueError for a concrete fabric with NaN or inadmissible moments (stability is not
    required: a columnar packing is a fabric, without an elastic response)."""
    vals = fabric.host_array()
    if not np.all(np.isfinite(vals)):
        raise ValueError(f"{where}: moments must be finite, got {vals.astype(float).reshape(-1, 8)[0].tolist()}")
    margin = _host_margins(vals)[0]
    tol = rounding_tol(np.asarray(fabric.kb0).dtype)
    if np.any(~(margin >= -tol)):
        raise ValueError(
            f"{where}: inadmissible moments (admissibility margin {float(np.min(margin)):.3g}: no non-negative "
            "contact density has them; e.g. 2(kb1/kb0)^2-1 <= 4kb3/kb0 <= 1; check=False or Fabric(...) keeps them "
            "unchecked)"
        )


CHECKS.append(check_moments)
