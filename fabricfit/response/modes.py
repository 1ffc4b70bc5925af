"""Lekhnitskii modes in Fourier space, shared by the spectral half-plane and the layer.

At wavenumber k the two upper modes e^{i k p_j y} (Im p_j > 0) are written through the symmetric
functions of the root pair (:func:`fabricfit.response.roots.exp_pair`): sums and divided
differences of g(p) e^{lam p}, exact at the isotropic double root p1 = p2.
"""

from __future__ import annotations

from .roots import exp_pair


def pair_sums(lam, m, w2, q, w=None):
    """Sum and divided difference over the root pair of g(p) e^{lam p} for g = 1/p, 1, p, p^2 (``w``: the pair's
    :func:`~fabricfit.response.roots.root_gap` when the caller has it)."""
    ec, es = exp_pair(lam, m, w2, w)
    les = lam * es
    return {
        "inv": ((2 * m * ec - 2 * w2 * les) / q, (-ec + m * les) / q),
        "one": (2 * ec, les),
        "p": (2 * (m * ec + w2 * les), ec + m * les),
        "p2": (2 * ((m * m + w2) * ec + 2 * m * w2 * les), 2 * m * ec + (m * m + w2) * les),
    }


def pair_sums_at_surface(m, w2, q):
    """:func:`pair_sums` at lam = 0 in closed form (EC = ES = 1): no exponentials to evaluate."""
    one = 1.0 + 0.0 * m
    return {
        "inv": (2 * m / q, -one / q),
        "one": (2 * one, 0.0 * m),
        "p": (2 * m, one),
        "p2": (2 * (m * m + w2), 2 * m),
    }


def mode_fields(pair, S):
    """Per-column amplitudes of (-s_yy, s_xy, -s_xx, pp-field, qq-field) for one pair of modes.

    pp(p) = S11 p^2 - S13 p + S12 (k u_x = i * field), qq(p) = S12 p + S22/p - S23 (k u_y = i * field).
    Each entry is a (sum-column, dd-column) tuple.
    """
    s11, s12, s13, s22, s23 = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2]
    out = {}
    for j in range(2):
        one, p, p2, inv = pair["one"][j], pair["p"][j], pair["p2"][j], pair["inv"][j]
        out.setdefault("one", []).append(one)
        out.setdefault("p", []).append(p)
        out.setdefault("p2", []).append(p2)
        out.setdefault("pp", []).append(s11 * p2 - s13 * p + s12 * one)
        out.setdefault("qq", []).append(s12 * p + s22 * inv - s23 * one)
    return out


def halfplane_amplitudes(S, s, q, k, y, tx0, ty0, w=None):
    """Half-plane (tension) amplitudes (xx, yy, xy) at wavenumber k and depths y."""
    m, w2 = 0.5 * s, 0.25 * s * s - q
    a_h = -0.5 * ty0
    b_h = tx0 - s * a_h
    f = mode_fields(pair_sums(1j * k * y, m, w2, q, w), S)
    g = lambda n: a_h * f[n][0] + b_h * f[n][1]
    return -g("p2"), -g("one"), g("p")
