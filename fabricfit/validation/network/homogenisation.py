"""Homogenisation of periodic packings and their contact fabric.

:func:`homogenise` (the stress of a periodic cell under a uniform strain, affine or relaxed),
:func:`effective_stiffness` (its 3x3 Voigt stiffness), :func:`contacts` and :func:`fabric` (the
contact list and :class:`fabricfit.Fabric` of a packing).
"""

from __future__ import annotations

import numpy as np
import scipy.sparse as sp

from .build import unit_cell
from .lattice import Lattice, Packing
from .mechanics import compatibility, contact_forces, factorize, spring_diag


def _voigt(strain):
    e = np.asarray(strain, dtype=float)
    return np.array([[e[0], e[2] / 2], [e[2] / 2, e[1]]])


def _gear_possible(packing: Packing) -> bool:
    """True when alternating rotations theta_i = +-1 give zero slip everywhere: a bipartite contact
    graph (2-colourable, no self-image bonds) with equal lever arms at every contact."""
    if np.any(packing.i == packing.j) or not np.allclose(packing.lever_i, packing.lever_j):
        return False
    g = sp.coo_matrix((np.ones(packing.n_contacts), (packing.i, packing.j)), shape=(packing.n_grains,) * 2)
    colour = np.full(packing.n_grains, -1)
    adj = (g + g.T).tocsr()
    for start in range(packing.n_grains):
        if colour[start] >= 0:
            continue
        colour[start], stack = 0, [start]
        while stack:
            a = stack.pop()
            for b in adj.indices[adj.indptr[a] : adj.indptr[a + 1]]:
                if colour[b] < 0:
                    colour[b] = 1 - colour[a]
                    stack.append(b)
                elif colour[b] == colour[a]:
                    return False
    return True


def homogenise(packing: Packing, strain, relax: str = "rotations", pin_gear: bool = True):
    """Stress of a periodic packing under a uniform strain (Voigt [exx, eyy, 2 exy]).

    Centres move as u = eps x + v (v periodic); ``relax``: "none" (v = 0, theta = 0: affine and
    frozen rotations), "rotations" (v = 0, theta by torque balance) or "all" (v and theta by force
    and torque balance; one grain's translation pinned, and with ``pin_gear`` its rotation too when
    the packing admits the alternating-rotation gear mode, which never couples to a uniform strain,
    so pinning it changes no stress). Returns (sigma, theta): the Love stress
    (tension positive, Voigt [sxx, syy, sxy] of the symmetric part) per unit area of the cell and
    the grain rotations. Zero modes raise :class:`ZeroModeError`.
    """
    if relax not in ("none", "rotations", "all"):
        raise ValueError(f"relax must be 'none', 'rotations' or 'all', got {relax!r}")
    eps = _voigt(strain)
    d, _, n, t = packing.branch()
    ed = d @ eps.T  # eps . D
    delta0 = np.concatenate([np.sum(ed * n, 1)[:, None], np.sum(ed * t, 1)[:, None]], 1).ravel()  # (dn, dt) interleaved
    kd = spring_diag(packing)
    N = packing.n_grains
    x = np.zeros(3 * N)
    if relax != "none":
        b = compatibility(packing, True)
        free = np.zeros(3 * N, bool)
        free[2::3] = True
        if relax == "all":
            free[3:] = True
        if pin_gear and N > 1 and _gear_possible(packing):
            free[2] = False  # the gear mode does not couple to eps: pinning theta_0 loses nothing
        bf = b[:, free]
        kff = (bf.T @ sp.diags(kd) @ bf).tocsr()
        rhs = -(bf.T @ (kd * delta0))
        lu = factorize(packing, kff, free, True)
        x[free] = lu.solve(rhs)
    uu = x.reshape(-1, 3)
    u_fluct, theta = uu[:, :2], uu[:, 2]
    # total relative displacement: affine part plus fluctuations and rotations
    f = contact_forces(packing, u_fluct, theta)
    f = f + (packing.k_par * delta0[0::2])[:, None] * n + (packing.k_perp * delta0[1::2])[:, None] * t
    area = packing.cell_area * N
    s = f.T @ d / area  # s_ab = (1/A) sum f_a D_b
    return np.array([s[0, 0], s[1, 1], 0.5 * (s[0, 1] + s[1, 0])]), theta


def effective_stiffness(packing_or_lattice, relax: str = "rotations", pin_gear: bool = True):
    """The 3x3 Voigt stiffness of a periodic packing (or a Lattice's unit cell), tension positive:
    columns are the stresses of the unit strains. Compare with ``fabricfit.stiffness(fabric(p))``."""
    p = unit_cell(packing_or_lattice) if isinstance(packing_or_lattice, Lattice) else packing_or_lattice
    return np.stack([homogenise(p, e, relax, pin_gear)[0] for e in np.eye(3)], axis=1)


# ----------------------------------------------------------------------------- fabric
def contacts(packing: Packing, margin: float = 2.0) -> dict:
    """The contact list for :meth:`fabricfit.Fabric.from_contacts`: angles (from +x, y down),
    k_par, k_perp, lengths |D| and the area it covers, each contact counted **once**.

    Periodic cells: all contacts, area = N cell_area. Layers: the contacts *owned* by (generated
    from) free grains at least ``margin`` from free sides, area = (number of those grains) x
    cell_area -- the bulk fabric, without the deficit of the surface and the sides. (Row layers own
    no upward bonds, so their top row counts in full; a cut layer, see :func:`layer`, also drops the
    grains less than ``margin`` below its top, whose upward bonds were cut.)
    """
    d, length, _, _ = packing.branch()
    if packing.info.get("kind") == "layer":
        region = ~packing.fixed.all(axis=1) & ~(packing.fixed[:, 1] & (packing.row == packing.row.max()))
        if packing.period is None:
            half = packing.info["width"] / 2
            region &= np.abs(packing.site[:, 0]) <= half - margin
        if packing.row_spacing is None:  # a cut layer: its top grains miss their upward bonds
            region &= packing.site[:, 1] >= margin
        sel = region[packing.i]
        area = float(np.sum(region)) * packing.cell_area
    else:
        sel = np.ones(packing.n_contacts, bool)
        area = packing.n_grains * packing.cell_area
    return dict(
        angles=np.arctan2(d[sel, 1], d[sel, 0]),
        k_par=packing.k_par[sel],
        k_perp=packing.k_perp[sel],
        lengths=length[sel],
        area=area,
    )


def fabric(packing: Packing, margin: float = 2.0):
    """``fabricfit.Fabric.from_contacts(**contacts(packing, margin))``."""
    from ...fabric import Fabric

    return Fabric.from_contacts(**contacts(packing, margin))
