"""Solvers: objects that carry their own settings and minimise chi^2 from a batch of starts.

Each solver's :meth:`~Solver.run` maps start rows ``z0`` (starts, n) to ``(z, converged, steps)``
(traced: it runs inside the jitted batch solve; the solver itself is a static, hashable value).

* :class:`LevenbergMarquardt` (optimistix, the default; measured fastest: see the README);
* :class:`LBFGS` (optax, with its zoom line search) and :class:`Adam` (cosine schedule), both in the
  admissibility bijection's unconstrained coordinates;
* :class:`ProjectedAdam`: Adam in the physical parameters, each step followed by the projection onto
  the admissible set (:meth:`fabricfit.fabric.Family.project`; orthotropic families only).

Strings are still accepted wherever a solver is: ``"lm"``, ``"lbfgs"``, ``"adam"``, ``"projected-adam"``
(:func:`as_solver`).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from .model import residual, residual_physical


@dataclasses.dataclass(frozen=True)
class Solver:
    """A solver: ``rtol`` (relative tolerance) and ``max_steps``; subclasses add their own settings."""

    name: ClassVar[str]
    restartable: ClassVar[bool] = False  # whether a run may be split into passes (no schedule to restart)
    projected: ClassVar[bool] = False  # whether it needs the family's projection

    rtol: float = 1e-10
    max_steps: int = 200

    def run(self, model, z0, grid, target, weights):  # pragma: no cover - abstract
        raise NotImplementedError


@dataclasses.dataclass(frozen=True)
class LevenbergMarquardt(Solver):
    """optimistix Levenberg-Marquardt on the weighted residuals, from each row of z0 (vmapped)."""

    name: ClassVar[str] = "lm"
    restartable: ClassVar[bool] = True

    atol: float = 1e-12

    def run(self, model, z0, grid, target, weights):
        import optimistix as optx

        solver = optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol)

        def one(z):
            fn = lambda zz, _: residual(zz, model, grid, target, weights)  # noqa: E731
            sol = optx.least_squares(fn, solver, z, max_steps=self.max_steps, throw=False)
            return sol.value, sol.result == optx.RESULTS.successful, sol.stats["num_steps"]

        return jax.vmap(one)(z0)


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

    def run(self, model, z0, grid, target, weights):
        import optax

        res = residual_physical if self.projected else residual

        def loss(v):
            r = res(v, model, grid, target, weights)
            return 0.5 * jnp.sum(r * r)

        opt = self.optimiser()

        def one(z):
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
            return (model.unconstrained(v) if self.projected else v), done, i

        return jax.vmap(one)(z0)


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


SOLVERS = {cls.name: cls for cls in (LevenbergMarquardt, LBFGS, Adam, ProjectedAdam)}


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
