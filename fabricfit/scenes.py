"""Scenes: where the point force acts, what bounds the packing, how the load and the sensors are spread.

The one owner of everything a scene is: its fields, its bases, its validation, its force vector,
its widths and its dictionary (JSON) form, used alike by the response, the fitter, the datasets and
the command line.

Coordinates: x horizontal, y vertical **pointing down** into the packing (depth). The force
P acts at the origin, at ``angle`` radians from the downward vertical (positive towards +x):
f = P (sin angle, cos angle). Stresses are reported compression-positive.

The force is positive (P > 0) and pushes into the packing (|angle| < pi/2): one rule for both.
Optional widths (``None`` = a point; a number > 0 = a window of that width; the same rule for
eager calls, sidecars and the command line): ``load_width`` a: the force is spread uniformly over
|x| <= a/2 (e.g. one grain); ``sensor_width`` d: the reported stress is the average of the field over
[x - d/2, x + d/2] (a sensor, or a grain of diameter d). Their Fourier factors are sinc(k a/2) and
sinc(k d/2).
"""

from __future__ import annotations

import dataclasses
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .guards import finite_number, is_concrete

BASES = ("no-slip", "frictionless")
WIDTHS = ("load_width", "sensor_width")


def leaf_problem(name: str, a) -> str:
    """What is wrong with the values ``a`` of scene leaf ``name`` ("" if nothing): the one rule set."""
    if not np.all(np.isfinite(a)):
        return "must be finite"
    if name in ("thickness", *WIDTHS) and np.any(a <= 0):
        return "must be > 0" + (" (use None for a point)" if name in WIDTHS else "")
    if name == "force" and np.any(a <= 0):
        return "must be > 0 (the force pushes into the packing; its direction is the angle)"
    if name == "angle" and np.any(np.abs(a) >= np.pi / 2):
        return "must lie in (-pi/2, pi/2) radians from the downward vertical, so the force pushes into the packing"
    return ""


class Scene:
    """What :class:`HalfPlane` and :class:`Layer` share (a mix-in of the two dataclasses)."""

    kind: ClassVar[str]
    leaves: ClassVar[tuple[str, ...]]  # the numeric fields
    keys: ClassVar[tuple[str, ...]]  # the dictionary's keys after "type", in order
    has_base: ClassVar[bool]

    def force_vector(self):
        """f = P (sin angle, cos angle) in (x, y), y down."""
        return self.force * jnp.sin(self.angle), self.force * jnp.cos(self.angle)

    @property
    def widths(self) -> tuple:
        """The windows that are set, in the order (load footprint, sensor)."""
        return tuple(w for w in (self.load_width, self.sensor_width) if w is not None)

    def to_dict(self) -> dict:
        """{"type": ..., field: value} with Python floats (None for a point width); JSON-ready.
        One-line ValueError for a leaf that is not a scalar (a batch of scenes has no dictionary)."""
        out = {"type": self.kind}
        for name in self.keys:
            v = getattr(self, name)
            if v is not None and name != "base":
                a = np.asarray(v)
                if a.shape != ():
                    raise ValueError(f"scene: {name} must be a scalar, got shape {a.shape}")
                v = float(a)
            out[name] = v
        return out

    def validate(self, where: str = "scene"):
        """Check the concrete leaves (eager calls only): finite; thickness and widths > 0;
        |angle| < pi/2. Returns the scene; a one-line ValueError names the field otherwise."""
        for name in self.leaves:
            v = getattr(self, name)
            if v is not None and is_concrete(v):
                a = np.asarray(v, dtype=float)
                problem = leaf_problem(name, a)
                if problem:
                    raise ValueError(f"{where}.{name} {problem}, got {a.ravel()[:3].tolist()}")
        return self

    def with_dtype(self, dtype):
        """The scene with every numeric leaf an array of ``dtype``."""
        return jax.tree_util.tree_map(lambda v: jnp.asarray(v, dtype=dtype), self)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class HalfPlane(Scene):
    """Semi-infinite packing y >= 0 with a free surface y = 0 and a force on it.

    ``force`` (P, per unit length) and ``angle`` (radians from the downward vertical, towards +x;
    |angle| < pi/2) are differentiable leaves, as are the optional ``load_width`` and
    ``sensor_width``.
    """

    kind: ClassVar[str] = "halfplane"
    leaves: ClassVar[tuple[str, ...]] = ("force", "angle", *WIDTHS)
    keys: ClassVar[tuple[str, ...]] = leaves
    has_base: ClassVar[bool] = False

    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None

    @property
    def depth_limit(self):
        """The deepest admissible depth: none."""
        return jnp.inf


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Layer(Scene):
    """A layer 0 <= y <= ``thickness`` with a free top surface, resting on a rigid base.

    ``base`` (static): ``"no-slip"`` (u = 0 at y = h) or ``"frictionless"`` (u_y = 0 and
    sigma_xy = 0 at y = h). ``thickness``, ``force``, ``angle``, ``load_width`` and
    ``sensor_width`` are differentiable leaves (see :class:`HalfPlane`).
    """

    kind: ClassVar[str] = "layer"
    leaves: ClassVar[tuple[str, ...]] = ("thickness", "force", "angle", *WIDTHS)
    keys: ClassVar[tuple[str, ...]] = ("thickness", "base", "force", "angle", *WIDTHS)
    has_base: ClassVar[bool] = True

    thickness: jax.Array = 1.0
    base: str = dataclasses.field(default="no-slip", metadata=dict(static=True))
    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None

    def __post_init__(self):  # a static field: safe to check when JAX rebuilds the pytree
        if self.base not in BASES:
            raise ValueError(f"unknown base {self.base!r}: choose one of {BASES}")

    @property
    def depth_limit(self):
        """The deepest admissible depth: the base, y = thickness."""
        return self.thickness


SCENES = {cls.kind: cls for cls in (HalfPlane, Layer)}


def check_scene(scene, where: str = "scene"):
    """``scene`` validated (:meth:`Scene.validate`); TypeError if it is not a HalfPlane or Layer."""
    if not isinstance(scene, Scene):
        raise TypeError(f"{where} must be fabricfit.HalfPlane or fabricfit.Layer, got {type(scene).__name__}")
    return scene.validate(where)


def scene_from_dict(d, where: str = "scene"):
    """A HalfPlane or Layer from its dictionary (a sidecar's scene object, :meth:`Scene.to_dict`),
    checked strictly: unknown or misspelled keys, wrong types and the rules of :meth:`Scene.validate`
    raise a one-line ValueError that starts with ``where``. Leaves are Python floats."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: must be an object, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in SCENES:
        raise ValueError(f"{where}: unknown type {kind!r}: choose 'layer' or 'halfplane'")
    cls = SCENES[kind]
    allowed = ("type", *cls.keys)
    for k in d:
        if k in allowed:
            continue
        if not cls.has_base and k in ("thickness", "base"):
            if d[k] is None:
                continue
            raise ValueError(f"{where}: a halfplane has no {k} (got {d[k]!r}); use type 'layer'")
        raise ValueError(f"{where}: unknown key {k!r} (allowed: {', '.join(allowed)})")
    kw = dict(
        force=finite_number(where, "force", d.get("force", 1.0)),
        angle=finite_number(where, "angle", d.get("angle", 0.0)),
    )
    for k in WIDTHS:
        kw[k] = finite_number(where, k, d.get(k), optional=True)
    if cls.has_base:
        if "thickness" not in d:
            raise ValueError(f"{where}: a layer needs 'thickness'")
        kw["thickness"] = finite_number(where, "thickness", d["thickness"])
        if "base" not in d:
            raise ValueError(f"{where}: a layer needs 'base' ({' or '.join(BASES)})")
        if d["base"] not in BASES:
            raise ValueError(f"{where}: unknown base {d['base']!r}: choose one of {', '.join(BASES)}")
        kw["base"] = d["base"]
    for k, v in kw.items():
        problem = "" if v is None or k == "base" else leaf_problem(k, np.asarray(v))
        if problem:
            raise ValueError(f"{where}: {k} {problem}, got {v!r}")
    return cls(**kw)


def normalise_scene(scene, where: str = "scene"):
    """The scene rebuilt from its dictionary: scalar Python-float leaves, validated (datasets store this)."""
    if not isinstance(scene, Scene):
        raise ValueError(f"{where} must be a fabricfit HalfPlane or Layer, got {type(scene).__name__}")
    return scene_from_dict(scene.to_dict(), where)
