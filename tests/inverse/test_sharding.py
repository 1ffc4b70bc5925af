"""fit_many shards a batch across devices: four forced host CPU devices give the one-device results."""

import json
import os
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import json, sys, numpy as np, jax, fabricfit as ff
    x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
    s = 1.2 * np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.HalfPlane(), x, d))
    err = 0.03 * np.abs(s) + 1e-3
    data = [ff.Profiles.from_arrays(d, x, s + err * np.random.default_rng(i).normal(size=s.shape), err,
                                         scene=ff.HalfPlane()) for i in range(10)]
    res = ff.fit_many(data, "incompressible-orthotropic", batch_size=4, progress=False)
    print(json.dumps({"devices": jax.device_count(), "values": [r.values for r in res],
                      "errors": [r.errors for r in res]}))
""")


def run(devices):
    env = dict(os.environ, XLA_FLAGS=f"--xla_force_host_platform_device_count={devices}", JAX_PLATFORMS="cpu")
    out = subprocess.run(
        [sys.executable, "-c", SCRIPT], env=env, capture_output=True, text=True, timeout=600, check=True
    )
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_sharded_fit_many_matches_one_device():
    one, four = run(1), run(4)
    assert one["devices"] == 1 and four["devices"] == 4
    for a, b in zip(one["values"] + one["errors"], four["values"] + four["errors"]):
        for k in a:
            assert abs(a[k] - b[k]) <= 1e-9 * (1 + abs(a[k])), (k, a[k], b[k])
