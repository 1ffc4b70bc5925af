"""The dataset file format: long-format CSV plus a JSON sidecar; parsing and writing.

A dataset (:class:`fabricfit.io.Profiles`) is a CSV file in long format (one measured point per
line) plus a JSON sidecar of
the same name with the extension ``.json`` that holds the scene and the metadata::

    # lines starting with '#' are comments; blank lines are ignored
    depth,x,sigma_yy,sigma_err
    5.0,-1.0,0.0912,0.003
    5.0,0.0,0.1270,0.004
    5.0,1.0,0.0912,0.003
    10.0,-2.0,0.0401,0.002
    10.0,0.0,0.0636,0.002
    10.0,2.0,0.0401,0.002

CSV rules: UTF-8; the first line that is neither a comment nor blank is the header, exactly
``depth,x,sigma_yy`` or ``depth,x,sigma_yy,sigma_err`` (the uncertainty column is optional,
but when present every line needs it); then one point per line, every field a finite
number (e.g. ``5``, ``-1.5``, ``2.5e-3``). ``depth`` is y, measured down from the loaded free
surface (y = 0), with 0 <= depth (<= thickness in a layer or a box); ``x`` is the horizontal position,
the force acting at x = 0 (in a box x = 0 is its centre and the force acts at its ``load_x``); ``sigma_yy``
is compression-positive; ``sigma_err`` is one standard deviation, > 0. Points may come in any order; each
depth needs at least 3 points, and a (depth, x) pair may occur only once. Depths are grouped by exact
equality of their values.

Sidecar (``data.json`` next to ``data.csv``)::

    {
      "name": "my-experiment",
      "units": {"length": "mm", "force": "N per mm"},
      "scene": {"type": "layer", "thickness": 40.0, "base": "no-slip",
                "force": 1.0, "angle": 0.0, "load_width": null, "sensor_width": 1.0},
      "grain_diameter": 1.0,
      "fabric": {"k0": 0.1, "k1": 0.0, "k2": 0.0,
                 "kb0": 0.9, "kb1": 0.0, "kb2": 0.0, "kb3": -0.225, "kb4": 0.0},
      "description": "any further keys are kept, unchanged, in Profiles.meta"
    }

``scene.type`` is ``"layer"`` (needs ``thickness`` > 0 and ``base``, ``"no-slip"`` or
``"frictionless"``) or ``"halfplane"`` (no thickness, no base). ``force`` (default 1.0) is
the nominal force P, ``angle`` (default 0.0) its angle in radians from the downward vertical
(|angle| < pi/2, positive towards +x); ``load_width`` a and ``sensor_width`` w are null (a
point) or a width > 0 in the length unit: the force is spread uniformly over |x| <= a/2, and
each sigma_yy value is the field averaged over [x - w/2, x + w/2]. The scene keys are checked
strictly (a misspelled key is an error). Every other top-level key is optional: ``name``
(default: the CSV file's stem), ``units`` (an object, default {}), ``grain_diameter``
(a number > 0 or null), ``fabric`` (the true or measured moments, all eight keys
k0 k1 k2 kb0 kb1 kb2 kb3 kb4, or null). A ``scene=`` argument to :meth:`Profiles.from_csv`
replaces the sidecar's scene (and then no sidecar is needed).

Every problem raises a one-line ``ValueError`` that names the file and, in the CSV, the line
and column (e.g. ``data.csv:17: column sigma_yy: NaN``); sidecar errors name the key
(``data.json: scene: thickness must be > 0, got -1.0``; invalid JSON gives its line).
:meth:`Profiles.to_csv` writes both files with shortest round-trip float repr, atomically:
both files or neither.
"""

from __future__ import annotations

import csv
import json
import math
import pathlib
import re

import numpy as np

from ..response import COMPONENTS
from .files import atomic_paths

COLUMNS = ("depth", "x", "sigma_yy", "sigma_err")  # the third column names the component (response.COMPONENTS)
NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")


def read_text(path, label) -> str:
    label = label or str(path)
    try:
        data = pathlib.Path(path).read_bytes()
    except IsADirectoryError:
        raise ValueError(f"{label}: is a folder, not a file") from None
    except FileNotFoundError:
        raise ValueError(f"{label}: no such file") from None
    return decode(data, label)


def decode(data: bytes, label) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValueError(f"{label}:{line}: not UTF-8 text ({exc.reason})") from None


def parse_json(text: str, label: str) -> dict:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{label}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    except RecursionError:
        raise ValueError(f"{label}: JSON nested too deeply (a sidecar is a flat object of a few levels)") from None
    except ValueError as exc:  # e.g. an integer of more digits than Python converts (4300)
        raise ValueError(f"{label}: invalid JSON: {' '.join(str(exc).split())}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{label}: must hold a JSON object, got {type(d).__name__}")
    return d


def parse_csv(text: str, label: str):
    """-> (depth, x, values, sigma_err or None, line numbers, component) of a long-format CSV text."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    header, ncol, rows, lnos = None, 0, [], []
    for lno, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([raw]))]
        if header is None:
            ok = len(fields) in (3, 4) and fields[:2] == ["depth", "x"] and fields[2] in COMPONENTS
            if not ok or (len(fields) == 4 and fields[3] != "sigma_err"):
                raise ValueError(f"{label}:{lno}: expected header depth,x,{'|'.join(COMPONENTS)}[,sigma_err], got "
                                 f"{raw.strip()!r}")  # fmt: skip
            header, ncol = tuple(fields), len(fields)
            continue
        if len(fields) != ncol:
            raise ValueError(f"{label}:{lno}: expected {ncol} fields ({','.join(header)}), got {len(fields)}")
        vals = []
        for name, f in zip(header, fields):
            if NUMBER.match(f):
                vals.append(float(f))
                continue
            try:
                v = float(f)
            except ValueError:
                v = None
            if v is not None and math.isnan(v):
                raise ValueError(f"{label}:{lno}: column {name}: NaN")
            if v is not None and math.isinf(v):
                raise ValueError(f"{label}:{lno}: column {name}: inf")
            raise ValueError(f"{label}:{lno}: column {name}: not a number: {f!r}")
        rows.append(vals)
        lnos.append(lno)
    if header is None:
        raise ValueError(f"{label}: empty file: no header line depth,x,sigma_yy[,sigma_err] (or another component)")
    if not rows:
        raise ValueError(f"{label}: no data rows after the header")
    a = np.array(rows, dtype=np.float64)
    e = a[:, 3].copy() if ncol == 4 else None
    return a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy(), e, np.array(lnos), header[2]


def csv_lines(header: str, columns, arrays) -> list[str]:
    """The lines of a dataset CSV: one comment line, the header, one point per line (shortest
    round-trip float repr, so a file read back gives the same numbers)."""
    lines = [header, ",".join(columns)]
    return lines + [",".join(repr(v) for v in row) for row in zip(*(a.tolist() for a in arrays))]


def write_pair(path, lines, sidecar: dict):
    """Write ``path`` (CSV ``lines``) and its sidecar (``path`` with ``.json``) atomically: both or neither."""
    path = pathlib.Path(path)
    jpath = path.with_suffix(".json")
    with atomic_paths(path, jpath) as tmps:
        with open(tmps[str(path)], "w", encoding="utf-8", newline="\n") as f:
            f.write("\n".join(lines) + "\n")
        with open(tmps[str(jpath)], "w", encoding="utf-8", newline="\n") as f:
            json.dump(sidecar, f, indent=2, allow_nan=False)
            f.write("\n")
    return path, jpath
