"""A real DEM engine end to end (issue 27 item 7): LAMMPS packings under a point load, their incremental sigma_yy
profiles and contact fabric, and continuum fits set against the contacts' moments.

1. ``scripts/lammps_point_load.py`` for each seed (``--seeds``; 3000 grains, ``--small``: 400) into ``--dir``
   (default a temporary folder; ``--reuse`` keeps a seed whose run.json is there for the same size and seed).
2. Each seed through the library: ``fabricfit.io.lammps`` (y up: read as depth), ``fabricfit.io.incremental``
   (loaded minus unloaded, contact by contact: gravity drops out), the contacts copied one box width to each side
   (the box is x-periodic: so the box kernel at every x of the period sees every branch segment), sigma_yy on the
   lines y = depth below the loaded grain's centre (``profiles_from_contacts``, box kernel one mean diameter wide,
   at every diameter across the period), divided by the seed's own load P; averaged over the seeds, errors the
   standard error of their mean (floored at a tenth of the depth's median, as ``profiles_from_contacts`` does).
   Depths from 3 diameters to 70 % of the layer thickness h; h = the loaded grain's centre (the model's surface
   and the profiles' origin) above the base's top (y = 0.5: the frozen row's centres at 0, diameter 1), mean
   over the seeds; ``surface_thickness`` is the script's surface (median over x-bins of width 2 of the highest
   grain top) above the base's top, for comparison.
3. The fabric of the unloaded contacts of every seed (``contact_fabric``; the dumps carry no stiffnesses, every
   contact has the same Hookean kn and kt: the geometric fabric with k_perp/k_par = kt/kn = 2/7) in an interior
   region: x in [1, W - 1], from 2.5 diameters above the base's centres to 3 below the lowest seed's surface.
4. ``fabricfit.fit``, orthotropic family and a force scale, with the leave-one-depth-out check: a layer on a
   no-slip base, r free and r held at the contacts' 2/7; the periodic cell itself (``Box`` of width W, load at its
   centre: for a vertical force and a mirror-symmetric fabric its frictionless walls are the periodic images), r
   free and held, and held at h -+ 1. Each set against the contacts' normalised moments (``FitResult.compare``;
   the difference in units of the fit's error). And no fit: the contacts' own fabric (its orthotropic part) in the
   layer and in the cell, a unit load. Validity: chi^2/dof (with errors from R seeds' spread a correct model gives
   about (R-1)/(R-3): the variances are estimated), chi^2 and bias by depth, the profiles' widths, the force each
   depth passes, the contacts at the Coulomb limit, those the load opened or made and how much it changed their
   normal forces, the coordination, and the load against the contact forces near it.

Run: python benchmarks/lammps_study.py [--seeds 1,...,8] [--small] [--dir DIR] [--reuse] [--json FILE]
     (default 8 seeds of 3000 grains: ~45 s of LAMMPS each on this machine, then ~1 min of analysis and fits;
     --small: 400 grains a seed, ~2 min in all)
"""

from __future__ import annotations

import argparse
import json
import math
import os
import subprocess
import sys
import tempfile
import time
import warnings

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
SCRIPT = os.path.join(ROOT, "scripts", "lammps_point_load.py")
LIMIT = 0.999  # |f_t| >= LIMIT mu |f_n|: at the Coulomb limit (sliding)


def simulate(seeds, folder, small, reuse):
    """Run the script per seed (or reuse its outputs): [(seed, directory, run.json, seconds, reused)]."""
    out = []
    for s in seeds:
        d = os.path.join(folder, f"{'small_' if small else ''}seed{s}")
        info_path = os.path.join(d, "run.json")
        want = 400 if small else 3000
        if reuse and os.path.exists(info_path):
            info = json.load(open(info_path))
            if info["seed"] == s and info["n_grains"] == want:
                out.append((s, d, info, info["wall_time_s"], True))
                continue
        t = time.perf_counter()
        cmd = [sys.executable, SCRIPT, "--out", d, "--seed", str(s)] + (["--small"] if small else [])
        run = subprocess.run(cmd, capture_output=True, text=True)
        if run.returncode != 0:
            sys.exit(f"seed {s}: {' '.join(cmd)} failed:\n{run.stdout[-1000:]}{run.stderr[-2000:]}")
        out.append((s, d, json.load(open(info_path)), time.perf_counter() - t, False))
        print(f"seed {s}: {run.stdout.strip()}", file=sys.stderr, flush=True)
    return out


def periodic(c, width):
    """``c`` on a grains table with two copies shifted by -+ ``width`` and their contacts (ids offset)."""
    from fabricfit.io import Contacts, Grains

    g, n = c.grains, c.grains.n
    off = int(g.id.max()) + 1
    tri = Grains(np.concatenate([g.id, g.id + off, g.id + 2 * off]), np.concatenate([g.x, g.x - width, g.x + width]),
                 np.tile(g.y, 3), np.tile(g.radius, 3), source=g.source)  # fmt: skip
    rows = lambda r: np.concatenate([r, r + n, r + 2 * n])  # noqa: E731
    return Contacts(tri, rows(c.i), rows(c.j), np.tile(c.force, (3, 1)), np.tile(c.branch, (3, 1)), source=c.source)


def contact_stats(d, info, g, unloaded, loaded, lid_row):
    """The Coulomb limit, the contacts the load opened or made, how much their normal forces changed, the
    coordination, the load against the contact forces near the loaded grain."""
    from fabricfit.io import lammps

    mu, out, normal = info["friction"], {}, {}
    for tag in ("unloaded", "loaded"):
        _, labels, rows = lammps.snapshots(os.path.join(d, f"pairs_{tag}.dump"), "ENTRIES")[-1]
        col = lambda k: rows[:, labels.index(f"c_pl[{k}]")]  # noqa: E731
        fn, ft = np.hypot(col(1), col(2)), np.hypot(col(3), col(4))
        ratio = ft / np.maximum(mu * fn, 1e-300)
        out[f"at_coulomb_limit_{tag}"] = float(np.mean(ratio >= LIMIT))
        out[f"above_0.9_of_limit_{tag}"] = float(np.mean(ratio >= 0.9))
        out[f"mean_mobilised_friction_{tag}"] = float(np.mean(ratio))
        ids = np.sort(rows[:, [labels.index("c_pp[1]"), labels.index("c_pp[2]")]].astype(np.int64), 1)
        normal[tag] = dict(zip(map(tuple, ids.tolist()), fn.tolist()))
    both = [k for k in normal["unloaded"] if k in normal["loaded"]]
    change = np.array([abs(normal["loaded"][k] - normal["unloaded"][k]) / normal["unloaded"][k] for k in both])
    out["max_relative_normal_force_change"] = float(change.max())
    out["normal_force_changed_over_10_percent"] = float(np.mean(change > 0.1))
    pairs = lambda c: set(zip(*np.sort(c.grains.id[np.stack([c.i, c.j])], 0).tolist()))  # noqa: E731
    ku, kl = pairs(unloaded), pairs(loaded)
    out["contacts"] = len(ku)
    out["opened_by_load"], out["made_by_load"] = len(ku - kl), len(kl - ku)
    mobile = g.id > info["n_base"]
    count = np.bincount(np.concatenate([unloaded.i, unloaded.j]), minlength=g.n)
    out["coordination"] = float(count[mobile].mean())
    out["rattlers"] = float(np.mean(count[mobile] == 0))
    P = -info["applied_force"][1]
    fu = np.hypot(*unloaded.force.T)
    mid = unloaded.contact_point() + 0.5 * unloaded.branch
    near = np.hypot(mid[:, 0] - g.x[lid_row], mid[:, 1] - g.y[lid_row]) < 3.0
    out["load_over_mean_contact_force"] = P / float(fu.mean())
    out["load_over_mean_contact_force_within_3d"] = P / float(fu[near].mean())
    out["load_over_grain_weight"] = P / (info["density_area"] * math.pi * g.radius[lid_row] ** 2)
    return out


def read_seed(seed, d, info):
    """One seed's grains, unloaded, loaded and incremental contacts (y = depth), and what the runs measured."""
    from fabricfit.io import incremental, lammps

    g = lammps.read_atoms(os.path.join(d, "atoms_unloaded.dump"), y_up=True)
    gl = lammps.read_atoms(os.path.join(d, "atoms_loaded.dump"), y_up=True)
    unloaded = lammps.read_pairs(os.path.join(d, "pairs_unloaded.dump"), g, y_up=True)
    loaded = lammps.read_pairs(os.path.join(d, "pairs_loaded.dump"), gl, y_up=True)
    lid = info["loaded_atom_id"]
    row = int(g.rows_of(np.array([lid]))[0])
    return dict(seed=seed, grains=g, unloaded=unloaded, inc=incremental(loaded, unloaded), lid=lid, row=row,
                width=float(info["box_x"][1] - info["box_x"][0]), P=-info["applied_force"][1],
                h=-g.y[row] - info["base_y"], surface=info["surface_y"] - info["base_y"],
                stats=contact_stats(d, info, g, unloaded, loaded, row))  # fmt: skip


def measure(seeds, depths, x):
    """sigma_yy / P per seed (periodic copies), their mean and its standard error; the force each depth passes."""
    from fabricfit.io import profiles_from_contacts
    from fabricfit.kernels import Kernel

    fields, balance, integral = [], [], []
    for s in seeds:
        p = profiles_from_contacts([periodic(s["inc"], s["width"])], s["lid"], depths, kernel=Kernel("box", 1.0),
                                   x=x)  # fmt: skip
        fields.append(p.values / p.load[1])
        passed = p.force_passed[0] / 3  # each contact three times (the copies): the force each depth passes
        balance.append(np.abs(passed - p.load[1]) / np.hypot(*p.load))
        integral.append(p.values.sum(1) * (x[1] - x[0]) / p.load[1])
    fields = np.stack(fields)
    R = fields.shape[0]
    err = fields.std(0, ddof=1) / math.sqrt(R)
    for k in range(err.shape[0]):
        err[k] = np.maximum(err[k], 0.1 * np.median(err[k][err[k] > 0]))
    return fields.mean(0), err, np.max(balance, 0), np.mean(integral, 0), fields


def measure_fabric(seeds, region):
    """The pooled fabric of the unloaded contacts and the normalised moments' spread over the seeds."""
    from fabricfit.io import contact_fabric

    cf = contact_fabric([s["unloaded"] for s in seeds], region, ratio=2.0 / 7.0)
    per = []
    for s in seeds:
        f = contact_fabric([s["unloaded"]], region, ratio=2.0 / 7.0).fabric
        per.append(
            [float(getattr(f, k) / f.kb0) for k in ("kb1", "kb2", "kb3", "kb4")] + [float(f.k0 / (f.k0 + f.kb0))]
        )
    per = np.array(per)
    names = ("kb1", "kb2", "kb3", "kb4", "r")
    f = cf.fabric
    mean = [float(getattr(f, k) / f.kb0) for k in names[:4]] + [float(f.k0 / (f.k0 + f.kb0))]
    err = per.std(0, ddof=1) / math.sqrt(len(seeds))
    return cf, {n: [m, e] for n, m, e in zip(names, mean, err)}


def width_of(x, v):
    """sqrt(sum x^2 v / sum v) per depth: the profile's half-width."""
    return np.sqrt(np.sum(x**2 * v, 1) / np.sum(v, 1))


def by_depth(data, model, out):
    """Chi^2 and bias per depth, the residual under the load, the profiles' widths and the load the model passes
    across the window."""
    depths, xs = np.unique(data.depth), np.unique(data.x)
    obs, err = data.sigma_yy.reshape(depths.size, -1), data.sigma_err.reshape(depths.size, -1)
    z = (obs - model) / err
    out["chi2_over_points"] = float(np.mean(z**2))
    out["by_depth"] = dict(chi2_per_point=np.mean(z**2, 1), mean_residual_over_error=np.mean(z, 1),
                           centre_residual_over_error=z[:, int(np.argmin(np.abs(xs)))],
                           model_width=width_of(xs, model),
                           model_force_over_data=model.sum(1) / obs.sum(1))  # fmt: skip
    return out


def fit_one(ff, data, scene, contacts, cfab, fixed=None, consistency=True):
    """One orthotropic fit and how it compares: moments against the contacts', chi^2 and bias by depth."""
    t = time.perf_counter()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        r = ff.fit(data.replace(scene=scene), "orthotropic", fixed=fixed, consistency=consistency)
    out = dict(status=r.status, chi2=r.chi2, dof=r.dof, reduced_chi2=r.reduced_chi2, seconds=time.perf_counter() - t,
               values={k: [r.values[k], r.errors[k]] for k in r.names}, at_boundary=r.at_boundary,
               warnings=[str(w.message)[:200] for w in caught if str(w.message) not in r.warnings]
               + [w[:200] for w in r.warnings])  # fmt: skip
    cmp = {}
    for name, (known, fitted, e) in r.compare(contacts.fabric).items():
        ce = cfab[name][1]
        ok = bool(np.isfinite(e) and e > 0)  # held (no error), or a failed fit (NaN)
        cmp[name] = dict(contacts=known, contacts_error=ce, fit=fitted, fit_error=e if ok else None,
                         held=name in (fixed or {}), pull_fit_error=(fitted - known) / e if ok else None,
                         pull_both=(fitted - known) / math.hypot(e, ce) if ok else None)  # fmt: skip
    out["compare"] = cmp
    if r.consistency:
        c = r.consistency
        out["consistency"] = dict(consistent=c["consistent"], p_bonferroni=c["p_bonferroni"], worst_depth=c["worst"],
                                  statistic=c["statistic"], dof=c["dof"])  # fmt: skip
    depths, xs = np.unique(data.depth), np.unique(data.x)
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        model = np.asarray(r.predict(xs, depths))
    out["warnings"] += [f"predict: {str(w.message)[:200]}" for w in caught]
    return by_depth(data, model, out)


def forward(ff, data, scene, fabric):
    """No fit: the contacts' orthotropic fabric (k2 = kb2 = kb4 = 0), a unit load: chi^2 and bias by depth."""
    f = fabric.scale(1.0 / float(fabric.kb0))
    f = ff.Fabric.with_ratio(float(f.k0 / (f.k0 + 1.0)), kb1=float(f.kb1), kb3=float(f.kb3))
    depths, xs = np.unique(data.depth), np.unique(data.x)
    return by_depth(data, np.asarray(ff.sigma_yy(f, scene, xs, depths)), {"parameters": 0})


def rounded(v, sig=4):
    """Floats to ``sig`` significant digits, recursively."""
    if isinstance(v, float) or isinstance(v, np.floating):
        v = float(v)
        return v if v == 0 or not math.isfinite(v) else float(f"{v:.{sig}g}")
    if isinstance(v, dict):
        return {k: rounded(u, sig) for k, u in v.items()}
    if isinstance(v, (list, tuple)):
        return [rounded(u, sig) for u in v]
    if isinstance(v, np.ndarray):
        return rounded(v.tolist(), sig)
    if isinstance(v, np.integer):
        return int(v)
    return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", default="1,2,3,4,5,6,7,8", help="comma-separated seeds (default 1..8)")
    ap.add_argument("--small", action="store_true", help="400 grains a seed (a quick run)")
    ap.add_argument("--dir", default=None, help="where the runs go (default: a temporary folder)")
    ap.add_argument("--reuse", action="store_true", help="keep a seed's outputs already in --dir")
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    seeds = [int(s) for s in args.seeds.split(",")]
    if len(seeds) < 2:
        sys.exit("--seeds: at least two (the errors are their spread)")
    t0 = time.perf_counter()
    with tempfile.TemporaryDirectory() as tmp:
        runs = simulate(seeds, args.dir or tmp, args.small, args.reuse)
        t1 = time.perf_counter()
        data = [read_seed(s, d, info) for s, d, info, _, _ in runs]
    import fabricfit as ff
    from fabricfit.io import Region

    W = data[0]["width"]
    h = float(np.mean([s["h"] for s in data]))
    depths = np.unique(np.round(np.geomspace(3.0, 0.7 * h, 8)))
    half = math.floor(W / 2 - 0.5)
    x = np.arange(-half, half + 1, dtype=float)
    values, errors, balance, integral, fields = measure(data, depths, x)
    top = min(info["surface_y"] for _, _, info, _, _ in runs)
    region = Region(1.0, W - 1.0, -(top - 3.0), -2.5)
    cf, cfab = measure_fabric(data, region)
    t2 = time.perf_counter()
    profiles = ff.Profiles.from_arrays(depths, x, values, errors, scene=ff.Layer(thickness=h), grain_diameter=1.0,
                                       name="lammps")  # fmt: skip
    layer = ff.Layer(thickness=h, base="no-slip", sensor_width=1.0)
    box = lambda hh: ff.Box(width=W, thickness=hh, base="no-slip", load_x=0.0, sensor_width=1.0)  # noqa: E731
    held = {"r": cfab["r"][0]}
    fits = {
        "layer": fit_one(ff, profiles, layer, cf, cfab),
        "layer_r_contacts": fit_one(ff, profiles, layer, cf, cfab, fixed=held),
        "box": fit_one(ff, profiles, box(h), cf, cfab),
        "box_r_contacts": fit_one(ff, profiles, box(h), cf, cfab, fixed=held),
        "box_r_contacts_h_minus_1": fit_one(ff, profiles, box(h - 1.0), cf, cfab, fixed=held, consistency=False),
        "box_r_contacts_h_plus_1": fit_one(ff, profiles, box(h + 1.0), cf, cfab, fixed=held, consistency=False),
    }
    contacts_fabric = {
        "layer": forward(ff, profiles, layer, cf.fabric),
        "box": forward(ff, profiles, box(h), cf.fabric),
    }
    t3 = time.perf_counter()
    R = len(data)
    agg = lambda k: np.max if k.startswith("max_") else np.mean  # noqa: E731  (a maximum over the seeds, or a mean)
    stats = {k: float(agg(k)([s["stats"][k] for s in data])) for k in data[0]["stats"]}
    info0 = runs[0][2]
    spread = np.std([width_of(x, f) for f in fields], 0, ddof=1)
    command = "python benchmarks/lammps_study.py" + (" --small" if args.small else "")
    command += (f" --seeds {args.seeds}" if args.seeds != "1,2,3,4,5,6,7,8" else "") + f" --json {args.json}"
    out = {
        "command": command,
        "grains": info0["n_grains"], "seeds": seeds, "box_width": W, "kt_over_kn": info0["kt_over_kn"],
        "friction": info0["friction"], "load_over_mean_contact_force_set": info0["applied_over_mean_contact_force"],
        "thickness": h, "thickness_spread": float(np.std([s["h"] for s in data], ddof=1)),
        "surface_thickness": float(np.mean([s["surface"] for s in data])),
        "expected_reduced_chi2_if_exact": (R - 1) / (R - 3) if R > 3 else None,
        "depths": depths, "positions": int(x.size),
        "per_seed": [{"seed": s["seed"], "load": s["P"], "thickness": s["h"], "loaded_grain": s["lid"]} for s in data],
        "profiles": {"force_passed_error_max": balance, "integral_over_load": integral,
                     "data_width": width_of(x, values), "seed_width_spread": spread, "peak": values.max(1),
                     "median_error_over_peak": np.median(errors, 1) / values.max(1)},
        "load_angle_max": float(max(abs(math.atan2(*_load(s))) for s in data)),
        "fabric": {"region": [region.x0, region.x1, region.y0, region.y1], "contacts": cf.n_contacts,
                   "normalised": cfab, "assumes": cf.assumes},
        "contacts": stats, "fits": fits, "contacts_fabric_unfitted": contacts_fabric,
        "seconds": {"lammps_per_seed": [r[3] for r in runs], "reused": [r[4] for r in runs],
                    "simulate": t1 - t0, "read_profiles_fabric": t2 - t1, "fits": t3 - t2, "total": t3 - t0},
    }  # fmt: skip
    out = rounded(out)
    report(out)
    emit(out, args.json)
    return 0


def _load(s):
    """The load on the seed's loaded grain, (F_x, F_y) from its incremental contacts (y down)."""
    from fabricfit.io.coarse import applied_force

    return applied_force(s["inc"], int(s["inc"].grains.rows_of(np.array([s["lid"]]))[0]))


def report(out):
    """A short text report on stderr (the JSON goes to stdout)."""
    p = lambda *a: print(*a, file=sys.stderr)  # noqa: E731
    p(f"{len(out['seeds'])} seeds of {out['grains']} grains, box {out['box_width']:g} wide, h = "
      f"{out['thickness']:.4g} +- {out['thickness_spread']:.2g} (surface: {out['surface_thickness']:.4g}); depths "
      f"{out['depths']}")  # fmt: skip
    pr = out["profiles"]
    p(f"force passed: worst {max(pr['force_passed_error_max']):.1e} of P; integral/P {pr['integral_over_load']}")
    c = out["contacts"]
    p(f"contacts: z = {c['coordination']:.3g}, at the Coulomb limit {c['at_coulomb_limit_unloaded']:.3g} / "
      f"{c['at_coulomb_limit_loaded']:.3g}, opened {c['opened_by_load']:.3g}, made {c['made_by_load']:.3g}; load / "
      f"mean contact force within 3 d {c['load_over_mean_contact_force_within_3d']:.3g}")  # fmt: skip
    p("contacts' fabric: " + ", ".join(f"{k} {v[0]:.4g} +- {v[1]:.2g}" for k, v in out["fabric"]["normalised"].items()))
    for name, f in out["fits"].items():
        cmp = "; ".join(f"{k} {v['fit']:.4g} +- {v['fit_error']:.2g} ({v['pull_fit_error']:+.3g} sigma)"
                        if v["pull_fit_error"] is not None else f"{k} {v['fit']:.4g} {'held' if v['held'] else '?'}"
                        for k, v in f["compare"].items())  # fmt: skip
        cons = f", consistency p {f['consistency']['p_bonferroni']:.2g}" if "consistency" in f else ""
        p(f"{name}: {f['status']}, chi2/dof {f['reduced_chi2']:.3g} (dof {f['dof']}){cons}; {cmp}")
    for name, f in out["contacts_fabric_unfitted"].items():
        p(f"contacts' fabric in the {name}, no fit: chi2/points {f['chi2_over_points']:.3g}; by depth "
          f"{f['by_depth']['chi2_per_point']}")  # fmt: skip


if __name__ == "__main__":
    sys.exit(main())
