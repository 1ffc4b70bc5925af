"""Many fits at once: vmapped batch solves, LM passes with compaction, sharding across devices.

A batch of datasets that share the model (scene, family, resolution) and the data points is solved
by one jitted, vmapped call (:func:`solve_batch`); Levenberg-Marquardt batches run in passes of
``LM_PASS_STEPS`` steps with the unconverged fits continuing in a compacted batch
(:func:`solve_in_passes`); each batch is split across every JAX device (:func:`shard_batch`).
"""

from __future__ import annotations

import contextlib
import dataclasses
import functools
import time
import types

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import Fabric, family
from . import joint, kernel
from .analysis import (
    FAILED,
    analyse,
    fabric_derivatives,
    fit_status,
    no_uncertainties,
    scene_warnings,
    sign_warnings,
)
from .consistency import leave_one_out, point_groups, verdict, wants_consistency
from .joint import dataset_chi2, dataset_info, part_points, parts_of
from .memory import check_solve_memory
from .model import start_vectors
from .problem import prepare, unscaled, weight_scales, with_weight_scale
from .result import FitResult, versions
from .solvers import RESULTS, as_solver, check_solver

CPU_MAX_BATCH = 512  # fits per device in one vmapped solve on the CPU backend (larger ones stall XLA:CPU)


@functools.partial(jax.jit, static_argnames=("solver", "n_starts"))
def solve_batch(model, z0, points, target, weights, solver, n_starts=0):
    """Every dataset of a batch from every start: rows of z0 (batch, starts, n) — or, with ``z0=None``,
    the model's ``n_starts`` deterministic starts (:func:`~fabricfit.inverse.model.start_vectors`) for
    every dataset — target and weights (batch, points).

    One compiled program holds the whole fit: the starts, the solve (the model appears once, in the
    solver's iteration), then at each start's optimum the physical parameters, the signature the starts
    are compared by (the fabric's moments and the nuisances: parameters may differ by a symmetry of the
    same fabric, e.g. phi + pi/2 with -kb1 in the rotated family) and what the analysis needs
    (:func:`~fabricfit.inverse.analysis.fabric_derivatives`). Returns a dict of arrays with leading
    axes (batch, starts): z, p, converged, steps, chi2, J (dr/dp), r (the weighted residuals), signature,
    moments, G, M, GM, margin.
    """
    nf = len(model.free)

    def at(sol):
        p = model.physical(sol.z)
        d = fabric_derivatives(model, p)
        return dict(
            z=sol.z, p=p, converged=sol.converged, result=sol.result, steps=sol.steps, chi2=sol.chi2, J=sol.jacobian,
            r=sol.residuals,
            signature=jnp.concatenate([d["moments"], p[nf:]]), **d,
        )  # fmt: skip

    if z0 is None:
        starts = start_vectors(model, n_starts)
        z0 = jnp.broadcast_to(starts, (target.shape[0],) + starts.shape)
    B, S, n = z0.shape
    pairs = lambda a: jnp.repeat(a, S, axis=0)  # noqa: E731  (each dataset's rows, once per start)
    out = jax.vmap(at)(solver.run(model, z0.reshape(B * S, n), points, pairs(target), pairs(weights)))
    return {k: v.reshape((B, S) + v.shape[1:]) for k, v in out.items()}


def solved_on_host(model, z, points, targets, weights, solver, n_starts=0) -> dict:
    """:func:`solve_batch` with its results brought to the host at once (one transfer)."""
    n_starts = n_starts if z is None else 0  # a compile key only when the starts are made inside
    out = jax.block_until_ready(solve_batch(model, z, points, targets, weights, solver, n_starts=n_starts))
    return {k: to_host(v) for k, v in out.items()}


LM_PASS_STEPS = 25  # Levenberg-Marquardt steps per pass of a batch (see solve_in_passes)
MIN_PAIRS_TO_COMPACT = 64  # smaller batches (and every single fit) run in one pass


def solve_in_passes(model, z, points, targets, weights, solver, n_starts=0):
    """:func:`solve_batch` (from z, or from the model's ``n_starts`` starts when z is None) for LM in passes
    of LM_PASS_STEPS steps (numpy results, same shapes).

    A vmapped solve runs every fit for as long as its slowest one; fits whose optimum lies on the
    admissible boundary converge only linearly there (the face coordinate's derivative vanishes),
    so after each pass the (dataset, start) pairs that have not converged continue from where
    they stopped, LM restarted, in a compacted batch of just them (one extra compilation), until
    they converge or ``max_steps`` (rounded up to whole passes) are spent. Each pair's path does
    not depend on the batch it is in. Batches of fewer than MIN_PAIRS_TO_COMPACT (dataset, start)
    pairs — every single :func:`fit` — and the first-order solvers (whose schedules would
    restart) run in one pass of ``max_steps``.
    """
    max_steps = solver.max_steps
    n_pairs = targets.shape[0] * (n_starts if z is None else z.shape[1])
    if not solver.restartable or max_steps <= LM_PASS_STEPS or n_pairs < MIN_PAIRS_TO_COMPACT:
        return solved_on_host(model, z, points, targets, weights, solver, n_starts)
    one_pass = dataclasses.replace(solver, max_steps=LM_PASS_STEPS)
    out = solved_on_host(model, z, points, targets, weights, one_pass, n_starts)
    S = out["converged"].shape[1]
    targets_np, weights_np = to_host(targets), to_host(weights)
    chunk = max(8, n_pairs // 8)
    for _ in range(-(-max_steps // LM_PASS_STEPS) - 1):
        todo = np.flatnonzero(out["result"].reshape(-1) == int(RESULTS.max_steps))  # stalled or nonfinite: done
        if todo.size == 0:
            break
        for start in range(0, todo.size, chunk):
            idx = todo[start : start + chunk]
            pad = np.concatenate([idx, np.repeat(idx[-1:], chunk - idx.size)])
            b, s_ = np.divmod(pad, S)
            more = solved_on_host(
                model,
                jax.device_put(out["z"][b, s_][:, None]),
                points,
                jax.device_put(targets_np[b]),
                jax.device_put(weights_np[b]),
                one_pass,
            )
            b, s_, k = b[: idx.size], s_[: idx.size], slice(0, idx.size)
            steps = out["steps"][b, s_] + more["steps"][k, 0]
            for key, v in more.items():
                out[key][b, s_] = v[k, 0]
            out["steps"][b, s_] = steps
    return out


def shard_batch(*arrays):
    """Split the leading (dataset) axis of each array across every JAX device (a 1-D mesh "batch"), so the
    jitted batch solver runs data-parallel on several CPUs, GPUs or hosts; unchanged on one device.

    In a ``jax.distributed`` cluster every process holds the whole batch (the same host arrays) and
    places the slices of its own devices (:func:`jax.make_array_from_callback`)."""
    devices = jax.devices()
    if len(devices) == 1 or arrays[0].shape[0] % len(devices):
        return arrays
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(devices), ("batch",))
    out = []
    for a in arrays:
        host = np.asarray(a)
        sharding = NamedSharding(mesh, PartitionSpec("batch", *([None] * (host.ndim - 1))))
        out.append(jax.make_array_from_callback(host.shape, sharding, lambda index, h=host: h[index]))
    return tuple(out)


def to_host(a) -> np.ndarray:
    """A (possibly sharded) array as one writable numpy array on this host; across the processes of a
    ``jax.distributed`` cluster the shards are gathered first, so every process sees every result."""
    if isinstance(a, jax.Array) and not a.is_fully_addressable:
        from jax.experimental import multihost_utils

        return np.array(multihost_utils.process_allgather(a, tiled=True))
    return np.array(a)


def fit_batch(
    model, points, targets, weights, has_err, solver, model_rtol, identify_tol, n_starts, t_setup, consistency=False,
    weight_scale=None, notes=None, data_scale=None,
):  # fmt: skip
    """Solve and analyse a batch of datasets that share ``model`` and ``points``: (model, FitResults); the
    returned model carries the resolution a layer's optima needed (later batches start from it). With
    ``consistency`` every fit is followed by its linearised leave-one-out refits
    (:mod:`~fabricfit.inverse.consistency`).
    ``weight_scale`` (B,): the power of two each row's weights were divided by (:func:`~fabricfit.inverse.problem.
    weight_scales`; the solve's r, J and chi^2 are brought back by it); ``notes``: warnings per row; ``data_scale``
    (B,): the power of two each row's data were divided by (:func:`~fabricfit.inverse.problem.data_scales`; each
    result is brought back to the data's units before it is built)."""
    B = targets.shape[0]
    ws = np.ones(B) if weight_scale is None else np.asarray(weight_scale, dtype=float)
    n_points = sum(g.n_points for g in part_points(model, points))
    check_solve_memory(
        model, points, B * n_starts, f"a fit of {n_points} points ({B} dataset{'s' * (B > 1)} x {n_starts} starts)",
        "fewer starts (n_starts=, --starts), datasets per batch (batch_size=) or points",
    )  # fmt: skip
    t1 = time.perf_counter()
    targets, weights = shard_batch(targets, weights)

    def solved(z):
        if kernel.solvable(model, solver, B):  # one question: on the host over one program per scene kind
            out = kernel.solve(model, z, points, to_host(targets), to_host(weights), solver, n_starts)
        else:
            out = solve_in_passes(model, z, points, targets, weights, solver, n_starts)
        out = with_weight_scale(out, ws)
        out["chi2"] = np.where(np.isfinite(out["chi2"]), out["chi2"], np.inf)
        return out, np.argmin(out["chi2"], axis=1)

    out, best = solved(None)
    rows = np.arange(B)
    parts, finer = list(parts_of(model)), False
    optima = Fabric(*np.moveaxis(out["moments"][rows, best], -1, 0))  # host arrays: no eager JAX op
    for i, (part, g) in enumerate(zip(parts, part_points(model, points))):
        # an optimum may need a finer resolution than the start did (the scene's own rule)
        r = part.scene.refine(part.resolution, optima, np.asarray(g.x), np.asarray(g.depths), model_rtol)
        if r.n_k > part.resolution.n_k:
            parts[i], finer = dataclasses.replace(part, resolution=r), True
    if finer:
        model = joint.with_parts(model, parts)
        out, best = solved(jax.device_put(out["z"]))
    t2 = time.perf_counter()
    at_best = {k: v[rows, best] for k, v in out.items()}
    p_best = at_best["p"]
    results = analyse(model, at_best, has_err, p_best, identify_tol)
    t3 = time.perf_counter()
    # everything shared by the batch, brought to the host once
    parts = parts_of(model)
    shared = dict(
        family=model.family.name,
        names=list(model.names),
        solver=solver.name,
        starts=int(n_starts),
        scene=parts[0].scene.to_dict(),
        versions=dict(versions()),
        seconds={
            "setup": t_setup,
            "solve (incl. compile)": (t2 - t1) / B,  # the solve's program holds the analysis's derivatives
            "analysis": (t3 - t2) / B,
            "total": t_setup + (t3 - t1) / B,
        },
        depths=[float(v) for v in np.asarray(part_points(model, points)[0].depths)],
        resolution=parts[0].resolution.to_dict(),
    )
    per_dataset = dataset_chi2(model, points, at_best["r"], len(p_best[0]))
    sig, chis = out["signature"], out["chi2"]
    sig_best = sig[rows, best]
    close = np.abs(sig - sig_best[:, None, :]) <= 1e-4 * (1 + np.abs(sig_best[:, None, :]))
    agree = np.all(np.isfinite(chis), axis=1) & np.all(close, axis=(1, 2))
    converged, steps = at_best["converged"], at_best["steps"]
    codes = [RESULTS(int(c)).name for c in at_best["result"]]
    sc = [part.scene for part in parts]  # the advice on a misfit names their settings
    statuses = [fit_status(codes[b], r["chi2"], r["dof"], has_err, bool(agree[b]), sc) for b, r in enumerate(results)]
    checks = [{} for _ in range(B)]
    n_groups = len(point_groups(model, points)[1])
    if consistency and n_groups >= 2:  # the check compares groups: one depth (or dataset) has nothing to compare
        for b in range(B):
            if statuses[b][0] in FAILED:  # no answer: nothing to check
                continue
            t_b = time.perf_counter()
            checks[b] = leave_one_out(model, points, at_best["J"][b], at_best["r"][b], at_best["chi2"][b], has_err)
            checks[b]["seconds"] = time.perf_counter() - t_b
    layout, info = model.layout, dataset_info(model, points)
    c_data = np.ones(B) if data_scale is None else np.asarray(data_scale, dtype=float)
    fits = []
    for b, result in enumerate(results):
        status, notes_b = statuses[b]
        if status in FAILED:
            result = no_uncertainties(result)
        if c_data[b] != 1.0:
            result = unscaled(result, layout, float(c_data[b]), has_err)
        warned = notes_b + list(notes[b] if notes is not None else []) + sign_warnings(layout, result["values"])
        warned += scene_warnings(model, layout, result["values"])
        warned += result["warnings"] + ([verdict(checks[b])] if verdict(checks[b]) else [])
        if not agree[b]:
            warned.append("the starts did not agree: the best of them is reported; the problem may have several minima")
        fits.append(
            FitResult(
                status=status,
                converged=bool(converged[b]) and status == "converged",
                steps=int(steps[b]),
                starts_agree=bool(agree[b]),
                datasets=[{**i, **chi[b]} for i, chi in zip(info, per_dataset)],
                consistency=checks[b],
                **copy_shared(shared),
                **{**result, "warnings": warned},
            )
        )
    return model, fits


def shared_units(group) -> dict:
    """The units every dataset of ``group`` (a list of datasets) declares, or {} when they differ or none does."""
    units = [dict(getattr(d, "units", None) or {}) for d in group]
    return units[0] if all(u == units[0] for u in units) else {}


def with_systematics(result, group):
    """``result`` with its discreteness systematic (:mod:`fabricfit.inverse.discreteness`) and, where one exceeds
    its statistical error, the warning that says so (after the others: the statistical diagnostics come first)."""
    from .continuum import best_words
    from .discreteness import systematic_warning, systematics

    if result.status in FAILED:
        return dataclasses.replace(result, systematics={"none": "the fit found no answer"})
    grains = [getattr(d, "grain_diameter", None) for d in group]
    r = dataclasses.replace(result, systematics=systematics(result.datasets, grains, result.values, result.family))
    w = systematic_warning(r, best_words(r))  # the study's best second experiment (table arithmetic, no compile)
    return dataclasses.replace(r, warnings=r.warnings + [w]) if w else r


def copy_shared(shared):
    """A fresh copy of the batch-wide fields for one FitResult (two levels of plain dicts and lists)."""
    return {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v) for k, v in shared.items()}


def fit_datasets(
    datasets,
    family_name,
    *,
    fixed,
    nuisances,
    shared=(),
    scene,
    solver,
    n_starts,
    rtol,
    atol,
    max_steps,
    learning_rate,
    model_rtol,
    identify_tol,
    batch_size,
    progress,
    consistency=False,
):
    """Fit every dataset (one shape, one scene) — or every group of datasets jointly (one fabric; each
    position of the groups one shape and one scene) — in batches of ``batch_size``: a list of FitResults."""
    datasets = list(datasets)
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    fam = family(family_name)
    solver = as_solver(solver, rtol=rtol, atol=atol, max_steps=max_steps, learning_rate=learning_rate)
    check_solver(solver, fam, n_starts)
    t0 = time.perf_counter()
    pb = prepare(datasets, fam, fixed=fixed, nuisances=nuisances, shared=shared, scene=scene, model_rtol=model_rtol)
    model, points, targets, weights = pb.model, pb.points, pb.targets, pb.weights
    has_err, scales = pb.has_err, pb.scales
    wsc = weight_scales(targets, weights, has_err)
    weights = weights / wsc[:, None]
    groups = pb.groups
    t_setup = time.perf_counter() - t0
    n = len(groups)
    n_dev = jax.device_count()
    bs = min(batch_size, n)
    if jax.default_backend() == "cpu":  # XLA:CPU stalls on larger vmapped LM batches (docs/performance.md)
        bs = min(bs, CPU_MAX_BATCH * n_dev)
    if n > 1 and n_dev > 1:  # whole batches per device: round the batch up to a multiple of the device count
        bs = -(-bs // n_dev) * n_dev
    if progress is False:  # fit(): no bar, and no tqdm import (tqdm.auto warns in kernels without ipywidgets)
        bar = contextlib.nullcontext(types.SimpleNamespace(update=lambda k: None))
    else:
        from tqdm.auto import tqdm

        bar = tqdm(
            total=n,
            desc=f"fabricfit fit_many ({fam.name})",
            unit="fit",
            disable=None if progress is None else False,
            leave=False,
        )
    out = []
    with bar as bar:
        for start in range(0, n, bs):
            stop = min(start + bs, n)
            t = np.concatenate([targets[start:stop], np.repeat(targets[stop - 1 : stop], bs - (stop - start), axis=0)])
            w = np.concatenate([weights[start:stop], np.repeat(weights[stop - 1 : stop], bs - (stop - start), axis=0)])
            ws = np.concatenate([wsc[start:stop], np.repeat(wsc[stop - 1 : stop], bs - (stop - start))])
            cs = np.concatenate([scales[start:stop], np.repeat(scales[stop - 1 : stop], bs - (stop - start))])
            notes = pb.notes[start:stop] + [[]] * (bs - (stop - start))
            model, res = fit_batch(
                model,
                points,
                jax.device_put(t),
                jax.device_put(w),
                has_err,
                solver,
                model_rtol,
                identify_tol,
                n_starts,
                t_setup / n,
                consistency=wants_consistency(consistency, model),
                weight_scale=ws,
                notes=notes,
                data_scale=cs,
            )
            for group, r in zip(groups[start:stop], res[: stop - start]):
                out.append(with_systematics(dataclasses.replace(r, units=shared_units(group),
                                                                errors_given=bool(has_err)), group))  # fmt: skip
            bar.update(stop - start)
    return out
