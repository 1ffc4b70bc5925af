"""Guards shared by every stage: eager-versus-traced checks and the NaN-safe division.

Validation policy (docs/design.md): a check that raises runs only on concrete (eager) inputs;
under ``jax.jit``/``vmap``/``grad`` nothing can be raised and the physics returns NaN instead.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np


def is_concrete(*xs) -> bool:
    """True when no argument (pytree) contains a JAX tracer, i.e. the call is eager."""
    leaves = jax.tree_util.tree_leaves(xs)
    return not any(isinstance(v, jax.core.Tracer) for v in leaves)


def check_range(name, v, lo, hi, closed_high=True):
    """One-line ValueError unless every concrete value of ``v`` is finite and in [lo, hi] (or [lo, hi))."""
    if not is_concrete(v):
        return
    a = np.asarray(v, dtype=float)
    bad = ~np.isfinite(a) | (a < lo) | ((a > hi) if closed_high else (a >= hi))
    if np.any(bad):
        interval = f"[{lo}, {hi}{']' if closed_high else ')'}"
        raise ValueError(f"{name} must lie in {interval}, got {a[bad].ravel()[:3].tolist()}")


def check_positive(name, v):
    """One-line ValueError unless every concrete value of ``v`` is finite and > 0."""
    if not is_concrete(v):
        return
    a = np.asarray(v, dtype=float)
    if np.any(~np.isfinite(a) | (a <= 0)):
        raise ValueError(f"{name} must be positive and finite, got {a.ravel()[:3].tolist()}")


def finite_number(where, key, v, *, optional=False):
    """``v`` as a Python float: one-line ValueError "<where>: <key> must be a number (or null) / finite"
    for anything else (a bool is not a number); None passes when ``optional``."""
    if v is None and optional:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: {key} must be a number{' or null' if optional else ''}, got {v!r}")
    v = float(v)
    if not np.isfinite(v):
        raise ValueError(f"{where}: {key} must be finite, got {v!r}")
    return v


def safe_div(num, den):
    """num/den with 0/0 -> 0 and a finite gradient there (double-where)."""
    zero = den == 0
    d = jnp.where(zero, 1.0, den)
    return jnp.where(zero, 0.0, num / d)
