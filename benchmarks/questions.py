"""The next question a user asks: each question after the first fit of its scene kind, timed in one fresh process.

Run: python benchmarks/questions.py [--smoke] [--json FILE]   (also a section of benchmarks/run.py)

One fresh Python process with an empty compilation cache (FABRICFIT_CACHE set to a new folder) asks, in order,
the questions of issue 26: on half-plane data (3 depths x 41 points, 2 % noise) the first fit, then another
family, a fixed value, a rotated family, an offset nuisance, more depths, more points, a profile likelihood, a
joint fit, a new sensor width, a short posterior sample and a design; on layer data (5 depths x 200 points,
h = 40) the first fit, then another family, a fixed value, a new thickness, a force angle, the consistency
check and a joint fit with a frictionless base. SciPy's ``least_squares`` on the NumPy closed form
(:mod:`baselines`) answers every half-plane *fit* question in the same run, from nothing (its own first call
included); the warm repeat of the first fit is timed beside them. Keys: ``<scene>.<question>`` seconds, and
``<scene>.<question>.scipy`` where SciPy answers the same question; ``compiles.<scene>.<question>`` the number of
XLA compilations the question caused (``jax_log_compiles``). Absolute seconds hold only for the machine that ran
them: compare the ratios (to SciPy, to the warm fit).
"""

from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from _report import emit

PROBE = r"""
import json, logging, sys, time, warnings
import numpy as np
sys.path.insert(0, sys.argv[2])
t_import = time.perf_counter()
import fabricfit as ff
t_import = time.perf_counter() - t_import
import jax
from baselines import numpy_sigma_yy, scipy_fit_general
warnings.simplefilter("ignore")

class Count(logging.Handler):
    n = 0
    def emit(self, record):
        if "Finished XLA compilation" in record.getMessage():
            Count.n += 1
jax.config.update("jax_log_compiles", True)
for name in ("jax._src.interpreters.pxla", "jax._src.dispatch"):
    lg = logging.getLogger(name); lg.addHandler(Count()); lg.setLevel(logging.WARNING); lg.propagate = False

smoke = sys.argv[1] == "smoke"
out = {"import_seconds": t_import}
rng = np.random.default_rng(0)
truth = ff.Fabric.with_ratio(0.5, kb1=0.2, kb3=-0.1)
m_truth = np.asarray(truth.to_array())

def halfplane_data(n_depth=3, n_x=41, sensor=None, seed=0):
    depth = np.linspace(1.0, 3.0, n_depth)
    x = np.linspace(-4.0, 4.0, n_x)
    scene = ff.HalfPlane(sensor_width=sensor)
    s = np.asarray(ff.sigma_yy(truth, scene, x, depth))
    err = 0.02 * s.max() * np.ones_like(s)
    noisy = s + err * np.random.default_rng(seed).standard_normal(s.shape)
    d = ff.Profiles.from_arrays(np.repeat(depth, n_x), np.tile(x, n_depth), noisy.ravel(), err.ravel(), scene=scene)
    return d, (x, depth, noisy, err)

def layer_data(thickness=40.0, base="no-slip", seed=1):
    depth = np.array([5.0, 10.0, 15.0, 20.0, 30.0])
    x = np.linspace(-60.0, 60.0, 200)
    scene = ff.Layer(thickness=thickness, base=base, sensor_width=1.4)
    s = np.asarray(ff.sigma_yy(truth, scene, x, depth))
    err = 0.03 * s.max(axis=1, keepdims=True) * np.ones_like(s)
    noisy = s + err * np.random.default_rng(seed).standard_normal(s.shape)
    return ff.Profiles.from_arrays(np.repeat(depth, x.size), np.tile(x, depth.size), noisy.ravel(), err.ravel(),
                                   scene=scene)

def timed(key, fn):
    n0 = Count.n
    t = time.perf_counter()
    r = fn()
    out[key] = time.perf_counter() - t
    out["compiles." + key] = Count.n - n0
    print(f"{key:42s} {out[key]:8.3f} s  {out['compiles.' + key]:3d} compiles", file=sys.stderr, flush=True)
    return r

def scipy(key, *args, **kw):
    t = time.perf_counter()
    scipy_fit_general(*args, **kw)
    out[key + ".scipy"] = time.perf_counter() - t

hp, arrays = halfplane_data()
timed("halfplane.first_fit", lambda: ff.fit(hp, "incompressible-orthotropic"))
timed("halfplane.warm_repeat", lambda: ff.fit(hp, "incompressible-orthotropic"))
scipy("halfplane.first_fit", *arrays, family="incompressible")
timed("halfplane.orthotropic_r_fixed_0.3", lambda: ff.fit(hp, "orthotropic", fixed={"r": 0.3}))
scipy("halfplane.orthotropic_r_fixed_0.3", *arrays, family="ratio", r=0.3)
timed("halfplane.orthotropic_r_fixed_0.2", lambda: ff.fit(hp, "orthotropic", fixed={"r": 0.2}))
scipy("halfplane.orthotropic_r_fixed_0.2", *arrays, family="ratio", r=0.2)
timed("halfplane.rotated_r_fixed", lambda: ff.fit(hp, "rotated", fixed={"r": 0.5}))
scipy("halfplane.rotated_r_fixed", *arrays, family="rotated", r=0.5)
timed("halfplane.offset_nuisance", lambda: ff.fit(hp, "incompressible-orthotropic",
                                                  nuisances=("force_scale", "offset")))
scipy("halfplane.offset_nuisance", *arrays, family="incompressible", offset=True)
hp5, arrays5 = halfplane_data(n_depth=5)
timed("halfplane.five_depths", lambda: ff.fit(hp5, "incompressible-orthotropic"))
scipy("halfplane.five_depths", *arrays5, family="incompressible")
hp57, arrays57 = halfplane_data(n_x=57)
timed("halfplane.57_points_a_depth", lambda: ff.fit(hp57, "incompressible-orthotropic"))
scipy("halfplane.57_points_a_depth", *arrays57, family="incompressible")
hpw, arraysw = halfplane_data(sensor=0.3)
timed("halfplane.sensor_width", lambda: ff.fit(hpw, "incompressible-orthotropic"))
timed("halfplane.profile_kb1", lambda: ff.profile(hp, "kb1", family="incompressible-orthotropic", n_values=9))
timed("halfplane.joint_with_five_depths", lambda: ff.fit([hp, hp5], "incompressible-orthotropic"))
if not smoke:
    timed("halfplane.sample_short", lambda: ff.sample(hp, "incompressible-orthotropic", draws=50, warmup=50,
                                                       chains=2))
    timed("halfplane.design", lambda: ff.design(truth, ff.HalfPlane(), n=3, depth_range=(1.0, 4.0),
                                                 family="orthotropic", fixed={"r": 0.5}, starts=2, steps=30))
    ly = layer_data()
    timed("layer.first_fit", lambda: ff.fit(ly, "orthotropic"))
    timed("layer.warm_repeat", lambda: ff.fit(ly, "orthotropic"))
    timed("layer.incompressible_family", lambda: ff.fit(ly, "incompressible-orthotropic"))
    timed("layer.r_fixed_0.4", lambda: ff.fit(ly, "orthotropic", fixed={"r": 0.4}))
    lt = layer_data(thickness=40.87)
    timed("layer.thickness_plus_0.87", lambda: ff.fit(lt, "orthotropic"))
    la = ff.Profiles.from_arrays(ly.depth, ly.x, ly.sigma_yy, ly.sigma_err,
                                 scene=ff.Layer(thickness=40.0, sensor_width=1.4, angle=0.05))
    timed("layer.force_angle_0.05", lambda: ff.fit(la, "orthotropic"))
    timed("layer.consistency", lambda: ff.fit(ly, "orthotropic", consistency=True))
    lf = layer_data(base="frictionless", seed=2)
    timed("layer.joint_frictionless_base", lambda: ff.fit([ly, lf], "orthotropic"))
print(json.dumps(out))
"""


def run(out, smoke=False):
    here = os.path.dirname(os.path.abspath(__file__))
    with tempfile.TemporaryDirectory() as tmp:
        env = dict(os.environ, FABRICFIT_CACHE=os.path.join(tmp, "cache"))
        env.setdefault("JAX_PLATFORMS", "cpu")
        res = subprocess.run(
            [sys.executable, "-c", PROBE, "smoke" if smoke else "full", here],
            capture_output=True, text=True, env=env, check=False,
        )  # fmt: skip
        if res.returncode:
            raise RuntimeError(f"questions probe failed:\n{res.stderr[-4000:]}")
        sys.stderr.write(res.stderr)
        out.update(json.loads(res.stdout.strip().splitlines()[-1]))
    summarise(out)
    return out


# the fit questions of issue 26's table (its goals: median <= 0.3 s, largest <= 1 s, <= 10x SciPy); the others
# (a sensor width, a posterior, a design) are asked too and summarised with them under summary.<scene>.*
ISSUE_QUESTIONS = ("orthotropic_r_fixed_0.3", "orthotropic_r_fixed_0.2", "rotated_r_fixed", "offset_nuisance",
                   "five_depths", "57_points_a_depth", "profile_kb1", "joint_with_five_depths")  # fmt: skip


def summarise(out):
    """Per scene kind: the median and largest time of the questions after the first fit (the warm repeat
    excluded), and for the half-plane the median ratio to SciPy's fit of the same question; for the half-plane
    also over issue 26's fit questions alone (``summary.halfplane.issue.*``)."""
    import numpy as np

    for scene in ("halfplane", "layer"):
        keys = [
            k for k in out
            if k.startswith(scene + ".") and k.count(".") >= 1 and not k.endswith(".scipy")
            and k.split(".", 1)[1] not in ("first_fit", "warm_repeat") and not k.startswith("compiles.")
        ]  # fmt: skip
        subsets = [("", keys)]
        if scene == "halfplane":
            subsets.append(("issue.", [k for k in keys if k.split(".", 1)[1] in ISSUE_QUESTIONS]))
        for tag, ks in subsets:
            if not ks:
                continue
            t = np.array([out[k] for k in ks])
            out[f"summary.{scene}.{tag}median_seconds"] = float(np.median(t))
            out[f"summary.{scene}.{tag}max_seconds"] = float(t.max())
            out[f"summary.{scene}.{tag}compiles"] = int(sum(out["compiles." + k] for k in ks))
            ratios = [out[k] / out[k + ".scipy"] for k in ks if k + ".scipy" in out]
            if ratios:
                out[f"summary.{scene}.{tag}median_x_scipy"] = float(np.median(ratios))


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="the half-plane fit questions only")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = run({}, smoke=args.smoke)
    emit(out, args.json)
    return out


if __name__ == "__main__":
    main()
