"""Posterior sampling: NUTS (blackjax) in coordinates where the admissible set is the whole space.

The posterior of the free parameters p (family parameters and nuisances) given the data is

    log pi(p | data) = -chi^2(p) / (2 s^2) + log prior(p) + const,

with s^2 = 1 when the data carry uncertainties, else the fit's chi^2/dof (a plug-in noise level). The
default prior ("uniform-admissible") is uniform on the admissible set for the family parameters — a
bounded set for the orthotropic families (|kb1| < 1, (2 kb1^2 - 1)/4 <= kb3 <= 1/4, 0 < r < 1) — and flat
(improper: informative data make the posterior proper, but an ``offset`` far outside the sensors leaves the
likelihood flat, so give it a ``log_prior`` when the data do not pin it) for the nuisances; ``log_prior``
adds a user term, a function of the physical values in the data's units.
NUTS runs in coordinates w with p = phi(w) a bijection of R^k onto the open admissible set: the solver's
bijection (:mod:`fabricfit.fabric.families`) with kb3's z = gd(w) (the Gudermannian, onto the open interval
(-pi/2, pi/2) where the solver's sin map is one-to-one), so the density in w carries log|det dphi/dw| and
every draw is admissible. Chains (vmapped) start near the fit's optimum, their window adaptation seeded with
the Laplace covariance in w as the (dense) inverse mass matrix; keys come from ``seed``: reproducible.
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
from .joint import parts_of, with_parts
from .model import residual_physical
from .posterior import Posterior
from .problem import prepare, scale_factors

PRIORS = ("uniform-admissible",)
EDGE = 1e-6  # a start on the boundary is moved this far (in gd) inside


def gd(w):
    """The Gudermannian gd(w) = 2 arctan(tanh(w/2)): a bijection of R onto (-pi/2, pi/2)."""
    return 2.0 * jnp.arctan(jnp.tanh(0.5 * w))


def gd_inverse(z):
    return 2.0 * jnp.arctanh(jnp.tan(0.5 * z))


def _bounded(model) -> tuple[int, ...]:
    """Positions in the vector of the parameters whose solver coordinate goes through gd (kb3 of the
    orthotropic families: its sin map is periodic)."""
    return tuple(i for i, n in enumerate(model.free) if n == "kb3")


def to_solver(model, w):
    idx = _bounded(model)
    return w.at[jnp.asarray(idx, dtype=int)].set(gd(w[jnp.asarray(idx, dtype=int)])) if idx else w


def from_solver(model, z):
    idx = list(_bounded(model))
    z = np.asarray(z, dtype=float).copy()
    z[idx] = np.asarray(gd_inverse(jnp.clip(z[idx], -np.pi / 2 + EDGE, np.pi / 2 - EDGE)))
    return z


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Ridge:
    """Sampling coordinates aligned with a kb3-r ridge. With a = (kb3 - lo)/(hi - lo) in (0, 1) (kb3's place in
    its admissible range [lo, hi] = [(2 kb1^2 - 1)/4, 1/4]) and b = r (or 1 - r where ``flip`` = 1, a ridge of
    positive slope), the open unit square is mapped onto (s, t) in (0, 1)^2, w = logit(s, t):

        L = a + lam b = (1 + lam) s,   a = a_lo(L) + t (a_hi(L) - a_lo(L)),   a_lo = max(0, L - lam), a_hi = min(1, L),

    so s is the combination the data determine (the ridge is a line of constant L of slope -1/lam) and t the
    place along the ridge's admissible segment, whose two ends, on two faces of the admissible set, are t = 0
    and 1. In box coordinates those ends go to infinity along two different axes (an L-shaped thin band that no
    mass matrix fits); here the band is straight. An exact bijection of the open square, smooth except on the
    two lines L = 1 and L = lam (through the square's corners), where its Jacobian's slope jumps."""

    lam: jax.Array
    flip: jax.Array

    def square(self, ws, wt):
        """(a, b) of the coordinates (ws, wt). Every quantity and its complement to 1 are formed from the
        sigmoids of +-w (L' = (1 + lam) - L from sigmoid(-ws)), so a and b stay inside the open square and keep
        their relative precision next to the faces (to about 1e-6 near the corners, where L - lam or L - 1
        cancels)."""
        lam = self.lam
        L, Lc = (1.0 + lam) * jax.nn.sigmoid(ws), (1.0 + lam) * jax.nn.sigmoid(-ws)
        t, tc = jax.nn.sigmoid(wt), jax.nn.sigmoid(-wt)
        width = jnp.minimum(jnp.minimum(L, Lc), jnp.minimum(1.0, lam))  # a_hi - a_lo
        a, ac = jnp.maximum(0.0, L - lam) + t * width, jnp.maximum(0.0, Lc - lam) + tc * width
        bt, btc = (jnp.maximum(0.0, L - 1.0) + tc * width) / lam, (jnp.maximum(0.0, Lc - 1.0) + t * width) / lam
        a = jnp.where(a <= 0.5, a, 1.0 - ac)
        bt, btc = jnp.where(bt <= 0.5, bt, 1.0 - btc), jnp.where(btc <= 0.5, btc, 1.0 - bt)
        return a, jnp.where(self.flip > 0.5, btc, bt)

    def coordinates(self, a, b, edge: float = 1e-300):
        """Inverse of :meth:`square` (host); s and t clipped ``edge`` inside (0, 1) (a point on a face)."""
        lam, flip = float(self.lam), float(self.flip)
        b_tilde = b if flip == 0.0 else 1.0 - b
        L = a + lam * b_tilde
        lo, hi = max(0.0, L - lam), min(1.0, L)
        s = np.clip(L / (1.0 + lam), edge, 1.0 - edge)
        t = np.clip((a - lo) / max(hi - lo, 1e-300), edge, 1.0 - edge)
        return float(np.log(s) - np.log1p(-s)), float(np.log(t) - np.log1p(-t))


RIDGE_START = 2.0  # chains start at |logit t| <= 2 (t in [0.12, 0.88]): not in the tail of t's logistic prior
RIDGE_CORRELATION = 0.9  # coordinates="auto" aligns the sampler with a kb3-r ridge beyond this |correlation|


def _ridge_slots(model):
    return model.free.index("kb3"), model.free.index("r")


def physical_of(model, w, ridge=None):
    """p = phi(w): sampling coordinates -> physical vector (box coordinates, or along a :class:`Ridge`)."""
    if ridge is None:
        return model.physical(to_solver(model, w))
    i3, ir = _ridge_slots(model)
    p = model.physical(w.at[i3].set(0.0).at[ir].set(0.0))  # kb1 and the nuisances; kb3 and r follow
    rho1 = p[model.free.index("kb1")] if "kb1" in model.free else model.fixed["kb1"]
    a, b = ridge.square(w[i3], w[ir])
    return p.at[i3].set(0.25 * (rho1**2 + (1.0 - rho1**2) * (2.0 * a - 1.0))).at[ir].set(b)


def ridge_of(model, values, covariance, coordinates) -> Ridge | None:
    """The :class:`Ridge` for ``coordinates`` ("box", "ridge", or "auto": a ridge where the fit's kb3-r
    correlation exceeds RIDGE_CORRELATION) from the fit's values and covariance (name -> index order of
    model.names), or None (box coordinates)."""
    if coordinates == "box" or not {"kb3", "r"} <= set(model.free):
        if coordinates == "ridge":
            raise ValueError("coordinates='ridge' needs kb3 and r free (the orthotropic family)")
        return None
    i3, ir = (model.names.index(n) for n in ("kb3", "r"))
    C = np.asarray(covariance, dtype=float)[np.ix_([i3, ir], [i3, ir])]
    ok = np.all(np.isfinite(C)) and C[0, 0] > 0 and C[1, 1] > 0
    corr = C[0, 1] / np.sqrt(C[0, 0] * C[1, 1]) if ok else 0.0
    if coordinates == "auto" and abs(corr) <= RIDGE_CORRELATION:
        return None
    lo, hi = _kb3_range(model, values)
    scale = 1.0 / (hi - lo)  # da / dkb3
    Ca = np.diag([scale, 1.0]) @ C @ np.diag([scale, 1.0]) if ok else np.eye(2)
    _, V = np.linalg.eigh(0.5 * (Ca + Ca.T))
    d = V[:, -1]  # the least determined direction in (a, b)
    lam = float(np.clip(abs(d[0]) / max(abs(d[1]), 1e-300), 1e-2, 1e2))
    return Ridge(lam=jnp.asarray(lam), flip=jnp.asarray(1.0 if d[0] * d[1] > 0 else 0.0))


def log_density(w, model, grid, target, weights, noise2, units, log_prior, ridge=None):
    """log pi(phi(w) | data) + log |det dphi/dw| (the prior is uniform in p: its density in w is the Jacobian)."""
    J, p = jax.jacfwd(lambda u: (physical_of(model, u, ridge),) * 2, has_aux=True)(w)
    r = residual_physical(p, model, grid, target, weights)
    out = -0.5 * jnp.sum(r * r) / noise2 + jnp.linalg.slogdet(J)[1]
    if log_prior is not None:
        out = out + log_prior(dict(zip(model.names, p * units)))  # units: the data's scale on force_scale, baselines
    return jnp.where(jnp.isfinite(out), out, -jnp.inf)


@functools.partial(jax.jit, static_argnames=("warmup", "draws", "log_prior", "max_tree_depth"))
def run_chains(
    model, grid, target, weights, noise2, units, w0, inv_mass, keys, ridge, *, warmup, draws, log_prior, max_tree_depth
):
    """Window adaptation then ``draws`` NUTS steps for every chain (rows of w0, keys): positions, log density,
    divergence flags and tree sizes (chains, draws, ...), and each chain's adapted step size."""
    import blackjax  # imported when a sampler is traced, not with fabricfit

    logdensity = functools.partial(
        log_density, model=model, grid=grid, target=target, weights=weights, noise2=noise2, units=units,
        log_prior=log_prior, ridge=ridge,
    )  # fmt: skip

    def chain(key, w):
        k_warm, k_draw = jax.random.split(key)
        adapt = blackjax.window_adaptation(
            blackjax.nuts,
            logdensity,
            is_mass_matrix_diagonal=False,
            initial_inverse_mass_matrix=inv_mass,
            adaptation_info_fn=blackjax.adaptation.base.get_filter_adapt_info_fn(),
            max_num_doublings=max_tree_depth,
        )
        (state, params), _ = adapt.run(k_warm, w, num_steps=warmup)
        step = blackjax.nuts(logdensity, **params).step  # params carry max_num_doublings

        def one(state, k):
            state, info = step(k, state)
            return state, (state.position, state.logdensity, info.is_divergent, info.num_integration_steps)

        _, out = jax.lax.scan(one, state, jax.random.split(k_draw, draws))
        return out, params["step_size"]

    return jax.vmap(chain)(keys, w0)


@jax.jit
def _derived(model, W, ridge):
    """Physical vectors, the eight moments and the entries of M of every draw (chains, draws, k)."""

    def one(w):
        p = physical_of(model, w, ridge)
        f = model.fabric(p)
        return p, f.to_array(), stiffness(f).reshape(-1)

    return jax.vmap(jax.vmap(one))(W)


def sample(
    data,
    family: str = "incompressible-orthotropic",
    *,
    draws: int = 1000,
    chains: int = 4,
    warmup: int = 500,
    seed: int = 0,
    prior: str = "uniform-admissible",
    log_prior=None,
    fixed: dict | None = None,
    nuisances=("force_scale",),
    shared=(),
    scene=None,
    max_tree_depth: int = 10,
    coordinates: str = "auto",
    model_rtol: float = 1e-8,
) -> Posterior:
    """Draws from the posterior of ``family`` (+ nuisances) given ``data`` (a Profiles, or a list fitted
    jointly, as :func:`fabricfit.fit`): ``chains`` NUTS chains of ``warmup`` adaptation steps (below 20 only the
    step size is adapted: blackjax's schedule) then ``draws``
    draws each, from ``seed``. ``prior`` "uniform-admissible" (module docstring); ``log_prior(values)`` (a
    JAX function of the dict name -> physical value) is added to it. ``coordinates``: "box" (each parameter
    mapped on its own), "ridge" (kb3 and r along their ridge, :class:`Ridge`) or "auto" (a ridge where the fit
    correlates kb3 and r beyond 0.9). Returns a :class:`Posterior`."""
    from .api import fit  # the optimum and the Laplace covariance the chains start from

    _check(family, prior, draws, chains, warmup, seed, max_tree_depth, coordinates)
    if coordinates == "ridge" and not {"kb3", "r"} <= set(family_of(family).params) - set(fixed or {}):
        raise ValueError("coordinates='ridge' needs kb3 and r free (the orthotropic family)")
    t_start = time.perf_counter()
    pb = prepare([data], family, fixed=fixed, nuisances=nuisances, shared=shared, scene=scene, model_rtol=model_rtol)
    best = fit(
        data, family, fixed=fixed, nuisances=nuisances, shared=shared, scene=scene, model_rtol=model_rtol,
        consistency=False,
    )  # fmt: skip
    model = _with_fit_resolution(pb.model, best)
    c = float(pb.scales[0])
    p_opt = np.array([best.values[n] for n in model.names], dtype=float)
    scaled = scale_factors(model.names, c)
    p_opt = p_opt / scaled
    noise2 = 1.0 if pb.has_err else max(best.reduced_chi2, np.finfo(float).tiny) / c**2
    w_opt = from_solver(model, np.asarray(model.unconstrained(jnp.asarray(p_opt))))
    ridge = ridge_of(model, best.values, best.covariance, coordinates)
    if ridge is not None:
        w_opt = _ridge_start(model, ridge, best.values, w_opt)
    grid, target, weights = pb.grid, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0])
    units = jnp.asarray(scaled)
    start, J = _at_start(model, grid, target, weights, noise2, units, jnp.asarray(w_opt), ridge, log_prior=log_prior)
    if not np.isfinite(float(start)):
        raise ValueError(
            "the posterior density is -inf at the fit's optimum (a parameter fixed on the admissible boundary, say "
            "kb3 = -1/4, leaves the others no admissible range; or log_prior is -inf there)"
        )
    prior_precision = np.zeros(w_opt.size)
    if ridge is not None:  # logit t, the place along the ridge: its scale is about its logistic prior's (variance
        prior_precision[_ridge_slots(model)[1]] = 0.25  # pi^2/3, curvature 1/2 at t = 1/2), not the data's (~0)
    cov_w = _laplace(np.asarray(J), noise2, prior_precision)
    rng = np.random.default_rng(seed)
    jitter = rng.standard_normal((chains, w_opt.size)) @ np.linalg.cholesky(cov_w).T
    w0 = w_opt + np.clip(0.1 * jitter, -0.5, 0.5)  # near the optimum, not all at it (R-hat needs spread starts)
    keys = jax.random.split(jax.random.key(seed), chains)
    t_chains = time.perf_counter()
    out, step_size = run_chains(
        model, grid, target, weights, noise2, units, jnp.asarray(w0), jnp.asarray(cov_w), keys, ridge,
        warmup=int(warmup), draws=int(draws), log_prior=log_prior, max_tree_depth=int(max_tree_depth),
    )  # fmt: skip
    W, logp, divergent, n_steps = (np.asarray(a) for a in out)
    seconds = dict(fit=t_chains - t_start, chains=time.perf_counter() - t_chains)  # chains: with a first compile
    P, moments, M = (np.asarray(a) for a in _derived(model, jnp.asarray(W), ridge))
    return Posterior.from_draws(
        names=list(model.names),
        family=model.family.name,
        values=P * scaled,
        moments=moments,
        stiffness=M,
        log_density=logp,
        divergent=divergent,
        integration_steps=n_steps,
        step_size=np.asarray(step_size),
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
            ridge=None if ridge is None else dict(lam=float(ridge.lam), flip=bool(float(ridge.flip))),
            noise_variance=float(noise2 * c**2),
            seconds=seconds,
        ),  # fmt: skip
    )


@functools.partial(jax.jit, static_argnames="log_prior")
def _at_start(model, grid, target, weights, noise2, units, w, ridge, log_prior):
    """The log density at the start w and J_w = d r / d w there (one compiled program)."""
    J = jax.jacfwd(lambda u: residual_physical(physical_of(model, u, ridge), model, grid, target, weights))(w)
    return log_density(w, model, grid, target, weights, noise2, units, log_prior, ridge), J


def _kb3_range(model, values) -> tuple[float, float]:
    """kb3's admissible [lo, hi] at the values' kb1 (or the held one): the family's range, whose place a is."""
    kb1 = values["kb1"] if "kb1" in values else float(model.fixed["kb1"])
    lo, hi, _ = model.family.admissible_range("kb3", {"kb1": kb1})
    return float(lo), float(hi)


def _ridge_start(model, ridge, values, w):
    """The box start ``w`` with its kb3 and r entries replaced by their ridge coordinates."""
    lo, hi = _kb3_range(model, values)
    a = np.clip((values["kb3"] - lo) / (hi - lo), 0.0, 1.0)
    i3, ir = _ridge_slots(model)
    w = np.array(w, dtype=float)
    w[i3], w[ir] = ridge.coordinates(float(a), float(np.clip(values["r"], 0.0, 1.0)), edge=EDGE)
    w[ir] = np.clip(w[ir], -RIDGE_START, RIDGE_START)  # an optimum at an end of the segment: start inside it
    return w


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
        dataclasses.replace(m, n_k=int(d["resolution"]["n_k"]), tail=float(d["resolution"]["tail"]))
        if m.scene.has_base
        else m
        for m, d in zip(parts_of(model), r.datasets)
    ]
    return parts[0] if len(parts) == 1 else with_parts(model, parts)


def _check(family, prior, draws, chains, warmup, seed, max_tree_depth, coordinates):
    if coordinates not in ("auto", "box", "ridge"):
        raise ValueError(f"coordinates must be 'auto', 'box' or 'ridge', got {coordinates!r}")
    name = getattr(family, "name", family)
    if name not in ("incompressible-orthotropic", "orthotropic"):
        raise ValueError(
            f"sampling the {name} family is not supported: its uniform prior is not proper (general: k0 is "
            "unbounded; rotated: phi is periodic); use the orthotropic families"
        )
    if prior not in PRIORS:
        raise ValueError(f"unknown prior {prior!r}: choose one of {', '.join(PRIORS)} (and add log_prior=...)")
    for k, v, lo in (
        ("draws", draws, 1),
        ("chains", chains, 1),
        ("warmup", warmup, 1),
        ("max_tree_depth", max_tree_depth, 1),
    ):
        if not isinstance(v, (int, np.integer)) or v < lo:
            raise ValueError(f"{k} must be an integer >= {lo}, got {v!r}")
    if not isinstance(seed, (int, np.integer)):
        raise ValueError(f"seed must be an integer, got {seed!r}")
