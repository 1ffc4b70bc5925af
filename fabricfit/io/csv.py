"""The dataset file format: long-format CSV plus a JSON sidecar; parsing and writing.

A dataset (:class:`fabricfit.io.Profiles`) is a CSV file in long format (one measured point per
line) plus a JSON sidecar of
the same name with the extension ``.json`` that holds the scene and the metadata::

    # '#' starts a comment (to the end of the line); blank lines are ignored
    depth,x,sigma_yy,sigma_err
    5.0,-1.0,0.0912,0.003
    5.0,0.0,0.1270,0.004
    5.0,1.0,0.0912,0.003
    10.0,-2.0,0.0401,0.002
    10.0,0.0,0.0636,0.002
    10.0,2.0,0.0401,0.002

CSV rules (:func:`parse_table`'s, as for every fabricfit table): UTF-8; ``#`` starts a comment to the end of the
line; the first line that is neither a comment nor blank is the header, exactly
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
and column (e.g. ``data.csv:17: column sigma_yy: NaN (not finite)``); sidecar errors name the key
(``data.json: scene: thickness must be > 0, got -1.0``; invalid JSON gives its line).
:meth:`Profiles.to_csv` writes both files with shortest round-trip float repr, atomically:
both files or neither.
"""

from __future__ import annotations

import contextlib
import csv
import json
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


def file_key(path):
    """A file's identity and version, (resolved path, inode, size, mtime and ctime in ns), or None when it cannot
    be stat'ed (the read then raises its own one-line error)."""
    try:
        p = pathlib.Path(path).resolve()
        st = p.stat()
    except (OSError, RuntimeError):
        return None
    return (str(p), st.st_ino, st.st_size, st.st_mtime_ns, st.st_ctime_ns)


_MEMO: dict | None = None  # inside read_once(): file key -> what was read or parsed of it


@contextlib.contextmanager
def read_once():
    """Within this block (one command: the snapshot readers scan a file for its snapshots, then read one, for
    several contact files) each file is read, split and parsed once; outside it nothing is kept (a notebook that
    rewrites a file reads the new one, and no large file stays in memory)."""
    global _MEMO
    outer, _MEMO = _MEMO, ({} if _MEMO is None else _MEMO)
    try:
        yield
    finally:
        _MEMO = outer


def remembered(what, path, make):
    """``make()``, or within :func:`read_once` its value for this version of the file at ``path`` (``what`` names
    the reading: the same file may be read as lines and parsed as a table)."""
    key = file_key(path) if _MEMO is not None else None
    if key is None:
        return make()
    if (what, key) not in _MEMO:
        _MEMO[(what, key)] = make()
    return _MEMO[(what, key)]


def read_lines(path, label) -> tuple[str, ...]:
    """The lines of :func:`read_text` (once per file within :func:`read_once`)."""
    return remembered("lines", path, lambda: tuple(read_text(path, label).splitlines()))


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


def numeric_rows(texts, lnos, names, label, *, delimiter=","):
    """The numbers of the data lines ``texts`` (their 1-based numbers ``lnos`` in ``label``), ``len(names)``
    fields each: a (len(texts), len(names)) float64 array. One-line ValueError naming the first bad line: another
    field count, a field not a number, a value not finite (``data.csv:17: column sigma_yy: NaN (not finite)``).
    ``delimiter``: ``","`` (a field may be double-quoted, as spreadsheets write them) or None (whitespace)."""
    n = len(names)
    if not texts:
        return np.zeros((0, n))
    try:
        with np.errstate(all="ignore"):
            a = np.loadtxt(texts, delimiter=delimiter, comments=None, quotechar='"' if delimiter else None, ndmin=2,
                           dtype=float)  # fmt: skip
    except ValueError:
        a = None
    if a is None or a.shape != (len(texts), n):
        word, sep = ("fields", delimiter) if delimiter else ("columns", " ")
        for text, lno in zip(texts, lnos):
            fields = _fields(text, delimiter)
            if len(fields) != n:
                raise ValueError(f"{label}:{lno}: expected {n} {word} ({sep.join(names)}), got {len(fields)}")
            for name, f in zip(names, fields):
                if not (NUMBER.match(f) or f.lower().lstrip("+-") in ("nan", "inf", "infinity")):
                    raise ValueError(f"{label}:{lno}: column {name}: not a number: {f!r}")
        raise ValueError(f"{label}: could not be read as a numeric table")
    bad = np.argwhere(~np.isfinite(a))
    if bad.size:
        r, c = bad[0]
        raise ValueError(f"{label}:{lnos[r]}: column {names[c]}: {_fields(texts[r], delimiter)[c]} (not finite)")
    return a


def _fields(text, delimiter):
    if delimiter is None:
        return text.split()
    return [f.strip() for f in next(csv.reader([text], delimiter=delimiter), [])]


def parse_table(text: str, label: str, header, expected: str):
    """A numeric CSV table with a header line -> ({column name: (rows,) float64}, in the header's order; the rows'
    1-based line numbers).

    The rules of every fabricfit CSV table: UTF-8 (``text`` as :func:`read_text` decodes it, a BOM dropped), LF,
    CRLF or CR line ends; ``#`` starts a comment to the end of the line, and lines blank but for a comment are
    skipped; the first other line is the header, checked by ``header(names, line)`` (None, or what is wrong with
    it in words); then one row per line, every field a finite number (:func:`numeric_rows`); at least one row.
    Every problem is a one-line ValueError naming ``label``, the line and the column; ``expected`` is the header
    the empty file's message asks for."""
    names, texts, lnos = None, [], []
    for lno, raw in enumerate(text.replace("\r\n", "\n").replace("\r", "\n").split("\n"), start=1):
        s = raw.split("#", 1)[0]
        if not s.strip():
            continue
        if names is None:
            names = tuple(_fields(s, ","))
            problem = header(names, raw.strip())
            if problem:
                raise ValueError(f"{label}:{lno}: {problem}")
            continue
        texts.append(s)
        lnos.append(lno)
    if names is None:
        raise ValueError(f"{label}: empty file: no header line {expected}")
    if not texts:
        raise ValueError(f"{label}: no data rows after the header")
    a = numeric_rows(texts, lnos, names, label)
    return {name: np.ascontiguousarray(a[:, k]) for k, name in enumerate(names)}, np.array(lnos)


def named_columns(required, optional_pairs=()):
    """A :func:`parse_table` header check: columns in any order, each of ``required``, each pair of
    ``optional_pairs`` both or neither, no other and none twice."""
    known = set(required) | {c for pair in optional_pairs for c in pair}

    def check(names, line):
        missing = [c for c in required if c not in names]
        if missing:
            return (f"header lacks column{'s' * (len(missing) > 1)} {', '.join(missing)} (expected "
                    f"{','.join(required)}, got {line!r})")  # fmt: skip
        unknown = [c for c in names if c not in known]
        if unknown or len(set(names)) != len(names):
            what = f"unknown column {unknown[0]!r}" if unknown else "a repeated column"
            return f"{what} (columns: {', '.join(sorted(known))})"
        for pair in optional_pairs:
            if sum(c in names for c in pair) == 1:
                return f"give both columns {' and '.join(pair)}, or neither"
        return None

    return check


def read_table(path, required, optional_pairs=(), label=None) -> dict:
    """The named numeric columns of the CSV table ``path`` (:func:`parse_table`'s rules; the header's columns as
    :func:`named_columns` checks them)."""
    label = label or pathlib.Path(path).name
    header = named_columns(required, optional_pairs)
    return parse_table(read_text(path, label), label, header, f"({','.join(required)},...)")[0]


def _dataset_header(names, line):
    ok = len(names) in (3, 4) and names[:2] == ("depth", "x") and names[2] in COMPONENTS
    if ok and names[3:] in ((), ("sigma_err",)):
        return None
    hint = ""
    if ";" in line or "\t" in line:
        hint = " (separate the values with commas, and write decimals with a point)"
    elif any(n.lower() != n or n.strip() != n for n in names) or any(n.lower() in ("depth", "x") for n in names):
        hint = " (the names are exact, lower case, without units)"
    return f"expected header depth,x,{'|'.join(COMPONENTS)}[,sigma_err], got {line!r}{hint}"


def parse_csv(text: str, label: str):
    """-> (depth, x, values, sigma_err or None, line numbers, component) of a long-format CSV text."""
    c, lnos = parse_table(text, label, _dataset_header, "depth,x,sigma_yy[,sigma_err] (or another component)")
    component = list(c)[2]
    return c["depth"], c["x"], c[component], c.get("sigma_err"), lnos, component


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
