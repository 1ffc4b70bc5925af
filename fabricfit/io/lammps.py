"""LAMMPS text dumps to grains and contacts: a ``dump custom`` of the atoms and a ``dump local`` of the pairs.

The format, confirmed against LAMMPS 22Jul2025's documentation and source and a run of its PyPI wheel: each
snapshot is ``ITEM: TIMESTEP`` / the step, ``ITEM: NUMBER OF ATOMS`` (``ENTRIES`` in a local dump) / the count,
``ITEM: BOX BOUNDS <flags>`` / three lines, ``ITEM: ATOMS <labels>`` (``ENTRIES`` in a local dump) / one row per
atom or pair, rows in no particular order (optional ``ITEM: UNITS`` and ``ITEM: TIME`` blocks are skipped).
Column labels are the dump's arguments as written (``c_pl[1]``, or ``c_pl`` for a one-column compute).
``compute pair/local``: ``dx dy dz`` = x_i - x_j, ``fx fy fz`` the force on atom i by atom j, for the granular
pair styles (``gran/hooke``, ``gran/hooke/history``, ``gran/hertz/history``, ``granular``) its normal part only,
``p1 p2 p3`` the tangential force on i; each pair once (newton on or off). ``compute property/local patom1
patom2``: the pair's atom ids, row by row with pair/local when both use the same ``cutoff``.

The recipe this reader expects by default (:data:`DEFAULT_COLUMNS`)::

    compute pl all pair/local fx fy p1 p2 dx dy cutoff radius
    compute pp all property/local patom1 patom2 cutoff radius
    dump atoms all custom N atoms.dump id x y radius
    dump pairs all local N pairs.dump c_pp[1] c_pp[2] c_pl[1] c_pl[2] c_pl[3] c_pl[4] c_pl[5] c_pl[6]

Any other dump is read through a column map: each contact field (``i j fx fy bx by kn kt``) as a sum of labels,
e.g. ``fx=c_pl[1]+c_pl[3]``, ``bx=-c_pl[5]``. LAMMPS's y usually points up (gravity along -y): read with
``y_up=True`` so that y is depth.
"""

from __future__ import annotations

import pathlib
import re

import numpy as np

from .csv import read_lines
from .grains import Contacts, Grains
from .snapshots import missing_snapshot, real_argument

DEFAULT_COLUMNS = {
    "i": "c_pp[1]",
    "j": "c_pp[2]",
    "fx": "c_pl[1]+c_pl[3]",
    "fy": "c_pl[2]+c_pl[4]",
    "bx": "-c_pl[5]",
    "by": "-c_pl[6]",
}
_TERM = re.compile(r"\s*([+-]?)\s*([^+\-\s]+)")


def snapshots(path, kind: str) -> list[tuple[int, list[str], np.ndarray]]:
    """Every snapshot of a LAMMPS text dump: (timestep, column labels, rows (n, labels)); ``kind`` is "ATOMS"
    (dump custom) or "ENTRIES" (dump local)."""
    path = pathlib.Path(path)
    label = path.name
    lines = read_lines(path, label)
    out, k = [], 0
    count_item = "NUMBER OF ATOMS" if kind == "ATOMS" else "NUMBER OF ENTRIES"
    step = n = None
    while k < len(lines):
        s = lines[k].strip()
        if not s:
            k += 1
            continue
        if not s.startswith("ITEM:"):
            raise ValueError(f"{label}:{k + 1}: expected an 'ITEM:' line of a LAMMPS dump, got {s[:60]!r}")
        item = s[5:].strip()
        if item == "TIMESTEP":
            step, k = _integer(lines, k + 1, label), k + 2
        elif item == count_item:
            n, k = _integer(lines, k + 1, label), k + 2
        elif item.startswith("BOX BOUNDS"):
            k += 4
        elif item in ("UNITS", "TIME"):
            k += 2
        elif item.startswith("NUMBER OF"):
            what = "dump custom of atoms" if kind == "ATOMS" else "dump local of pairs"
            raise ValueError(f"{label}:{k + 1}: 'ITEM: {item}': this is not a {what}")
        elif step is not None and n is not None:  # the rows' block (a local dump's label may be renamed)
            labels = item.split()[1:]
            body = lines[k + 1 : k + 1 + n]
            if len(body) < n:
                raise ValueError(f"{label}: timestep {step}: {n} rows announced, {len(body)} in the file")
            try:
                rows = np.array([r.split() for r in body], dtype=float) if n else np.zeros((0, len(labels)))
            except ValueError:
                raise ValueError(f"{label}: timestep {step}: a row is not {len(labels)} numbers") from None
            if rows.ndim != 2 or rows.shape[1] != len(labels):
                raise ValueError(f"{label}: timestep {step}: rows do not have the {len(labels)} labelled columns")
            out.append((step, labels, rows))
            k, step, n = k + 1 + n, None, None
        else:
            raise ValueError(f"{label}:{k + 1}: 'ITEM: {item}' before its TIMESTEP and count")
    if not out:
        raise ValueError(f"{label}: no snapshot (ITEM: TIMESTEP ... ITEM: {kind}) in the file")
    return out


def _integer(lines, k, label):
    try:
        return int(lines[k].split()[0])
    except (IndexError, ValueError):
        raise ValueError(f"{label}:{k + 1}: expected an integer") from None


def _pick(snaps, timestep, label):
    timestep = real_argument(timestep, "timestep", integer=True)
    if timestep is None:
        return snaps[-1]
    for s in snaps:
        if s[0] == timestep:
            return s
    raise missing_snapshot(label, f"timestep {timestep}", [s[0] for s in snaps])


def _column(rows, labels, expr, name, label):
    total = None
    pos = 0
    for m in _TERM.finditer(expr):
        if m.start() != pos:
            break
        pos = m.end()
        sign, lab = (-1.0 if m.group(1) == "-" else 1.0), m.group(2)
        if lab not in labels:
            raise ValueError(f"{label}: column {lab!r} (for {name}) is not in the dump (labels: {' '.join(labels)})")
        v = sign * rows[:, labels.index(lab)]
        total = v if total is None else total + v
    if total is None or pos != len(expr.rstrip()):
        raise ValueError(f"{label}: cannot read the column map {name}={expr!r} (labels joined by + or -)")
    return total


def read_atoms(path, *, timestep=None, y_up: bool = False) -> Grains:
    """The grains of a ``dump custom`` with columns id, x, y, radius (the last snapshot, or ``timestep``)."""
    label = pathlib.Path(path).name
    step, labels, rows = _pick(snapshots(path, "ATOMS"), timestep, label)
    missing = [c for c in ("id", "x", "y", "radius") if c not in labels]
    if missing:
        raise ValueError(f"{label}: the atoms dump lacks {', '.join(missing)} (dump custom ... id x y radius)")
    col = {c: rows[:, labels.index(c)] for c in ("id", "x", "y", "radius")}
    return Grains.from_columns(col["id"], col["x"], col["y"], col["radius"], y_up=y_up, source=f"{label}@{step}")


def read_pairs(path, grains: Grains, *, columns=None, timestep=None, y_up: bool = False) -> Contacts:
    """The contacts of a ``dump local`` (the last snapshot, or ``timestep``) through the column map ``columns``
    (default :data:`DEFAULT_COLUMNS`; i, j, fx, fy needed, bx+by and kn+kt optional)."""
    label = pathlib.Path(path).name
    columns = dict(DEFAULT_COLUMNS if columns is None else columns)
    unknown = set(columns) - {"i", "j", "fx", "fy", "bx", "by", "kn", "kt"}
    if unknown or not {"i", "j", "fx", "fy"} <= set(columns):
        raise ValueError(f"column map needs i, j, fx, fy (and may give bx, by, kn, kt), got {', '.join(columns)}")
    step, labels, rows = _pick(snapshots(path, "ENTRIES"), timestep, label)
    v = {k: _column(rows, labels, e, k, label) for k, e in columns.items()}
    return Contacts.from_ids(grains, v["i"], v["j"], v["fx"], v["fy"], v.get("bx"), v.get("by"), v.get("kn"),
                             v.get("kt"), y_up=y_up, source=f"{label}@{step}")  # fmt: skip


def parse_columns(text: str) -> dict:
    """``"i=c_pp[1],fx=c_pl[1]+c_pl[3],..."`` -> the column map (defaults kept for names not given)."""
    out = dict(DEFAULT_COLUMNS)
    for item in text.split(","):
        name, sep, expr = item.partition("=")
        if not sep or not expr.strip():
            raise ValueError(f"--lammps-columns: expected NAME=LABEL[+LABEL...], got {item!r}")
        out[name.strip()] = expr.strip()
    return out
