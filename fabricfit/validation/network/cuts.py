"""Stress read-out of a solved layer: grain stresses, row and cut profiles, the continuum comparison.

:func:`grain_stress` (per-grain Love stress), :class:`CutProfile` and :func:`row_profiles` (one
profile per grain row), :func:`cut_profile` (the horizontal-cut estimator), and
:func:`continuum_scene` / :func:`continuum_rows` (the matching continuum Layer and its prediction).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ...response import sigma_yy
from .homogenisation import fabric as _packing_fabric
from .lattice import Packing
from .mechanics import Response


def grain_stress(packing: Packing, response: Response):
    """Per-grain Love stress, **compression positive**, shape (N, 3) Voigt [sxx, syy, sxy]:
    sigma_g = -(1/A_g) sum_{c at g} l_g f_c (x) n_c (A_g = cell_area; base reactions and the
    load act at grain centres and add nothing)."""
    _, _, n, _ = packing.branch()
    f = response.force
    out = np.zeros((packing.n_grains, 2, 2))
    for g_idx, lev in ((packing.i, packing.lever_i), (packing.j, packing.lever_j)):
        contrib = lev[:, None, None] * f[:, :, None] * n[:, None, :]
        np.add.at(out, g_idx, contrib)
    out = -out / packing.cell_area
    return np.stack([out[:, 0, 0], out[:, 1, 1], 0.5 * (out[:, 0, 1] + out[:, 1, 0])], axis=1)


@dataclasses.dataclass(frozen=True)
class CutProfile:
    """One grain row: its depth (from the top row), the grains' lattice x, sigma_yy (compression
    positive, force per unit length per grain diameter) and the grain indices."""

    depth: float
    x: np.ndarray
    sigma_yy: np.ndarray
    grains: np.ndarray


def row_profiles(packing: Packing, response: Response, include_base: bool = False):
    """Per-row sigma_yy profiles from the per-grain Love stresses (see the
    :mod:`fabricfit.validation.network` docstring).

    Row k sits at depth k s_y; its grains at their lattice sites x (jitter ignored). Without
    position jitter each interior row satisfies sum sigma_yy s_x = P cos(angle) exactly and the top
    row gives half of it; with jitter this holds on average (use :func:`cut_profile` for an exact
    balance).
    """
    if packing.row_spacing is None:
        if packing.info.get("kind") == "layer":
            raise ValueError(
                f"row_profiles needs grain rows, and this layer of {packing.info['lattice']} has none (no horizontal "
                "lattice vector): use cut_profile(packing, response, depth, bin_width, spread=True)"
            )
        raise ValueError("row_profiles needs a layer packing (grain rows); use cut_profile otherwise")
    syy = grain_stress(packing, response)[:, 1]
    last = packing.row.max() + (1 if include_base else 0)
    out = []
    for k in range(last):
        g = np.flatnonzero(packing.row == k)
        g = g[np.argsort(packing.site[g, 0])]
        out.append(CutProfile(depth=k * packing.row_spacing, x=packing.site[g, 0].copy(), sigma_yy=syy[g], grains=g))
    return out


def cut_profile(
    packing: Packing, response: Response, depth: float, bin_width: float | None = None, spread: bool = False
):
    """Horizontal-cut estimator at ``depth``: every contact whose branch segment crosses the line
    y = depth passes its vertical force (compression positive) at the crossing x. Returns
    (x_crossings, forces) or, with ``bin_width``, (bin centres, force/bin_width) on bins centred
    at 0. The forces sum to P cos(angle) for any cut through the free grains (strictly between
    grain centres, above the base: a cut through a fixed base band misses what its upper grains
    take up).

    ``spread=True`` (needs ``bin_width``) spreads each crossing's force uniformly over
    w_c = cell_area/|D_y|, the spacing of the crossings of its bond family on any horizontal line of
    a Bravais lattice (the projection of the lattice along a lattice vector is a 1-D lattice), so
    each family tiles the line and a uniform stress gives a uniform profile; binning then adds no
    sampling noise. Use it for lattices without rows, whose crossings are quasi-periodic (plain
    bins of a few grain diameters pick up one crossing more or less of a family: an error of
    ~ w_c / bin_width). The total is unchanged (exact force balance)."""
    d, _, _, _ = packing.branch()
    yi = packing.positions[packing.i, 1]
    yj = yi + d[:, 1]
    lo, hi = np.minimum(yi, yj), np.maximum(yi, yj)
    cross = (lo < depth) & (hi > depth)
    s = (depth - yi[cross]) / d[cross, 1]
    xc = packing.positions[packing.i[cross], 0] + s * d[cross, 0]
    # force transmitted downward across the cut by the part above it: the force on the lower grain
    # from the upper one, y component; f is the force on i, so the lower grain feels -f if it is j
    fy = response.force[cross, 1]
    lower_is_j = d[cross, 1] > 0
    fdown = np.where(lower_is_j, -fy, fy)
    if packing.period is not None and not isinstance(packing.period, tuple):
        w = packing.period
        xc = (xc + w / 2) % w - w / 2
    if spread:
        if bin_width is None:
            raise ValueError("cut_profile(spread=True) needs a bin_width")
        wc = packing.cell_area / np.abs(d[cross, 1])
        if packing.period is not None and not isinstance(packing.period, tuple):
            w = packing.period
            xc, fdown, wc = np.concatenate([xc - w, xc, xc + w]), np.tile(fdown, 3), np.tile(wc, 3)
            keep = np.abs(xc) - wc / 2 < w / 2
            xc, fdown, wc = xc[keep], fdown[keep], wc[keep]
        edges_n = int(math.ceil((np.max(np.abs(xc) + wc / 2) + bin_width / 2) / bin_width))
        centres = np.arange(-edges_n, edges_n + 1) * bin_width
        edges = np.append(centres - bin_width / 2, centres[-1] + bin_width / 2)
        # integral of each crossing's box up to every edge, summed over crossings
        cum = np.clip(edges[None, :] - (xc - wc / 2)[:, None], 0.0, wc[:, None]) * (fdown / wc)[:, None]
        return centres, np.diff(cum.sum(0)) / bin_width
    if bin_width is None:
        order = np.argsort(xc)
        return xc[order], fdown[order]
    edges_n = int(math.ceil((np.max(np.abs(xc)) + bin_width / 2) / bin_width))
    centres = np.arange(-edges_n, edges_n + 1) * bin_width
    idx = np.rint(xc / bin_width).astype(int) + edges_n
    sums = np.bincount(idx, weights=fdown, minlength=centres.size)
    return centres, sums / bin_width


def continuum_scene(packing: Packing, force: float = 1.0, angle: float = 0.0, sensor_width=None):
    """The fabricfit.Layer matching a layer packing: thickness = top row to base row, same base."""
    from ...response import Layer

    return Layer(
        thickness=packing.info["thickness"],
        base=packing.info["base"],
        force=force,
        angle=angle,
        load_width=None,
        sensor_width=sensor_width,
    )


def continuum_rows(
    packing: Packing,
    profiles,
    fabric=None,
    force: float = 1.0,
    angle: float = 0.0,
    sensor_width=None,
    xmax=None,
    rtol: float = 1e-6,
    scene=None,
    depth_shift: float = 0.0,
):
    """The continuum prediction ``fabricfit.sigma_yy`` of the matching Layer at each profile's
    grains (|x| <= xmax), in one call (union of the rows' x, all their depths; both padded to
    multiples of 128 and 4 so that repeated calls reuse one compilation). ``fabric`` defaults to the
    packing's own :func:`fabric`, ``scene`` to :func:`continuum_scene`; ``depth_shift`` is added
    to the row depths. Returns a list of (x, sigma_net, sigma_cont)."""
    fab = _packing_fabric(packing) if fabric is None else fabric
    scene = continuum_scene(packing, force, angle, sensor_width) if scene is None else scene
    xmax = np.inf if xmax is None else xmax
    sel = [np.abs(p.x) <= xmax + 1e-9 for p in profiles]
    xs = np.unique(np.round(np.concatenate([p.x[s] for p, s in zip(profiles, sel)]), 9))
    depth = np.array([p.depth for p in profiles]) + depth_shift
    nx, nd = -(-xs.size // 128) * 128, -(-depth.size // 4) * 4
    xq = np.concatenate([xs, np.full(nx - xs.size, xs[-1])])
    dq = np.concatenate([depth, np.full(nd - depth.size, depth[-1])])
    c = np.asarray(sigma_yy(fab, scene, xq, dq, rtol=rtol))
    out = []
    for k, (p, s) in enumerate(zip(profiles, sel)):
        idx = np.searchsorted(xs, np.round(p.x[s], 9))
        out.append((p.x[s], p.sigma_yy[s], c[k, idx]))
    return out
