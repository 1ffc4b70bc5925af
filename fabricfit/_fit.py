"""The inverse problem: fabric moments (and nuisances) from measured sigma_yy profiles.

Model: sigma_model(x_i, y_i) = s * sigma_yy(fabric(p), scene, x_i - x0, y_i) + b_{d(i)}, with p the
family's parameters (:mod:`fabricfit._families`), s the force scale, x0 the load offset and b_d
optional per-depth baselines; residuals r_i = (sigma_model - sigma_i) / err_i. The solvers work
in the family's unconstrained coordinates, so every iterate is an admissible fabric.

Uncertainties (at the optimum p*, in physical parameters): J = d r / d p, Cov = (J^T J)^-1,
times chi^2/dof when the data carry no uncertainties; derived quantities (every moment, the
entries of M) by the delta method, Cov_g = G Cov G^T, G = d g / d p. Identifiability from the
singular values of J with unit-norm columns: a direction whose singular value is below
``identify_tol`` times the largest is reported by name as not determined by the data.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import time
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from ._admissible import admissibility_margin
from ._families import Family, family, starts
from ._fabric import FIELDS, Fabric
from ._response import spectral_resolution, stress
from ._scenes import HalfPlane, Layer
from ._stiffness import stiffness

SOLVERS = ("lm", "lbfgs", "adam")
NUISANCES = ("force_scale", "offset", "baseline")


class IdentifiabilityWarning(UserWarning):
    """The data do not determine some combination of the free parameters."""


@functools.partial(jax.tree_util.register_dataclass, data_fields=["scene", "fixed"],
                   meta_fields=["family_name", "free", "nuisances", "n_depths", "n_k", "tail"])
@dataclasses.dataclass(frozen=True)
class Model:
    """What is fitted: the scene, the family, which parameters are free, the nuisances, the resolution.

    A pytree (scene and fixed values are leaves, the rest static), so the jitted solvers compile
    once per problem shape and are reused for every dataset of that shape.
    """

    family_name: str
    scene: Any
    free: tuple[str, ...]
    fixed: dict
    nuisances: tuple[str, ...]
    n_depths: int
    n_k: int = 0
    tail: float = 0.0

    @property
    def family(self) -> Family:
        return family(self.family_name)

    @property
    def names(self) -> tuple[str, ...]:
        """Free parameter names in vector order: family parameters, then nuisances."""
        out = list(self.free)
        if "force_scale" in self.nuisances:
            out.append("force_scale")
        if "offset" in self.nuisances:
            out.append("offset")
        if "baseline" in self.nuisances:
            out += [f"baseline[{d}]" for d in range(self.n_depths)]
        return tuple(out)

    def unpack(self, p):
        """Physical vector -> (family dict incl. fixed values, scale, offset, baselines)."""
        vals = dict(self.fixed)
        i = 0
        for n in self.free:
            vals[n] = p[i]
            i += 1
        scale, offset = 1.0, 0.0
        if "force_scale" in self.nuisances:
            scale = p[i]
            i += 1
        if "offset" in self.nuisances:
            offset = p[i]
            i += 1
        base = p[i:i + self.n_depths] if "baseline" in self.nuisances else jnp.zeros(self.n_depths)
        return vals, scale, offset, base

    def physical(self, z):
        """Unconstrained vector -> physical vector (family transform; nuisances are unconstrained)."""
        nf = len(self.free)
        zf = {n: z[i] for i, n in enumerate(self.free)}
        # fixed family parameters enter the transform at their own unconstrained values
        zfix = self.family.from_physical({**self.family.neutral, **self.fixed})
        full = {n: zf.get(n, zfix[n]) for n in self.family.params}
        p = self.family.to_physical(full)
        return jnp.concatenate([jnp.stack([p[n] for n in self.free]) if nf else jnp.zeros(0), z[nf:]])

    def unconstrained(self, p):
        nf = len(self.free)
        vals = {**self.family.neutral, **self.fixed, **{n: p[i] for i, n in enumerate(self.free)}}
        z = self.family.from_physical(vals)
        return jnp.concatenate([jnp.stack([z[n] for n in self.free]) if nf else jnp.zeros(0), jnp.asarray(p[nf:], dtype=float)])

    def fabric(self, p) -> Fabric:
        vals, _, _, _ = self.unpack(p)
        return self.family.fabric(vals)

    def predict(self, p, grid):
        """Model sigma_yy at the data points; ``grid`` = (depths_u, x_u, i_depth, i_x)."""
        depths_u, x_u, i_d, i_x = grid
        vals, scale, offset, base = self.unpack(p)
        f = self.family.fabric(vals)
        opts = dict(n_k=self.n_k, tail=self.tail) if isinstance(self.scene, Layer) else {}
        s = stress(f, self.scene, x_u - offset, depths_u, **opts).yy
        return scale * s[i_d, i_x] + base[i_d]


def build_model(data, family_name="incompressible-orthotropic", *, fixed=None, nuisances=("force_scale",), scene=None, rtol=1e-8):
    """The smallest model for ``data``: only free parameters are optimised; a half-plane runs no layer solver."""
    fam = family(family_name)
    fixed = dict(fixed or {})
    for n in fixed:
        if n not in fam.params:
            raise ValueError(f"cannot fix {n!r}: family {fam.name!r} has parameters {', '.join(fam.params)}")
    if fam.name == "general" and fixed:
        raise ValueError("the general family cannot fix single moments; choose a narrower family")
    if "kb3" in fixed and "kb1" not in fixed:
        raise ValueError("fixing kb3 needs kb1 fixed too (the admissible range of kb3 depends on kb1)")
    for n in nuisances:
        if n not in NUISANCES:
            raise ValueError(f"unknown nuisance {n!r}: choose from {', '.join(NUISANCES)}")
    scene = scene if scene is not None else data.scene
    if not isinstance(scene, (HalfPlane, Layer)):
        raise ValueError("data have no scene: give scene=HalfPlane(...) or Layer(...)")
    free = tuple(n for n in fam.params if n not in fixed)
    model = Model(fam.name, scene, free, {k: jnp.asarray(float(v)) for k, v in fixed.items()}, tuple(nuisances), len(data.depths))
    if isinstance(scene, Layer):
        grid = data.grid()
        n_k, tail = spectral_resolution(model.fabric(_neutral_vector(model)), scene, grid[1], grid[0], rtol)
        model = dataclasses.replace(model, n_k=max(n_k, 256), tail=tail)
    return model


def _neutral_vector(model):
    p = [model.family.neutral[n] for n in model.free]
    if "force_scale" in model.nuisances:
        p.append(1.0)
    if "offset" in model.nuisances:
        p.append(0.0)
    if "baseline" in model.nuisances:
        p += [0.0] * model.n_depths
    return jnp.asarray(p, dtype=float)


def _start_vectors(model, n_starts):
    out = []
    nz = _neutral_vector(model)
    nf = len(model.free)
    zfix = model.family.from_physical({**model.family.neutral, **model.fixed})
    for z in starts(model.family, n_starts):
        zf = [z.get(n, zfix[n]) for n in model.free]
        out.append(jnp.concatenate([jnp.asarray(zf, dtype=float).reshape(nf), model.unconstrained(nz)[nf:]]))
    return jnp.stack(out)


@dataclasses.dataclass
class FitResult:
    """Values, standard errors, covariance and diagnostics of a fit (JSON round-trip with to_json/from_json)."""

    family: str
    names: list
    values: dict
    errors: dict
    covariance: list
    correlation: list
    moments: dict
    moment_errors: dict
    moment_covariance: list
    stiffness: list
    stiffness_errors: list
    chi2: float
    dof: int
    reduced_chi2: float
    status: str
    converged: bool
    steps: int
    starts: int
    starts_agree: bool
    singular_values: list
    undetermined: list
    at_boundary: bool
    admissibility_margin: float
    intervals: dict
    scene: dict
    solver: str
    seconds: dict
    versions: dict
    warnings: list = dataclasses.field(default_factory=list)

    @property
    def fabric(self) -> Fabric:
        return Fabric(**{k: jnp.asarray(v) for k, v in self.moments.items()})

    def report(self) -> str:
        """A text report in the spirit of lmfit's fit_report."""
        lines = [
            "[[Fit]]",
            f"    family             = {self.family}",
            f"    scene              = {self.scene}",
            f"    solver             = {self.solver}  (status: {self.status}, {self.steps} steps, {self.starts} starts, agree: {self.starts_agree})",
            f"    chi-square         = {self.chi2:.6g}",
            f"    degrees of freedom = {self.dof}",
            f"    reduced chi-square = {self.reduced_chi2:.6g}",
            f"    admissibility margin = {self.admissibility_margin:.3g}" + ("  (AT THE BOUNDARY: errors are one-sided)" if self.at_boundary else ""),
            "[[Variables]]",
        ]
        for n in self.names:
            lo, hi = self.intervals[n]
            lines.append(f"    {n:14s} = {self.values[n]: .8g} +/- {self.errors[n]:.3g}   (1-sigma interval [{lo:.6g}, {hi:.6g}])")
        lines.append("[[Moments]] (delta method)")
        for n in FIELDS:
            lines.append(f"    {n:14s} = {self.moments[n]: .8g} +/- {self.moment_errors[n]:.3g}")
        lines.append("[[Correlations]] (|C| > 0.1)")
        c = np.asarray(self.correlation)
        for i in range(len(self.names)):
            for j in range(i + 1, len(self.names)):
                if abs(c[i, j]) > 0.1:
                    lines.append(f"    C({self.names[i]}, {self.names[j]}) = {c[i, j]: .4f}")
        if self.undetermined:
            lines.append("[[Not determined by these data]]")
            lines += [f"    {u}" for u in self.undetermined]
        for w in self.warnings:
            lines.append(f"[[Warning]] {w}")
        return "\n".join(lines)

    def to_json(self) -> str:
        return json.dumps(dataclasses.asdict(self), indent=1)

    @classmethod
    def from_json(cls, text: str) -> "FitResult":
        return cls(**json.loads(text))


def _scene_dict(scene):
    d = {"type": "layer" if isinstance(scene, Layer) else "halfplane"}
    for k in ("thickness", "base", "force", "angle", "load_width", "sensor_width"):
        if hasattr(scene, k):
            v = getattr(scene, k)
            d[k] = v if (v is None or isinstance(v, str)) else float(np.asarray(v))
    return d


def _residual(model, z, grid, target, weights):
    return (model.predict(model.physical(z), grid) - target) * weights


@functools.partial(jax.jit, static_argnames=("rtol", "atol", "max_steps"))
def _solve_lm(model, z0, grid, target, weights, rtol, atol, max_steps):
    """optimistix Levenberg-Marquardt from each row of z0 (vmapped): (z, converged, steps)."""
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

    def run(z):
        sol = optx.least_squares(lambda zz, _: _residual(model, zz, grid, target, weights), solver, z, max_steps=max_steps, throw=False)
        return sol.value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"]

    return jax.vmap(run)(z0)


@functools.partial(jax.jit, static_argnames=("name", "rtol", "max_steps", "learning_rate"))
def _solve_optax(model, z0, grid, target, weights, name, rtol, max_steps, learning_rate):
    """optax L-BFGS (with its zoom line search) or Adam (cosine schedule) on chi^2/2, vmapped over z0."""
    import optax

    def loss(z):
        r = _residual(model, z, grid, target, weights)
        return 0.5 * jnp.sum(r * r)

    opt = optax.lbfgs() if name == "lbfgs" else optax.adam(optax.cosine_decay_schedule(learning_rate, max_steps, 1e-3))
    vg = optax.value_and_grad_from_state(loss) if name == "lbfgs" else jax.value_and_grad(loss)

    def run(z0):
        def step(carry):
            z, state, i, prev, _ = carry
            if name == "lbfgs":
                v, g = vg(z, state=state)
                upd, state = opt.update(g, state, z, value=v, grad=g, value_fn=loss)
            else:
                v, g = vg(z)
                upd, state = opt.update(g, state, z)
            z = optax.apply_updates(z, upd)
            return z, state, i + 1, v, jnp.abs(prev - v) <= rtol * jnp.abs(v) + 1e-300

        def cond(carry):
            return (carry[2] < max_steps) & ~carry[4]

        z, _, i, _, done = jax.lax.while_loop(cond, step, (z0, opt.init(z0), 0, jnp.inf, False))
        return z, done, i

    return jax.vmap(run)(z0)


def _solve(model, z0, grid, target, weights, solver, rtol, atol, max_steps, learning_rate):
    if solver == "lm":
        return _solve_lm(model, z0, grid, target, weights, rtol=rtol, atol=atol, max_steps=max_steps)
    return _solve_optax(model, z0, grid, target, weights, name=solver, rtol=rtol, max_steps=max_steps, learning_rate=learning_rate)


def fit(
    data,
    family: str = "incompressible-orthotropic",
    *,
    fixed: dict | None = None,
    nuisances=("force_scale",),
    scene=None,
    solver: str = "lm",
    n_starts: int = 4,
    rtol: float = 1e-10,
    atol: float = 1e-12,
    max_steps: int = 200,
    learning_rate: float = 0.05,
    model_rtol: float = 1e-8,
    identify_tol: float = 1e-2,
) -> FitResult:
    """Fit ``family`` (+ nuisances) to the sigma_yy profiles of ``data`` (a :class:`fabricfit.dataset.Profiles`).

    Runs ``n_starts`` deterministic starts (the neutral fabric first) with ``solver`` ("lm":
    optimistix Levenberg-Marquardt; "lbfgs": optax L-BFGS; "adam": optax Adam with a cosine
    schedule), keeps the best, and reports whether the starts agreed. See the module docstring
    for the uncertainty and identifiability analysis.
    """
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}: choose one of {', '.join(SOLVERS)}")
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
    t0 = time.perf_counter()
    model = build_model(data, family, fixed=fixed, nuisances=nuisances, scene=scene, rtol=model_rtol)
    grid = tuple(jnp.asarray(g) for g in data.grid())
    target = jnp.asarray(data.sigma_yy)
    has_err = data.sigma_err is not None
    weights = jnp.asarray(1.0 / data.sigma_err) if has_err else jnp.ones_like(target)
    if len(model.names) >= target.size:
        raise ValueError(f"{target.size} data points cannot determine {len(model.names)} free parameters")
    z0 = _start_vectors(model, n_starts)
    t1 = time.perf_counter()
    solve = functools.partial(_solve, solver=solver, rtol=rtol, atol=atol, max_steps=max_steps, learning_rate=learning_rate)
    zs, ok, steps = jax.block_until_ready(solve(model, z0, grid, target, weights))
    t2 = time.perf_counter()

    def chi2_of(z):
        r = (model.predict(model.physical(z), grid) - target) * weights
        return jnp.sum(r * r)

    chis = np.asarray(jax.vmap(chi2_of)(zs))
    if isinstance(model.scene, Layer):  # the optimum may need a finer resolution than the start did
        need, tail = spectral_resolution(model.fabric(model.physical(zs[int(np.nanargmin(chis))])),
                                         model.scene, np.asarray(grid[1]), np.asarray(grid[0]), model_rtol)
        if need > model.n_k:
            model = dataclasses.replace(model, n_k=need, tail=tail)
            zs, ok, steps = jax.block_until_ready(solve(model, zs, grid, target, weights))
            chis = np.asarray(jax.vmap(chi2_of)(zs))
    chis = np.where(np.isfinite(chis), chis, np.inf)
    best = int(np.argmin(chis))
    p = model.physical(zs[best])
    ps = np.asarray(jax.vmap(model.physical)(zs))
    close = np.abs(ps - ps[best]) <= 1e-4 * (1 + np.abs(ps[best]))
    agree = bool(np.all(close[np.isfinite(chis)]) and np.all(np.isfinite(chis)))
    result = _analyse(model, grid, target, weights, has_err, p, float(chis[best]), identify_tol)
    t3 = time.perf_counter()
    status = "converged" if bool(ok[best]) else "max_steps"
    versions = {"jax": jax.__version__, "numpy": np.__version__}
    try:
        from importlib.metadata import version

        versions["fabricfit"] = version("fabricfit")
    except Exception:  # pragma: no cover - not installed
        pass
    res = FitResult(
        family=model.family.name, names=list(model.names), solver=solver,
        status=status, converged=bool(ok[best]), steps=int(np.asarray(steps)[best]), starts=int(n_starts), starts_agree=agree,
        scene=_scene_dict(model.scene), versions=versions,
        seconds={"setup": t1 - t0, "solve (incl. compile)": t2 - t1, "analysis": t3 - t2, "total": t3 - t0},
        **result,
    )
    if not agree:
        res.warnings.append("the starts did not agree: the best of them is reported; the problem may have several minima")
    for u in res.undetermined:
        warnings.warn(u, IdentifiabilityWarning, stacklevel=2)
    return res


def _analyse(model, grid, target, weights, has_err, p, chi2, identify_tol):
    """Covariance, correlations, delta-method moments and M, identifiability, boundary."""
    res_p = lambda q: (model.predict(q, grid) - target) * weights
    J = np.asarray(jax.jacfwd(res_p)(p))
    n, k = J.shape
    dof = n - k
    red = chi2 / dof if dof > 0 else float("nan")
    norms = np.linalg.norm(J, axis=0)
    norms = np.where(norms > 0, norms, 1.0)
    Jn = J / norms
    _, sv, vt = np.linalg.svd(Jn, full_matrices=False)
    rel = sv / sv[0] if sv.size and sv[0] > 0 else sv
    undetermined = []
    names = model.names
    for s, v in zip(rel, vt):
        if s < identify_tol:
            kind = "not determined" if s < 1e-8 else "poorly determined"
            comb = v / norms
            comb = comb / np.max(np.abs(comb))
            terms = " ".join(f"{c:+.3g}·{names[i]}" for i, c in enumerate(comb) if abs(c) > 0.05)
            undetermined.append(
                f"these data fix only combinations of {', '.join(names[i] for i, c in enumerate(comb) if abs(c) > 0.05)}: "
                f"the direction {terms} is {kind} (relative singular value {s:.1e}); "
                "fix one of these parameters, add layer (finite-depth) data, or load at another force angle"
            )
    cov = np.linalg.pinv(J.T @ J, rcond=1e-15, hermitian=True)
    if not has_err:
        cov = cov * red
    err = np.sqrt(np.clip(np.diag(cov), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = cov / np.outer(err, err)
    fab = lambda q: model.fabric(q).to_array()
    G = np.asarray(jax.jacfwd(fab)(p))
    cov_k = G @ cov @ G.T
    mom = np.asarray(fab(p))
    Mf = lambda q: stiffness(model.fabric(q)).reshape(-1)
    GM = np.asarray(jax.jacfwd(Mf)(p))
    M = np.asarray(Mf(p))
    M_err = np.sqrt(np.clip(np.diag(GM @ cov @ GM.T), 0, None))
    margin = float(admissibility_margin(model.fabric(p)))
    values = {nm: float(v) for nm, v in zip(names, np.asarray(p))}
    intervals, one_sided = {}, []
    for nm, e in zip(names, err):
        lo, hi = _admissible_range(nm, values, model)
        v = values[nm]
        intervals[nm] = [max(v - e, lo), min(v + e, hi)]
        if v - e < lo or v + e > hi:
            one_sided.append(f"{nm}: the 1-sigma interval {v:.4g} +/- {e:.2g} reaches the admissible boundary "
                             f"({lo if v - e < lo else hi:.4g}); the interval is cut there (one-sided)")
    return dict(
        values=values, errors={nm: float(e) for nm, e in zip(names, err)},
        covariance=cov.tolist(), correlation=np.nan_to_num(corr).tolist(),
        moments={f: float(v) for f, v in zip(FIELDS, mom)},
        moment_errors={f: float(np.sqrt(max(cov_k[i, i], 0.0))) for i, f in enumerate(FIELDS)},
        moment_covariance=cov_k.tolist(),
        stiffness=M.reshape(3, 3).tolist(), stiffness_errors=M_err.reshape(3, 3).tolist(),
        chi2=float(chi2), dof=int(dof), reduced_chi2=float(red),
        singular_values=rel.tolist(), undetermined=undetermined,
        at_boundary=margin < 1e-6, admissibility_margin=margin,
        intervals=intervals, warnings=one_sided,
    )


def _admissible_range(name, values, model):
    """(lo, hi) of one family parameter given the others (kb0 = 1); unbounded for nuisances."""
    vals = {**{k: float(v) for k, v in model.fixed.items()}, **values}
    if model.family.name != "general":
        if name == "kb1":
            return -1.0, 1.0
        if name == "kb3":
            return (2 * vals["kb1"] ** 2 - 1) / 4, 0.25
        if name == "r":
            return 0.0, 1.0
    return -np.inf, np.inf
