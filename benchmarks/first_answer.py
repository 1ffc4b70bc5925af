"""Time to first answer: what a user waits for before a result, measured in fresh processes.

Run: python benchmarks/first_answer.py [--smoke] [--json FILE]   (also a section of benchmarks/run.py)

Keys (seconds, wall clock, each in a fresh Python process unless said otherwise):
  main_job_seconds_cold        `fabricfit fit --out … --plot …` with an empty compilation cache
  main_job_seconds_warm        the same command again, the cache now filled
  compile_seconds_fit_layer    first ff.fit of the bundled layer example minus a repeated fit (in-process)
  fit_first_solve_seconds_layer, fit_first_analysis_seconds_layer   that first fit's FitResult.seconds
  fit_steps_layer, fit_chi2_layer   its LM iterations and chi^2; each fit key again with the suffix
                               _optimistix for solver="optimistix-lm" (side by side, same run)
  new_shape_seconds_layer      eager layer sigma_yy, warmed on 200 points, then 230 points (same bucket)
  new_bucket_seconds_layer     the same, then 400 points (a new bucket: a compilation)
  new_shape_seconds_halfplane  eager half-plane sigma_yy, warmed on 200 points, then 230
  new_fabric_seconds_layer_rtol  eager layer sigma_yy with rtol=1e-8, warmed on one fabric, then a new fabric
  hlo_lines_layer_forward/_jacobian, compile_seconds_layer_forward/_jacobian   the layer model's compiled
                               size on the bundled grid (n_k = 256), and its Jacobian in the eight moments
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time

from _report import emit

PROBE = r"""
import json, sys, time
import numpy as np
import fabricfit as ff
what = sys.argv[1]
f0 = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
f1 = ff.Fabric.incompressible(kb1=0.15, kb3=-0.1)
depth = np.array([0.2, 0.5, 0.8])
scene = ff.Layer(thickness=1.0) if "layer" in what else ff.HalfPlane()
opts = {"rtol": 1e-8} if "rtol" in what else {}
x = lambda n: np.linspace(-2.0, 2.0, n)
np.asarray(ff.sigma_yy(f0, scene, x(200), depth, **opts))
t = time.perf_counter()
if what.startswith("fabric"):
    np.asarray(ff.sigma_yy(f1, scene, x(200), depth, **opts))
else:
    np.asarray(ff.sigma_yy(f0, scene, x(400 if "bucket" in what else 230), depth, **opts))
print(json.dumps({"seconds": time.perf_counter() - t}))
"""

FIT = r"""
import json, sys, time, warnings
import fabricfit as ff
warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
data = ff.load_example("square45_r0.1")
solver = sys.argv[1]
t = time.perf_counter(); r = ff.fit(data, "orthotropic", solver=solver); first = time.perf_counter() - t
t = time.perf_counter(); ff.fit(data, "orthotropic", solver=solver); again = time.perf_counter() - t
print(json.dumps({"first": first, "again": again, "solve": r.seconds["solve (incl. compile)"],
                  "analysis": r.seconds["analysis"], "steps": r.steps, "chi2": r.chi2}))
"""


SIZE = r"""
import json, time, jax, jax.numpy as jnp, numpy as np
import fabricfit as ff
from fabricfit.response.layer import layer_stress
data = ff.load_example("square45_r0.1")
x, depth = jnp.asarray(np.unique(data.x)), jnp.asarray(data.depths)
v0 = ff.Fabric.incompressible(kb1=0.1, kb3=-0.1).to_array()
res = data.scene.resolution_for(256, 40.0)
f = lambda v: jnp.stack(layer_stress(ff.Fabric.from_array(v), data.scene, x, depth, res, 8))
out = {}
for key, g in (("forward", f), ("jacobian", jax.jacfwd(f))):
    t = time.perf_counter(); c = jax.jit(g).lower(v0).compile()
    out[key] = (len(c.as_text().splitlines()), time.perf_counter() - t)
print(json.dumps(out))
"""


def _python(code, *args, env=None):
    out = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True, env=env, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def _env(cache):
    return dict(os.environ, FABRICFIT_CACHE=cache, JAX_PLATFORMS=os.environ.get("JAX_PLATFORMS", "cpu"))


def new_shapes(out):
    """The in-session costs of a new grid and a new fabric (cache off: what the compiler does)."""
    env = _env("off")
    for key, what in (
        ("new_shape_seconds_layer", "layer"),
        ("new_bucket_seconds_layer", "layer-bucket"),
        ("new_shape_seconds_halfplane", "halfplane"),
        ("new_fabric_seconds_layer_rtol", "fabric-layer-rtol"),
    ):
        out[key] = _python(PROBE, what, env=env)["seconds"]


def main_job(out):
    """The README's main job, cold (empty cache) and warm (the cache it filled), in a scratch folder."""
    with tempfile.TemporaryDirectory() as tmp:
        env = _env(os.path.join(tmp, "cache"))
        exe = os.path.join(os.path.dirname(sys.executable), "fabricfit")
        cmd = [exe, "fit", "--out", os.path.join(tmp, "result.json"), "--plot", os.path.join(tmp, "fit.png")]
        for key in ("main_job_seconds_cold", "main_job_seconds_warm"):
            t = time.perf_counter()
            subprocess.run(cmd, capture_output=True, text=True, env=env, check=True, cwd=tmp)
            out[key] = time.perf_counter() - t


def fit_compile(out):
    """The bundled layer fit with the default LM and, side by side, optimistix's LM (same data, starts)."""
    for solver, suffix in (("lm", ""), ("optimistix-lm", "_optimistix")):
        r = _python(FIT, solver, env=_env("off"))
        out["compile_seconds_fit_layer" + suffix] = r["first"] - r["again"]
        out["fit_seconds_layer_compiled" + suffix] = r["again"]
        out["fit_first_solve_seconds_layer" + suffix] = r["solve"]  # FitResult.seconds: compile + run
        out["fit_first_analysis_seconds_layer" + suffix] = r["analysis"]
        out["fit_steps_layer" + suffix] = r["steps"]
        out["fit_chi2_layer" + suffix] = r["chi2"]


def program_size(out):
    """The layer model's compiled size on the bundled grid (n_k = 256): optimised-HLO lines and compile
    seconds of sigma (three components) and of its forward-mode Jacobian in the eight moments."""
    r = _python(SIZE, env=_env("off"))
    for key, (lines, seconds) in r.items():
        out[f"hlo_lines_layer_{key}"] = lines
        out[f"compile_seconds_layer_{key}"] = seconds


def run(out, smoke=False):
    new_shapes(out)
    if not smoke:
        program_size(out)
        fit_compile(out)
        main_job(out)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="only the in-session keys (seconds)")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = run({}, smoke=args.smoke)
    emit(out, args.json)
    return out


if __name__ == "__main__":
    main()
