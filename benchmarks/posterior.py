"""Posterior sampling (ff.inverse.sample, NUTS): simulation-based calibration, agreement with the Laplace
approximation where it holds, and speed.

1. Speed: 4 chains x 1000 draws (500 warmup) on a half-plane dataset (incompressible-orthotropic, force
   scale, 4 depths x 41 points, 3 % + 1e-3 noise): seconds after compilation, compile seconds, ESS per
   second (the smallest bulk ESS of the parameters over the sampling time).
2. Laplace: on that well-determined dataset, posterior mean and standard deviation against the fit's value
   and standard error, per parameter.
3. Simulation-based calibration (Talts et al. 2018): ``--datasets`` fabrics drawn from the prior (uniform on
   the admissible (kb1, kb3) set; no nuisances, so the prior is exactly the sampler's), one noisy half-plane
   dataset each (4 depths x 21 points), 2 chains x 300 draws: the rank of the truth among 99 thinned draws,
   a chi^2 test of their uniformity over 10 bins (p > 0.01 asked), the 68 / 95 % central-interval coverage,
   and every draw checked admissible.

Run: python benchmarks/posterior.py [--datasets N] [--json FILE]   (default 200; about 8 min on 2 cores)
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import jax
import numpy as np
from scipy.stats import chisquare

import fabricfit as ff
from fabricfit.fabric import admissibility_margin

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

PARAMS = ("kb1", "kb3")


def dataset(kb1, kb3, x, depths, rng, scale=1.0):
    """Noisy data of (kb1, kb3); sigma_err from the isotropic fabric's profiles, not the truth's, so the data are
    drawn from exactly the likelihood the sampler uses (known errors)."""
    f = ff.Fabric.incompressible(kb1=kb1, kb3=kb3)
    y = scale * np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, depths))
    err = 0.03 * scale * np.abs(np.asarray(ff.sigma_yy(ff.Fabric.isotropic(), ff.HalfPlane(), x, depths))) + 1e-3
    return ff.Profiles.from_arrays(depths, x, y + err * rng.standard_normal(y.shape), err, scene=ff.HalfPlane())


def prior_draw(rng):
    """(kb1, kb3) uniform on the admissible set: rejection from the box |kb1| < 1, |kb3| <= 1/4."""
    while True:
        kb1, kb3 = rng.uniform(-1, 1), rng.uniform(-0.25, 0.25)
        if kb3 >= (2 * kb1 * kb1 - 1) / 4:
            return kb1, kb3


@jax.jit
def _margins(moments):
    return jax.vmap(lambda a: admissibility_margin(ff.Fabric.from_array(a)))(moments)


def margins_of(post) -> np.ndarray:
    """The admissibility margin of every draw's fabric (>= 0: admissible)."""
    return np.asarray(_margins(jax.numpy.asarray(post.moments.reshape(-1, 8))))


def speed_and_laplace() -> dict:
    data = dataset(0.2, -0.1, np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0]), np.random.default_rng(0))
    runs = {}
    for method in ("auto", "vectorized", "sequential", "parallel"):  # each: a first call (compiles), then a warm one
        t = time.perf_counter()
        ff.inverse.sample(data, draws=1000, chains=4, warmup=500, seed=0, chain_method=method)
        first = time.perf_counter() - t
        t = time.perf_counter()
        post = ff.inverse.sample(data, draws=1000, chains=4, warmup=500, seed=1, chain_method=method)
        runs[method] = (first, time.perf_counter() - t, post)
    first, warm, post = runs["auto"]
    ess = min(min(post.summary[n]["ess_bulk"], post.summary[n]["ess_tail"]) for n in post.names)
    return {
        "chain_method": post.settings["chain_method"],
        "seconds_4x1000": warm,
        "seconds_4x1000_by_chain_method": {m: runs[m][1] for m in ("vectorized", "sequential", "parallel")},
        "seconds_compile": first - warm,
        "min_ess": ess,
        "ess_per_second": ess / warm,
        "laplace": {
            n: {
                "posterior_mean": post.summary[n]["mean"],
                "posterior_sd": post.summary[n]["sd"],
                "fit_value": post.fit.values[n],
                "fit_error": post.fit.errors[n],
                "mean_shift_over_error": (post.summary[n]["mean"] - post.fit.values[n]) / post.fit.errors[n],
                "sd_over_error": post.summary[n]["sd"] / post.fit.errors[n],
            }
            for n in post.names
        },
        "rhat_max": max(post.summary[n]["rhat"] for n in post.names),
        "divergences": int(np.sum(post.divergent)),
    }


def calibration(n: int, seed: int = 0, draws: int = 300, chains: int = 2, warmup: int = 300, bins: int = 10) -> dict:
    """SBC over n prior draws: ranks of the truth among 99 thinned posterior draws, coverage, admissibility."""
    x, depths = np.linspace(-6, 6, 21), np.array([1.0, 2.0, 3.0, 4.0])
    L = 99
    ranks = {p: [] for p in PARAMS}
    inside = {p: {"68": 0, "95": 0} for p in PARAMS}
    outside, n_div, rhat_max = 0, 0, 1.0
    t = time.perf_counter()
    for i in range(n):
        rng = np.random.default_rng([seed, i])
        truth = dict(zip(PARAMS, prior_draw(rng)))
        data = dataset(truth["kb1"], truth["kb3"], x, depths, rng)
        post = ff.inverse.sample(data, nuisances=(), draws=draws, chains=chains, warmup=warmup, seed=i)
        margins = margins_of(post)
        outside += int(np.sum(margins < -1e-12))
        n_div += int(np.sum(post.divergent))
        rhat_max = max(rhat_max, *(post.summary[p]["rhat"] for p in PARAMS))
        for p in PARAMS:
            d = post.draws(p)
            thin = d[np.linspace(0, d.size - 1, L).astype(int)]
            ranks[p].append(int(np.sum(thin < truth[p])))
            q = post.summary[p]
            inside[p]["68"] += q["central68"][0] <= truth[p] <= q["central68"][1]
            inside[p]["95"] += q["central95"][0] <= truth[p] <= q["central95"][1]
    out = {}
    for p in PARAMS:
        hist = np.histogram(ranks[p], bins=bins, range=(0, L + 1))[0]
        out[p] = {
            "histogram": hist.tolist(),
            "chi2_p_value": float(chisquare(hist).pvalue),
            "coverage_68": inside[p]["68"] / n,
            "coverage_95": inside[p]["95"] / n,
        }
    return {
        "datasets": n,
        "draws_per_chain": draws,
        "chains": chains,
        "warmup": warmup,
        "parameters": out,
        "draws_outside_admissible": outside,
        "divergences": n_div,
        "rhat_max": rhat_max,
        "seconds": time.perf_counter() - t,
    }


if __name__ == "__main__":
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--datasets", type=int, default=200)
    ap.add_argument("--json", default=None)
    a = ap.parse_args()
    emit({"speed": speed_and_laplace(), "calibration": calibration(a.datasets)}, a.json)
