"""The bundled virtual experiments fitted with the orthotropic family against the moments measured
from their contacts (the agreement tests/inverse/test_examples_fit.py asserts for the ordered lattices),
and the calibration of the fitter's 1- and 2-sigma intervals over 1000 noisy half-plane datasets.

Run: python benchmarks/examples_fit.py
"""

import time
import warnings

import numpy as np

import fabricfit as ff


def contacts():
    print(
        f"{'dataset':28s} {'param':6s} {'contacts':>10s} {'fit':>10s} {'error':>9s} "
        f"{'fit-contacts':>13s} {'sigmas':>7s}"
    )
    for name in ff.io.example_names():
        data = ff.load_example(name)
        t = time.perf_counter()
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
            r = ff.fit(data, "orthotropic", n_starts=1)
        for n, (known, fitted, err) in r.compare(data.fabric).items():
            print(
                f"{name:28s} {n:6s} {known:10.4f} {fitted:10.4f} {err:9.2g} "
                f"{fitted - known:13.2e} {(fitted - known) / err:7.2f}"
            )
        print(
            f"{'':28s} reduced chi^2 {r.reduced_chi2:.3f}, {r.steps} steps, "
            f"{time.perf_counter() - t:.1f} s (first fit of this shape)"
        )


def calibration(n=1000):
    truth = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
    s = 1.2 * np.asarray(ff.sigma_yy(truth, ff.HalfPlane(), x, d))
    err = 0.03 * np.abs(s) + 1e-3
    data = [
        ff.Profiles.from_arrays(
            d, x, s + err * np.random.default_rng(seed).normal(size=s.shape), err, scene=ff.HalfPlane()
        )
        for seed in range(10_000, 10_000 + n)
    ]
    t = time.perf_counter()
    res = ff.fit_many(data, "incompressible-orthotropic", batch_size=250)
    print(f"\ncalibration: {n} noisy half-plane datasets (3 % noise), fit_many in {time.perf_counter() - t:.1f} s")
    print(f"{'param':12s} {'|z|<=1':>8s} {'|z|<=2':>8s}   (Gaussian: 0.683, 0.954)")
    for name, v in {"kb1": 0.2, "kb3": -0.2, "force_scale": 1.2}.items():
        z = np.array([(r.values[name] - v) / r.errors[name] for r in res])
        print(f"{name:12s} {np.mean(np.abs(z) <= 1):8.3f} {np.mean(np.abs(z) <= 2):8.3f}")
    print(f"mean reduced chi^2 {np.mean([r.reduced_chi2 for r in res]):.4f}")


if __name__ == "__main__":
    contacts()
    calibration()
