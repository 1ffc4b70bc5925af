"""Posterior sampling of the bundled layer example (the main job, square45_r0.1: a 40 d layer on a no-slip base,
orthotropic family, force scale): the fit's optimum on the admissible boundary, kb3 and r correlated at -1.

1. NUTS (ff.inverse.sample, coordinates "auto", which aligns the sampler with the kb3-r ridge here): chains x
   draws after warmup, seconds (fit; compilation, from JAX's compile events; sampling), divergences, mean
   leapfrog steps per draw, R-hat, bulk ESS and ESS per second of sampling.
2. The posterior's intervals of kb3 and r against the fit's cut Laplace intervals and the profile likelihood's
   (ff.profile, delta chi^2 <= 1 and <= 4).
3. A corner plot of the draws: docs/posterior_corner.png.

Run: python benchmarks/posterior_layer.py [--draws N] [--warmup N] [--chains C] [--chain-method M] [--json FILE]
[--plot FILE]
(defaults 1000, 500, 4; about 20 min on 2 cores)
"""

from __future__ import annotations

import argparse
import os
import sys
import time
import warnings

import jax
import numpy as np

import fabricfit as ff

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

EXAMPLE = "square45_r0.1"
PROFILE_VALUES = {  # dense where the ridge's admissible segment ends (kb3 -> -1/4 and r -> 0 are the faces)
    "kb3": np.r_[-0.2499, np.linspace(-0.245, -0.18, 14), -0.16, -0.13],
    "r": np.r_[np.linspace(1e-3, 0.14, 15), 0.17, 0.2, 0.25],
}
COMPILE_EVENTS = ("/jax/core/compile/backend_compile_duration", "/jax/core/compile/jaxpr_trace_duration")


def compile_events():
    """JAX's tracing and XLA compilation events (jax.monitoring duration events) as they end: a list of
    (time.perf_counter() at the end, seconds)."""
    events = []

    def listen(event, duration, **_):
        if event in COMPILE_EVENTS:
            events.append((time.perf_counter(), duration))

    jax.monitoring.register_event_duration_secs_listener(listen)
    return events


def seconds_between(events, t0, t1):
    """The compile seconds of the events that ended in [t0, t1]."""
    return sum(d for t, d in events if t0 <= t <= t1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=1000)
    ap.add_argument("--warmup", type=int, default=500)
    ap.add_argument("--chains", type=int, default=4)
    ap.add_argument("--chain-method", default="auto", choices=ff.inverse.sampling.CHAIN_METHODS)
    ap.add_argument("--json", default=None)
    ap.add_argument("--plot", default=os.path.join(os.path.dirname(__file__), "..", "docs", "posterior_corner.png"))
    a = ap.parse_args(argv)
    data = ff.load_example(EXAMPLE)
    truth = ff.fabric.family("orthotropic").values_of(data.fabric)
    compiled = compile_events()
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        t = time.perf_counter()
        post = ff.inverse.sample(
            data, "orthotropic", draws=a.draws, chains=a.chains, warmup=a.warmup, seed=0, chain_method=a.chain_method
        )
        total = time.perf_counter() - t
        sec = post.settings["seconds"]
        c_fit = seconds_between(compiled, t, t + sec["fit"])  # the fit's programs, compiled in the fit phase
        c0 = seconds_between(compiled, t + sec["fit"], t + sec["fit"] + sec["chains"])  # the chains' programs
        profiles = {n: ff.profile(data, n, v, family="orthotropic") for n, v in PROFILE_VALUES.items()}
    fit = post.fit
    ess = min(post.summary[n]["ess_bulk"] for n in post.names)
    sampling = max(sec["chains"] - c0, 1e-9)  # the chains' time less the compilation of their programs
    out = dict(
        example=EXAMPLE,
        draws=a.draws,
        warmup=a.warmup,
        chains=a.chains,
        chain_method=post.settings["chain_method"],
        coordinates=post.settings["coordinates"],
        ridge=post.settings["ridge"],
        seconds_total=total,
        seconds_fit=sec["fit"],
        seconds_fit_compile=c_fit,
        seconds_compile=c0,
        resolution=post.settings["resolution"],
        fit_resolution=[d["resolution"]["n_k"] for d in post.fit.datasets],
        quadrature_error=post.settings["quadrature_error"],
        seconds_sampling=sampling,
        divergences=int(np.sum(post.divergent)),
        leapfrog_steps_mean=float(np.mean(post.integration_steps)),
        leapfrog_steps_warmup=int(np.sum(post.settings["warmup_leapfrog_steps"])),
        # the sampling time per leapfrog step (one gradient of the log density) of all chains, warmup included
        # (the chains' wall time over their steps: chains running at once divide it)
        ms_per_leapfrog_step=1e3
        * sampling
        / (np.sum(post.settings["warmup_leapfrog_steps"]) + np.sum(post.integration_steps)),
        rhat_max=max(post.summary[n]["rhat"] for n in post.names),
        min_ess=ess,
        ess_per_second=ess / sampling,
        parameters={},
    )
    print(f"{EXAMPLE}: {a.chains} chains x {a.draws} draws ({a.warmup} warmup), coordinates {out['coordinates']}")
    print(
        f"  {total:.0f} s in all: fit {sec['fit']:.0f} s (compile {c_fit:.0f} s), the chains' compile {c0:.0f} s, "
        f"sampling {sampling:.0f} s at n_k {post.settings['resolution']} (quadrature error "
        f"{post.settings['quadrature_error']:.1g} noise sd); "
        f"{out['divergences']} divergences, {out['leapfrog_steps_mean']:.1f} leapfrog steps per draw, "
        f"R-hat <= {out['rhat_max']:.3f}, min ESS {ess:.0f} ({ess / sampling:.1f}/s), "
        f"{out['ms_per_leapfrog_step']:.1f} ms per leapfrog step ({out['chain_method']} chains)"
    )
    for n in ("kb1", "kb3", "r", "force_scale"):
        q = post.summary[n]
        row = dict(
            contacts=truth.get(n, 1.0),
            mean=q["mean"],
            sd=q["sd"],
            hdi68=q["hdi68"],
            hdi95=q["hdi95"],
            fit_value=fit.values[n],
            fit_error=fit.errors[n],
            fit_interval=fit.intervals[n],
            rhat=q["rhat"],
            ess_bulk=q["ess_bulk"],
        )
        if n in profiles:
            row["profile68"] = list(profiles[n].interval(1.0))
            row["profile95"] = list(profiles[n].interval(4.0))
        out["parameters"][n] = row
        print(
            f"  {n:12s} posterior {q['mean']:.4g} +/- {q['sd']:.2g}, HDI68 [{q['hdi68'][0]:.4g}, {q['hdi68'][1]:.4g}], "
            f"HDI95 [{q['hdi95'][0]:.4g}, {q['hdi95'][1]:.4g}];  fit {fit.values[n]:.4g} +/- {fit.errors[n]:.2g} "
            f"cut to [{fit.intervals[n][0]:.4g}, {fit.intervals[n][1]:.4g}]"
            + (f";  profile 68 % [{row['profile68'][0]:.4g}, {row['profile68'][1]:.4g}], "
               f"95 % [{row['profile95'][0]:.4g}, {row['profile95'][1]:.4g}]" if n in profiles else "")
        )  # fmt: skip
    if a.plot:
        import matplotlib

        matplotlib.use("Agg")
        from fabricfit.plot import corner_figure

        corner_figure(post).savefig(a.plot, dpi=110)
        print(f"  wrote {a.plot}")
    emit(out, a.json)


if __name__ == "__main__":
    main()
