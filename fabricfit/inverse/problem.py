"""What a fit or a sampler solves: the model of one dataset or of a group, and the stacked data arrays.

:func:`prepare` checks the datasets (one shape per position of the groups), builds the smallest model for
them (:func:`~fabricfit.inverse.model.build_model`, a :class:`~fabricfit.inverse.joint.JointModel` for a
group) and stacks their targets and weights, divided by a power of two when the data lie far from the
point-load magnitude (:func:`data_scales`; the fit's results are brought back by :func:`unscale`).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..fabric import family
from ..response import points_of
from ..response.points import on_device
from . import joint
from .joint import as_groups, check_group, check_same_shape
from .model import build_model


@dataclasses.dataclass(frozen=True)
class Problem:
    """The model, its data :class:`~fabricfit.response.Points` (device arrays; a tuple of them for a group),
    targets and weights (datasets, points; scaled), whether the
    data carry uncertainties, the per-dataset scale c, and the groups of datasets."""

    model: object
    points: tuple
    targets: np.ndarray
    weights: np.ndarray
    has_err: bool
    scales: np.ndarray
    groups: list
    notes: list = dataclasses.field(default_factory=list)  # per group: warnings about the data (their sign)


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
    if scene is not None:  # the datasets' points were checked against their own scenes: check them in these
        for g, group in enumerate(groups):
            for j, (d, sc) in enumerate(zip(group, scenes)):
                where = f"dataset {g}" if len(group) == 1 else f"group {g}, dataset {j}"
                sc.check_points(np.asarray(d.depth), np.asarray(d.x), lambda i, w=where: f"{w}, point {i}")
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
    each = tuple(on_device(points_of(d.depth, d.x)) for d in first)  # device_put: no compile
    points = each[0] if len(parts) == 1 else each
    targets, errors = (np.stack(a) for a in zip(*(joint.group_arrays(g) for g in groups)))
    has_err = first[0].sigma_err is not None
    scales = data_scales(targets, parts[0], first[0].depths)
    targets = targets / scales[:, None]
    # residuals (model - data)/err are unchanged (errors divided by c too); without errors they shrink by 1/c
    weights = 1.0 / (errors / scales[:, None]) if has_err else errors
    notes = [sign_notes(group, parts) for group in groups]
    return Problem(model, points, targets, weights, has_err, scales, groups, notes)


def sign_notes(group, parts) -> list[str]:
    """Warnings for datasets whose sigma_yy look tension-positive (their sum and their largest value by magnitude
    both negative: a force pushing in gives a compression-positive sigma_yy > 0 at every depth); a one-line
    ValueError instead when the force is held (no force scale), where such data cannot be fitted."""
    out = []
    for j, (d, part) in enumerate(zip(group, parts)):
        c = getattr(d, "component", "sigma_yy")
        if c not in ("sigma_yy", "pressure"):  # sigma_xy changes sign across the load, sigma_xx where a layer bends
            continue
        s = np.asarray(d.sigma_yy)
        peak = float(s[np.argmax(np.abs(s))])
        if not (np.sum(s) < 0 and peak < 0):
            continue
        what = (
            f"dataset {d.name or j}: {c} is mostly negative (sum {np.sum(s):.3g}, largest |value| {peak:.3g}) "
            f"but fabricfit's stresses are compression-positive (a force pushing into the packing gives {c} > 0)"
        )
        if "force_scale" not in part.nuisances:
            raise ValueError(
                f"{what}: multiply {c} by -1, or fit a force scale (nuisances=('force_scale',); on the command "
                "line --nuisance force_scale)"
            )
        out.append(f"{what}: the fitted force scale carries the sign; multiply {c} by -1 to fit them as they are")
    return out


SNR_FREE_RANGE = (2.0**-10, 2.0**40)  # weights whose peak signal-to-noise lies here are used as they are


def weight_scales(targets, weights, has_err: bool) -> np.ndarray:
    """Per dataset, the power of two its weights 1/sigma_err are divided by for the solve, so that a fit of
    sigma_err times 10^k (k up to +-100) is the fit at scale 1: 1 when the peak signal-to-noise max|sigma_yy|
    x the geometric midrange of 1/sigma_err lies within SNR_FREE_RANGE (chi^2, its gradient and the solvers'
    absolute tolerances keep their meaning), else the power of two nearest to it / 32 (exact: r, J and chi^2 are
    brought back by it, :func:`with_weight_scale`). Ones without uncertainties (the data's scale is then the
    weights')."""
    if not has_err:
        return np.ones(targets.shape[0])
    # the geometric midrange of the weights: every weighted residual within 1e100 of 1, so none overflows chi^2
    # (a median put one point of a 1e-200 error at 1e200 and its square past float64)
    q = np.max(np.abs(targets), axis=1) * np.sqrt(np.min(weights, axis=1) * np.max(weights, axis=1))
    far = (q < SNR_FREE_RANGE[0]) | (q > SNR_FREE_RANGE[1])
    return np.where(far & (q > 0), np.exp2(np.round(np.log2(np.where(q > 0, q, 1.0) / 32.0))), 1.0)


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


def scale_factors(layout, c: float) -> np.ndarray:
    """Per parameter, the factor that brings it from data divided by ``c`` back to the data's units: c for the
    force scales and baselines (they carry the data's scale: :meth:`Layout.carries_scale
    <fabricfit.inverse.params.Layout.carries_scale>`), 1 for the rest."""
    return np.where(layout.carries_scale(), c, 1.0)


def with_weight_scale(out: dict, ws: np.ndarray) -> dict:
    """A solve's results for weights divided by ``ws`` (per dataset) brought back to the data's weights: the
    residuals and their Jacobian times ws, chi^2 times ws^2 (exact: powers of two)."""
    if np.all(ws == 1.0):
        return out
    out = dict(out)
    B = ws.shape[0]
    shape = lambda a: ws.reshape((B,) + (1,) * (a.ndim - 1))  # noqa: E731
    for k in ("r", "J"):
        out[k] = out[k] * shape(out[k])
    out["chi2"] = out["chi2"] * shape(out["chi2"]) ** 2
    return out


def unscaled(fields: dict, layout, c: float, has_err: bool) -> dict:
    """The FitResult fields of a fit of data divided by ``c``, in the data's units: the force scales and baselines
    (values, errors, intervals, covariance rows and columns) times c, chi^2 times c^2 without errors."""
    f = scale_factors(layout, c)
    out = dict(fields)
    names = layout.names
    out["values"], out["errors"], out["intervals"] = (dict(fields[k]) for k in ("values", "errors", "intervals"))
    for i in np.flatnonzero(f != 1.0):
        n = names[i]
        out["values"][n] *= c
        out["errors"][n] *= c
        out["intervals"][n] = [v * c for v in fields["intervals"][n]]
    with np.errstate(over="ignore"):  # a variance beyond float64 (error > 1e154) is stored as inf
        out["covariance"] = (np.asarray(fields["covariance"]) * f[:, None] * f[None, :]).tolist()
    if not has_err:
        out["chi2"], out["reduced_chi2"] = fields["chi2"] * c * c, fields["reduced_chi2"] * c * c
    return out
