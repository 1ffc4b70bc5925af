"""fit_many throughput against the number of JAX CPU devices (XLA_FLAGS=--xla_force_host_platform_device_count=N),
4096 two-parameter half-plane fits at the default batch, each device count in a fresh process.

Run: python benchmarks/devices.py   (about 1 min on 2 cores; prints one JSON line per device count)
"""

import os
import subprocess
import sys

code = r"""
import time, json, numpy as np, jax, fabricfit as ff
T = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
s = np.asarray(ff.sigma_yy(T, ff.HalfPlane(), x, d)); err = 0.03 * np.abs(s) + 1e-3
many = [ff.Profiles.from_arrays(d, x, s + err * np.random.default_rng(i).normal(size=s.shape), err,
                                scene=ff.HalfPlane()) for i in range(4096)]
ff.fit_many(many[:64], nuisances=(), progress=False)
t = time.perf_counter(); r = ff.fit_many(many, nuisances=(), progress=False); dt = time.perf_counter() - t
print(json.dumps({"devices": jax.device_count(), "fits_per_second": len(many) / dt, "kb1_0": r[0].values["kb1"]}))
"""
for n in (1, 2, 4):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={n}")
    out = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True)
    print(out.stdout.strip().splitlines()[-1] if out.stdout.strip() else out.stderr[-500:], flush=True)
