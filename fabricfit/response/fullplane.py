"""Point force in an infinite anisotropic plane (the paper's d_j sigma_ij = f_i delta(x) delta(y)).

Lekhnitskii complex potentials F_j'(z_j) = A_j ln z_j, z_j = x + p_j y, written in a basis that
stays exact at the isotropic double root p1 = p2:
    A_1 = B0 + B1/(p1 - p2),  A_2 = B0 - B1/(p1 - p2),
so that sum_j g(p_j) A_j = B0 (g(p1) + g(p2)) + B1 g[p1, p2] (a divided difference). Every
stress is then rational in x, y with coefficients in s = p1 + p2, q = p1 p2, e.g.
    sigma_yy^tension = 2 Re[(B0 (2x + s y) - B1 y) / (x^2 + s x y + q y^2)].
B0, B1 (four reals) follow from force balance around the origin,
    Im(A1 + A2) = -f_y/(4 pi),  Im(p1 A1 + p2 A2) = f_x/(4 pi),
and single-valued displacements, Im(sum pp_j A_j) = Im(sum qq_j A_j) = 0 with
pp(p) = S11 p^2 + S12 - S13 p and qq(p) = S12 p + S22/p - S23 (Lekhnitskii's displacement
coefficients).
"""

from __future__ import annotations

import jax.numpy as jnp

from ..fabric import Fabric, compliance, reorientation
from .potentials import stress_tension
from .roots import upper_factor


def potential_coefficients(S, fx, fy):
    """(s, q, B0, B1) of the point-force solution for compliance S and body force (fx, fy)."""
    s, q = upper_factor(S)
    s11, s12, s13, s22, s23 = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2]
    # sum over the two roots of pp and qq, and their divided differences
    c1 = s11 * (s * s - 2 * q) + 2 * s12 - s13 * s
    d1 = s11 * s - s13
    c2 = s12 * s + s22 * s / q - 2 * s23
    d2 = s12 - s22 / q

    def im_row(c, d):  # Im(c B0 + d B1) as a row acting on (Re B0, Im B0, Re B1, Im B1)
        return jnp.stack([jnp.imag(c), jnp.real(c), jnp.imag(d), jnp.real(d)])

    one = jnp.ones_like(s)
    zero = jnp.zeros_like(s)
    mat = jnp.stack([im_row(2 * one, zero), im_row(s, one), im_row(c1, d1), im_row(c2, d2)])
    rhs = jnp.stack([-fy, fx, 0.0 * fx, 0.0 * fx]) / (4 * jnp.pi)
    b = jnp.linalg.solve(mat, rhs)
    return s, q, b[0] + 1j * b[1], b[2] + 1j * b[3]


def polar(fabric: Fabric, theta, force, angle):
    """(r sigma_rr, r sigma_tt, r sigma_rt, r omega) at angle theta from +y, compression positive.

    The ray is n = (sin t, cos t) and the tangent t = dn/dt = (cos t, -sin t).
    """
    S = compliance(fabric)
    fx, fy = force * jnp.sin(angle), force * jnp.cos(angle)
    s, q, b0, b1 = potential_coefficients(S, fx, fy)
    nx, ny = jnp.sin(theta), jnp.cos(theta)
    txx, tyy, txy = stress_tension(s, q, b0, b1, nx, ny)  # at r = 1, so these are r * sigma
    srr = -(txx * nx * nx + tyy * ny * ny + 2 * txy * nx * ny)
    stt = -(txx * ny * ny + tyy * nx * nx - 2 * txy * nx * ny)
    srt = -((txx - tyy) * nx * ny + txy * (ny * ny - nx * nx))
    strain = jnp.einsum("ij,...j->...i", S, jnp.stack([txx, tyy, txy], -1))
    return srr, stt, srt, reorientation(fabric, strain)
