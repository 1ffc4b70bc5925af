"""The fitter's entry points: :func:`fit` (one dataset) and :func:`fit_many` (an ensemble of one shape)."""

from __future__ import annotations

import inspect
import re
import warnings

from .analysis import FAILED, FitFailedWarning, IdentifiabilityWarning
from .batching import fit_datasets
from .result import FitResult
from .solvers import Solver


def fit(
    data,
    family: str = "incompressible-orthotropic",
    *,
    fixed: dict | None = None,
    nuisances=("force_scale",),
    shared=(),
    scene=None,
    solver: str | Solver = "lm",
    n_starts: int = 4,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    max_steps: int = 200,
    learning_rate: float = 0.05,
    model_rtol: float = 1e-8,
    identify_tol: float = 1e-2,
    consistency: bool | None = None,
) -> FitResult:
    """Fit ``family`` (+ nuisances) to the sigma_yy profiles of ``data`` (a :class:`fabricfit.Profiles`),
    or jointly to a list of them: one fabric shared by every dataset, each with its own scene and, by
    default, its own nuisances (``force_scale[name]``, ``offset[name]``, ``baseline[name, d]``);
    ``shared=("force_scale",)`` (or ``"offset"``) makes one parameter serve them all. ``scene``
    overrides the datasets' scenes (one Scene for all, or one per dataset). The result's ``datasets``
    lists each dataset's scene and its own chi^2 (:mod:`fabricfit.inverse.joint`).

    Runs ``n_starts`` deterministic starts (the neutral fabric first) with ``solver``, a
    :mod:`fabricfit.inverse.solvers` object (:class:`~fabricfit.inverse.LevenbergMarquardt`,
    ``LBFGS``, ``Adam``, ``ProjectedAdam``, each carrying its own tolerances) or its name ("lm",
    "lbfgs", "adam", "projected-adam"; a name takes ``rtol``, ``atol``, ``max_steps`` and
    ``learning_rate`` from the keywords, an object ignores them), keeps
    the best, and reports whether the starts agreed. ``fixed`` holds family parameters at given
    values (the rest are free). See :mod:`fabricfit.inverse.analysis` for the uncertainty and identifiability
    analysis; a direction the data do not determine raises an :class:`IdentifiabilityWarning`.
    ``consistency`` runs the leave-one-out check over the depths (or the datasets of a joint fit;
    :mod:`fabricfit.inverse.consistency`): None (default) on half-plane fits, where it costs
    milliseconds, off for layers unless True; its verdict is ``result.consistency`` and a warning.
    """
    (res,) = fit_datasets(
        [data],
        family,
        fixed=fixed,
        nuisances=nuisances,
        shared=shared,
        scene=scene,
        solver=solver,
        n_starts=n_starts,
        rtol=rtol,
        atol=atol,
        max_steps=max_steps,
        learning_rate=learning_rate,
        model_rtol=model_rtol,
        identify_tol=identify_tol,
        batch_size=1,
        progress=False,
        consistency=consistency,
    )
    if res.status in FAILED:
        warnings.warn(res.warnings[0], FitFailedWarning, stacklevel=2)
    for u in res.undetermined:
        warnings.warn(u, IdentifiabilityWarning, stacklevel=2)
    return res


def fit_many(
    datasets,
    family: str = "incompressible-orthotropic",
    *,
    n_starts: int = 1,
    batch_size: int = 64,
    progress: bool | None = None,
    **options,
) -> list[FitResult]:
    """:func:`fit` for many datasets of one shape at once (ensembles, bootstrap): one list of FitResults.
    An item may be a list of datasets, fitted jointly (one fabric; the groups of one shape, position by
    position); the leave-one-out check runs only with ``consistency=True``.

    The datasets must share depths, positions, scene and whether they carry uncertainties (their
    sigma_yy and sigma_err may differ). They are solved ``batch_size`` at a time by one vmapped,
    jitted solver (compiled once: the last batch is padded; at most 512 per CPU device), with a tqdm progress bar
    over the
    batches (``progress=None``: shown when stderr is a terminal). With several JAX devices
    (GPUs, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` on CPU, or the processes of a
    ``jax.distributed`` cluster) each batch is rounded up to a multiple of the device count and
    split across them (:mod:`jax.sharding`); results equal the single-device run's. The model (scene, family,
    resolution) is built from the first dataset. Identifiability warnings are issued once, with
    the number of fits they concern. ``options`` are :func:`fit`'s keyword arguments, with its defaults.
    """
    defaults = {k: p.default for k, p in inspect.signature(fit).parameters.items() if p.kind is p.KEYWORD_ONLY}
    unknown = sorted(set(options) - set(defaults))
    if unknown:
        raise TypeError(f"fit_many() got unexpected keyword arguments: {', '.join(unknown)}")
    options = {"consistency": False, **options}  # per fit G refits: ask for them in an ensemble
    out = fit_datasets(
        datasets, family, **{**defaults, **options, "n_starts": n_starts}, batch_size=batch_size, progress=progress
    )
    counts: dict[str, int] = {}
    for r in out:
        for u in r.undetermined:
            key = re.sub(r" \(relative singular value [^)]*\)", "", u)
            counts[key] = counts.get(key, 0) + 1
    for key, c in counts.items():
        warnings.warn(f"in {c} of {len(out)} fits: {key}", IdentifiabilityWarning, stacklevel=2)
    failed = sum(r.status in FAILED for r in out)
    if failed:
        warnings.warn(f"{failed} of {len(out)} fits found no answer (status {', '.join(FAILED)})", FitFailedWarning,
                      stacklevel=2)  # fmt: skip
    return out
