"""Posterior sampling: NUTS (blackjax) in coordinates where the admissible set is the whole space.

The posterior of the free parameters p (family parameters and nuisances) given the data is

    log pi(p | data) = -chi^2(p) / (2 s^2) + log prior(p) + const,

with s^2 = 1 when the data carry uncertainties, else the fit's chi^2/dof (a plug-in noise level). The
default prior ("uniform-admissible", :meth:`Family.log_prior <fabricfit.fabric.Family.log_prior>`) is uniform on
the admissible set for the family parameters — a bounded set for the orthotropic families (|kb1| < 1,
(2 kb1^2 - 1)/4 <= kb3 <= 1/4, 0 < r < 1; the rotated family's phi uniform over its period), and uniform in
r = k0/(1 + k0) for the general family's unbounded k0 — and flat (improper: informative data make the posterior
proper, but an ``offset`` far outside the sensors leaves the likelihood flat, so give it a ``log_prior`` when the
data do not pin it) for the nuisances; ``log_prior`` adds a user term, a function of the physical values in the
data's units. The rotated family's (kb1, phi) and (-kb1, phi + pi/2) are one fabric: a ``log_prior`` should be a
function of the fabric, and the draws are reported in the representation nearest the fit
(:meth:`Family.canonical <fabricfit.fabric.Family.canonical>`).
NUTS runs in coordinates w with p = phi(w) a bijection of R^k onto the open admissible set
(:mod:`fabricfit.inverse.coordinates`: each parameter on its own, or kb3 and r along their ridge), so the density
in w carries log|det dphi/dw| and every draw is admissible. Chains start near the fit's optimum, their window
adaptation seeded with the Laplace covariance in w as the (dense) inverse mass matrix, and run vmapped or one after
another, or in groups on the CPU's cores at once (``chain_method``); keys come from ``seed``: reproducible.
"""

from __future__ import annotations

import dataclasses
import functools
import time

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import family as family_of
from ..fabric import stiffness
from ..fabric.families import phi_period
from ..guards import check_memory
from .chains import CHAIN_METHODS, cpu_cores, prior_terms, run_chains, run_parallel
from .coordinates import (
    EDGE,
    coordinate_map,
    follow_valley,
    from_solver,
    physical_of,
    prior_precision,
    ridge_of,
    ridge_slots,
    ridge_start,
)
from .joint import parts_of, with_parts
from .kernel import HostModel
from .model import weighted_residual
from .params import DEFAULT_NUISANCES
from .posterior import Posterior
from .problem import prepare, scale_factors

PRIORS = ("uniform-admissible",)
MAX_SEED = 2**63 - 1  # jax.random.key takes a 64-bit signed integer
DRAW_BYTES = 8 * 4  # per stored number of a draw: its copies on the way (positions, physical values, the result)
COORDINATES = ("auto", "box", "ridge")
QUADRATURE_TOL = 1e-3  # noise sd: the sampler's coarser layer quadrature moves each residual by this much at most


DERIVED_CHUNK = 256  # draws per call of the derived quantities' program: any number of draws, one program


@jax.jit
def _derived_chunk(model, W, ridge):
    """Physical vectors, the eight moments and the entries of M of every row of W (DERIVED_CHUNK, k)."""

    def one(w):
        p = physical_of(model, w, ridge)
        f = model.fabric(p)
        return p, f.to_array(), stiffness(f).reshape(-1)

    return jax.vmap(one)(W)


def _derived(model, W, ridge):
    """:func:`_derived_chunk` of every draw W (chains, draws, k), in chunks (the last one padded with its last
    draw): NumPy arrays (chains, draws, ...)."""
    flat = np.asarray(W).reshape(-1, W.shape[-1])
    n = flat.shape[0]
    padded = np.concatenate([flat, np.repeat(flat[-1:], -n % DERIVED_CHUNK, axis=0)])
    parts = [
        _derived_chunk(model, padded[i : i + DERIVED_CHUNK], ridge) for i in range(0, padded.shape[0], DERIVED_CHUNK)
    ]
    return tuple(np.concatenate([np.asarray(q[j]) for q in parts])[:n].reshape(W.shape[:2] + (-1,)) for j in range(3))


def sample(
    data,
    family: str | None = None,
    *,
    draws: int = 1000,
    chains: int = 4,
    warmup: int = 500,
    seed: int = 0,
    prior: str = "uniform-admissible",
    log_prior=None,
    fixed: dict | None = None,
    nuisances=DEFAULT_NUISANCES,
    shared=(),
    scene=None,
    max_tree_depth: int = 10,
    coordinates: str = "auto",
    chain_method: str = "auto",
    model_rtol: float = 1e-8,
    quadrature_tol: float = QUADRATURE_TOL,
) -> Posterior:
    """Draws from the posterior of ``family`` (+ nuisances) given ``data``, by NUTS chains started at the fit.

    ``chains`` NUTS chains of ``warmup`` adaptation steps then ``draws`` draws each, from ``seed``, in coordinates
    where the admissible set is the whole space (module docstring); they start at the optimum of
    :func:`fabricfit.fit`, their adaptation seeded with its Laplace covariance.

    Parameters
    ----------
    data : Profiles or list of Profiles
        One dataset, or a list fitted jointly, as :func:`fabricfit.fit`.
    family : str, optional
        A family of :data:`fabricfit.FAMILIES`; default :func:`fit`'s (``default_family``).
    draws, chains, warmup : int
        Draws per chain, the number of chains, and each chain's adaptation steps (below 20 only the step size is
        adapted: blackjax's schedule).
    seed : int
        The chains' keys come from it: reproducible.
    prior : str
        ``"uniform-admissible"`` (module docstring; :meth:`Family.log_prior <fabricfit.fabric.Family.log_prior>`).
    log_prior : callable, optional
        A JAX function of the dict name -> physical value (in the data's units), added to ``prior``.
    fixed, nuisances, shared, scene
        As in :func:`fabricfit.fit`.
    max_tree_depth : int
        NUTS's largest tree depth (at most 2**max_tree_depth leapfrog steps per draw).
    coordinates : str
        ``"box"`` (each parameter mapped on its own), ``"ridge"`` (kb3 and r along their ridge, :class:`Ridge`,
        bent along the data's valley) or ``"auto"`` (a ridge where the fit correlates kb3 and r beyond 0.9).
    chain_method : str
        ``"vectorized"``, ``"sequential"`` (:func:`run_chains`), ``"parallel"`` (:func:`run_parallel`: sequential
        groups of chains, one per CPU core, at once) or ``"auto"``: parallel on a CPU with several cores
        (sequential on one), where a batch of chains costs as much as its chains one by one and vmapped chains wait
        for the deepest tree; vectorized on an accelerator.
    model_rtol : float
        The accuracy the fit resolves a scene's spectral part to (as :func:`fabricfit.fit`).
    quadrature_tol : float
        A layer is sampled at the fewest wavenumber nodes whose weighted residuals stay within this many noise
        standard deviations of the fit's resolution (:func:`sampling_resolution`; 0 keeps the fit's).

    Returns
    -------
    Posterior
        The draws (the free parameters, the moments, M), their summary, diagnostics and the fit they started from.
    """
    from .api import default_family, fit  # the optimum and the Laplace covariance the chains start from

    family = default_family(data if scene is None else scene) if family is None else family  # a given scene decides

    _check(family, prior, draws, chains, warmup, seed, max_tree_depth, coordinates, chain_method)
    if coordinates == "ridge" and not {"kb3", "r"} <= set(family_of(family).params) - set(fixed or {}):
        raise ValueError("coordinates='ridge' needs kb3 and r free (the orthotropic family)")
    if chain_method == "auto":
        chain_method = (
            "vectorized" if jax.default_backend() != "cpu" else "parallel" if cpu_cores() > 1 else "sequential"
        )
    t_start = time.perf_counter()
    pb = prepare([data], family, fixed=fixed, nuisances=nuisances, shared=shared, scene=scene, model_rtol=model_rtol)
    per_draw = 2 * len(pb.model.names) + 8 + 9 + 3  # positions and values, moments, M, log density and diagnostics
    steps = float(draws) + float(warmup)  # the window adaptation keeps its steps' states too
    check_memory(float(chains) * steps * per_draw * DRAW_BYTES, f"{chains} chains x ({warmup} warmup + {draws} draws)",
                 "draw fewer (draws=, warmup=, chains=; on the command line --draws, --warmup, --chains)")  # fmt: skip
    best = fit(
        data, family, fixed=fixed, nuisances=nuisances, shared=shared, scene=scene, model_rtol=model_rtol,
        consistency=False,
    )  # fmt: skip
    model = _with_fit_resolution(pb.model, best)
    c = float(pb.scales[0])
    p_opt = np.array([best.values[n] for n in model.names], dtype=float)
    scaled = scale_factors(model.layout, c)
    p_opt = p_opt / scaled
    noise2 = 1.0 if pb.has_err else max(best.reduced_chi2, np.finfo(float).tiny) / c**2
    w_opt = from_solver(model, np.asarray(model.unconstrained(jnp.asarray(p_opt))))
    if not np.all(np.isfinite(w_opt)):  # an optimum on the boundary (the general family's): a step inside,
        p_in, nf = p_opt.copy(), len(model.free)  # the family part toward the isotropic fabric (a convex set)
        p_in[:nf] += EDGE * (np.asarray(model.neutral_vector())[:nf] - p_opt[:nf])
        w_opt = from_solver(model, np.asarray(model.unconstrained(jnp.asarray(p_in))))
    ridge = ridge_of(model, best.values, best.covariance, coordinates)
    if ridge is not None:
        w_opt = ridge_start(model, ridge, best.values, w_opt)
    points, target, weights = pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0])
    units = jnp.asarray(scaled)
    ridge, w_opt, start, J = start_point(model, points, target, weights, noise2, units, w_opt, ridge, log_prior)
    if not np.isfinite(float(start)):
        raise ValueError(
            "the posterior density is -inf at the fit's optimum (a parameter fixed on the admissible boundary, say "
            "kb3 = -1/4, leaves the others no admissible range; or log_prior is -inf there)"
        )
    cov_w = _laplace(np.asarray(J), noise2, prior_precision(model, ridge))
    probes = w_opt + np.concatenate(
        [np.zeros((1, w_opt.size)), np.kron([[3.0], [-3.0]], np.diag(np.sqrt(np.diag(cov_w))))]
    )
    model, quadrature_error = sampling_resolution(
        model, points, target, weights, noise2, jnp.asarray(probes), ridge, quadrature_tol
    )
    rng = np.random.default_rng(seed)
    jitter = rng.standard_normal((chains, w_opt.size)) @ np.linalg.cholesky(cov_w).T
    w0 = w_opt + np.clip(0.1 * jitter, -0.5, 0.5)  # near the optimum, not all at it (R-hat needs spread starts)
    keys = jax.random.split(jax.random.key(seed), chains)
    t_chains = time.perf_counter()
    run = run_parallel if chain_method == "parallel" else functools.partial(run_chains, chain_method=chain_method)
    out, adapted = run(
        model, points, target, weights, noise2, units, jnp.asarray(w0), jnp.asarray(cov_w), keys, ridge,
        warmup=int(warmup), draws=int(draws), log_prior=log_prior, max_tree_depth=int(max_tree_depth),
    )  # fmt: skip
    W, logp, divergent, n_steps = (np.asarray(a) for a in out)
    seconds = dict(fit=t_chains - t_start, chains=time.perf_counter() - t_chains)  # chains: with a first compile
    P, moments, M = _derived(model, W, ridge)
    P, window = _canonical(model, P, best.values)
    return Posterior.from_draws(
        names=list(model.names),
        family=model.family.name,
        values=P * scaled,
        moments=moments,
        stiffness=M,
        log_density=logp,
        divergent=divergent,
        integration_steps=n_steps,
        step_size=np.asarray(adapted["step_size"]),
        fit=best,
        settings=dict(
            draws=draws,
            chains=chains,
            warmup=warmup,
            seed=seed,
            prior=prior,
            user_log_prior=log_prior is not None,
            max_tree_depth=max_tree_depth,
            coordinates="box" if ridge is None else "ridge",
            ridge=None if ridge is None else _ridge_settings(model, ridge),
            chain_method=chain_method,
            phi_window=window,
            resolution=[int(m.resolution.n_k) or None for m in parts_of(model)],
            quadrature_error=quadrature_error,
            noise_variance=float(noise2 * c**2),
            warmup_leapfrog_steps=np.asarray(adapted["warmup_steps"]).tolist(),
            seconds=seconds,
        ),  # fmt: skip
    )


def start_point(model, points, target, weights, noise2, units, w, ridge, log_prior):
    """The ridge bent along the data's valley and the start in its coordinates (coordinates.follow_valley; box
    coordinates: as they are), the log density at the start and J_w = d r / d w there, on the host over the fit's
    own programs (:meth:`HostModel.at_physical <fabricfit.inverse.kernel.HostModel.at_physical>` for the residuals
    and J_p, the coordinate map's Jacobian and the prior terms as small programs): after a fit nothing of the
    model compiles (a jitted start, the valley's scan of the model's Jacobian, compiled 50 s on a layer)."""
    hm = HostModel(model, points, np.asarray(target), np.asarray(weights))
    if ridge is not None:
        ridge, w = follow_valley(model, hm.at_physical, noise2, ridge, w)
    w = jnp.asarray(w, float)
    p, dp = (np.asarray(a) for a in coordinate_map(model, w, ridge))
    r, Jp = hm.at_physical(p)
    start = -0.5 * float(r @ r) / noise2 + float(_prior_at(w, model, units, log_prior, ridge)[1])
    return ridge, np.asarray(w), start if np.isfinite(start) else -np.inf, Jp @ dp


_prior_at = jax.jit(prior_terms, static_argnames="log_prior")


def sampling_resolution(model, points, target, weights, noise2, W, ridge, tol):
    """(model, error): ``model`` with its scenes at the coarsest resolution they offer (:meth:`Scene.coarser
    <fabricfit.scenes.Scene.coarser>`: a layer's 32, 64 or 128 wavenumber nodes below the fit's)
    whose weighted residuals at the sampling coordinates W (rows: the start and +-3 Laplace sd along each one)
    differ from the fit's resolution's by at most ``tol`` noise sd, and that largest difference. The quadrature's
    error falls exponentially in n_k, so halving n_k where it is far below the noise costs the posterior nothing
    and cuts the cost of each gradient with it."""
    parts = parts_of(model)
    options = [m.scene.coarser(m.resolution) for m in parts]  # each scene's own candidates, fewest nodes first
    if tol <= 0 or not any(options):
        return model, 0.0
    hm = HostModel(model, points, np.asarray(target), np.asarray(weights))  # the fit's program: nothing compiles
    ref = np.stack([hm.at_physical(np.asarray(coordinate_map(model, w, ridge)[0]))[0] for w in jnp.asarray(W)])
    for step in range(max(len(o) for o in options)):
        trial = with_parts(
            model, [dataclasses.replace(m, resolution=o[step]) if step < len(o) else m for m, o in zip(parts, options)]
        )
        rows = [_probe_residual(trial, points, target, weights, w, ridge) for w in jnp.asarray(W)]
        err = float(np.max(np.abs(np.stack([np.asarray(r) for r in rows]) - ref)))
        err /= float(np.sqrt(noise2))
        if err <= tol:
            return trial, err
    return model, 0.0


@jax.jit
def _probe_residual(model, points, target, weights, w, ridge):
    """The weighted residuals at w (one program per model resolution, called per probe: a vmapped one compiled
    2.4x longer, 10 s against 4.2 s on the bundled layer at 32 nodes, to save 20 ms of running)."""
    return weighted_residual(physical_of(model, w, ridge), model, points, target, weights)


def _canonical(model, P, center):
    """The draws P (chains, draws, k) in the family's representation nearest the fit's values (the rotated
    family: phi within pi/4 of the fit's), and that window of phi (None for the other families)."""
    nf = len(model.free)
    vals = {n: P[..., i] for i, n in enumerate(model.free)}
    vals = model.family.canonical(vals, center, model.fixed)
    P = np.concatenate([np.stack([vals[n] for n in model.free], -1), P[..., nf:]], -1)
    if "phi" not in model.free:
        return P, None
    half = 0.5 * phi_period(vals, model.fixed)
    return P, [center["phi"] - half, center["phi"] + half]


def _ridge_settings(model, ridge) -> dict:
    """What the settings record of a ridge: its slope, orientation, and how far its valley drifts in logit s."""
    if ridge.bend is None:
        drift = 0.0
    else:  # c_s over t in [sigmoid(-6), sigmoid(6)], on the host
        t = 1.0 / (1.0 + np.exp(-np.linspace(-6.0, 6.0, 49)))
        drift = np.ptp(np.polynomial.chebyshev.chebval(2.0 * t - 1.0, np.asarray(ridge.bend)[:, ridge_slots(model)[0]]))
    return dict(lam=float(ridge.lam), flip=bool(float(ridge.flip)), valley_drift=float(drift))


def _laplace(J, noise2, prior_precision) -> np.ndarray:
    """The Laplace covariance in w: (J_w^T J_w / s^2 + diag(prior_precision))^-1 (regularised, symmetric)."""
    H = J.T @ J / noise2 + np.diag(prior_precision)
    lam, V = np.linalg.eigh(0.5 * (H + H.T))
    lam = np.clip(lam, 1e-8 * max(lam.max(), 1e-300), None)
    C = (V / lam) @ V.T
    return 0.5 * (C + C.T) + 1e-12 * np.eye(J.shape[1])


def _with_fit_resolution(model, r):
    """The model at the resolution the fit's optimum needed (a layer's n_k may have been refined)."""
    if not r.datasets:
        return model
    parts = [
        dataclasses.replace(m, resolution=m.scene.resolution_for(d["resolution"]["n_k"], d["resolution"]["tail"]))
        for m, d in zip(parts_of(model), r.datasets)
    ]
    return parts[0] if len(parts) == 1 else with_parts(model, parts)


def _check(family, prior, draws, chains, warmup, seed, max_tree_depth, coordinates, chain_method):
    if coordinates not in COORDINATES:
        raise ValueError(f"coordinates must be 'auto', 'box' or 'ridge', got {coordinates!r}")
    if chain_method not in CHAIN_METHODS:
        raise ValueError(f"chain_method must be one of {', '.join(CHAIN_METHODS)}, got {chain_method!r}")
    family_of(family)  # a one-line error for an unknown family
    if prior not in PRIORS:
        raise ValueError(f"unknown prior {prior!r}: choose one of {', '.join(PRIORS)} (and add log_prior=...)")
    for k, v, lo in (
        ("draws", draws, 1),
        ("chains", chains, 1),
        ("warmup", warmup, 1),
        ("max_tree_depth", max_tree_depth, 1),
    ):
        if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{k} must be an integer >= {lo}, got {v!r}")
    if isinstance(seed, (bool, np.bool_)) or not isinstance(seed, (int, np.integer)) or not 0 <= seed <= MAX_SEED:
        raise ValueError(f"seed must be an integer in [0, 2^63 - 1], got {seed!r}")
