import jax

jax.config.update("jax_enable_x64", True)

import fabricfit  # noqa: E402,F401  (x64 also switched on by the package)
