"""PeGS2 text output to grains and contacts: ``particle_positions.txt`` and ``Adjacency_list.txt``.

PeGS2 is the Daniels lab's photoelastic grain solver (MATLAB). The format, confirmed from the source of the fork
XD1729/PeGS2 @f1e2515 (adjacencyMatrix.m, contactDetect.m, diskSolve.m, solver_original.m and its test data; the
canonical upstream repository was not located), not from a run:

``particle_positions.txt``: comma-separated lines ``frame,id,x,y,r,edge`` (no header): the centre and radius in
pixels, in the image frame (y points down, which is fabricfit's depth already: no flip), ``edge`` the side of the
image a grain touches (0 none; not used here). ``Adjacency_list.txt``: lines ``frame,id1,id2,tangential_force,
normal_force``, one per contact and grain: each contact is written from both grains' sides; ``id2 = -1`` is a wall
(at most one line per grain: PeGS keeps the last; dropped and counted: :class:`~fabricfit.io.sides.SidedContacts`).
The forces are ``f cos(alpha)`` (normal, compressive: pushing id1 away from id2) and ``f sin(alpha)``
(tangential), f and alpha fitted to each grain's fringe pattern **separately**: the two sides of a contact agree
only to the fits' accuracy (averaged where they differ by less than ``tolerance``, :data:`TOLERANCE` of the largest
force by default; the reading's note gives the largest difference), and a side whose fit failed PeGS's
thresholds (fmin, fmax, emax) is not written.

Not confirmed: the **rotational sense** of alpha (the tangential force's direction) is not documented. Defined
here, for a line (i, j) with n the unit vector from i's centre to j's in the stored (x, y) pixel frame::

    force on i by j = -normal_force n + tangential_force t,   t = (-n_y, n_x) ('ccw') or (n_y, -n_x) ('cw')

'ccw' is the positive rotation of the stored coordinates, from +x towards +y (on an image displayed with y down
it turns clockwise on the screen); it is the sense of the project's grain network (fabricfit.validation.network).
With either sense Newton's third law makes a contact's two lines carry the same two numbers, so the double listing
cannot tell; the grains' force balance can: :func:`read_adjacency` with ``tangential=None`` computes each grain's
residual |sum of its own lines' forces| / sum |force| for both senses, over the grains with >= 2 contacts, no wall
line and every contact listed from their side, and takes the sense whose median residual is :data:`CLEAR` times
smaller; it refuses when neither is (pass ``tangential``). PeGS balances each grain's fitted forces after the fit
(forceBalance.m, "unmodified from PeGS1" per diskSolve.m, read in jekollmer/PEGS @762bdc5: exact for two
contacts, approximate for more), so real output should decide; worked out by hand from its two-contact case, with
beta = atan2(dy, dx) in image coordinates as PeGS1 computes it, the balanced sense is 'ccw' here (not checked
against the fringe model or a run: hence the test from the data, not a default).

Out of scope: PeGS1's ``.mat`` files (and PeGS2's), and PeGS1's symmetrised force matrix ``*-joAdjacencyAbs.dlm``.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from .csv import numeric_rows, read_lines, remembered
from .grains import Grains
from .sides import SidedContacts, check_listed, merge_sides
from .snapshots import missing_snapshot, real_argument

#: how far a contact's two fitted sides may differ, relative to the largest force: each grain's fit is its own, so
#: real output differs by the fits' error (a mismatched frame or a misread file by the forces themselves)
TOLERANCE = 0.5

POSITION_COLUMNS = ("frame", "id", "x", "y", "r", "edge")
ADJACENCY_COLUMNS = ("frame", "id1", "id2", "tangential_force", "normal_force")
#: the factor by which one sense's median residual must beat the other's to be chosen
CLEAR = 3.0
SENSES = ("ccw", "cw")


@dataclasses.dataclass(frozen=True, eq=False)
class AdjacencyContacts(SidedContacts):
    """:class:`~fabricfit.io.sides.SidedContacts` of an adjacency list, with the tangential sense used."""

    #: 'ccw' or 'cw' (the module's definition); None where every tangential force is zero (no sense needed)
    tangential: str | None = None
    #: how the sense was chosen, in words
    tangential_how: str = ""

    def note(self) -> str:
        sense = "not needed" if self.tangential is None else self.tangential
        return f"{super().note()}; tangential sense {sense}: {self.tangential_how}"


def _table(path, names):
    """(label, rows (L, len(names)), their 1-based line numbers) of a comma-separated numeric file, parsed once per
    file within :func:`~fabricfit.io.csv.read_once` (read-only arrays: the frames, the positions and the adjacency
    readers share them)."""
    return remembered(("pegs", tuple(names)), path, lambda: _read_only(_parsed(path, names)))


def _read_only(out):
    for v in out[1:]:
        v.setflags(write=False)
    return out


def _parsed(path, names):
    label = pathlib.Path(path).name
    lines = read_lines(path, label)
    keep = [k for k, s in enumerate(lines) if s.strip()]
    if not keep:
        raise ValueError(f"{label}: empty file: no lines {','.join(names)}")
    a = numeric_rows([lines[k] for k in keep], [k + 1 for k in keep], names, label)
    for c, name in enumerate(names):
        if name in ("frame", "id", "id1", "id2"):
            off = np.flatnonzero(a[:, c] != np.rint(a[:, c]))
            if off.size:
                raise ValueError(f"{label}:{keep[off[0]] + 1}: column {name}: {a[off[0], c]} is not an integer")
    return label, a, np.asarray(keep) + 1


def _frame(a, frame, label):
    frame = real_argument(frame, "frame", integer=True)
    frames = np.unique(a[:, 0]).astype(np.int64)
    if frame is None:
        return int(frames[-1])
    if frame not in frames:
        raise missing_snapshot(label, f"frame {frame}", frames)
    return frame


def frames(path) -> list[int]:
    """The frames of a PeGS2 text file (``particle_positions.txt`` or ``Adjacency_list.txt``), sorted."""
    names = POSITION_COLUMNS if _width(path) == len(POSITION_COLUMNS) else ADJACENCY_COLUMNS
    _, a, _ = _table(path, names)
    return [int(f) for f in np.unique(a[:, 0])]


def _width(path):
    label = pathlib.Path(path).name
    first = next((s for s in read_lines(path, label) if s.strip()), "")
    return len(first.split(","))


def read_positions(path, *, frame=None) -> Grains:
    """The grains of ``particle_positions.txt``, the last frame or ``frame``.

    Ids, centres and radii in pixels, in the image frame (y down: fabricfit's depth, no flip)."""
    label, a, _ = _table(path, POSITION_COLUMNS)
    f = _frame(a, frame, label)
    a = a[a[:, 0] == f]
    return Grains(a[:, 1].astype(np.int64), a[:, 2], a[:, 3], a[:, 4], source=f"{label}@frame={f}")


def _residuals(ri, wall_rows, lo_hi_counts, force_by_sense, size, n_grains):
    """Per sense, the residuals |sum f| / sum |f| of the grains fit for the test (see the module docstring)."""
    own = np.bincount(ri, minlength=n_grains)
    fit = (own >= 2) & (own == lo_hi_counts)
    fit[wall_rows] = False
    total = np.bincount(ri, weights=size, minlength=n_grains)
    fit &= total > 0
    out = {}
    for sense, f in force_by_sense.items():
        s = np.zeros((n_grains, 2))
        np.add.at(s, ri, f)
        out[sense] = np.hypot(s[fit, 0], s[fit, 1]) / total[fit]
    return out, int(fit.sum())


def read_adjacency(path, grains: Grains, *, frame=None, tangential=None,
                   tolerance: float = TOLERANCE) -> AdjacencyContacts:  # fmt: skip
    """The grain-grain contacts of ``Adjacency_list.txt``, each pair once, the last frame or ``frame``.

    ``grains``: from :func:`read_positions`, the same frame; walls are dropped and counted. ``tangential``: 'ccw',
    'cw' or None (found from the grains' force balance; see the module docstring); ``tolerance``: how far a pair's
    two sides may disagree, relative to the largest force (PeGS fits each grain separately: e.g. 0.3)."""
    if tangential not in (None, *SENSES):
        raise ValueError(f"tangential must be 'ccw', 'cw' or None, got {tangential!r}")
    label, a, num = _table(path, ADJACENCY_COLUMNS)
    f = _frame(a, frame, label)
    sel = a[:, 0] == f
    a, num = a[sel], num[sel]
    wall = a[:, 2] < 0
    wall_ids = a[wall, 1].astype(np.int64)
    check_listed(grains, wall_ids, num[wall], label)  # a wall line by its own line's number
    g, num = a[~wall], num[~wall]
    if g.shape[0] == 0:
        raise ValueError(f"{label}: frame {f}: no grain-grain contacts (only {int(wall.sum())} wall lines)")
    i_ids, j_ids = g[:, 1].astype(np.int64), g[:, 2].astype(np.int64)
    for ids in (i_ids, j_ids):
        check_listed(grains, ids, num, label)
    ri, rj = grains.rows_of(i_ids), grains.rows_of(j_ids)
    d = np.stack([grains.x[rj] - grains.x[ri], grains.y[rj] - grains.y[ri]], 1)
    length = np.hypot(d[:, 0], d[:, 1])
    zero = np.flatnonzero(length <= 1e-12 * grains.diameter)
    if zero.size:
        raise ValueError(f"{label}:{num[zero[0]]}: grains {i_ids[zero[0]]} and {j_ids[zero[0]]} have one centre")
    n = d / length[:, None]
    t_ccw = np.stack([-n[:, 1], n[:, 0]], 1)
    ft, fn = g[:, 3:4], g[:, 4:5]
    forces = {s: -fn * n + (1.0 if s == "ccw" else -1.0) * ft * t_ccw for s in SENSES}
    sense, how = _decide(tangential, ft, fn, ri, rj, grains, wall_ids, forces, label, f)
    return merge_sides(grains, i_ids, j_ids, forces[sense or "ccw"], num, label=label, source=f"{label}@frame={f}",
                       tolerance=tolerance, far=_far(grains), cls=AdjacencyContacts, walls=int(wall.sum()), snapshot=f,
                       tangential=sense, tangential_how=how)  # fmt: skip


def _far(grains):
    return (f"the centres in {grains.source} are that far apart: not a touching pair (a misdetected contact), or "
            "the positions are of another frame or another run than the adjacency list's")  # fmt: skip


def _decide(tangential, ft, fn, ri, rj, grains, wall_ids, forces, label, frame):
    """The tangential sense and how it was chosen."""
    scale = float(np.max(np.hypot(ft, fn)))
    if not np.any(np.abs(ft) > 1e-12 * scale):
        return None, "every tangential force is zero"
    if tangential is not None:
        return tangential, "given"
    pairs = np.unique(np.minimum(ri, rj) * np.int64(grains.n) + np.maximum(ri, rj))
    counts = np.bincount(pairs // grains.n, minlength=grains.n) + np.bincount(pairs % grains.n, minlength=grains.n)
    res, k = _residuals(ri, grains.rows_of(wall_ids), counts, forces, np.hypot(ft, fn)[:, 0], grains.n)
    if k == 0:
        raise ValueError(f"{label}: frame {frame}: no grain with >= 2 contacts listed from its side and no "
                         "wall contact to find the tangential sense from: pass tangential='ccw' or 'cw' "
                         "(--tangential)")  # fmt: skip
    m = {s: float(np.median(r)) for s, r in res.items()}
    best, other = sorted(SENSES, key=lambda s: m[s])
    if not m[best] * CLEAR <= m[other] or math.isclose(m[best], m[other]):
        raise ValueError(f"{label}: frame {frame}: the tangential sense is ambiguous: the median force residual per "
                         f"grain is {m['ccw']:.3g} (ccw) vs {m['cw']:.3g} (cw) over {k} grains, not {CLEAR:g} times "
                         "apart: pass tangential='ccw' or 'cw' (--tangential)")  # fmt: skip
    return best, (f"found from the force balance: median |sum f|/sum |f| per grain {m[best]:.2g} ({best}) vs "
                  f"{m[other]:.2g} ({other}) over {k} grains")  # fmt: skip
