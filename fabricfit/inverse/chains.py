"""NUTS chains in the sampling coordinates: the log density there, Stan's window adaptation then the draws, and the
ways to run several chains — vmapped, one after another, or in groups on the CPU's cores at once.

The chains run as blocks of :data:`BLOCK` steps of one compiled program (:func:`_block`), called as many times as
the warmup and the draws need: the number of warmup steps and of draws are data (a per-step plan: the Stan
schedule's stage and window ends, adapting or drawing, active or padding), so another ``warmup`` or ``draws``
compiles nothing. Step i of a chain uses the key ``fold_in(key, i)``: a chain's first n steps are the same
whatever the total. The adaptation is blackjax's window adaptation (dense mass matrix) step for step, from its
public parts (dual averaging, Welford mass-matrix adaptation, ``build_schedule``, the NUTS kernel)."""

from __future__ import annotations

import collections
import functools
import os
import threading
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..cache import SETTINGS, is_weak, remember
from .coordinates import physical_of
from .model import weighted_residual

CHAIN_METHODS = ("auto", "vectorized", "sequential", "parallel")
BLOCK = 32  # steps per call of the block program: the padding of the last block is at most BLOCK - 1 steps
TARGET_ACCEPTANCE = 0.8  # blackjax's window adaptation's default
INITIAL_STEP_SIZE = 1.0


def prior_terms(w, model, units, log_prior, ridge=None):
    """(p, the prior's part of the log density at w): log |det dphi/dw|, the family's prior in p (uniform:
    :meth:`~fabricfit.fabric.Family.log_prior`) and ``log_prior`` (no model evaluation)."""
    J, p = jax.jacfwd(lambda u: (physical_of(model, u, ridge),) * 2, has_aux=True)(w)
    family_values = {**model.fixed, **dict(zip(model.free, p))}
    out = jnp.linalg.slogdet(J)[1] + model.family.log_prior(family_values)
    if log_prior is not None:
        out = out + log_prior(dict(zip(model.names, p * units)))  # units: the data's scale on force_scale, baselines
    return p, out


def log_density(w, model, points, target, weights, noise2, units, log_prior, ridge=None):
    """log pi(phi(w) | data) + log |det dphi/dw|: the likelihood and :func:`prior_terms`, carried into w."""
    p, prior = prior_terms(w, model, units, log_prior, ridge)
    r = weighted_residual(p, model, points, target, weights)  # differentiated in reverse mode (sampler_gradient.py)
    out = -0.5 * jnp.sum(r * r) / noise2 + prior
    return jnp.where(jnp.isfinite(out), out, -jnp.inf)


class ChainState(NamedTuple):
    """One chain between blocks: the NUTS state, the dual averaging's and the mass matrix's adaptation states
    and the step size in force during the warmup."""

    nuts: object
    step_size_state: object
    mass_state: object
    step_size: jax.Array


def window_adaptation():
    """blackjax's window adaptation, dense mass matrix, as (init, update, final) of a :class:`ChainState`'s
    adaptation fields: in a fast window the step size alone (dual averaging), in a slow one the mass matrix's
    Welford sums too, at a slow window's end the new inverse mass matrix and the dual averaging restarted at
    the window's average step size; after the warmup the average step size."""
    from blackjax.adaptation.mass_matrix import mass_matrix_adaptation
    from blackjax.adaptation.step_size import dual_averaging_adaptation

    mm_init, mm_update, mm_final = mass_matrix_adaptation(is_diagonal_matrix=False)
    da_init, da_update, da_final = dual_averaging_adaptation(TARGET_ACCEPTANCE)

    def init(w, inv_mass):
        return da_init(INITIAL_STEP_SIZE), mm_init(w.shape[-1], inv_mass), jnp.asarray(INITIAL_STEP_SIZE, w.dtype)

    def update(da, mm, stage, window_end, position, acceptance):
        mm = jax.lax.cond(stage == 1, lambda m: mm_update(m, position), lambda m: m, mm)
        da = da_update(da, acceptance)

        def window_final(da_mm):
            da, mm = da_mm
            return da_init(da_final(da)), mm_final(mm)

        da, mm = jax.lax.cond(window_end, window_final, lambda x: x, (da, mm))
        return da, mm, jnp.exp(da.log_step_size)

    return init, update, da_final


def chain_block(logdensity, max_tree_depth, state, first, w0, inv_mass, key, plan):
    """BLOCK steps of one chain from ``state`` (or, when ``first``, from the start w0 with the adaptation's
    initial state). ``plan`` (BLOCK, 5) int: the step's index, Stan schedule stage, slow window's end, adapting
    (warmup) or drawing, active or padding. Returns the state and each step's position, log density,
    divergence and tree size."""
    import blackjax  # imported when a sampler is traced, not with fabricfit

    init, update, final = window_adaptation()
    kernel = blackjax.nuts.build_kernel()
    start = ChainState(blackjax.nuts.init(w0, logdensity), *init(w0, inv_mass))
    state = jax.tree.map(lambda a, b: jnp.where(first, a, b), start, state)

    def one(c, step):
        i, stage, window_end, adapting, active = (step[j] for j in range(5))
        eps = jnp.where(adapting == 1, c.step_size, final(c.step_size_state))
        new, info = kernel(jax.random.fold_in(key, i), c.nuts, logdensity, eps, c.mass_state.inverse_mass_matrix,
                           max_num_doublings=max_tree_depth)  # fmt: skip
        da, mm, s = update(c.step_size_state, c.mass_state, stage, window_end == 1, new.position, info.acceptance_rate)
        adapted = ChainState(new, da, mm, s)
        drawn = ChainState(new, c.step_size_state, c.mass_state, c.step_size)
        nxt = jax.tree.map(lambda a, b: jnp.where(adapting == 1, a, b), adapted, drawn)
        nxt = jax.tree.map(lambda a, b: jnp.where(active == 1, a, b), nxt, c)
        return nxt, (new.position, new.logdensity, info.is_divergent, info.num_integration_steps)

    return jax.lax.scan(one, state, plan)


BLOCK_STATIC = ("log_prior", "max_tree_depth", "chain_method")


def _block(model, points, target, weights, noise2, units, ridge, states, first, w0, inv_mass, keys, plan, *,
           log_prior, max_tree_depth, chain_method):  # fmt: skip
    """:func:`chain_block` for every chain (rows of w0, keys, states): ``chain_method`` "vectorized" steps the
    chains together (jax.vmap: every step waits for the deepest tree among them), "sequential" one after another
    (jax.lax.map: the cost is the sum of the trees)."""
    logdensity = functools.partial(
        log_density, model=model, points=points, target=target, weights=weights, noise2=noise2, units=units,
        log_prior=log_prior, ridge=ridge,
    )  # fmt: skip
    chain = functools.partial(chain_block, logdensity, max_tree_depth, first=first, inv_mass=inv_mass, plan=plan)
    if chain_method == "sequential":
        return jax.lax.map(lambda a: chain(state=a[0], w0=a[1], key=a[2]), (states, w0, keys))
    return jax.vmap(lambda s, w, k: chain(state=s, w0=w, key=k))(states, w0, keys)


block_program = jax.jit(_block, static_argnames=BLOCK_STATIC)


def stan_schedule(n: int, initial: int = 75, final: int = 50, first_window: int = 25) -> np.ndarray:
    """Stan's warmup schedule as blackjax's ``build_schedule`` builds it, in NumPy (blackjax's returns a JAX array:
    a compilation per warmup length): (n, 2) int, each step's stage (0 fast: the step size alone, 1 slow: the
    mass matrix too) and whether it ends a slow window. A fast window of ``initial`` steps, slow windows doubling
    from ``first_window`` (the last one stretched to the final fast window), a final fast window of ``final``; for
    n below the three windows' sum the windows are 15 % / 75 % / 10 % of n, and below 20 steps all are fast."""
    out = np.zeros((n, 2), dtype=np.int32)
    if n < 20:
        return out
    if initial + first_window + final > n:
        initial, final = int(0.15 * n), int(0.1 * n)
        first_window = n - initial - final
    end_slow, size, start = n - final, first_window, initial
    while start < end_slow:
        if 3 * size > end_slow - start:
            size = end_slow - start
        out[start : start + size, 0] = 1
        out[start + size - 1, 1] = 1
        start, size = start + size, 2 * size
    return out


def plan_of(warmup: int, draws: int) -> np.ndarray:
    """The per-step plan (n_blocks, BLOCK, 5) of ``warmup`` adaptation steps then ``draws`` draws: the step's
    index, blackjax's Stan schedule (``build_schedule``: stage 0 fast, 1 slow; the slow windows' ends), adapting
    or drawing, active (1) or padding (0)."""
    n = warmup + draws
    total = -(-n // BLOCK) * BLOCK
    plan = np.zeros((total, 5), dtype=np.int32)
    plan[:, 0] = np.arange(total)
    plan[:warmup, 1:3] = stan_schedule(warmup)
    plan[:warmup, 3] = 1
    plan[:n, 4] = 1
    return plan.reshape(-1, BLOCK, 5)


def _empty_state(w0, inv_mass):
    """A placeholder :class:`ChainState` per chain of the right shapes (replaced at the first block); a one-line
    error for an inverse mass matrix that is not (k, k) (the dense adaptation's)."""
    k = np.shape(w0)[-1]
    if np.shape(inv_mass) != (k, k):
        raise ValueError(f"inv_mass must be a ({k}, {k}) matrix (dense adaptation), got shape {np.shape(inv_mass)}")
    shapes = _state_shapes(tuple(np.shape(w0)), str(jnp.result_type(w0)), bool(jax.config.jax_enable_x64))
    return jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)


@functools.lru_cache(maxsize=64)
def _state_shapes(shape, dtype, x64):
    """The shapes of a :class:`ChainState` per chain for starts of ``shape`` (chains, k) (traced once per shape)."""
    import blackjax

    init, _, _ = window_adaptation()
    chain = lambda u: ChainState(blackjax.nuts.init(u, lambda v: -0.5 * jnp.sum(v * v)), *init(u, None))  # noqa: E731
    return jax.eval_shape(jax.vmap(chain), jax.ShapeDtypeStruct(shape, dtype))


def _run_blocks(program, args, w0, inv_mass, keys, warmup, draws):
    """Every block of the plan through ``program`` (a compiled :func:`_block`); the outputs cut to the draws."""
    plan = plan_of(warmup, draws)
    states = _empty_state(w0, inv_mass)
    outs, warm_steps = [], np.zeros(len(keys), dtype=np.int64)
    for b, p in enumerate(plan):
        states, out = program(*args, states, np.bool_(b == 0), w0, inv_mass, keys, p)
        out = [np.asarray(a) for a in out]
        adapting = p[:, 3] == 1
        warm_steps += out[3][:, adapting].sum(axis=1)
        outs.append(out)
    pos, logp, div, n_steps = (np.concatenate(parts, axis=1)[:, warmup : warmup + draws] for parts in zip(*outs))
    step_size = np.exp(np.asarray(states.step_size_state.log_step_size_avg))
    return (pos, logp, div, n_steps), dict(step_size=step_size, warmup_steps=warm_steps)


def run_chains(
    model, points, target, weights, noise2, units, w0, inv_mass, keys, ridge, *, warmup, draws, log_prior,
    max_tree_depth, chain_method="vectorized",
):  # fmt: skip
    """Window adaptation then ``draws`` NUTS steps for every chain (rows of w0, keys): positions, log density,
    divergence flags and tree sizes (chains, draws, ...), and each chain's adapted step size and its warmup's
    leapfrog steps (a dict of (chains,) arrays), in blocks of one compiled program (module docstring).
    ``chain_method`` "vectorized" steps the chains together (jax.vmap), "sequential" one after another."""
    args = (model, points, target, weights, noise2, units, ridge)
    program = functools.partial(block_program, log_prior=log_prior, max_tree_depth=max_tree_depth,
                                chain_method=chain_method)  # fmt: skip
    return _run_blocks(program, args, w0, inv_mass, keys, int(warmup), int(draws))


def cpu_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_parallel(model, points, target, weights, noise2, units, w0, inv_mass, keys, ridge, *, warmup, draws,
                 **static):  # fmt: skip
    """:func:`run_chains` for groups of chains at once: as many equal groups as the CPU has cores (at most; the
    largest divisor of the chains), each sequential, each in its own thread (XLA runs a program without Python's
    lock, and one program keeps about 1.3 of 2 cores busy). Each group has its executable of one program
    (:func:`_group_runner`), and each chain's draws are those of ``chain_method="sequential"``: its keys and start
    do not depend on the grouping."""
    n = len(keys)
    groups = max(g for g in range(1, min(n, cpu_cores()) + 1) if n % g == 0)
    args = (model, points, target, weights, noise2, units, ridge)
    w0, keys = jnp.asarray(w0), jnp.asarray(keys)
    if groups == 1:
        return run_chains(model, points, target, weights, noise2, units, w0, inv_mass, keys, ridge, warmup=warmup,
                          draws=draws, chain_method="sequential", **static)  # fmt: skip
    part = lambda a, i: a[i::groups]  # noqa: E731
    compiled = _compiled_groups(groups, args, w0, inv_mass, keys, static)
    results, errors = [None] * groups, []

    def work(i):
        try:
            results[i] = _run_blocks(compiled[i], args, part(w0, i), inv_mass, part(keys, i), int(warmup), int(draws))
        except BaseException as e:  # re-raised in the caller's thread
            errors.append(e)

    threads = [threading.Thread(target=work, args=(i,), daemon=True) for i in range(groups)]  # daemon: Ctrl-C exits
    for th in threads:
        th.start()
    for th in threads:
        th.join()
    if errors:
        raise errors[0]
    # chain c ran in group c % groups, as entry c // groups: interleave the groups back into chain order
    return jax.tree.map(lambda *a: np.stack(a, 1).reshape((n,) + a[0].shape[1:]), *results)


_COMPILED: collections.OrderedDict = remember(collections.OrderedDict())  # cache.forget() drops them too
KEPT_PROBLEMS = 4  # the parallel groups' executables kept per process, for this many problems (least recent goes)
_LOCK = threading.Lock()


def _compiled_groups(groups, args, w0, inv_mass, keys, static):
    """Each group's executable of :func:`_block` for these arguments' structure, shapes, dtypes and weak types and
    the JAX settings that change a program, compiled once per process (one group after another: the second comes
    from the compilation cache) and kept for the :data:`KEPT_PROBLEMS` problems used last."""
    part = lambda a, i: a[i::groups]  # noqa: E731
    leaves, tree = jax.tree.flatten((args, w0, inv_mass, keys))
    avals = tuple((np.shape(v), str(jnp.result_type(v)), is_weak(v)) for v in leaves)
    key = (groups, tree, avals, tuple(sorted(static.items())), tuple(getattr(jax.config, c) for c in SETTINGS))
    with _LOCK:
        if key in _COMPILED:
            _COMPILED.move_to_end(key)
            return _COMPILED[key]
        plan0 = plan_of(1, 0)[0]
        out = [
            _group_runner(i).lower(*args, _empty_state(part(w0, i), inv_mass), np.bool_(True), part(w0, i), inv_mass,
                                   part(keys, i), plan0, chain_method="sequential", **static).compile()
            for i in range(groups)
        ]  # fmt: skip
        _COMPILED[key] = out
        while len(_COMPILED) > KEPT_PROBLEMS:
            _COMPILED.popitem(last=False)
        return out


@functools.lru_cache(maxsize=None)
def _group_runner(i: int):
    """:func:`_block` for the i-th group of chains at once, a jit of its own: XLA:CPU runs one executable
    called from two threads at once at about half speed, two executables (the same program, from the cache) at
    full speed on separate cores."""
    return block_program if i == 0 else jax.jit(_block, static_argnames=BLOCK_STATIC)
