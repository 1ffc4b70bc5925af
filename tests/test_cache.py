"""The on-disk caches (fabricfit.cache): JAX's compilation cache on by default, and traced programs kept on disk
(traced_once), checked against plain jax.jit and by counting the traces a second process makes."""

import json
import os
import subprocess
import sys
from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from fabricfit import cache


class Pair(NamedTuple):
    a: jax.Array
    b: jax.Array


TRACES = []


def response(x, scale, *, power=2):
    """A pytree in and out, a static argument: what the fit's programs look like."""
    TRACES.append(power)
    return Pair(jnp.sin(x["u"]) ** power * scale, {"sum": jnp.sum(x["v"]) + scale})


ARGS = ({"u": np.linspace(0.0, 1.0, 5), "v": np.arange(3.0)}, 1.5)


def _same(a, b):
    for u, v in zip(jax.tree_util.tree_leaves(a), jax.tree_util.tree_leaves(b)):
        np.testing.assert_array_equal(np.asarray(u), np.asarray(v))
    assert jax.tree_util.tree_structure(a) == jax.tree_util.tree_structure(b)


OWN = cache.is_own


@pytest.fixture
def folder(tmp_path, monkeypatch):
    """A fresh folder for stored programs; this test module counted as the package's own code (its functions are
    stored, as the package's are)."""
    monkeypatch.setattr(cache, "exported_folder", lambda: str(tmp_path))
    monkeypatch.setattr(cache, "is_own", lambda m: m == __name__ or OWN(m))
    TRACES.clear()
    return tmp_path


def test_code_from_outside_the_package_is_never_stored(tmp_path, monkeypatch):
    """A function of another module (its source is not in the key) is plain jit, nothing stored; a module whose
    name merely starts with the package's is not the package."""
    monkeypatch.setattr(cache, "exported_folder", lambda: str(tmp_path))
    f = cache.traced_once(response, static_argnames=("power",))
    _same(f(*ARGS), jax.jit(response)(*ARGS))
    assert os.listdir(tmp_path) == []
    assert OWN("fabricfit") and OWN("fabricfit.response.layer")
    assert not OWN("fabricfit_ext") and not OWN("fabricfitx") and not OWN("fabricfit_launch")


def test_a_stored_program_is_called_without_tracing_and_equals_jit(folder):
    """The first call traces and stores one program per static value; a new wrapper (a new process's) calls the
    stored one without tracing; values and output structure equal jax.jit's."""
    want = jax.jit(response, static_argnames="power")(*ARGS, power=3)
    TRACES.clear()
    first = cache.traced_once(response, static_argnames=("power",))
    _same(first(*ARGS, power=3), want)
    first(*ARGS, power=3)  # the same question: no trace, no new file
    assert TRACES == [3] and len(os.listdir(folder)) == 1
    _same(first(*ARGS), jax.jit(response)(*ARGS))  # the default static value: its own program
    assert len(os.listdir(folder)) == 2
    TRACES.clear()
    second = cache.traced_once(response, static_argnames=("power",))
    _same(second(*ARGS, power=3), want)
    cache.forget()  # this process's programs dropped: read from disk again, not traced
    _same(first(*ARGS, power=3), want)
    assert TRACES == []


def test_new_shapes_source_or_a_broken_file_trace_again(folder, monkeypatch):
    """The key holds the shapes and dtypes, the package's source; an unreadable file is traced and rewritten."""
    f = cache.traced_once(response, static_argnames=("power",))
    f(*ARGS)
    f({"u": np.linspace(0.0, 1.0, 6), "v": np.arange(3.0)}, 1.5)
    f({"u": np.linspace(0.0, 1.0, 6).astype(np.float32), "v": np.arange(3.0)}, 1.5)
    assert len(TRACES) == 3 and len(os.listdir(folder)) == 3
    for path in folder.iterdir():
        path.write_bytes(b"not a program")
    want = jax.jit(response)(*ARGS)
    TRACES.clear()
    _same(cache.traced_once(response, static_argnames=("power",))(*ARGS), want)
    assert TRACES == [2]  # traced again
    TRACES.clear()
    cache.traced_once(response, static_argnames=("power",))(*ARGS)
    assert TRACES == []  # the rewritten file is read
    monkeypatch.setattr(cache, "_SOURCE", "another source")
    cache.traced_once(response, static_argnames=("power",))(*ARGS)
    assert len(os.listdir(folder)) == 4


def test_without_a_cache_or_under_a_trace_it_is_jit(monkeypatch, folder):
    """No compilation cache: plain jit (nothing stored). Called inside jit, grad or vmap: traced with the caller,
    and differentiable."""
    f = cache.traced_once(response, static_argnames=("power",))
    g = jax.grad(lambda s: f(*ARGS[:1], s).a.sum())(2.0)
    np.testing.assert_allclose(g, np.sum(np.sin(ARGS[0]["u"]) ** 2), rtol=1e-14)
    v = jax.vmap(lambda s: f(ARGS[0], s).b["sum"])(jnp.arange(3.0))
    np.testing.assert_allclose(v, 3.0 + np.arange(3.0))
    assert os.listdir(folder) == []
    monkeypatch.setattr(cache, "exported_folder", lambda: None)
    _same(f(*ARGS), jax.jit(response)(*ARGS))
    assert os.listdir(folder) == []


def test_a_second_process_does_not_trace_the_fit_program(tmp_path):
    """Two processes with one FABRICFIT_CACHE: the second fits the same data without tracing the half-plane's
    program (moment_response's Python body does not run) and lands on the same values."""
    script = (
        "import json, numpy as np, fabricfit as ff\n"
        "from fabricfit.inverse import kernel\n"
        "n = [0]\n"
        "import fabricfit.response.api as api\n"
        "orig = api.stress_points\n"
        "def counted(*a, **k):\n"
        "    n[0] += 1\n"
        "    return orig(*a, **k)\n"
        "kernel.stress_points = counted\n"
        "f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.1)\n"
        "x, d = np.linspace(-3, 3, 15), np.array([1.0, 2.0])\n"
        "s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, d))\n"
        "data = ff.Profiles.from_arrays(np.repeat(d, 15), np.tile(x, 2), s.ravel(), 0.01, scene=ff.HalfPlane())\n"
        "r = ff.fit(data, 'incompressible-orthotropic', n_starts=1)\n"
        "print(json.dumps({'traces': n[0], 'values': r.values}))\n"
    )
    env = dict(os.environ, FABRICFIT_CACHE=str(tmp_path / "c"), JAX_COMPILATION_CACHE_DIR="")
    env.pop("JAX_COMPILATION_CACHE_DIR")
    runs = [json.loads(subprocess.run([sys.executable, "-c", script], env=env, capture_output=True, text=True,
                                      check=True).stdout.splitlines()[-1]) for _ in range(2)]  # fmt: skip
    assert runs[0]["traces"] >= 1 and runs[1]["traces"] == 0, runs
    assert runs[0]["values"] == runs[1]["values"]
    assert os.listdir(tmp_path / "c" / cache.EXPORTED)


def test_the_compilation_cache_setting(tmp_path, monkeypatch):
    """FABRICFIT_CACHE=off leaves JAX alone (None); a folder that cannot be made is no cache (None)."""
    assert cache.enable_compilation_cache("off") is None
    blocker = tmp_path / "file"
    blocker.write_text("")
    assert cache.enable_compilation_cache(str(blocker / "sub")) is None
    assert cache.default_cache_dir().endswith(os.path.join("fabricfit", "jax"))


def test_jit_s_own_rules_for_arguments_and_weak_types(folder):
    """Arguments bind as under jit (a missing, an extra, an unknown or a repeated one is a TypeError); weak
    types are jit's: a NumPy float64 scalar is strong, a Python float weak, whatever the order of the calls."""
    f = cache.traced_once(response, static_argnames=("power",))
    for bad in (lambda: f(*ARGS, 3), lambda: f(*ARGS, exponent=3), lambda: f(*ARGS, scale=2.0), lambda: f(ARGS[0])):
        with pytest.raises(TypeError):
            bad()
    x = {"u": np.linspace(0.0, 1.0, 5).astype(np.float16), "v": np.arange(3.0, dtype=np.float16)}
    for scale in (np.float64(2.0), 2.0, jnp.asarray(2.0), jnp.asarray(2.0, dtype=jnp.float64)):
        got, want = f(x, scale), jax.jit(response)(x, scale)
        assert got.a.dtype == want.a.dtype and got.b["sum"].dtype == want.b["sum"].dtype, (type(scale), got.a.dtype)


def test_closures_foreign_types_and_foreign_bases_are_not_stored(tmp_path, monkeypatch):
    """What the key cannot hold is traced in the process (jax.jit): a closure is refused up front; arguments
    with a pytree type from outside the package (a user's scene subclass, whose code and globals are not in the
    package's source) and a registered base from outside it store nothing; under jax.disable_jit the Python
    body runs."""
    import dataclasses
    from typing import ClassVar

    import fabricfit as ff
    from fabricfit import scenes

    folder = tmp_path  # this test module's code is foreign here (no is_own patch)
    monkeypatch.setattr(cache, "exported_folder", lambda: str(folder))
    TRACES.clear()

    def local(x):
        return x

    with pytest.raises(ValueError, match="not a module-level function"):
        cache.traced_once(local)

    factor = {"value": 1.0}

    @jax.tree_util.register_dataclass
    @dataclasses.dataclass(frozen=True)
    class Scaled(ff.HalfPlane):
        kind: ClassVar[str] = "scaled-test"

        def stress_grid(self, *a):
            return tuple(factor["value"] * v for v in super().stress_grid(*a))

    try:
        f = ff.Fabric.incompressible(kb1=0.2)
        one = float(ff.stress(f, Scaled(), 0.3, 1.0).yy)
        factor["value"] = 2.0
        cache.forget()
        jax.clear_caches()
        assert float(ff.stress(f, Scaled(), 0.3, 1.0).yy) == pytest.approx(2 * one, rel=1e-14)  # not stale
    finally:
        scenes.SCENES.pop("scaled-test", None)

    class Foreign(scenes.Base):  # registered by subclassing; removed again below
        name = "foreign-test"
        modal_rows = ("pp", "qq")
        transfer_rows = (0, 1)
        advice = (0, "")

    before = set(os.listdir(folder))
    try:
        assert scenes.bases_key() is None
        ff.stress(f, ff.HalfPlane(), np.zeros(5), np.ones(1))  # a new grid bucket: a new program, not stored
        assert set(os.listdir(folder)) == before
    finally:
        scenes.BASES.pop("foreign-test")
    assert scenes.bases_key() is not None
    ff.stress(f, ff.HalfPlane(), np.zeros(7), np.ones(1))  # another new bucket, the package's own code: stored
    assert len(os.listdir(folder)) > len(before)
    g = cache.traced_once(response, static_argnames=("power",))
    TRACES.clear()
    with jax.disable_jit():
        g(*ARGS)
        g(*ARGS)
    assert TRACES == [2, 2]
