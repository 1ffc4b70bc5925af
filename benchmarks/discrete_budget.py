"""The discreteness systematic (issue 28, part 3): the table every layer fit's result carries, built from the network
study, and how well the total error sqrt(sigma^2 + s^2) covers network fits it was not built on.

Reads benchmarks/discrete_study.json (no fit is run: the study's noise-free fits give each fit's bias
fit - contacts and its statistical error sigma, and the probability that a noisy experiment at 3 % noise is flagged
by chi^2 or by the consistency check; "flagged": that probability >= 1/2, as in docs/discreteness.md).

- ``--write-table``: writes fabricfit/inverse/data/discreteness.json (``fabricfit.inverse.discreteness.build_table``
  over every record) and discreteness_differences.json (``build_differences``: the bias difference between two
  regimes over the study's matched packings, which ranks second experiments, ``fabricfit.continuum_tests``).
- **Leave one lattice out**: for each lattice (square45, triangular with its disordered ensemble, aniso) the table
  is built from the other two and applied to that lattice's fits (its base, h/d band and depth class's cell, as a
  result looks it up: ``fabricfit.inverse.discreteness.lookup``); over every determined parameter of every fit:
  the coverage of |fit - contacts| <= k sqrt(sigma^2 + s^2) at k = 1, 2 among the unflagged fits (the
  statistical error alone beside it), the fits off by more than 3 total errors without a flag, the share of
  fits flagged, and the share flagged of the honest fits (every parameter within one total error). The lattice
  a user's packing has is not known to the table: this is the honest test.

Run: python benchmarks/discrete_budget.py [--json FILE] [--write-table]
"""

from __future__ import annotations

import argparse
import json
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

HERE = os.path.dirname(os.path.abspath(__file__))
STUDY = os.path.join(HERE, "discrete_study.json")
TABLE = os.path.join(HERE, "..", "fabricfit", "inverse", "data", "discreteness.json")
DIFFERENCES = os.path.join(HERE, "..", "fabricfit", "inverse", "data", "discreteness_differences.json")
SOURCE = "benchmarks/discrete_study.py (grain networks: 309 noise-free orthotropic fits)"


def flagged(f) -> bool:
    return max(f["flag_power_chi2"], f["flag_power_consistency"]) >= 0.5


def cross_validated(records) -> dict:
    """Leave-one-lattice-out coverage of the total error (see the module docstring)."""
    from fabricfit.inverse.discreteness import PARAMETERS, build_table, depth_class, h_band, lookup

    rows, fit_ids = [], []
    for lat in sorted({r["config"]["lattice"] for r in records}):
        tab = build_table([r for r in records if r["config"]["lattice"] != lat])
        for rec in (r for r in records if r["config"]["lattice"] == lat):
            band, base = h_band(rec["thickness"]), rec["config"]["base"]
            for f in rec["fits"].values():
                fid = len(fit_ids)
                fit_ids.append(flagged(f))
                s_of = lookup(tab, base, band, depth_class(min(f["depths"]) / rec["thickness"]))  # as a result's
                for p in PARAMETERS:
                    q = f["params"][p]
                    s = s_of.get(p)
                    if q["error"] is None or s is None:
                        continue
                    d = q["fit"] - q["truth"]
                    rows.append((p, d / q["error"], d / np.hypot(q["error"], s), flagged(f), fid))
    out = {}
    for p in (None, *PARAMETERS):
        sel = [r for r in rows if p is None or r[0] == p]
        stat = np.array([abs(r[1]) for r in sel if not r[3]])
        tot = np.array([abs(r[2]) for r in sel if not r[3]])
        out["all" if p is None else p] = dict(
            n=len(sel), unflagged=int(tot.size), flagged_share=float(np.mean([r[3] for r in sel])),
            cover1_total=float(np.mean(tot <= 1)), cover2_total=float(np.mean(tot <= 2)),
            cover1_stat=float(np.mean(stat <= 1)), cover2_stat=float(np.mean(stat <= 2)),
            over3_unflagged_total=int(np.sum(tot > 3)), over3_unflagged_stat=int(np.sum(stat > 3)),
        )  # fmt: skip
    worst = {}
    for r in rows:
        worst[r[4]] = max(worst.get(r[4], 0.0), abs(r[2]))
    honest = [fit_ids[i] for i, z in worst.items() if z <= 1]
    out["honest_fits"] = dict(n=len(honest), flagged_share=float(np.mean(honest)) if honest else None)
    return out


def main(argv=None) -> int:
    from fabricfit.inverse.discreteness import build_differences, build_table

    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    ap.add_argument("--write-table", action="store_true", help="write the tables in fabricfit/inverse/data/")
    args = ap.parse_args(argv)
    with open(STUDY) as fh:
        records = json.load(fh)["records"]
    if args.write_table:
        with open(TABLE, "w") as fh:
            json.dump(build_table(records, source=SOURCE), fh, indent=1)
            fh.write("\n")
        with open(DIFFERENCES, "w") as fh:
            json.dump(build_differences(records, source=SOURCE), fh, indent=1)
            fh.write("\n")
    out = {"command": "python benchmarks/discrete_budget.py --json benchmarks/discrete_budget.json",
           "table": build_table(records, source=SOURCE), "leave_one_lattice_out": cross_validated(records)}  # fmt: skip
    emit(out, args.json)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
