"""Finite elements (fabricfit.validation.fem, P2 triangles, scikit-fem) against the spectral layer solution.

Run:  python benchmarks/fem_validation.py [--levels 0 1 2 3] [--json FILE]

Scene: Layer(thickness h = 1, load_width a = 0.05 h), force P = 1; sigma_yy (compression
positive) on the lines y/h = 1/4, 1/2, 3/4, 1 (base), |x| <= 3h, 601 points (spacing h/100;
every point is >= h/4 = 5a from the load). Reference: fabricfit.stress(..., rtol=1e-8).
Error: discrete relative L2 ||sigma_fe - sigma_ref|| / ||sigma_ref|| per line; for sigma_xx
and sigma_xy the same difference divided by ||sigma_yy_ref|| (sigma_xy vanishes on a
frictionless base). Mesh level l = fabricfit.validation.fem.mesh_options(l): all element sizes / 2^l.
Times are wall-clock seconds on the machine that ran it (mesh = refinement + assembly of the
stiffness pieces, solve = sparse LU; sampling not included).

Sections: (1) refinement study per fabric and base; (2) oblique load, all components;
(3) side conditions and domain width; (4) raw vs L2-projected stress sampling; (5) negative
controls (what a wrong sign, base or M looks like at the CI level); (6) the reference's own
accuracy (rtol 1e-6 vs 1e-8).
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np

import fabricfit as ff
from fabricfit.validation import fem

H, A = 1.0, 0.05
DEPTHS = np.array([0.25, 0.5, 0.75, 1.0]) * H
X = np.linspace(-3.0, 3.0, 601) * H
FAB = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
FABRICS = {
    "isotropic": ff.Fabric.isotropic(),
    "fig1 (kb1=.2, kb3=-.2)": FAB,
    "fig1 rotated 0.3": FAB.rotate(0.3),
    "r=0.3 (kb1=-.3, kb3=.1) rot -0.5": ff.Fabric.with_ratio(0.3, kb1=-0.3, kb3=0.1).rotate(-0.5),
}
BASES = ("no-slip", "frictionless")
RTOL_REF = 1e-8
CI_LEVEL = 2  # the mesh of tests/validation/test_fem.py

_ref_cache = {}


def reference(fabric_name, base, angle=0.0, rtol=RTOL_REF, fabric=None):
    key = (fabric_name, base, angle, rtol)
    if key not in _ref_cache:
        f = FABRICS[fabric_name] if fabric is None else fabric
        s = ff.stress(f, ff.Layer(thickness=H, base=base, load_width=A, angle=angle), X, DEPTHS, rtol=rtol)
        _ref_cache[key] = ff.response.Stress(*(np.asarray(v) for v in s))
    return _ref_cache[key]


def errors(got, ref):
    """Per-depth errors: sigma_yy relative L2; sigma_xx, sigma_xy relative to ||sigma_yy||."""
    scale = np.linalg.norm(ref.yy, axis=-1)
    return {
        c: (np.linalg.norm(getattr(got, c) - getattr(ref, c), axis=-1) / scale).tolist() for c in ("yy", "xx", "xy")
    }


def fmt(v):
    return " ".join(f"{e:8.1e}" for e in v)


def refinement_study(levels, out):
    print(
        "\n(1) refinement: relative L2 error of sigma_yy at y/h = 1/4, 1/2, 3/4, 1; "
        "max over depths of the xx, xy errors"
    )
    print(
        f"{'fabric':34s} {'base':12s} {'lvl':>3s} {'elems':>7s} {'dofs':>7s} {'mesh s':>7s} {'solve s':>7s}   "
        f"{'y=h/4':>8s} {'y=h/2':>8s} {'y=3h/4':>8s} {'y=h':>8s}   {'xx max':>8s} {'xy max':>8s}"
    )
    rows = []
    for lvl in levels:
        mesh = fem.layer_mesh(H, A, **fem.mesh_options(lvl, H, A))
        for name, fabric in FABRICS.items():
            for base in BASES:
                sol = fem.layer_fem(fabric, H, base, load_width=A, mesh=mesh)
                e = errors(sol.stress(X, DEPTHS), reference(name, base))
                row = dict(
                    fabric=name,
                    base=base,
                    level=lvl,
                    elements=mesh.n_elements,
                    dofs=mesh.n_dofs,
                    mesh_seconds=mesh.build_seconds,
                    solve_seconds=sol.solve_seconds,
                    **{f"err_{k}": v for k, v in e.items()},
                )
                rows.append(row)
                print(
                    f"{name:34s} {base:12s} {lvl:3d} {mesh.n_elements:7d} {mesh.n_dofs:7d} {mesh.build_seconds:7.2f} "
                    f"{sol.solve_seconds:7.2f}   {fmt(e['yy'])}   {max(e['xx']):8.1e} {max(e['xy']):8.1e}",
                    flush=True,
                )
        del mesh
    if len(levels) > 1:
        print(
            "\nobserved order log2(e[l-1]/e[l]) of the sigma_yy error, per depth "
            "(P2: stresses converge like size^2 -> 2)"
        )
        for name in FABRICS:
            for base in BASES:
                es = [np.array(r["err_yy"]) for r in rows if r["fabric"] == name and r["base"] == base]
                orders = [np.log2(a / b) for a, b in zip(es[:-1], es[1:])]
                print(
                    f"{name:34s} {base:12s} "
                    + "   ".join(fmt(o).replace("e+00", "").replace("e-01", "e-1") for o in orders)
                )
    out["refinement"] = rows


def oblique(level, out):
    print(f"\n(2) oblique load (angle 0.3), fabric 'fig1 rotated 0.3', level {level}: errors per depth")
    mesh = fem.layer_mesh(H, A, **fem.mesh_options(level, H, A))
    rows = []
    for base in BASES:
        sol = fem.layer_fem(FABRICS["fig1 rotated 0.3"], H, base, angle=0.3, load_width=A, mesh=mesh)
        e = errors(sol.stress(X, DEPTHS), reference("fig1 rotated 0.3", base, angle=0.3))
        rows.append(dict(base=base, level=level, sides=sol.sides, **{f"err_{k}": v for k, v in e.items()}))
        for c in ("yy", "xx", "xy"):
            print(f"  {base:12s} sides={sol.sides:7s} sigma_{c}: {fmt(e[c])}")
    out["oblique"] = rows


def sides_and_width(level, out):
    print(
        f"\n(3) side conditions and width, fabric 'fig1 rotated 0.3', level {level}: "
        "sigma_yy and sigma_xx errors per depth"
    )
    rows = []
    for width in (20.0, 40.0):
        mesh = fem.layer_mesh(H, A, width=width, **fem.mesh_options(level, H, A))
        for base, angle, sides in (
            ("no-slip", 0.0, "fixed"),
            ("no-slip", 0.0, "free"),
            ("frictionless", 0.0, "pinned"),
            ("frictionless", 0.0, "fixed"),
            ("frictionless", 0.0, "roller"),
            ("frictionless", 0.3, "pinned"),
            ("frictionless", 0.3, "fixed"),
        ):
            sol = fem.layer_fem(FABRICS["fig1 rotated 0.3"], H, base, angle=angle, load_width=A, mesh=mesh, sides=sides)
            e = errors(sol.stress(X, DEPTHS), reference("fig1 rotated 0.3", base, angle=angle))
            rows.append(
                dict(
                    width=2 * mesh.half_width,
                    base=base,
                    angle=angle,
                    sides=sides,
                    **{f"err_{k}": v for k, v in e.items()},
                )
            )
            print(
                f"  width {2 * mesh.half_width:4.0f}h {base:12s} angle {angle:.1f} {sides:7s} "
                f"yy: {fmt(e['yy'])}   xx: {fmt(e['xx'])}"
            )
    out["sides"] = rows


def recovery(levels, out):
    print(
        "\n(4) sampling the stress: raw FE field vs L2 projection on continuous P2; "
        "sigma_yy errors, 'fig1 rotated 0.3', no-slip"
    )
    rows = []
    for lvl in levels:
        mesh = fem.layer_mesh(H, A, **fem.mesh_options(lvl, H, A))
        sol = fem.layer_fem(FABRICS["fig1 rotated 0.3"], H, "no-slip", load_width=A, mesh=mesh)
        ref = reference("fig1 rotated 0.3", "no-slip")
        er = fem.relative_l2(sol.sigma_yy(X, DEPTHS), ref.yy)
        ep = fem.relative_l2(sol.sigma_yy(X, DEPTHS, recovery="projected"), ref.yy)
        rows.append(dict(level=lvl, raw=er.tolist(), projected=ep.tolist()))
        print(f"  level {lvl}: raw {fmt(er)}   projected {fmt(ep)}")
    out["recovery"] = rows


def negative_controls(level, out):
    print(
        f"\n(5) negative controls at level {level} (fabric 'fig1 rotated 0.3' unless named): sigma_yy errors per depth"
    )
    mesh = fem.layer_mesh(H, A, **fem.mesh_options(level, H, A))
    name = "fig1 rotated 0.3"
    M = np.asarray(ff.stiffness(FABRICS[name]))
    flipped = M.copy()
    flipped[0, 1] *= -1
    flipped[1, 0] *= -1
    D = np.diag([1.0, 1.0, 0.5])
    Mi = np.asarray(ff.stiffness(FABRICS["isotropic"]))
    Mi_flipped = Mi.copy()
    Mi_flipped[0, 1] *= -1
    Mi_flipped[1, 0] *= -1
    solve = lambda base, **kw: fem.layer_fem(thickness=H, base=base, load_width=A, mesh=mesh, **kw).sigma_yy(X, DEPTHS)
    ref = lambda base, n=name: reference(n, base).yy
    cases = {
        "correct (no-slip)": (solve("no-slip", fabric=FABRICS[name]), ref("no-slip")),
        "wrong sign (tension positive)": (-solve("no-slip", fabric=FABRICS[name]), ref("no-slip")),
        "frictionless FE vs no-slip ref": (solve("frictionless", fabric=FABRICS[name]), ref("no-slip")),
        "no-slip FE vs frictionless ref": (solve("no-slip", fabric=FABRICS[name]), ref("frictionless")),
        "M of the unrotated fabric": (solve("no-slip", fabric=FAB), ref("no-slip")),
        "M of the mirror fabric (rot -0.3)": (solve("no-slip", fabric=FAB.rotate(-0.3)), ref("no-slip")),
        "M01 flipped": (solve("no-slip", stiffness=flipped), ref("no-slip")),
        "D M D (tensor shear strain)": (solve("no-slip", stiffness=D @ M @ D), ref("no-slip")),
        "isotropic, lambda flipped": (solve("no-slip", stiffness=Mi_flipped), ref("no-slip", "isotropic")),
    }
    rows = []
    for label, (got, r) in cases.items():
        e = fem.relative_l2(got, r)
        rows.append(dict(control=label, err_yy=e.tolist()))
        print(f"  {label:36s} {fmt(e)}")
    out["negative_controls"] = rows


def reference_accuracy(out):
    print("\n(6) the reference itself: max |sigma_yy(rtol=1e-6) - sigma_yy(rtol=1e-8)| / max sigma_yy, per depth")
    rows = []
    for name in FABRICS:
        for base in BASES:
            a, b = reference(name, base, rtol=1e-6).yy, reference(name, base).yy
            e = np.max(np.abs(a - b), axis=-1) / np.max(np.abs(b), axis=-1)
            rows.append(dict(fabric=name, base=base, diff=e.tolist()))
            print(f"  {name:34s} {base:12s} {fmt(e)}")
    out["reference_accuracy"] = rows


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--levels", type=int, nargs="+", default=[0, 1, 2, 3])
    parser.add_argument("--json", metavar="FILE", help="also write all numbers to FILE")
    args = parser.parse_args()
    t0 = time.perf_counter()
    out = dict(
        thickness=H,
        load_width=A,
        depths=DEPTHS.tolist(),
        x_range=[float(X[0]), float(X[-1])],
        n_x=int(X.size),
        reference_rtol=RTOL_REF,
        levels={l: fem.mesh_options(l, H, A) for l in args.levels},
    )
    refinement_study(args.levels, out)
    oblique(min(max(args.levels), 2), out)
    sides_and_width(CI_LEVEL, out)
    recovery([l for l in args.levels if l <= 2], out)
    negative_controls(CI_LEVEL, out)
    reference_accuracy(out)
    out["total_seconds"] = time.perf_counter() - t0
    print(f"\ntotal {out['total_seconds']:.0f} s")
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=1)
        print(f"wrote {args.json}")


if __name__ == "__main__":
    main()
