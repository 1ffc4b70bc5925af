"""The on-disk XLA compilation cache, on by default, so that a second session starts warm.

``import fabricfit`` points JAX's persistent compilation cache at ``$FABRICFIT_CACHE`` (default
``~/.cache/fabricfit/jax``); ``FABRICFIT_CACHE=off`` leaves JAX's own setting alone (no cache unless
``JAX_COMPILATION_CACHE_DIR`` is set). A cache directory the user already chose for JAX is kept.
Programs that compile in less than ``MIN_COMPILE_SECONDS`` (0.05 s) are not written (reading one back
costs about as much); the fit's small programs (the family's chain rule, the moments' map, the admissibility
check: 0.15-0.4 s each to compile, about 0.015 s to read) are kept. The cache is keyed by JAX on the
program, the backend and the versions, so a stale entry is never used.
"""

from __future__ import annotations

import functools
import hashlib
import inspect
import os
import pathlib
import pickle
import threading

import jax
import jaxlib
import numpy as np
from jax import export

MIN_COMPILE_SECONDS = 0.05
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


# ---------------------------------------------------------------------------- traced programs kept on disk
EXPORTED = "exported"  # the sub-folder of the compilation cache that holds traced programs (jax.export)
PACKAGE = __name__.split(".")[0]
_SOURCE = None
_MEMOS = []  # every traced_once wrapper's programs of this process (forget() empties them)
#: Parts of every stored program's key owned by other modules: each a callable returning a description of
#: what it registers (e.g. the scenes' bases, which a layer's program holds), or None when that includes code
#: from outside the package (then programs are traced in the process, as by jax.jit, not stored).
KEY_PARTS: list = []
_CONFIG = ("jax_enable_x64", "jax_numpy_dtype_promotion", "jax_numpy_rank_promotion", "jax_default_matmul_precision",
           "jax_enable_checks")  # fmt: skip


def forget() -> None:
    """Drop the programs :func:`traced_once` holds in this process (with ``jax.clear_caches()``: their compiled
    forms are then loaded again from the caches on disk)."""
    for memo in _MEMOS:
        memo.clear()


def exported_folder() -> str | None:
    """Where :func:`traced_once` keeps traced programs: the compilation cache's ``exported/`` folder (None when
    there is no compilation cache)."""
    folder = jax.config.jax_compilation_cache_dir
    return os.path.join(folder, EXPORTED) if folder else None


def source_hash() -> str | None:
    """A digest of the package's own source (every ``fabricfit/**/*.py``): a traced program is reused only by the
    code that traced it. None when the source cannot be read (then nothing is stored)."""
    global _SOURCE
    if _SOURCE is None:
        h = hashlib.sha256()
        root = pathlib.Path(__file__).resolve().parent
        files = sorted(root.rglob("*.py"))
        for p in files:
            h.update(str(p.relative_to(root)).encode())
            h.update(p.read_bytes())
        _SOURCE = h.hexdigest() if files else ""
    return _SOURCE or None


def is_own(module: str) -> bool:
    """Whether ``module`` is the package or one of its modules (``fabricfit_ext`` is not: its code is not keyed)."""
    return module == PACKAGE or module.startswith(PACKAGE + ".")


def _own_types(tree) -> tuple | None:
    """The (module, qualified name) of every custom pytree node in ``tree`` (a PyTreeDef), or None when one is
    defined outside the package (its code, and what it reads at run time, cannot be keyed)."""
    out = []
    stack = [tree]
    while stack:
        t = stack.pop()
        data = t.node_data()
        if data is not None:
            kind = data[0]
            if kind.__module__ not in ("builtins", "collections") and not is_own(kind.__module__):
                return None
            out.append((kind.__module__, kind.__qualname__))
        stack.extend(t.children())
    return tuple(out)


def remember(memo: dict) -> dict:
    """Register a module's own dict of compiled programs so that :func:`forget` empties it too; returns it."""
    _MEMOS.append(memo)
    return memo


#: the JAX settings that change a compiled program (part of every stored program's key)
SETTINGS = _CONFIG


def is_weak(v) -> bool:
    """Whether a leaf is weakly typed as jax.jit sees it (:func:`_is_weak`): part of a compiled program's key."""
    return _is_weak(v)


def _is_weak(v) -> bool:
    """Whether a leaf is weakly typed as jax.jit sees it: a Python scalar, or a weakly typed JAX array."""
    return type(v) in (bool, int, float, complex) or bool(getattr(v, "weak_type", False))


def traced_once(fn=None, *, static_argnames: tuple = ()):
    """``jax.jit(fn, static_argnames=...)`` whose traced and lowered program is also kept on disk (``jax.export``,
    serialised, in the compilation cache's ``exported/`` folder), so a later process calls the stored program
    instead of tracing ``fn`` again (a layer's fit program takes seconds to trace; its compiled form then comes
    from the persistent compilation cache). ``fn`` is a module-level function of the package (one from elsewhere
    is plain jit: its source is not keyed). Keyed on the package's source (:func:`source_hash`), the JAX and NumPy
    versions, the backend, the JAX settings that change a program (x64, dtype and rank promotion, matmul
    precision, checks), :data:`KEY_PARTS`, the arguments' tree structure
    (node types by module and name, static metadata included), shapes, dtypes and weak types, and the static
    arguments. It is ``jax.jit`` as it is without a compilation cache (``FABRICFIT_CACHE=off``), under
    ``jax.disable_jit()``, with traced arguments (inside a caller's jit, grad or vmap), or when the arguments
    hold pytree types, or a registry holds code, from outside the package. A stored program that cannot be read
    or run is traced again and rewritten."""
    if fn is None:
        return lambda f: traced_once(f, static_argnames=static_argnames)

    if "<locals>" in fn.__qualname__:
        raise ValueError(f"traced_once: {fn.__qualname__} is not a module-level function (its closure is not keyed)")
    jitted = jax.jit(fn, static_argnames=static_argnames)
    if not is_own(fn.__module__):  # its source is not in source_hash(): a stored program would go stale
        jitted.jitted = jitted
        return jitted
    signature = inspect.signature(fn)
    order = tuple(signature.parameters)
    names = tuple(k for k in order if k not in static_argnames)
    memo = {}
    _MEMOS.append(memo)

    @functools.wraps(fn)
    def call(*args, **kwargs):
        folder = exported_folder()
        if not folder or jax.config.jax_disable_jit:
            return jitted(*args, **kwargs)
        bound = signature.bind(*args, **kwargs)  # jit's own errors for missing, extra or repeated arguments
        bound.apply_defaults()
        arguments = bound.arguments
        leaves, tree = jax.tree_util.tree_flatten(tuple(arguments[k] for k in names))
        if any(isinstance(v, jax.core.Tracer) for v in leaves):
            return jitted(*args, **kwargs)
        static = tuple(arguments[k] for k in static_argnames)
        avals = tuple((np.shape(v), jax.dtypes.result_type(v), _is_weak(v)) for v in leaves)
        fast = (
            tree,
            static,
            avals,
            tuple(getattr(jax.config, c) for c in _CONFIG),
            tuple(part() for part in KEY_PARTS),
        )  # this process's key (a base registered later: a new one)
        program = memo.get(fast)
        if program is None:
            program = memo[fast] = _program(folder, fn, names, tree, dict(zip(static_argnames, static)), avals)
        if program[0] is None:
            return jitted(*args, **kwargs)
        run, out_tree, path = program
        try:
            out = run(*leaves)
        except Exception:  # noqa: BLE001 - a stored program that no longer runs here: trace it again
            if path is None:
                raise
            _remove(path)
            program = memo[fast] = _program(folder, fn, names, tree, dict(zip(static_argnames, static)), avals)
            return call(*args, **kwargs)
        return jax.tree_util.tree_unflatten(out_tree, out)

    call.jitted = jitted
    return call


def _program(folder, fn, names, tree, static, avals):
    """(run, output tree, path of the file read or None when traced here) of the stored program for these
    arguments, tracing, exporting and storing it when there is none; (None, None, None) when it cannot be kept
    (foreign code, unreadable source): the caller uses jax.jit."""
    own, source = _own_types(tree), source_hash()
    parts = [part() for part in KEY_PARTS]
    if own is None or source is None or any(p is None for p in parts):
        return None, None, None

    what = (source, jax.__version__, jaxlib.__version__, np.__version__, jax.default_backend(),
            tuple((c, str(getattr(jax.config, c))) for c in _CONFIG), tuple(parts),
            f"{fn.__module__}.{fn.__qualname__}", names, own, repr(tree), repr(tuple(sorted(static.items()))),
            tuple((shape, str(dt), weak) for shape, dt, weak in avals))  # fmt: skip
    key = hashlib.sha256(repr(what).encode()).hexdigest()[:32]
    specs = tuple(jax.ShapeDtypeStruct(shape, dt, weak_type=weak) for shape, dt, weak in avals)
    exp, out_tree, path = _exported(folder, key, fn, names, tree, static, specs)
    if exp is None:
        return None, None, None
    return jax.jit(exp.call), out_tree, path


def _remove(path):
    try:
        os.remove(path)
    except OSError:
        pass


def _exported(folder, key, fn, names, tree, static, specs):
    """(exported program, its outputs' tree structure, the path when read from disk else None) of the stored
    program ``key``, or of ``fn`` traced, exported and stored (atomically: the outputs' structure pickled beside
    the serialised program); (None, None, None) when ``fn`` cannot be exported (a host callback, say)."""
    path = os.path.join(folder, key + ".jaxexport")
    try:
        with open(path, "rb") as f:
            out_tree, blob = pickle.load(f)
        return export.deserialize(bytearray(blob)), out_tree, path
    except Exception:  # noqa: BLE001 - absent, unreadable or from another serialisation version: trace again
        pass
    shape = {}

    def flat(*leaves):
        out = fn(**dict(zip(names, jax.tree_util.tree_unflatten(tree, leaves))), **static)
        values, shape["tree"] = jax.tree_util.tree_flatten(out)
        return values

    try:
        exp = export.export(jax.jit(flat))(*specs)
    except NotImplementedError:  # e.g. host callbacks cannot be serialised: traced in the process instead
        return None, None, None
    try:
        os.makedirs(os.path.dirname(path), exist_ok=True)
        tmp = f"{path}.{os.getpid()}.{threading.get_ident()}.tmp"
        with open(tmp, "wb") as f:
            pickle.dump((shape["tree"], bytes(exp.serialize())), f)
        os.replace(tmp, path)
    except Exception:  # noqa: BLE001 - a read-only cache, no serialiser: the program runs, traced here only
        pass
    return exp, shape["tree"], None
