"""Building packings: the periodic unit cell and supercells, and layers cut from a lattice.

:func:`unit_cell`, :func:`periodic_cell` and :func:`layer` (rows for lattices with a horizontal
lattice vector, otherwise a slab cut along the layer with loose and mechanism grains pruned),
with the disorder and pruning helpers they share.

Longer than 400 lines: the two ways of cutting a layer (rows, slab) share their disorder and
pruning helpers, which stay private to this module rather than become a public API.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse.linalg as spla

from .lattice import Disorder, Lattice, Packing, ZeroModeError
from .mechanics import factorize, stiffness_matrix


def _apply_disorder(rng, positions, bi, bj, kp, kt, n_grains, disorder, movable, protect=None):
    """Jitter movable positions, scale stiffnesses, remove bonds; all draws from ``rng`` in a fixed order."""
    positions = positions.copy()
    if disorder.jitter > 0:
        dx = rng.normal(scale=disorder.jitter, size=positions.shape)
        positions[movable] += dx[movable]
    if disorder.stiffness > 0:
        s = 1.0 + disorder.stiffness * rng.uniform(-1.0, 1.0, size=kp.shape)
        kp, kt = kp * s, kt * s
    keep = np.ones(bi.shape, dtype=bool)
    if disorder.remove > 0:
        target = int(round(disorder.remove * bi.size))
        order = rng.permutation(bi.size)
        deg = np.bincount(bi, minlength=n_grains) + np.bincount(bj, minlength=n_grains)
        removed = 0
        for c in order:
            if removed >= target:
                break
            a, b = bi[c], bj[c]
            if protect is not None and protect[c]:
                continue
            if deg[a] > disorder.min_contacts and deg[b] > disorder.min_contacts:
                keep[c] = False
                deg[a] -= 1
                deg[b] -= 1
                removed += 1
    return positions, keep, kp, kt


def _levers(length):
    return 0.5 * length, 0.5 * length


def _bonded(lattice, pos, site, bi, bj, sh, kp, kt, **fields):
    """The Packing of grains at ``pos`` (lattice sites ``site``) bonded i -> j across the shifts ``sh``,
    lever arms half the bond length, per-cell area of ``lattice``; ``fields`` are the rest."""
    d = pos[bj] + sh - pos[bi]
    li, lj = _levers(np.hypot(d[:, 0], d[:, 1]))
    return Packing(
        positions=pos,
        site=site,
        i=bi,
        j=bj,
        shift=sh,
        k_par=kp,
        k_perp=kt,
        lever_i=li,
        lever_j=lj,
        cell_area=lattice.cell_area,
        **fields,
    )


def unit_cell(lattice: Lattice) -> Packing:
    """One grain per periodic cell (the Bravais cell): every bond joins the grain to an image of itself."""
    shifts = np.array([lattice.vector(m, n) for (m, n, _, _) in lattice.bonds], dtype=float)
    c = len(lattice.bonds)
    length = np.hypot(shifts[:, 0], shifts[:, 1])
    li, lj = _levers(length)
    z = np.zeros(c, dtype=int)
    return Packing(
        positions=np.zeros((1, 2)),
        site=np.zeros((1, 2)),
        i=z,
        j=z,
        shift=shifts,
        k_par=np.array([b[2] for b in lattice.bonds], float),
        k_perp=np.array([b[3] for b in lattice.bonds], float),
        lever_i=li,
        lever_j=lj,
        row=np.array([-1]),
        fixed=np.zeros((1, 3), bool),
        cell_area=lattice.cell_area,
        period=(tuple(lattice.a1), tuple(lattice.a2)),
        info=dict(kind="unit_cell", lattice=lattice.name),
    )


def periodic_cell(lattice: Lattice, n1: int, n2: int, disorder: Disorder = Disorder(), seed=None) -> Packing:
    """A periodic supercell of n1 x n2 Bravais cells (periods n1 a1 and n2 a2), optionally disordered."""
    if n1 < 1 or n2 < 1:
        raise ValueError(f"periodic_cell needs n1, n2 >= 1, got {n1}, {n2}")
    m, n = np.meshgrid(np.arange(n1), np.arange(n2), indexing="ij")
    m, n = m.ravel(), n.ravel()
    a1, a2 = np.array(lattice.a1), np.array(lattice.a2)
    site = m[:, None] * a1 + n[:, None] * a2
    index = lambda mm, nn: (mm % n1) * n2 + (nn % n2)
    bi, bj, sh, kp, kt = [], [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        mj, nj = m + dm, n + dn
        wrap = (mj // n1)[:, None] * (n1 * a1) + (nj // n2)[:, None] * (n2 * a2)
        bi.append(index(m, n))
        bj.append(index(mj, nj))
        sh.append(wrap)
        kp.append(np.full(m.size, kpar))
        kt.append(np.full(m.size, kperp))
    bi, bj, sh, kp, kt = (np.concatenate(v) for v in (bi, bj, sh, kp, kt))
    rng = np.random.default_rng(seed)
    pos, keep, kp, kt = _apply_disorder(
        rng, site, bi, bj, kp, kt, site.shape[0], disorder, np.ones(site.shape[0], bool)
    )
    bi, bj, sh, kp, kt = bi[keep], bj[keep], sh[keep], kp[keep], kt[keep]
    return _bonded(
        lattice,
        pos,
        site,
        bi,
        bj,
        sh,
        kp,
        kt,
        row=np.full(site.shape[0], -1),
        fixed=np.zeros((site.shape[0], 3), bool),
        period=(tuple(n1 * a1), tuple(n2 * a2)),
        info=dict(
            kind="periodic_cell", lattice=lattice.name, n1=n1, n2=n2, seed=seed, disorder=dataclasses.asdict(disorder)
        ),
    )


def layer(
    lattice: Lattice,
    width: float,
    thickness: float,
    *,
    base: str = "no-slip",
    periodic: bool = False,
    disorder: Disorder = Disorder(),
    seed=None,
) -> Packing:
    """A layer of the lattice: sites with 0 <= y <= thickness (y down), |x| <= width/2.

    **Lattices with horizontal rows** (a horizontal lattice vector of index <= 12, spacing s_x;
    row spacing s_y = cell_area/s_x: the square lattice at 0 or 45 deg, the triangular and
    symmetric rhombic lattices). Rows are k = 0 (top, through the origin, where the force acts)
    ... K (the base, at y = K s_y <= thickness). ``base``: "no-slip" fixes (u_x, u_y, theta) of
    the base row; "frictionless" fixes only u_y there (plus u_x of the base grain under the load,
    against the rigid slide). ``periodic``: x periodic with period ``width`` (rounded to a
    multiple of s_x), else free sides. ``disorder`` (seeded by ``seed``) jitters all grains but
    the base row and the loaded grain, scales stiffnesses and removes bonds (never bonds of the
    top two rows, where removal leaves surface mechanisms; each grain keeps >=
    ``disorder.min_contacts`` contacts).

    **Any other orientation** (e.g. ``square(0.3)``, ``triangular(0.2)``, a tilted rhombic
    lattice): the lattice is cut along the slab, with no rows (``row`` = -1, ``row_spacing`` =
    None; use :func:`cut_profile` for profiles, :func:`row_profiles` raises).

    - Sites: 0 <= y <= thickness and |x| <= width/2. ``periodic=True`` raises (no lattice
      period along x); ``base="frictionless"`` raises (the base is a band of grains at
      different depths, not a row on a wall: pinning only their u_y leaves the band's own
      springs as a stiff skin, not sigma_xy = 0).
    - Base: the grains within one bond length L (the longest bond) of the bottom,
      y > thickness - L, all fixed (u, theta = 0; "no-slip"). Every free grain then has all its
      downward bonds (length <= L) inside the packing.
    - Loose surface grains: a free grain with fewer than 2 non-collinear contacts (cut off at the
      top surface or at a side corner) is removed, repeatedly until none is left. Then, while the
      free stiffness is singular (the pivot test and null vectors of :func:`solve`'s zero-mode
      detection), the grains with <= 2 contacts that move in a zero mode (e.g. a chain of three
      two-contact grains along a side) are removed too, repeatedly (skipped when some k_perp = 0:
      free rotations are left for :func:`solve` to report). The count is ``info["pruned"]``; any
      mechanism left is reported by :func:`solve` (ZeroModeError). Pruning comes before disorder,
      whose bond removal keeps the ``disorder.min_contacts`` rule.
    - Loaded grain: after pruning, the free grain nearest x = 0, the top-most among ties (in
      practice the lattice origin, at y = 0); depth is measured from its centre.
    - Continuum thickness ``info["thickness"]``: from the loaded grain to the *top* of the base
      band, thickness - L (the best of the choices measured, see the :mod:`fabricfit.validation.network` docstring);
      ``info["slab"]`` keeps the requested thickness, ``info["bond_length"]`` is L.
    - Disorder as above, with "the top two rows" read as "bonds with an end less than L below
      the loaded grain".
    """
    if base not in ("no-slip", "frictionless"):
        raise ValueError(f"unknown base {base!r}: choose 'no-slip' or 'frictionless'")
    if lattice.row_period() is None:
        return _cut_layer(lattice, width, thickness, base, periodic, disorder, seed)
    return _row_layer(lattice, width, thickness, base, periodic, disorder, seed)


def _row_layer(lattice, width, thickness, base, periodic, disorder, seed):
    """:func:`layer` for a lattice with horizontal rows (unchanged row construction)."""
    p, q, sx = lattice.row_period()
    sy = lattice.cell_area / sx
    n_rows = int(math.floor(thickness / sy + 1e-9)) + 1
    if n_rows < 3:
        raise ValueError(f"thickness {thickness} holds fewer than 3 rows (row spacing {sy:.6g})")
    # enumerate integer sites (m, n) covering the box
    a = np.array([lattice.a1, lattice.a2]).T  # columns a1, a2
    ainv = np.linalg.inv(a)
    half = width / 2 + 1e-9
    ymax = (n_rows - 1) * sy + 1e-9
    corners = np.array([[-half, -1e-9], [half, -1e-9], [-half, ymax], [half, ymax]]) @ ainv.T
    lo, hi = np.floor(corners.min(0)) - 1, np.ceil(corners.max(0)) + 1
    mm, nn = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    mm, nn = mm.ravel().astype(np.int64), nn.ravel().astype(np.int64)
    xy = np.stack([mm, nn], 1) @ a.T
    rows = np.rint(xy[:, 1] / sy)
    if periodic:
        n_per = max(int(round(width / sx)), 2)
        width = n_per * sx
        ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (xy[:, 0] >= -width / 2 - 1e-9) & (xy[:, 0] < width / 2 - 1e-9)
    else:
        ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (np.abs(xy[:, 0]) <= half)
    mm, nn, xy, rows = mm[ok], nn[ok], xy[ok], rows[ok].astype(int)
    order = np.lexsort((xy[:, 0], rows))
    mm, nn, xy, rows = mm[order], nn[order], xy[order], rows[order]
    key = {(int(a_), int(b_)): k for k, (a_, b_) in enumerate(zip(mm, nn))}
    bi, bj, sh, kp, kt = [], [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        for g in range(mm.size):
            tm, tn = int(mm[g] + dm), int(nn[g] + dn)
            s = np.zeros(2)
            if periodic:
                x = xy[g, 0] + lattice.vector(dm, dn)[0]
                w = math.floor((x + width / 2) / width + 1e-9)
                tm, tn = tm - w * n_per * p, tn - w * n_per * q
                s = np.array([w * width, 0.0])
            h = key.get((tm, tn))
            if h is None or h == g:
                continue
            bi.append(g)
            bj.append(h)
            sh.append(s)
            kp.append(kpar)
            kt.append(kperp)
    bi, bj = np.array(bi, dtype=np.int64), np.array(bj, dtype=np.int64)
    sh, kp, kt = np.array(sh, float).reshape(-1, 2), np.array(kp, float), np.array(kt, float)
    # free sides: drop (iteratively) non-base grains left with a single contact at the corners
    while True:
        deg = np.bincount(bi, minlength=xy.shape[0]) + np.bincount(bj, minlength=xy.shape[0])
        drop = (deg < 2) & (rows != n_rows - 1)
        if not np.any(drop):
            break
        keep_g = ~drop
        new_index = np.cumsum(keep_g) - 1
        keep_b = keep_g[bi] & keep_g[bj]
        bi, bj, sh, kp, kt = new_index[bi[keep_b]], new_index[bj[keep_b]], sh[keep_b], kp[keep_b], kt[keep_b]
        xy, rows = xy[keep_g], rows[keep_g]
    base_row = rows == n_rows - 1
    loaded = int(np.flatnonzero((rows == 0) & (np.abs(xy[:, 0]) < 1e-9))[0])
    movable = ~base_row
    movable[loaded] = False
    rng = np.random.default_rng(seed)
    protect = (rows[bi] <= 1) | (rows[bj] <= 1)  # removal near the free surface leaves mechanisms
    pos, keep, kp, kt = _apply_disorder(rng, xy, bi, bj, kp, kt, xy.shape[0], disorder, movable, protect)
    bi, bj, sh, kp, kt = bi[keep], bj[keep], sh[keep], kp[keep], kt[keep]
    fixed = np.zeros((xy.shape[0], 3), bool)
    if base == "no-slip":
        fixed[base_row] = True
    else:
        fixed[base_row, 1] = True
        below = np.flatnonzero(base_row)[np.argmin(np.abs(xy[base_row, 0]))]
        fixed[below, 0] = True
    return _bonded(
        lattice,
        pos,
        xy,
        bi,
        bj,
        sh,
        kp,
        kt,
        row=rows,
        fixed=fixed,
        row_spacing=sy,
        row_step=sx,
        period=(width if periodic else None),
        info=dict(
            kind="layer",
            lattice=lattice.name,
            width=width,
            thickness=(n_rows - 1) * sy,
            n_rows=n_rows,
            base=base,
            periodic=periodic,
            seed=seed,
            disorder=dataclasses.asdict(disorder),
            loaded=loaded,
        ),
    )


def _drop_grains(drop, xy, is_base, bi, bj, kp, kt):
    """Remove the grains flagged in ``drop`` and their bonds, renumbering the remaining bonds."""
    keep_g = ~drop
    new_index = np.cumsum(keep_g) - 1
    keep_b = keep_g[bi] & keep_g[bj]
    return xy[keep_g], is_base[keep_g], new_index[bi[keep_b]], new_index[bj[keep_b]], kp[keep_b], kt[keep_b]


def _loose_grains(n_grains, bi, bj, n, candidates, tol=1e-6):
    """Grains among ``candidates`` with fewer than 2 non-collinear contacts (normals ``n`` per bond)."""
    g = np.concatenate([bi, bj])
    nn = np.concatenate([n, n])  # collinearity ignores the sign of the normal
    first = np.full(n_grains, -1)
    order = np.argsort(g, kind="stable")
    gs = g[order]
    starts = np.flatnonzero(np.r_[True, gs[1:] != gs[:-1]]) if gs.size else np.zeros(0, int)
    first[gs[starts]] = order[starts]
    spread = np.zeros(n_grains)
    ref = nn[first[g]]
    np.maximum.at(spread, g, np.abs(ref[:, 0] * nn[:, 1] - ref[:, 1] * nn[:, 0]))
    return candidates & (spread <= tol)


def _mechanism_grains(xy, bi, bj, kp, kt, is_base):
    """Grains with <= 2 contacts that move in a zero mode of the free stiffness (None: no zero mode).

    Uses the pivot test of :func:`.solve.factorize` and the null vectors of its diagnosis (``solve._diagnose``)."""
    n_g = xy.shape[0]
    d = xy[bj] - xy[bi]
    length = np.hypot(d[:, 0], d[:, 1])
    li, lj = _levers(length)
    z = np.zeros((n_g, 3), bool)
    z[is_base] = True
    p = Packing(
        positions=xy,
        site=xy,
        i=bi,
        j=bj,
        shift=np.zeros((bi.size, 2)),
        k_par=kp,
        k_perp=kt,
        lever_i=li,
        lever_j=lj,
        row=np.full(n_g, -1),
        fixed=z,
        cell_area=1.0,
    )
    free = ~z.ravel()
    kff = stiffness_matrix(p)[free][:, free]
    try:
        factorize(p, kff, free, True)
        return None
    except ZeroModeError:
        pass
    scale = float(np.max(np.abs(kff.diagonal())))
    n = kff.shape[0]
    k = min(6, n - 1)
    if n <= 600:
        w, v = np.linalg.eigh(kff.toarray())
        w, v = w[:k], v[:, :k]
    else:
        w, v = spla.eigsh(kff.tocsc(), k=k, sigma=-1e-6 * scale, which="LM")
    modes = v[:, np.abs(w) < 1e-7 * scale]
    if modes.shape[1] == 0:
        return np.zeros(n_g, bool)
    full = np.zeros((3 * n_g, modes.shape[1]))
    full[free] = modes
    amp = np.sqrt(np.sum(full.reshape(n_g, 3, -1) ** 2, axis=(1, 2)))
    return (amp > 1e-3 * amp.max()) & (p.coordination() <= 2) & ~is_base


def _cut_layer(lattice, width, thickness, base, periodic, disorder, seed):
    """:func:`layer` for a lattice without horizontal rows: a slab cut from the lattice."""
    if periodic:
        raise ValueError(
            f"periodic=True needs a lattice period along x, and {lattice.name} has no horizontal lattice vector: "
            "use periodic=False (free sides) or a lattice with horizontal rows"
        )
    if base != "no-slip":
        raise ValueError(
            f"base={base!r} needs horizontal grain rows (a base row on a wall); {lattice.name} has none: "
            "use base='no-slip' (a fixed base band) or a lattice with horizontal rows"
        )
    bond = np.array([lattice.vector(m, n) for (m, n, _, _) in lattice.bonds], dtype=float)
    blen = float(np.max(np.hypot(bond[:, 0], bond[:, 1])))
    if thickness < 3 * blen:
        raise ValueError(
            f"thickness {thickness} is less than 3 bond lengths ({blen:.6g}): no free grains above the base band"
        )
    a = np.array([lattice.a1, lattice.a2]).T
    ainv = np.linalg.inv(a)
    half = width / 2 + 1e-9
    ymax = thickness + 1e-9
    corners = np.array([[-half, -1e-9], [half, -1e-9], [-half, ymax], [half, ymax]]) @ ainv.T
    lo, hi = np.floor(corners.min(0)) - 1, np.ceil(corners.max(0)) + 1
    mm, nn = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    mm, nn = mm.ravel().astype(np.int64), nn.ravel().astype(np.int64)
    xy = np.stack([mm, nn], 1) @ a.T
    ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (np.abs(xy[:, 0]) <= half)
    mm, nn, xy = mm[ok], nn[ok], xy[ok]
    order = np.lexsort((xy[:, 0], xy[:, 1]))
    mm, nn, xy = mm[order], nn[order], xy[order]
    key = {(int(a_), int(b_)): k for k, (a_, b_) in enumerate(zip(mm, nn))}
    bi, bj, kp, kt = [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        for g in range(mm.size):
            h = key.get((int(mm[g] + dm), int(nn[g] + dn)))
            if h is None or h == g:
                continue
            bi.append(g)
            bj.append(h)
            kp.append(kpar)
            kt.append(kperp)
    bi, bj = np.array(bi, dtype=np.int64), np.array(bj, dtype=np.int64)
    kp, kt = np.array(kp, float), np.array(kt, float)
    is_base = xy[:, 1] > thickness - blen + 1e-9
    # loose surface grains (top surface, side corners): fewer than 2 non-collinear contacts; iterate
    pruned = 0
    while True:
        d = xy[bj] - xy[bi]
        drop = _loose_grains(xy.shape[0], bi, bj, d / np.hypot(d[:, 0], d[:, 1])[:, None], ~is_base)
        if not np.any(drop):
            break
        pruned += int(np.sum(drop))
        xy, is_base, bi, bj, kp, kt = _drop_grains(drop, xy, is_base, bi, bj, kp, kt)
    # mechanisms left by the cut (e.g. a chain of >= 3 two-contact grains along a side): the null
    # vectors of the free stiffness (the zero-mode detection of solve) name them; drop their grains
    # with <= 2 contacts and repeat. Skipped when some k_perp = 0 (free rotations: solve reports them).
    while np.all(kt > 0) and bi.size:
        mech = _mechanism_grains(xy, bi, bj, kp, kt, is_base)
        if mech is None or not np.any(mech):
            break
        pruned += int(np.sum(mech))
        xy, is_base, bi, bj, kp, kt = _drop_grains(mech, xy, is_base, bi, bj, kp, kt)
    free_g = np.flatnonzero(~is_base)
    loaded = int(free_g[np.lexsort((xy[free_g, 1], np.round(np.abs(xy[free_g, 0]), 9)))[0]])
    y0 = float(xy[loaded, 1])
    xy = xy - np.array([0.0, y0])
    movable = ~is_base
    movable[loaded] = False
    rng = np.random.default_rng(seed)
    protect = (xy[bi, 1] < blen - 1e-9) | (xy[bj, 1] < blen - 1e-9)  # removal near the free surface leaves mechanisms
    pos, keep, kp, kt = _apply_disorder(rng, xy, bi, bj, kp, kt, xy.shape[0], disorder, movable, protect)
    bi, bj, kp, kt = bi[keep], bj[keep], kp[keep], kt[keep]
    fixed = np.zeros((xy.shape[0], 3), bool)
    fixed[is_base] = True
    sh = np.zeros((bi.size, 2))
    h_cont = thickness - blen - y0  # continuum base: the top of the base band (fabricfit.validation.network docstring)
    return _bonded(
        lattice,
        pos,
        xy,
        bi,
        bj,
        sh,
        kp,
        kt,
        row=np.full(xy.shape[0], -1),
        fixed=fixed,
        row_spacing=None,
        row_step=None,
        period=None,
        info=dict(
            kind="layer",
            lattice=lattice.name,
            width=width,
            thickness=h_cont,
            slab=thickness,
            n_rows=None,
            base=base,
            periodic=False,
            seed=seed,
            disorder=dataclasses.asdict(disorder),
            loaded=loaded,
            bond_length=blen,
            base_top=thickness - blen - y0,
            pruned=pruned,
        ),
    )
