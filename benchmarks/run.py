"""fabricfit against the baselines a user would pick, measured side by side in one run.

Run: python benchmarks/run.py [--quick | --smoke] [--json FILE]
  (full: ~10 min on 2 cores; --quick: < 3 min; --smoke: seconds, for CI: numbers meaningless)

Keys (ratios > 1 mean fabricfit wins; times are medians of repeated calls after compilation, a ratio's
  two sides interleaved call by call: _timing.side_by_side):
  forward_speedup_vs_numpy        jitted half-plane sigma_yy, 8 depths x 256 points, vs benchmarks/baselines.py
  forward_over_dispatch_floor     that per-call time / a jitted x + 1 on an array of the same size
  forward_batch_speedup_vs_numpy  1000 fabrics at once (vmap) vs a NumPy loop
  grad_over_forward               reverse-mode gradient of sum(sigma_yy) w.r.t. the 8 moments / forward
  fit_speedup_vs_scipy            fabricfit.fit (LM) vs scipy least_squares with finite differences, same
                                  noisy data, same start, both to max |p - p*| <= 1e-6
  compile_seconds_forward, compile_seconds_fit   first-call latency
  layer_speedup_vs_fem            spectral layer at rtol 1e-6 vs scikit-fem, refined level by level until one
                                  level takes more than a third of the time limit (60 s full; the next
                                  costs ~4x), at that last level; both errors against a reference with 8x the
                                  nodes rtol 1e-12 asks for and tail 40
  fits_per_second_batched         fit_many throughput, two-parameter half-plane fits (default batch 64)
  fits_per_second_by_batch_size   the same over batch sizes (at most 4096 fits each)
  fit_tolerance                   per fit rtol: max |p - p*| / sigma over the datasets (p* at rtol 1e-14),
                                  fits per second, mean and max LM steps
  growth_exponent_points/_depths  log-log slope of the forward time against points / depths
  main_job_seconds_cold/_warm, compile_seconds_fit_layer, new_shape_seconds_layer/_halfplane,
  new_bucket_seconds_layer, new_fabric_seconds_layer_rtol   time to first answer, fresh processes
                                  (benchmarks/first_answer.py; not in --smoke)
  pareto, pareto_tail (full run)  error and time of the spectral layer over n_k, float64 and float32,
                                  and over the tail at the n_k rtol=1e-6 picks; drawn to docs/pareto.png
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import jax
import jax.numpy as jnp
import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _timing import median_time, side_by_side  # noqa: E402
from baselines import incompressible, numpy_sigma_yy, scipy_fit  # noqa: E402

import fabricfit as ff  # noqa: E402

TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)


def machine():
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as fh:
            cpu = next(line.split(":", 1)[1].strip() for line in fh if line.startswith("model name"))
    except (OSError, StopIteration):
        pass
    return {
        "cpu": cpu,
        "cores": os.cpu_count(),
        "devices": jax.device_count(),
        "backend": jax.default_backend(),
        "jax": jax.__version__,
        "numpy": np.__version__,
    }


def forward(out, n_rep, n_batch):
    x, d = np.linspace(-5, 5, 256), np.linspace(0.5, 4, 8)
    m = np.asarray(TRUTH.to_array())
    fwd = jax.jit(lambda a: ff.sigma_yy(ff.Fabric.from_array(a), ff.HalfPlane(), x, d))
    t = time.perf_counter()
    fwd(m).block_until_ready()
    out["compile_seconds_forward"] = time.perf_counter() - t
    noop = jax.jit(lambda a: a + 1.0)
    arr = jnp.zeros((8, 256))
    grad = jax.jit(jax.grad(lambda a: jnp.sum(ff.sigma_yy(ff.Fabric.from_array(a), ff.HalfPlane(), x, d))))
    t_jax, t_np, t_floor, t_grad = side_by_side(
        [
            lambda: fwd(m).block_until_ready(),
            lambda: numpy_sigma_yy(m, x, d),
            lambda: noop(arr).block_until_ready(),
            lambda: grad(m).block_until_ready(),
        ],
        n_rep,
    )
    rng = np.random.default_rng(0)
    batch = np.stack(
        [incompressible(kb1, kb3) for kb1, kb3 in zip(rng.uniform(-0.3, 0.3, n_batch), rng.uniform(-0.2, 0.1, n_batch))]
    )
    vfwd = jax.jit(jax.vmap(lambda a: ff.sigma_yy(ff.Fabric.from_array(a), ff.HalfPlane(), x, d)))
    t_vb, t_nb = side_by_side(
        [lambda: vfwd(batch).block_until_ready(), lambda: [numpy_sigma_yy(b, x, d) for b in batch]],
        max(3, n_rep // 50),
        warmup=2,
    )
    out.update(
        forward_seconds=t_jax,
        numpy_forward_seconds=t_np,
        dispatch_floor_seconds=t_floor,
        grad_seconds=t_grad,
        forward_speedup_vs_numpy=t_np / t_jax,
        forward_over_dispatch_floor=t_jax / t_floor,
        forward_batch_size=n_batch,
        forward_batch_speedup_vs_numpy=t_nb / t_vb,
        grad_over_forward=t_grad / t_jax,
    )


def fitting(out, n_rep, n_many, batch_sizes, tolerances):
    x, d = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])
    s = 1.2 * np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), x, d))
    err = 0.03 * np.abs(s) + 1e-3
    y = s + err * np.random.default_rng(1).normal(size=s.shape)
    data = ff.Profiles.from_arrays(d, x, y, err, scene=ff.HalfPlane())
    t = time.perf_counter()
    ff.fit(data, n_starts=1)  # the first fit of the process: its programs compile (before the reference's fit)
    out["compile_seconds_fit"] = time.perf_counter() - t
    ref = ff.fit(data, n_starts=1, rtol=1e-14, atol=1e-14)
    p_ref = np.array([ref.values[n] for n in ("kb1", "kb3", "force_scale")])
    r = ff.fit(data, n_starts=1)
    dev_ff = float(np.max(np.abs(np.array([r.values[n] for n in ("kb1", "kb3", "force_scale")]) - p_ref)))
    t_ff = median_time(lambda: ff.fit(data, n_starts=1), n_rep)
    p0 = np.array([0.0, 0.0, 1.0])  # the neutral start fabricfit uses
    p_sp, nfev = scipy_fit(x, d, y, err, p0)
    dev_sp = float(np.max(np.abs(p_sp - p_ref)))
    t_sp = median_time(lambda: scipy_fit(x, d, y, err, p0), n_rep)
    out.update(
        fit_seconds=t_ff,
        scipy_fit_seconds=t_sp,
        fit_max_error=dev_ff,
        scipy_fit_max_error=dev_sp,
        scipy_fit_evaluations=int(nfev),
        fit_steps=r.steps,
        fit_speedup_vs_scipy=t_sp / t_ff,
    )
    # throughput: two-parameter fits (no nuisance), fit_many, compiled, over batch sizes (default: 64)
    many = [
        ff.Profiles.from_arrays(
            d, x, s / 1.2 + err * np.random.default_rng(i).normal(size=s.shape), err, scene=ff.HalfPlane()
        )
        for i in range(n_many)
    ]
    ff.fit_many(many[:64], nuisances=(), progress=False)  # compile the default batch (64)
    t = time.perf_counter()
    ff.fit_many(many, nuisances=(), progress=False)
    out.update(fits_batched=n_many, fits_per_second_batched=n_many / (time.perf_counter() - t))
    few = many[: min(n_many, 4096)]  # the sweeps below: at most 4096 fits per setting
    by_batch = {}
    for bs in batch_sizes:
        ff.fit_many(few[:bs], nuisances=(), batch_size=bs, progress=False)
        t = time.perf_counter()
        ff.fit_many(few, nuisances=(), batch_size=bs, progress=False)
        by_batch[str(bs)] = len(few) / (time.perf_counter() - t)
    out["fits_per_second_by_batch_size"] = by_batch
    # the fit tolerance trade: parameter error (in units of the statistical error) against fits per second
    many = few
    ref = ff.fit_many(many, nuisances=(), rtol=1e-14, atol=1e-14, progress=False)
    p_ref = np.array([[r.values[n] for n in ("kb1", "kb3")] for r in ref])
    sd = np.array([[r.errors[n] for n in ("kb1", "kb3")] for r in ref])
    rows = []
    for rtol in tolerances:
        kw = dict(nuisances=(), rtol=rtol, atol=rtol / 100, progress=False)
        ff.fit_many(many[:64], **kw)
        t = time.perf_counter()
        res = ff.fit_many(many, **kw)
        dt = time.perf_counter() - t
        p = np.array([[r.values[n] for n in ("kb1", "kb3")] for r in res])
        steps = np.array([r.steps for r in res])
        rows.append(
            {
                "rtol": rtol,
                "fits_per_second": len(many) / dt,
                "max_error_over_sigma": float(np.max(np.abs(p - p_ref) / sd)),
                "mean_steps": float(steps.mean()),
                "max_steps": int(steps.max()),
            }
        )
    out["fit_tolerance"] = rows


def reference(scene, x, d):
    """A layer reference independent of the rtol rule: 8 times the nodes rtol 1e-12 asks for, tail 40."""
    n_k = ff.spectral_resolution(TRUTH, scene, x, d, 1e-12)[0]
    return np.asarray(ff.sigma_yy(TRUTH, scene, x, d, n_k=8 * n_k, tail=40.0))


def layer(out, fem_limit, levels):
    from fabricfit.validation import fem

    h, a = 1.0, 0.05
    scene = ff.Layer(thickness=h, base="no-slip", load_width=a)
    x, d = np.linspace(-3, 3, 601), np.array([0.25, 0.5, 0.75, 1.0])
    ref = reference(scene, x, d)
    n_k, tail = ff.spectral_resolution(TRUTH, scene, x, d, 1e-6)
    spec = jax.jit(lambda m: ff.sigma_yy(ff.Fabric.from_array(m), scene, x, d, n_k=n_k, tail=tail))
    m = TRUTH.to_array()
    err_spec = float(np.linalg.norm(np.asarray(spec(m)) - ref) / np.linalg.norm(ref))
    t_spec = median_time(lambda: spec(m).block_until_ready(), 5)
    best = None
    for level in levels:
        t = time.perf_counter()
        sol = fem.layer_fem(TRUTH, thickness=h, base="no-slip", load_width=a, **fem.mesh_options(level))
        s_fe = np.asarray(sol.stress(x, d)[1])
        dt = time.perf_counter() - t
        e = float(np.linalg.norm(s_fe - ref) / np.linalg.norm(ref))
        best = (level, dt, e)
        if dt > fem_limit / 3:  # the next level costs ~4x more
            break
    out.update(
        layer_seconds=t_spec,
        layer_error=err_spec,
        fem_level=best[0],
        fem_seconds=best[1],
        fem_error=best[2],
        layer_speedup_vs_fem=best[1] / t_spec,
        layer_error_ratio_fem_over_spectral=best[2] / err_spec,
    )


def growth(out, sizes):
    """Forward cost against points per profile (8 depths) and number of depths (256 points), half-plane,
    jitted: log-log exponents from the two largest sizes (the small ones sit on the dispatch floor)."""
    m = TRUTH.to_array()

    def cost(nx, nd):
        x, d = np.linspace(-5, 5, nx), np.linspace(0.5, 4, nd)
        f = jax.jit(lambda a: ff.sigma_yy(ff.Fabric.from_array(a), ff.HalfPlane(), x, d))
        return median_time(lambda: f(m).block_until_ready(), 20)

    pts = [cost(nx, 8) for nx in sizes]
    depths = [2, 8, 32, 128]
    dep = [cost(256, nd) for nd in depths]
    slope = lambda n, t: float(np.polyfit(np.log(n), np.log(t), 1)[0])
    out.update(
        growth_points=list(sizes),
        growth_points_seconds=pts,
        growth_exponent_points=slope(sizes[-2:], pts[-2:]),
        growth_depths=depths,
        growth_depths_seconds=dep,
        growth_exponent_depths=slope(depths[2:], dep[2:]),
    )


def pareto(out, path):
    """Error against time of the spectral layer over n_k, float64 and float32 (the speed-accuracy trade)."""
    scene = ff.Layer(thickness=1.0, base="no-slip", load_width=0.05)
    x, d = np.linspace(-3, 3, 301), np.array([0.25, 0.5, 0.75, 1.0])
    ref = reference(scene, x, d)
    _, tail = ff.spectral_resolution(TRUTH, scene, x, d, 1e-8)
    rows = []
    for dtype in (np.float64, np.float32):
        for n_k in (32, 64, 128, 256, 512, 1024, 2048):
            xs, ds, m = x.astype(dtype), d.astype(dtype), TRUTH.to_array().astype(dtype)
            f = jax.jit(
                lambda a, xs=xs, ds=ds, n_k=n_k: ff.sigma_yy(ff.Fabric.from_array(a), scene, xs, ds, n_k=n_k, tail=tail)
            )
            e = float(np.linalg.norm(np.asarray(f(m), dtype=float) - ref) / np.linalg.norm(ref))
            rows.append(
                {
                    "dtype": np.dtype(dtype).name,
                    "n_k": n_k,
                    "seconds": median_time(lambda: f(m).block_until_ready(), 10),
                    "error": e,
                }
            )
    chosen, tail6 = ff.spectral_resolution(TRUTH, scene, x, d, 1e-6)
    tails = []  # the other resolution knob: the tail of the wavenumber grid, at the n_k rtol=1e-6 picks
    for factor in (0.25, 0.5, 1.0, 2.0, 4.0):
        f = jax.jit(lambda a, t=factor * tail6: ff.sigma_yy(ff.Fabric.from_array(a), scene, x, d, n_k=chosen, tail=t))
        m = TRUTH.to_array()
        e = float(np.linalg.norm(np.asarray(f(m)) - ref) / np.linalg.norm(ref))
        tails.append(
            {
                "tail": factor * tail6,
                "tail_over_chosen": factor,
                "n_k": int(chosen),
                "error": e,
                "seconds": median_time(lambda: f(m).block_until_ready(), 10),
            }
        )
    out.update(pareto=rows, pareto_tail=tails, pareto_default_n_k_at_rtol_1e6=int(chosen))
    if path:
        draw_pareto(out, path)


def draw_pareto(out, path):
    """docs/pareto.png from a run's results
    (``python -c "import json, run; run.draw_pareto(json.load(open('full.json')), 'p.png')"``)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    rows, tails, chosen = out["pareto"], out["pareto_tail"], out["pareto_default_n_k_at_rtol_1e6"]
    fig, (ax, bx) = plt.subplots(1, 2, figsize=(10, 4))
    for dt, mk in (("float64", "o-"), ("float32", "s--")):
        r = [row for row in rows if row["dtype"] == dt]
        ax.loglog([row["seconds"] for row in r], [max(row["error"], 1e-17) for row in r], mk, label=f"{dt}, over n_k")
        for row in r:
            ax.annotate(str(row["n_k"]), (row["seconds"], max(row["error"], 1e-17)), fontsize=6)
    ax.loglog(
        [t["seconds"] for t in tails],
        [max(t["error"], 1e-17) for t in tails],
        "^:",
        label=f"float64, over the tail (n_k={chosen})",
    )
    for t in tails:
        ax.annotate(f"{t['tail_over_chosen']:g}x", (t["seconds"], max(t["error"], 1e-17)), fontsize=6)
    ax.set_xlabel("seconds per call (301 x 4 points)")
    ax.set_ylabel("relative L2 error of sigma_yy")
    ax.set_title(f"spectral layer (rtol=1e-6 picks n_k={chosen}; tail 1x = what it picks)", fontsize=8)
    ax.legend(fontsize=7)
    tol = out.get("fit_tolerance", [])
    if tol:
        ms = [1e3 / t["fits_per_second"] for t in tol]
        bx.semilogy(ms, [max(t["max_error_over_sigma"], 1e-17) for t in tol], "o")
        for t, m in zip(tol, ms):
            bx.annotate(f"rtol {t['rtol']:g}", (m, max(t["max_error_over_sigma"], 1e-17)), fontsize=7)
        bx.set_xlim(0, 1.3 * max(ms))
    bx.set_xlabel("milliseconds per fit (fit_many, two-parameter half-plane)")
    bx.set_ylabel("max |p - p*| / sigma over the datasets")
    bx.set_title("fit tolerance (default rtol 1e-10)", fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=120)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--smoke", action="store_true")
    ap.add_argument("--json", default=None)
    ap.add_argument("--pareto", default="docs/pareto.png", help="figure of the full run's speed-accuracy trade")
    args = ap.parse_args(argv)
    mode = "smoke" if args.smoke else "quick" if args.quick else "full"
    sizes = {
        "smoke": dict(
            n_rep=3,
            n_batch=20,
            n_many=40,
            fem_limit=5,
            levels=[0],
            growth=[64, 128, 256, 512],
            batch_sizes=[16, 64],
            tolerances=[1e-6],
        ),
        "quick": dict(
            n_rep=50,
            n_batch=1000,
            n_many=2000,
            fem_limit=20,
            levels=[0, 1, 2],
            growth=[256, 1024, 4096, 16384],
            batch_sizes=[16, 64, 512],
            tolerances=[1e-6, 1e-10],
        ),
        "full": dict(
            n_rep=200,
            n_batch=1000,
            n_many=20000,
            fem_limit=60,
            levels=[0, 1, 2, 3, 4],
            growth=[256, 1024, 4096, 16384, 65536],
            batch_sizes=[8, 16, 32, 64, 128, 256, 512],
            tolerances=[1e-4, 1e-6, 1e-8, 1e-10],
        ),
    }[mode]
    out = {"mode": mode, "machine": machine()}
    sections = [
        ("forward", lambda: forward(out, sizes["n_rep"], sizes["n_batch"])),
        (
            "fitting",
            lambda: fitting(
                out, max(3, sizes["n_rep"] // 10), sizes["n_many"], sizes["batch_sizes"], sizes["tolerances"]
            ),
        ),
        ("layer vs FEM", lambda: layer(out, sizes["fem_limit"], sizes["levels"])),
        ("cost growth", lambda: growth(out, sizes["growth"])),
    ]
    if mode != "smoke":  # fresh processes, minutes (benchmarks/first_answer.py)
        import first_answer

        sections.append(("time to first answer", lambda: first_answer.run(out)))
    if mode == "full":
        sections.append(("pareto", lambda: pareto(out, args.pareto)))
    for name, run_section in sections:
        t = time.perf_counter()
        run_section()
        print(f"[{name}: {time.perf_counter() - t:.1f} s]", file=sys.stderr, flush=True)
    width = max(len(k) for k in out)
    for k, v in out.items():
        if k not in ("pareto", "fit_tolerance", "pareto_tail"):
            print(f"{k:{width}s}  {v:.4g}" if isinstance(v, float) else f"{k:{width}s}  {v}")
    if args.json:
        from fabricfit.io import atomic_path

        with atomic_path(args.json) as tmp, open(tmp, "w") as fh:
            json.dump(out, fh, indent=1)
    return out


if __name__ == "__main__":
    main()
