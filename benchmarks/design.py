"""Experiment design, validated: predicted against simulated errors, and the gain over evenly spaced depths.

1. The next experiment for a packing like the bundled square lattice, as a layer on a base: ``ff.design``
   with the orthotropic family (kb1, kb3, r), a prior inside the admissible set, 4 depths of 41 sensors
   1.41 d apart (the lattice's in-row spacing; sensor width the same), noise 3 % + 2e-4 (the bundled
   examples'), depths from 2.83 d (4 rows) to one row spacing above the base, chosen among layers of 20,
   28, 40 and 56 rows on a no-slip base and 20 rows on a frictionless one.
2. ``--datasets`` simulated noisy datasets of each of three experiments, each fitted (``fit_many``,
   orthotropic family, 2 starts): the design; evenly spaced depths in the design's scene; evenly spaced
   depths in the 56-row layer (39.6 d, the bundled example's thickness). For each parameter the spread
   (standard deviation) of the fits against the predicted standard error (the issue asks for agreement
   within 20 %), and the gains (geometric mean of the errors, even / design), predicted and simulated.
3. Timings: the design cold (compile included) and warm.

Run: python benchmarks/design.py [--datasets N] [--json FILE]   (default 200; about 10 min on 2 cores)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import numpy as np

import fabricfit as ff

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

S2 = float(np.sqrt(2.0))
PRIOR = {"kb1": 0.15, "kb3": -0.15, "r": 0.25}  # inside the admissible set: the spread is not cut by a face
ROWS = (20, 28, 40, 56)


def candidates():
    layers = [ff.Layer(thickness=k * S2 / 2, base="no-slip", sensor_width=S2) for k in ROWS]
    return layers + [ff.Layer(thickness=ROWS[0] * S2 / 2, base="frictionless", sensor_width=S2)]


OPTIONS = dict(n=4, x=S2 * np.arange(-20.0, 21.0), depth_range=(2 * S2, None), min_spacing=S2, family="orthotropic")


def spread(d: ff.Design, depths, n: int, seed: int) -> dict:
    """Fit n simulated datasets of design d at ``depths``: the standard deviation of each parameter."""
    data = d.simulate(n, seed=seed, depths=depths)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        fits = ff.fit_many(data, "orthotropic", n_starts=2, progress=False)
    P = np.array([[r.values[k] for k in d.parameters] for r in fits])
    ok = np.array([r.converged for r in fits])
    return dict(std=dict(zip(d.parameters, P[ok].std(axis=0, ddof=1).tolist())), converged=int(ok.sum()))


def check(d: ff.Design, depths, predicted: dict, n: int, seed: int) -> dict:
    """Predicted errors of an experiment (design d's scene at ``depths``) against the spread of n fits."""
    sim = spread(d, depths, n, seed)
    ps = d.parameters
    return {
        "scene": d.scene.to_dict(),
        "depths": np.asarray(depths).tolist(),
        "predicted": {p: predicted[p] for p in ps},
        "simulated": sim["std"],
        "ratio": {p: sim["std"][p] / predicted[p] for p in ps},
        "converged": sim["converged"],
    }


def geometric_mean(e: dict, names) -> float:
    return float(np.exp(np.mean(np.log([e[p] for p in names]))))


def main(n: int) -> dict:
    t = time.perf_counter()
    d = ff.design(PRIOR, candidates(), **OPTIONS)
    cold = time.perf_counter() - t
    t = time.perf_counter()
    ff.design(PRIOR, candidates(), **OPTIONS)
    warm = time.perf_counter() - t
    usual = ff.design(PRIOR, candidates()[ROWS.index(56)], **OPTIONS)  # the bundled example's thickness
    t = time.perf_counter()
    runs = {
        "design": check(d, d.depths, d.errors, n, seed=1),
        "even_same_scene": check(d, d.naive["depths"], d.naive["errors"], n, seed=2),
        "even_usual_scene": check(usual, usual.naive["depths"], usual.naive["errors"], n, seed=3),
    }
    ps = d.parameters
    gain = lambda key, kind: geometric_mean(runs[key][kind], ps) / geometric_mean(runs["design"][kind], ps)  # noqa: E731
    return {
        "prior": PRIOR,
        "family": d.family,
        "noise": list(d.noise),
        "parameters": list(ps),
        "candidates": d.candidates,
        "datasets": n,
        "runs": runs,
        "gain": {
            key: {"predicted": gain(key, "predicted"), "simulated": gain(key, "simulated")}
            for key in ("even_same_scene", "even_usual_scene")
        },
        "max_ratio_error": max(abs(v - 1.0) for r in runs.values() for v in r["ratio"].values()),
        "seconds_design_cold": cold,
        "seconds_design_warm": warm,
        "seconds_validation": time.perf_counter() - t,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=200)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    emit(main(a.datasets), a.json)
