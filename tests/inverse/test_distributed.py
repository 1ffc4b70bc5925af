"""fit_many over a jax.distributed cluster: two local CPU processes (coordinator on localhost) give
the single-process answers."""

import json
import os
import socket
import subprocess
import sys
import textwrap

SCRIPT = textwrap.dedent("""
    import json, sys
    import jax
    n_proc, pid, port = int(sys.argv[1]), int(sys.argv[2]), int(sys.argv[3])
    if n_proc > 1:
        jax.config.update("jax_cpu_collectives_implementation", "gloo")
        jax.distributed.initialize(f"localhost:{port}", num_processes=n_proc, process_id=pid,
                                   initialization_timeout=120)
    import numpy as np
    import fabricfit as ff
    x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
    s = 1.2 * np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.HalfPlane(), x, d))
    err = 0.03 * np.abs(s) + 1e-3
    rng = [np.random.default_rng(i) for i in range(6)]
    data = [ff.Profiles.from_arrays(d, x, s + err * r.normal(size=s.shape), err, scene=ff.HalfPlane()) for r in rng]
    res = ff.fit_many(data, "incompressible-orthotropic", batch_size=6, progress=False)
    print(json.dumps({"processes": jax.process_count(), "devices": jax.device_count(),
                      "local": jax.local_device_count(), "values": [r.values for r in res],
                      "errors": [r.errors for r in res]}))
""")


def _free_port():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def _run(n_proc):
    env = dict(os.environ, JAX_PLATFORMS="cpu", XLA_FLAGS="--xla_force_host_platform_device_count=1")
    port = _free_port()
    procs = [
        subprocess.Popen(
            [sys.executable, "-c", SCRIPT, str(n_proc), str(i), str(port)],
            env=env,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        for i in range(n_proc)
    ]
    outs = []
    for p in procs:
        out, err = p.communicate(timeout=600)
        assert p.returncode == 0, err[-3000:]
        outs.append(json.loads(out.strip().splitlines()[-1]))
    return outs


def test_fit_many_over_two_processes_matches_one():
    (one,) = _run(1)
    two = _run(2)
    assert one["processes"] == 1 and all(r["processes"] == 2 and r["devices"] == 2 and r["local"] == 1 for r in two)
    for r in two:  # every process gets every result
        for a, b in zip(one["values"] + one["errors"], r["values"] + r["errors"]):
            for k in a:
                assert abs(a[k] - b[k]) <= 1e-9 * (1 + abs(a[k])), (k, a[k], b[k])
