"""Peak memory and time of the main job against the size of the data, for both layouts of the sensors.

A half-plane dataset of D depths x N_x points, sigma_yy of a known fabric with 0.3 % noise, is written as a CSV and
fitted by ``fabricfit fit`` in a fresh process (every size is a new program shape, so each run compiles; that
dominates the time up to 10^5 rows), with and without the leave-one-depth-out check. Two layouts: the same sensor
positions at every depth ("shared", a tensor grid), and positions jittered per depth ("per-depth", every x
distinct: photoelastic and DEM data), which before the fit evaluated its model at points made a (depths x every
distinct x) grid and ran out of memory at 2.5 MB of CSV. Peak memory is the child's maximum resident set size; time
is the command's wall time (reading the CSV included).

Run: python benchmarks/memory.py [--json FILE] [--max-rows N]   (default up to 10^6 rows; about 12 min)
"""

from __future__ import annotations

import argparse
import os
import subprocess
import sys
import tempfile
import time

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

SIZES = ((10, 100), (100, 100), (100, 1000), (100, 10_000))  # (depths, points a depth): 10^3 ... 10^6 rows
FABRIC = dict(kb1=0.15, kb3=-0.1)


def write_dataset(path: str, n_depths: int, n_x: int, shared: bool, seed: int = 0) -> None:
    import fabricfit as ff

    rng = np.random.default_rng(seed)
    truth = ff.Fabric.incompressible(**FABRIC)
    depths = np.linspace(2.0, 40.0, n_depths)
    x0 = np.linspace(-40.0, 40.0, n_x)
    step = x0[1] - x0[0]
    xs = [x0 if shared else x0 + rng.uniform(-0.2, 0.2, n_x) * step for _ in depths]
    profile = lambda x, d: np.asarray(ff.sigma_yy(truth, ff.HalfPlane(), x, np.array([d])))[0]  # noqa: E731
    s = np.concatenate([profile(x, d) for x, d in zip(xs, depths)])
    err = np.full_like(s, 3e-3 * np.abs(s).max())
    s = s + err * rng.standard_normal(s.shape)
    name = f"{n_depths}x{n_x}-{'shared' if shared else 'per-depth'}"
    ff.Profiles.from_arrays(np.repeat(depths, n_x), np.concatenate(xs), s, err, scene=ff.HalfPlane(), name=name).to_csv(
        path
    )


CHILD = (
    "import resource, sys\nfrom fabricfit.cli import main\nrc = main(sys.argv[1:])\n"
    "print('MAXRSS', resource.getrusage(resource.RUSAGE_SELF).ru_maxrss, file=sys.stderr)\nsys.exit(rc)"
)


def run_fit(path: str, consistency: bool) -> dict:
    """``fabricfit fit`` in a child process: wall seconds, its own peak resident memory, its exit status."""
    flag = "--consistency" if consistency else "--no-consistency"
    cmd = [sys.executable, "-c", CHILD, "fit", path, "--family", "incompressible-orthotropic", flag]
    t = time.perf_counter()
    out = subprocess.run(cmd, capture_output=True, text=True)
    seconds = time.perf_counter() - t
    err = out.stderr.strip().splitlines()
    peak = [int(line.split()[1]) for line in err if line.startswith("MAXRSS")]
    return dict(
        seconds=seconds,
        peak_mb=peak[0] / 1024 if peak else None,  # ru_maxrss is in kB on Linux
        exit=out.returncode,
        consistent=("consistent at" in out.stdout) if consistency else None,
        error=next((line for line in err if not line.startswith("MAXRSS")), None) if out.returncode else None,
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--max-rows", type=int, default=10**6)
    args = ap.parse_args()
    rows = []
    with tempfile.TemporaryDirectory() as tmp:
        warm = os.path.join(tmp, "warm.csv")
        write_dataset(warm, 3, 20, True)
        run_fit(warm, True)  # the compilation cache for both commands
        for n_depths, n_x in [s for s in SIZES if s[0] * s[1] <= args.max_rows]:
            for shared in (True, False):
                path = os.path.join(tmp, f"d{n_depths}x{n_x}{'s' if shared else 'j'}.csv")
                write_dataset(path, n_depths, n_x, shared)
                mb = os.path.getsize(path) / 1e6
                for consistency in (False, True):
                    r = run_fit(path, consistency)
                    rows.append(dict(rows=n_depths * n_x, depths=n_depths, layout="shared" if shared else "per-depth",
                                     csv_mb=mb, consistency=consistency, **r))  # fmt: skip
                    print(rows[-1], flush=True)
    emit({"rows": rows}, args.json)


if __name__ == "__main__":
    main()
