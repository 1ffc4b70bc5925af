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

import contextlib
import dataclasses
import functools
import inspect
import json
import re
import time
import types
import warnings
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import _families
from ._admissible import admissibility_margin
from ._families import Family, _kb1_bound, family, starts
from ._fabric import FIELDS, Fabric
from ._response import spectral_resolution, stress
from ._scenes import HalfPlane, Layer
from ._stiffness import stiffness

SOLVERS = ("lm", "lbfgs", "adam", "projected-adam")
NUISANCES = ("force_scale", "offset", "baseline")
CPU_MAX_BATCH = 512  # fits per device in one vmapped solve on the CPU backend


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
        p = self.family.to_physical(full, self.fixed)
        return jnp.concatenate([jnp.stack([p[n] for n in self.free]) if nf else jnp.zeros(0), z[nf:]])

    def unconstrained(self, p):
        nf = len(self.free)
        vals = {**self.family.neutral, **self.fixed, **{n: p[i] for i, n in enumerate(self.free)}}
        z = self.family.from_physical(vals, self.fixed)
        return jnp.concatenate([jnp.stack([z[n] for n in self.free]) if nf else jnp.zeros(0), jnp.asarray(p[nf:], dtype=float)])

    def project(self, p):
        """Euclidean projection of a physical vector onto the admissible set (orthotropic families;
        nuisances unchanged): (kb1, kb3) onto {(2 kb1^2 - 1)/4 <= kb3 <= 1/4} (the foot on the parabola
        solves x^3/2 + (3/4 - kb3) x - kb1 = 0, by Newton), |kb1| < bound, r into (0, 1)."""
        eps = 1e-9
        nf = len(self.free)
        q = {n: p[i] for i, n in enumerate(self.free)}
        if "kb1" in q and "kb3" in q:
            x0, y0 = q["kb1"], q["kb3"]
            x = x0
            for _ in range(30):
                x = x - (0.5 * x**3 + (0.75 - y0) * x - x0) / (1.5 * x**2 + 0.75 - y0)
            x = jnp.clip(x, -1.0 + eps, 1.0 - eps)
            below = y0 < 0.5 * x0**2 - 0.25
            above = y0 > 0.25
            xa = jnp.clip(x0, -1.0 + eps, 1.0 - eps)
            q["kb1"] = jnp.where(below, x, jnp.where(above, xa, x0))
            q["kb3"] = jnp.where(below, 0.5 * x**2 - 0.25, jnp.where(above, 0.25, y0))
            q["kb1"] = jnp.clip(q["kb1"], -1.0 + eps, 1.0 - eps)
        elif "kb1" in q:
            b = _kb1_bound(self.fixed)
            q["kb1"] = jnp.clip(q["kb1"], -b + eps, b - eps)
        elif "kb3" in q:
            q["kb3"] = jnp.clip(q["kb3"], (2 * self.fixed["kb1"] ** 2 - 1) / 4, 0.25)
        if "r" in q:
            q["r"] = jnp.clip(q["r"], eps, 1.0 - eps)
        return jnp.concatenate([jnp.stack([q[n] for n in self.free]) if nf else jnp.zeros(0), p[nf:]])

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
    _check_fixed(fam, fixed)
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


def _check_fixed(fam, fixed):
    """Fixed family values must lie in the admissible range (kb0 = 1): one-line error otherwise."""
    for n, v in fixed.items():
        v = float(v)
        if not np.isfinite(v):
            raise ValueError(f"fixed {n} is not finite: {v}")
        lo, hi, closed = _families.admissible_range(n, kb1=fixed.get("kb1") if n == "kb3" else None)
        lo, hi = float(lo), float(hi)
        if not ((lo <= v <= hi) if closed else (lo < v < hi)):
            raise ValueError(f"fixed {n} = {v:g} is inadmissible: it must lie in {'[' if closed else '('}{lo:g}, {hi:g}{']' if closed else ')'}")


def _neutral_vector(model):
    p = [model.family.neutral[n] for n in model.free]
    if "force_scale" in model.nuisances:
        p.append(1.0)
    if "offset" in model.nuisances:
        p.append(0.0)
    if "baseline" in model.nuisances:
        p += [0.0] * model.n_depths
    return jnp.asarray(p, dtype=float)


@functools.partial(jax.jit, static_argnums=1)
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
    depths: list = dataclasses.field(default_factory=list)
    resolution: dict = dataclasses.field(default_factory=dict)

    @property
    def fabric(self) -> Fabric:
        return Fabric(**{k: jnp.asarray(v) for k, v in self.moments.items()})

    def predict(self, x, depths=None):
        """The fitted model sigma_yy, shape (len(depths), len(x)), at the resolution the fit used:
        s sigma_yy(fabric, scene, x - x0, depth) + b_depth. ``depths`` defaults to the fitted
        depths; with per-depth baselines only those depths have a baseline, so no others are allowed."""
        du = np.asarray(self.depths if depths is None else depths, dtype=float).reshape(-1)
        base = np.zeros(du.size)
        if any(n.startswith("baseline[") for n in self.names):
            fitted = np.asarray(self.depths, dtype=float)
            idx = [int(np.argmin(np.abs(fitted - d))) for d in du]
            if not np.allclose(fitted[idx], du, rtol=1e-12, atol=0):
                raise ValueError("this fit has per-depth baselines: predict only at its fitted depths")
            base = np.array([self.values[f"baseline[{i}]"] for i in idx])
        scene = _scene_from_dict(self.scene)
        opts = dict(n_k=int(self.resolution["n_k"]), tail=float(self.resolution["tail"])) if isinstance(scene, Layer) else {}
        x0 = self.values.get("offset", 0.0)
        s = np.asarray(stress(self.fabric, scene, jnp.asarray(x, dtype=float) - x0, jnp.asarray(du), **opts).yy)
        return self.values.get("force_scale", 1.0) * s + base[:, None]

    def compare(self, fabric: Fabric) -> dict:
        """The fit against a known fabric (e.g. the moments measured from a packing's contacts):
        name -> (known, fitted, standard error) for kb1/kb0, kb3/kb0 and r = k0/(k0 + kb0) (the
        uniform k_perp/k_par ratio of :meth:`Fabric.with_ratio`; 2/3 for incompressible grains)."""
        f = fabric.scale(1.0 / float(fabric.kb0))
        m, e, C = self.moments, self.moment_errors, np.asarray(self.moment_covariance)
        out = {"kb1": (float(f.kb1), m["kb1"], e["kb1"]), "kb3": (float(f.kb3), m["kb3"], e["kb3"])}
        # r = k0 / (k0 + kb0) with kb0 = 1: dr/dk0 = 1/(1 + k0)^2 (kb0 is fixed at 1)
        r_fit = m["k0"] / (m["k0"] + m["kb0"])
        r_err = self.errors["r"] if "r" in self.errors else float(np.sqrt(max(C[0, 0], 0.0))) / (1 + m["k0"]) ** 2
        out["r"] = (float(f.k0) / (float(f.k0) + 1.0), r_fit, r_err)
        return out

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
            if np.isfinite(self.errors[n]):
                lines.append(f"    {n:14s} = {self.values[n]: .8g} +/- {self.errors[n]:.3g}   (1-sigma interval [{lo:.6g}, {hi:.6g}])")
            else:
                lines.append(f"    {n:14s} = {self.values[n]: .8g} +/- inf   (not determined, see below: fabricfit.profile(data, {n!r}, ...) "
                             "gives the values the data allow)")
        lines.append("[[Moments]] (delta method; inf: changes along a direction the data do not determine)")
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


def _scene_from_dict(d):
    kw = {k: v for k, v in d.items() if k != "type"}
    return Layer(**kw) if d["type"] == "layer" else HalfPlane(**kw)


def _forward_jacobian(f):
    """``f(v, *args)`` with a JVP that materialises J = df/dv by forward mode (one column per entry of
    v; no derivative in ``args``), so the solvers' linearisation and transpose reduce to products
    with J. Measured on the bundled layer (orthotropic + force scale): Levenberg-Marquardt compiles
    in 26 s instead of 87 s and runs in 0.8 s instead of 1.4 s (x86_64, 2 cores)."""
    g = jax.custom_jvp(f)

    @g.defjvp
    def _jvp(primals, tangents):
        v, *args = primals
        J, out = jax.jacfwd(lambda u: (f(u, *args), f(u, *args)), has_aux=True)(v)
        return out, J @ tangents[0]

    return g


@_forward_jacobian
def _residual(z, model, grid, target, weights):
    """Weighted residuals r(z) = (model - data) / err in the unconstrained coordinates z."""
    return (model.predict(model.physical(z), grid) - target) * weights


@_forward_jacobian
def _residual_physical(p, model, grid, target, weights):
    """Weighted residuals in the physical parameters p (the projected solver's coordinates)."""
    return (model.predict(p, grid) - target) * weights


def _chi2(model, z, grid, target, weights):
    r = _residual(z, model, grid, target, weights)
    return jnp.sum(r * r)


@functools.partial(jax.jit, static_argnames=("rtol", "atol", "max_steps"))
def _solve_lm(model, z0, grid, target, weights, rtol, atol, max_steps):
    """optimistix Levenberg-Marquardt from each row of z0 (vmapped): (z, converged, steps)."""
    import optimistix as optx

    solver = optx.LevenbergMarquardt(rtol=rtol, atol=atol)

    def run(z):
        sol = optx.least_squares(lambda zz, _: _residual(zz, model, grid, target, weights), solver, z, max_steps=max_steps, throw=False)
        return sol.value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"]

    return jax.vmap(run)(z0)


@functools.partial(jax.jit, static_argnames=("name", "rtol", "max_steps", "learning_rate"))
def _solve_optax(model, z0, grid, target, weights, name, rtol, max_steps, learning_rate):
    """optax on chi^2/2, vmapped over the rows of z0: "lbfgs" (L-BFGS with its zoom line search) and
    "adam" (cosine schedule) in the unconstrained coordinates; "projected-adam" in the physical
    parameters, each step followed by the projection onto the admissible set (:meth:`Model.project`)."""
    import optax

    projected = name == "projected-adam"

    def loss(v):
        r = (_residual_physical if projected else _residual)(v, model, grid, target, weights)
        return 0.5 * jnp.sum(r * r)

    if name == "lbfgs":
        opt = optax.lbfgs()
    else:
        opt = optax.adam(optax.cosine_decay_schedule(learning_rate, max_steps, 1e-3))
    vg = optax.value_and_grad_from_state(loss) if name == "lbfgs" else jax.value_and_grad(loss)

    def run(z0):
        v0 = model.project(model.physical(z0)) if projected else z0

        def step(carry):
            v, state, i, prev, _ = carry
            if name == "lbfgs":
                val, g = vg(v, state=state)
                upd, state = opt.update(g, state, v, value=val, grad=g, value_fn=loss)
            else:
                val, g = vg(v)
                upd, state = opt.update(g, state, v)
            v = optax.apply_updates(v, upd)
            if projected:
                v = model.project(v)
            return v, state, i + 1, val, jnp.abs(prev - val) <= rtol * jnp.abs(val) + 1e-300

        def cond(carry):
            return (carry[2] < max_steps) & ~carry[4]

        v, _, i, _, done = jax.lax.while_loop(cond, step, (v0, opt.init(v0), 0, jnp.inf, False))
        return (model.unconstrained(v) if projected else v), done, i

    return jax.vmap(run)(z0)


def _solve(model, z0, grid, target, weights, solver, rtol, atol, max_steps, learning_rate):
    if solver == "lm":
        return _solve_lm(model, z0, grid, target, weights, rtol=rtol, atol=atol, max_steps=max_steps)
    return _solve_optax(model, z0, grid, target, weights, name=solver, rtol=rtol, max_steps=max_steps, learning_rate=learning_rate)


@functools.partial(jax.jit, static_argnames=("solver", "rtol", "atol", "max_steps", "learning_rate"))
def _solve_batch(model, z0, grid, target, weights, solver, rtol, atol, max_steps, learning_rate):
    """Every dataset of a batch: rows of z0 (batch, starts, n), target and weights (batch, points).
    Returns (z, converged, steps, chi2), each with leading axes (batch, starts)."""

    def one(z, t, w):
        zs, ok, steps = _solve(model, z, grid, t, w, solver, rtol, atol, max_steps, learning_rate)
        return zs, ok, steps, jax.vmap(lambda zz: _chi2(model, zz, grid, t, w))(zs)

    return jax.vmap(one)(z0, target, weights)


LM_PASS_STEPS = 25  # Levenberg-Marquardt steps per pass of a batch (see _solve_in_passes)
MIN_PAIRS_TO_COMPACT = 64  # smaller batches (and every single fit) run in one pass


def _solve_in_passes(model, z, grid, targets, weights, solve_kw):
    """:func:`_solve_batch` for LM in passes of LM_PASS_STEPS steps (numpy results, same shapes).

    A vmapped solve runs every fit for as long as its slowest one; fits whose optimum lies on the
    admissible boundary converge only linearly there (the face coordinate's derivative vanishes),
    so after each pass the (dataset, start) pairs that have not converged continue from where
    they stopped, LM restarted, in a compacted batch of just them (one extra compilation), until
    they converge or ``max_steps`` (rounded up to whole passes) are spent. Each pair's path does
    not depend on the batch it is in. Batches of fewer than MIN_PAIRS_TO_COMPACT (dataset, start)
    pairs — every single :func:`fit` — and the first-order solvers (whose schedules would
    restart) run in one pass of ``max_steps``.
    """
    max_steps = solve_kw["max_steps"]
    n_pairs = z.shape[0] * z.shape[1]
    if solve_kw["solver"] != "lm" or max_steps <= LM_PASS_STEPS or n_pairs < MIN_PAIRS_TO_COMPACT:
        return tuple(np.array(a) for a in jax.block_until_ready(_solve_batch(model, z, grid, targets, weights, **solve_kw)))
    kw = dict(solve_kw, max_steps=LM_PASS_STEPS)
    zs, ok, steps, chis = (np.array(a) for a in jax.block_until_ready(_solve_batch(model, z, grid, targets, weights, **kw)))
    S = ok.shape[1]
    targets_np, weights_np = np.asarray(targets), np.asarray(weights)
    chunk = max(8, n_pairs // 8)
    for _ in range(-(-max_steps // LM_PASS_STEPS) - 1):
        todo = np.flatnonzero(~ok.reshape(-1))
        if todo.size == 0:
            break
        for start in range(0, todo.size, chunk):
            idx = todo[start:start + chunk]
            pad = np.concatenate([idx, np.repeat(idx[-1:], chunk - idx.size)])
            b, s_ = np.divmod(pad, S)
            z2, ok2, st2, ch2 = (np.array(a)[:, 0] for a in jax.block_until_ready(_solve_batch(
                model, jnp.asarray(zs[b, s_][:, None]), grid, jnp.asarray(targets_np[b]), jnp.asarray(weights_np[b]), **kw)))
            b, s_, k = b[: idx.size], s_[: idx.size], slice(0, idx.size)
            zs[b, s_], ok[b, s_], chis[b, s_] = z2[k], ok2[k], ch2[k]
            steps[b, s_] += st2[k]
    return zs, ok, steps, chis


@jax.jit
def _physical_and_signature(model, zs):
    """Physical parameters of every (dataset, start) and the signature the starts are compared by: the
    fabric's moments and the nuisances (parameters may differ by a symmetry of the same fabric, e.g.
    phi + pi/2 with -kb1 in the rotated family)."""
    nf = len(model.free)

    def one(z):
        p = model.physical(z)
        return p, jnp.concatenate([model.fabric(p).to_array(), p[nf:]])

    return jax.vmap(jax.vmap(one))(zs)


@jax.jit
def _derivatives(model, p, grid, target, weights):
    """Everything the analysis needs at the optimum p of each dataset (vmapped over p, target, weights):
    the residual Jacobian J = d r / d p, chi^2, the moments and M with their Jacobians, the margin."""

    def one(q, t, w):
        res = lambda u: (model.predict(u, grid) - t) * w
        fab = lambda u: model.fabric(u).to_array()
        Mf = lambda u: stiffness(model.fabric(u)).reshape(-1)
        r = res(q)
        return dict(J=jax.jacfwd(res)(q), chi2=jnp.sum(r * r), moments=fab(q), G=jax.jacfwd(fab)(q),
                    M=Mf(q), GM=jax.jacfwd(Mf)(q), margin=admissibility_margin(model.fabric(q)))

    return jax.vmap(one)(p, target, weights)


def _check_solver(solver, family_name, n_starts):
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}: choose one of {', '.join(SOLVERS)}")
    if solver == "projected-adam" and family_name == "general":
        raise ValueError("the projected solver needs an orthotropic family (the general family's admissible set is a "
                         "Toeplitz cone with no cheap projection): use solver='lm', 'lbfgs' or 'adam'")
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")


@functools.lru_cache(maxsize=1)
def _versions():
    from importlib.metadata import PackageNotFoundError, version

    out = {"jax": jax.__version__, "numpy": np.__version__}
    for pkg in ("fabricfit", "optax", "optimistix"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover - not installed
            pass
    return out


def _data_arrays(data):
    target = np.asarray(data.sigma_yy, dtype=float)
    weights = 1.0 / np.asarray(data.sigma_err, dtype=float) if data.sigma_err is not None else np.ones_like(target)
    return target, weights


def _shard_batch(*arrays):
    """Split the leading (dataset) axis of each array across every JAX device (a 1-D mesh "batch"), so the
    jitted batch solver runs data-parallel on several CPUs, GPUs or hosts; unchanged on one device."""
    devices = jax.devices()
    if len(devices) == 1 or arrays[0].shape[0] % len(devices):
        return arrays
    from jax.sharding import Mesh, NamedSharding, PartitionSpec

    mesh = Mesh(np.asarray(devices), ("batch",))
    return tuple(jax.device_put(a, NamedSharding(mesh, PartitionSpec("batch", *([None] * (a.ndim - 1))))) for a in arrays)


def _fit_batch(model, grid, targets, weights, has_err, z0, solve_kw, model_rtol, identify_tol, n_starts, t_setup):
    """Solve and analyse a batch of datasets that share ``model`` and ``grid``: (model, FitResults); the
    returned model carries the resolution a layer's optima needed (later batches start from it)."""
    B = targets.shape[0]
    t1 = time.perf_counter()
    z0b = jnp.broadcast_to(z0, (B,) + z0.shape)
    targets, weights, z0b = _shard_batch(targets, weights, z0b)

    def solved(z):
        zs, ok, steps, chis = _solve_in_passes(model, z, grid, targets, weights, solve_kw)
        chis = np.where(np.isfinite(chis), chis, np.inf)
        ps, sig = map(np.asarray, _physical_and_signature(model, jnp.asarray(zs)))
        return zs, ok, steps, chis, np.argmin(chis, axis=1), ps, sig

    zs, ok, steps, chis, best, ps, sig = solved(z0b)
    rows = np.arange(B)
    if isinstance(model.scene, Layer):  # an optimum may need a finer resolution than the start did
        need, tail = model.n_k, model.tail
        x_np, d_np = np.asarray(grid[1]), np.asarray(grid[0])
        for moments in sig[rows, best, : len(FIELDS)]:  # the signature starts with the fabric's moments
            n_b, t_b = spectral_resolution(Fabric.from_array(moments), model.scene, x_np, d_np, model_rtol)
            if n_b > need:
                need, tail = n_b, t_b
        if need > model.n_k:
            model = dataclasses.replace(model, n_k=need, tail=tail)
            zs, ok, steps, chis, best, ps, sig = solved(zs)
    t2 = time.perf_counter()
    p_best = ps[rows, best]
    d = jax.tree.map(np.asarray, _derivatives(model, jnp.asarray(p_best), grid, targets, weights))
    results = _analyse(model, d, has_err, p_best, identify_tol)
    t3 = time.perf_counter()
    # everything shared by the batch, brought to the host once
    shared = dict(family=model.family.name, names=list(model.names), solver=solve_kw["solver"], starts=int(n_starts),
                  scene=_scene_dict(model.scene), versions=dict(_versions()),
                  seconds={"setup": t_setup, "solve (incl. compile)": (t2 - t1) / B, "analysis": (t3 - t2) / B,
                           "total": t_setup + (t3 - t1) / B},
                  depths=[float(v) for v in np.asarray(grid[0])], resolution={"n_k": int(model.n_k), "tail": float(model.tail)})
    sig_best = sig[rows, best]
    close = np.abs(sig - sig_best[:, None, :]) <= 1e-4 * (1 + np.abs(sig_best[:, None, :]))
    agree = np.all(np.isfinite(chis), axis=1) & np.all(close, axis=(1, 2))
    converged, steps = ok[rows, best], steps[rows, best]
    out = []
    for b, result in enumerate(results):
        res = FitResult(
            status="converged" if converged[b] else "max_steps", converged=bool(converged[b]), steps=int(steps[b]),
            starts_agree=bool(agree[b]), **_copy_shared(shared), **result,
        )
        if not agree[b]:
            res.warnings.append("the starts did not agree: the best of them is reported; the problem may have several minima")
        out.append(res)
    return model, out


def _copy_shared(shared):
    """A fresh copy of the batch-wide fields for one FitResult (two levels of plain dicts and lists)."""
    return {k: (dict(v) if isinstance(v, dict) else list(v) if isinstance(v, list) else v) for k, v in shared.items()}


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
    schedule, both in the admissibility bijection's unconstrained coordinates; "projected-adam":
    Adam in the physical parameters, projected onto the admissible set after every step), keeps
    the best, and reports whether the starts agreed. ``fixed`` holds family parameters at given
    values (the rest are free). See the module docstring for the uncertainty and identifiability
    analysis; a direction the data do not determine raises an :class:`IdentifiabilityWarning`.
    """
    (res,) = _fit_many([data], family, fixed=fixed, nuisances=nuisances, scene=scene, solver=solver, n_starts=n_starts,
                       rtol=rtol, atol=atol, max_steps=max_steps, learning_rate=learning_rate, model_rtol=model_rtol,
                       identify_tol=identify_tol, batch_size=1, progress=False)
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

    The datasets must share depths, positions, scene and whether they carry uncertainties (their
    sigma_yy and sigma_err may differ). They are solved ``batch_size`` at a time by one vmapped,
    jitted solver (compiled once: the last batch is padded; at most 512 per CPU device), with a tqdm progress bar over the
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
    out = _fit_many(datasets, family, **{**defaults, **options, "n_starts": n_starts}, batch_size=batch_size, progress=progress)
    counts: dict[str, int] = {}
    for r in out:
        for u in r.undetermined:
            key = re.sub(r" \(relative singular value [^)]*\)", "", u)
            counts[key] = counts.get(key, 0) + 1
    for key, c in counts.items():
        warnings.warn(f"in {c} of {len(out)} fits: {key}", IdentifiabilityWarning, stacklevel=2)
    return out


def _fit_many(datasets, family, *, fixed, nuisances, scene, solver, n_starts, rtol, atol, max_steps, learning_rate,
              model_rtol, identify_tol, batch_size, progress):
    datasets = list(datasets)
    if not datasets:
        raise ValueError("fit_many needs at least one dataset")
    if batch_size < 1:
        raise ValueError(f"batch_size must be >= 1, got {batch_size}")
    _check_solver(solver, family, n_starts)
    t0 = time.perf_counter()
    first = datasets[0]
    scene = scene if scene is not None else first.scene
    for i, d in enumerate(datasets[1:], 1):
        same = (d.n_points == first.n_points and np.array_equal(d.depth, first.depth) and np.array_equal(d.x, first.x))
        if not same:
            raise ValueError(f"dataset {i} ({d.name or d.source}) has other depths or positions than dataset 0: fit_many needs one shape")
        if (d.sigma_err is None) != (first.sigma_err is None):
            raise ValueError(f"dataset {i} ({d.name or d.source}) differs from dataset 0 in whether it carries sigma_err")
        if scene is first.scene and _scene_dict(d.scene) != _scene_dict(first.scene):
            raise ValueError(f"dataset {i} ({d.name or d.source}) has another scene than dataset 0: give scene= to fit them with one")
    model = build_model(first, family, fixed=fixed, nuisances=nuisances, scene=scene, rtol=model_rtol)
    if len(model.names) >= first.n_points:
        raise ValueError(f"{first.n_points} data points cannot determine {len(model.names)} free parameters")
    grid = tuple(jnp.asarray(g) for g in first.grid())
    targets, weights = map(np.stack, zip(*(_data_arrays(d) for d in datasets)))
    has_err = first.sigma_err is not None
    z0 = _start_vectors(model, n_starts)
    solve_kw = dict(solver=solver, rtol=rtol, atol=atol, max_steps=max_steps, learning_rate=learning_rate)
    t_setup = time.perf_counter() - t0
    n = len(datasets)
    n_dev = jax.device_count()
    bs = min(batch_size, n)
    if jax.default_backend() == "cpu":  # XLA:CPU stalls on larger vmapped LM batches (measured: 512 fits 1.8 s, 1024 > 400 s)
        bs = min(bs, CPU_MAX_BATCH * n_dev)
    if n > 1 and n_dev > 1:  # whole batches per device: round the batch up to a multiple of the device count
        bs = -(-bs // n_dev) * n_dev
    if progress is False:  # fit(): no bar, and no tqdm import (tqdm.auto warns in kernels without ipywidgets)
        bar = contextlib.nullcontext(types.SimpleNamespace(update=lambda k: None))
    else:
        from tqdm.auto import tqdm

        bar = tqdm(total=n, desc=f"fabricfit fit_many ({family})", unit="fit", disable=None if progress is None else False, leave=False)
    out = []
    with bar as bar:
        for start in range(0, n, bs):
            stop = min(start + bs, n)
            t = np.concatenate([targets[start:stop], np.repeat(targets[stop - 1:stop], bs - (stop - start), axis=0)])
            w = np.concatenate([weights[start:stop], np.repeat(weights[stop - 1:stop], bs - (stop - start), axis=0)])
            model, res = _fit_batch(model, grid, jnp.asarray(t), jnp.asarray(w), has_err, z0, solve_kw, model_rtol, identify_tol,
                             n_starts, t_setup / n)
            out += res[: stop - start]
            bar.update(stop - start)
    return out


def _undetermined(names, rel, vt, norms, identify_tol, scene):
    """The directions of parameter space whose relative singular value is below ``identify_tol``, in words,
    with what would determine them (notebook 03: a half-plane's sigma_yy depends on M only through the
    directional compliance, whatever the force angle; a no-slip base separates kb3 from r, a frictionless
    one does not)."""
    if isinstance(scene, Layer) and scene.base == "no-slip":
        advice = "fix one of these parameters, or add depths nearer the base (where the base's reflection separates them)"
    elif isinstance(scene, Layer):
        advice = "fix one of these parameters, or add data over a no-slip base (a frictionless base does not separate them)"
    else:
        advice = ("fix one of these parameters, or add finite-depth data over a no-slip base (half-plane profiles do not "
                  "separate them at any force angle)")
    out = []
    for s, v in zip(rel, vt):
        if s < identify_tol:
            kind = "not determined" if s < 1e-8 else "poorly determined"
            comb = v / norms
            comb = comb / np.max(np.abs(comb))
            terms = " ".join(f"{c:+.3g}·{names[i]}" for i, c in enumerate(comb) if abs(c) > 0.01)
            out.append(
                f"these data fix only combinations of {', '.join(names[i] for i, c in enumerate(comb) if abs(c) > 0.01)}: "
                f"the direction {terms} is {kind} (relative singular value {s:.1e}); {advice}"
            )
    return out


def _analyse(model, d, has_err, P, identify_tol):
    """Covariance, correlations, delta-method moments and M, identifiability, boundary, for a batch:
    ``d`` holds :func:`_derivatives` with a leading dataset axis, ``P`` (batch, k) the optima. The linear
    algebra runs once on the stacked arrays (numpy); one dict of FitResult fields per dataset."""
    J, chi2 = d["J"], np.asarray(d["chi2"], dtype=float)
    B, n, k = J.shape
    dof = n - k
    red = chi2 / dof if dof > 0 else np.full(B, np.nan)
    norms = np.linalg.norm(J, axis=1)
    norms = np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(J / norms[:, None, :], full_matrices=False)
    top = sv[:, :1]
    rel = np.divide(sv, top, out=sv.copy(), where=top > 0)
    cov = np.linalg.pinv(np.swapaxes(J, 1, 2) @ J, rcond=1e-15, hermitian=True)
    if not has_err:
        cov = cov * red[:, None, None]
    err = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov / (err[:, :, None] * err[:, None, :]))
    G, GM = d["G"], d["GM"]
    cov_k = G @ cov @ np.swapaxes(G, 1, 2)
    moment_err = np.sqrt(np.clip(np.diagonal(cov_k, axis1=1, axis2=2), 0, None))
    M_err = np.sqrt(np.clip(np.diagonal(GM @ cov @ np.swapaxes(GM, 1, 2), axis1=1, axis2=2), 0, None))
    # a quantity that changes along a direction the data do not determine at all (relative singular
    # value < 1e-8) has no finite error: the pseudo-inverse would silently drop that direction
    moment_err, M_err = moment_err.copy(), M_err.copy()
    for b in np.flatnonzero(np.any(rel < 1e-8, axis=1)):
        for v in vt[b][rel[b] < 1e-8]:
            comb = v / norms[b]
            comb = comb / np.max(np.abs(comb))
            err[b, np.abs(comb) > 1e-6] = np.inf
            for out_err, D in ((moment_err, G[b]), (M_err, GM[b])):
                out_err[b, np.abs(D @ comb) > 1e-6] = np.inf
    margin = np.asarray(d["margin"], dtype=float)
    names = model.names
    columns = {nm: P[:, i] for i, nm in enumerate(names)}
    lo_hi = [_admissible_range(nm, columns, model) for nm in names]
    lo = np.stack([np.broadcast_to(np.asarray(a, dtype=float), (B,)) for a, _ in lo_hi], axis=1)
    hi = np.stack([np.broadcast_to(np.asarray(b, dtype=float), (B,)) for _, b in lo_hi], axis=1)
    finite = np.isfinite(err)
    below, above = finite & (P - err < lo), finite & (P + err > hi)
    iv_lo, iv_hi = np.maximum(P - err, lo), np.minimum(P + err, hi)  # an undetermined one: the whole range
    poor = np.any(rel < identify_tol, axis=1)
    (P_l, err_l, cov_l, corr_l, mom_l, merr_l, covk_l, M_l, Merr_l, chi2_l, red_l, rel_l, margin_l, lo_l, hi_l, ivlo_l,
     ivhi_l) = (a.tolist() for a in (P, err, cov, corr, d["moments"], moment_err, cov_k, d["M"].reshape(B, 3, 3),
                                     M_err.reshape(B, 3, 3), chi2, red, rel, margin, lo, hi, iv_lo, iv_hi))
    out = []
    for b in range(B):
        values = dict(zip(names, P_l[b]))
        one_sided = []
        for i in np.flatnonzero(below[b] | above[b]):
            nm, v, e = names[i], P_l[b][i], err_l[b][i]
            one_sided.append(f"{nm}: the 1-sigma interval {v:.4g} +/- {e:.2g} reaches the admissible boundary "
                             f"({lo_l[b][i] if below[b, i] else hi_l[b][i]:.4g}); the interval is cut there (one-sided); "
                             f"fabricfit.profile(data, {nm!r}, ...) gives its profile-likelihood interval")
        out.append(dict(
            values=values, errors=dict(zip(names, err_l[b])),
            covariance=cov_l[b], correlation=corr_l[b],
            moments=dict(zip(FIELDS, mom_l[b])), moment_errors=dict(zip(FIELDS, merr_l[b])),
            moment_covariance=covk_l[b],
            stiffness=M_l[b], stiffness_errors=Merr_l[b],
            chi2=chi2_l[b], dof=int(dof), reduced_chi2=red_l[b],
            singular_values=rel_l[b], undetermined=_undetermined(names, rel[b], vt[b], norms[b], identify_tol, model.scene) if poor[b] else [],
            at_boundary=margin_l[b] < 1e-6, admissibility_margin=margin_l[b],
            intervals={nm: [ivlo_l[b][i], ivhi_l[b][i]] for i, nm in enumerate(names)}, warnings=one_sided,
        ))
    return out


def _admissible_range(name, values, model):
    """(lo, hi) of one free parameter of ``model`` given the others' ``values`` (scalars or arrays over a
    batch): kb1's range depends on kb3 only when kb3 is held; unbounded for nuisances and the general family."""
    if model.family.name == "general":
        return -np.inf, np.inf
    vals = {**{k: np.asarray(v, dtype=float) for k, v in model.fixed.items()}, **values}
    lo, hi, _ = _families.admissible_range(name, kb1=vals.get("kb1") if name == "kb3" else None,
                                           kb3=model.fixed.get("kb3") if name == "kb1" else None)
    return lo, hi


@dataclasses.dataclass
class Profile:
    """Profile likelihood of one family parameter: chi^2 minimised over all the others at each value.

    ``interval`` is {value : chi^2 - min chi^2 <= delta * s} with delta = 1 (68 %; 4 for 95 %) and s = 1
    with measured uncertainties, s = the best fit's reduced chi^2 without; an end that reaches the
    admissible boundary is one-sided there (``lo_bound`` / ``hi_bound``), an end beyond the scanned
    values is NaN.
    """

    name: str
    values: list
    chi2: list
    best_value: float
    best_chi2: float
    scale: float
    admissible: tuple

    def interval(self, delta: float = 1.0) -> tuple[float, float]:
        v, c = np.asarray(self.values), np.asarray(self.chi2)
        inside = (c - self.best_chi2) <= delta * self.scale
        ends = []
        for side in (-1, 1):
            # walk from the best value outwards to the first scanned value outside the level
            order = np.argsort(v) if side == 1 else np.argsort(-v)
            vv, cc, ok = v[order], c[order], inside[order]
            beyond = side * (vv - self.best_value) > 0
            vv, cc, ok = vv[beyond], cc[beyond], ok[beyond]
            prev_v, prev_c = self.best_value, self.best_chi2
            end = np.nan
            for a, b, good in zip(vv, cc, ok):
                if not good:  # linear interpolation of the crossing
                    t = (self.best_chi2 + delta * self.scale - prev_c) / (b - prev_c)
                    end = prev_v + t * (a - prev_v)
                    break
                prev_v, prev_c = a, b
            else:
                bound = self.admissible[0 if side == -1 else 1]
                if vv.size and abs(vv[-1] - bound) <= 1e-9 * max(1.0, abs(bound)):
                    end = bound
            ends.append(float(end))
        return ends[0], ends[1]

    @property
    def lo_bound(self) -> bool:
        return self.interval()[0] == self.admissible[0]

    @property
    def hi_bound(self) -> bool:
        return self.interval()[1] == self.admissible[1]


def profile(data, name: str, values=None, family: str = "incompressible-orthotropic", *, fixed: dict | None = None,
            nuisances=("force_scale",), scene=None, n_values: int = 21, width: float = 4.0, **fit_options) -> Profile:
    """Profile likelihood of the family parameter ``name``: refit every other parameter with ``name``
    held at each of ``values`` (default: ``n_values`` points over best +/- ``width`` standard errors,
    cut to the admissible range and including its ends when reached). Each refit starts from the
    neutral fabric and compiles once for all values (the held value is a leaf of the model)."""
    fixed = dict(fixed or {})
    fam = _families.family(family)
    if name not in fam.params or name in fixed:
        raise ValueError(f"cannot profile {name!r}: it is not a free parameter of family {fam.name!r} ({', '.join(p for p in fam.params if p not in fixed)})")
    if fam.name == "general":
        raise ValueError("profiles are for the orthotropic families (the general family's single moments have no closed admissible range)")
    opts = dict(n_starts=1, **fit_options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        best = fit(data, family, fixed=fixed, nuisances=nuisances, scene=scene, **opts)
    # the range over every value the other parameters may take (kb3: every kb1 the profile may visit)
    lo, hi, _ = _families.admissible_range(name, kb1=fixed.get("kb1") if name == "kb3" else None,
                                           kb3=fixed.get("kb3") if name == "kb1" else None)
    lo, hi = float(lo), float(hi)
    if name == "kb1" and "kb3" not in fixed:
        lo, hi = -1.0 + 1e-6, 1.0 - 1e-6  # |kb1| -> 1 is a columnar, unstable packing
    v0, e0 = best.values[name], best.errors[name]
    if values is None:
        span = width * e0 if np.isfinite(e0) and e0 > 0 else 0.1
        values = np.linspace(max(v0 - span, lo), min(v0 + span, hi), n_values)
    values = np.asarray(values, dtype=float).reshape(-1)
    if np.any(values < lo) or np.any(values > hi):
        raise ValueError(f"profile values of {name} must lie in its admissible range [{lo:g}, {hi:g}]")
    chi2 = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        for v in values:
            r = fit(data, family, fixed={**fixed, name: float(v)}, nuisances=nuisances, scene=scene, **opts)
            chi2.append(r.chi2)
    scale = 1.0 if data.sigma_err is not None else best.reduced_chi2
    c_min = min(best.chi2, min(chi2))
    return Profile(name=name, values=values.tolist(), chi2=chi2, best_value=v0, best_chi2=c_min, scale=scale, admissible=(lo, hi))
