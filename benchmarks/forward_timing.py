"""Per-call time of a jitted half-plane sigma_yy profile evaluation (8 depths x 256 points).

Run: python benchmarks/forward_timing.py   (median of 200 calls after compilation)
"""

import platform
import time

import jax
import numpy as np

import fabricfit as ff


def median_time(fun, *args, n=200):
    fun(*args).block_until_ready()
    ts = []
    for _ in range(n):
        t = time.perf_counter()
        fun(*args).block_until_ready()
        ts.append(time.perf_counter() - t)
    return float(np.median(ts))


def main():
    x = np.linspace(-5, 5, 256)
    d = np.linspace(0.5, 4, 8)
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    print(f"machine: {platform.processor() or platform.machine()}, {jax.device_count()} {jax.default_backend()} device(s), jax {jax.__version__}")
    for method in ("radial", "spectral"):
        fun = jax.jit(lambda m, method=method: ff.sigma_yy(ff.Fabric.from_array(m), ff.HalfPlane(), x, d, method=method))
        t = median_time(fun, f.to_array())
        g = jax.jit(jax.grad(lambda m, method=method: ff.sigma_yy(ff.Fabric.from_array(m), ff.HalfPlane(), x, d, method=method).sum()))
        tg = median_time(g, f.to_array())
        print(f"{method:9s} forward {t * 1e6:8.1f} us   gradient (8 moments) {tg * 1e6:8.1f} us")


if __name__ == "__main__":
    main()
