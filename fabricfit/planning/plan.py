"""Experiment design: the experiment whose data would determine the fabric best (D-optimal).

:func:`design` maximises log det of the Fisher information of the chosen parameters
(:mod:`fabricfit.planning.information`) over n depths in a range (continuously, by gradient through the model) and
over scenes and sensor grids (by enumeration). Its :class:`Design` carries the predicted standard errors (sqrt diag
F^-1: what a fit of such data reports), the same for evenly spaced depths, and :meth:`Design.simulate` makes noisy
virtual data of it. Scenes that differ only in their numeric leaves (thickness, angle, widths) share one program.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric, check_fabric
from ..fabric import family as family_of
from ..inverse.api import default_family
from ..inverse.measurements import Measurements
from ..inverse.model import build_model
from ..inverse.params import DEFAULT_NUISANCES
from ..inverse.result import FitResult
from ..io import Profiles
from ..response import COMPONENTS, component_of, stress
from ..scenes import Resolution, Scene, kinds_in_words, scene_from_dict
from .information import (
    ascend,
    coordinates_of,
    exchange,
    exchange_starts,
    given_information,
    information_of,
    information_table,
    log_det_numpy,
    table_grid,
)

NOISE = (0.03, 2e-4)  # (relative, floor) of the bundled examples (scripts/make_example_data.py)


@dataclasses.dataclass(frozen=True)
class Design:
    """The chosen experiment and what it is predicted to determine (:func:`design`).

    Attributes
    ----------
    scene, depths, x : Scene, numpy.ndarray, numpy.ndarray
        The experiment: its scene, its depths and the sensor positions of every profile.
    family, parameters, names : str, tuple of str, tuple of str
        The family; the parameters whose information was maximised; every model parameter (family's, nuisances).
    prior, fixed, nuisances, noise : dict, dict, tuple of str, (float, float)
        The prior's free family values, the fixed ones, the (marginalised) nuisances, the noise (relative, floor).
    log_det : float
        The log det of the information of ``parameters``.
    errors, covariance : dict, numpy.ndarray
        The predicted standard errors of every parameter of ``names`` (sqrt diag F^-1), and their covariance F^-1.
    naive : dict
        The ``depths``, ``log_det`` and ``errors`` of evenly spaced depths over the range, in the same scene.
    gain : float
        The factor by which the design's geometric-mean standard error of ``parameters`` is below ``naive``'s.
    candidates : list of dict
        Every discrete choice (scene, number of sensors ``n_x``) with its best depths, log det and errors, and the
        same for its evenly spaced depths (``naive_*``), best first.
    resolution, component : dict, str
        The ``n_k`` and ``tail`` it was computed (and simulates) at; the stress the sensors measure.
    """

    scene: Scene
    depths: np.ndarray
    x: np.ndarray
    family: str
    parameters: tuple[str, ...]
    names: tuple[str, ...]
    prior: dict
    fixed: dict
    nuisances: tuple[str, ...]
    noise: tuple[float, float]
    log_det: float
    errors: dict
    covariance: np.ndarray
    naive: dict
    gain: float
    candidates: list
    resolution: dict
    component: str = "sigma_yy"

    @property
    def fabric(self) -> Fabric:
        """The prior fabric the design was computed for."""
        return family_of(self.family).fabric({**self.fixed, **{k: jnp.asarray(v) for k, v in self.prior.items()}})

    def simulate(self, n_datasets: int | None = None, *, seed: int = 0, fabric: Fabric | None = None, depths=None):
        """Noisy virtual data of this experiment (``depths``: another set, e.g. ``naive["depths"]``): the model's
        measured component (sigma_yy, or the design's ``component``) of ``fabric`` (default the prior) plus Gaussian
        noise of the design's noise model, with that sigma_err; one :class:`~fabricfit.Profiles`, or a list of
        ``n_datasets`` (seeded numpy streams)."""
        depths = np.asarray(self.depths if depths is None else depths, dtype=float)
        fab = self.fabric if fabric is None else fabric
        res = dict(n_k=self.resolution["n_k"], tail=self.resolution["tail"])  # none for a scene without one
        full = stress(fab, self.scene, jnp.asarray(self.x), jnp.asarray(depths), **res)
        s = np.asarray(component_of(full, self.component))
        err = np.sqrt((self.noise[0] * s) ** 2 + self.noise[1] ** 2)
        rng = np.random.default_rng(seed)
        out = [
            Profiles.from_arrays(
                depths, self.x, s + err * rng.standard_normal(s.shape), err, scene=self.scene,
                fabric=fab, name=f"design-{seed}-{i}", meta={"generator": "fabricfit.Design.simulate", "seed": seed},
                component=self.component,
            )
            for i in range(1 if n_datasets is None else n_datasets)
        ]  # fmt: skip
        return out[0] if n_datasets is None else out

    def report(self) -> str:
        """The design in words: the experiment, the predicted errors, the comparison with even spacing."""
        fmt = lambda a: ", ".join(f"{v:.3g}" for v in a)  # noqa: E731
        lines = [
            "[[Design]]",
            f"    scene              = {scene_words(self.scene.to_dict())}",
            f"    depths             = {fmt(self.depths)}",
            f"    sensors            = {self.x.size} from {self.x.min():g} to {self.x.max():g}"
            + ("" if self.component == "sigma_yy" else f", measuring {self.component}"),
            f"    parameters         = {', '.join(self.parameters)} (log det of their information {self.log_det:.4g})",
            f"    noise              = sqrt(({self.noise[0]:g} sigma)^2 + {self.noise[1]:g}^2)",
            "[[Predicted standard errors]]  design | evenly spaced depths",
        ]
        lines += [f"    {n:<18} = {self.errors[n]:.3g} | {self.naive['errors'][n]:.3g}" for n in self.names]
        lines.append(
            f"    gain               = {self.gain:.3g} (geometric-mean error of the parameters, even / design)"
        )
        lines.append("[[Candidates]]  best first: log det, depths")
        lines += [
            f"    {scene_words(c['scene'])}, {c['n_x']} sensors: {c['log_det']:.4g} at {fmt(c['depths'])}"
            for c in self.candidates
        ]
        return "\n".join(lines)


def design(
    prior,
    candidates,
    *,
    n: int = 4,
    x=None,
    depth_range=(4.0, None),
    min_spacing: float = 1.0,
    parameters=None,
    family: str | None = None,
    fixed: dict | None = None,
    nuisances=DEFAULT_NUISANCES,
    noise=NOISE,
    given: FitResult | None = None,
    starts: int = 8,
    steps: int = 150,
    learning_rate: float = 0.05,
    seed: int = 0,
    model_rtol: float = 1e-8,
    component: str = "sigma_yy",
) -> Design:
    """The D-optimal experiment among ``candidates`` for the ``prior`` fabric: its depths, sensors and scene.

    The depths: a coordinate exchange on a table of 48 depths from ``starts`` starts (the evenly spaced design first,
    then seeded random ones), then ``steps`` Adam steps through the model from the best. Lengths are in the data's
    unit (grain diameters in the bundled data).

    Parameters
    ----------
    prior : Fabric, dict or FitResult
        A :class:`~fabricfit.Fabric` of the family, a dict of its parameter values, or a FitResult's values.
    candidates : Scene or list of Scene
        The scenes to choose among.
    n, depth_range, min_spacing : int, (float, float or None), float
        ``n`` depths in ``depth_range`` = (lo, hi) at least ``min_spacing`` apart (a layer's hi is at most its
        thickness less ``min_spacing``; None: that; a half-plane needs a finite hi).
    x : array_like or list of array_like, optional
        Sensor positions of every profile (one array, or a list of arrays to choose among); default 41, 1 apart.
    parameters, family : str or tuple of str, str, optional
        Whose information is maximised (default the free family parameters; nuisances are marginalised), and the
        family (default the prior fit's, else :func:`~fabricfit.fit`'s).
    fixed, nuisances : dict, tuple of str
        Family parameters held at given values, and the nuisances, as in :func:`~fabricfit.fit`.
    noise : (float, float)
        (relative, floor) of sigma_err, the relative part of the measured component's own values.
    given : FitResult, optional
        A fit already made, whose information (its family-parameter covariance) is added.
    starts, steps, learning_rate, seed : int, int, float, int
        The exchange's starts, the Adam steps and their learning rate, the seed of the random starts.
    model_rtol, component : float, str
        The accuracy the scenes are resolved to; the stress measured (:data:`fabricfit.response.COMPONENTS`).

    Returns
    -------
    Design
        The best experiment, its predicted errors, the same for evenly spaced depths, and every candidate.
    """
    if component not in COMPONENTS:
        raise ValueError(f"unknown stress component {component!r}: choose one of {', '.join(COMPONENTS)}")
    scenes = [candidates] if isinstance(candidates, Scene) else list(candidates)
    if not scenes or not all(isinstance(s, Scene) for s in scenes):
        raise ValueError(f"candidates must be a scene or a non-empty list of scenes ({kinds_in_words()})")
    if family is None:  # the prior fit's, else fit()'s rule: the family the candidates' data can determine
        family = prior.family if isinstance(prior, FitResult) else default_family(scenes)
    fam = family_of(family)
    values, prior_fabric = _prior_values(prior, fam, fixed)
    grids = _sensor_grids(x)
    n, lo, hi, min_spacing = _check_numbers(n, depth_range, min_spacing, noise, starts, steps)
    rows = []
    for i, scene in enumerate(scenes):
        scene.validate(f"candidates[{i}]")
        top = hi
        disk = float(scene.sensor_width) if scene.sensor_kernel == "disk" else 0.0  # a grain lies inside the packing
        bottom = max(min_spacing, disk)
        if np.isfinite(float(scene.depth_limit)):  # depths stay at least one spacing (a disk's radius) above the base
            limit = float(scene.depth_limit) - bottom
            top = limit if top is None else min(top, limit)
        if top is None:
            raise ValueError(f"candidates[{i}] is a half-plane: give depth_range=(lo, hi) with a finite hi")
        low = max(lo, disk)
        if low + (n - 1) * min_spacing > top:
            raise ValueError(
                f"candidates[{i}]: {n} depths {min_spacing:g} apart do not fit between {low:g} and {top:g}"
            )
        for xg in grids:
            rows.append(dict(scene=scene, x=xg, lo=low, hi=top, naive=np.linspace(low, top, n)))
    groups: dict = {}
    for row in rows:
        template = _template(row["scene"], row["naive"], row["x"], component)
        m = build_model(template, fam, fixed=fixed, nuisances=nuisances, rtol=model_rtol)
        # the resolution the prior fabric needs, if finer than the neutral one's (the scene's own rule)
        m = dataclasses.replace(m, resolution=m.scene.refine(m.resolution, prior_fabric, row["x"], row["naive"],
                                                             model_rtol))  # fmt: skip
        row["model"] = m
        key = (jax.tree_util.tree_structure(dataclasses.replace(m, resolution=Resolution())), row["x"].size)
        groups.setdefault(key, []).append(row)
    probe = rows[0]["model"]
    names = probe.names
    parameters = probe.free if parameters is None else (parameters,) if isinstance(parameters, str) else parameters
    parameters = tuple(parameters)
    unknown = [p for p in parameters if p not in names]
    if unknown or not parameters or len(set(parameters)) != len(parameters):
        raise ValueError(
            f"parameters must be distinct names among {', '.join(names)}, got {', '.join(parameters) or 'none'}"
        )
    sel = tuple(names.index(p) for p in parameters)
    own = [i for _, i in sorted((e.depth, i) for i, e in enumerate(probe.layout.entries) if e.kind == "baseline")]
    F0 = given_information(given, probe, len(names))
    p0 = jnp.asarray([values[k] for k in probe.free] + list(np.asarray(probe.neutral_vector())[len(probe.free) :]))
    noise_j, F0_j, rng = jnp.asarray(noise, dtype=float), jnp.asarray(F0), np.random.default_rng(seed)
    for group in groups.values():
        n_k = max(r["model"].resolution.n_k for r in group)
        tail = min(float(r["model"].resolution.tail) for r in group)  # valid for every member (quadrature.py)
        models = [dataclasses.replace(r["model"], resolution=r["model"].scene.resolution_for(n_k, tail)) for r in group]
        stacked = jax.tree_util.tree_map(lambda *a: jnp.stack([jnp.asarray(v) for v in a]), *models)
        X = jnp.asarray(np.stack([r["x"] for r in group]))
        lo_g, hi_g = (jnp.asarray([r[k] for r in group]) for k in ("lo", "hi"))
        tables = [table_grid(r["lo"], r["hi"], n) for r in group]
        T = np.asarray(information_table(stacked, p0, X, jnp.asarray(np.stack([g for g, _ in tables])), noise_j,
                                       own=tuple(own)))  # fmt: skip
        u0 = []
        for r, (g, naive), tab in zip(group, tables, T):
            first = exchange_starts(g, naive, min_spacing, starts, rng)
            idx, _ = exchange(tab, g, n, min_spacing, sel, F0, first, own)
            r.update(naive=g[naive], F_naive=information_of(tab, naive, F0, own), exchanged=g[idx],
                     F_exchanged=information_of(tab, idx, F0, own))  # fmt: skip
            u0.append(coordinates_of(g[idx], r["lo"], r["hi"], min_spacing))
        Y, _, F = ascend(stacked, p0, X, lo_g, hi_g, min_spacing, noise_j, F0_j, jnp.asarray(np.stack(u0)), steps,
                         sel=sel, learning_rate=learning_rate)  # fmt: skip
        for r, y, f in zip(group, np.asarray(Y), np.asarray(F)):
            if not log_det_numpy(f, sel) >= log_det_numpy(r["F_exchanged"], sel):  # the ascent did not improve it
                y, f = r["exchanged"], r["F_exchanged"]
            r.update(depths=y, F=f, resolution=dict(n_k=n_k, tail=tail))
            r["log_det"], r["naive_log_det"] = (float(log_det_numpy(a, sel)) for a in (f, r["F_naive"]))
    rows.sort(key=lambda r: -r["log_det"])
    win = rows[0]
    if not np.isfinite(win["log_det"]):
        raise ValueError(
            f"no candidate determines {', '.join(parameters)}: their information is singular "
            "(e.g. half-plane data do not separate kb3 from r); add a layer candidate or fix a parameter"
        )
    k = len(sel)
    return Design(
        scene=win["scene"], depths=win["depths"], x=win["x"], family=fam.name, parameters=parameters, names=names,
        prior={k_: values[k_] for k_ in probe.free}, fixed=dict(fixed or {}), nuisances=tuple(nuisances),
        noise=(float(noise[0]), float(noise[1])), log_det=float(win["log_det"]), errors=_errors(names, win["F"]),
        covariance=_inverse(win["F"]),
        naive=dict(depths=win["naive"], log_det=float(win["naive_log_det"]), errors=_errors(names, win["F_naive"])),
        gain=float(np.exp((win["log_det"] - win["naive_log_det"]) / (2 * k))),
        candidates=[
            dict(scene=r["scene"].to_dict(), n_x=int(r["x"].size), depths=r["depths"].tolist(),
                 log_det=float(r["log_det"]), errors=_errors(names, r["F"]), naive_depths=r["naive"].tolist(),
                 naive_log_det=float(r["naive_log_det"]), naive_errors=_errors(names, r["F_naive"]))
            for r in rows
        ],
        resolution=win["resolution"], component=component,
    )  # fmt: skip


# ----------------------------------------------------------------------------- host helpers
def scene_words(d: dict) -> str:
    """A scene's dictionary in a few words, "layer h = 14.1 (no-slip), angle 0, sensor 1.41" (``Scene.describe``)."""
    return scene_from_dict(d).describe()


def _errors(names, F) -> dict:
    return dict(zip(names, np.sqrt(np.diag(_inverse(F))).tolist()))


def _inverse(F):
    try:
        C = np.linalg.inv(F)
    except np.linalg.LinAlgError:
        return np.full_like(F, np.inf)
    return C if np.all(np.isfinite(C)) and np.all(np.diag(C) > 0) else np.full_like(F, np.inf)


def _template(scene, depths, x, component="sigma_yy") -> Measurements:
    """The experiment's points (sigma = 1, no errors): the shape a model is built from."""
    d, xx = np.meshgrid(np.asarray(depths, dtype=float), np.asarray(x, dtype=float), indexing="ij")
    return Measurements(d.ravel(), xx.ravel(), np.ones(d.size), None, scene, name="design", component=component)


def _prior_values(prior, fam, fixed) -> tuple[dict, Fabric]:
    """The prior's family values (with the fixed ones) and its fabric, checked admissible and stable."""
    if isinstance(prior, FitResult):
        values = {k: prior.values[k] for k in fam.params if k in prior.values}
    elif isinstance(prior, Fabric):
        values = fam.values_of(prior)
    elif isinstance(prior, dict):
        values = {k: float(v) for k, v in prior.items()}
    else:
        raise ValueError(
            f"prior must be a Fabric, a dict of {fam.name} parameters or a FitResult, got {type(prior).__name__}"
        )
    values = {**values, **(fixed or {})}
    missing = [k for k in fam.params if k not in values]
    if missing:
        raise ValueError(f"prior: no value for {', '.join(missing)} (family {fam.name})")
    try:  # the family's constructor checks admissibility too
        fabric = fam.fabric({k: jnp.asarray(values[k], dtype=float) for k in fam.params})
        check_fabric(fabric, where="prior")
    except ValueError as e:
        raise ValueError(f"prior {values}: {e}") from None
    return values, fabric


def _sensor_grids(x) -> list[np.ndarray]:
    if x is None:
        x = np.arange(-20.0, 21.0)
    many = isinstance(x, (list, tuple)) and len(x) > 0 and all(np.ndim(a) == 1 for a in x)
    grids = [np.asarray(a, dtype=float) for a in (x if many else [x])]
    for g in grids:
        if g.ndim != 1 or g.size < 3 or not np.all(np.isfinite(g)) or np.unique(g).size != g.size:
            raise ValueError(
                "x must be a 1-D array of at least 3 distinct, finite sensor positions (or a list of them)"
            )
    return grids


def _check_numbers(n, depth_range, min_spacing, noise, starts, steps):
    if not isinstance(n, (int, np.integer)) or n < 1:
        raise ValueError(f"n (the number of depths) must be an integer >= 1, got {n!r}")
    try:
        lo, hi = depth_range
    except (TypeError, ValueError):
        raise ValueError(f"depth_range must be (lo, hi), got {depth_range!r}") from None
    lo, hi = float(lo), (None if hi is None else float(hi))
    if not np.isfinite(lo) or lo <= 0 or (hi is not None and not (np.isfinite(hi) and hi > lo)):
        raise ValueError(f"depth_range must be 0 < lo < hi (finite), got {depth_range!r}")
    if not (np.isfinite(min_spacing) and min_spacing >= 0):
        raise ValueError(f"min_spacing must be >= 0, got {min_spacing!r}")
    rel, floor = (float(v) for v in noise)
    if not (rel >= 0 and floor >= 0 and rel + floor > 0 and np.isfinite(rel + floor)):
        raise ValueError(f"noise = (relative, floor) must be >= 0 and not both 0, got {noise!r}")
    for name, v in (("starts", starts), ("steps", steps)):
        if not isinstance(v, (int, np.integer)) or v < 1:
            raise ValueError(f"{name} must be an integer >= 1, got {v!r}")
    return int(n), lo, hi, float(min_spacing)
