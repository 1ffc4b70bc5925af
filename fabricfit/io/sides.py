"""Contacts listed from both grains' sides, as MercuryDPM's ``.fstat`` and PeGS2's adjacency lists write them.

Such a file writes a contact (i, j) once from each grain: i's line gives the force on i by j, j's line the force
on j by i. :func:`merge_sides` keeps each pair once, as (lower row, higher row) of the grains, checks Newton's
third law on the pairs listed twice (the two forces opposite to ``tolerance`` of the snapshot's force scale, the
largest force of its lines) and averages the two sides; a pair listed from one side only is kept as that side
gives it. Wall contacts are the readers' to drop: the walls lie outside the packing and the coarse-graining's
force balance per depth counts grain-grain contacts only (:mod:`fabricfit.io.coarse`); :class:`SidedContacts`
keeps their count.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from .grains import LONG_BRANCH, Contacts, Grains
from .snapshots import real_argument

#: the default tolerance of a pair's two sides, relative to the force scale (a DEM engine writes both sides from
#: one interaction: they agree to the printed digits)
TOLERANCE = 1e-6
#: what a long branch means, by default: the two grains are too far apart to touch
FAR = "not a contact: the grains are too far apart to touch"


@dataclasses.dataclass(frozen=True, eq=False)
class SidedContacts(Contacts):
    """:class:`~fabricfit.io.grains.Contacts` read from a both-sides listing, with what the reading did."""

    #: wall contacts dropped (outside the packing)
    walls: int = 0
    #: pairs listed from one grain's side only (the other grain fixed, a periodic ghost, or filtered out)
    one_sided: int = 0
    #: the largest disagreement of a pair's two sides, relative to the force scale (0 when none is listed twice)
    mismatch: float = 0.0
    #: the snapshot read (a time or a frame)
    snapshot: float | int | None = None

    def note(self) -> str:
        """What the reading dropped and merged, in one line."""
        return (f"{self.n} contacts; {self.walls} wall contact{'s' * (self.walls != 1)} dropped (outside the "
                f"packing); {self.one_sided} pair{'s' * (self.one_sided != 1)} listed from one side only; the two "
                f"sides agree to {self.mismatch:.1e} of the force scale")  # fmt: skip


def check_listed(grains: Grains, ids, lines, label: str, what: str = "grain") -> None:
    """One-line ValueError "<label>:<line>: <what> <id> is not in the positions file" for the first of ``ids``
    (a file's grain ids, ``lines`` their lines' numbers) that ``grains`` lacks."""
    found = np.isin(ids, grains.id)
    if not found.all():
        k = int(np.flatnonzero(~found)[0])
        raise ValueError(f"{label}:{lines[k]}: {what} {ids[k]} is not in the positions file ({grains.source})")


def merge_sides(grains: Grains, i_ids, j_ids, force, lines, *, label: str, source: str, branch=None,
                tolerance: float = TOLERANCE, far: str = FAR, cls=SidedContacts,
                **fields) -> SidedContacts:  # fmt: skip
    """Each pair of a both-sides listing once, Newton's third law checked, the two sides averaged.

    ``i_ids``, ``j_ids``: the grain ids of each line (walls removed), ``force`` (L, 2) the force on i by j,
    ``branch`` (L, 2) the vector from i to j (default: the centres' difference), ``lines`` the lines' numbers in
    ``label`` for the messages; ``far``: what a branch longer than :data:`~fabricfit.io.grains.LONG_BRANCH` radii
    sums means in the format, for its refusal; ``fields`` go to ``cls`` (e.g. ``walls``)."""
    tolerance = real_argument(tolerance, "tolerance")
    if tolerance is None or tolerance < 0:
        raise ValueError(f"tolerance must be a finite number >= 0, got {tolerance!r}")
    i_ids, j_ids = np.asarray(i_ids, np.int64), np.asarray(j_ids, np.int64)
    lines = np.asarray(lines)
    force = np.asarray(force, float).reshape(-1, 2)
    if i_ids.size == 0:
        raise ValueError(f"{label}: no grain-grain contacts in the snapshot")
    for ids in (i_ids, j_ids):
        check_listed(grains, ids, lines, label)
    ri, rj = grains.rows_of(i_ids), grains.rows_of(j_ids)
    same = np.flatnonzero(ri == rj)
    if same.size:
        raise ValueError(f"{label}:{lines[same[0]]}: a contact of grain {i_ids[same[0]]} with itself")
    line_branch = np.stack([grains.x[rj] - grains.x[ri], grains.y[rj] - grains.y[ri]], 1)
    if branch is not None:
        line_branch = np.asarray(branch, float).reshape(-1, 2)
    length = np.hypot(line_branch[:, 0], line_branch[:, 1])
    long = np.flatnonzero(length > LONG_BRANCH * (grains.radius[ri] + grains.radius[rj]))
    if long.size:  # refused here, by line, rather than by the merged pair's index in Contacts
        c = long[0]
        raise ValueError(f"{label}:{lines[c]}: the contact ({i_ids[c]}, {j_ids[c]}): its branch is {length[c]:.4g} "
                         f"long, more than {LONG_BRANCH} x the radii's sum ({far})")  # fmt: skip
    flip = np.where(ri < rj, 1.0, -1.0)[:, None]  # orient every line as (lower row, higher row)
    lo, hi = np.minimum(ri, rj), np.maximum(ri, rj)
    f_lo = flip * force  # the force on the lower row's grain by the higher one
    b_lo = None if branch is None else flip * line_branch
    key = lo * np.int64(grains.n) + hi
    side = (ri > rj).astype(np.int64)  # 0: the lower grain's line, 1: the higher grain's
    order = np.lexsort((side, key))
    k, s = key[order], side[order]
    twice = np.flatnonzero((k[1:] == k[:-1]) & (s[1:] == s[:-1]))
    if twice.size:
        c = order[twice[0] + 1]
        raise ValueError(f"{label}:{lines[c]}: the contact ({i_ids[c]}, {j_ids[c]}) is listed a second time from "
                         f"grain {i_ids[c]}'s side (first on line {lines[order[twice[0]]]})")  # fmt: skip
    uk, first, counts = np.unique(k, return_index=True, return_counts=True)
    scale = float(np.max(np.hypot(force[:, 0], force[:, 1])))
    scale = scale if scale > 0 else 1.0
    pair = np.flatnonzero(counts == 2)
    a, b = order[first[pair]], order[first[pair] + 1]
    off = np.hypot(*(f_lo[a] - f_lo[b]).T) / scale
    mismatch = float(off.max()) if off.size else 0.0
    if mismatch > tolerance:
        m = int(np.argmax(off))
        c, d = a[m], b[m]
        raise ValueError(f"{label}:{lines[c]},{lines[d]}: the two sides of the contact ({i_ids[c]}, {j_ids[c]}) "
                         f"disagree: the force on {i_ids[c]} is ({force[c, 0]:.6g}, {force[c, 1]:.6g}), on "
                         f"{i_ids[d]} ({force[d, 0]:.6g}, {force[d, 1]:.6g}), not opposite: off by {off[m]:.2g} of "
                         f"the force scale (tolerance {tolerance:g})")  # fmt: skip
    inv = np.empty(k.size, np.int64)
    inv[order] = np.repeat(np.arange(uk.size), counts)
    total = np.zeros((uk.size, 2))
    np.add.at(total, inv, f_lo)
    total /= counts[:, None]
    plo, phi = uk // grains.n, uk % grains.n
    if b_lo is None:
        pb = np.stack([grains.x[phi] - grains.x[plo], grains.y[phi] - grains.y[plo]], 1)
    else:
        pb = np.zeros((uk.size, 2))
        np.add.at(pb, inv, b_lo)
        pb /= counts[:, None]
    return cls(grains, plo, phi, total, pb, None, None, source, one_sided=int(np.sum(counts == 1)),
               mismatch=mismatch, **fields)  # fmt: skip
