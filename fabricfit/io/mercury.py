"""MercuryDPM output to grains and contacts: the ``.data`` file of the particles and the ``.fstat`` of the contacts.

The format, confirmed from MercuryDPM's source (kuwt/MercuryDPM_fork @fb0ebf1, 2024: DPMBase::outputXBallsData,
DPMBase::writeFstatHeader, BaseInteraction::writeToFStat; Documentation/Pages/Analysing.dox), not from a run:

``.data``, one snapshot after the other, each a header line then one line per particle, in the particle
handler's order (a particle's index in the ``.fstat`` is its row, 0-based, in the snapshot)::

    N time xmin ymin xmax ymax                      (2D)   x y vx vy r angleZ -omegaZ info
    N time xmin ymin zmin xmax ymax zmax            (3D)   x y z vx vy vz r alpha beta gamma omx omy omz info

(the code writes x y in 2D, where the documentation says x z; a 3D file is read when its particles lie in one
plane z = const: fabricfit's packings are 2D, in x and y).

``.fstat``, one snapshot after the other, each three ``#`` lines (``# time version``, ``# xmin ymin zmin xmax
ymax zmax``, ``# rmin rmax 0 0 0 0``; version 1 writes the contact point, the legacy version 0 the centre point)
then one line per contact side, 16 columns (also for 2D runs)::

    time i j cx cy cz delta deltat fn ft nx ny nz tx ty tz

The force on particle i is ``fn n + ft t``, n the unit normal from j towards i (fn > 0 repulsive), t the unit
tangential direction. A particle-particle contact is written twice, once from each particle (n and t flipped),
except a fixed particle's line and a periodic ghost's (internal bonds are not written). ``j < 0`` is a wall
(j = -wallIndex-1; its n and t are flipped by a bug the source notes): wall contacts are dropped and counted
(:class:`~fabricfit.io.sides.SidedContacts`). The snapshot's time is its header's; the lines' first column is not
used (older versions wrote the interaction's start time there).

Read, each pair once (:func:`~fabricfit.io.sides.merge_sides`: the two sides averaged after Newton's third law is
checked; a pair listed once, as that side gives it). The branch vector is the centres' difference, checked
against the contact's own geometry, -(r_i + r_j - delta) n (spheres: delta = r_i + r_j - distance): they must
agree to :data:`GEOMETRY` of the radii's sum (else the two files are not the same snapshot); where the centres lie
more than 1.5 radii sums apart (a contact across a periodic side whose far particle is listed at its own place)
the branch is that geometry's vector.

Not confirmed: serial runs write periodic ghost particles into the ``.data`` (the handler's whole list, from the
source), and whether a contact across a periodic side is then listed from both real particles' sides (to be
counted twice) was not checked in a run: check a periodic run's contact count before coarse-graining it.
MercuryDPM's y usually points up (gravity along -y): read with ``y_up=True`` so that y is depth.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .csv import numeric_rows, read_lines
from .grains import LONG_BRANCH, Grains
from .sides import TOLERANCE, SidedContacts, check_listed, merge_sides
from .snapshots import missing_snapshot, real_argument

FSTAT_COLUMNS = ("time", "i", "j", "cx", "cy", "cz", "delta", "deltat", "fn", "ft", "nx", "ny", "nz", "tx", "ty",
                 "tz")  # fmt: skip
#: the largest gap, relative to the radii's sum, between the centres' difference and -(r_i + r_j - delta) n
GEOMETRY = 1e-4
#: a line whose centres and own geometry are both too far apart, refused
FAR = ("its overlap delta and normal put the particles that far apart, and so do their centres: not a touching "
       "pair, or the delta column is not the overlap")  # fmt: skip
_DATA = {6: ("2D", 4), 8: ("3D", 6)}  # header fields: (kind, radius column)


def _lines(path):
    label = pathlib.Path(path).name
    return label, read_lines(path, label)


def _number(text, what, label, k):
    try:
        v = float(text)
    except ValueError:
        raise ValueError(f"{label}:{k + 1}: {what}: not a number: {text!r}") from None
    if not math.isfinite(v):
        raise ValueError(f"{label}:{k + 1}: {what}: {text} (not finite)")
    return v


def _pick(times, time, label, what):
    time = real_argument(time, "time")
    if time is None:
        return len(times) - 1
    for k, t in enumerate(times):
        if t == time or math.isclose(t, time, rel_tol=1e-9, abs_tol=0.0):
            return k
    raise missing_snapshot(label, f"{what} at time {time:g}", times, lambda t: f"{t:g}")


def _table(lines, rows, names, label):
    """The numbers of ``lines[rows]``, whitespace-separated (:func:`~fabricfit.io.csv.numeric_rows`)."""
    return numeric_rows([lines[k] for k in rows], [k + 1 for k in rows], names, label, delimiter=None)


def data_snapshots(path) -> list[tuple[float, int, int, int]]:
    """The snapshots of a ``.data`` file: (time, header line index, particle count, header field count)."""
    return _data_snapshots(*_lines(path))


def _data_snapshots(label, lines):
    out, k = [], 0
    while k < len(lines):
        fields = lines[k].split()
        if not fields:
            k += 1
            continue
        if len(fields) not in _DATA:
            raise ValueError(f"{label}:{k + 1}: expected a snapshot header 'N time xmin ymin xmax ymax' (2D) or 'N "
                             f"time xmin ymin zmin xmax ymax zmax' (3D), got {len(fields)} fields (the snapshot "
                             "before has more particle lines than its N?)")  # fmt: skip
        n = _number(fields[0], "the particle count N", label, k)
        if n < 0 or n != int(n):
            raise ValueError(f"{label}:{k + 1}: the particle count N must be an integer >= 0, got {fields[0]}")
        out.append((_number(fields[1], "the time", label, k), k, int(n), len(fields)))
        k += 1 + int(n)
        if k > len(lines):
            raise ValueError(f"{label}:{out[-1][1] + 1}: {int(n)} particles announced, "
                             f"{len(lines) - out[-1][1] - 1} lines follow")  # fmt: skip
    if not out:
        raise ValueError(f"{label}: empty file: no snapshot header 'N time xmin ymin xmax ymax'")
    return out


def read_data(path, *, time=None, y_up: bool = False) -> Grains:
    """The particles of a ``.data`` file as grains, the last snapshot or the one at ``time``.

    Ids are the particles' indices (rows, 0-based); ``y_up``: y points up in the file (MercuryDPM's usual frame)."""
    label, lines = _lines(path)
    snaps = _data_snapshots(label, lines)
    t, head, n, width = snaps[_pick([s[0] for s in snaps], time, label, "snapshot")]
    kind, rcol = _DATA[width]
    names = (("x", "y", "vx", "vy", "r", "angleZ", "-omegaZ", "info") if kind == "2D" else
             ("x", "y", "z", "vx", "vy", "vz", "r", "alpha", "beta", "gamma", "omx", "omy", "omz", "info"))  # fmt: skip
    a = _table(lines, range(head + 1, head + 1 + n), names, label)
    if kind == "3D" and n and np.ptp(a[:, 2]) > 1e-6 * np.mean(a[:, rcol]):
        raise ValueError(f"{label}: time {t:g}: a 3D packing (z spans {np.ptp(a[:, 2]):.4g}): fabricfit reads a "
                         "monolayer, particles in one plane z = const")  # fmt: skip
    return Grains.from_columns(np.arange(n), a[:, 0], a[:, 1], a[:, rcol], y_up=y_up, source=f"{label}@t={t:g}")


def fstat_snapshots(path) -> list[tuple[float, list[int]]]:
    """The snapshots of a ``.fstat`` file: (time, the indices of its contact lines)."""
    return _fstat_snapshots(*_lines(path))


def _fstat_snapshots(label, lines):
    out = []
    for k, s in enumerate(lines):
        s = s.strip()
        if not s:
            continue
        if s.startswith("#"):
            fields = s[1:].split()
            if len(fields) == 2:  # '# time version' opens a snapshot; the box and radii lines have six numbers
                out.append((_number(fields[0], "the snapshot's time", label, k), []))
            continue
        if not out:
            raise ValueError(f"{label}:{k + 1}: a contact line before the first snapshot header '# time version'")
        out[-1][1].append(k)
    if not out:
        raise ValueError(f"{label}: no snapshot header '# time version' in the file (not a MercuryDPM .fstat)")
    return out


def read_fstat(path, grains: Grains, *, time=None, y_up: bool = False, tolerance: float = TOLERANCE) -> SidedContacts:
    """The grain-grain contacts of a ``.fstat``, each pair once, the last snapshot or the one at ``time``.

    ``grains``: from :func:`read_data`, the same snapshot and ``y_up``; wall contacts are dropped and counted;
    ``tolerance``: how far a pair's two sides may disagree, relative to the largest force."""
    label, lines = _lines(path)
    snaps = _fstat_snapshots(label, lines)
    t, rows = snaps[_pick([s[0] for s in snaps], time, label, "snapshot")]
    if not rows:
        raise ValueError(f"{label}: time {t:g}: no contacts in the snapshot")
    a = _table(lines, rows, FSTAT_COLUMNS, label)
    num = np.asarray(rows) + 1
    for c in (1, 2):
        bad = np.flatnonzero(a[:, c] != np.rint(a[:, c]))
        if bad.size:
            raise ValueError(f"{label}:{num[bad[0]]}: column {FSTAT_COLUMNS[c]}: {a[bad[0], c]} is not an index")
    wall = a[:, 2] < 0
    g = a[~wall]
    num = num[~wall]
    if g.shape[0] == 0:
        raise ValueError(f"{label}: time {t:g}: only wall contacts in the snapshot ({int(wall.sum())})")
    flip = -1.0 if y_up else 1.0
    n = g[:, 10:12] * [1.0, flip]
    force = g[:, 8:9] * n + g[:, 9:10] * g[:, 13:15] * [1.0, flip]  # fn n + ft t: the force on i by j
    i_ids, j_ids = g[:, 1].astype(np.int64), g[:, 2].astype(np.int64)
    for ids in (i_ids, j_ids):  # named here, by line, before the geometry needs the rows
        check_listed(grains, ids, num, label, "particle")
    ri, rj = grains.rows_of(i_ids), grains.rows_of(j_ids)
    reach = grains.radius[ri] + grains.radius[rj]
    centres = np.stack([grains.x[rj] - grains.x[ri], grains.y[rj] - grains.y[ri]], 1)
    own = -(reach - g[:, 6])[:, None] * n  # the contact's own geometry: from i to j, against n
    far = np.hypot(*centres.T) > LONG_BRANCH * reach
    gap = np.hypot(*(centres - own).T) / reach
    bad = np.flatnonzero(~far & (gap > GEOMETRY))
    if bad.size:
        c = bad[0]
        raise ValueError(f"{label}:{num[c]}: contact ({i_ids[c]}, {j_ids[c]}): the centres in {grains.source} are "
                         f"{np.hypot(*centres[c]):.6g} apart, the overlap and normal put them "
                         f"{np.hypot(*own[c]):.6g} apart, off by {gap[c]:.2g} of the radii's sum: not the same "
                         f"snapshot (time {t:g} here) or not the same y_up as the grains'")  # fmt: skip
    branch = np.where(far[:, None], own, centres)
    return merge_sides(grains, i_ids, j_ids, force, num, label=label, source=f"{label}@t={t:g}", branch=branch,
                       tolerance=tolerance, far=FAR, walls=int(wall.sum()), snapshot=t)  # fmt: skip
