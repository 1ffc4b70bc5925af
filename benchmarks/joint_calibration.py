"""Calibration of joint fits: do the 1- and 2-sigma intervals of a joint fit cover the truth as often
as they should?

Each group is one packing measured twice (Geng et al. 2003's pair): a vertical and an oblique point
force (0.35 rad) on a half-plane, each profile set with 3 % noise and its own force scale (1.2 and
0.9: two load cells), fitted jointly with the incompressible-orthotropic family (kb1, kb3, two force
scales) by ``fit_many`` over the groups. For every parameter, the fraction of groups whose interval
value +/- k sigma holds the truth, k = 1, 2 (expected 68.3 % and 95.4 %), and the mean chi^2/dof.

Run: python benchmarks/joint_calibration.py [--groups N] [--json FILE]
  (default 1000 groups, about 1 min on 2 cores; the suite runs the same check on 200 groups)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

import fabricfit as ff

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
SCENES = {"vertical": (ff.HalfPlane(), 1.2), "oblique": (ff.HalfPlane(angle=0.35), 0.9)}
X = np.linspace(-6, 6, 41)
DEPTHS = np.array([1.0, 2.0, 3.0, 4.0])


def groups(n: int, seed: int = 0) -> list:
    """``n`` seeded noisy groups (vertical, oblique)."""
    clean = {k: s * np.asarray(ff.sigma_yy(TRUTH, sc, X, DEPTHS)) for k, (sc, s) in SCENES.items()}
    out = []
    for g in range(n):
        rng = np.random.default_rng([seed, g])
        group = []
        for k, (sc, _) in SCENES.items():
            err = 0.03 * np.abs(clean[k]) + 1e-3
            y = clean[k] + err * rng.normal(size=err.shape)
            group.append(ff.Profiles.from_arrays(DEPTHS, X, y, err, scene=sc, name=k))
        out.append(group)
    return out


def coverage(n: int, seed: int = 0) -> dict:
    """Joint fits of ``n`` groups: per parameter the 1- and 2-sigma coverage, with the mean chi^2/dof."""
    t = time.perf_counter()
    res = ff.fit_many(groups(n, seed), "incompressible-orthotropic", progress=False)
    seconds = time.perf_counter() - t
    truth = {"kb1": 0.2, "kb3": -0.2, "force_scale[vertical]": 1.2, "force_scale[oblique]": 0.9}
    out = {"groups": n, "converged": int(sum(r.converged for r in res)), "seconds": seconds, "parameters": {}}
    for name, v in truth.items():
        z = np.array([(r.values[name] - v) / r.errors[name] for r in res])
        out["parameters"][name] = {
            "one_sigma": float(np.mean(np.abs(z) <= 1)),
            "two_sigma": float(np.mean(np.abs(z) <= 2)),
        }
    out["mean_reduced_chi2"] = float(np.mean([r.reduced_chi2 for r in res]))
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--groups", type=int, default=1000)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = coverage(args.groups)
    emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
