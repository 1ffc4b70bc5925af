import jax

jax.config.update("jax_enable_x64", True)

import fabricfit  # noqa: E402,F401  (x64 also switched on by the package)


import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_executables():
    """Drop JAX's compiled executables after each test module: every executable holds memory maps,
    and one worker accumulating hundreds of them can exhaust vm.max_map_count (65530)."""
    yield
    jax.clear_caches()
