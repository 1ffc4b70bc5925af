"""The extremes table (docs/accuracy.md): value and gradient finiteness and achieved accuracy at the extremes.

    python benchmarks/extremes.py [--rtol 1e-6] [--json FILE]

For every fabric of fabricfit.validation.accuracy.EXTREME_FABRICS and every load footprint h/a in
{1e-2, 1, 1e4} a layer of thickness h = 1 (no-slip base) is evaluated at depth/h in
{1e-3, 0.5, 1} on 33 points across |x| <= 3h + a, in float64 and float32, with the resolution the
requested rtol selects, against a float64 reference at rtol = 1e-12. The point-load half-plane
(closed route) is audited the same way. Errors are max|sigma - ref| / max|ref| per depth; the
table shows the worst depth.
"""

from __future__ import annotations

import argparse
import json
import platform
import time
import warnings

import jax
import jax.numpy as jnp
import numpy as np

import fabricfit as ff
from fabricfit.validation.accuracy import EXTREME_FABRICS, audit

RATIOS = (1e-2, 1.0, 1e4)
DEPTHS = np.array([1e-3, 0.5, 1.0])


def layer_case(ratio, h=1.0):
    a = h / ratio
    return ff.Layer(thickness=h, load_width=a), np.linspace(-1.0, 1.0, 33) * (3 * h + a)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--rtol", type=float, default=1e-6)
    ap.add_argument("--json", default=None, help="write every measured number to this file")
    args = ap.parse_args()
    warnings.simplefilter("ignore", ff.ResolutionWarning)
    rows, t0 = [], time.time()
    for name, make in EXTREME_FABRICS.items():
        f = make()
        row = {"fabric": name, "layer": {}, "halfplane": {}}
        for ratio in RATIOS:
            scene, x = layer_case(ratio)
            for dt in ("float64", "float32"):
                a = audit(f, scene, x, DEPTHS, rtol=args.rtol, dtype=getattr(jnp, dt))
                row["layer"][f"{ratio:g}/{dt}"] = dict(
                    error=a.error.tolist(), value_finite=a.value_finite, grad_finite=a.grad_finite, n_k=a.n_k
                )
        for dt in ("float64", "float32"):
            a = audit(
                f, ff.HalfPlane(angle=0.2), np.linspace(-3, 3, 33), np.array([1e-3, 0.5, 1.0]), dtype=getattr(jnp, dt)
            )
            row["halfplane"][dt] = dict(error=a.error.tolist(), value_finite=a.value_finite, grad_finite=a.grad_finite)
        rows.append(row)
        print(f"# {name}: done at {time.time() - t0:.0f} s", flush=True)
        jax.clear_caches()  # each compiled executable holds memory maps; dozens of them exhaust vm.max_map_count

    fmt = lambda e: f"{max(e):.0e}"
    print(
        f"\nrtol = {args.rtol:g}; worst depth of depth/h in {{1e-3, 0.5, 1}}; "
        "layer h = 1 on a no-slip base, load width a = h/(h/a)\n"
    )
    head = "| fabric | n_k (h/a = 1e-2, 1, 1e4) | " + " | ".join(f"layer h/a = {r:g}, f64" for r in RATIOS)
    head += " | layer f32 (worst h/a) | half-plane f64 / f32 | values & gradients finite |"
    print(head)
    print("|" + "---|" * (head.count("|") - 1))
    for row in rows:
        L = row["layer"]
        nks = ", ".join(str(L[f"{r:g}/float64"]["n_k"]) for r in RATIOS)
        f64 = " | ".join(fmt(L[f"{r:g}/float64"]["error"]) for r in RATIOS)
        f32 = fmt([max(L[f"{r:g}/float32"]["error"]) for r in RATIOS])
        hp = f"{fmt(row['halfplane']['float64']['error'])} / {fmt(row['halfplane']['float32']['error'])}"
        cells = list(L.values()) + list(row["halfplane"].values())
        ok = all(c["value_finite"] and c["grad_finite"] for c in cells)
        print(f"| {row['fabric']} | {nks} | {f64} | {f32} | {hp} | {'yes' if ok else 'NO'} |")
    print(
        f"\n{time.time() - t0:.0f} s on {platform.machine()}, "
        f"{jax.device_count()} {jax.default_backend()} device(s), jax {jax.__version__}"
    )
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(dict(rtol=args.rtol, rows=rows, machine=platform.machine(), jax=jax.__version__), fh, indent=1)


if __name__ == "__main__":
    main()
