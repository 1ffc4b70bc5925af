"""Coarse-graining speed: grain-level tables of 10^4 to 10^6 contacts to profiles and fabric.

A triangular packing of unit disks (rows of W grains, H rows, jittered by 0.05 diameters), every neighbour pair a
contact with a random force, is written in the generic format (grains.csv, contacts.csv); then, timed one after
the other in one process: reading both tables, sigma_yy profiles at 10 depths at every grain diameter across the
packing (box kernel on the line; gaussian kernel on the line; pressure with a band of one diameter), and the
fabric with its errors. Wall seconds on this machine; the CLI does the same work plus its start (import).

Run: python benchmarks/contacts.py [--json FILE] [--max-contacts N] [--smoke]   (default up to 10^6; ~1 min)
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402


def packing(width: int, rows: int, seed: int = 0):
    """Grain ids, centres, and the contacts (i, j, fx, fy) of a jittered triangular packing: ~3 contacts a grain."""
    rng = np.random.default_rng(seed)
    r, c = np.meshgrid(np.arange(rows), np.arange(width), indexing="ij")
    x = (c + 0.5 * (r % 2) - width / 2).ravel().astype(float)
    y = (r * np.sqrt(3) / 2).ravel()
    x, y = x + 0.05 * rng.standard_normal(x.size), y + 0.05 * rng.standard_normal(y.size)
    idx = (r * width + c).ravel()
    rr, cc = r.ravel(), c.ravel()
    pairs = []
    right = cc < width - 1
    pairs.append((idx[right], idx[right] + 1))
    down = rr < rows - 1
    shift = np.where(rr % 2 == 0, -1, 0)
    for dc in (0, 1):
        ok = down & (cc + shift + dc >= 0) & (cc + shift + dc < width)
        pairs.append((idx[ok], idx[ok] + width + shift[ok] + dc))
    i = np.concatenate([p[0] for p in pairs])
    j = np.concatenate([p[1] for p in pairs])
    f = rng.standard_normal((i.size, 2)) * 0.01
    return idx, x, y, i, j, f


def write(folder, idx, x, y, i, j, f):
    g, c = os.path.join(folder, "grains.csv"), os.path.join(folder, "contacts.csv")
    np.savetxt(g, np.column_stack([idx, x, y, np.full(x.size, 0.5)]), delimiter=",", header="id,x,y,radius",
               comments="", fmt=["%d", "%.17g", "%.17g", "%.3g"])  # fmt: skip
    np.savetxt(c, np.column_stack([i, j, f]), delimiter=",", header="i,j,fx,fy", comments="",
               fmt=["%d", "%d", "%.17g", "%.17g"])  # fmt: skip
    return g, c


def one(width: int, rows: int) -> dict:
    from fabricfit.io.coarse import profiles_from_contacts
    from fabricfit.io.contact_fabric import contact_fabric
    from fabricfit.io.grains import read_contacts, read_grains
    from fabricfit.kernels import Kernel

    data = list(packing(width, rows))
    load = int(data[0][np.argmin(np.abs(data[1]) + 10 * data[2])])
    on = (data[3] == load) | (data[4] == load)  # the loaded grain's contacts push it into the packing (F_y > 0)
    data[5][on] = np.where((data[3][on] == load)[:, None], [0.0, -0.05], [0.0, 0.05])
    with tempfile.TemporaryDirectory() as folder:
        gpath, cpath = write(folder, *data)
        t0 = time.perf_counter()
        grains = read_grains(gpath)
        contacts = read_contacts(cpath, grains)
        t1 = time.perf_counter()
    depths = np.linspace(0.1, 0.8, 10) * rows * np.sqrt(3) / 2
    out = {"contacts": contacts.n, "grains": grains.n, "read_s": t1 - t0}
    cases = [
        ("box_line", dict(kernel=Kernel("box", 1.0))),
        ("gaussian_line", dict(kernel=Kernel("gaussian", 1.0))),
        ("pressure_band", dict(kernel=Kernel("box", 1.0), component="pressure")),
    ]
    for name, kw in cases:
        t = time.perf_counter()
        p = profiles_from_contacts([contacts], load, depths, ratio=0.5, **kw)
        out[f"{name}_s"] = time.perf_counter() - t
        out[f"{name}_positions"] = int(p.values.size)
    t = time.perf_counter()
    contact_fabric([contacts], ratio=0.5)
    out["fabric_s"] = time.perf_counter() - t
    return out


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--max-contacts", type=float, default=1.2e6)
    ap.add_argument("--smoke", action="store_true", help="one small size (the suite's run)")
    args = ap.parse_args(argv)
    sizes = [(60, 60)] if args.smoke else [(60, 60), (200, 170), (600, 560)]
    rows = [one(w, h) for w, h in sizes if 3 * w * h <= args.max_contacts]
    import platform

    emit({"rows": rows, "machine": f"{platform.processor() or platform.machine()}, {os.cpu_count()} cores",
          "command": "python benchmarks/contacts.py --json benchmarks/contacts.json"}, args.json)  # fmt: skip
    return 0


if __name__ == "__main__":
    sys.exit(main())
