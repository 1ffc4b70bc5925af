"""Grain-level data: grains and contact forces, the generic file format and its readers.

Two CSV tables (the rules of every fabricfit table, :func:`fabricfit.io.csv.parse_table`: UTF-8; ``#`` starts a
comment, blank lines are ignored; the first other line is the header, columns in any order, named)::

    # grains.csv: one grain per line
    id,x,y,radius
    1,0.0,0.0,0.5
    2,1.0,0.0,0.5

    # contacts.csv: one contact per line, each contact once
    i,j,fx,fy[,bx,by][,kn,kt]
    1,2,-0.013,0.002

``y`` is depth, pointing down (the project's convention; :func:`read_grains` and :func:`read_contacts` take
``y_up=True`` for image or lab coordinates: y, fy and by change sign). ``(fx, fy)`` is the force **on grain
i by grain j**; ``(bx, by)`` the branch vector from i's centre to j's (needed where a contact crosses a periodic
side; default: the centres' difference); ``kn``, ``kt`` the contact's normal and tangential stiffnesses
(k_par and k_perp of the theory: optional, both or neither). Ids are integers; every contact's ``i`` and ``j``
must name grains of the table, i != j. Several contact files of the same grains (snapshots, realisations) are
averaged by the coarse-graining (:mod:`fabricfit.io.coarse`) and give its uncertainties.
"""

from __future__ import annotations

import dataclasses
import math
import pathlib

import numpy as np

from .csv import read_table

GRAIN_COLUMNS = ("id", "x", "y", "radius")
CONTACT_COLUMNS = ("i", "j", "fx", "fy")
CONTACT_OPTIONAL = (("bx", "by"), ("kn", "kt"))
#: a branch longer than this many times the two radii's sum is refused (not a contact, or a periodic wrap)
LONG_BRANCH = 1.5


@dataclasses.dataclass(frozen=True, eq=False)
class Grains:
    """Grains: integer ``id``, centre (``x``, ``y``; y = depth, down) and ``radius`` (> 0), host arrays (N,).

    The constructor validates them (one-line ValueError naming ``source``): finite, radii > 0, distinct ids.

    Attributes
    ----------
    id : numpy.ndarray
        Integer grain ids (N,), distinct.
    x, y : numpy.ndarray
        The centres (N,), y the depth (pointing down).
    radius : numpy.ndarray
        The radii (N,), > 0.
    source : str
        Where they came from (a file name), for the messages.
    """

    id: np.ndarray
    x: np.ndarray
    y: np.ndarray
    radius: np.ndarray
    source: str = "<arrays>"

    def __post_init__(self):
        ids = np.asarray(self.id)
        if ids.ndim != 1 or ids.size == 0:
            raise ValueError(f"{self.source}: grains need a non-empty 1-D id column")
        if not np.issubdtype(ids.dtype, np.integer):
            if not np.all(np.isfinite(ids)) or np.any(ids != np.rint(ids)):
                raise ValueError(f"{self.source}: grain ids must be integers")
            ids = ids.astype(np.int64)
        fields = {"x": self.x, "y": self.y, "radius": self.radius}
        for name, v in fields.items():
            a = np.asarray(v, dtype=float)
            if a.shape != ids.shape:
                raise ValueError(f"{self.source}: grains column {name} has {a.size} values, id has {ids.size}")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise ValueError(f"{self.source}: grain {ids[bad[0]]}: {name} is not finite")
            object.__setattr__(self, name, a)
        small = np.flatnonzero(self.radius <= 0)
        if small.size:
            raise ValueError(f"{self.source}: grain {ids[small[0]]}: radius must be > 0, got {self.radius[small[0]]}")
        u, counts = np.unique(ids, return_counts=True)
        if np.any(counts > 1):
            raise ValueError(f"{self.source}: grain id {u[counts > 1][0]} occurs {counts[counts > 1][0]} times")
        object.__setattr__(self, "id", ids)

    @classmethod
    def from_columns(cls, id, x, y, radius, *, y_up: bool = False, source: str = "<arrays>") -> "Grains":
        """Grains from a reader's columns; ``y_up``: y points up in the source (negated here: y is depth)."""
        return cls(id, x, -np.asarray(y, dtype=float) if y_up else y, radius, source=source)

    @property
    def n(self) -> int:
        return int(self.id.size)

    @property
    def diameter(self) -> float:
        """The mean grain diameter."""
        return float(2.0 * np.mean(self.radius))

    def rows_of(self, ids, what: str = "contact") -> np.ndarray:
        """The table rows of grain ``ids`` (one-line ValueError naming the first id not in the table)."""
        ids = np.asarray(ids)
        order = np.argsort(self.id, kind="stable")
        pos = np.clip(np.searchsorted(self.id, ids, sorter=order), 0, self.n - 1)
        rows = order[pos]
        missing = np.flatnonzero(self.id[rows] != ids)
        if missing.size:
            raise ValueError(f"{what} names grain {ids.ravel()[missing[0]]}, which is not in the grains table")
        return rows


@dataclasses.dataclass(frozen=True, eq=False)
class Contacts:
    """The contacts of one snapshot: the grains they join, the force on i by j, branch vectors and stiffnesses.

    Each contact once (as (i, j) or (j, i)); the constructor refuses a grain joined to itself, a contact listed
    twice, and a branch longer than ``LONG_BRANCH`` times the two radii's sum or of zero length.
    :meth:`from_ids` builds them from grain ids.

    Attributes
    ----------
    grains : Grains
        The grains of the snapshot.
    i, j : numpy.ndarray
        Integer rows (C,) of the two grains of each contact (indices into ``grains``, not ids).
    force : numpy.ndarray
        (C, 2): the force on grain i by grain j.
    branch : numpy.ndarray
        (C, 2): the branch vector from i's centre to j's (across a periodic side where the contact crosses one).
    kn, kt : numpy.ndarray or None
        (C,): the contacts' normal and tangential stiffnesses (k_par, k_perp), or None (both or neither).
    source : str
        Where they came from (a file name), for the messages.
    """

    grains: Grains
    i: np.ndarray
    j: np.ndarray
    force: np.ndarray
    branch: np.ndarray
    kn: np.ndarray | None = None
    kt: np.ndarray | None = None
    source: str = "<arrays>"

    @classmethod
    def from_ids(cls, grains: Grains, i, j, fx, fy, bx=None, by=None, kn=None, kt=None, *, y_up: bool = False,
                 source="<arrays>"):  # fmt: skip
        """Contacts named by grain ids; the branch vectors default to the centres' differences. ``y_up``: y points
        up in the source (fy and by negated here, as :meth:`Grains.from_columns` negates y)."""
        i_ids, j_ids = np.asarray(i).reshape(-1), np.asarray(j).reshape(-1)
        for name, ids in (("i", i_ids), ("j", j_ids)):
            if not np.issubdtype(ids.dtype, np.integer) and (
                not np.all(np.isfinite(ids)) or np.any(ids != np.rint(ids))
            ):
                raise ValueError(f"{source}: contact column {name} must hold integer grain ids")
        ri = grains.rows_of(i_ids.astype(np.int64), f"{source}: a contact")
        rj = grains.rows_of(j_ids.astype(np.int64), f"{source}: a contact")
        n = ri.size
        if n == 0:
            raise ValueError(f"{source}: no contacts")

        def col(name, v):
            a = np.asarray(v, dtype=float).reshape(-1)
            if a.size != n:
                raise ValueError(f"{source}: contacts column {name} has {a.size} values, i has {n}")
            bad = np.flatnonzero(~np.isfinite(a))
            if bad.size:
                raise ValueError(
                    f"{source}: contact {bad[0] + 1} ({i_ids[bad[0]]}, {j_ids[bad[0]]}): {name} is NaN or inf"
                )
            return a

        flip = -1.0 if y_up else 1.0
        force = np.stack([col("fx", fx), flip * col("fy", fy)], 1)
        if (bx is None) != (by is None):
            raise ValueError(f"{source}: give both branch columns bx and by, or neither")
        if bx is None:
            branch = np.stack([grains.x[rj] - grains.x[ri], grains.y[rj] - grains.y[ri]], 1)
        else:
            branch = np.stack([col("bx", bx), flip * col("by", by)], 1)
        if (kn is None) != (kt is None):
            raise ValueError(f"{source}: give both stiffness columns kn and kt, or neither")
        if kn is not None:
            kn, kt = col("kn", kn), col("kt", kt)
            bad = np.flatnonzero((kn <= 0) | (kt < 0) | (kt >= kn))
            if bad.size:
                raise ValueError(f"{source}: contact {bad[0] + 1}: stiffnesses need kn > 0 and 0 <= kt < kn, "
                                 f"got kn={kn[bad[0]]}, kt={kt[bad[0]]}")  # fmt: skip
        return cls(grains, ri, rj, force, branch, kn, kt, source)

    def __post_init__(self):
        same = np.flatnonzero(self.i == self.j)
        if same.size:
            raise ValueError(
                f"{self.source}: contact {same[0] + 1} joins grain {self.grains.id[self.i[same[0]]]} to itself"
            )
        g = self.grains
        lo, hi = np.minimum(self.i, self.j), np.maximum(self.i, self.j)
        key = lo.astype(np.int64) * np.int64(g.n) + hi
        u, first, counts = np.unique(key, return_index=True, return_counts=True)
        if np.any(counts > 1):
            c = first[np.flatnonzero(counts > 1)[0]]
            raise ValueError(f"{self.source}: the contact of grains {g.id[self.i[c]]} and {g.id[self.j[c]]} is listed "
                             "more than once (each contact once, as (i, j) or (j, i))")  # fmt: skip
        length = np.hypot(self.branch[:, 0], self.branch[:, 1])
        reach = LONG_BRANCH * (g.radius[self.i] + g.radius[self.j])
        far = np.flatnonzero(length > reach)
        if far.size:
            c = far[0]
            centres = (g.x[self.j[c]] - g.x[self.i[c]], g.y[self.j[c]] - g.y[self.i[c]])
            given = "its branch vector is the one given with it: not a contact, or bx,by are not the branch"
            why = ("its branch is the centres' difference: a contact across a periodic side needs the branch vector "
                   "across that side from the contacts' file, as a table's or a LAMMPS column map's bx,by"
                   if np.allclose(self.branch[c], centres, rtol=1e-12, atol=0.0) else given)  # fmt: skip
            raise ValueError(f"{self.source}: contact {c + 1} ({g.id[self.i[c]]}, {g.id[self.j[c]]}): branch length "
                             f"{length[c]:.4g} is more than {LONG_BRANCH} x the radii's sum, too long for grains in "
                             f"contact ({why})")  # fmt: skip
        zero = np.flatnonzero(length <= 1e-12 * self.grains.diameter)
        if zero.size:
            c = zero[0]
            gi, gj = self.grains.id[self.i[c]], self.grains.id[self.j[c]]
            raise ValueError(f"{self.source}: contact {c + 1} ({gi}, {gj}) has a zero branch vector (centres coincide)")

    @property
    def n(self) -> int:
        return int(self.i.size)

    @property
    def has_stiffness(self) -> bool:
        return self.kn is not None

    def contact_point(self):
        """Each branch vector's start, the centre of grain i, (C, 2)."""
        g = self.grains
        return np.stack([g.x[self.i], g.y[self.i]], 1)


def incremental(loaded: Contacts, unloaded: Contacts) -> Contacts:
    """The incremental response: loaded minus unloaded contact forces, pair by pair.

    A contact is the unordered pair of its grains ((i, j) with force f is (j, i) with -f): gravity's and the
    preparation's stresses drop out. A contact present in one state only enters with the other's force zero
    (contacts that open, close or were made by the load are counted); branch vectors and stiffnesses are the loaded
    state's where it has the contact.

    Parameters
    ----------
    loaded, unloaded : Contacts
        The two states, on the same grains (ids); both with stiffnesses or neither.

    Returns
    -------
    Contacts
        The force differences on the loaded state's grains, each contact with i < j (rows).
    """
    g = loaded.grains
    if not np.array_equal(np.sort(g.id), np.sort(unloaded.grains.id)):
        raise ValueError(f"{unloaded.source}: the unloaded state has other grains than {loaded.source}")
    rows = unloaded.grains.rows_of(g.id)  # unloaded row of each loaded row's grain
    back = np.empty(g.n, dtype=np.int64)
    back[rows] = np.arange(g.n)
    ui, uj = back[unloaded.i], back[unloaded.j]  # the unloaded contacts in the loaded grains' rows

    def keyed(i, j):
        lo, hi = np.minimum(i, j), np.maximum(i, j)
        return lo * np.int64(g.n) + hi, np.where(i < j, 1.0, -1.0)

    k1, s1 = keyed(loaded.i, loaded.j)
    k0, s0 = keyed(ui, uj)
    if loaded.has_stiffness != unloaded.has_stiffness:
        raise ValueError(f"{unloaded.source} and {loaded.source}: one has the stiffness columns kn, kt, the other not")
    keys = np.union1d(k1, k0)
    f = np.zeros((keys.size, 2))
    p1, p0 = np.searchsorted(keys, k1), np.searchsorted(keys, k0)
    f[p1] += s1[:, None] * loaded.force  # the force on the lower row by the higher one
    f[p0] -= s0[:, None] * unloaded.force
    lo, hi = keys // g.n, keys % g.n
    branch = np.stack([g.x[hi] - g.x[lo], g.y[hi] - g.y[lo]], 1)
    branch[p0] = s0[:, None] * unloaded.branch
    branch[p1] = s1[:, None] * loaded.branch
    kn = kt = None
    if loaded.has_stiffness:
        kn, kt = np.zeros(keys.size), np.zeros(keys.size)
        kn[p0], kt[p0] = unloaded.kn, unloaded.kt
        kn[p1], kt[p1] = loaded.kn, loaded.kt
    return Contacts(g, lo, hi, f, branch, kn, kt, f"{loaded.source} - {unloaded.source}")


def _exact_ids(t, names, label):
    for n in names:
        if t[n].size and np.max(np.abs(t[n])) >= 2.0**53:
            raise ValueError(f"{label}: column {n}: ids of 2^53 or more are not supported (read as float64)")


def read_grains(path, *, y_up: bool = False) -> Grains:
    """The grains table ``id,x,y,radius`` of ``path`` (the module docstring gives the format).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file.
    y_up : bool
        Whether y points up in the file (image or lab coordinates): negated here, y is depth.

    Returns
    -------
    Grains
        The grains, their ``source`` the file's name.
    """
    t = read_table(path, GRAIN_COLUMNS)
    _exact_ids(t, ("id",), pathlib.Path(path).name)
    return Grains.from_columns(t["id"], t["x"], t["y"], t["radius"], y_up=y_up, source=pathlib.Path(path).name)


def read_contacts(path, grains: Grains, *, y_up: bool = False) -> Contacts:
    """The contacts table ``i,j,fx,fy[,bx,by][,kn,kt]`` of ``path`` on ``grains`` (the module docstring's format).

    Parameters
    ----------
    path : str or os.PathLike
        The CSV file: one contact per line, each contact once, ``(fx, fy)`` the force on grain i by grain j.
    grains : Grains
        The grains its ``i`` and ``j`` name (by id).
    y_up : bool
        Whether y points up in the file: fy and by are negated here (as :func:`read_grains` negates y).

    Returns
    -------
    Contacts
        The contacts; the branch vectors default to the centres' differences.
    """
    t = read_table(path, CONTACT_COLUMNS, CONTACT_OPTIONAL)
    _exact_ids(t, ("i", "j"), pathlib.Path(path).name)
    return Contacts.from_ids(grains, t["i"], t["j"], t["fx"], t["fy"], t.get("bx"), t.get("by"), t.get("kn"),
                             t.get("kt"), y_up=y_up, source=pathlib.Path(path).name)  # fmt: skip


@dataclasses.dataclass(frozen=True)
class Region:
    """A rectangle of the grains' frame, x0 <= x <= x1, y0 <= y <= y1 (y down).

    Attributes
    ----------
    x0, x1 : float
        Its lateral extent, x0 < x1.
    y0, y1 : float
        Its depth extent, y0 < y1.
    """

    x0: float
    x1: float
    y0: float
    y1: float

    def __post_init__(self):
        vals = (self.x0, self.x1, self.y0, self.y1)
        if not all(math.isfinite(float(v)) for v in vals) or self.x1 <= self.x0 or self.y1 <= self.y0:
            raise ValueError(f"region must be finite with x0 < x1 and y0 < y1, got {vals}")

    @property
    def area(self) -> float:
        return (self.x1 - self.x0) * (self.y1 - self.y0)

    def holds(self, x, y):
        return (x >= self.x0) & (x <= self.x1) & (y >= self.y0) & (y <= self.y1)

    @classmethod
    def interior(cls, grains, margin: float = 2.0) -> "Region":
        """The grain centres' bounding box less ``margin`` mean grain diameters on every side."""
        m = margin * grains.diameter
        x0, x1, y0, y1 = grains.x.min() + m, grains.x.max() - m, grains.y.min() + m, grains.y.max() - m
        if x1 <= x0 or y1 <= y0:
            raise ValueError(f"the packing is too small for a {margin}-diameter margin: give a region")
        return cls(x0, x1, y0, y1)
