"""XLA:CPU runtime settings made at import: synchronous dispatch, and no concurrency-optimised scheduler.

A fabricfit call is a small compiled program whose result the caller reads at once (a profile,
a fit's host transfer). JAX's asynchronous CPU dispatch hands every program of more than about a
thousand elements to a worker thread, which costs about 25 µs per call on XLA:CPU and overlaps
nothing here (a jitted ``x + 1`` on 2048 doubles: 33 µs asynchronous, 8 µs synchronous; measured
by ``benchmarks/run.py``, key ``dispatch_floor_seconds``). So ``import fabricfit`` sets
``jax_cpu_enable_async_dispatch`` to False, unless ``FABRICFIT_ASYNC_DISPATCH=on`` or the user
chose JAX's setting through ``JAX_CPU_ENABLE_ASYNC_DISPATCH``. GPUs and TPUs are not affected.

XLA:CPU's concurrency-optimised scheduler deadlocked its thread pool on a joint fit of two layer
datasets from four starts (the solve waited forever at a few % CPU; 27 s with the scheduler off, the
same answer): ``import fabricfit`` adds ``--xla_cpu_enable_concurrency_optimized_scheduler=false``
to ``XLA_FLAGS`` unless they name that flag already. Flags are read when JAX starts its CPU backend,
so this takes effect when fabricfit is imported before the first JAX computation.
"""

from __future__ import annotations

import os

import jax

ENV = "FABRICFIT_ASYNC_DISPATCH"
SCHEDULER_FLAG = "--xla_cpu_enable_concurrency_optimized_scheduler"


def sequential_cpu_scheduler() -> bool:
    """Turn XLA:CPU's concurrency-optimised scheduler off (via ``XLA_FLAGS``) unless the user's flags
    set it; True if this added the flag."""
    flags = os.environ.get("XLA_FLAGS", "")
    if SCHEDULER_FLAG in flags:
        return False
    os.environ["XLA_FLAGS"] = f"{flags} {SCHEDULER_FLAG}=false".strip()
    return True


def synchronous_cpu_dispatch() -> bool:
    """Turn JAX's asynchronous CPU dispatch off unless the user asked for it; True if this turned it off."""
    if os.environ.get(ENV, "").lower() in ("on", "1", "true") or "JAX_CPU_ENABLE_ASYNC_DISPATCH" in os.environ:
        return False  # left as JAX (or the user) set it
    jax.config.update("jax_cpu_enable_async_dispatch", False)
    return True
