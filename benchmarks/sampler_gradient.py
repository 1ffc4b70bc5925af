"""The sampler's cost per leapfrog step on the bundled layer example: one gradient of the log density.

Side by side in one run (benchmarks/_timing.side_by_side, interleaved calls, medians), at the fit's start
(the neutral fabric) in box coordinates:
1. forward mode (the fitter's Jacobian: one tangent per parameter, ``model.residual_physical``) against
   reverse mode (what ``inverse.chains.log_density`` takes, ``model.weighted_residual``), at the fit's
   wavenumber nodes and at the sampling resolution's (64 here);
2. the compile seconds of each gradient (``jax.jit(...).lower(...).compile()``, persistent cache off).

Run: python benchmarks/sampler_gradient.py [--json FILE]   (about 2 min on 2 cores)
"""

from __future__ import annotations

import argparse
import dataclasses
import os
import sys
import time

os.environ.setdefault("FABRICFIT_CACHE", "off")  # compile seconds from scratch

import jax  # noqa: E402
import jax.numpy as jnp  # noqa: E402

import fabricfit as ff  # noqa: E402
from fabricfit.inverse.chains import log_density  # noqa: E402
from fabricfit.inverse.coordinates import from_solver, physical_of  # noqa: E402
from fabricfit.inverse.model import residual_physical  # noqa: E402
from fabricfit.inverse.problem import prepare  # noqa: E402

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402
from _timing import side_by_side  # noqa: E402

EXAMPLE = "square45_r0.1"


def forward_mode_log_density(w, model, grid, target, weights):
    """log_density's likelihood and log-Jacobian with the residuals through the fitter's forward-mode JVP."""
    J, p = jax.jacfwd(lambda u: (physical_of(model, u, None),) * 2, has_aux=True)(w)
    r = residual_physical(p, model, grid, target, weights)
    return -0.5 * jnp.sum(r * r) + jnp.linalg.slogdet(J)[1]


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    a = ap.parse_args(argv)
    pb = prepare([ff.load_example(EXAMPLE)], "orthotropic", fixed=None, nuisances=("force_scale",))
    grid, target, weights = pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0])
    units = jnp.ones(len(pb.model.names))
    w = jnp.asarray(from_solver(pb.model, pb.model.unconstrained(pb.model.neutral_vector())))
    fit_r = pb.model.resolution
    out = dict(example=EXAMPLE, fit_n_k=fit_r.n_k, rows={})
    for n_k in (fit_r.n_k, 64):
        m = dataclasses.replace(pb.model, resolution=pb.model.scene.resolution_for(n_k, fit_r.tail))
        grads = {
            "forward": jax.jit(jax.grad(lambda u: forward_mode_log_density(u, m, grid, target, weights))),
            "reverse": jax.jit(jax.grad(lambda u: log_density(u, m, grid, target, weights, 1.0, units, None))),
        }
        row = {}
        for name, g in grads.items():
            t = time.perf_counter()
            compiled = g.lower(w).compile()
            row[f"compile_seconds_{name}"] = time.perf_counter() - t
            grads[name] = compiled  # the compiled program itself: a later call cannot retrace
        ts = side_by_side([lambda g=g: jax.block_until_ready(g(w)) for g in grads.values()], 50, warmup=5)
        row.update({f"ms_{name}": 1e3 * s for name, s in zip(grads, ts)})
        out["rows"][str(n_k)] = row
        print(
            f"n_k {n_k}: gradient "
            + ", ".join(
                f"{name} {row['ms_' + name]:.2f} ms (compile {row['compile_seconds_' + name]:.1f} s)" for name in grads
            )
        )
    emit(out, a.json)


if __name__ == "__main__":
    main()
