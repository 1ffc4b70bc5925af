import os
import shutil
import tempfile

os.environ.setdefault("MPLBACKEND", "Agg")  # figures are written, never shown (notebook kernels inherit it)
# Compiling dominates the suite. XLA's LLVM backend at -O0 without its expensive passes compiles the layer programs
# ~25 % faster (a layer gradient test 41 -> 31 s) and runs them somewhat slower (equal wall time on the sensors'
# runtime-heavy references, 20 % less CPU); the HLO optimisations and IEEE semantics (no fast math) are unchanged,
# so every tolerance holds. Subprocesses and notebook kernels inherit it. FABRICFIT_TEST_XLA_DEFAULTS=1: XLA's own.
_FAST_COMPILE = "--xla_backend_optimization_level=0 --xla_llvm_disable_expensive_passes=true"
if not os.environ.get("FABRICFIT_TEST_XLA_DEFAULTS") and "xla_backend_optimization_level" not in os.environ.get(
    "XLA_FLAGS", ""
):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " " + _FAST_COMPILE).strip()

import jax  # noqa: E402

jax.config.update("jax_enable_x64", True)

import pytest  # noqa: E402

import fabricfit  # noqa: E402  (x64 also switched on by the package)
import fabricfit.cache  # noqa: E402


def pytest_configure(config):
    """One on-disk XLA compilation cache for this test run, shared by the xdist workers, the CLI
    subprocesses and the notebook kernels (they inherit the environment): a program compiled once
    in the run (the bundled-layer fit, say) is not compiled again after ``jax.clear_caches`` or in
    another process. It starts empty and is removed at the end, so every run, local or CI, pays
    every first compilation."""
    if hasattr(config, "workerinput") or "JAX_COMPILATION_CACHE_DIR" in os.environ:
        return  # an xdist worker (inherits the controller's), or the caller chose one
    path = tempfile.mkdtemp(prefix="fabricfit-test-jax-cache-")
    config._fabricfit_cache = path
    os.environ["JAX_COMPILATION_CACHE_DIR"] = path
    os.environ["FABRICFIT_CACHE"] = path  # the command line's own cache setting
    jax.config.update("jax_compilation_cache_dir", path)  # this process imported jax already


def pytest_unconfigure(config):
    path = getattr(config, "_fabricfit_cache", None)
    if path:
        shutil.rmtree(path, ignore_errors=True)


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_executables():
    """Drop JAX's compiled executables after each test module: every executable holds memory maps,
    and one worker accumulating hundreds of them can exhaust vm.max_map_count (65530)."""
    yield
    jax.clear_caches()
    fabricfit.cache.forget()
