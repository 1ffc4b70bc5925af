"""The parameter vector as a pytree: what a fit's vector holds, its names, and what each entry is.

A fit's free parameters are the pytree

    {"family": {name: value, ...}, "nuisance": {"force_scale": s, "offset": x0, "baseline": (b_0 .. b_D-1)}}

(only the family's free parameters and the nuisances the model fits), or for a joint fit

    {"family": {...}, "shared": {"force_scale": s, ...}, "datasets": {label: {"force_scale": s_i, ...}, ...}},

flattened in that order by :func:`jax.flatten_util.ravel_pytree` (ordered dicts: JAX keeps their order). The
solvers and the analysis see the flat vector; every name comes from a tree path (:func:`names_of`: "kb1",
"force_scale", "baseline[2]", "force_scale[vertical]", "baseline[vertical, 0]") and every question about an
entry (which nuisance it is, which dataset it belongs to, whether it carries the data's scale) from
:class:`Layout`, never from parsing a name.
"""

from __future__ import annotations

import dataclasses
from collections import OrderedDict

import jax
import numpy as np
from jax.flatten_util import ravel_pytree

NUISANCES = ("force_scale", "offset", "baseline")
DEFAULT_NUISANCES = ("force_scale",)  # the one owner of the default (fit, fit_many, profile, sample, the CLI)
SCALED = ("force_scale", "baseline")  # the nuisances that carry the data's scale (batching's data scale c)


def template(free, nuisances, n_depths, shared=(), labels=None, part_nuisances=None):
    """The pytree of zeros of a single model (``labels`` None) or of a joint one (``labels``: the datasets'
    names; ``part_nuisances``: each dataset's nuisances; ``shared``: the kinds one parameter serves for all;
    ``n_depths``: an int, or one per dataset)."""
    family = OrderedDict((n, 0.0) for n in free)

    def own(kinds, depths, skip=()):
        out = OrderedDict()
        for k in NUISANCES:
            if k in kinds and k not in skip:
                out[k] = np.zeros(depths) if k == "baseline" else 0.0
        return out

    if labels is None:
        return OrderedDict(family=family, nuisance=own(nuisances, n_depths))
    depths = n_depths if isinstance(n_depths, (list, tuple)) else [n_depths] * len(labels)
    kinds = part_nuisances or [nuisances] * len(labels)
    out = OrderedDict(family=family)
    out["shared"] = OrderedDict((k, 0.0) for k in NUISANCES if k in shared)
    out["datasets"] = OrderedDict((lab, own(k, d, shared)) for lab, k, d in zip(labels, kinds, depths))
    return out


@dataclasses.dataclass(frozen=True)
class Entry:
    """One entry of the flat vector: its ``name``, its ``kind`` (``"family"`` or a nuisance), the family
    parameter or nuisance it is (``key``), the dataset it belongs to (None: every one) and its depth index
    (a baseline's; else None)."""

    name: str
    kind: str
    key: str
    dataset: str | None = None
    depth: int | None = None


def _entries(tree) -> tuple[Entry, ...]:
    out = []
    for path, leaf in jax.tree_util.tree_flatten_with_path(tree)[0]:
        keys = [p.key for p in path]
        group, key = keys[0], keys[-1]
        dataset = keys[1] if group == "datasets" else None
        kind = "family" if group == "family" else key
        for j in range(int(np.size(leaf))) if np.ndim(leaf) else [None]:
            if dataset is None:
                name = key if j is None else f"{key}[{j}]"
            else:
                name = f"{key}[{dataset}]" if j is None else f"{key}[{dataset}, {j}]"
            out.append(Entry(name, kind, key, dataset, j))
    return tuple(out)


@dataclasses.dataclass(frozen=True)
class Layout:
    """The flat vector's layout: the pytree of one fit (:func:`template`) and its entries, in vector order (the
    family's free parameters always lead: ``{"family": ...}`` is the first key of every template). Hashable (its
    tree is kept as a structure and leaf shapes): a static part of a jitted model."""

    entries: tuple[Entry, ...]
    structure: object
    shapes: tuple

    @classmethod
    def of(cls, tree) -> "Layout":
        leaves, structure = jax.tree_util.tree_flatten(tree)
        return cls(_entries(tree), structure, tuple(np.shape(v) for v in leaves))

    @property
    def names(self) -> tuple[str, ...]:
        """Every entry's name, in vector order."""
        return tuple(e.name for e in self.entries)

    @property
    def size(self) -> int:
        return len(self.entries)

    def zeros(self):
        """The pytree of zeros (float)."""
        return jax.tree_util.tree_unflatten(self.structure, [np.zeros(s) for s in self.shapes])

    def unravel(self, p):
        """The pytree of the flat vector ``p`` (traced, or a host array: then by NumPy slicing, no eager JAX op)."""
        leaves, i = [], 0
        for shape in self.shapes:
            n = int(np.prod(shape, dtype=int))
            leaves.append(p[i : i + n].reshape(shape))
            i += n
        return jax.tree_util.tree_unflatten(self.structure, leaves)

    def ravel(self, tree):
        """The flat vector of a pytree of this layout."""
        return ravel_pytree(tree)[0]

    def where(self, kind: str) -> np.ndarray:
        """The indices of the entries of ``kind`` ("family" or a nuisance)."""
        return np.array([i for i, e in enumerate(self.entries) if e.kind == kind], dtype=int)

    def carries_scale(self) -> np.ndarray:
        """Per entry, whether it carries the data's scale (force scales and baselines: times c when the data were
        divided by c)."""
        return np.array([e.kind in SCALED for e in self.entries])

    def dataset_names(self, label: str | None) -> dict:
        """For one dataset (``label``; None in a single fit), its own nuisance names -> the joint names: what a
        result records as the dataset's ``parameters`` (``{"force_scale": "force_scale[a]", "baseline[0]":
        "baseline[a, 0]", ...}``)."""
        out = {}
        for e in self.entries:
            if e.kind == "family" or (label is not None and e.dataset not in (None, label)):
                continue
            own = e.key if e.depth is None else f"{e.key}[{e.depth}]"
            out[own] = e.name
        return out


def neutral_of(layout: Layout, fam) -> jax.Array:
    """The neutral vector of a layout: the family's neutral values, every force scale 1, the rest 0."""
    values = [fam.neutral[e.key] if e.kind == "family" else float(e.kind == "force_scale") for e in layout.entries]
    return np.asarray(values, dtype=float)  # a host constant (inside a jit a literal; eagerly no JAX op)


def names_of(tree) -> tuple[str, ...]:
    """The names of a parameter pytree's flat entries (from their tree paths)."""
    return tuple(e.name for e in _entries(tree))


def check_nuisances(nuisances) -> tuple[str, ...]:
    """The nuisances as a tuple; one-line ValueError for an unknown one."""
    for n in nuisances:
        if n not in NUISANCES:
            raise ValueError(f"unknown nuisance {n!r}: choose from {', '.join(NUISANCES)}")
    return tuple(nuisances)
