"""The consistency (model-error) signal: its false-alarm rate on continuum data, and what it finds in
grain-network data.

1. False alarms: ``--datasets`` noisy half-plane datasets of a continuum fabric (4 depths, 3 % noise),
   each fitted with its leave-one-depth-out check (``fit(..., consistency=True)``, default alpha): the
   fraction flagged inconsistent (should be <= alpha = 5 %), and the mean of T_g over its dof (1 under
   the model).
   The same at 40 depths with the sensors jittered per depth (``--datasets`` / 5 datasets).
2. The network: the 45 deg square lattice of the bundled example (k_perp/k_par = 0.1, ordered), a
   layer 40 rows deep on a no-slip base, sigma_yy per grain at rows from 1 to 30 grain diameters
   below the load with the example's noise model (3 % + 2e-4); fitted jointly over those depths with
   the orthotropic family and checked by leaving each depth out. Then the shallowest depths are
   dropped one by one until the check passes: the depth from which the continuum description holds
   to the noise.

Run: python benchmarks/consistency.py [--datasets N] [--json FILE]   (default 500; about 3 min)
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time
import warnings

import numpy as np

import fabricfit as ff

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

FABRIC = ff.Fabric.incompressible(kb1=0.1, kb3=0.0)
X = np.linspace(-6, 6, 41)
DEPTHS = np.array([1.0, 2.0, 3.0, 4.0])


def false_alarms(n: int, seed: int = 0) -> dict:
    """Continuum data: the fraction of n fits the leave-one-depth-out check flags."""
    clean = 1.2 * np.asarray(ff.sigma_yy(FABRIC, ff.HalfPlane(), X, DEPTHS))
    err = 0.03 * np.abs(clean) + 1e-3
    flagged, ratios = 0, []
    t = time.perf_counter()
    for i in range(n):
        y = clean + err * np.random.default_rng([seed, i]).normal(size=clean.shape)
        r = ff.fit(ff.Profiles.from_arrays(DEPTHS, X, y, err, scene=ff.HalfPlane()), n_starts=1, consistency=True)
        c = r.consistency
        flagged += not c["consistent"]
        ratios += [T / k for T, k in zip(c["statistic"], c["dof"]) if k]
    return {
        "datasets": n,
        "alpha": ff.inverse.consistency.DEFAULT_ALPHA,
        "false_alarm_rate": flagged / n,
        "mean_statistic_over_dof": float(np.mean(ratios)),
        "seconds_per_fit": (time.perf_counter() - t) / n,
    }


def false_alarms_many_depths(n: int, n_depths: int = 40, seed: int = 1) -> dict:
    """Continuum data at many depths, the sensors' x jittered per depth (photoelastic and DEM layouts): the
    fraction of n fits flagged. With refit Jacobians in C_(-g) a clean 40-depth dataset was flagged at p = 4e-9
    (issue 30); the nested covariances at the full optimum give T_g ~ chi^2 again."""
    depths = np.linspace(2.0, 40.0, n_depths)
    x0 = np.linspace(-40.0, 40.0, 50)
    flagged, ratios = 0, []
    t = time.perf_counter()
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        xs = [x0 + rng.uniform(-0.3, 0.3, x0.size) for _ in depths]
        clean = [np.asarray(ff.sigma_yy(FABRIC, ff.HalfPlane(), x, np.array([d])))[0] for x, d in zip(xs, depths)]
        err = 3e-3 * max(float(np.max(c)) for c in clean)
        y = [c + err * rng.standard_normal(c.shape) for c in clean]
        data = ff.Profiles.from_arrays(list(depths), xs, y, err, scene=ff.HalfPlane())
        c = ff.fit(data, n_starts=1, consistency=True).consistency
        flagged += not c["consistent"]
        ratios += [T / k for T, k in zip(c["statistic"], c["dof"]) if k]
    return {
        "datasets": n,
        "depths": n_depths,
        "false_alarm_rate": flagged / n,
        "mean_statistic_over_dof": float(np.mean(ratios)),
        "seconds_per_fit": (time.perf_counter() - t) / n,
    }


NETWORK_ROWS = (1, 2, 3, 4, 6, 8, 11, 14, 21, 28, 35)  # rows below the loaded one (row spacing 0.707 d)


def network(seed: int = 20261213) -> dict:
    """The network's depths, the check over all of them, then without the shallowest ones in turn."""
    import fabricfit.validation.network as net

    packing = net.layer(net.square(math.radians(45.0), r=0.1), 160.0, 40.0, base="no-slip", seed=[seed, 0])
    profiles = net.row_profiles(packing, net.solve(packing, force=1.0))
    rng = np.random.default_rng([seed, 1_000_000])
    depth, x, s, e = [], [], [], []
    for k in NETWORK_ROWS:
        pr = profiles[k]
        sel = np.abs(pr.x) <= 30.0
        true = pr.sigma_yy[sel]
        err = np.sqrt((0.03 * np.abs(true)) ** 2 + 2e-4**2)
        depth += [float(pr.depth)] * int(sel.sum())
        x += list(pr.x[sel])
        s += list(true + err * rng.standard_normal(true.shape))
        e += list(err)
    depth, x, s, e = map(np.asarray, (depth, x, s, e))
    scene = ff.Layer(thickness=float(packing.info["thickness"]), base="no-slip", sensor_width=float(packing.row_step))
    rows = []
    for start in range(len(NETWORK_ROWS) - 2):
        keep = depth >= np.unique(depth)[start]
        data = ff.Profiles(depth=depth[keep], x=x[keep], sigma_yy=s[keep], sigma_err=e[keep], scene=scene)
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
            r = ff.fit(data, "orthotropic", n_starts=1, consistency=True)
        c = r.consistency
        rows.append(
            {
                "shallowest_depth": float(np.unique(depth)[start]),
                "consistent": c["consistent"],
                "p_bonferroni": c["p_bonferroni"],
                "worst_depth": c["worst"],
                "reduced_chi2": r.reduced_chi2,
            }
        )
        print(rows[-1], file=sys.stderr, flush=True)
        if c["consistent"]:
            break
    return {"rows_below_load": list(NETWORK_ROWS), "checks": rows}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=500)
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    out = {
        "false_alarms": false_alarms(args.datasets),
        "false_alarms_many_depths": false_alarms_many_depths(max(args.datasets // 5, 10)),
        "network": network(),
    }
    emit(out, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
