"""The on-disk XLA compilation cache, on by default, so that a second session starts warm.

``import fabricfit`` points JAX's persistent compilation cache at ``$FABRICFIT_CACHE`` (default
``~/.cache/fabricfit/jax``); ``FABRICFIT_CACHE=off`` leaves JAX's own setting alone (no cache unless
``JAX_COMPILATION_CACHE_DIR`` is set). A cache directory the user already chose for JAX is kept.
Programs that compile in less than ``MIN_COMPILE_SECONDS`` are not written (they cost more to
store than to rebuild). The cache is keyed by JAX on the program, the backend and the versions,
so a stale entry is never used.
"""

from __future__ import annotations

import os

import jax

MIN_COMPILE_SECONDS = 0.5
ENV = "FABRICFIT_CACHE"


def default_cache_dir() -> str:
    """``$XDG_CACHE_HOME/fabricfit/jax`` (``~/.cache/fabricfit/jax`` when unset)."""
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return os.path.join(base, "fabricfit", "jax")


def enable_compilation_cache(path: str | None = None) -> str | None:
    """Use ``path`` (default: ``$FABRICFIT_CACHE`` or :func:`default_cache_dir`) as the persistent
    compilation cache; returns the directory in use, or None when off or not writable."""
    setting = os.environ.get(ENV, "") if path is None else path
    if setting.lower() == "off":
        return None
    chosen = jax.config.jax_compilation_cache_dir
    if path is None and not setting and chosen:
        return chosen  # the user configured JAX's cache directly
    folder = setting or default_cache_dir()
    try:
        os.makedirs(folder, exist_ok=True)
    except OSError:
        return None  # a read-only home: run without the cache
    if not os.access(folder, os.W_OK):
        return None
    jax.config.update("jax_compilation_cache_dir", folder)
    jax.config.update("jax_persistent_cache_min_compile_time_secs", MIN_COMPILE_SECONDS)
    return folder
