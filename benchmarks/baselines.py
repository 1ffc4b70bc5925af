"""What a user without fabricfit would write: the same physics in plain NumPy, fitted by SciPy.

* :func:`numpy_sigma_yy` — the half-plane point-force sigma_yy (compression positive) from the
  eight moments: M (the paper's closed form), S = M^-1, the roots p1, p2 (Im > 0) of the
  Lekhnitskii quartic by ``np.roots``, and sigma = 2 Re[(alpha x + beta y)/((x - p1 y)(x - p2 y))]
  with the traction-free half-plane coefficients (the same formula as fabricfit.response.potentials).
* :func:`scipy_fit` — ``scipy.optimize.least_squares`` (trust-region reflective, 2-point finite
  difference Jacobian) of the incompressible-orthotropic model (kb1, kb3, force scale).
The scikit-fem layer solver is :func:`fabricfit.validation.fem.layer_fem` itself.
"""

from __future__ import annotations

import numpy as np
from scipy.optimize import least_squares


def numpy_stiffness(m):
    k0, k1, k2, kb0, kb1, kb2, kb3, kb4 = m
    t0, t1, t2 = k0 + kb0, k1 + kb1, 0.5 * (k2 + kb2)
    t3 = kb3 - 0.25 * kb0 - k2**2 / (2 * k0)
    t4 = kb4 + k1 * k2 / (2 * k0)
    t5 = 0.5 * k0 - (k1**2 + k2**2) / (2 * k0)
    return np.array([[t0 + t1 + t3, -t3, t2 + t4], [-t3, t0 - t1 + t3, t2 - t4], [t2 + t4, t2 - t4, -t3 + t5]])


def numpy_sigma_yy(m, x, depth, force=1.0, angle=0.0):
    """sigma_yy (compression positive), shape (len(depth), len(x)), half-plane, point force."""
    S = np.linalg.inv(numpy_stiffness(m))
    roots = np.roots([S[0, 0], -2 * S[0, 2], 2 * S[0, 1] + S[2, 2], -2 * S[1, 2], S[1, 1]])
    up = roots[np.argsort(-roots.imag)[:2]]
    s, q = up.sum(), up.prod()
    fx, fy = force * np.sin(angle), force * np.cos(angle)
    b0 = -1j * fy / (4 * np.pi)
    b1 = 1j * fx / (2 * np.pi) - s * b0
    X, Y = np.asarray(x)[None, :], np.asarray(depth)[:, None]
    return -2 * np.real((2 * b0 * X + (b0 * s - b1) * Y) / (X * X + s * X * Y + q * Y * Y))


def incompressible(kb1, kb3):
    return np.array([2.0, 2 * kb1, 0.0, 1.0, kb1, 0.0, kb3, 0.0])


def scipy_fit(x, depth, sigma, err, p0, xtol=1e-10):
    """(kb1, kb3, scale) by least_squares with finite-difference Jacobians; (params, nfev)."""

    def residual(p):
        return ((p[2] * numpy_sigma_yy(incompressible(p[0], p[1]), x, depth) - sigma) / err).ravel()

    sol = least_squares(
        residual,
        p0,
        method="trf",
        jac="2-point",
        xtol=xtol,
        ftol=1e-12,
        gtol=1e-12,
        bounds=([-0.999, -0.25, 0.0], [0.999, 0.25, np.inf]),
    )
    return sol.x, sol.nfev


def ratio_fabric(kb1, kb3, r, phi=0.0):
    """The moments of Fabric.with_ratio(r, kb1=kb1, kb3=kb3) turned by ``phi`` (Fabric.rotate's convention)."""
    f = r / (1.0 - r)
    c2, s2, c4, s4 = np.cos(2 * phi), np.sin(2 * phi), np.cos(4 * phi), np.sin(4 * phi)
    return np.array([f, f * kb1 * c2, f * kb1 * s2, 1.0, kb1 * c2, kb1 * s2, kb3 * c4, kb3 * s4])


def scipy_fit_general(x, depth, sigma, err, family="incompressible", r=2.0 / 3.0, offset=False, xtol=1e-10):
    """The half-plane fit questions of benchmarks/questions.py by ``least_squares`` from the neutral start:
    (kb1, kb3[, phi], scale[, x0]) of the incompressible (r = 2/3), fixed-ratio or rotated fixed-ratio fabric;
    (params, nfev). Admissibility by bounds: |kb1| < 1, |kb3| <= 1/4 (the box around the admissible set)."""
    rot = family == "rotated"
    r = 2.0 / 3.0 if family == "incompressible" else r
    x = np.asarray(x, dtype=float)

    def residual(p):
        phi = p[2] if rot else 0.0
        s, x0 = p[2 + rot], (p[3 + rot] if offset else 0.0)
        return ((s * numpy_sigma_yy(ratio_fabric(p[0], p[1], r, phi), x - x0, depth) - sigma) / err).ravel()

    lo = [-0.999, -0.25] + [-np.pi] * rot + [0.0] + [-np.inf] * offset
    hi = [0.999, 0.25] + [np.pi] * rot + [np.inf] + [np.inf] * offset
    p0 = [0.0, 0.0] + [0.0] * rot + [1.0] + [0.0] * offset
    sol = least_squares(residual, p0, method="trf", jac="2-point", xtol=xtol, ftol=1e-12, gtol=1e-12, bounds=(lo, hi))
    return sol.x, sol.nfev
