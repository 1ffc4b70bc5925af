"""Measured sigma_yy depth profiles: the data a fit works on (:class:`Profiles`).

Points are stored flat (long format). The file format (CSV + JSON sidecar) and its rules are in
:mod:`fabricfit.io.csv`; the array layouts :meth:`Profiles.from_arrays` accepts in
:mod:`fabricfit.io.layouts`. Every problem raises a one-line ``ValueError`` that names the file and,
in the CSV, the line and column (e.g. ``data.csv:17: column sigma_yy: NaN (not finite)``).
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Mapping

import numpy as np

from ..fabric import Fabric, check_fabric
from ..guards import finite_number, real_array, shown
from ..inverse.measurements import Measurements
from ..response import COMPONENTS
from ..scenes import normalise_scene, scene_from_dict
from .csv import csv_lines, parse_csv, parse_json, read_text, write_pair
from .layouts import flatten
from .points import array_loc, check_points, fmt

__all__ = ["Profiles"]

_RESERVED = ("name", "units", "scene", "grain_diameter", "fabric")


def _grain_diameter(where, v):
    """None, or a finite number > 0 (one-line ValueError naming ``where`` otherwise)."""
    v = finite_number(where, "grain_diameter", v, optional=True)
    if v is not None and not v > 0:
        raise ValueError(f"{where}: grain_diameter must be > 0, got {v!r}")
    return v


def _as_flat(name, v):
    a = np.array(real_array(name, v))  # copy: the dataset owns its arrays
    if a.ndim != 1:
        raise ValueError(f"{name} must be a flat (1-D) array, got shape {a.shape}")
    a.flags.writeable = False
    return a


@dataclasses.dataclass(frozen=True, eq=False)
class Profiles(Measurements):
    """Measured sigma_yy(x) profiles at several depths, with their scene and metadata, and a file format.

    The validated :class:`~fabricfit.inverse.measurements.Measurements`. Points are stored flat (long format), one
    entry per measured point, in the order given. The constructor validates everything (see the module docstring).
    ``==`` compares everything except ``source``, arrays exactly.

    Attributes
    ----------
    depth, x, sigma_yy : numpy.ndarray
        Read-only float64 arrays (N,): the points (depth y down from the loaded surface, x from the load's
        reference position) and the measured values of ``component`` (named for the usual one), compression-positive.
    sigma_err : numpy.ndarray or None
        One standard deviation per point (N,), read-only; None: unweighted (the errors come from the scatter).
    scene : Scene
        The scene of the experiment (a :class:`~fabricfit.HalfPlane`, :class:`~fabricfit.Layer` or
        :class:`~fabricfit.Box`); its ``force`` is the nominal force (a fitter may fit a scale).
    grain_diameter : float or None
        The grain size in the length unit (> 0), when known.
    units : dict
        The units' names (e.g. of length and stress).
    name : str
        A label.
    source : str
        The CSV path, or ``"<arrays>"``.
    component : str
        Which stress the values are (:data:`fabricfit.response.COMPONENTS`: sigma_yy, sigma_xx, sigma_xy,
        pressure = (sigma_xx + sigma_yy)/2); the model computes that one.
    fabric : Fabric or None
        The true or measured moments, when known (checked admissible and stable).
    meta : dict
        Every other sidecar key (none of ``name``, ``units``, ``scene``, ``grain_diameter``, ``fabric``).
    """

    fabric: Fabric | None = None
    meta: dict = dataclasses.field(default_factory=dict)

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
        set_("scene", normalise_scene(self.scene))
        if self.grain_diameter is not None:
            set_("grain_diameter", _grain_diameter("Profiles", self.grain_diameter))
        if not isinstance(self.units, Mapping):
            raise ValueError(f"units must be a dict, got {type(self.units).__name__}")
        set_("units", dict(self.units))
        if not isinstance(self.name, str):
            raise ValueError(f"name must be a str, got {type(self.name).__name__}")
        if self.fabric is not None:
            fd = self.fabric if isinstance(self.fabric, Mapping) else self.fabric.to_dict()
            set_("fabric", Fabric.from_dict(fd, "fabric"))
            check_fabric(self.fabric, where="fabric")  # reference moments must be a real, stable packing
        if not isinstance(self.meta, Mapping):
            raise ValueError(f"meta must be a dict, got {type(self.meta).__name__}")
        clash = [k for k in self.meta if k in _RESERVED]
        if clash:
            raise ValueError(f"meta may not contain the reserved key {clash[0]!r} (it is a Profiles field)")
        set_("meta", dict(self.meta))
        set_("source", str(self.source))
        if self.component not in COMPONENTS:
            raise ValueError(f"unknown stress component {self.component!r}: choose one of {', '.join(COMPONENTS)}")
        check_points(depth, x, s, e, self.scene, array_loc(depth, x))

    # -------------------------------------------------------------------- views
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
                raise ValueError(f"no profile at depth {fmt(d)}: the depths are {', '.join(fmt(v) for v in du)}")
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
        fab = lambda p: None if p.fabric is None else p.fabric.to_dict()  # noqa: E731
        return (
            arrays
            and self.scene.to_dict() == other.scene.to_dict()
            and self.grain_diameter == other.grain_diameter
            and self.units == other.units
            and self.name == other.name
            and fab(self) == fab(other)
            and self.meta == other.meta
            and self.component == other.component
        )

    __hash__ = None

    def __repr__(self):
        du = self.depths
        return (
            f"Profiles({self.name!r}: {self.n_points} points of {self.component} at {du.size} depths "
            f"[{', '.join(fmt(v) for v in du)}], {'with' if self.sigma_err is not None else 'no'} sigma_err, "
            f"scene={self.scene!r}, fabric={'given' if self.fabric is not None else None}, source={self.source!r})"
        )

    # -------------------------------------------------------------------- constructors
    @classmethod
    def from_arrays(
        cls,
        depth,
        x,
        sigma_yy,
        sigma_err=None,
        *,
        scene,
        grain_diameter=None,
        units=None,
        name="arrays",
        fabric=None,
        meta=None,
        component="sigma_yy",
    ) -> "Profiles":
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
        field names name, units, scene, grain_diameter, fabric. ``component``: which stress the values are
        (:data:`fabricfit.response.COMPONENTS`; ``sigma_yy`` holds them whatever it is).
        """
        d, xx, s, e = flatten(depth, x, sigma_yy, sigma_err)
        return cls(
            d,
            xx,
            s,
            e,
            scene,
            grain_diameter=grain_diameter,
            units={} if units is None else units,
            name=name,
            fabric=fabric,
            meta={} if meta is None else meta,
            source="<arrays>",
            component=component,
        )

    @classmethod
    def from_csv(cls, path, *, scene=None, sidecar=None) -> "Profiles":
        """Read a long-format CSV file and its JSON sidecar (format: see the module docstring).

        ``sidecar`` is a path (default: ``path`` with the extension ``.json``, if that file
        exists) or an already loaded dict. A ``scene`` argument replaces the sidecar's scene.
        """
        return read_profiles(path, scene=scene, sidecar=sidecar)[0]

    # -------------------------------------------------------------------- output
    def sidecar(self) -> dict:
        """The JSON sidecar of this dataset as a dict (what :meth:`to_csv` writes)."""
        out = {
            "name": self.name,
            "units": self.units,
            "scene": self.scene.to_dict(),
            "grain_diameter": self.grain_diameter,
            "fabric": None if self.fabric is None else self.fabric.to_dict(),
        }
        out.update(self.meta)
        return out

    def to_csv(self, path, comments=None):
        """Write ``path`` (CSV) and its sidecar (``path`` with ``.json``) atomically: both or neither.

        Floats are written with the shortest repr that round-trips, so ``from_csv`` gives back a
        dataset equal to this one. ``comments``: the CSV's comment lines (each one line, without its ``#``;
        default: one line naming the dataset and its sidecar). Returns ``(csv_path, json_path)``.
        """
        path = pathlib.Path(path)
        jpath = path.with_suffix(".json")
        if path.resolve() == jpath.resolve():
            raise ValueError(f"{path.name}: the data file may not have the extension .json (that is the sidecar's)")
        side = self.sidecar()
        cols = ("depth", "x", self.component) + (("sigma_err",) if self.sigma_err is not None else ())
        arrays = [self.depth, self.x, self.sigma_yy] + ([self.sigma_err] if self.sigma_err is not None else [])
        one_line = lambda t: " ".join(str(t).split())
        if comments is None:
            comments = [
                f"fabricfit profiles {one_line(self.name)}: {self.n_points} points at {self.depths.size} depths; "
                f"scene, units and metadata in the sidecar {jpath.name}"
            ]
        header = "\n".join("# " + one_line(c) for c in comments)
        return write_pair(path, csv_lines(header, cols, arrays), side)


def read_profiles(path, *, scene=None, sidecar=None, as_given=False) -> tuple[Profiles, dict | None]:
    """:meth:`Profiles.from_csv`, and the sidecar as read (a dict, or None without one): its scene is there even
    where ``scene`` replaced it (the command line notes what a replaced scene measured). Messages name the files
    (``path.name``), or with ``as_given`` (the command line) the paths as given, a folder or ``./`` in them."""
    path = pathlib.Path(given := os.fspath(path))
    given = given if as_given else path.name
    text = read_text(path, given)
    side, side_name = None, None
    default_sidecar = given[: len(given) - len(path.suffix)] + ".json"
    if isinstance(sidecar, Mapping):
        side, side_name = dict(sidecar), "sidecar"
    else:
        sp = path.with_suffix(".json") if sidecar is None else pathlib.Path(sidecar)
        sp_given = (default_sidecar if sidecar is None else os.fspath(sidecar)) if as_given else sp.name
        if sidecar is not None and not sp.is_file():
            raise ValueError(f"{given}: sidecar {sp} does not exist")
        if sp.is_file():
            side_name = sp_given
            side = parse_json(read_text(sp, sp_given), side_name)
    data = profiles_from_text(
        text,
        given,
        side,
        side_name,
        scene,
        source=str(path),
        default_name=path.stem,
        expected_sidecar=default_sidecar,
    )
    return data, side


def warn_near_misses(sidecar: str, meta) -> None:
    """A warning for each extra sidecar key that looks like a misspelled field ("fabirc": kept in ``meta``, so the
    known fabric would be silently missing)."""
    import difflib
    import warnings

    for key in meta:
        close = difflib.get_close_matches(str(key).lower(), _RESERVED, n=1, cutoff=0.75)
        if close and key != close[0]:
            warnings.warn(f"{sidecar}: key {key!r} is not one fabricfit reads (did you mean {close[0]!r}?); it is "
                          "kept, unread, in Profiles.meta", UserWarning, stacklevel=4)  # fmt: skip


def profiles_from_text(text, label, side, side_name, scene, *, source, default_name, expected_sidecar):
    depth, x, s, e, lnos, component = parse_csv(text, label)
    side = {} if side is None else side
    sl = side_name or "sidecar"
    if scene is not None:
        scene = normalise_scene(scene)
        scene_src = ", from scene="
    elif "scene" in side and side["scene"] is not None:
        scene = scene_from_dict(side["scene"], f"{sl}: scene")
        scene_src = f" from {sl}"
    elif side_name is None:
        raise ValueError(f"{label}: no scene: give scene= or a sidecar {expected_sidecar}")
    else:
        raise ValueError(f'{sl}: no scene: add a "scene" object or give scene=')
    name = side.get("name", default_name)
    if not isinstance(name, str):
        raise ValueError(f"{sl}: name must be a string, got {shown(name)}")
    units = side.get("units", {})
    units = {} if units is None else units
    if not isinstance(units, dict):
        raise ValueError(f"{sl}: units must be an object, got {shown(units)}")
    gd = _grain_diameter(sl, side.get("grain_diameter"))
    fab = side.get("fabric")
    fab = None if fab is None else Fabric.from_dict(fab, f"{sl}: fabric")
    if fab is not None:
        check_fabric(fab, where=f"{sl}: fabric")
    meta = {k: v for k, v in side.items() if k not in _RESERVED}
    warn_near_misses(sl, meta)

    def loc(i, short=False):
        return label if i is None else (f"line {lnos[i]}" if short else f"{label}:{lnos[i]}")

    check_points(depth, x, s, e, scene, loc, scene_src=scene_src)
    return Profiles(depth, x, s, e, scene, grain_diameter=gd, units=units, name=name, fabric=fab, meta=meta,
                    source=source, component=component)  # fmt: skip
