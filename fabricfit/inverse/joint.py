"""Several experiments, one fabric: the joint model of a series of datasets.

sigma_i(x, y) = s_i sigma_yy(fabric(p), scene_i, x - x0_i, y) + b_{i, d}: every dataset i keeps its
own scene (half-plane or layer, thickness, base, force angle, widths), its own resolution and, by
default, its own nuisances (force scale, offset, baselines per depth); ``shared`` names nuisance kinds
that all datasets share (one force scale for a series measured with one load cell, say). The
parameter vector is

    [family parameters | shared nuisances | dataset 0's own nuisances | dataset 1's | ...],

and the residuals are the datasets' residuals one after the other. A :class:`JointModel` answers
the questions a :class:`~fabricfit.inverse.model.Model` does (names, physical, predict, ...), so the
solvers, the batching and the analysis run on it unchanged; each dataset's part is an ordinary Model,
compiled once per scene shape.
"""

from __future__ import annotations

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np

from ..scenes import Scene, kinds_in_words
from .measurements import Measurements
from .params import Layout, neutral_of, template

SHAREABLE = ("force_scale", "offset")  # baselines belong to one dataset's depths


@functools.partial(jax.tree_util.register_dataclass, data_fields=["parts"], meta_fields=["labels", "shared"])
@dataclasses.dataclass(frozen=True)
class JointModel:
    """One fabric fitted to several datasets: ``parts`` (a :class:`Model` per dataset, all of one family
    with the same free and fixed parameters), ``labels`` (the datasets' names in parameter names) and
    ``shared`` (the nuisance kinds one parameter serves for all). Its vector is the pytree
    ``{"family": ..., "shared": ..., "datasets": {label: its own nuisances}}`` (:mod:`~fabricfit.inverse.params`)."""

    parts: tuple
    labels: tuple[str, ...]
    shared: tuple[str, ...]

    @property
    def family(self):
        return self.parts[0].family

    @property
    def free(self) -> tuple[str, ...]:
        return self.parts[0].free

    @property
    def fixed(self) -> dict:
        return self.parts[0].fixed

    @property
    def layout(self) -> Layout:
        """The joint vector's layout: family, shared nuisances, then each dataset's own (from the tree paths)."""
        return _joint_layout(self.free, self.shared, self.labels, tuple(m.nuisances for m in self.parts),
                             tuple(m.n_depths for m in self.parts))  # fmt: skip

    @property
    def names(self) -> tuple[str, ...]:
        """Free parameter names in vector order: family, shared nuisances, then each dataset's own."""
        return self.layout.names

    def part_vector(self, p, i: int):
        """Dataset i's own physical vector (its Model's layout) from the joint vector."""
        tree = self.layout.unravel(p)
        own = {**tree["shared"], **tree["datasets"][self.labels[i]]}
        part = self.parts[i].layout
        mine = part.zeros()
        mine["family"] = tree["family"]
        mine["nuisance"] = type(mine["nuisance"])((k, own[k]) for k in mine["nuisance"])
        return part.ravel(mine)

    def physical(self, z):
        return self.parts[0].physical(z)  # the family transform of the leading entries; nuisances as they are

    def unconstrained(self, p):
        return self.parts[0].unconstrained(p)

    def project(self, p):
        return self.parts[0].project(p)

    def fabric(self, p):
        return self.parts[0].fabric(self.part_vector(p, 0))

    def predict(self, p, points):
        """Every dataset's model (its own component) at its points, one after the other; ``points`` a tuple of their
        Points."""
        parts = zip(self.parts, points)
        return jnp.concatenate([m.predict(self.part_vector(p, i), g) for i, (m, g) in enumerate(parts)])

    def neutral_vector(self):
        return neutral_of(self.layout, self.family)


@functools.lru_cache(maxsize=256)
def _joint_layout(free, shared, labels, nuisances, depths) -> Layout:
    return Layout.of(template(free, (), list(depths), shared, labels, list(nuisances)))


def joint_model(parts, labels, shared=()) -> JointModel:
    """The :class:`JointModel` of per-dataset Models (each built with every nuisance it carries)."""
    shared = tuple(shared)
    for n in shared:
        if n not in SHAREABLE:
            raise ValueError(
                f"shared={n!r}: only {', '.join(SHAREABLE)} can be shared (baselines belong to one dataset's depths)"
            )
        if any(n not in m.nuisances for m in parts):
            raise ValueError(f"shared={n!r} is not a fitted nuisance: add it to nuisances=")
    return JointModel(tuple(parts), tuple(labels), shared)


def parts_of(model) -> tuple:
    """The per-dataset Models of a model (a Model is its own single part)."""
    return model.parts if isinstance(model, JointModel) else (model,)


def part_points(model, points) -> tuple:
    """The per-dataset :class:`~fabricfit.response.Points` of a model's points."""
    return tuple(points) if isinstance(model, JointModel) else (points,)


def with_parts(model, parts):
    """``model`` with its per-dataset Models replaced (e.g. at a finer resolution)."""
    if isinstance(model, JointModel):
        return dataclasses.replace(model, parts=tuple(parts))
    (only,) = parts
    return only


def is_joint(model) -> bool:
    return isinstance(model, JointModel)


# ------------------------------------------------------------------ the datasets of a fit
def check_dataset(data, i=0) -> None:
    """One-line errors for what a fit cannot use: not a dataset (TypeError), or data without signal."""
    if not isinstance(data, Measurements):
        hint = " (read a file with fabricfit.Profiles.from_csv(path))" if isinstance(data, (str, os.PathLike)) else ""
        raise TypeError(f"dataset {i} must be a fabricfit.Profiles{hint}, got {type(data).__name__}")
    if not np.any(np.asarray(data.sigma_yy) != 0):
        raise ValueError(f"dataset {i} ({data.name or data.source}): every {data.component} is 0: the data carry no "
                         "signal")  # fmt: skip


def data_arrays(data):
    """(target, errors) of one dataset: sigma_yy and sigma_err (ones without uncertainties); the weights are
    1/errors, formed after the data's scale is taken out (a sigma_err of 1e-309 has no finite reciprocal)."""
    target = np.asarray(data.sigma_yy, dtype=float)
    errors = np.asarray(data.sigma_err, dtype=float) if data.sigma_err is not None else np.ones_like(target)
    return target, errors


def as_groups(datasets) -> list[tuple]:
    """Each item a dataset or a list/tuple of datasets fitted jointly: a list of tuples, all of one length."""
    groups = [tuple(d) if isinstance(d, (list, tuple)) else (d,) for d in datasets]
    for i, g in enumerate(groups):
        if not g:
            raise ValueError(f"group {i} is empty: a joint fit needs at least one dataset")
        if len(g) != len(groups[0]):
            raise ValueError(f"group {i} has {len(g)} datasets, group 0 has {len(groups[0])}: fit_many needs one shape")
    return groups


def _where(i, j, n) -> str:
    return f"{i}" if n == 1 else f"{j} of group {i}"


def check_group(group, i: int, n: int) -> None:
    """One-line errors for datasets that cannot share a fabric: not datasets, no signal, a dataset given
    twice, other length units or grain diameters, some with uncertainties and some without. (Every scene
    fabricfit models can share a fabric: a half-plane and layers of any base, force angle and widths.)"""
    for j, d in enumerate(group):
        check_dataset(d, _where(i, j, n))
    first = group[0]
    known = next((d.grain_diameter for d in group if d.grain_diameter is not None), None)  # None: not given
    for j, d in enumerate(group[1:], 1):
        name = f"dataset {_where(i, j, n)} ({d.name or d.source})"
        for k, e in enumerate(group[:j]):
            same_file = d.source == e.source and d.source != "<arrays>"
            if d is e or same_file or d == e:
                raise ValueError(f"{name} is dataset {_where(i, k, n)} again: a joint fit counts each dataset once")
        if dict(d.units) != dict(first.units):
            raise ValueError(f"{name} has units {dict(d.units)}, dataset 0 {dict(first.units)}: give them one unit")
        if d.grain_diameter is not None and d.grain_diameter != known:  # a missing one is unknown, not another unit
            raise ValueError(
                f"{name} has grain diameter {d.grain_diameter}, another dataset {known}: lengths must be in one unit"
            )
        if (d.sigma_err is None) != (first.sigma_err is None):
            raise ValueError(f"{name} differs from dataset 0 in whether it carries sigma_err")


def check_same_shape(group, first, i: int, own_scenes: bool) -> None:
    """Group i against group 0, position by position: same depths, positions, uncertainty columns and
    (unless ``scene=`` overrides them) scenes, so one compiled fit serves every group."""
    for j, (d, f) in enumerate(zip(group, first)):
        name = f"dataset {_where(i, j, len(first))} ({d.name or d.source})"
        ref = f"dataset {_where(0, j, len(first))}"
        same = d.n_points == f.n_points and np.array_equal(d.depth, f.depth) and np.array_equal(d.x, f.x)
        if not same:
            raise ValueError(f"{name} has other depths or positions than {ref}: fit_many needs one shape")
        if (d.sigma_err is None) != (f.sigma_err is None):
            raise ValueError(f"{name} differs from {ref} in whether it carries sigma_err")
        if d.component != f.component:
            raise ValueError(f"{name} measures {d.component}, {ref} {f.component}: fit_many needs one component "
                             "per position")  # fmt: skip
        if own_scenes and d.scene.to_dict() != f.scene.to_dict():
            raise ValueError(f"{name} has another scene than {ref}: give scene= to fit them with one")


def group_scenes(group, scene) -> tuple:
    """The scene of each dataset: its own, or ``scene`` (one Scene for all, or one per dataset)."""
    if scene is None:
        return tuple(d.scene for d in group)
    if isinstance(scene, (list, tuple)):
        if len(scene) != len(group):
            raise ValueError(f"scene= gives {len(scene)} scenes for {len(group)} datasets")
        return tuple(scene)
    if not isinstance(scene, Scene):
        raise ValueError(f"scene must be a scene ({kinds_in_words()}), or one per dataset")
    return (scene,) * len(group)


def group_labels(group) -> tuple[str, ...]:
    """The datasets' names in parameter names (their index where names repeat)."""
    names = [d.name or str(j) for j, d in enumerate(group)]
    return tuple(names) if len(set(names)) == len(names) else tuple(str(j) for j in range(len(group)))


def group_arrays(group):
    """(target, errors) of a group: its datasets' rows one after the other."""
    t, w = zip(*(data_arrays(d) for d in group))
    return np.concatenate(t), np.concatenate(w)


def dataset_info(model, points) -> list[dict]:
    """What a result records of each dataset: its label, scene, depths, resolution and which joint
    parameters its own force scale, offset and baselines are (``parameters``: own name -> joint name)."""
    layout = model.layout
    out = []
    for i, (part, g) in enumerate(zip(parts_of(model), part_points(model, points))):
        label = model.labels[i] if is_joint(model) else None
        out.append(
            dict(
                label="0" if label is None else label,
                scene=part.scene.to_dict(),
                component=part.component,
                depths=[float(v) for v in np.asarray(g.depths)],
                n_points=g.n_points,
                resolution=part.resolution.to_dict(),
                parameters=layout.dataset_names(label),
            )
        )
    return out


def dataset_chi2(model, points, r, k: int) -> list[np.ndarray]:
    """Per dataset and fit: chi^2 of its residuals, and its share of the degrees of freedom
    dof_i = n_i (1 - k/n) (the k parameters apportioned by points, so the dof_i sum to n - k)."""
    sizes = [g.n_points for g in part_points(model, points)]
    n = sum(sizes)
    out = []
    ends = np.cumsum(sizes)
    for size, end in zip(sizes, ends):
        chi2 = np.sum(np.asarray(r)[:, end - size : end] ** 2, axis=1)
        dof = size * (1 - k / n)
        out.append([dict(chi2=float(c), dof=float(dof), reduced_chi2=float(c / dof) if dof > 0 else float("nan"))
                    for c in chi2])  # fmt: skip
    return out  # [dataset][fit]


__all__ = [
    "SHAREABLE",
    "JointModel",
    "as_groups",
    "check_dataset",
    "check_group",
    "data_arrays",
    "part_points",
    "is_joint",
    "joint_model",
    "parts_of",
    "with_parts",
]
