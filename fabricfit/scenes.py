"""Scenes: what bounds the packing and where the force acts; the protocol every scene kind answers.

A scene kind is one class: a frozen dataclass and a JAX pytree (numeric fields are leaves, traced under jit; a
base is a traced index too, :class:`BaseValue`: one compiled program serves every base), which answers every
question the pipeline asks of it (:class:`Scene`): its
stress at scattered points and on a grid for a fabric at its own :class:`Resolution`, the resolution a
requested accuracy needs and how to refine it, its depth limit and which points lie inside it, which fabrics
and families it accepts, its dictionary (sidecar) form, its command-line flags, its description in words and
its advice when the data leave a direction undetermined. Subclassing registers a kind (:data:`SCENES`, by
``kind``), so :func:`scene_from_dict`, the sidecar format and ``fabricfit fit --scene`` know every kind without
a list to edit. The kinds live beside their physics: ``HalfPlane`` (:mod:`fabricfit.response.halfplane`),
``Layer`` (:mod:`fabricfit.response.layer`) and ``Box`` (:mod:`fabricfit.response.box`).

Bases are values (:class:`Base`: ``NoSlip()``, ``Frictionless()``, registered by name in :data:`BASES`) that
supply their own boundary rows to the layer solvers; ``Layer(base="no-slip")`` takes the name too and holds it as
a :class:`BaseValue` (the base's index, a pytree leaf), whose :meth:`~BaseValue.select` picks the base's rows.

A half-plane's, layer's or box's ``surface`` (default 0, a traced leaf) moves the continuum's free surface, where the
force acts, that far above the data's depth origin: the model is the unmoved scene's field at depth + surface in a
scene of thickness + surface (its base stays put), :meth:`Scene.surfaced`, which every evaluation, mask and
resolution method sees once (a grain network whose surface row is bonded in-row: ~0.3 grain diameters).

Coordinates: x horizontal, y vertical **pointing down** into the packing (depth). The force P acts on the
surface at ``angle`` radians from the downward vertical (positive towards +x): f = P (sin angle, cos angle);
stresses are compression-positive. The force is positive and pushes into the packing (|angle| < pi/2).
Optional widths (``None`` = a point; a number > 0 = a window of that width; one rule for eager calls, sidecars
and the command line): ``load_width`` a spreads the force uniformly over a window of width a; ``sensor_width``
d reports the field averaged over [x - d/2, x + d/2], or with the weight of the scene's ``sensor_kernel`` (a
static choice among :data:`fabricfit.kernels.SHAPES`, default ``"box"``; d is then that kernel's width: a tent's
base, a gaussian's standard deviation, a Lucy kernel's support radius, a grain's radius for ``"disk"``, the average
over its area). A box and a tent are windows (Fourier factors sinc(k a/2), sinc(k d/2), sinc(k d/4)^2; averages by
exact antiderivatives); a gaussian and a Lucy kernel are exact Fourier factors in the spectral parts and mixtures of
exact box averages in the closed ones; a disk is a mixture of box chords at depth offsets in every route
(:func:`fabricfit.kernels.box_mixture`, :func:`disk_averaged`), with ``2 n_window`` nodes.

Longer than 400 lines: the protocol is documented where it is defined (each method says what a kind implements).
"""

from __future__ import annotations

import dataclasses
import functools
from collections.abc import Mapping
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .cache import KEY_PARTS, is_own
from .guards import finite_number, is_concrete, shown
from .kernels import MIXED, SHAPES, box_mixture

WIDTHS = ("load_width", "sensor_width")
#: how a point width is written: in Python, and in a dictionary (a sidecar: JSON's words)
POINT = {"python": "(use None for a point)", "json": "(use null, or omit the key, for a point)"}
SENSOR_KERNEL = "sensor_kernel"  # the static field naming the sensor's kernel (SHAPES), beside sensor_width
SENSOR_FLAG = {SENSOR_KERNEL: "the sensor's kernel (default box; --sensor-width is its width: a tent's base, a "
               "gaussian's standard deviation, a lucy kernel's support radius, a disk's radius)"}  # fmt: skip
SCENES: dict[str, type] = {}  # kind -> class, filled by subclassing Scene
#: a gaussian sensor wider than this fraction of the depth is averaged by the closed route to worse than ~1e-9
#: (its mixture of boxes: 1.8e-5 at a deviation of one depth, 3e-3 at 2.5; the spectral route is exact)
GAUSSIAN_DEPTH_RATIO = 0.5


class ResolutionWarning(UserWarning):
    """A solve was asked for a resolution its error model says is too coarse.

    A spectral part's nodes, or a wide sensor's mixture.
    """


BASES: dict[str, "Base"] = {}  # name -> base, filled by subclassing Base


def bases_key():
    """The registered bases as part of every stored program's key (:data:`fabricfit.cache.KEY_PARTS`): a layer's
    program selects among all of them; None when one is defined outside the package (its code cannot be keyed)."""
    items = tuple((n, type(b).__module__, type(b).__qualname__) for n, b in BASES.items())
    return None if any(not is_own(m) for _, m, _ in items) else items


KEY_PARTS.append(bases_key)


# ----------------------------------------------------------------------------- bases
class Base:
    """A rigid base under a layer: a value that supplies its boundary conditions to the layer solvers.

    To add one, subclass with ``name`` (its sidecar and command-line spelling), ``modal_rows`` (the two
    fields of :func:`fabricfit.response.modes.mode_fields` that vanish at the base: ``"pp"`` is k u_x, ``"qq"``
    k u_y, ``"p"`` sigma_xy), ``transfer_rows`` (the same two as indices of the transfer state (k u_x, k u_y,
    sigma_xy, sigma_yy)) and ``advice`` (rank, text: what would separate parameters these data leave
    undetermined; the highest rank among a fit's scenes is given)."""

    name: ClassVar[str]
    modal_rows: ClassVar[tuple[str, str]]
    transfer_rows: ClassVar[tuple[int, int]]
    advice: ClassVar[tuple[int, str]]

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        BASES[cls.name] = cls()

    def __eq__(self, other):  # a base equals its name, so scene.base == "no-slip" reads as before
        if isinstance(other, BaseValue):
            return other == self
        return type(self) is type(other) or (isinstance(other, str) and other == self.name)

    def __hash__(self):
        return hash(self.name)

    def __str__(self):
        return self.name

    def __repr__(self):
        return repr(self.name)


class NoSlip(Base):
    """u = 0 at the base: it holds the grains in place."""

    name = "no-slip"
    modal_rows = ("pp", "qq")
    transfer_rows = (0, 1)
    advice = (2, "fix one of these parameters, or add depths nearer the base (where the base's reflection "
                 "separates them)")  # fmt: skip


class Frictionless(Base):
    """u_y = 0 and sigma_xy = 0 at the base: the grains slide on it."""

    name = "frictionless"
    modal_rows = ("qq", "p")
    transfer_rows = (1, 2)
    advice = (1, "fix one of these parameters, or add data over a no-slip base (a frictionless base does not "
                 "separate them)")  # fmt: skip


def base_of(value, where: str = "base") -> Base:
    """The :class:`Base` named ``value`` (or ``value`` itself, or a concrete :class:`BaseValue`'s base); one-line
    ValueError for anything else."""
    if isinstance(value, Base):
        return value
    if isinstance(value, BaseValue):
        return value.named
    if isinstance(value, str) and value in BASES:
        return BASES[value]
    raise ValueError(f"{where}: unknown base {shown(value)}: choose one of {', '.join(BASES)}")


@jax.tree_util.register_pytree_node_class
class BaseValue:
    """A scene's base as a pytree value: ``code``, the index of a registered :class:`Base` in :data:`BASES` (a float
    leaf: traced under jit, so one compiled program serves every base; its derivative is zero, so ``jax.grad`` over a
    scene works), and the number of bases registered (static: a base registered later compiles anew). Concrete, it
    answers as its base does (``name``, ``advice``, ``==`` with a base or its name, ``str``); :meth:`select` picks
    the base's entry of per-base options, traced or not."""

    def __init__(self, code, n_bases: int | None = None):
        self.code = code
        self.n_bases = len(BASES) if n_bases is None else n_bases

    @classmethod
    def of(cls, value, where: str = "base") -> "BaseValue":
        """The value of a base, its name, or a BaseValue (returned as it is: JAX rebuilds scenes with any leaf)."""
        if isinstance(value, BaseValue):
            return value
        base = base_of(value, where)
        return cls(np.float64(list(BASES).index(base.name)))  # a float leaf: scenes stay differentiable

    def tree_flatten(self):
        return (self.code,), self.n_bases

    @classmethod
    def tree_unflatten(cls, n_bases, children):
        return cls(children[0], n_bases)

    @property
    def named(self) -> Base:
        """The :class:`Base` (a concrete value only)."""
        i = float(np.asarray(self.code))
        if i != round(i) or not 0 <= i < len(BASES):
            raise ValueError(f"base: {i:g} is not the index of a registered base (0 .. {len(BASES) - 1})")
        return list(BASES.values())[int(i)]

    def select(self, options):
        """``options[i]`` for this base's index i: ``options`` one pytree per registered base, in :data:`BASES`'s
        order (a Python pick when concrete, a gather when traced)."""
        if is_concrete(self.code):
            return options[list(BASES.values()).index(self.named)]
        i = jnp.round(jnp.asarray(self.code)).astype(jnp.int32)
        return jax.tree_util.tree_map(lambda *o: jnp.stack([jnp.asarray(v) for v in o])[i], *options)

    def __getattr__(self, attr):  # name, advice, modal_rows ...: the concrete base's own
        if attr.startswith("__") or attr in ("code", "n_bases"):
            raise AttributeError(attr)
        return getattr(self.named, attr)

    def __eq__(self, other):
        if isinstance(other, str):
            return self.named == other
        if isinstance(other, (Base, BaseValue)):
            return self.named == base_of(other)
        return NotImplemented

    def __hash__(self):
        return hash(self.named)

    def __str__(self):
        return str(self.named)

    def __repr__(self):
        return repr(self.named)


# ----------------------------------------------------------------------------- resolution
@functools.partial(jax.tree_util.register_dataclass, data_fields=["tail"], meta_fields=["n_k", "tier"])
@dataclasses.dataclass(frozen=True)
class Resolution:
    """How finely a scene's spectral part is resolved: ``n_k`` nodes (wavenumbers, or a box's modes; 0: the
    scene has no spectral part), ``tail`` (decay lengths of the slowest mode the quadrature reaches; traced)
    and ``tier`` (a static bucket of the tail, set by the scene: what the compiled program depends on). Opaque
    to every stage but its scene: the inverse, planning, sampling and sensitivity code pass it along."""

    n_k: int = 0
    tail: float = 0.0
    tier: float | None = None

    def to_dict(self) -> dict:
        """``{"n_k": ..., "tail": ...}`` (a FitResult's ``resolution``)."""
        return {"n_k": int(self.n_k), "tail": float(self.tail)}

    @property
    def key(self) -> tuple:
        """What distinguishes two resolutions for a compiled program: (n_k, tier)."""
        return (int(self.n_k), self.tier)


# ----------------------------------------------------------------------------- a moved surface
#: the methods a kind overrides that take depths, and where (the positional index after self): each is wrapped
#: (:func:`on_surfaced`) when a kind defines it, so it sees the kind's surfaced scene and depths
SURFACED = {"resolution": 2, "fit_resolution": 2, "check_resolution": 2, "refine": 3}


def on_surfaced(method, at: int):
    """``method`` of a scene evaluated on :meth:`Scene.surfaced` (its ``depth`` argument, at position ``at`` or
    by keyword, measured from the continuum's free surface). Idempotent: a surfaced scene returns itself."""

    @functools.wraps(method)
    def surfaced(self, *args, **kw):
        if "depth" in kw:
            scene, kw["depth"] = self.surfaced(kw["depth"])
        else:
            scene, depth = self.surfaced(args[at])
            args = (*args[:at], depth, *args[at + 1 :])
        return method(scene, *args, **kw)

    return surfaced


# ----------------------------------------------------------------------------- leaf rules
def _as_dtype(v, dtype):
    """``jnp.asarray(v, dtype=dtype)``, for a concrete value without a JAX program (jnp.asarray compiles one per
    shape and dtype in every process): NumPy's conversion, then a transfer."""
    if isinstance(v, jax.core.Tracer) or (isinstance(v, jax.Array) and v.dtype == dtype):
        return jnp.asarray(v, dtype=dtype)
    return jax.device_put(np.asarray(v, dtype=dtype))


def leaf_problem(name: str, a) -> str:
    """What is wrong with the values ``a`` of scene leaf ``name`` ("" if nothing): the one rule set for
    the leaves every scene shares (a kind adds its own in :meth:`Scene.leaf_rule`)."""
    if not np.all(np.isfinite(a)):
        return "must be finite"
    if name in WIDTHS and np.any(a <= 0):
        return f"must be > 0 {POINT['python']}"
    if name == "force" and np.any(a <= 0):
        return "must be > 0 (the force pushes into the packing; its direction is the angle)"
    if name == "angle" and np.any(np.abs(a) >= np.pi / 2):
        return "must lie in (-pi/2, pi/2) radians from the downward vertical, so the force pushes into the packing"
    return ""


class Scene:
    """The protocol of a scene kind (a mix-in of frozen, registered pytree dataclasses).

    To add a kind, subclass with the class attributes

    * ``kind``: its name in sidecars (``"type"``) and on the command line (``--scene``);
    * ``leaves``: its numeric fields (traced); ``keys``: its dictionary keys in order; ``required``: the keys a
      dictionary must give; ``flags``: field -> help text of its command-line flags; ``choices``: field -> the
      registry of a named field's values (its flag takes those names; on the command line it defaults
      to the field's default, in a dictionary it is required when listed in ``required``);
    * ``routes``: the half-plane routes it takes (``method=``; the first is the default);
    * ``default_family``: the family a fit of its data uses unless told (the one such data can determine: a
      half-plane's sigma_yy does not separate kb3 from r, a base's reflection does);

    and implement :meth:`stress_grid`, :meth:`stress_points` and :attr:`depth_limit`; override the rest where
    the kind differs: :meth:`resolution` (and :meth:`fit_resolution`, :meth:`resolution_for`,
    :meth:`check_resolution`, :meth:`refine`, :meth:`coarser`) for a spectral part; :meth:`inside`,
    :meth:`at_load`, :meth:`check_points`, :meth:`offset` and :meth:`offset_note` for lateral bounds and a load
    elsewhere than x = 0; :meth:`check_fabric` and :meth:`check_family` for fabrics it cannot take;
    :meth:`leaf_rule` and :meth:`relation_problem` for its own fields; :meth:`route_for`, :meth:`noun`,
    :meth:`undetermined_advice`. A kind with a ``surface`` leaf (a moved free surface) implements its methods for
    the surface at depth 0: :func:`fabricfit.stress` and the fit evaluate it on :meth:`surfaced`, and the
    resolution methods a kind defines (:data:`SURFACED`) are wrapped to see the surfaced scene and depths.
    A kind is a frozen dataclass registered as a pytree
    (``jax.tree_util.register_dataclass``: numeric fields leaves, a base a :class:`BaseValue` leaf, other named
    choices ``metadata=dict(static=True)``);
    subclassing registers it in :data:`SCENES`. No code outside a scene's own asks which kind it holds.
    """

    kind: ClassVar[str]
    leaves: ClassVar[tuple[str, ...]]
    keys: ClassVar[tuple[str, ...]]
    required: ClassVar[tuple[str, ...]] = ()
    flags: ClassVar[dict] = {}
    choices: ClassVar[dict] = {}  # field -> the registry of its named values (e.g. "base": BASES)
    routes: ClassVar[tuple[str, ...]] = ("closed",)
    default_family: ClassVar[str] = "incompressible-orthotropic"  # the family its data can determine

    def __init_subclass__(cls, **kw):
        super().__init_subclass__(**kw)
        if "kind" in cls.__dict__:
            SCENES[cls.kind] = cls
        for name, at in SURFACED.items():  # a kind's resolution methods see its surfaced scene and depths
            if name in cls.__dict__:
                setattr(cls, name, on_surfaced(cls.__dict__[name], at))

    # ------------------------------------------------------------------ what every scene shares
    def surfaced(self, depth):
        """(scene, depth + surface): the equivalent scene whose free surface is the depth origin (``surface`` 0, a
        layer's or box's ``thickness`` + ``surface``: its base stays put; a box's width and load_x unchanged) and
        the depths measured from that surface (traced or not). A scene without a ``surface`` field, or one already
        surfaced, returns itself and ``depth`` (so the shift is applied once on every path: :func:`fabricfit.stress`
        and the fit's points, the masks and every resolution method, :data:`SURFACED`); so does a concrete surface
        0, whatever ``depth`` is (None where a method ignores it, a list, an array of any dtype)."""
        if not self.surface_moved():
            return self, depth
        s = self.surface
        moved = {"thickness": self.thickness + s} if "thickness" in self.leaves else {}
        if depth is not None:
            depth = (depth if isinstance(depth, (jax.Array, np.ndarray)) else np.asarray(depth, dtype=float)) + s
        return dataclasses.replace(self, surface=0.0, **moved), depth

    def surface_moved(self) -> bool:
        """Whether the scene has a ``surface`` leaf that is traced or not 0 (what :meth:`surfaced` shifts)."""
        s = getattr(self, "surface", None) if "surface" in self.leaves else None
        return s is not None and (not is_concrete(s) or bool(np.any(np.asarray(s))))

    def check_surface(self, depth, loc) -> None:
        """One-line ValueError for a depth (``loc(i)`` names point i) at or above the continuum's free surface
        when it is moved (``surface`` != 0): every depth + surface must be > 0."""
        if not self.surface_moved() or not is_concrete(self.surface):
            return
        s = float(np.min(self.surface))  # a batch of scenes: the lowest surface
        depth = np.asarray(depth, dtype=float).reshape(-1)
        bad = depth + s <= 0
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{loc(i)}: depth {depth[i]:.10g} lies at or above the continuum's free surface (surface "
                             f"{s:.10g} above the depth origin): depth + surface must be > 0")  # fmt: skip

    def force_vector(self):
        """f = P (sin angle, cos angle) in (x, y), y down."""
        return self.force * jnp.sin(self.angle), self.force * jnp.cos(self.angle)

    @property
    def widths(self) -> tuple:
        """The box windows that are set, in the order (load footprint, sensor): a box sensor is one, a tent of base
        d two of width d/2 (their convolution), a mixed sensor (gaussian, lucy, disk) none (:meth:`sensor_mixture`)."""
        out = () if self.load_width is None else (self.load_width,)
        d, shape = self.sensor_width, self.sensor_kernel
        if d is None or shape in MIXED:
            return out
        return out + ((d,) if shape == "box" else (0.5 * d, 0.5 * d))

    @property
    def windows(self) -> tuple:
        """The windows' Fourier factors as :func:`~fabricfit.response.quadrature.window_factor` takes them: the
        box windows (:attr:`widths`) and a gaussian or Lucy sensor as (shape, width); a disk has none (it is
        averaged over its area, :func:`disk_averaged`)."""
        d, shape = self.sensor_width, self.sensor_kernel
        return self.widths + (((shape, d),) if d is not None and shape in ("gaussian", "lucy") else ())

    @property
    def windowed(self) -> bool:
        """Whether a load footprint or a sensor is set (the point-load routes refuse them)."""
        return self.load_width is not None or self.sensor_width is not None

    def sensor_mixture(self, n: int):
        """None, or (weights, widths, depth offsets) of a gaussian, Lucy or disk sensor as an n-point mixture of
        boxes (:func:`fabricfit.kernels.box_mixture`, scaled by the traced ``sensor_width``)."""
        if self.sensor_width is None or self.sensor_kernel not in MIXED:
            return None
        w, a, b = box_mixture(self.sensor_kernel, n)
        d = jnp.asarray(self.sensor_width)
        return tuple(jnp.asarray(v, d.dtype) * f for v, f in ((w, 1.0), (a, d), (b, d)))  # float32 stays float32

    def to_dict(self) -> dict:
        """{"type": ..., field: value} with Python floats (None for a point width, a base by its name); JSON-ready.
        One-line ValueError for a leaf that is not a scalar (a batch of scenes has no dictionary)."""
        out = {"type": self.kind}
        for name in self.keys:
            v = getattr(self, name)
            if isinstance(v, (Base, BaseValue)):
                v = v.name
            elif isinstance(v, str):
                pass
            elif v is not None:
                a = np.asarray(v)
                if a.shape != ():
                    raise ValueError(f"scene: {name} must be a scalar, got shape {a.shape}")
                v = float(a)
                if name == "surface" and v == 0:
                    continue  # the default: sidecars without a moved surface stay as they were
            out[name] = v
        return out

    @classmethod
    def from_dict(cls, d: Mapping, where: str = "scene"):
        """The scene of dictionary ``d`` (its ``"type"`` chosen), checked strictly (see :func:`scene_from_dict`)."""
        allowed = ("type", *cls.keys)
        for k in d:
            if k in allowed:
                continue
            others = [kind for kind, c in SCENES.items() if k in c.keys and c is not cls]
            if others and d[k] is None:
                continue  # a null field of another kind (a sidecar that lists every key) is no field
            if others:
                alt = " or ".join(f"'{o}'" for o in others)
                foreign = [
                    j for j in d if j not in allowed and d[j] is not None and any(j in c.keys for c in SCENES.values())
                ]
                drop = " and ".join(foreign)
                raise ValueError(
                    f"{where}: a {cls.kind} has no {k} (got {shown(d[k])}); use type {alt}, or drop {drop} for a "
                    f"{cls.kind}"
                )
            raise ValueError(f"{where}: unknown key {k!r} (allowed: {', '.join(allowed)})")
        for k in cls.required:
            if k not in d:
                raise ValueError(f"{where}: a {cls.kind} needs {k!r}")
        defaults = {f.name: f.default for f in dataclasses.fields(cls)}
        kw = {}
        for k in cls.keys:
            v = d.get(k, defaults[k])
            if k == "base":
                kw[k] = base_of(v, where)
                continue
            if k == SENSOR_KERNEL:
                if v not in SHAPES:
                    raise ValueError(f"{where}: {k} must be one of {', '.join(SHAPES)}, got {v!r}")
                kw[k] = v
                continue
            if v is None and isinstance(defaults[k], (int, float)):  # null for a key with a numeric default
                raise ValueError(f"{where}: {k} must be a number, got null (leave the key out for {defaults[k]:g})")
            kw[k] = finite_number(where, k, v, optional=defaults[k] is None)
            problem = "" if kw[k] is None else cls.leaf_rule(k, np.asarray(kw[k]))
            if problem:
                raise ValueError(f"{where}: {k} {problem.replace(POINT['python'], POINT['json'])}, got {v!r}")
        if kw.get(SENSOR_KERNEL, "box") != "box" and kw.get("sensor_width") is None:
            raise ValueError(f"{where}: a {kw[SENSOR_KERNEL]} sensor needs its sensor_width")
        out = cls(**kw)
        problem = out.relation_problem()
        if problem:
            raise ValueError(f"{where}: {problem}")
        return out

    @classmethod
    def leaf_rule(cls, name: str, a) -> str:
        """What is wrong with the values of leaf ``name`` ("" if nothing): :func:`leaf_problem`; a kind adds its own."""
        return leaf_problem(name, a)

    def relation_problem(self) -> str:
        """What is wrong between leaves (e.g. a load outside a box's walls), for concrete leaves ("" if nothing)."""
        return ""

    def validate(self, where: str = "scene"):
        """Check the concrete leaves (eager calls only) by :meth:`leaf_rule` and :meth:`relation_problem`, and the
        sensor's kernel. Returns the scene; a one-line ValueError names the field otherwise."""
        if self.sensor_kernel not in SHAPES:
            raise ValueError(f"{where}.sensor_kernel must be one of {', '.join(SHAPES)}, got {self.sensor_kernel!r}")
        if self.sensor_kernel != "box" and self.sensor_width is None:
            raise ValueError(f"{where}: a {self.sensor_kernel} sensor needs its sensor_width")
        optional = {f.name for f in dataclasses.fields(self) if f.default is None}  # the widths
        for name in self.leaves:
            v = getattr(self, name)
            if isinstance(v, (str, bytes, bool, np.bool_)) or (v is None and name not in optional):
                raise ValueError(f"{where}.{name} must be a number, got {v!r}")  # not converted later
            if v is not None and is_concrete(v):
                a = np.asarray(v, dtype=float)
                problem = self.leaf_rule(name, a)
                if problem:
                    raise ValueError(f"{where}.{name} {problem}, got {a.ravel()[:3].tolist()}")
        if is_concrete(self) and all(np.ndim(v) == 0 for v in jax.tree_util.tree_leaves(self)):
            problem = self.relation_problem()
            if problem:
                raise ValueError(f"{where}: {problem}")
        return self

    def with_dtype(self, dtype):
        """The scene with every numeric leaf an array of ``dtype``."""
        return jax.tree_util.tree_map(lambda v: _as_dtype(v, dtype), self)

    # ------------------------------------------------------------------ geometry
    @property
    def depth_limit(self):  # pragma: no cover - abstract
        """The deepest admissible depth (inf for a half-plane)."""
        raise NotImplementedError

    def inside(self, x, y):
        """Which points (x, y) (broadcast) lie in the scene: 0 <= y <= depth_limit."""
        return (y >= 0) & (y <= self.depth_limit)

    def at_load(self, x, y):
        """Which points are the point force itself (its stress is infinite): x = 0 on the surface."""
        return (x == 0) & (y == 0)

    def offset(self, points, x0):
        """(scene, points) with the load moved by ``x0`` relative to the sensors (a fit's offset nuisance): the
        sensors shifted by -x0, the scene as it is, unless the scene has fixed lateral bounds."""
        return self, points._replace(x=points.x - x0)

    def offset_note(self, x0: float) -> str:
        """What a fit's report should say about a fitted offset ``x0`` (the load moved by it, :meth:`offset`), or
        "" (nothing: the default)."""
        return ""

    def check_sensor(self, depth, loc, route: str = "closed") -> None:
        """Every depth below a moved surface (:meth:`check_surface`); a disk sensor must lie a radius inside the
        packing (one-line ValueError, ``loc(i)`` naming point i: its average is over the grain's area); a gaussian
        wider than :data:`GAUSSIAN_DEPTH_RATIO` of a depth (from the continuum's surface) warns
        (``ResolutionWarning``) on the closed ``route`` (a fit's), whose mixture of boxes is then inexact."""
        self.check_surface(depth, loc)
        d = self.sensor_width
        if (
            d is None
            or not is_concrete(d, getattr(self, "surface", 0.0))
            or self.sensor_kernel not in ("disk", "gaussian")
        ):
            return
        depth = np.asarray(depth, dtype=float).reshape(-1)
        scene, below = self.surfaced(depth)  # depths from the continuum's surface
        r, h = float(np.max(d)), float(np.min(np.asarray(scene.depth_limit)))
        below = np.asarray(below, dtype=float)
        if self.sensor_kernel == "disk":
            bad = (below < r) | (below > h - r)
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{loc(i)}: a disk sensor of radius {r:.10g} at depth {depth[i]:.10g} leaves the "
                                 "packing (its centre must lie a radius inside it)")  # fmt: skip
        elif route != "spectral" and r > GAUSSIAN_DEPTH_RATIO * float(below[below > 0].min(initial=np.inf)):
            import warnings

            warnings.warn(f"a gaussian sensor of deviation {r:.4g} wider than half the shallowest depth is averaged by "
                          "the closed route's mixture of boxes to ~1e-5 (deviation = depth) .. 1e-2 (2.5 depths): use "
                          "method='spectral' (its exact Fourier factor) or narrower sensors", ResolutionWarning,
                          stacklevel=3)  # fmt: skip

    def check_points(self, depth, x, loc, scene_src: str = "") -> None:
        """One-line ValueError for a measured point outside the scene (``loc(i)`` names point i)."""
        self.check_sensor(depth, lambda i: f"{loc(i)}: column depth")
        h = float(np.min(np.asarray(self.depth_limit)))
        bad = depth > h
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(
                f"{loc(i)}: column depth: {depth[i]:.10g} lies below the {self.kind}'s base (thickness {h:.10g}"
                f"{scene_src})"
            )

    # ------------------------------------------------------------------ fabrics
    def check_fabric(self, fabric, where: str = "fabric") -> None:
        """One-line ValueError for a (concrete) fabric the scene's solver cannot take: none by default."""

    def check_family(self, family) -> None:
        """One-line ValueError for a fit family whose fabrics the scene cannot take: none by default."""

    # ------------------------------------------------------------------ physics
    def route_for(self, family) -> str:
        """The cheapest exact route for every fabric of ``family`` (a fit's choice; default the first route)."""
        return self.routes[0]

    def kernel_form(self, route: str):
        """(scene, route, single): what the fit's one program per scene kind
        (:func:`~fabricfit.inverse.kernel.moment_response`) evaluates for this scene and the family's ``route``,
        and whether that program is a single one (every tangent bucket at the widest, the offset derivative always:
        for a response cheap enough that one program for every family and nuisance costs less than a compile).
        Default: the scene and route as they are, tangents in buckets, the offset derivative only when fitted."""
        return self, route, False

    def stress_grid(self, fabric, x, depth, resolution, method, n_theta, n_window):  # pragma: no cover - abstract
        """The stress on a grid (traced and unchecked: :func:`fabricfit.stress` validates, masks and jits).

        Parameters
        ----------
        fabric : Fabric
            The moments (leaves may be traced).
        x, depth : array (nx,), (nd,)
            The grid's positions and depths.
        resolution : Resolution
            This scene's own (:meth:`resolution`; ``Resolution()`` for a scene without a spectral part).
        method : str
            One of :attr:`routes`.
        n_theta, n_window : int
            The radial route's trapezoid nodes; Gauss-Legendre nodes of narrow windows.

        Returns
        -------
        tuple of 3 arrays (nd, nx)
            (sigma_xx, sigma_yy, sigma_xy), compression positive.
        """
        raise NotImplementedError

    def stress_points(self, fabric, points, resolution, method, n_theta, n_window):  # pragma: no cover - abstract
        """The stress at scattered points, as :meth:`stress_grid` (traced, unchecked).

        Parameters
        ----------
        points : fabricfit.response.Points
            The sorted distinct depths (D,), x (N,) and each point's depth index (N,).

        Returns
        -------
        tuple of 3 arrays (N,)
            (sigma_xx, sigma_yy, sigma_xy), compression positive; memory should grow with N, not N x D.
        """
        raise NotImplementedError

    # ------------------------------------------------------------------ resolution
    def resolution(self, fabric, x, depth, rtol: float, method: str | None = None) -> Resolution:
        """The resolution an error model says reaches ``rtol`` (concrete inputs only).

        Parameters
        ----------
        fabric : Fabric
            One fabric, or a batch (leading axis on the moments): the finest any of them needs.
        x, depth : array
            Where the field is wanted.
        rtol : float
            Relative to the profile's maximum, in (0, 1).
        method : str, optional
            The route (a half-plane's spectral route has a resolution, its closed forms none).

        Returns
        -------
        Resolution
            ``Resolution()`` (n_k = 0) for a scene without a spectral part.
        """
        return Resolution()

    def fit_resolution(self, fabric, x, depth, rtol: float) -> Resolution:
        """The resolution a fit starts from (at the neutral fabric): :meth:`resolution` by default; a kind may
        floor it (the optima are refined by :meth:`refine`)."""
        return self.resolution(fabric, x, depth, rtol)

    def check_resolution(self, fabric, x, depth, resolution: Resolution, method: str | None = None) -> None:
        """Warn (``ResolutionWarning``) when ``resolution`` is coarser than the error model needs: nothing to check."""

    def refine(self, resolution: Resolution, fabrics, x, depth, rtol: float) -> Resolution:
        """``resolution``, or a finer one if one of ``fabrics`` (a Fabric with a batch axis: a fit's optima) needs it
        for ``rtol``."""
        return resolution

    def coarser(self, resolution: Resolution) -> list[Resolution]:
        """Coarser resolutions a sampler may try, fewest nodes first (none without a spectral part)."""
        return []

    def resolution_for(self, n_k: int, tail, method: str | None = None) -> Resolution:
        """The :class:`Resolution` of explicit ``n_k`` and ``tail`` (a user's or a FitResult's; ``tail`` may be
        traced) for route ``method``: none for a scene without a spectral part (any values may be passed)."""
        return Resolution()

    # ------------------------------------------------------------------ words
    def noun(self) -> str:
        """The scene's kind and size in a few words ("half-plane", "layer h = 14.1 (no-slip)")."""
        return self.kind

    def describe(self, short: bool = False) -> str:
        """The scene in words: its :meth:`noun`, the force angle (always, or when not 0 if ``short``) and widths."""
        d = self.to_dict()
        out = self.noun()
        if not short or d.get("angle"):
            out += f", {'force at ' if short else 'angle '}{d['angle']:.3g}{' rad' if short else ''}"
        if not short:
            for k, word in (("load_width", "load"), ("sensor_width", "sensor")):
                if d.get(k) is not None:
                    kernel = d.get(SENSOR_KERNEL, "box") if k == "sensor_width" else "box"
                    out += f", {word} {'' if kernel == 'box' else kernel + ' '}{d[k]:.3g}"
        if d.get("surface"):
            out += f", surface {d['surface']:.3g} above the depth origin"
        return out

    def undetermined_advice(self) -> tuple[int, str]:
        """(rank, text): what would determine the parameters these data leave undetermined (the highest rank
        among a fit's scenes is given)."""
        return (0, "fix one of these parameters, or add finite-depth data over a no-slip base (half-plane "
                   "profiles do not separate them at any force angle)")  # fmt: skip


def disk_averaged(method):
    """A kind's :meth:`~Scene.stress_grid` or :meth:`~Scene.stress_points` averaged over a disk sensor's area: the
    mixture of box chords of :func:`fabricfit.kernels.box_mixture` at depth offsets, with ``2 n_window`` nodes,
    vmapped (one program). Other sensors pass through."""

    @functools.wraps(method)
    def averaged(self, fabric, *args):
        if self.sensor_kernel != "disk" or self.sensor_width is None:
            return method(self, fabric, *args)
        weights, widths, offsets = self.sensor_mixture(2 * args[-1])
        chords = dataclasses.replace(self, sensor_kernel="box")

        def chord(width, dy):
            where = (args[0]._replace(depths=args[0].depths + dy),) if len(args) == 5 else (args[0], args[1] + dy)
            out = method(dataclasses.replace(chords, sensor_width=width), fabric, *where, *args[len(where) :])
            return jnp.stack(out)

        return tuple(jnp.tensordot(weights, jax.vmap(chord)(widths, offsets), axes=1))

    return averaged


def check_scene(scene, where: str = "scene"):
    """``scene`` validated (:meth:`Scene.validate`); TypeError if it is not a scene."""
    if not isinstance(scene, Scene):
        raise TypeError(f"{where} must be a fabricfit scene ({kinds_in_words()}), got {type(scene).__name__}")
    return scene.validate(where)


def kinds_in_words() -> str:
    """The registered scene classes, for messages: "fabricfit.HalfPlane, fabricfit.Layer or fabricfit.Box"."""
    names = [f"fabricfit.{c.__name__}" for c in SCENES.values()]
    return ", ".join(names[:-1]) + (" or " if len(names) > 1 else "") + names[-1]


def scene_from_dict(d, where: str = "scene"):
    """A scene from its dictionary (a sidecar's scene object, :meth:`Scene.to_dict`), checked strictly:
    unknown or misspelled keys, wrong types and the rules of :meth:`Scene.validate` raise a one-line
    ValueError that starts with ``where``. Leaves are Python floats."""
    if not isinstance(d, Mapping):
        raise ValueError(f"{where}: must be an object, got {type(d).__name__}")
    kind = d.get("type")
    if kind not in SCENES:
        names = [repr(k) for k in SCENES]
        raise ValueError(f"{where}: unknown type {kind!r}: choose {', '.join(names[:-1])} or {names[-1]}")
    return SCENES[kind].from_dict(d, where)


def normalise_scene(scene, where: str = "scene"):
    """The scene rebuilt from its dictionary: scalar Python-float leaves, validated (datasets store this)."""
    if not isinstance(scene, Scene):
        raise ValueError(f"{where} must be a fabricfit scene ({kinds_in_words()}), got {type(scene).__name__}")
    return scene_from_dict(scene.validate(where).to_dict(), where)  # validated first: a Python scene's words
