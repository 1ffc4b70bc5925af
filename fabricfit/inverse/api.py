"""The fitter's entry points: :func:`fit` (one dataset) and :func:`fit_many` (an ensemble of one shape)."""

from __future__ import annotations

import inspect
import re
import warnings

from ..fabric import family as family_of
from ..scenes import Scene
from .analysis import FAILED, FitFailedWarning, IdentifiabilityWarning
from .batching import fit_datasets
from .params import DEFAULT_NUISANCES
from .result import FitResult
from .solvers import Solver


def default_family(data) -> str:
    """The family a fit of ``data`` uses unless told: the richest of its scenes' own defaults
    (:attr:`Scene.default_family <fabricfit.scenes.Scene.default_family>`: ``incompressible-orthotropic`` for a
    half-plane, whose sigma_yy cannot separate kb3 from r; ``orthotropic`` for a layer or a box, whose base
    can). ``data``: a dataset, a list of them (a joint fit) or a list of such groups; or scenes (a design's
    candidates)."""
    scene_of = lambda d: d if isinstance(d, Scene) else getattr(d, "scene", None)  # noqa: E731
    scenes = []
    for d in data if isinstance(data, (list, tuple)) else [data]:
        scenes += [scene_of(g) for g in d] if isinstance(d, (list, tuple)) else [scene_of(d)]
    names = [s.default_family for s in scenes if isinstance(s, Scene)] or [Scene.default_family]
    return max(names, key=lambda n: len(family_of(n).params))


def fit(
    data,
    family: str | None = None,
    *,
    fixed: dict | None = None,
    nuisances=DEFAULT_NUISANCES,
    shared=(),
    scene=None,
    solver: str | Solver = "lm",
    n_starts: int = 4,
    rtol: float | None = None,
    atol: float | None = None,
    max_steps: int | None = None,
    learning_rate: float | None = None,
    model_rtol: float = 1e-8,
    identify_tol: float = 1e-2,
    consistency: bool | None = None,
) -> FitResult:
    """Fit a fabric family (+ nuisances) to the sigma_yy profiles of ``data``.

    sigma_model(x, y) = s sigma_yy(fabric(p), scene, x - x0, y) + b_depth, weighted by 1/sigma_err; ``n_starts``
    deterministic starts (the neutral fabric first), the best kept, the agreement of the starts reported.

    Parameters
    ----------
    data : Profiles or list of Profiles
        One dataset (:class:`fabricfit.Profiles`, or any :class:`~fabricfit.inverse.measurements.Measurements`),
        or a list fitted jointly: one fabric for all, each dataset with its own scene and, by default, its own
        nuisances (``force_scale[name]``, ``offset[name]``, ``baseline[name, d]``).
    family : str, optional
        ``"incompressible-orthotropic"``, ``"orthotropic"``, ``"rotated"`` or ``"general"``
        (:data:`fabricfit.FAMILIES`); default :func:`default_family`: ``incompressible-orthotropic`` for
        half-plane data, ``orthotropic`` as soon as one dataset has a base (a layer or a box).
    fixed : dict, optional
        Family parameters held at given values (the rest are free).
    nuisances : tuple of str
        Of ``"force_scale"`` (default), ``"offset"`` (a lateral shift of the load), ``"baseline"`` (per depth).
    shared : tuple of str
        In a joint fit, the nuisances one parameter serves for all datasets (``("force_scale",)``: one load cell).
    scene : Scene or list of Scene, optional
        Replaces the datasets' scenes (one for all, or one per dataset).
    solver : str or Solver
        A :mod:`fabricfit.inverse.solvers` object (carrying its own tolerances) or its name (``"lm"``, the
        default, ``"lbfgs"``, ``"adam"``, ``"projected-adam"``, ``"optimistix-lm"``), built with ``rtol``,
        ``atol``, ``max_steps`` and ``learning_rate`` where given (None: the solver's own defaults).
    rtol, atol, max_steps, learning_rate : float, float, int, float, optional
        The settings a solver named by a string is built with (:func:`~fabricfit.inverse.solvers.as_solver`).
    n_starts : int
        Deterministic starts.
    model_rtol : float
        The accuracy a scene's spectral part is resolved to (:meth:`Scene.resolution
        <fabricfit.scenes.Scene.resolution>`).
    identify_tol : float
        A direction whose relative singular value is below this is reported as poorly determined
        (:mod:`fabricfit.inverse.analysis`; an :class:`IdentifiabilityWarning`).
    consistency : bool, optional
        The leave-one-out check over the depths (or the datasets of a joint fit;
        :mod:`fabricfit.inverse.consistency`; its refits are linearised at the optimum: milliseconds, no
        compilation, in every scene). None (the default): on; False skips it.

    Returns
    -------
    FitResult
        Values, errors, covariance, diagnostics; ``status`` ``"converged"``, ``"max_steps"``, ``"nonfinite"`` or
        ``"failed"`` (the last two with a :class:`FitFailedWarning` and no uncertainties).
    """
    family = default_family(data if scene is None else scene) if family is None else family  # a given scene decides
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
    family: str | None = None,
    *,
    n_starts: int = 1,
    batch_size: int = 64,
    progress: bool | None = None,
    **options,
) -> list[FitResult]:
    """:func:`fit` for many datasets of one shape at once (ensembles, bootstrap): one list of FitResults.

    The datasets must share depths, positions, scene and whether they carry uncertainties (their
    sigma_yy and sigma_err may differ). They are solved ``batch_size`` at a time by one vmapped,
    jitted solver (compiled once: the last batch is padded; at most 512 per CPU device). With several JAX devices
    (GPUs, ``XLA_FLAGS=--xla_force_host_platform_device_count=N`` on CPU, or the processes of a
    ``jax.distributed`` cluster) each batch is rounded up to a multiple of the device count and
    split across them (:mod:`jax.sharding`); results equal the single-device run's. The model (scene, family,
    resolution) is built from the first dataset. Identifiability warnings are issued once, with the number of fits
    they concern.

    Parameters
    ----------
    datasets : iterable
        Datasets; an item may be a list of datasets, fitted jointly (one fabric; the groups of one shape,
        position by position).
    family : str, optional
        Defaults as in :func:`fit`.
    n_starts : int, optional
        Deterministic starts per fit.
    batch_size : int, optional
        Fits per vmapped batch.
    progress : bool, optional
        A tqdm progress bar over the batches (None: shown when stderr is a terminal).
    **options
        :func:`fit`'s keyword arguments, with its defaults; the leave-one-out check runs only with
        ``consistency=True``.

    Returns
    -------
    list of FitResult
        One per item, in order.
    """
    datasets = list(datasets)
    given = options.get("scene")  # a given scene decides, as in fit()
    family = default_family(datasets[:1] if given is None else given) if family is None else family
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
