"""Mechanics of a packing: compatibility and stiffness matrices, zero-mode detection, the static solve.

:func:`compatibility` (B), :func:`spring_diag` and :func:`stiffness_matrix` (K = B^T diag(k) B),
:func:`factorize` (SuperLU with the zero-mode pivot test and its one-line diagnosis),
:func:`contact_forces`, :class:`Response` and :func:`solve` (the layer experiment's K U = F).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

from .lattice import ZERO_MODE_TOL, Packing, ZeroModeError


def compatibility(packing: Packing, rotations: bool = True):
    """B (2C x 3N): rows delta.n and delta.t of every contact, columns (u_x, u_y, theta) per grain."""
    _, _, n, t = packing.branch()
    c = packing.n_contacts
    i, j = packing.i, packing.j
    rows_n, rows_t = 2 * np.arange(c), 2 * np.arange(c) + 1
    r, col, val = [], [], []
    for k in range(2):
        r += [rows_n, rows_n, rows_t, rows_t]
        col += [3 * j + k, 3 * i + k, 3 * j + k, 3 * i + k]
        val += [n[:, k], -n[:, k], t[:, k], -t[:, k]]
    if rotations:
        r += [rows_t, rows_t]
        col += [3 * i + 2, 3 * j + 2]
        val += [-packing.lever_i, -packing.lever_j]
    b = sp.coo_matrix(
        (np.concatenate(val), (np.concatenate(r), np.concatenate(col))), shape=(2 * c, 3 * packing.n_grains)
    )
    return b.tocsr()


def spring_diag(packing: Packing):
    """The spring stiffnesses of the rows of :func:`compatibility`: (k_par, k_perp) of each contact,
    interleaved (2C,)."""
    k = np.empty(2 * packing.n_contacts)
    k[0::2], k[1::2] = packing.k_par, packing.k_perp
    return k


def stiffness_matrix(packing: Packing, rotations: bool = True):
    """K = B^T diag(k_par, k_perp) B (3N x 3N, sparse CSR), DOFs (u_x, u_y, theta) per grain."""
    b = compatibility(packing, rotations)
    return (b.T @ sp.diags(spring_diag(packing)) @ b).tocsr()


def _describe_grain(packing, g):
    s = f"grain {g}"
    if packing.row[g] >= 0:
        s += f" (row {packing.row[g]}, x={packing.site[g, 0]:.4g})"
    elif packing.info.get("kind") == "layer":
        s += f" (x={packing.site[g, 0]:.4g}, y={packing.site[g, 1]:.4g})"
    return s


def _diagnose(packing, kff, free, rotations, scale):
    """Classify the null space of the free-DOF stiffness; return a one-line description."""
    n = kff.shape[0]
    kmodes = min(6, n - 1)
    try:
        if n <= 600:
            w, v = np.linalg.eigh(kff.toarray())
            w, v = w[:kmodes], v[:, :kmodes]
        else:
            w, v = spla.eigsh(kff, k=kmodes, sigma=-1e-6 * scale, which="LM")
    except Exception:  # pragma: no cover - diagnosis is best effort
        return "singular stiffness (zero pivot); could not compute its null vectors"
    zero = np.abs(w) < 1e-7 * scale
    modes = v[:, zero] if np.any(zero) else v[:, np.argsort(np.abs(w))[:1]]
    count = f"{'>= ' if np.all(zero) and kmodes < n else ''}{max(int(np.sum(zero)), 1)} zero mode(s)"
    full = np.zeros((3 * packing.n_grains, modes.shape[1]))
    full[free] = modes
    u = full.reshape(packing.n_grains, 3, -1)
    amp = np.sqrt(np.sum(u**2, axis=(1, 2)))
    active = np.flatnonzero(amp > 1e-3 * amp.max())
    top = active[np.argsort(-amp[active])][:2]
    where = ", ".join(_describe_grain(packing, g) for g in top)
    th = u[:, 2, :]
    rot_only = np.sum(th**2) > (1 - 1e-8) * np.sum(u**2)
    if rotations and rot_only:
        slip = packing.lever_i[:, None] * th[packing.i] + packing.lever_j[:, None] * th[packing.j]
        if np.all(np.abs(slip) < 1e-6 * np.abs(th).max()):
            return (
                f"{count}: gear mode (alternating rotations of {active.size} grains with zero slip at every contact, "
                f"e.g. {where}); fix some rotation (e.g. base='no-slip') or use a non-bipartite packing"
            )
        return f"{count}: free grain rotations ({active.size} grains, e.g. {where})"
    deg = packing.coordination()
    two = int(np.sum(deg[active] <= 2))
    return (
        f"{count}: mechanism spanning {active.size} grain(s), e.g. {where}; {two} of them have <= 2 contacts "
        "(chains of two-contact grains, or too few contacts for central-force rigidity)"
    )


def factorize(packing, kff, free, rotations):
    """SuperLU with diagonal pivoting (LDL^T pivots for SPD K); raise ZeroModeError on a zero pivot."""
    scale = float(np.max(np.abs(kff.diagonal()))) if kff.shape[0] else 1.0
    cnt = packing.coordination()
    free_g = np.unique(np.flatnonzero(free) // 3)
    lonely = free_g[cnt[free_g] == 0]
    if lonely.size:
        raise ZeroModeError(
            f"singular network: {lonely.size} free grain(s) without contacts, e.g. "
            f"{_describe_grain(packing, lonely[0])}"
        )
    if rotations and np.any(free[2::3]):
        kt_max = np.zeros(packing.n_grains)
        np.maximum.at(kt_max, packing.i, packing.k_perp)
        np.maximum.at(kt_max, packing.j, packing.k_perp)
        spin = np.flatnonzero(free[2::3] & (kt_max == 0))
        if spin.size:
            raise ZeroModeError(
                f"singular network: {spin.size} zero mode(s): free grain rotations, k_perp = 0 at every contact of "
                f"{_describe_grain(packing, spin[0])} and others; pass rotations=False (torque-free grains)"
            )
    try:
        lu = spla.splu(kff.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        piv = np.abs(lu.U.diagonal())
        bad = piv.min() < ZERO_MODE_TOL * scale
    except RuntimeError:
        lu, bad = None, True
    if bad:
        raise ZeroModeError("singular network: " + _diagnose(packing, kff, free, rotations, scale))
    return lu


@dataclasses.dataclass(frozen=True)
class Response:
    """Solution of a layer experiment: ``u (N, 2)``, ``theta (N,)`` (grain reorientations,
    counter-clockwise in the (x, y-down) frame), ``force (C, 2)`` the tension force f on grain i of
    each contact, ``reaction (N, 3)`` the forces and torque the base exerts on each grain, ``load``
    the applied force vector and the loaded grain."""

    u: np.ndarray
    theta: np.ndarray
    force: np.ndarray
    reaction: np.ndarray
    load: tuple
    loaded: int


def contact_forces(packing: Packing, u, theta):
    """Tension forces f = k_par (delta.n) n + k_perp (delta.t) t on grain i of every contact."""
    _, _, n, t = packing.branch()
    du = u[packing.j] - u[packing.i]
    dn = np.sum(du * n, axis=1)
    dt = np.sum(du * t, axis=1) - packing.lever_i * theta[packing.i] - packing.lever_j * theta[packing.j]
    return (packing.k_par * dn)[:, None] * n + (packing.k_perp * dt)[:, None] * t


def solve(
    packing: Packing, force: float = 1.0, angle: float = 0.0, grain: int | None = None, rotations: bool = True
) -> Response:
    """Static response to a force P (sin angle, cos angle) (y down) on the centre of ``grain``
    (default: the layer's top-centre grain). ``rotations=False`` freezes every theta at 0.

    Raises :class:`ZeroModeError` (one line, naming the mode) if the free stiffness is singular.
    """
    g = packing.info.get("loaded") if grain is None else grain
    if g is None:
        raise ValueError("solve needs a loaded grain (a layer packing, or grain=...)")
    k = stiffness_matrix(packing, rotations)
    fixed = packing.fixed.copy()
    if not rotations:
        fixed[:, 2] = True
    free = ~fixed.ravel()
    if packing.period is not None and np.all(packing.fixed[:, 0] == False) and packing.info.get("kind") == "layer":  # noqa: E712
        raise ValueError("an x-periodic layer needs a base that fixes u_x somewhere")
    kff = k[free][:, free]
    lu = factorize(packing, kff, free, rotations)
    f = np.zeros(3 * packing.n_grains)
    f[3 * g] = force * math.sin(angle)
    f[3 * g + 1] = force * math.cos(angle)
    x = np.zeros(3 * packing.n_grains)
    x[free] = lu.solve(f[free])
    reaction = (k @ x - f).reshape(-1, 3)  # K x = f + R: R is what the supports exert on the grains
    reaction[free.reshape(-1, 3)] = 0.0
    uu = x.reshape(-1, 3)
    return Response(
        u=uu[:, :2].copy(),
        theta=uu[:, 2].copy(),
        force=contact_forces(packing, uu[:, :2], uu[:, 2]),
        reaction=reaction,
        load=(force * math.sin(angle), force * math.cos(angle)),
        loaded=g,
    )
