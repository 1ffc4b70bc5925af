"""Solvers: objects that carry their own settings and minimise chi^2 from a batch of starts.

Each solver's :meth:`~Solver.run` maps start rows ``z0`` (pairs, n), one per (dataset, start) pair with
that dataset's target and weights rows (pairs, points), to a :class:`Solution` (traced: it runs inside
the jitted batch solve; the solver itself is a static, hashable value).

* :class:`LevenbergMarquardt` (the default): one model evaluation (r and J together) per iteration, the
  Jacobian at the optimum handed to the analysis; :class:`OptimistixLM`, optimistix's, for comparison
  (the README's Performance section measures both);
* :class:`LBFGS` (optax, with its zoom line search) and :class:`Adam` (cosine schedule), both in the
  admissibility bijection's unconstrained coordinates;
* :class:`ProjectedAdam`: Adam in the physical parameters, each step followed by the projection onto
  the admissible set (:meth:`fabricfit.fabric.Family.project`; orthotropic families only).

Strings are still accepted wherever a solver is: ``"lm"``, ``"lbfgs"``, ``"adam"``, ``"projected-adam"``
(:func:`as_solver`), and ``"optimistix-lm"``.
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar, NamedTuple

import jax
import jax.numpy as jnp

from .model import residual, residual_and_jacobian, residual_physical

TAU = 1e-3  # the start's damping, relative to the largest diagonal entry of J^T J (Nielsen)
MAX_STEP = 0.5  # the longest LM step in a family coordinate (radians, logits): bounded maps saturate beyond


class Solution(NamedTuple):
    """What a solver's run returns per start: the optimum z (unconstrained), whether it converged, the
    iterations, chi^2 there, the weighted residuals r and their Jacobian J = dr/dp in the physical
    parameters there."""

    z: jax.Array
    converged: jax.Array
    steps: jax.Array
    chi2: jax.Array
    jacobian: jax.Array
    residuals: jax.Array


def finish(model, z, converged, steps, points, target, weights) -> Solution:
    """The :class:`Solution` of a solver that does not carry (r, J): one evaluation at its optimum."""
    r, Jp, _ = residual_and_jacobian(model, z, points, target, weights)
    return Solution(z, converged, steps, jnp.sum(r * r), Jp, r)


@dataclasses.dataclass(frozen=True)
class Solver:
    """A solver: ``rtol`` (relative tolerance) and ``max_steps``; subclasses add their own settings."""

    name: ClassVar[str]
    restartable: ClassVar[bool] = False  # whether a run may be split into passes (no schedule to restart)
    projected: ClassVar[bool] = False  # whether it needs the family's projection

    rtol: float = 1e-10
    max_steps: int = 200

    def run(self, model, z0, points, target, weights):  # pragma: no cover - abstract
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(Solver):
    """Levenberg-Marquardt on the weighted residuals, from each row of z0 (vmapped), with one model
    evaluation per iteration: each iteration evaluates (r, J) once, at the trial point z + dz
    (:func:`~fabricfit.inverse.model.residual_and_jacobian`; the first trial is the start itself), and
    keeps it if chi^2 fell. The step solves (J^T J + mu I) dz = -J^T r by QR of [J; sqrt(mu) I], its
    family coordinates capped at MAX_STEP; mu starts at TAU max diag(J^T J) and follows Nielsen's rule
    (x max(1/3, 1 - (2 rho - 1)^3) on a gain ratio rho > 0, else x 2, 4, 8 ...). The damping is the
    identity in z, whose family coordinates are dimensionless: it leaves a direction the data cannot see
    where it is (Marquardt's diag(J^T J) scaling lets such a direction drift into a saturated bijection;
    measured, with the cap, in the README's Performance section).
    Converged when an accepted step changes every z_i (or every physical p_i: on the admissible
    boundary z runs off along a saturated bijection while p has stopped) and chi^2 by less than
    ``atol + rtol`` times their size (the Cauchy test optimistix uses), when the gradient vanishes, or
    when the next step is that small;
    a trial tied with the current chi^2 to rounding is accepted (near the optimum chi^2 cannot rank them).
    The Jacobian of the accepted point comes back with the optimum, so the analysis evaluates nothing.
    ``steps`` counts model evaluations, the start's included (a restarted pass re-evaluates its start).
    """

    name: ClassVar[str] = "lm"
    restartable: ClassVar[bool] = True

    atol: float = 1e-12

    def run(self, model, z0, points, target, weights):
        (P, n), m, nf = z0.shape, target.shape[-1], len(model.free)
        dtype = jnp.result_type(z0, target, weights)

        def step(r, J, mu):
            A = jnp.concatenate([J, jnp.sqrt(mu) * jnp.eye(n, dtype=dtype)])
            b = jnp.concatenate([-r, jnp.zeros(n, dtype=r.dtype)])
            Q, R = jnp.linalg.qr(A)
            dz = jax.scipy.linalg.solve_triangular(R, Q.T @ b)
            big = jnp.max(jnp.abs(dz[:nf])) if nf else jnp.asarray(0.0, dtype)
            return dz * jnp.minimum(1.0, MAX_STEP / jnp.maximum(big, jnp.finfo(dtype).tiny))

        def small(dz, z):  # every coordinate's change within atol + rtol |z_i| (optimistix's Cauchy test)
            return jnp.all(jnp.abs(dz) <= self.atol + self.rtol * jnp.abs(z))

        def update(c, pt, rt, Jpt, Jzt):
            """One pair's LM bookkeeping after the evaluation (rt, Jpt, Jzt) at its trial point z + dz, whose
            physical vector is pt."""
            zt, chit = c["z"] + c["dz"], jnp.sum(rt * rt)
            first = ~jnp.isfinite(c["chi"])
            jd = c["Jz"] @ c["dz"]
            pred = -(2 * jnp.sum(c["r"] * jd) + jnp.sum(jd * jd))  # the reduction the linear model promised
            rho = (c["chi"] - chit) / jnp.where(pred > 0, pred, jnp.inf)
            # a trial whose chi^2 equals the current one to rounding is kept too: near the optimum chi^2 cannot
            # rank such points, and rejecting them would inflate mu on noise and stop short of it
            tie = jnp.abs(chit - c["chi"]) <= 16 * jnp.finfo(dtype).eps * c["chi"]
            accept = jnp.isfinite(chit) & jnp.all(jnp.isfinite(Jzt)) & (first | (chit < c["chi"]) | tie)
            # the Cauchy test in z, or in the physical p: on the admissible boundary z runs off to infinity
            # along a saturated bijection while p (what the user reads) has stopped moving
            step_small = small(c["dz"], c["z"]) | small(pt - c["p"], c["p"])
            new, chi_before = dict(z=zt, p=pt, r=rt, Jp=Jpt, Jz=Jzt, chi=chit), c["chi"]
            c = {**c, **{k: jnp.where(accept, v, c[k]) for k, v in new.items()}}
            shrink = jnp.where(rho > 0, jnp.maximum(1 / 3, 1 - (2 * rho - 1) ** 3), 1.0)  # a tie keeps mu
            mu = jnp.where(accept, c["mu"] * shrink, c["mu"] * c["nu"])
            # Nielsen's start: mu = tau max diag(J^T J) at the start point
            mu0 = jnp.maximum(TAU * jnp.max(jnp.sum(c["Jz"] ** 2, axis=0)), jnp.finfo(dtype).tiny)
            mu = jnp.where(first, mu0, mu)
            nu = jnp.where(accept, 2.0, 2.0 * c["nu"])
            dz = step(c["r"], c["Jz"], mu)
            g = c["Jz"].T @ c["r"]
            tiny_change = jnp.abs(chi_before - chit) <= self.atol + self.rtol * c["chi"]
            cauchy = accept & ~first & step_small & tiny_change
            # a tiny next step counts only after an accepted trial: after rejections it is mu that made it tiny
            ok = jnp.isfinite(c["chi"]) & (cauchy | (jnp.max(jnp.abs(g)) <= self.atol) | (accept & small(dz, c["z"])))
            failed = first & ~accept  # the start itself has no finite residuals
            return {**c, "mu": mu, "nu": nu, "dz": dz, "i": c["i"] + 1, "done": ok | failed, "ok": ok}

        # every (dataset, start) pair in one loop over batched arrays: the loop itself is not vmapped
        # (vmap's while-loop rule re-batches the body, model included, until its carry is consistent)
        evaluate = jax.vmap(residual_and_jacobian, in_axes=(None, 0, None, 0, 0))
        c0 = dict(
            z=z0.astype(dtype), p=jnp.zeros((P, n), dtype), r=jnp.zeros((P, m), dtype), Jp=jnp.zeros((P, m, n), dtype),
            Jz=jnp.zeros((P, m, n), dtype), chi=jnp.full(P, jnp.inf, dtype), mu=jnp.ones(P, dtype),
            nu=jnp.full(P, 2.0, dtype), dz=jnp.zeros((P, n), dtype), i=jnp.zeros(P, jnp.int32),
            done=jnp.zeros(P, bool), ok=jnp.zeros(P, bool),
        )  # fmt: skip
        running = lambda c: ~c["done"] & (c["i"] < self.max_steps)  # noqa: E731

        def body(c):
            zt = c["z"] + c["dz"]
            new = jax.vmap(update)(c, jax.vmap(model.physical)(zt), *evaluate(model, zt, points, target, weights))
            on = running(c)
            return {k: jnp.where(on.reshape((P,) + (1,) * (v.ndim - 1)), new[k], v) for k, v in c.items()}

        c = jax.lax.while_loop(lambda c: jnp.any(running(c)), body, c0)
        return Solution(c["z"], c["ok"], c["i"], c["chi"], c["Jp"], c["r"])


@dataclasses.dataclass(frozen=True)
class OptimistixLM(Solver):
    """optimistix's Levenberg-Marquardt (the previous default; kept for the side-by-side benchmark:
    it evaluates the model several times per step, see the README's Performance section)."""

    name: ClassVar[str] = "optimistix-lm"
    restartable: ClassVar[bool] = True

    atol: float = 1e-12

    def run(self, model, z0, points, target, weights):
        import optimistix as optx

        solver = optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol)

        def one(z, t, w):
            fn = lambda zz, _: residual(zz, model, points, t, w)  # noqa: E731
            sol = optx.least_squares(fn, solver, z, max_steps=self.max_steps, throw=False)
            return finish(model, sol.value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"], points, t, w)

        return jax.vmap(one)(z0, target, weights)


@dataclasses.dataclass(frozen=True)
class OptaxSolver(Solver):
    """An optax optimiser on chi^2/2, stopped when the loss changes by less than rtol (relative)."""

    def optimiser(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def step(self, opt, loss, v, state):
        """(loss value, update, new state) of one step."""
        val, g = jax.value_and_grad(loss)(v)
        upd, state = opt.update(g, state, v)
        return val, upd, state

    def run(self, model, z0, points, target, weights):
        import optax

        res = residual_physical if self.projected else residual
        opt = self.optimiser()

        def one(z, t, w):
            def loss(v):
                r = res(v, model, points, t, w)
                return 0.5 * jnp.sum(r * r)

            v0 = model.project(model.physical(z)) if self.projected else z

            def body(carry):
                v, state, i, prev, _ = carry
                val, upd, state = self.step(opt, loss, v, state)
                v = optax.apply_updates(v, upd)
                if self.projected:
                    v = model.project(v)
                return v, state, i + 1, val, jnp.abs(prev - val) <= self.rtol * jnp.abs(val) + 1e-300

            def cond(carry):
                return (carry[2] < self.max_steps) & ~carry[4]

            v, _, i, _, done = jax.lax.while_loop(cond, body, (v0, opt.init(v0), 0, jnp.inf, False))
            z = model.unconstrained(v) if self.projected else v
            return finish(model, z, done, i, points, t, w)

        return jax.vmap(one)(z0, target, weights)


@dataclasses.dataclass(frozen=True)
class LBFGS(OptaxSolver):
    """optax L-BFGS with its zoom line search, in unconstrained coordinates."""

    name: ClassVar[str] = "lbfgs"

    def optimiser(self):
        import optax

        return optax.lbfgs()

    def step(self, opt, loss, v, state):
        import optax

        val, g = optax.value_and_grad_from_state(loss)(v, state=state)
        upd, state = opt.update(g, state, v, value=val, grad=g, value_fn=loss)
        return val, upd, state


@dataclasses.dataclass(frozen=True)
class Adam(OptaxSolver):
    """optax Adam with a cosine-decay schedule from ``learning_rate`` over ``max_steps``."""

    name: ClassVar[str] = "adam"

    learning_rate: float = 0.05

    def optimiser(self):
        import optax

        return optax.adam(optax.cosine_decay_schedule(self.learning_rate, self.max_steps, 1e-3))


@dataclasses.dataclass(frozen=True)
class ProjectedAdam(Adam):
    """:class:`Adam` in the physical parameters, projected onto the admissible set after every step."""

    name: ClassVar[str] = "projected-adam"
    projected: ClassVar[bool] = True


SOLVERS = {cls.name: cls for cls in (LevenbergMarquardt, OptimistixLM, LBFGS, Adam, ProjectedAdam)}


def as_solver(solver, *, rtol=1e-10, atol=1e-12, max_steps=200, learning_rate=0.05) -> Solver:
    """``solver`` itself if it is a :class:`Solver`, else the solver named by the string, built from
    the keyword settings it takes (one-line ValueError for an unknown name)."""
    if isinstance(solver, Solver):
        return solver
    if solver not in SOLVERS:
        raise ValueError(f"unknown solver {solver!r}: choose one of {', '.join(SOLVERS)}")
    cls = SOLVERS[solver]
    settings = dict(rtol=rtol, atol=atol, max_steps=max_steps, learning_rate=learning_rate)
    fields = {f.name for f in dataclasses.fields(cls)}
    return cls(**{k: v for k, v in settings.items() if k in fields})


def check_solver(solver: Solver, family, n_starts: int) -> None:
    """One-line ValueError for a solver that cannot fit ``family``, or a start count below 1."""
    if solver.projected and not family.can_project:
        raise ValueError(
            f"the projected solver needs an orthotropic family (the {family.name} family's admissible set is a "
            "Toeplitz cone with no cheap projection): use solver='lm', 'lbfgs' or 'adam'"
        )
    if n_starts < 1:
        raise ValueError(f"n_starts must be >= 1, got {n_starts}")
