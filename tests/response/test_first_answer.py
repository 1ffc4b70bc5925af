"""Time to first answer, as behaviour (no timing): new grids of a similar size and new fabrics reuse a
compiled program, the padding never changes a result, and the compilation cache is on by default."""

import logging
import os
import subprocess
import sys

import jax
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.response.api import bucket_size, pad_to_bucket

F0 = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
F1 = ff.Fabric.incompressible(kb1=0.15, kb3=-0.1)
DEPTH = np.array([0.2, 0.5, 0.8])


class _Compiles(logging.Handler):
    def __init__(self):
        super().__init__(logging.DEBUG)
        self.names = []

    def emit(self, record):
        msg = record.getMessage()
        if msg.startswith("Compiling "):
            self.names.append(msg.split(" ")[1])


def compiled(fun):
    """The names of the programs ``fun()`` compiles (jax_log_compiles)."""
    handler = _Compiles()
    root = logging.getLogger("jax")
    root.addHandler(handler)
    old = jax.config.jax_log_compiles
    jax.config.update("jax_log_compiles", True)
    try:
        fun()
    finally:
        jax.config.update("jax_log_compiles", old)
        root.removeHandler(handler)
    return handler.names


def test_bucket_sizes():
    sizes = [bucket_size(n) for n in range(1, 5000)]
    assert all(b >= n for n, b in zip(range(1, 5000), sizes))
    assert all(b <= 1.5 * n for n, b in zip(range(3, 5000), sizes[2:]))  # at most a third is padding
    assert len(set(sizes)) <= 25 and sizes[:12] == [1, 2, 3, 4, 6, 6, 8, 8, 12, 12, 12, 12]
    a = np.arange(5.0)
    np.testing.assert_array_equal(pad_to_bucket(a), [0, 1, 2, 3, 4, 4])
    assert pad_to_bucket(np.zeros(0)).size == 0


@pytest.mark.parametrize("scene", [ff.HalfPlane(angle=0.2, sensor_width=0.1), ff.Layer(thickness=1.0)])
def test_a_new_length_in_the_same_bucket_compiles_nothing_and_padding_changes_nothing(scene):
    x = np.linspace(-2, 2, 230)
    ff.sigma_yy(F0, scene, x[:200], DEPTH)
    names = compiled(lambda: np.asarray(ff.sigma_yy(F0, scene, x, DEPTH[::-1])))
    assert not names, names  # not even a small eager op
    # the padded call gives, point by point, what an unpadded jitted call gives
    whole = jax.jit(lambda f, xx, dd: ff.sigma_yy(f, scene, xx, dd))(F0, x, DEPTH[:2])
    np.testing.assert_allclose(ff.sigma_yy(F0, scene, x, DEPTH[:2]), whole, rtol=1e-14, atol=0)
    assert ff.sigma_yy(F0, scene, x[:7], DEPTH[1]).shape == (7,)
    assert ff.sigma_yy(F0, scene, 0.3, DEPTH[1]).shape == ()


def test_rtol_does_not_make_each_fabric_a_compile_key():
    scene = ff.Layer(thickness=1.0)
    x = np.linspace(-2, 2, 64)
    n0, t0 = ff.spectral_resolution(F0, scene, x, DEPTH, 1e-8)
    n1, t1 = ff.spectral_resolution(F1, scene, x, DEPTH, 1e-8)
    assert n0 == n1 and t0 != t1  # same node bucket, another tail
    ff.sigma_yy(F0, scene, x, DEPTH, rtol=1e-8)
    names = compiled(lambda: np.asarray(ff.sigma_yy(F1, scene, x, DEPTH, rtol=1e-8)))
    assert not [n for n in names if "_stress" in n], names


def test_the_compilation_cache_is_on_by_default_and_can_be_turned_off(tmp_path):
    code = "import jax, fabricfit; print(jax.config.jax_compilation_cache_dir or '')"
    env = {k: v for k, v in os.environ.items() if k not in ("FABRICFIT_CACHE", "JAX_COMPILATION_CACHE_DIR")}
    run = lambda **e: subprocess.run(  # noqa: E731
        [sys.executable, "-c", code], env={**env, **e}, capture_output=True, text=True, check=True
    ).stdout.strip()
    assert run(XDG_CACHE_HOME=str(tmp_path)) == str(tmp_path / "fabricfit" / "jax")
    assert run(FABRICFIT_CACHE=str(tmp_path / "mine")) == str(tmp_path / "mine")
    assert run(FABRICFIT_CACHE="off") == ""
    assert run(FABRICFIT_CACHE="off", JAX_COMPILATION_CACHE_DIR=str(tmp_path / "jax")) == str(tmp_path / "jax")
