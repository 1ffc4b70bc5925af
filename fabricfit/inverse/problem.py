"""What a fit or a sampler solves: the model of one dataset or of a group, and the stacked data arrays.

:func:`prepare` checks the datasets (one shape per position of the groups), builds the smallest model for
them (:func:`~fabricfit.inverse.model.build_model`, a :class:`~fabricfit.inverse.joint.JointModel` for a
group) and stacks their targets and weights, divided by a power of two when the data lie far from the
point-load magnitude (:func:`data_scales`; the fit's results are brought back by ``batching.unscale``).
"""

from __future__ import annotations

import dataclasses

import jax
import numpy as np

from ..fabric import family
from . import joint
from .joint import as_groups, check_group, check_same_shape
from .model import build_model


@dataclasses.dataclass(frozen=True)
class Problem:
    """The model, its data grid (device arrays), targets and weights (datasets, points; scaled), whether the
    data carry uncertainties, the per-dataset scale c, and the groups of datasets."""

    model: object
    grid: tuple
    targets: np.ndarray
    weights: np.ndarray
    has_err: bool
    scales: np.ndarray
    groups: list


def prepare(datasets, family_name, *, fixed, nuisances, shared=(), scene=None, model_rtol=1e-8) -> Problem:
    """The :class:`Problem` of ``datasets`` (datasets, or groups of datasets fitted jointly)."""
    datasets = list(datasets)
    if not datasets:
        raise ValueError("fit_many needs at least one dataset")
    fam = family(family_name)
    groups = as_groups(datasets)
    for i, group in enumerate(groups):
        check_group(group, i, len(groups[0]))
    scenes = joint.group_scenes(groups[0], scene)
    for i, group in enumerate(groups[1:], 1):
        check_same_shape(group, groups[0], i, scene is None)
    first = groups[0]
    parts = [
        build_model(d, fam, fixed=fixed, nuisances=nuisances, scene=sc, rtol=model_rtol) for d, sc in zip(first, scenes)
    ]
    model = parts[0] if len(parts) == 1 else joint.joint_model(parts, joint.group_labels(first), shared)
    n_points = sum(d.n_points for d in first)
    if len(model.names) >= n_points:
        raise ValueError(f"{n_points} data points cannot determine {len(model.names)} free parameters")
    grids = tuple(tuple(jax.device_put(np.asarray(g)) for g in d.grid()) for d in first)  # device_put: no compile
    grid = grids[0] if len(parts) == 1 else grids
    targets, weights = (np.stack(a) for a in zip(*(joint.group_arrays(g) for g in groups)))
    has_err = first[0].sigma_err is not None
    scales = data_scales(targets, parts[0], first[0].depths)
    targets = targets / scales[:, None]
    if has_err:  # residuals (model - data)/err are unchanged; without errors they shrink by 1/c
        weights = weights * scales[:, None]
    return Problem(model, grid, targets, weights, has_err, scales, groups)


SCALE_FREE_RANGE = 2.0**10  # data within this factor of the expected magnitude are fitted as they are


def data_scales(targets, model, depths) -> np.ndarray:
    """Per dataset, the power of two c the data are divided by before the fit, so that a fit of
    sigma_yy and sigma_err multiplied by 10^k (k up to +-300) is the fit at scale 1: c = 1 when the
    largest |sigma_yy| lies within a factor SCALE_FREE_RANGE of P/(pi y_min) (the point-load magnitude
    at the shallowest depth), else the power of two nearest to the ratio (exact: no rounding). Only
    with a fitted force scale; without it the data's scale is the force's, and is kept."""
    if "force_scale" not in model.nuisances:
        return np.ones(targets.shape[0])
    positive = np.asarray(depths, dtype=float)[np.asarray(depths) > 0]
    y_min = float(positive.min()) if positive.size else 1.0
    ref = float(np.asarray(model.scene.force)) / (np.pi * y_min)
    peak = np.max(np.abs(targets), axis=1)
    ratio = np.where(peak > 0, peak / ref, 1.0)
    far = (ratio > SCALE_FREE_RANGE) | (ratio < 1.0 / SCALE_FREE_RANGE)
    return np.where(far, np.exp2(np.round(np.log2(ratio))), 1.0)


def scale_factors(names, c: float) -> np.ndarray:
    """Per parameter, the factor that brings it from data divided by ``c`` back to the data's units: c for the
    force scale and baselines (they carry the data's scale), 1 for the rest."""
    return np.array([c if n.split("[")[0] in ("force_scale", "baseline") else 1.0 for n in names])
