"""How far continuum fits of discrete packings are off (issue 28, part 1): the bias of each fitted parameter over
its reported error, on the project's own grain network (fabricfit.validation.network), configuration by
configuration, without Monte Carlo.

For each configuration the network is solved once (``net.layer`` + ``net.solve``; a disordered ensemble: each
realisation, seeded [SEED, k], and the per-site mean) and cut into the example data's sensors, the per-grain Love
sigma_yy of each grain row (``net.row_profiles``) at |x| <= 40 d (80 d for h > 45 d), at the rows of three depth
sets (fractions of the base row's index, at least row 2): ``shallow`` 0.1-0.4 h, ``deep`` 0.5-0.85 h, ``spread``
0.1-0.8 h. The errors are those of scripts/make_example_data.py, sigma = sqrt((0.03 s)^2 + 2e-4^2) (plus the
ensemble's standard error for a disordered mean). The **noise-free** profile is fitted with these errors
(``ff.fit(data, "orthotropic", consistency=True)``, a Layer of the network's thickness, base and force angle,
sensor_width = the in-row spacing): the estimator's expected value, so (fit - truth)/error is the bias in sigma
units, the truth the contacts' fabric (``net.fabric``: kb1/kb0, kb3/kb0, r) and a force scale of 1. The fit's
chi^2 is the misfit a noisy experiment adds to its expected chi^2 ~ dof (a noncentrality): the power of the chi^2
test (p < 0.01) and of the leave-one-depth-out check (each depth's noise-free statistic T_g is its noncentrality;
power of the best depth at the check's Bonferroni level: a lower bound) at 3 % noise follow with scipy.stats.ncx2.
A few seeds with noise for three configurations confirm it (their bias/sigma scatter about the noise-free one).

Grid: lattices ``square45`` (45 deg square), ``triangular`` (isotropic), ``aniso`` (triangular, in-row bonds 2.5x
stiffer: kb1 1/3, kb3 1/12 at any r), x rows 15/30/60/100 (base row included), x bases no-slip/frictionless, x r =
k_perp/k_par 0.05/0.5/0.9 (at r = 1 every kb moment, weighted by k_par - k_perp, vanishes: kb1/kb0 and kb3/kb0 are
undefined); at r = 0.5 and 15/30/60 rows also the base row's rotation switched (no-slip with free base rotations,
frictionless with held ones; the generator's defaults are held on no-slip, free on frictionless) and an oblique
force (0.25 rad, no-slip only: on a frictionless wall only the one pinned grain resists it); and a disordered
triangular ensemble (4 realisations; 2 % bonds removed, stiffness +-25 %, jitter 0.1 d) at 15/30 rows, both bases. A
bipartite lattice (square45) with free base rotations has a gear mode: one base grain's rotation is pinned (a gauge,
as scripts/make_example_data.py does; its reaction torque is checked to be zero).

Run: python benchmarks/discrete_study.py [--smoke] [--json FILE] [--figure PNG]
     (full grid ~25 min of CPU on this machine; --smoke: one configuration, one depth set, ~1.5 min cold)
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import sys
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

NOISE, FLOOR, SEED = 0.03, 2e-4, 20280
PARAMS = ("kb1", "kb3", "r", "force_scale")
DEPTH_SETS = {"shallow": (0.1, 0.2, 0.3, 0.4), "deep": (0.5, 0.6, 0.7, 0.85), "spread": (0.1, 0.3, 0.55, 0.8)}
DISORDER = dict(remove=0.02, stiffness=0.25, jitter=0.1)
H_EDGES, H_BINS = (15.0, 30.0, 60.0), ("< 15", "15–30", "30–60", "≥ 60")  # h / grain diameter
ALPHA = 0.01  # the chi^2 test's level, and the consistency check's (fabricfit.inverse.consistency.DEFAULT_ALPHA)


@dataclasses.dataclass(frozen=True)
class Config:
    lattice: str  # square45 | triangular | aniso
    rows: int  # grain rows, the base row included
    base: str = "no-slip"
    r: float = 0.5
    rotation: str = "default"  # default | switched (the base row's rotation: see the module docstring)
    angle: float = 0.0
    disordered: bool = False

    @property
    def base_rotation(self) -> str:
        held = (self.base == "no-slip") == (self.rotation == "default")
        return "held" if held else "free"


def grid(smoke: bool) -> list[Config]:
    if smoke:
        return [Config("square45", 60, r=0.2)]  # one layer fit to compile (~1 min cold, most of the smoke run)
    out = [
        Config(lat, rows, base, r)
        for lat in ("square45", "triangular", "aniso")
        for rows in (15, 30, 60, 100)
        for base in ("no-slip", "frictionless")
        for r in (0.05, 0.5, 0.9)
    ]
    for lat in ("square45", "triangular", "aniso"):
        for rows in (15, 30, 60):
            out += [Config(lat, rows, base, 0.5, rotation="switched") for base in ("no-slip", "frictionless")]
            out.append(Config(lat, rows, "no-slip", 0.5, angle=0.25))
    out += [
        Config("triangular", rows, base, disordered=True) for rows in (15, 30) for base in ("no-slip", "frictionless")
    ]
    return out


def lattice_of(name, r):
    import fabricfit.validation.network as net

    if name == "square45":
        return net.square(math.pi / 4, r=r)
    if name == "triangular":
        return net.triangular(0.0, r=r)
    if name == "aniso":  # in-row bonds (1, 0) 2.5x stiffer than the inclined ones (issue 28's packing)
        return net.Lattice((1.0, 0.0), (0.5, math.sqrt(3) / 2), ((1, 0, 2.5, 2.5 * r), (0, 1, 1.0, r), (-1, 1, 1.0, r)),
                           name="triangular, in-row bonds 2.5x")  # fmt: skip
    raise ValueError(name)


def solved(c: Config, seed):
    """The packing of ``c`` (realisation ``seed``) and its response, the base row's rotation set as asked."""
    import fabricfit.validation.network as net

    lat = lattice_of(c.lattice, c.r)
    sy = lat.cell_area / lat.row_period()[2]
    h = (c.rows - 1) * sy
    width = max(160.0, 4 * h + 40.0)
    dis = net.Disorder(**DISORDER) if c.disordered else net.Disorder()
    p = net.layer(lat, width, h + 1e-6, base=c.base, disorder=dis, seed=seed)
    base_row = p.row == p.row.max()
    fixed = p.fixed.copy()
    fixed[base_row, 2] = c.base_rotation == "held"
    pin = None
    for attempt in range(2):
        q = dataclasses.replace(p, fixed=fixed)
        try:
            res = net.solve(q, force=1.0, angle=c.angle)
            break
        except net.ZeroModeError:  # the gear mode of a bipartite lattice: pin one base grain's rotation (a gauge)
            if attempt:
                raise
            pin = int(np.flatnonzero(base_row)[np.argmin(np.abs(p.site[base_row, 0]))])
            fixed[pin, 2] = True
    if pin is not None:
        assert abs(res.reaction[pin, 2]) < 1e-9, res.reaction[pin, 2]
    return q, res, pin is not None


def measure(c: Config):
    """Solved realisations -> (rows: list of (depth, x, mean sigma_yy, ensemble variance / R), fabric, info)."""
    import fabricfit as ff
    import fabricfit.validation.network as net

    runs = [solved(c, [SEED, k] if c.disordered else None) for k in range(4 if c.disordered else 1)]
    profs = [net.row_profiles(q, res) for q, res, _ in runs]
    R = len(runs)
    rows = []
    for k in range(len(profs[0])):
        vals = np.array([pr[k].sigma_yy for pr in profs])
        var = vals.var(0, ddof=1) / R if R > 1 else np.zeros(vals.shape[1])
        rows.append((profs[0][k].depth, profs[0][k].x, vals.mean(0), var))
    cs = [net.contacts(q) for q, _, _ in runs]
    pooled = {k: np.concatenate([x[k] for x in cs]) for k in ("angles", "k_par", "k_perp", "lengths")}
    pooled["area"] = float(sum(x["area"] for x in cs))
    p = runs[0][0]
    info = dict(thickness=float(p.info["thickness"]), row_spacing=float(p.row_spacing), in_row=float(p.row_step),
                grains=int(p.n_grains), width=float(p.info["width"]), gear_pinned=runs[0][2])  # fmt: skip
    return rows, ff.Fabric.from_contacts(**pooled), info


def dataset(c, rows, info, fractions, noise_rng=None):
    """The Profiles of one depth set (noise-free unless ``noise_rng``), and its depths."""
    import fabricfit as ff

    K = len(rows)  # row K is the base (not in the profiles)
    ks = sorted({max(2, int(round(f * K))) for f in fractions})
    xmax = 40.0 if info["thickness"] <= 45 else 80.0
    D, X, S, E = [], [], [], []
    for k in ks:
        depth, x, s, var = rows[k]
        sel = np.abs(x) <= xmax + 1e-9
        err = np.sqrt((NOISE * s[sel]) ** 2 + FLOOR**2 + var[sel])
        obs = s[sel] if noise_rng is None else s[sel] + np.sqrt(err**2 - var[sel]) * noise_rng.standard_normal(err.size)
        D += [depth] * int(sel.sum())
        X, S, E = X + list(x[sel]), S + list(obs), E + list(err)
    scene = ff.Layer(thickness=info["thickness"], base=c.base, angle=c.angle, sensor_width=info["in_row"])
    data = ff.Profiles(np.array(D), np.array(X), np.array(S), np.array(E), scene, grain_diameter=1.0)
    return data, [float(rows[k][0]) for k in ks]


def powers(fit_chi2, dof, cons):
    """Probability that a noisy experiment (3 % noise) is flagged: by chi^2 at ALPHA, and by the consistency
    check (its best depth alone, at the check's Bonferroni level: a lower bound)."""
    from scipy.stats import chi2, ncx2

    p_chi2 = float(ncx2.sf(chi2.isf(ALPHA, dof), dof, max(fit_chi2, 1e-12)))
    G = len(cons["statistic"])
    p_cons = max([float(ncx2.sf(chi2.isf(ALPHA / G, k), k, max(T, 1e-12))) if k else 0.0
                  for T, k in zip(cons["statistic"], cons.get("dof", []))], default=0.0)  # fmt: skip
    return p_chi2, p_cons


def fit_record(data, truth):
    """One orthotropic fit, consistency on: per parameter fit, error, truth, bias/sigma; chi^2, dof, checks."""
    import fabricfit as ff

    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        r = ff.fit(data, "orthotropic", consistency=True)
    cmp = r.compare(truth)
    cmp["force_scale"] = (1.0, r.values["force_scale"], r.errors["force_scale"])
    out = dict(status=r.status, chi2=float(r.chi2), dof=int(r.dof), at_boundary=bool(r.at_boundary), params={})
    for name in PARAMS:
        known, fitted, err = (float(v) for v in cmp[name])
        ok = math.isfinite(err) and err > 0
        out["params"][name] = dict(fit=fitted, error=err if ok else None, truth=known,
                                   bias_over_sigma=(fitted - known) / err if ok else None)  # fmt: skip
    c = r.consistency if "p_bonferroni" in r.consistency else None  # None: the check did not run (a failed fit)
    out.update(consistency_p=c and float(c["p_bonferroni"]), consistent=c and bool(c["consistent"]),
               worst_depth=c and c["worst"])  # fmt: skip
    out["flag_power_chi2"], out["flag_power_consistency"] = powers(out["chi2"], out["dof"], c or {"statistic": []})
    return out


def study(c: Config, sets=DEPTH_SETS):
    t = time.process_time()
    rows, truth, info = measure(c)
    rec = dict(config=dataclasses.asdict(c), base_rotation=c.base_rotation, **info,
               truth={k: float(v) for k, v in zip(("kb1", "kb3", "r"), (truth.kb1 / truth.kb0, truth.kb3 / truth.kb0,
                                                                         truth.k0 / (truth.k0 + truth.kb0)))},
               fits={})  # fmt: skip
    for name, fr in sets.items():
        data, depths = dataset(c, rows, info, fr)
        f = fit_record(data, truth)
        f["depths"] = depths
        rec["fits"][name] = f
    rec["cpu_seconds"] = time.process_time() - t
    return rec, (rows, truth, info)


def noisy(c, measured, n_seeds, depth_set="spread"):
    """bias/sigma of ``n_seeds`` fits of noisy data (seeds [SEED, 2000 + s]) against the noise-free fit's."""
    rows, truth, info = measured
    out = {p: [] for p in PARAMS}
    for s in range(n_seeds):
        data, _ = dataset(c, rows, info, DEPTH_SETS[depth_set], np.random.default_rng([SEED, 2000 + s]))
        f = fit_record(data, truth)
        for p in PARAMS:
            out[p].append(f["params"][p]["bias_over_sigma"])
    return out


# ----------------------------------------------------------------------------- summary
def _groups(records):
    """(record, depth set, fit) for every fit."""
    return [(rec, name, f) for rec in records for name, f in rec["fits"].items()]


def _stats(vals):
    v = np.array([x for x in vals if x is not None], dtype=float)
    if v.size == 0:
        return dict(n=0)
    a = np.abs(v)
    return dict(n=int(v.size), mean=float(v.mean()), median_abs=float(np.median(a)), max_abs=float(a.max()),
                over_1=float(np.mean(a > 1)), over_3=float(np.mean(a > 3)))  # fmt: skip


def summarise(records):
    fits = _groups(records)
    keys = {
        "rows": lambda rec, d: rec["config"]["rows"],
        "h_over_grain": lambda rec, d: H_BINS[int(np.searchsorted(H_EDGES, rec["thickness"]))],
        "base": lambda rec, d: rec["config"]["base"],
        "lattice": lambda rec, d: rec["config"]["lattice"] + (" (disordered)" if rec["config"]["disordered"] else ""),
        "depth_set": lambda rec, d: d,
        "r": lambda rec, d: rec["config"]["r"],
        "base_rotation": lambda rec, d: rec["base_rotation"],
        "angle": lambda rec, d: rec["config"]["angle"],
    }
    out = {"fits": len(fits), "by": {}}
    for key, fn in keys.items():
        order = lambda s: H_BINS.index(s) if key == "h_over_grain" else ((len(s), s) if key == "rows" else s)  # noqa: E731
        labels = sorted({str(fn(rec, d)) for rec, d, _ in fits}, key=order)
        out["by"][key] = {
            lab: {p: _stats([f["params"][p]["bias_over_sigma"] for rec, d, f in fits if str(fn(rec, d)) == lab])
                  for p in PARAMS}
            for lab in labels
        }  # fmt: skip
    out["overall"] = {}
    for p in PARAMS:
        b = [(f["params"][p]["bias_over_sigma"], f) for _, _, f in fits]
        undetermined = sum(v is None for v, _ in b)
        b = [(abs(v), f) for v, f in b if v is not None]
        row = dict(_stats([v for v, _ in b]), undetermined=undetermined)
        for cut in (1, 3):
            sel = [f for v, f in b if v > cut]
            row[f"over_{cut}_count"] = len(sel)
            row[f"over_{cut}_flagged_chi2"] = sum(f["flag_power_chi2"] >= 0.5 for f in sel)
            row[f"over_{cut}_flagged_consistency"] = sum(f["flag_power_consistency"] >= 0.5 for f in sel)
            row[f"over_{cut}_flagged_noise_free_check"] = sum(f["consistent"] is False for f in sel)
            row[f"over_{cut}_flagged_either"] = sum(max(f["flag_power_chi2"], f["flag_power_consistency"]) >= 0.5
                                                    for f in sel)  # fmt: skip
            row[f"over_{cut}_mean_power_either"] = (
                float(np.mean([max(f["flag_power_chi2"], f["flag_power_consistency"]) for f in sel])) if sel else None
            )
        out["overall"][p] = row
    worst = [max(abs(f["params"][p]["bias_over_sigma"] or 0.0) for p in PARAMS) for _, _, f in fits]
    out["any_parameter"] = dict(over_1=float(np.mean(np.array(worst) > 1)), over_3=float(np.mean(np.array(worst) > 3)))
    flag = [max(f["flag_power_chi2"], f["flag_power_consistency"]) >= 0.5 for _, _, f in fits]
    out["flagged_fraction_all_fits"] = float(np.mean(flag))
    return out


def figure(out, path):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 3, figsize=(12, 3.8), sharex=True)
    marks = {"square45": "o", "triangular": "^", "aniso": "s"}
    colours = {"no-slip": "C0", "frictionless": "C3"}
    for ax, p in zip(axes, ("kb1", "kb3", "r")):
        for rec in out["records"]:
            c = rec["config"]
            if c["rotation"] != "default" or c["angle"] != 0 or c["disordered"]:
                continue
            v = rec["fits"]["spread"]["params"][p]["bias_over_sigma"]
            if v is not None:
                jitter = 1 + 0.04 * (c["r"] - 0.5)
                ax.scatter(rec["thickness"] * jitter, v, marker=marks[c["lattice"]], c=colours[c["base"]], s=18,
                           alpha=0.7, linewidths=0)  # fmt: skip
        for y in (-3, -1, 1, 3):
            ax.axhline(y, color="0.7", lw=0.8, ls="--" if abs(y) == 3 else ":")
        ax.set_xscale("log")
        ax.set_title({"kb1": "κ̄1", "kb3": "κ̄3", "r": "r"}[p])
        ax.set_xlabel("h / grain diameter")
    axes[0].set_ylabel("(fit − contacts) / error")
    handles = [plt.Line2D([], [], ls="", marker=m, color="0.3", label=k) for k, m in marks.items()]
    handles += [plt.Line2D([], [], ls="", marker="o", color=v, label=k) for k, v in colours.items()]
    axes[2].legend(handles=handles, fontsize=7, loc="best")
    fig.suptitle("Noise-free network profiles (depths 0.1–0.8 h, 3 % errors), every r: the bias in σ units", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--smoke", action="store_true", help="one configuration, one depth set")
    ap.add_argument("--json", default=None)
    ap.add_argument("--figure", default=None, help="bias/sigma against h/grain, by base (PNG)")
    ap.add_argument("--resummarise", action="store_true", help="recompute the summary (and figure) of --json only")
    a = ap.parse_args(argv)
    if a.resummarise:
        out = json.load(open(a.json))
        out["summary"] = summarise(out["records"])
        if a.figure:
            figure(out, a.figure)
        emit(out, a.json)
        return 0
    t0, w0 = time.process_time(), time.perf_counter()
    records, confirm = [], []
    sets = {"spread": DEPTH_SETS["spread"]} if a.smoke else DEPTH_SETS
    checks = {Config("aniso", 30), Config("square45", 60, r=0.2), Config("triangular", 30)}
    for c in grid(a.smoke):
        rec, measured = study(c, sets)
        records.append(rec)
        f = rec["fits"]["spread"]
        print(f"{c}: {rec['cpu_seconds']:.1f} s; " + ", ".join(f"{p} {f['params'][p]['bias_over_sigma'] or 0:+.2f}"
              for p in PARAMS) + f"; chi2 {f['chi2']:.3g}/{f['dof']}, p {f['consistency_p']:.2g}",
              file=sys.stderr, flush=True)  # fmt: skip
        if c in checks or (a.smoke and not confirm):
            seeds = 2 if a.smoke else 12
            confirm.append(dict(config=dataclasses.asdict(c), depth_set="spread", seeds=seeds,
                                noise_free={p: f["params"][p]["bias_over_sigma"] for p in PARAMS},
                                noisy=noisy(c, measured, seeds)))  # fmt: skip
    for row in confirm:
        ok = {p: [x for x in v if x is not None] for p, v in row["noisy"].items()}  # None: a failed fit
        row["noisy_mean"] = {p: float(np.mean(v)) if len(v) > 1 else None for p, v in ok.items()}
        row["noisy_sd"] = {p: float(np.std(v, ddof=1)) if len(v) > 1 else None for p, v in ok.items()}
    command = (
        "python benchmarks/discrete_study.py"
        + (" --smoke" if a.smoke else "")
        + (f" --json {a.json}" if a.json else "")
    )
    out = dict(command=command, noise=dict(relative=NOISE, floor=FLOOR), depth_sets=sets, disorder=DISORDER,
               alpha=ALPHA, summary=summarise(records), noisy_confirmation=confirm, records=records,
               cpu_seconds=time.process_time() - t0, wall_seconds=time.perf_counter() - w0)  # fmt: skip
    if a.figure:
        figure(out, a.figure)
    emit(out, a.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
