"""Does an effective surface position explain the discreteness bias (issue 28, part 2)? Continuum fits of
grain-network layers whose rows are bonded horizontally (``triangular``, ``aniso``) give kb1 too large, r too small
and the force scale too large by many sigma (benchmarks/discrete_study.py); the 45 deg square lattice (no in-row
bonds) barely. fabricfit.validation.network's docstring measured a "surface skin" on half-plane-like layers: rows
with horizontal bonds respond as if the free surface were ~0.30 d above the top row (square45: 0).

Model tested, without changing the package: the continuum's free surface lies a distance delta above the top row's
centres, so every measured depth becomes depth + delta and the layer's thickness thickness + delta (the base stays
where it is; the point force acts on the shifted surface). The data are discrete_study's: each configuration is
solved once (``measure``), cut into the ``spread`` depth set (0.1-0.8 h; ``dataset``, the example data's 3 % +
2e-4 errors, noise-free), and fitted (``ff.fit(data, "orthotropic")``) in a Layer of thickness + delta with the
depths shifted by delta (rows and thickness shifted before ``dataset``: the same rows and points at every delta).
Three surface positions are compared by bias/sigma = (fit - contacts)/error (``fit_record``, consistency on):

  (a) delta = 0 (today's convention);
  (b) delta = 0.30 d for lattices with in-row bonds, 0 for square45 (a rule with no fitted parameter, from the
      prior half-plane measurement; these configurations were not tuned on it);
  (c) delta fitted: chi^2 of the noise-free fit scanned over delta = -0.2 ... 0.8 d in steps of 0.1 (plain fits),
      the minimum refined by a parabola through the three lowest points and fitted there (``fit_record``).

The noise-free chi^2 is the noncentrality a noisy experiment at 3 % adds to its expected chi^2, so
Delta chi^2(delta) = chi^2(delta) - chi^2_min is what such an experiment would see between two surface positions;
delta's 1-sigma error is the refining parabola's Delta chi^2 = 1 half-width (and, from the scan itself, the interval
with Delta chi^2 <= 1, linearly interpolated; open where it leaves the scan or lies between two scan points).

Grid: no-slip base, r = 0.5, triangular / aniso / square45 at 15, 30, 60 rows; aniso and triangular at r = 0.05 and
0.9, 30 rows; the frictionless base for triangular 30 rows (kb1, kb3, r undetermined there: its force scale only);
``--extra``: the ``deep`` and ``shallow`` depth sets for triangular 30 rows.

Run: python benchmarks/surface_shift.py [--extra] [--smoke] [--json FILE]   (~20 min of CPU; --smoke: one layer)
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402
from discrete_study import DEPTH_SETS, PARAMS, Config, dataset, fit_record, measure  # noqa: E402

SCAN = tuple(round(-0.2 + 0.1 * k, 1) for k in range(11))  # delta / d
SKIN = 0.30  # the half-plane measurement (fabricfit.validation.network's docstring)


def grid(smoke: bool, extra: bool) -> list[tuple[Config, str]]:
    if smoke:
        return [(Config("triangular", 15), "spread")]
    out = [(Config(lat, rows), "spread") for lat in ("triangular", "aniso", "square45") for rows in (15, 30, 60)]
    out += [(Config(lat, 30, r=r), "spread") for lat in ("triangular", "aniso") for r in (0.05, 0.9)]
    out.append((Config("triangular", 30, base="frictionless"), "spread"))
    if extra:
        out += [(Config("triangular", 30), s) for s in ("deep", "shallow")]
    return out


def rule_delta(c: Config) -> float:
    """(b): the skin for lattices with in-row bonds, none for square45."""
    return 0.0 if c.lattice == "square45" else SKIN


def shifted(c, rows, info, fractions, delta):
    """discrete_study.dataset with every depth + delta and the thickness + delta (same rows, same points)."""
    rows_s = [(d + delta, x, s, v) for d, x, s, v in rows]
    info_s = dict(info, thickness=info["thickness"] + delta)
    data, depths = dataset(c, rows_s, info_s, fractions)
    return data, depths


def plain_fit(data):
    import fabricfit as ff

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = ff.fit(data, "orthotropic")
    return float(r.chi2), {p: float(r.values[p]) for p in ("kb1", "kb3", "r", "force_scale") if p in r.values}


def refine(ds, chi):
    """Parabola through the scan's minimum and its neighbours (the edge point itself at an edge): the minimum,
    whether it lies at the scan's edge, and the parabola's 1-sigma half-width 1/sqrt(curvature / 2)."""
    k = int(np.argmin(chi))
    if k in (0, len(ds) - 1):
        return float(ds[k]), True, None
    x, y = np.array(ds[k - 1 : k + 2]), np.array(chi[k - 1 : k + 2])
    a, b, _ = np.polyfit(x, y, 2)
    if a <= 0:
        return float(ds[k]), False, None
    return float(-b / (2 * a)), False, float(1 / math.sqrt(a))


def one_sigma(ds, chi, chi_min):
    """delta range with chi^2 - chi_min <= 1 on the scan (linear interpolation; None where it leaves the scan)."""
    ds, d = np.array(ds), np.array(chi) - chi_min
    k = int(np.argmin(d))
    lo = hi = None
    if d[k] > 1:  # the interval lies between two scan points: the parabola's width says it
        return None, None
    for j in range(k, 0, -1):
        if d[j - 1] > 1:
            lo = float(ds[j] - (1 - d[j]) / (d[j - 1] - d[j]) * (ds[j] - ds[j - 1]))
            break
    for j in range(k, len(ds) - 1):
        if d[j + 1] > 1:
            hi = float(ds[j] + (1 - d[j]) / (d[j + 1] - d[j]) * (ds[j + 1] - ds[j]))
            break
    return lo, hi


def bias(f):
    return {p: f["params"][p]["bias_over_sigma"] for p in PARAMS}


def run_config(c: Config, depth_set: str):
    t = time.process_time()
    rows, truth, info = measure(c)
    fr = DEPTH_SETS[depth_set]
    n0 = shifted(c, rows, info, fr, 0.0)[0].depth.size
    scan = []
    for d in SCAN:
        data, _ = shifted(c, rows, info, fr, d)
        assert data.depth.size == n0
        chi2, vals = plain_fit(data)
        scan.append(dict(delta=d, chi2=chi2, values=vals))
    chi = [s["chi2"] for s in scan]
    best, at_edge, sig = refine(SCAN, chi)
    fits = {}
    for key, d in (("a", 0.0), ("b", rule_delta(c)), ("c", best)):
        data, depths = shifted(c, rows, info, fr, d)
        f = fit_record(data, truth)
        f.update(delta=d, depths=depths)
        fits[key] = f
    chi_min = min(fits["c"]["chi2"], min(chi))
    rec = dict(config=dataclasses.asdict(c), depth_set=depth_set, thickness=info["thickness"],
               row_spacing=info["row_spacing"], fits=fits, scan=scan, best_delta=best, best_at_scan_edge=at_edge,
               delta_sigma_parabola=sig, delta_one_sigma=one_sigma(SCAN, chi, chi_min), chi2_min=chi_min,
               delta_chi2={"a": fits["a"]["chi2"] - chi_min, "b": fits["b"]["chi2"] - chi_min,
                           "scan_max": max(chi) - chi_min})  # fmt: skip
    rec["cpu_seconds"] = time.process_time() - t
    return rec


def with_delta_error(rec):
    """(c) with delta's own error propagated: sigma_marg = sqrt(sigma^2 + (d theta / d delta * sigma_delta)^2), the
    slope from the scan's plain fits either side of the best delta (an estimate of what fitting delta as a free
    parameter would report); bias / sigma_marg per parameter (None where undetermined or delta's error unknown)."""
    f, sig = rec["fits"]["c"], rec["delta_sigma_parabola"]
    ds = np.array([s["delta"] for s in rec["scan"]])
    k = int(np.clip(np.searchsorted(ds, rec["best_delta"]), 1, len(ds) - 1))
    out = {}
    for p in PARAMS:
        e, b = f["params"][p]["error"], f["params"][p]["bias_over_sigma"]
        lo, hi = rec["scan"][k - 1]["values"].get(p), rec["scan"][k]["values"].get(p)
        if e is None or b is None or sig is None or lo is None or hi is None:
            out[p] = None
            continue
        slope = (hi - lo) / (ds[k] - ds[k - 1])
        out[p] = dict(slope=float(slope), sigma_marginal=float(math.hypot(e, slope * sig)),
                      bias_over_sigma_marginal=float(b * e / math.hypot(e, slope * sig)))  # fmt: skip
    return out


def summarise(records):
    """Of the (configuration, parameter) cases beyond 3 sigma at (a): how many (b), (c) and (c) with delta's error
    propagated (``with_delta_error``) bring within 3 sigma, how many they push beyond; median and rms |bias/sigma|."""
    out = {}
    for rec in records:
        rec["fits"]["c"]["delta_error_propagated"] = with_delta_error(rec)

    def value(rec, key, p):
        if key != "c_marginal":
            return rec["fits"][key]["params"][p]["bias_over_sigma"]
        m = rec["fits"]["c"]["delta_error_propagated"][p]
        return m and m["bias_over_sigma_marginal"]

    for key in ("b", "c", "c_marginal"):
        over, removed, created = 0, 0, 0
        per = {p: [0, 0] for p in PARAMS}
        for rec in records:
            for p in PARAMS:
                va, vx = value(rec, "a", p), value(rec, key, p)
                if va is None or vx is None:
                    continue
                if abs(va) > 3:
                    over += 1
                    per[p][0] += 1
                    if abs(vx) <= 3:
                        removed += 1
                        per[p][1] += 1
                elif abs(vx) > 3:
                    created += 1
        per = {p: dict(over_3_at_a=n, removed=m) for p, (n, m) in per.items()}
        frac = removed / over if over else None
        out[key] = dict(over_3_at_a=over, removed=removed, fraction_removed=frac, created=created, per_parameter=per)
    for key in ("a", "b", "c", "c_marginal"):
        v = [abs(x) for rec in records for p in PARAMS if (x := value(rec, key, p)) is not None]
        out.setdefault("median_abs", {})[key] = float(np.median(v))
        out.setdefault("rms", {})[key] = float(np.sqrt(np.mean(np.square(v))))
    return out


def table(records):
    lines = ["| configuration | δ (c) / d | Δχ²(0) / Δχ²(0.3 rule) / χ²min/dof | " + " | ".join(
        f"{p}: (a) / (b) / (c)" for p in PARAMS) + " |"]  # fmt: skip
    lines.append("|---" * (3 + len(PARAMS)) + "|")
    for rec in records:
        c = rec["config"]
        name = f"{c['lattice']} {c['rows']} {c['base']} r={c['r']} {rec['depth_set']}"
        sig = rec["delta_sigma_parabola"]
        rng = "(scan edge)" if rec["best_at_scan_edge"] else ("" if sig is None else f"± {sig:.2f}")
        cells = []
        for p in PARAMS:
            v = [rec["fits"][k]["params"][p]["bias_over_sigma"] for k in "abc"]
            cells.append(" / ".join("—" if x is None else f"{x:+.1f}" for x in v))
        dc = rec["delta_chi2"]
        lines.append(f"| {name} | {rec['best_delta']:.2f} {rng} | {dc['a']:.1f} / {dc['b']:.1f} / "
                     f"{rec['chi2_min']:.1f}/{rec['fits']['c']['dof']} | " + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="one configuration")
    ap.add_argument("--extra", action="store_true", help="also the deep and shallow depth sets, triangular 30 rows")
    ap.add_argument("--json", default=None)
    ap.add_argument("--resummarise", action="store_true", help="recompute the summary and table of --json only")
    a = ap.parse_args(argv)
    if a.resummarise:
        import json

        out = json.load(open(a.json))
        out["summary"], out["table"] = summarise(out["records"]), table(out["records"])
        print(out["table"], file=sys.stderr)
        emit(out, a.json)
        return 0
    t0, w0 = time.process_time(), time.perf_counter()
    records = []
    for c, s in grid(a.smoke, a.extra):
        rec = run_config(c, s)
        records.append(rec)
        b = {k: bias(rec["fits"][k]) for k in "abc"}
        print(f"{c} {s}: {rec['cpu_seconds']:.0f} s; best delta {rec['best_delta']:.2f}, dchi2(0) "
              f"{rec['delta_chi2']['a']:.1f}; " + "; ".join(
                  f"{p} " + "/".join("-" if b[k][p] is None else f"{b[k][p]:+.1f}" for k in "abc") for p in PARAMS),
              file=sys.stderr, flush=True)  # fmt: skip
    command = "python benchmarks/surface_shift.py" + (" --smoke" if a.smoke else "") + (" --extra" if a.extra else "")
    command += f" --json {a.json}" if a.json else ""
    out = dict(command=command, scan=SCAN, skin=SKIN, summary=summarise(records), table=table(records),
               records=records, cpu_seconds=time.process_time() - t0,
               wall_seconds=time.perf_counter() - w0)  # fmt: skip
    print(out["table"], file=sys.stderr)
    emit(out, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
