"""Per-call time of a jitted sigma_yy profile evaluation (8 depths x 256 points), and first-call latency.

Run: python benchmarks/forward_timing.py   (median of 200 calls after compilation)
"""

import platform
import time

import jax
import numpy as np
from _timing import median_time

import fabricfit as ff


def main():
    x = np.linspace(-5, 5, 256)
    d = np.linspace(0.5, 4, 8)
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"{jax.device_count()} {jax.default_backend()} device(s), jax {jax.__version__}"
    )
    cases = [
        ("half-plane closed", ff.HalfPlane(), dict(method="closed")),
        ("half-plane radial", ff.HalfPlane(), dict(method="radial")),
        ("half-plane spectral", ff.HalfPlane(), dict(method="spectral", n_k=512)),
        ("layer h=5, n_k=512", ff.Layer(thickness=5.0), dict(n_k=512)),
    ]
    for name, scene, opts in cases:
        fun = jax.jit(lambda m, scene=scene, opts=opts: ff.sigma_yy(ff.Fabric.from_array(m), scene, x, d, **opts))
        t0 = time.perf_counter()
        fun(f.to_array()).block_until_ready()
        first = time.perf_counter() - t0
        t = median_time(lambda: fun(f.to_array()).block_until_ready(), 200)
        g = jax.jit(
            jax.grad(lambda m, scene=scene, opts=opts: ff.sigma_yy(ff.Fabric.from_array(m), scene, x, d, **opts).sum())
        )
        tg = median_time(lambda: g(f.to_array()).block_until_ready(), 200)
        print(
            f"{name:20s} forward {t * 1e6:9.1f} us   gradient (8 moments) {tg * 1e6:9.1f} us   "
            f"first call (compile) {first:5.1f} s"
        )


if __name__ == "__main__":
    main()
