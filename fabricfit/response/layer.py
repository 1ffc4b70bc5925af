"""Finite layer 0 <= y <= h on a base: the field reflected by the base, in Fourier space.

sigma_layer = sigma_halfplane (closed form, :mod:`fabricfit.response.potentials`) + reflected field,
    reflected(x, y) = (1/pi) Re int_0^inf R(k, y) Lhat(k) What(k) e^{i k x} dk,
R = hat sigma_layer - hat sigma_halfplane, which decays like e^{-k (2h - y) Im p}: no delta
singularity is left in the quadrature. Per wavenumber two solvers, chosen by k h max|p|:

* **modal** (k h max|p| >= 1): four Lekhnitskii modes, the upper pair referenced to the surface
  (lam = i k y) and the lower (conjugate) pair referenced to the base (lam' = i k (y - h)), so no
  exponential exceeds 1 for any k h; pairs written in divided differences (exact at p1 = p2).
  Unknowns are the *corrections* to the half-plane coefficients, so R is computed directly,
  with full relative accuracy even when it is e^{-700} small.
* **transfer** (k h max|p| < 1): the state v = (k u_x, k u_y, s_xy, s_yy) obeys dv/dy = k N v,
  v(y) = expm(k y N) v(0); well conditioned as k h -> 0, where the modal basis degenerates. It runs on the
  leading nodes that can need it only (:func:`transfer_nodes`: about a tenth of them at tail >= 32).

Boundary conditions: free surface with the applied traction at y = 0; at y = h either
``no-slip`` (u = 0) or ``frictionless`` (u_y = 0, s_xy = 0).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import compliance
from .modes import halfplane_amplitudes, mode_fields, pair_sums, pair_sums_at_surface
from .potentials import halfplane_coefficients, window_stress
from .quadrature import gauss_legendre01, window_factor
from .roots import slowest_decay, upper_factor


def state_matrix(S):
    """N with dv/dy = k N v for v = (k u_x, k u_y, s_xy, s_yy) (tension-positive Fourier amplitudes)."""
    s11, s12, s13, s22, s23, s33 = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]
    i = 1j
    # s_xx = c . v with c = (i/S11, 0, -S13/S11, -S12/S11)
    c = jnp.stack([i / s11, 0.0 * s11 + 0j, -s13 / s11 + 0j, -s12 / s11 + 0j])
    e = lambda *v: jnp.stack([jnp.asarray(t, dtype=c.dtype) for t in v])
    row0 = s13 * c + e(0.0, -i, s33, s23)
    row1 = s12 * c + e(0.0, 0.0, s23, s22)
    row2 = -i * c
    row3 = e(0.0, 0.0, -i, 0.0)
    return jnp.stack([row0, row1, row2, row3]), c


def _base_rows(base):
    return ("pp", "qq") if base == "no-slip" else ("qq", "p")


def modal_reflected(S, s, q, k, h, y, base, tx0, ty0):
    """Reflected (tension) amplitudes (R_xx, R_yy, R_xy) at wavenumber k > 0 and depths y (modal)."""
    m, w2 = 0.5 * s, 0.25 * s * s - q
    mc, w2c, qc = jnp.conj(m), jnp.conj(w2), jnp.conj(q)
    ik = 1j * k
    up0 = mode_fields(pair_sums_at_surface(m, w2, q), S)
    upH = mode_fields(pair_sums(ik * h, m, w2, q), S)
    lo0 = mode_fields(pair_sums(-ik * h, mc, w2c, qc), S)
    loH = mode_fields(pair_sums_at_surface(mc, w2c, qc), S)
    # half-plane coefficients (upper pair only): -F_one(0) = ty0, F_p(0) = tx0
    a_h = -0.5 * ty0
    b_h = tx0 - s * a_h
    rows, rhs = [], []
    for name in ("one", "p"):  # top: the correction leaves the applied traction unchanged
        rows.append(jnp.stack([up0[name][0], up0[name][1], lo0[name][0], lo0[name][1]]))
        rhs.append(0.0 * a_h)
    for name in _base_rows(base):
        rows.append(jnp.stack([upH[name][0], upH[name][1], loH[name][0], loH[name][1]]))
        rhs.append(-(a_h * upH[name][0] + b_h * upH[name][1]))
    coef = jnp.linalg.solve(jnp.stack(rows), jnp.stack(rhs))
    upy = mode_fields(pair_sums(ik * y, m, w2, q), S)
    loy = mode_fields(pair_sums(ik * (y - h), mc, w2c, qc), S)
    f = lambda n: coef[0] * upy[n][0] + coef[1] * upy[n][1] + coef[2] * loy[n][0] + coef[3] * loy[n][1]
    return -f("p2"), -f("one"), f("p")


_TAYLOR_TERMS = 30


def _expm_powers(N):
    """P_n = N^n / n! for n < _TAYLOR_TERMS: expm(t N) = sum_n t^n P_n (used for |t| max|p| < 1)."""
    powers = [jnp.eye(4, dtype=N.dtype)]
    for n in range(1, _TAYLOR_TERMS):
        powers.append(powers[-1] @ N / n)
    return jnp.stack(powers)


def transfer_reflected(S, s, q, k, h, y, base, tx0, ty0):
    """Reflected amplitudes at small k h by the transfer matrix expm(k y N) (Taylor series)."""
    N, c = state_matrix(S)
    P = _expm_powers(N)
    n = jnp.arange(_TAYLOR_TERMS)
    T = jnp.einsum("n,nij->ij", (k * h) ** n, P)
    t0 = jnp.stack([tx0, ty0]).astype(T.dtype)
    rows = jnp.array([0, 1]) if base == "no-slip" else jnp.array([1, 2])
    Tr = T[rows]
    u0 = jnp.linalg.solve(Tr[:, :2], -Tr[:, 2:] @ t0)
    v0 = jnp.concatenate([u0, t0])
    V = jnp.einsum("yn,ni->yi", (k * y[:, None]) ** n, P @ v0)
    sxy, syy = V[:, 2], V[:, 3]
    sxx = V @ c
    hxx, hyy, hxy = halfplane_amplitudes(S, s, q, k, y, tx0, ty0)
    return sxx - hxx, syy - hyy, sxy - hxy


TRANSFER_TIERS = (32.0, 8.0)  # tails from which the transfer solver runs on the nodes x < 1/tier only


TRANSFER_MARGIN = 1.001  # covers the rounding of k h max|p| at a node on the bound (composite rules put one there)


def transfer_nodes(n_k: int, tail: float) -> int:
    """How many leading wavenumber nodes can need the transfer solver (k h max|p| < 1). u = k h runs over
    [0, U], U = tail / min Im p, and min Im p <= max |p|, so such a node has x = u / U < 1 / tail: counted
    below TRANSFER_MARGIN / tier for the largest tier <= tail (TRANSFER_TIERS: one compile key per tier), else
    every node of the rule."""
    x = gauss_legendre01(int(n_k))[0]
    tier = next((t for t in TRANSFER_TIERS if tail >= t), None)
    return int(x.size) if tier is None else int(np.count_nonzero(x < TRANSFER_MARGIN / tier))


K_CHUNK = 2048  # wavenumbers per vmapped chunk
POINT_CHUNK = 2048  # points per step of the point synthesis (its memory: n_k x 3 x POINT_CHUNK numbers)
DENSE_DEPTHS = 8  # up to this many distinct depths the synthesis forms every depth at every point (real products)


def reflected_amplitudes(fabric, scene, depth, n_k, tail, n_transfer=None):
    """The base's reflected field in Fourier space at the distinct ``depth`` values: (k, A) with A of shape
    (n_k, 3, len(depth)) such that reflected_c(x, depth_d) = Re sum_j A[j, c, d] e^{i k_j x} (the quadrature
    weights, the window factors and 1/(pi h) included; tension-positive). ``n_transfer`` (static): the leading
    nodes that can need the transfer solver (:func:`transfer_nodes`; None: every node)."""
    S = compliance(fabric)
    s, q = upper_factor(S)
    beta, _, pmax = slowest_decay(S)
    fx, fy = scene.force_vector()
    h = scene.thickness
    umax = tail / beta
    xg, wg = gauss_legendre01(int(n_k))
    u = umax * jnp.asarray(xg, dtype=umax.dtype)
    wu = umax * jnp.asarray(wg, dtype=umax.dtype)
    k = u / h
    n_transfer = k.size if n_transfer is None else int(n_transfer)
    # per wavenumber the transfer matrix below k h max|p| = 1, the modes above (each guarded: double where);
    # vmapped in chunks (XLA:CPU stalls on one batch of > ~8000 pairs of small batched solves)
    small = k * h * pmax < 1.0
    chunks = lambda f, kk: jax.lax.map(lambda v: jnp.stack(f(v)), kk, batch_size=min(kk.size, K_CHUNK))  # noqa: E731
    km = jnp.where(small, 2.0 / (h * pmax), k)
    refl = chunks(lambda v: modal_reflected(S, s, q, v, h, depth, scene.base, -fx, -fy), km)
    if n_transfer:  # only the leading nodes can be small (transfer_nodes)
        kt = jnp.where(small[:n_transfer], k[:n_transfer], 0.5 / (h * pmax))
        rt = chunks(lambda v: transfer_reflected(S, s, q, v, h, depth, scene.base, -fx, -fy), kt)
        refl = refl.at[:n_transfer].set(jnp.where(small[:n_transfer, None, None], rt, refl[:n_transfer]))
    kern = window_factor(k, scene.widths) * wu / (jnp.pi * h)  # (nk,)
    return k, refl * kern[:, None, None]


def _halfplane_part(fabric, scene, x, y, n_window):
    """The closed-form half-plane field (tension-positive) at (x, y), broadcast: the layer's direct part."""
    S = compliance(fabric)
    s, q = upper_factor(S)
    beta, _, _ = slowest_decay(S)
    b0, b1 = halfplane_coefficients(s, *scene.force_vector())
    return window_stress(s, q, b0, b1, x, y, scene.widths, beta, n_window)


def layer_stress(fabric, scene, x, depth, n_k, tail, n_window, n_transfer=None):
    """(sxx, syy, sxy), compression positive, in a Layer scene on the grid depth x x; ``n_transfer`` (static):
    the leading nodes that can need the transfer solver (:func:`transfer_nodes`; None: every node)."""
    half = _halfplane_part(fabric, scene, x[None, :], depth[:, None], n_window)
    k, amp = reflected_amplitudes(fabric, scene, depth, n_k, tail, n_transfer)
    phase = jnp.exp(1j * k[:, None] * x[None, :])  # (nk, nx)
    r = jnp.real(jnp.einsum("kcd,kx->cdx", amp, phase))  # the x-synthesis: one product
    return tuple(-(half[c] + r[c]) for c in range(3))


def layer_stress_points(fabric, scene, x, depths, i_depth, n_k, tail, n_window, n_transfer=None):
    """(sxx, syy, sxy), compression positive, in a Layer scene at the points (x_i, depths[i_depth_i]) (each
    (N,)): the reflected field is solved at the distinct ``depths`` only and synthesised at each point, in
    steps of POINT_CHUNK points, so memory grows with N, not with N times the distinct positions."""
    half = _halfplane_part(fabric, scene, x, depths[i_depth], n_window)
    k, amp = reflected_amplitudes(fabric, scene, depths, n_k, tail, n_transfer)
    n, n_depths = x.shape[0], depths.shape[0]
    ar, ai = jnp.real(amp), jnp.imag(amp)

    def synth(xc, ic):  # Re sum_k A[k, c, d_i] e^{i k x_i} = sum_k Re A cos(k x_i) - Im A sin(k x_i)
        kx = k[:, None] * xc[None, :]
        cos, sin = jnp.cos(kx), jnp.sin(kx)
        if n_depths <= DENSE_DEPTHS:  # every depth at every point by two real products, then each point's own
            full = jnp.einsum("kcd,kn->cdn", ar, cos) - jnp.einsum("kcd,kn->cdn", ai, sin)
            return jnp.take_along_axis(full, ic[None, None, :], axis=1)[:, 0]
        return jnp.sum(ar[:, :, ic] * cos[:, None, :] - ai[:, :, ic] * sin[:, None, :], axis=0)

    if n <= POINT_CHUNK:
        r = synth(x, i_depth)
    else:
        pad = -n % POINT_CHUNK
        xs = jnp.concatenate([x, jnp.zeros(pad, x.dtype)]).reshape(-1, POINT_CHUNK)
        ids = jnp.concatenate([i_depth, jnp.zeros(pad, i_depth.dtype)]).reshape(-1, POINT_CHUNK)
        r = jax.lax.map(lambda a: synth(*a), (xs, ids)).transpose(1, 0, 2).reshape(3, -1)[:, :n]
    return tuple(-(half[c] + r[c]) for c in range(3))
