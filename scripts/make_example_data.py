"""Regenerate the bundled example data fabricfit/io/data/<name>.csv|json bit for bit.

Each dataset is a virtual experiment made by the grain network (fabricfit.validation.network): a layer on a
no-slip base, a unit point force on the top-centre grain, sigma_yy per grain (compression
positive, per-grain Love stress) at several row depths, with Gaussian noise of standard deviation
sigma_err = sqrt((noise * |sigma|)^2 + floor^2) drawn from a seeded numpy Generator (for an
ensemble dataset the per-site mean over realisations, with its standard error added to sigma_err). The JSON
sidecar records the scene, the fabric moments measured from the packing's contacts and how the
data were generated. Floats are written with repr (shortest round-trip), so a rerun on the same
platform reproduces the files byte for byte.

    python scripts/make_example_data.py            # all datasets into fabricfit/data/
    python scripts/make_example_data.py --out DIR --only triangular_r0.5
"""

from __future__ import annotations

import argparse
import dataclasses
import math
import pathlib

import numpy as np

import fabricfit as ff
import fabricfit.validation.network as net

HERE = pathlib.Path(__file__).resolve().parent
DATA = HERE.parent / "fabricfit" / "io" / "data"
NOISE = 0.03
FLOOR = 2e-4  # absolute noise floor, force per grain diameter (P = 1)

DATASETS = {
    "square45_r0.1": dict(
        lattice="square",
        angle_deg=45.0,
        r=0.1,
        disorder={},
        realisations=1,
        seed=20261213,
        width=160.0,
        thickness=40.0,
        depths=(5.0, 10.0, 20.0, 30.0),
        xmax=40.0,
        description="45 deg square lattice, k_perp/k_par = 0.1, ordered: a double-peaked response",
    ),
    "square45_r0.1_frictionless": dict(
        lattice="square",
        angle_deg=45.0,
        r=0.1,
        disorder={},
        realisations=1,
        seed=20261217,
        width=160.0,
        thickness=40.0,
        base="frictionless",
        depths=(5.0, 10.0, 20.0, 30.0),
        xmax=40.0,
        description=(
            "the packing of square45_r0.1 (45 deg square lattice, k_perp/k_par = 0.1, ordered), the same 57-row "
            "layer on a frictionless base: alone it leaves the kb3-r combination undetermined; the first scene of "
            "the joint example (fabricfit fit --joint-example)"
        ),
    ),
    "square45_r0.1_h70": dict(
        lattice="square",
        angle_deg=45.0,
        r=0.1,
        disorder={},
        realisations=1,
        seed=20261218,
        width=300.0,
        thickness=70.72,
        depths=(60.8, 63.64, 66.47, 67.88),
        xmax=40.0,
        description=(
            "the packing of square45_r0.1 (45 deg square lattice, k_perp/k_par = 0.1, ordered) as a deep layer, "
            "101 rows on a no-slip base, profiles in the 10 d above the base: alone it pins kb3 and r only "
            "poorly; the second scene of the joint example (fabricfit fit --joint-example)"
        ),
    ),
    "triangular_r0.5": dict(
        lattice="triangular",
        angle_deg=0.0,
        r=0.5,
        disorder={},
        realisations=1,
        seed=20261214,
        width=160.0,
        thickness=40.0,
        depths=(10.0, 15.0, 20.0, 30.0),
        xmax=40.0,
        description=(
            "triangular lattice (isotropic fabric), k_perp/k_par = 0.5, ordered: a single peak (rows from 10 d: "
            "shallower rows carry the ~0.3 d surface-skin shift of lattices with in-row bonds)"
        ),
    ),
    "square45_r0.1_disordered": dict(
        lattice="square",
        angle_deg=45.0,
        r=0.1,
        disorder=dict(remove=0.025, stiffness=0.25, jitter=0.2),
        realisations=16,
        seed=20261215,
        width=120.0,
        thickness=40.0,
        depths=(5.0, 10.0, 20.0, 30.0),
        xmax=40.0,
        description=(
            "45 deg square lattice, k_perp/k_par = 0.1, disordered (2.5 % bonds removed, stiffness spread +-25 %, "
            "position jitter 0.2 d; the benchmark's level s = 0.5): mean over 16 seeded realisations per grain site, "
            "sigma_err includes the ensemble standard error. "
            "The fabric is the affine estimate from all their contacts; "
            "non-affine relaxation makes such packings respond differently from its continuum prediction (benchmark "
            "part C: a shallow double peak where the affine theory predicts a single one)"
        ),
    ),
}


def lattice_of(spec):
    if spec["lattice"] == "square":
        return net.square(math.radians(spec["angle_deg"]), r=spec["r"])
    if spec["lattice"] == "triangular":
        return net.triangular(math.radians(spec["angle_deg"]), r=spec["r"])
    raise ValueError(spec["lattice"])


def build(name):
    """[(packing, response), ...] of a dataset: realisation k is drawn with seed [seed, k]."""
    spec = DATASETS[name]
    out = []
    for k in range(spec["realisations"]):
        p = net.layer(
            lattice_of(spec),
            spec["width"],
            spec["thickness"],
            base=spec.get("base", "no-slip"),
            disorder=net.Disorder(**spec["disorder"]),
            seed=[spec["seed"], k],
        )
        if p.info["base"] == "frictionless":
            p = pin_gear(p)
        out.append((p, net.solve(p, force=1.0)))
    return out


def pin_gear(p):
    """Fix the rotation of the base grain whose u_x is fixed: a gauge, not a support. A bipartite lattice on a
    frictionless wall has a gear mode (alternating rotations, no slip at any contact) that a point force does
    no work on; pinning one rotation removes it, and the pinned grain's reaction torque is zero (checked)."""
    fixed = p.fixed.copy()
    fixed[np.flatnonzero(fixed[:, 0])[0], 2] = True
    return dataclasses.replace(p, fixed=fixed)


def contacts_of(runs):
    """The contacts of all realisations pooled (each once, total area): their fabric is the mean fabric."""
    cs = [net.contacts(p) for p, _ in runs]
    pooled = {k: np.concatenate([c[k] for c in cs]) for k in ("angles", "k_par", "k_perp", "lengths")}
    pooled["area"] = float(sum(c["area"] for c in cs))
    return pooled


def make(name, out: pathlib.Path):
    """Write <name>.csv and <name>.json into ``out``; returns the pooled contact list."""
    spec = DATASETS[name]
    runs = build(name)
    p = runs[0][0]
    for q, res in runs:  # a gauge pin must carry no torque
        if q.info["base"] == "frictionless":
            assert abs(res.reaction[np.flatnonzero(q.fixed[:, 0])[0], 2]) < 1e-12
    profs = [net.row_profiles(q, res) for q, res in runs]
    rng = np.random.default_rng([spec["seed"], 1_000_000])  # noise stream, independent of the packing streams
    comments = [
        f"fabricfit example data {name}: {spec['description']}",
        "made by: python scripts/make_example_data.py (see the JSON sidecar for scene, fabric and generator)",
        "depth: from the top grain row (grain diameters); x: grain's lattice site; sigma_yy: compression positive,",
        f"force per grain diameter for a unit force; sigma_err = sqrt(({NOISE} sigma)^2 + {FLOOR}^2"
        + (f" + ensemble variance/{spec['realisations']})" if spec["realisations"] > 1 else ")")
        + ", noise already added",
    ]
    depth, xs, sigma, errors = [], [], [], []
    for d in spec["depths"]:
        k = int(round(d / p.row_spacing))
        pr = profs[0][k]
        sel = np.abs(pr.x) <= spec["xmax"] + 1e-9
        vals = np.array([q[k].sigma_yy[sel] for q in profs])  # same lattice sites in every realisation
        true = vals.mean(axis=0)
        err = np.sqrt((NOISE * np.abs(true)) ** 2 + FLOOR**2)
        obs = true + err * rng.standard_normal(true.shape)
        if len(runs) > 1:  # the ensemble scatter is in the data already: declare it
            err = np.sqrt(err**2 + vals.var(axis=0, ddof=1) / len(runs))
        depth += [float(pr.depth)] * int(sel.sum())
        xs += [float(v) for v in pr.x[sel]]
        sigma += [float(v) for v in obs]
        errors += [float(v) for v in err]
    pooled = contacts_of(runs)
    fab = ff.Fabric.from_contacts(**pooled)
    scene = ff.Layer(thickness=float(p.info["thickness"]), base=p.info["base"], sensor_width=float(p.row_step))
    generator = {
        "command": "python scripts/make_example_data.py",
        "seed": spec["seed"],
        "realisations": spec["realisations"],
        "lattice": f"{spec['lattice']} at {spec['angle_deg']} deg",
        "r": spec["r"],
        "disorder": dict(net.Disorder(**spec["disorder"]).__dict__),
        "noise": {"relative": NOISE, "floor": FLOOR},
        "width": spec["width"],
        "rows": int(p.info["n_rows"]),
        "row_spacing": float(p.row_spacing),
        "in_row_spacing": float(p.row_step),
        "notes": (
            "per-grain Love stress at the grain's lattice site (realisation k drawn with seed [seed, k], noise "
            "with seed [seed, 1000000]); "
            "depth origin at the top row, where the force acts on the top-centre grain; "
            "thickness = top row to base row; free sides; k_par = 1 (stiffness unit); fabric = "
            "Fabric.from_contacts of the contacts of all realisations pooled "
            "(fabricfit.validation.network.contacts)."
        ),
    }
    data = ff.Profiles(
        np.asarray(depth), np.asarray(xs), np.asarray(sigma), np.asarray(errors), scene, grain_diameter=1.0,
        units={
            "length": "grain diameter",
            "force": "applied force P (= 1), per unit out-of-plane thickness; sigma_yy in P per grain diameter",
        },
        name=name, fabric=fab, meta={"description": spec["description"], "generator": generator},
    )  # fmt: skip
    out.mkdir(parents=True, exist_ok=True)
    data.to_csv(out / f"{name}.csv", comments=comments)  # atomic: both files or neither
    return pooled


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=pathlib.Path, default=DATA)
    ap.add_argument("--only", choices=sorted(DATASETS), action="append")
    a = ap.parse_args(argv)
    for name in a.only or DATASETS:
        make(name, a.out)
        print(f"wrote {a.out / name}.csv and .json")


if __name__ == "__main__":
    main()
