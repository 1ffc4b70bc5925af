"""Which solver reaches a given accuracy fastest? Every solver on the same problems, side by side.

Problems: the bundled virtual experiment (layer, orthotropic + force scale: the main job) and a
noisy synthetic half-plane dataset (incompressible-orthotropic + force scale). For each solver:
the solve time of the first call (compilation included) and the median of 3 further calls
(compiled; FitResult.seconds, without the analysis every solver shares), the steps, and
the accuracy reached: max |p - p*| over the free parameters, p* from Levenberg-Marquardt at
rtol = atol = 1e-14. "Reached 1e-6" is the criterion the documented choice of default (docs/fitting.md) rests on.

Run: python benchmarks/fit_solvers.py [--quick]   (--quick: half-plane problem only)
"""

import platform
import sys
import warnings

import jax
import numpy as np

import fabricfit as ff

SOLVERS = {  # solver -> options (the library's defaults, with step budgets that let the first-order ones converge)
    "lm": dict(max_steps=200),
    "lbfgs": dict(max_steps=500),
    "adam": dict(max_steps=3000, learning_rate=0.05),
    "projected-adam": dict(max_steps=3000, learning_rate=0.05),
}


def problems(quick):
    rng = np.random.default_rng(0)
    x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
    truth = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    s = 1.2 * np.asarray(ff.sigma_yy(truth, ff.HalfPlane(), x, d))
    err = 0.03 * np.abs(s) + 1e-3
    half = ff.Profiles.from_arrays(d, x, s + err * rng.normal(size=s.shape), err, scene=ff.HalfPlane())
    out = [("half-plane, synthetic (164 points)", half, "incompressible-orthotropic")]
    if not quick:
        ex = ff.load_example("square45_r0.1")
        out.append((f"bundled square45_r0.1 layer ({ex.n_points} points)", ex, "orthotropic"))
    return out


def main():
    quick = "--quick" in sys.argv
    print(
        f"machine: {platform.processor() or platform.machine()}, "
        f"{jax.device_count()} {jax.default_backend()} device(s), jax {jax.__version__}"
    )
    warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
    for label, data, family in problems(quick):
        ref = ff.fit(data, family, n_starts=1, rtol=1e-14, atol=1e-14, max_steps=1000)
        print(f"\n{label}, family {family}; reference chi^2 = {ref.chi2:.6g}")
        print(
            f"{'solver':16s} {'first call s':>12s} {'compiled s':>11s} {'steps':>6s} "
            f"{'max |p - p*|':>13s} {'reached 1e-6':>12s}"
        )
        for solver, opts in SOLVERS.items():
            run = lambda: ff.fit(data, family, n_starts=1, solver=solver, **opts)
            r = run()
            first = r.seconds["solve (incl. compile)"]  # the solver alone (the shared analysis is not timed)
            again = [run().seconds["solve (incl. compile)"] for _ in range(3)]
            dev = max(abs(r.values[n] - ref.values[n]) for n in ref.names)
            print(
                f"{solver:16s} {first:12.2f} {np.median(again):11.3f} {r.steps:6d} {dev:13.2e} "
                f"{'yes' if dev <= 1e-6 else 'no':>12s}"
            )
        jax.clear_caches()


if __name__ == "__main__":
    main()
