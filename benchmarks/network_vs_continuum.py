"""Continuum theory vs the discrete grain network (issue 4, items 3 and 4).

    python benchmarks/network_vs_continuum.py [--json FILE] [--quick]

Prints four tables:
  A. homogenisation: max relative error |M_network - stiffness(from_contacts)| / |M| over Bravais
     lattices and r (rotations relaxed), the frozen-rotation negative control, and for disordered
     periodic cells the relaxed network vs the affine theory (a physics result, not a failure);
  B. ordered layers (45 deg square at r = 0.3 and 0.1, triangular at r = 0.5; 300 d wide, ~60 d
     thick, free sides, no-slip base): per-row relative L2 error and max error / peak of the per-grain
     sigma_yy against the continuum Layer of the network's own fabric (cell-width sensor), by depth,
     plus the best-fit surface depth shift and the errors after it; width / periodic checks;
  C. disorder: ensemble averages over realisations and a 3-grain window, merging of the double peak
     (dip ratio sigma(0)/max), and the grain-scale fluctuations;
Numbers are float64 on the CPU; run time a few minutes on 2 cores (--quick: smaller, ~1 min).
"""

from __future__ import annotations

import argparse
import json
import math
import time

import numpy as np

import fabricfit as ff
import fabricfit.validation.network as net


def rel(a, b):
    return float(np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b)))


lattices = net.reference_lattices


def part_a(quick):
    out = {"relaxed_max_rel_error": 0.0, "frozen": {}, "disordered": []}
    for r in (0.05, 0.3, 2 / 3, 0.9):
        for lat in lattices(r):
            cell = net.unit_cell(lat)
            m = np.asarray(ff.stiffness(net.fabric(cell)))
            out["relaxed_max_rel_error"] = max(out["relaxed_max_rel_error"], rel(net.effective_stiffness(cell), m))
            if r == 0.3:
                out["frozen"][lat.name] = rel(net.effective_stiffness(cell, relax="none"), m)
    print("A. homogenisation (unit cells; Frobenius relative error of the 3x3 M)")
    print(
        "   rotations relaxed, 10 lattices x r in (0.05, 0.3, 2/3, 0.9): "
        f"max rel error {out['relaxed_max_rel_error']:.2e}"
    )
    print("   frozen rotations (negative control), r = 0.3:")
    for k, v in out["frozen"].items():
        print(f"     {k:28s} {v:.2e}")
    n = 12 if quick else 24
    print(
        f"   disordered periodic cells ({n}x{n} 45 deg square, r = 0.2; "
        "Disorder(remove=0.05 s, stiffness=0.5 s, jitter=0.4 s)):"
    )
    print("     s     relax=none  rotations   all      tr(M_all)/tr(M_th)  shape diff (M/trM)")
    for s in (0.25, 0.5, 1.0):
        d = net.Disorder(remove=0.05 * s, stiffness=0.5 * s, jitter=0.4 * s)
        row = {"s": s}
        errs = {k: [] for k in ("none", "rotations", "all", "trace", "shape")}
        for seed in range(2):
            pc = net.periodic_cell(net.square(math.pi / 4, 0.2), n, n, d, seed=seed)
            m = np.asarray(ff.stiffness(net.fabric(pc)))
            for relax in ("none", "rotations", "all"):
                mn = net.effective_stiffness(pc, relax)
                errs[relax].append(rel(mn, m))
            errs["trace"].append(np.trace(mn) / np.trace(m))
            errs["shape"].append(rel(mn / np.trace(mn), m / np.trace(m)))
        row.update({k: float(np.mean(v)) for k, v in errs.items()})
        out["disordered"].append(row)
        print(
            f"     {s:4.2f}  {row['none']:.2e}    {row['rotations']:.2e}   {row['all']:.2e}  {row['trace']:.3f}"
            f"              {row['shape']:.2e}"
        )
    return out


def best_shift(p, rows, shifts, xmax):
    """Depth shift of the continuum (added to the row depths) minimising the summed squared errors."""
    best = None
    for d in shifts:
        out = net.continuum_rows(p, rows, sensor_width=p.row_step, xmax=xmax, depth_shift=d)
        e = [rel(a, c) for _, a, c in out]
        if best is None or sum(v * v for v in e) < sum(v * v for v in best[1]):
            best = (float(d), e)
    return best


def part_b(quick):
    width, thick, xmax = (120.0, 30.0, 40.0) if quick else (300.0, 60.0, 100.0)
    depths = (2.0, 5.0, 10.0, 20.0) if quick else (2.0, 5.0, 10.0, 20.0, 30.0, 40.0, 50.0)
    cases = [
        ("square45 r=0.3", net.square(math.pi / 4, 0.3)),
        ("square45 r=0.1", net.square(math.pi / 4, 0.1)),
        ("triangular r=0.5", net.triangular(0.0, 0.5)),
    ]
    out = {"width": width, "thickness": thick, "xmax": xmax, "cases": {}}
    print(f"\nB. ordered layers: {width:g} d wide, thickness ~{thick:g} d, free sides, no-slip base, unit force;")
    print(
        f"   per-grain sigma_yy rows vs fabricfit.sigma_yy (own fabric, sensor_width = in-row spacing), |x| <= {xmax:g}"
    )
    for name, lat in cases:
        t = time.time()
        p = net.layer(lat, width, thick)
        res = net.solve(p)
        prof = net.row_profiles(p, res)
        ks = [int(round(d / p.row_spacing)) for d in depths]
        rows = [prof[k] for k in ks]
        cmp_ = net.continuum_rows(p, rows, sensor_width=p.row_step, xmax=xmax)
        pt = net.continuum_rows(p, rows, sensor_width=None, xmax=xmax)
        deep = [pr for pr in rows if pr.depth >= 9.5]
        shift, e_shift = best_shift(p, deep, np.arange(-0.2, 0.61, 0.05), xmax)
        case = {
            "grains": p.n_grains,
            "rows": p.info["n_rows"],
            "thickness": p.info["thickness"],
            "depth": [],
            "l2": [],
            "max_over_peak": [],
            "l2_point_sensor": [],
            "shift": shift,
            "l2_after_shift": e_shift,
            "fabric": {k: float(np.asarray(getattr(net.fabric(p), k))) for k in ff.fabric.FIELDS},
        }
        print(
            f"   {name}: {p.n_grains} grains, {p.info['n_rows']} rows, "
            f"h = {p.info['thickness']:.2f} ({time.time() - t:.0f} s)"
        )
        print("     depth   relL2     max/peak   relL2(point sensor)")
        for pr, (x, a, c), (_, a2, c2) in zip(rows, cmp_, pt):
            case["depth"].append(float(pr.depth))
            case["l2"].append(rel(a, c))
            case["max_over_peak"].append(float(np.max(np.abs(a - c)) / np.max(c)))
            case["l2_point_sensor"].append(rel(a2, c2))
            print(
                f"     {pr.depth:6.2f}  {case['l2'][-1]:.2e}  {case['max_over_peak'][-1]:.2e}  "
                f"{case['l2_point_sensor'][-1]:.2e}"
            )
        print(
            f"     best continuum depth shift (rows >= 10 d): {shift:+.2f} d -> relL2 "
            + ", ".join(f"{v:.1e}" for v in e_shift)
        )
        out["cases"][name] = case
    # width / periodicity: does the finite width matter?
    lat = net.triangular(0.0, 0.5)
    checks = {}
    ref = None
    for w, per in ((width, False), (width, True), (2 * width, False)):
        p = net.layer(lat, w, thick, periodic=per)
        prof = net.row_profiles(p, net.solve(p))
        k = int(round((thick / 2) / p.row_spacing))
        x, s = prof[k].x, prof[k].sigma_yy
        sel = np.abs(x) <= xmax
        if ref is None:
            ref = (x[sel], s[sel])
        else:
            checks[f"width {w:g} periodic={per}"] = rel(ref[1], np.interp(ref[0], x[sel], s[sel]))
    out["width_checks"] = checks
    print(
        f"   width/periodicity (triangular, depth ~{thick / 2:g}): relL2 change vs {width:g} free: "
        + ", ".join(f"{k}: {v:.1e}" for k, v in checks.items())
    )
    return out


def fabric_for_stiffness(m):
    """A fabric with stiffness(F) = m exactly, taking mu_Q isotropic (k1 = k2 = 0): with t2 = kb2/2,
    t4 = kb4, t5 = k0/2, t3 = kb3 - kb0/4 the closed form of M inverts uniquely. Used to feed the
    relaxed (non-affine) network stiffness to the continuum solver as an effective medium."""
    m11, m22, m12, m33, m13, m23 = m[0, 0], m[1, 1], m[0, 1], m[2, 2], m[0, 2], m[1, 2]
    k0 = 2 * (m33 - m12)
    kb0 = (m11 + m22) / 2 + m12 - k0
    t2, t4 = (m13 + m23) / 2, (m13 - m23) / 2
    return ff.Fabric(*[np.float64(v) for v in (k0, 0.0, 0.0, kb0, (m11 - m22) / 2, 2 * t2, kb0 / 4 - m12, t4)])


def part_c(quick):
    width, thick = (80.0, 30.0) if quick else (200.0, 40.0)
    n_real = 4 if quick else 16
    levels = (0.0, 0.5, 1.0) if quick else (0.0, 0.25, 0.5, 0.75, 1.0)
    depths = (10.0, 20.0, 30.0) if not quick else (10.0, 20.0)
    r = 0.1
    lat = net.square(math.pi / 4, r)
    window = 5
    ncell = 12 if quick else 24
    out = {
        "lattice": f"square45 r={r}",
        "width": width,
        "thickness": thick,
        "realisations": n_real,
        "window_grains": window,
        "mirror_averaged": True,
        "levels": [],
    }
    print(
        f"\nC. disorder: 45 deg square r = {r}, {width:g} d x {thick:g} d, "
        "Disorder(remove=0.05 s, stiffness=0.5 s, jitter=0.4 s);"
    )
    print(
        f"   ensemble mean over {n_real} seeded realisations, mirror-averaged (x, -x), "
        f"and a moving window of {window} grains "
        f"of the row ({window} x 1.414 d): {n_real * window * 2} grain values per point; "
        "the continuum curves get the same window."
    )
    print(
        "   cont/affine: Layer with the ensemble-mean fabric from contacts; "
        "cont/relaxed: Layer with an effective fabric whose M is"
    )
    print(f"   the fully relaxed M of {ncell}x{ncell} periodic cells with the same disorder (2 seeds).")
    print(
        "     s     depth  dip: net   affine  relaxed   |x_pk|: net  affine relaxed  "
        "relL2 vs: affine relaxed  fluct(1 grain)  kb3/kb0"
    )
    kern = np.ones(window) / window
    smooth = lambda v: np.convolve(v, kern, mode="same")
    for s in levels:
        d = net.Disorder(remove=0.05 * s, stiffness=0.5 * s, jitter=0.4 * s)
        acc, sq, fabs, skipped, used = None, None, [], 0, 0
        for seed in range(n_real):
            p = net.layer(lat, width, thick, disorder=d, seed=seed)
            try:
                res = net.solve(p)
            except net.ZeroModeError:
                skipped += 1
                continue
            prof = net.row_profiles(p, res)
            ks = [int(round(v / p.row_spacing)) for v in depths]
            rows = np.array([prof[k].sigma_yy for k in ks])  # same sites in every realisation
            rows = 0.5 * (rows + rows[:, ::-1])  # mirror average (rows are symmetric sets of sites)
            acc = rows if acc is None else acc + rows
            sq = rows**2 if sq is None else sq + rows**2
            fabs.append(np.asarray(net.fabric(p).to_array()))
            used += 1
        mean = acc / used
        var = np.maximum(sq / used - mean**2, 0.0)
        fab = ff.Fabric.from_array(np.mean(fabs, axis=0))
        m_rel = np.mean(
            [net.effective_stiffness(net.periodic_cell(lat, ncell, ncell, d, seed=100 + k), "all") for k in range(2)],
            axis=0,
        )
        fab_rel = fabric_for_stiffness(m_rel)
        sel_rows = [prof[k] for k in ks]
        cont = net.continuum_rows(p, sel_rows, fabric=fab, sensor_width=p.row_step)
        margin = float(ff.fabric.admissibility_margin(fab_rel))
        if margin >= -1e-9:
            cont_r = net.continuum_rows(p, sel_rows, fabric=fab_rel, sensor_width=p.row_step)
        else:  # the relaxed M is stable but no admissible fabric has it: the forward model refuses it
            cont_r = [(c[0], c[1], np.full_like(c[2], np.nan)) for c in cont]
        lev = {
            "s": s,
            "disorder": d.__dict__,
            "used": used,
            "skipped": skipped,
            "kb3_over_kb0": float(fab.kb3 / fab.kb0),
            "relaxed_fabric": {k: float(np.asarray(getattr(fab_rel, k))) for k in ff.fabric.FIELDS},
            "relaxed_admissibility_margin": margin,
            "relaxed_trace_ratio": float(np.trace(m_rel) / np.trace(np.asarray(ff.stiffness(fab)))),
            "rows": [],
        }
        for r_, k in enumerate(ks):
            x = prof[k].x
            mnet = smooth(mean[r_])
            ca, cr = smooth(cont[r_][2]), smooth(cont_r[r_][2])
            i0 = int(np.argmin(np.abs(x)))
            inner = slice(window, -window)
            central = np.abs(x) <= 0.5 * prof[k].depth
            row = {
                "depth": float(prof[k].depth),
                "dip_net": float(mnet[i0] / mnet.max()),
                "dip_affine": float(ca[i0] / ca.max()),
                "dip_relaxed": float(cr[i0] / np.max(cr)),
                "xpk_net": float(abs(x[np.argmax(mnet)])),
                "xpk_affine": float(abs(x[np.argmax(ca)])),
                "xpk_relaxed": float(abs(x[np.argmax(cr)])) if np.all(np.isfinite(cr)) else float("nan"),
                "l2_affine": rel(mnet[inner], ca[inner]),
                "l2_relaxed": rel(mnet[inner], cr[inner]),
                "fluct": float(np.sqrt(np.mean(var[r_][central])) / np.max(mean[r_])),
            }
            lev["rows"].append(row)
            print(
                f"     {s:4.2f}  {row['depth']:5.1f}  {row['dip_net']:.3f}   {row['dip_affine']:.3f}   "
                f"{row['dip_relaxed']:.3f}   "
                f"{row['xpk_net']:6.2f}   {row['xpk_affine']:6.2f} {row['xpk_relaxed']:6.2f}      "
                f"{row['l2_affine']:.3f}  {row['l2_relaxed']:.3f}"
                f"        {row['fluct']:.3f}         {lev['kb3_over_kb0']:+.3f}"
            )
        print(
            f"     relaxed/affine tr M = {lev['relaxed_trace_ratio']:.3f}; "
            "effective fabric of the relaxed M: kb3/kb0 = "
            f"{float(fab_rel.kb3 / fab_rel.kb0):+.3f}, admissibility margin {margin:+.3f}"
            + ("" if margin >= -1e-9 else " (inadmissible: no continuum curve)")
        )
        if skipped:
            print(f"     ({skipped} realisation(s) at s = {s} had a zero mode and were skipped)")
        out["levels"].append(lev)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", help="write the numbers to this file")
    ap.add_argument("--quick", action="store_true", help="smaller sizes (a smoke run)")
    a = ap.parse_args(argv)
    t0 = time.time()
    res = {"A": part_a(a.quick), "B": part_b(a.quick), "C": part_c(a.quick)}
    res["seconds"] = time.time() - t0
    print(f"\ntotal {res['seconds']:.0f} s")
    if a.json:
        with open(a.json, "w") as f:
            json.dump(res, f, indent=2)


if __name__ == "__main__":
    main()
