"""Guards shared by every stage: eager-versus-traced checks and the NaN-safe division.

Validation policy (docs/design.md): a check that raises runs only on concrete (eager) inputs;
under ``jax.jit``/``vmap``/``grad`` nothing can be raised and the physics returns NaN instead.
"""

from __future__ import annotations

import contextlib
import os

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


def shown(v) -> str:
    """``v`` as an error message shows it, in the sidecar's own words: JSON's null, true and false for Python's
    None, True and False; ``repr`` for anything else."""
    if v is None:
        return "null"
    if isinstance(v, (bool, np.bool_)):
        return "true" if v else "false"
    return repr(v)


def finite_number(where, key, v, *, optional=False):
    """``v`` as a Python float: one-line ValueError "<where>: <key> must be a number (or null) / finite"
    for anything else (a bool is not a number); None passes when ``optional``."""
    if v is None and optional:
        return None
    if isinstance(v, (bool, np.bool_)) or not isinstance(v, (int, float, np.integer, np.floating)):
        raise ValueError(f"{where}: {key} must be a number{' or null' if optional else ''}, got {shown(v)}")
    try:
        v = float(v)
    except OverflowError:  # an integer beyond float64 (a sidecar's 1 followed by 400 zeros)
        raise ValueError(f"{where}: {key} must be finite, got an integer of {len(str(abs(v)))} digits") from None
    if not np.isfinite(v):
        raise ValueError(f"{where}: {key} must be finite, got {v!r}")
    return v


def safe_div(num, den):
    """num/den with 0/0 -> 0 and a finite gradient there (double-where)."""
    zero = den == 0
    d = jnp.where(zero, 1.0, den)
    return jnp.where(zero, 0.0, num / d)


def _holds_bool(v) -> bool:
    """Whether a (nested) list or tuple holds a bool anywhere."""
    return any(
        isinstance(u, (bool, np.bool_)) or (isinstance(u, (list, tuple)) and _holds_bool(u))
        or (isinstance(u, np.ndarray) and u.dtype.kind == "b")
        for u in v
    )  # fmt: skip


def real_array(name, v) -> np.ndarray:
    """``v`` as a float64 array; one-line ValueError naming ``name`` for what is not real numbers: booleans
    (True/False would count as 1/0), complex numbers (the imaginary part would be dropped), strings, a ragged
    nesting or other objects."""
    if isinstance(v, np.ma.MaskedArray):
        raise ValueError(f"{name} is a masked array: drop the masked points (or fill them) first")
    if isinstance(v, (list, tuple)) and _holds_bool(v):  # NumPy would count True as 1
        raise ValueError(f"{name} holds booleans (True/False), not numbers")
    try:
        a = np.asarray(v)
    except ValueError as exc:  # numpy's "inhomogeneous shape" for a ragged nesting
        raise ValueError(f"{name} is not a rectangular array of numbers ({str(exc).split('.')[0]})") from None
    kind = a.dtype.kind
    if kind == "O":  # mixed Python objects: each must be a real number (not a bool, not complex)
        flat = a.ravel().tolist()
        for item in flat:
            if isinstance(item, (bool, np.bool_)) or not isinstance(item, (int, float, np.integer, np.floating)):
                kind = "b" if isinstance(item, (bool, np.bool_)) else "c" if isinstance(item, complex) else "?"
                break
        else:
            return a.astype(np.float64)
    if kind == "b":
        raise ValueError(f"{name} is boolean (True/False), not numbers")
    if kind == "c":
        raise ValueError(f"{name} is complex: give real values (the imaginary part would be dropped)")
    if kind not in "iuf":
        what = "strings" if kind in "US" else "other objects" if kind == "?" else a.dtype.name
        raise ValueError(f"{name} must hold real numbers, got {what}")
    return a.astype(np.float64)


MEMORY_FRACTION = 0.5  # of the memory available when a computation starts: what one array-heavy step may use
SMALL_BYTES = 256 << 20  # allocations below this are not checked (unless $FABRICFIT_MEMORY sets a limit)


def available_memory() -> int:
    """Bytes of memory available to this process now: $FABRICFIT_MEMORY (e.g. ``8G``, ``500M`` or bytes) if set,
    else the least of the system's MemAvailable and the cgroup's limit less its usage (Linux), else 8 GiB."""
    env = os.environ.get("FABRICFIT_MEMORY", "").strip()
    if env:
        try:
            return parse_bytes(env)
        except ValueError:
            raise ValueError(f"FABRICFIT_MEMORY must be a size such as 8G, 500M or 2000000000, got {env!r}") from None
    found = []
    with contextlib.suppress(OSError, ValueError, IndexError):
        with open("/proc/meminfo") as fh:
            for line in fh:
                if line.startswith("MemAvailable:"):
                    found.append(int(line.split()[1]) * 1024)
    with contextlib.suppress(OSError, ValueError):
        limit = open("/sys/fs/cgroup/memory.max").read().strip()
        if limit != "max":
            used = int(open("/sys/fs/cgroup/memory.current").read().strip())
            found.append(max(int(limit) - used, 0))
    return min(found) if found else 8 << 30


def parse_bytes(text: str) -> int:
    """``"8G"``, ``"500M"``, ``"64K"`` or a plain number of bytes as an int (ValueError otherwise)."""
    t = text.strip().upper().removesuffix("B").removesuffix("I")
    factor = {"K": 1 << 10, "M": 1 << 20, "G": 1 << 30, "T": 1 << 40}.get(t[-1:], 1)
    value = float(t[:-1] if factor > 1 else t)
    if not np.isfinite(value) or value * factor < 1:
        raise ValueError(text)
    return int(value * factor)


def format_bytes(n: float) -> str:
    """A byte count for a message: ``3.2 GB``, ``640 MB``."""
    for unit, size in (("TB", 1e12), ("GB", 1e9), ("MB", 1e6), ("kB", 1e3)):
        if n >= size:
            return f"{n / size:.2g} {unit}" if n / size < 10 else f"{n / size:.0f} {unit}"
    return f"{int(n)} bytes"


def check_memory(need: float, what: str, way_out: str) -> None:
    """One-line MemoryError-like ValueError before an allocation of about ``need`` bytes that exceeds the memory
    available (:func:`available_memory`): names the size, what needs it and ``way_out``."""
    if need < SMALL_BYTES and not os.environ.get("FABRICFIT_MEMORY"):  # every machine has this much
        return
    have = available_memory()
    if need > have:
        raise ValueError(
            f"{what} needs about {format_bytes(need)} of memory, more than the {format_bytes(have)} available: "
            f"{way_out} (or set FABRICFIT_MEMORY if more is free)"
        )
