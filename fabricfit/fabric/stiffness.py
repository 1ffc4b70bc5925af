"""The stiffness matrix M of the packing and the fabric tensors behind it.

Voigt order everywhere: stress [sxx, syy, sxy], strain [exx, eyy, 2 exy]; sigma = M eps.
The incremental stress (paper eq. "stress") is sigma_ij = (eps_ik - Omega_ik) Q_kj + P_ijkl eps_kl,
the grain rotation omega fixed by torque balance (eq. "angle"). Eliminating omega gives the
closed form (eq. "compliance") implemented by :func:`stiffness`.
"""

from __future__ import annotations

import jax.numpy as jnp

from ..guards import safe_div
from .core import Fabric, validate


def stiffness(fabric: Fabric, check: bool = True):
    """The 3x3 stiffness M (paper eq. "compliance"), shape ``batch + (3, 3)``.

    M = [[t0+t1+t3, -t3, t2+t4], [-t3, t0-t1+t3, t2-t4], [t2+t4, t2-t4, -t3+t5]] with
    t0 = k0+kb0, t1 = k1+kb1, t2 = (k2+kb2)/2, t3 = kb3 - kb0/4 - k2^2/(2 k0),
    t4 = kb4 + k1 k2/(2 k0), t5 = k0/2 - (k1^2+k2^2)/(2 k0).  (k0 = 0 with k1 = k2 = 0, the
    frictionless limit r = 0, is handled by continuity.)

    Parameters
    ----------
    fabric : Fabric
        The moments (a batch gives a batch of matrices).
    check : bool, optional
        An eager call refuses NaN or inadmissible moments (default); ``check=False`` skips it, as the
        predicates ``is_stable`` and ``stability_margin`` do. A traced call returns what the formula gives.

    Returns
    -------
    jax.Array
        M, Voigt order (sigma = M eps), shape ``batch + (3, 3)``.

    Raises
    ------
    ValueError
        One line, for an eager call with NaN or inadmissible moments (``check=True``).
    """
    f = validate(fabric, "stiffness", check)  # eager: NaN or inadmissible moments are refused
    t0 = f.k0 + f.kb0
    t1 = f.k1 + f.kb1
    t2 = 0.5 * (f.k2 + f.kb2)
    t3 = f.kb3 - 0.25 * f.kb0 - safe_div(f.k2**2, 2 * f.k0)
    t4 = f.kb4 + safe_div(f.k1 * f.k2, 2 * f.k0)
    t5 = 0.5 * f.k0 - safe_div(f.k1**2 + f.k2**2, 2 * f.k0)
    rows = [
        [t0 + t1 + t3, -t3, t2 + t4],
        [-t3, t0 - t1 + t3, t2 - t4],
        [t2 + t4, t2 - t4, -t3 + t5],
    ]
    rows = [jnp.stack(jnp.broadcast_arrays(*r), axis=-1) for r in rows]
    return jnp.stack(rows, axis=-2)


def compliance(fabric: Fabric):
    """S = M^-1, mapping stress [sxx, syy, sxy] to strain [exx, eyy, 2 exy].

    The symmetric 3x3 inverse by cofactors, S = adj(M)/det(M) (closed form; as accurate as LU for a
    3x3, and no LAPACK call in every compiled model).

    Parameters
    ----------
    fabric : Fabric
        The moments (checked as by :func:`stiffness`).

    Returns
    -------
    jax.Array
        S, shape ``batch + (3, 3)``.
    """
    m = stiffness(fabric)
    a, b, c = m[..., 0, 0], m[..., 1, 1], m[..., 2, 2]
    d, e, f = m[..., 0, 1], m[..., 1, 2], m[..., 0, 2]
    c00, c11, c22 = b * c - e * e, a * c - f * f, a * b - d * d
    c01, c12, c02 = f * e - d * c, d * f - a * e, d * e - b * f
    det = a * c00 + d * c01 + f * c02
    rows = [jnp.stack([c00, c01, c02], -1), jnp.stack([c01, c11, c12], -1), jnp.stack([c02, c12, c22], -1)]
    return jnp.stack(rows, -2) / det[..., None, None]


def fabric_tensors(fabric: Fabric):
    """(Q, P): Q_ij = int mu_Q n_i n_j, P_ijkl = int mu_P n_i n_j n_k n_l, n = (cos a, sin a).

    Q = [[k0+k1, k2], [k2, k0-k1]]; P from cos^4 = (3 + 4 cos2a + cos4a)/8 etc.

    Parameters
    ----------
    fabric : Fabric
        The moments.

    Returns
    -------
    Q : jax.Array
        Shape ``batch + (2, 2)``.
    P : jax.Array
        Shape ``batch + (2, 2, 2, 2)`` (fully symmetric).
    """
    f = fabric
    q = jnp.stack(jnp.broadcast_arrays(f.k0 + f.k1, f.k2, f.k2, f.k0 - f.k1), -1)
    q = q.reshape(q.shape[:-1] + (2, 2))
    pxxxx = (6 * f.kb0 + 8 * f.kb1 + 8 * f.kb3) / 8
    pyyyy = (6 * f.kb0 - 8 * f.kb1 + 8 * f.kb3) / 8
    pxxyy = (2 * f.kb0 - 8 * f.kb3) / 8
    pxxxy = (4 * f.kb2 + 8 * f.kb4) / 8
    pxyyy = (4 * f.kb2 - 8 * f.kb4) / 8
    # value of P_ijkl depends only on the number of y indices (fully symmetric tensor)
    by_ny = [pxxxx, pxxxy, pxxyy, pxyyy, pyyyy]
    comps = []
    for i in range(2):
        for j in range(2):
            for k in range(2):
                for l in range(2):
                    comps.append(by_ny[i + j + k + l])
    p = jnp.stack(jnp.broadcast_arrays(*comps), -1)
    return q, p.reshape(p.shape[:-1] + (2, 2, 2, 2))


def reorientation(fabric: Fabric, strain):
    """Grain reorientation omega = [(Qxx-Qyy) exy + Qxy (eyy-exx)] / tr Q (paper eq. "angle").

    omega is the counter-clockwise rotation in the (x, y) frame, relative to the local rotation of the
    medium.

    Parameters
    ----------
    fabric : Fabric
        The moments.
    strain : array_like
        Voigt [exx, eyy, 2 exy] (last axis).

    Returns
    -------
    jax.Array
        omega, of the broadcast batch shape.
    """
    e = jnp.asarray(strain)
    exx, eyy, exy = e[..., 0], e[..., 1], 0.5 * e[..., 2]
    f = fabric
    return safe_div(2 * f.k1 * exy + f.k2 * (eyy - exx), 2 * f.k0)


def stress_from_strain(fabric: Fabric, strain):
    """sigma = M eps (Voigt, last axis).

    Parameters
    ----------
    fabric : Fabric
        The moments.
    strain : array_like
        [exx, eyy, 2 exy] (last axis).

    Returns
    -------
    jax.Array
        [sxx, syy, sxy] (last axis).
    """
    return jnp.einsum("...ij,...j->...i", stiffness(fabric), jnp.asarray(strain))


def strain_from_stress(fabric: Fabric, stress):
    """eps = S sigma (Voigt, last axis).

    Parameters
    ----------
    fabric : Fabric
        The moments.
    stress : array_like
        [sxx, syy, sxy] (last axis).

    Returns
    -------
    jax.Array
        [exx, eyy, 2 exy] (last axis).
    """
    return jnp.einsum("...ij,...j->...i", compliance(fabric), jnp.asarray(stress))
