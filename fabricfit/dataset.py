"""Measured sigma_yy depth profiles: the data a fit works on (:class:`Profiles`).

A dataset is a CSV file in long format (one measured point per line) plus a JSON sidecar of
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
surface (y = 0), with 0 <= depth (<= thickness in a layer); ``x`` is the horizontal position,
the force acting at x = 0; ``sigma_yy`` is compression-positive; ``sigma_err`` is one
standard deviation, > 0. Points may come in any order; each depth needs at least 3 points,
and a (depth, x) pair may occur only once. Depths are grouped by exact equality of their values.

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
point) or a width >= 0 in the length unit: the force is spread uniformly over |x| <= a/2, and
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
import dataclasses
import importlib.resources
import json
import math
import pathlib
import re
from collections.abc import Mapping
from typing import Any

import numpy as np

from ._fabric import FIELDS, Fabric
from ._io import atomic_path
from ._scenes import BASES, HalfPlane, Layer

__all__ = ["Profiles", "example_names", "load_example"]

COLUMNS = ("depth", "x", "sigma_yy", "sigma_err")
MIN_POINTS_PER_DEPTH = 3
SCENE_TYPES = ("layer", "halfplane")
_RESERVED = ("name", "units", "scene", "grain_diameter", "fabric")
_NUMBER = re.compile(r"[+-]?(?:\d+\.?\d*|\.\d+)(?:[eE][+-]?\d+)?\Z")
_SCENE_KEYS = {
    "layer": ("type", "thickness", "base", "force", "angle", "load_width", "sensor_width"),
    "halfplane": ("type", "force", "angle", "load_width", "sensor_width"),
}


# ------------------------------------------------------------------------------ scenes
def _is_number(v) -> bool:
    return isinstance(v, (int, float, np.integer, np.floating)) and not isinstance(v, (bool, np.bool_))


def _scene_number(where, key, v, *, positive=False, nonneg=False, optional=False):
    if v is None and optional:
        return None
    if not _is_number(v):
        raise ValueError(f"{where}: {key} must be a number{' or null' if optional else ''}, got {v!r}")
    v = float(v)
    if not math.isfinite(v):
        raise ValueError(f"{where}: {key} must be finite, got {v!r}")
    if positive and not v > 0:
        raise ValueError(f"{where}: {key} must be > 0, got {v!r}")
    if nonneg and not v >= 0:
        raise ValueError(f"{where}: {key} must be >= 0, got {v!r}")
    return v


def _scene_from_dict(d, where: str):
    """A HalfPlane or Layer from a sidecar's scene object (validated; leaves are Python floats)."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: must be an object, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in SCENE_TYPES:
        raise ValueError(f"{where}: unknown type {kind!r}: choose 'layer' or 'halfplane'")
    allowed = _SCENE_KEYS[kind]
    for k in d:
        if k in allowed:
            continue
        if kind == "halfplane" and k in ("thickness", "base"):
            if d[k] is None:
                continue
            raise ValueError(f"{where}: a halfplane has no {k} (got {d[k]!r}); use type 'layer'")
        raise ValueError(f"{where}: unknown key {k!r} (allowed: {', '.join(allowed)})")
    force = _scene_number(where, "force", d.get("force", 1.0))
    angle = _scene_number(where, "angle", d.get("angle", 0.0))
    if not abs(angle) < math.pi / 2:
        raise ValueError(f"{where}: angle must satisfy |angle| < pi/2 (radians from the downward vertical), got {angle!r}")
    lw = _scene_number(where, "load_width", d.get("load_width"), nonneg=True, optional=True)
    sw = _scene_number(where, "sensor_width", d.get("sensor_width"), nonneg=True, optional=True)
    if kind == "halfplane":
        return HalfPlane(force=force, angle=angle, load_width=lw, sensor_width=sw)
    if "thickness" not in d:
        raise ValueError(f"{where}: a layer needs 'thickness'")
    h = _scene_number(where, "thickness", d["thickness"], positive=True)
    if "base" not in d:
        raise ValueError(f"{where}: a layer needs 'base' ({' or '.join(BASES)})")
    if d["base"] not in BASES:
        raise ValueError(f"{where}: unknown base {d['base']!r}: choose one of {', '.join(BASES)}")
    return Layer(thickness=h, base=d["base"], force=force, angle=angle, load_width=lw, sensor_width=sw)


def _leaf(scene, name):
    v = getattr(scene, name)
    if v is None:
        return None
    a = np.asarray(v)
    if a.shape != ():
        raise ValueError(f"scene: {name} must be a scalar, got shape {a.shape}")
    return a.item()


def _scene_to_dict(scene) -> dict:
    if isinstance(scene, Layer):
        d = {"type": "layer", "thickness": _leaf(scene, "thickness"), "base": scene.base}
    elif isinstance(scene, HalfPlane):
        d = {"type": "halfplane"}
    else:
        raise ValueError(f"scene must be a fabricfit HalfPlane or Layer, got {type(scene).__name__}")
    for k in ("force", "angle", "load_width", "sensor_width"):
        d[k] = _leaf(scene, k)
    return d


def _normalise_scene(scene, where="scene"):
    return _scene_from_dict(_scene_to_dict(scene), where)


# ------------------------------------------------------------------------------ fabric
def _fabric_from_dict(d, where: str) -> Fabric:
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: must be an object with keys {' '.join(FIELDS)}, got {type(d).__name__}")
    missing = [k for k in FIELDS if k not in d]
    if missing:
        raise ValueError(f"{where}: missing {', '.join(missing)} (needs all of {' '.join(FIELDS)})")
    extra = [k for k in d if k not in FIELDS]
    if extra:
        raise ValueError(f"{where}: unknown key {extra[0]!r} (allowed: {' '.join(FIELDS)})")
    vals = {}
    for k in FIELDS:
        v = d[k]
        if not _is_number(v) or not math.isfinite(float(v)):
            raise ValueError(f"{where}: {k} must be a finite number, got {v!r}")
        vals[k] = float(v)
    return Fabric(**vals)


def _fabric_to_dict(f: Fabric) -> dict:
    out = {}
    for k in FIELDS:
        a = np.asarray(getattr(f, k), dtype=float)
        if a.shape != ():
            raise ValueError(f"fabric: {k} must be a scalar (one fabric, not a batch), got shape {a.shape}")
        out[k] = float(a)
    return out


# ------------------------------------------------------------------------------ validation
def _fmt(v) -> str:
    return f"{float(v):.10g}"


def _check_points(depth, x, s, e, scene, loc, *, scene_src=""):
    """Validate flat arrays; ``loc(i)`` names point i ("data.csv:17" or "point 16")."""
    if depth.size == 0:
        raise ValueError(f"{loc(None)}: no data points")
    cols = (("depth", depth), ("x", x), ("sigma_yy", s)) + ((("sigma_err", e),) if e is not None else ())
    for name, a in cols:
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            what = "NaN" if np.isnan(a[i]) else "inf"
            raise ValueError(f"{loc(i)}: column {name}: {what}")
    bad = depth < 0
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(f"{loc(i)}: column depth: negative depth {_fmt(depth[i])} (depth is measured down from the surface, >= 0)")
    if e is not None:
        bad = ~(e > 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{loc(i)}: column sigma_err: must be > 0, got {_fmt(e[i])}")
    if isinstance(scene, Layer):
        h = float(scene.thickness)
        bad = depth > h
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{loc(i)}: column depth: {_fmt(depth[i])} lies below the layer's base (thickness {_fmt(h)}{scene_src})")
    # duplicates: lexsort is stable, so within a run of equal keys the indices increase
    order = np.lexsort((x, depth))
    ds, xs = depth[order], x[order]
    dup = (ds[1:] == ds[:-1]) & (xs[1:] == xs[:-1])
    if dup.any():
        k = np.nonzero(dup)[0]
        j = int(np.argmin(order[k + 1]))
        first, second = int(order[k[j]]), int(order[k[j] + 1])
        raise ValueError(f"{loc(second)}: duplicate point depth={_fmt(depth[second])}, x={_fmt(x[second])} (also at {loc(first, short=True)})")
    du, first_idx, counts = np.unique(depth, return_index=True, return_counts=True)
    few = counts < MIN_POINTS_PER_DEPTH
    if few.any():
        cand = np.nonzero(few)[0]
        j = cand[int(np.argmin(first_idx[cand]))]
        i = int(first_idx[j])
        raise ValueError(
            f"{loc(i)}: column depth: depth {_fmt(du[j])} has only {int(counts[j])} point{'s' if counts[j] != 1 else ''}; "
            f"each depth needs at least {MIN_POINTS_PER_DEPTH}"
        )


def _array_loc(depth=None, x=None):
    def loc(i, short=False):
        if i is None:
            return "Profiles"
        if short or depth is None:
            return f"point {i}"
        return f"point {i} (depth={_fmt(depth[i])}, x={_fmt(x[i])})"
    return loc


def _as_flat(name, v):
    a = np.array(v, dtype=np.float64)  # copy: the dataset owns its arrays
    if a.ndim != 1:
        raise ValueError(f"{name} must be a flat (1-D) array, got shape {a.shape}")
    a.flags.writeable = False
    return a


# ------------------------------------------------------------------------------ Profiles
@dataclasses.dataclass(frozen=True, eq=False)
class Profiles:
    """Measured sigma_yy(x) profiles at several depths, with their scene and metadata.

    Points are stored flat (long format), one entry per measured point, in the order given:
    ``depth``, ``x``, ``sigma_yy`` and ``sigma_err`` (or None) are read-only float64 arrays of
    one length N. ``scene`` is the :class:`~fabricfit.HalfPlane` or :class:`~fabricfit.Layer`
    of the experiment; its ``force`` is the nominal force (a fitter may fit a scale).
    ``fabric`` holds the true or measured moments when known. ``meta`` keeps every other
    sidecar key; ``source`` is the CSV path or ``"<arrays>"``. The constructor validates
    everything (see the module docstring). ``==`` compares everything except ``source``,
    arrays exactly.
    """

    depth: np.ndarray
    x: np.ndarray
    sigma_yy: np.ndarray
    sigma_err: np.ndarray | None
    scene: Any
    grain_diameter: float | None = None
    units: dict = dataclasses.field(default_factory=dict)
    name: str = "arrays"
    fabric: Fabric | None = None
    meta: dict = dataclasses.field(default_factory=dict)
    source: str = "<arrays>"

    def __post_init__(self):
        set_ = lambda k, v: object.__setattr__(self, k, v)
        depth, x, s = (_as_flat(k, getattr(self, k)) for k in ("depth", "x", "sigma_yy"))
        e = None if self.sigma_err is None else _as_flat("sigma_err", self.sigma_err)
        n = depth.size
        for k, a in (("x", x), ("sigma_yy", s), ("sigma_err", e)):
            if a is not None and a.size != n:
                raise ValueError(f"depth has {n} points but {k} has {a.size}")
        for k, v in (("depth", depth), ("x", x), ("sigma_yy", s), ("sigma_err", e)):
            set_(k, v)
        set_("scene", _normalise_scene(self.scene))
        if self.grain_diameter is not None:
            set_("grain_diameter", _scene_number("Profiles", "grain_diameter", self.grain_diameter, positive=True))
        if not isinstance(self.units, Mapping):
            raise ValueError(f"units must be a dict, got {type(self.units).__name__}")
        set_("units", dict(self.units))
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {type(self.name).__name__}")
        if self.fabric is not None:
            fd = self.fabric if isinstance(self.fabric, Mapping) else _fabric_to_dict(self.fabric)
            set_("fabric", _fabric_from_dict(fd, "fabric"))
        if not isinstance(self.meta, Mapping):
            raise ValueError(f"meta must be a dict, got {type(self.meta).__name__}")
        clash = [k for k in self.meta if k in _RESERVED]
        if clash:
            raise ValueError(f"meta may not contain the reserved key {clash[0]!r} (it is a Profiles field)")
        set_("meta", dict(self.meta))
        set_("source", str(self.source))
        _check_points(depth, x, s, e, self.scene, _array_loc(depth, x))

    # -------------------------------------------------------------------- views
    @property
    def n_points(self) -> int:
        """Number of measured points N."""
        return int(self.depth.size)

    @property
    def depths(self) -> np.ndarray:
        """The distinct depths, sorted."""
        return np.unique(self.depth)

    def grid(self):
        """``(depths_u, x_u, i_depth, i_x)``: a tensor grid covering every point.

        ``depths_u`` and ``x_u`` are the sorted distinct depths and x positions (over all
        points). A model evaluated on the grid, ``m[j, k] = model(x_u[k], depths_u[j])`` of shape
        ``(len(depths_u), len(x_u))``, gives the model at every data point as ``m[i_depth, i_x]``.
        """
        du, i_d = np.unique(self.depth, return_inverse=True)
        xu, i_x = np.unique(self.x, return_inverse=True)
        return du, xu, i_d.reshape(-1), i_x.reshape(-1)

    def _depth_mask(self, depth):
        d = float(depth)
        m = self.depth == d
        if not m.any():
            du = self.depths
            close = np.isclose(du, d, rtol=1e-9, atol=1e-12)
            if close.sum() != 1:
                raise ValueError(f"no profile at depth {_fmt(d)}: the depths are {', '.join(_fmt(v) for v in du)}")
            m = self.depth == du[close][0]
        return m

    def at(self, depth):
        """``(x, sigma_yy, sigma_err)`` of the profile at one depth, sorted by x (``sigma_err`` may be None).

        ``depth`` must equal one of :attr:`depths` (to a relative 1e-9).
        """
        m = self._depth_mask(depth)
        idx = np.nonzero(m)[0]
        idx = idx[np.argsort(self.x[idx], kind="stable")]
        return self.x[idx], self.sigma_yy[idx], None if self.sigma_err is None else self.sigma_err[idx]

    def weights(self) -> np.ndarray:
        """Least-squares weights 1/sigma_err per point (ones when there are no uncertainties)."""
        if self.sigma_err is None:
            return np.ones(self.n_points)
        return 1.0 / self.sigma_err

    def replace(self, **changes) -> "Profiles":
        """A validated copy with some fields replaced."""
        return dataclasses.replace(self, **changes)

    # -------------------------------------------------------------------- equality, repr
    def __eq__(self, other):
        if not isinstance(other, Profiles):
            return NotImplemented
        arrays = all(np.array_equal(getattr(self, k), getattr(other, k)) for k in ("depth", "x", "sigma_yy"))
        if (self.sigma_err is None) != (other.sigma_err is None):
            return False
        if self.sigma_err is not None and not np.array_equal(self.sigma_err, other.sigma_err):
            return False
        fab = lambda p: None if p.fabric is None else _fabric_to_dict(p.fabric)
        return (
            arrays
            and _scene_to_dict(self.scene) == _scene_to_dict(other.scene)
            and self.grain_diameter == other.grain_diameter
            and self.units == other.units
            and self.name == other.name
            and fab(self) == fab(other)
            and self.meta == other.meta
        )

    __hash__ = None

    def __repr__(self):
        du = self.depths
        return (
            f"Profiles({self.name!r}: {self.n_points} points at {du.size} depths "
            f"[{', '.join(_fmt(v) for v in du)}], {'with' if self.sigma_err is not None else 'no'} sigma_err, "
            f"scene={self.scene!r}, fabric={'given' if self.fabric is not None else None}, source={self.source!r})"
        )

    # -------------------------------------------------------------------- constructors
    @classmethod
    def from_arrays(cls, depth, x, sigma_yy, sigma_err=None, *, scene, grain_diameter=None, units=None,
                    name="arrays", fabric=None, meta=None) -> "Profiles":
        """Profiles from Python/numpy arrays, in one of three layouts.

        (a) flat: ``depth``, ``x``, ``sigma_yy`` [, ``sigma_err``] 1-D of one length N
            (``depth`` may also be a scalar: one profile);
        (b) a grid: ``depth`` of length D, ``x`` of length N (the same at every depth),
            ``sigma_yy`` [and ``sigma_err``] of shape (D, N);
        (c) blocks: ``x``, ``sigma_yy`` [, ``sigma_err``] lists of D per-depth 1-D arrays and
            ``depth`` a length-D sequence (each entry a scalar, or an array per point).
        ``sigma_err`` may also be a scalar (the same uncertainty at every point). Points are
        stored depth block by depth block, in the order given. ``fabric`` is a
        :class:`~fabricfit.Fabric` or a dict of its eight moments; ``meta`` must not use the
        field names name, units, scene, grain_diameter, fabric.
        """
        d, xx, s, e = _flatten(depth, x, sigma_yy, sigma_err)
        return cls(d, xx, s, e, scene, grain_diameter=grain_diameter, units={} if units is None else units,
                   name=name, fabric=fabric, meta={} if meta is None else meta, source="<arrays>")

    @classmethod
    def from_csv(cls, path, *, scene=None, sidecar=None) -> "Profiles":
        """Read a long-format CSV file and its JSON sidecar (format: see the module docstring).

        ``sidecar`` is a path (default: ``path`` with the extension ``.json``, if that file
        exists) or an already loaded dict. A ``scene`` argument replaces the sidecar's scene.
        """
        path = pathlib.Path(path)
        text = _read_text(path, path.name)
        side, side_name = None, None
        if isinstance(sidecar, Mapping):
            side, side_name = dict(sidecar), "sidecar"
        else:
            sp = path.with_suffix(".json") if sidecar is None else pathlib.Path(sidecar)
            if sidecar is not None and not sp.is_file():
                raise ValueError(f"{path.name}: sidecar {sp} does not exist")
            if sp.is_file():
                side_name = sp.name
                side = _parse_json(_read_text(sp, sp.name), side_name)
        return _build(text, path.name, side, side_name, scene, source=str(path), default_name=path.stem,
                      expected_sidecar=path.with_suffix(".json").name)

    # -------------------------------------------------------------------- output
    def sidecar(self) -> dict:
        """The JSON sidecar of this dataset as a dict (what :meth:`to_csv` writes)."""
        out = {"name": self.name, "units": self.units, "scene": _scene_to_dict(self.scene),
               "grain_diameter": self.grain_diameter,
               "fabric": None if self.fabric is None else _fabric_to_dict(self.fabric)}
        out.update(self.meta)
        return out

    def to_csv(self, path):
        """Write ``path`` (CSV) and its sidecar (``path`` with ``.json``) atomically: both or neither.

        Floats are written with the shortest repr that round-trips, so ``from_csv`` gives back a
        dataset equal to this one. Returns ``(csv_path, json_path)``.
        """
        path = pathlib.Path(path)
        jpath = path.with_suffix(".json")
        if path.resolve() == jpath.resolve():
            raise ValueError(f"{path.name}: the data file may not have the extension .json (that is the sidecar's)")
        side = self.sidecar()
        cols = COLUMNS if self.sigma_err is not None else COLUMNS[:3]
        arrays = [self.depth, self.x, self.sigma_yy] + ([self.sigma_err] if self.sigma_err is not None else [])
        one_line = lambda t: " ".join(str(t).split())
        lines = [
            f"# fabricfit profiles {one_line(self.name)}: {self.n_points} points at {self.depths.size} depths; "
            f"scene, units and metadata in the sidecar {jpath.name}",
            ",".join(cols),
        ]
        lines += [",".join(repr(v) for v in row) for row in zip(*(a.tolist() for a in arrays))]
        placed = False
        try:
            with atomic_path(path) as tmp_csv:
                with open(tmp_csv, "w", encoding="utf-8", newline="\n") as f:
                    f.write("\n".join(lines) + "\n")
                with atomic_path(jpath) as tmp_json:
                    with open(tmp_json, "w", encoding="utf-8", newline="\n") as f:
                        json.dump(side, f, indent=2, allow_nan=False)
                        f.write("\n")
                placed = True
        except BaseException:
            if placed and jpath.exists():  # the CSV rename failed after the sidecar landed
                jpath.unlink()
            raise
        return path, jpath


# ------------------------------------------------------------------------------ array layouts
def _is_ragged(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(np.ndim(b) >= 1 for b in v)


def _flatten(depth, x, s, e):
    if _is_ragged(x) or np.ndim(x) == 2:  # (c) blocks (a 2-D x is D rows of x)
        xs = list(x)
        nb = len(xs)
        ss = list(s) if (_is_ragged(s) or np.ndim(s) == 2) else None
        if ss is None:
            raise ValueError(f"x is a list of {nb} per-depth arrays, so sigma_yy must be one too")
        if len(ss) != nb:
            raise ValueError(f"x has {nb} depth blocks but sigma_yy has {len(ss)}")
        if e is not None and np.ndim(e) == 0:
            es = [np.full(np.shape(b), float(e)) for b in xs]
        elif e is not None:
            es = list(e)
            if len(es) != nb:
                raise ValueError(f"x has {nb} depth blocks but sigma_err has {len(es)}")
        else:
            es = None
        ds = list(depth) if np.ndim(depth) >= 1 or isinstance(depth, (list, tuple)) else None
        if ds is None or len(ds) != nb:
            got = "a scalar" if ds is None else f"{len(ds)} entries"
            raise ValueError(f"x has {nb} depth blocks but depth has {got} (give one depth per block)")
        D, X, S, E = [], [], [], []
        for i in range(nb):
            xb = np.asarray(xs[i], dtype=float)
            sb = np.asarray(ss[i], dtype=float)
            if xb.ndim != 1 or sb.ndim != 1:
                raise ValueError(f"block {i}: x and sigma_yy must be 1-D, got shapes {xb.shape} and {sb.shape}")
            if sb.size != xb.size:
                raise ValueError(f"block {i}: x has {xb.size} points but sigma_yy has {sb.size}")
            db = np.asarray(ds[i], dtype=float)
            if db.ndim == 0:
                db = np.full(xb.size, float(db))
            elif db.shape != xb.shape:
                raise ValueError(f"block {i}: x has {xb.size} points but depth has {db.size}")
            D.append(db), X.append(xb), S.append(sb)
            if es is not None:
                eb = np.asarray(es[i], dtype=float)
                if eb.ndim == 0:
                    eb = np.full(xb.size, float(eb))
                if eb.shape != xb.shape:
                    raise ValueError(f"block {i}: x has {xb.size} points but sigma_err has {eb.size}")
                E.append(eb)
        cat = lambda L: np.concatenate(L) if L else np.zeros(0)
        return cat(D), cat(X), cat(S), (cat(E) if es is not None else None)

    try:
        xa, sa, da = (np.asarray(v, dtype=float) for v in (x, s, depth))
    except (ValueError, TypeError) as exc:
        raise ValueError(f"depth, x and sigma_yy must be numeric arrays (or lists of per-depth arrays): {exc}") from None
    if xa.ndim != 1:
        raise ValueError(f"x must be 1-D, a 2-D (depth, x) array, or a list of per-depth arrays, got shape {xa.shape}")
    if sa.ndim == 2:  # (b) grid
        if da.ndim != 1:
            raise ValueError(f"sigma_yy has shape {sa.shape}, so depth must be 1-D with one entry per row, got shape {da.shape}")
        if sa.shape != (da.size, xa.size):
            raise ValueError(f"sigma_yy has shape {sa.shape} but depth has {da.size} and x has {xa.size} points "
                             f"(expected ({da.size}, {xa.size}))")
        ea = _err_like(e, sa.shape)
        if ea is not None and ea.shape != sa.shape:
            raise ValueError(f"sigma_yy has shape {sa.shape} but sigma_err has shape {ea.shape}")
        ea = None if ea is None else ea.reshape(-1)
        D, X = np.meshgrid(da, xa, indexing="ij")
        return D.reshape(-1), X.reshape(-1), sa.reshape(-1), ea
    if sa.ndim != 1:
        raise ValueError(f"sigma_yy must be 1-D or 2-D (depth, x), got shape {sa.shape}")
    if sa.size != xa.size:  # (a) flat
        raise ValueError(f"x has {xa.size} points but sigma_yy has {sa.size}")
    if da.ndim == 0:
        da = np.full(xa.size, float(da))
    elif da.ndim != 1 or da.size != xa.size:
        raise ValueError(f"x has {xa.size} points but depth has {da.size} (give one depth per point, a scalar depth, "
                         f"or sigma_yy of shape (len(depth), len(x)))")
    ea = _err_like(e, (xa.size,))
    if ea is not None and ea.shape != (xa.size,):
        raise ValueError(f"x has {xa.size} points but sigma_err has {ea.size}")
    return da, xa, sa, ea


def _err_like(e, shape):
    """sigma_err as an array (a scalar broadcast to ``shape``), or None."""
    if e is None:
        return None
    ea = np.asarray(e, dtype=float)
    return np.full(shape, float(ea)) if ea.ndim == 0 else ea


# ------------------------------------------------------------------------------ reading
def _read_text(path, label) -> str:
    try:
        data = pathlib.Path(path).read_bytes()
    except IsADirectoryError:
        raise ValueError(f"{label}: is a folder, not a file") from None
    return _decode(data, label)


def _decode(data: bytes, label) -> str:
    try:
        return data.decode("utf-8-sig")
    except UnicodeDecodeError as exc:
        line = data[: exc.start].count(b"\n") + 1
        raise ValueError(f"{label}:{line}: not UTF-8 text ({exc.reason})") from None


def _parse_json(text: str, label: str) -> dict:
    try:
        d = json.loads(text)
    except json.JSONDecodeError as exc:
        raise ValueError(f"{label}: invalid JSON at line {exc.lineno} column {exc.colno}: {exc.msg}") from None
    if not isinstance(d, dict):
        raise ValueError(f"{label}: must hold a JSON object, got {type(d).__name__}")
    return d


def _parse_csv(text: str, label: str):
    """-> (depth, x, sigma_yy, sigma_err or None, line numbers) of a long-format CSV text."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    header, ncol, rows, lnos = None, 0, [], []
    for lno, raw in enumerate(lines, start=1):
        s = raw.strip()
        if not s or s.startswith("#"):
            continue
        fields = [f.strip() for f in next(csv.reader([raw]))]
        if header is None:
            if tuple(fields) not in (COLUMNS[:3], COLUMNS):
                raise ValueError(f"{label}:{lno}: expected header depth,x,sigma_yy[,sigma_err], got {raw.strip()!r}")
            header, ncol = tuple(fields), len(fields)
            continue
        if len(fields) != ncol:
            raise ValueError(f"{label}:{lno}: expected {ncol} fields ({','.join(header)}), got {len(fields)}")
        vals = []
        for name, f in zip(header, fields):
            if _NUMBER.match(f):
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
        raise ValueError(f"{label}: empty file: no header line depth,x,sigma_yy[,sigma_err]")
    if not rows:
        raise ValueError(f"{label}: no data rows after the header")
    a = np.array(rows, dtype=np.float64)
    e = a[:, 3].copy() if ncol == 4 else None
    return a[:, 0].copy(), a[:, 1].copy(), a[:, 2].copy(), e, np.array(lnos)


def _build(text, label, side, side_name, scene, *, source, default_name, expected_sidecar):
    depth, x, s, e, lnos = _parse_csv(text, label)
    side = {} if side is None else side
    sl = side_name or "sidecar"
    if scene is not None:
        scene = _normalise_scene(scene)
        scene_src = ", from scene="
    elif "scene" in side and side["scene"] is not None:
        scene = _scene_from_dict(side["scene"], f"{sl}: scene")
        scene_src = f" from {sl}"
    elif side_name is None:
        raise ValueError(f"{label}: no scene: give scene= or a sidecar {expected_sidecar}")
    else:
        raise ValueError(f"{sl}: no scene: add a \"scene\" object or give scene=")
    name = side.get("name", default_name)
    if not isinstance(name, str):
        raise ValueError(f"{sl}: name must be a string, got {name!r}")
    units = side.get("units", {})
    units = {} if units is None else units
    if not isinstance(units, dict):
        raise ValueError(f"{sl}: units must be an object, got {units!r}")
    gd = _scene_number(sl, "grain_diameter", side.get("grain_diameter"), positive=True, optional=True)
    fab = side.get("fabric")
    fab = None if fab is None else _fabric_from_dict(fab, f"{sl}: fabric")
    meta = {k: v for k, v in side.items() if k not in _RESERVED}

    def loc(i, short=False):
        return label if i is None else (f"line {lnos[i]}" if short else f"{label}:{lnos[i]}")

    _check_points(depth, x, s, e, scene, loc, scene_src=scene_src)
    return Profiles(depth, x, s, e, scene, grain_diameter=gd, units=units, name=name, fabric=fab, meta=meta,
                    source=source)


# ------------------------------------------------------------------------------ bundled examples
def _data_dir():
    return importlib.resources.files("fabricfit") / "data"


def example_names() -> list[str]:
    """Names of the bundled example datasets (``fabricfit/data/<name>.csv`` with its ``.json``)."""
    d = _data_dir()
    names = {p.name[:-4] for p in d.iterdir() if p.name.endswith(".csv")}
    return sorted(n for n in names if (d / f"{n}.json").is_file())


def load_example(name: str) -> Profiles:
    """A bundled example dataset by name (see :func:`example_names`)."""
    names = example_names()
    if name not in names:
        raise ValueError(f"unknown example {name!r}: available examples are {', '.join(names)}")
    d = _data_dir()
    csv_res, json_res = d / f"{name}.csv", d / f"{name}.json"
    text = _decode(csv_res.read_bytes(), f"{name}.csv")
    side = _parse_json(_decode(json_res.read_bytes(), f"{name}.json"), f"{name}.json")
    return _build(text, f"{name}.csv", side, f"{name}.json", None, source=str(csv_res),
                  default_name=name, expected_sidecar=f"{name}.json")
