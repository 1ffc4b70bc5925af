"""NUTS chains in the sampling coordinates: the log density there, Stan's window adaptation then the draws (blackjax),
and the ways to run several chains — vmapped, one after another, or in groups on the CPU's cores at once."""

from __future__ import annotations

import functools
import os
import threading

import jax
import jax.numpy as jnp

from .coordinates import physical_of
from .model import weighted_residual

CHAIN_METHODS = ("auto", "vectorized", "sequential", "parallel")


def log_density(w, model, points, target, weights, noise2, units, log_prior, ridge=None):
    """log pi(phi(w) | data) + log |det dphi/dw|: the likelihood, the family's prior in p (uniform:
    :meth:`~fabricfit.fabric.Family.log_prior`) carried into w by the Jacobian, and ``log_prior``."""
    J, p = jax.jacfwd(lambda u: (physical_of(model, u, ridge),) * 2, has_aux=True)(w)
    r = weighted_residual(p, model, points, target, weights)  # differentiated in reverse mode (sampler_gradient.py)
    family_values = {**model.fixed, **dict(zip(model.free, p))}
    out = -0.5 * jnp.sum(r * r) / noise2 + jnp.linalg.slogdet(J)[1] + model.family.log_prior(family_values)
    if log_prior is not None:
        out = out + log_prior(dict(zip(model.names, p * units)))  # units: the data's scale on force_scale, baselines
    return jnp.where(jnp.isfinite(out), out, -jnp.inf)


RUN_STATIC = ("warmup", "draws", "log_prior", "max_tree_depth", "chain_method")


@functools.partial(jax.jit, static_argnames=RUN_STATIC)
def run_chains(
    model, points, target, weights, noise2, units, w0, inv_mass, keys, ridge, *, warmup, draws, log_prior,
    max_tree_depth, chain_method="vectorized",
):  # fmt: skip
    """Window adaptation then ``draws`` NUTS steps for every chain (rows of w0, keys): positions, log density,
    divergence flags and tree sizes (chains, draws, ...), and each chain's adapted step size and its warmup's
    leapfrog steps (a dict of (chains,) arrays). ``chain_method``
    "vectorized" steps the chains together (jax.vmap: every step waits for the deepest tree among them, the
    model evaluated in batches), "sequential" one after another (jax.lax.map: the cost is the sum of the trees)."""
    import blackjax  # imported when a sampler is traced, not with fabricfit

    logdensity = functools.partial(
        log_density, model=model, points=points, target=target, weights=weights, noise2=noise2, units=units,
        log_prior=log_prior, ridge=ridge,
    )  # fmt: skip

    def chain(key, w):
        k_warm, k_draw = jax.random.split(key)
        adapt = blackjax.window_adaptation(
            blackjax.nuts,
            logdensity,
            is_mass_matrix_diagonal=False,
            initial_inverse_mass_matrix=inv_mass,
            adaptation_info_fn=blackjax.adaptation.base.get_filter_adapt_info_fn(info_keys={"num_integration_steps"}),
            max_num_doublings=max_tree_depth,
        )
        (state, params), warm = adapt.run(k_warm, w, num_steps=warmup)
        step = blackjax.nuts(logdensity, **params).step  # params carry max_num_doublings

        def one(state, k):
            state, info = step(k, state)
            return state, (state.position, state.logdensity, info.is_divergent, info.num_integration_steps)

        _, out = jax.lax.scan(one, state, jax.random.split(k_draw, draws))
        return out, dict(step_size=params["step_size"], warmup_steps=jnp.sum(warm.info.num_integration_steps))

    if chain_method == "sequential":
        return jax.lax.map(lambda kw: chain(*kw), (keys, w0))
    return jax.vmap(chain)(keys, w0)


def cpu_cores() -> int:
    """The CPU cores this process may run on."""
    return len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count() or 1


def run_parallel(model, points, target, weights, noise2, units, w0, inv_mass, keys, ridge, **static):
    """:func:`run_chains` for groups of chains at once: as many equal groups as the CPU has cores (at most; the
    largest divisor of the chains), each sequential, each in its own thread (XLA runs a program without Python's
    lock, and one program keeps about 1.3 of 2 cores busy). Each group has its executable of one program
    (:func:`_group_runner`), and each chain's draws are those of ``chain_method="sequential"``: its keys and start
    do not depend on the grouping."""
    n = len(keys)
    groups = max(g for g in range(1, min(n, cpu_cores()) + 1) if n % g == 0)
    args = lambda i: (model, points, target, weights, noise2, units, w0[i::groups], inv_mass, keys[i::groups], ridge)  # noqa: E731
    if groups == 1:
        return run_chains(*args(0), chain_method="sequential", **static)
    compiled = [_group_runner(i).lower(*args(i), chain_method="sequential", **static).compile() for i in range(groups)]
    results, errors = [None] * groups, []

    def work(i):
        try:
            results[i] = jax.block_until_ready(compiled[i](*args(i)))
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
    return jax.tree.map(lambda *a: jnp.stack(a, 1).reshape((n,) + a[0].shape[1:]), *results)


@functools.lru_cache(maxsize=None)
def _group_runner(i: int):
    """:func:`run_chains` for the i-th group of chains at once, a jit of its own: XLA:CPU runs one executable
    called from two threads at once at about half speed, two executables (the same program, from the cache) at
    full speed on separate cores."""
    return run_chains if i == 0 else jax.jit(run_chains.__wrapped__, static_argnames=RUN_STATIC)
