"""Other libraries' solvers behind fabricfit's solver protocol (:mod:`.solvers`): optimistix's
Levenberg-Marquardt through its own ``init/step/terminate``, optax's L-BFGS and Adam per (dataset, start) pair.
Each registers itself in :data:`~fabricfit.inverse.solvers.SOLVERS` by its ``name``."""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp

from .model import residual, residual_physical
from .solvers import RESULTS, Solver, finish


@dataclasses.dataclass(frozen=True)
class OptimistixLM(Solver):
    """optimistix's Levenberg-Marquardt, driven through its own ``init``, ``step`` and ``terminate`` per pair.

    The previous default, kept for the side-by-side benchmark (it evaluates the model several times per step, see
    docs/performance.md); :func:`~fabricfit.inverse.solvers.iterative_solve` runs it per (dataset, start) pair,
    vmapped with equinox (which keeps the state's jaxprs static). Its ``name`` is ``"optimistix-lm"``.

    Attributes
    ----------
    rtol : float
        optimistix's relative tolerance (its Cauchy test on the step and on chi^2).
    max_steps : int
        The most iterations a (dataset, start) pair may take.
    atol : float
        optimistix's absolute tolerance.
    """

    name: ClassVar[str] = "optimistix-lm"
    restartable: ClassVar[bool] = True

    atol: float = 1e-12

    def _parts(self, lsq):
        import optimistix as optx

        solver = optx.LevenbergMarquardt(rtol=self.rtol, atol=self.atol)

        def fn(z, args):
            t, w = args
            return residual(z, lsq.model, lsq.points, t, w), None

        return optx, solver, fn

    def init(self, lsq, z0):
        optx, solver, fn = self._parts(lsq)

        def one(z, t, w):
            f_struct, aux_struct = jax.eval_shape(lambda: fn(z, (t, w)))
            return z, solver.init(fn, z, (t, w), {}, f_struct, aux_struct, frozenset())

        return _filter_vmap(one)(z0, lsq.target, lsq.weights)

    def step(self, lsq, state):
        optx, solver, fn = self._parts(lsq)

        def one(y, st, t, w):
            y, st, _ = solver.step(fn, y, (t, w), {}, st, frozenset())
            return y, st

        return _filter_vmap(one)(*state, lsq.target, lsq.weights)

    def terminate(self, lsq, state):
        optx, solver, fn = self._parts(lsq)

        def one(y, st, t, w):
            done, res = solver.terminate(fn, y, (t, w), {}, st, frozenset())
            code = jnp.where(res == optx.RESULTS.successful, int(RESULTS.converged),
                             jnp.where(res == optx.RESULTS.nonlinear_divergence, int(RESULTS.nonfinite),
                                       int(RESULTS.stalled)))  # fmt: skip
            return done, code

        return _filter_vmap(one)(*state, lsq.target, lsq.weights)

    def postprocess(self, lsq, state, result, steps):
        return finish(lsq, state[0], result, steps)


@dataclasses.dataclass(frozen=True)
class OptaxSolver(Solver):
    """An optax optimiser on chi^2/2 per pair (vmapped), stopped when the loss changes by less than rtol
    (relative). Subclasses give :meth:`optimiser` and, where the update needs more than the gradient,
    :meth:`update`."""

    def optimiser(self):  # pragma: no cover - abstract
        raise NotImplementedError

    def update(self, opt, loss, v, state):
        """(loss value, update, new optimiser state) of one step."""
        val, g = jax.value_and_grad(loss)(v)
        upd, state = opt.update(g, state, v)
        return val, upd, state

    def _loss(self, lsq, t, w):
        res = residual_physical if self.projected else residual

        def loss(v):
            r = res(v, lsq.model, lsq.points, t, w)
            return 0.5 * jnp.sum(r * r)

        return loss

    def init(self, lsq, z0):
        model, opt = lsq.model, self.optimiser()

        def one(z):
            v = model.project(model.physical(z)) if self.projected else z
            return dict(v=v, opt=opt.init(v), prev=jnp.asarray(jnp.inf, v.dtype), done=jnp.asarray(False))

        return jax.vmap(one)(z0)

    def step(self, lsq, state):
        import optax

        model, opt = lsq.model, self.optimiser()

        def one(s, t, w):
            val, upd, opt_state = self.update(opt, self._loss(lsq, t, w), s["v"], s["opt"])
            v = optax.apply_updates(s["v"], upd)
            if self.projected:
                v = model.project(v)
            done = jnp.abs(s["prev"] - val) <= self.rtol * jnp.abs(val) + 1e-300
            return dict(v=v, opt=opt_state, prev=val, done=done)

        return jax.vmap(one)(state, lsq.target, lsq.weights)

    def terminate(self, lsq, state):
        return state["done"], jnp.where(state["done"], int(RESULTS.converged), int(RESULTS.max_steps))

    def postprocess(self, lsq, state, result, steps):
        v = state["v"]
        z = jax.vmap(lsq.model.unconstrained)(v) if self.projected else v
        return finish(lsq, z, result, steps)


@dataclasses.dataclass(frozen=True)
class LBFGS(OptaxSolver):
    """optax L-BFGS with its zoom line search, in unconstrained coordinates (``name`` ``"lbfgs"``).

    Stopped when chi^2/2 changes by less than ``rtol`` (relative) in one step.

    Attributes
    ----------
    rtol : float
        Relative tolerance on the change of the loss between steps.
    max_steps : int
        The most iterations a (dataset, start) pair may take.
    """

    name: ClassVar[str] = "lbfgs"

    def optimiser(self):
        import optax

        return optax.lbfgs()

    def update(self, opt, loss, v, state):
        import optax

        val, g = optax.value_and_grad_from_state(loss)(v, state=state)
        upd, state = opt.update(g, state, v, value=val, grad=g, value_fn=loss)
        return val, upd, state


@dataclasses.dataclass(frozen=True)
class Adam(OptaxSolver):
    """optax Adam with a cosine-decay schedule from ``learning_rate`` over ``max_steps`` (``name`` ``"adam"``).

    In unconstrained coordinates; stopped when chi^2/2 changes by less than ``rtol`` (relative) in one step.

    Attributes
    ----------
    rtol : float
        Relative tolerance on the change of the loss between steps.
    max_steps : int
        The most iterations a (dataset, start) pair may take; also the length of the schedule.
    learning_rate : float
        The schedule's initial learning rate (it decays to 1e-3 of it over ``max_steps``).
    """

    name: ClassVar[str] = "adam"

    learning_rate: float = 0.05

    def optimiser(self):
        import optax

        return optax.adam(optax.cosine_decay_schedule(self.learning_rate, self.max_steps, 1e-3))


@dataclasses.dataclass(frozen=True)
class ProjectedAdam(Adam):
    """:class:`Adam` in the physical parameters, projected onto the admissible set after every step.

    Its ``name`` is ``"projected-adam"``; orthotropic families only (those with a Euclidean projection).

    Attributes
    ----------
    rtol, max_steps, learning_rate : float, int, float
        As :class:`Adam`'s: the loss's relative tolerance, the steps (the schedule's length), the initial rate.
    """

    name: ClassVar[str] = "projected-adam"
    projected: ClassVar[bool] = True


def _filter_vmap(fn):
    """equinox's filter_vmap, imported when an optimistix solve runs (not at ``import fabricfit``)."""
    import equinox as eqx

    return eqx.filter_vmap(fn)
