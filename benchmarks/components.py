"""What each stress component determines: the Fisher information of one experiment measured as sigma_yy, sigma_xx,
sigma_xy or the pressure, expressed as the 1-sigma errors of the fitted moments.

Noise-free data of a known fabric are fitted (so the fit sits at the truth and its Laplace errors are the square
roots of the inverse Fisher information's diagonal), with every point's error 2 % of that component's largest
|value| (equal relative precision for every component). Experiments: a half-plane (3 depths x 41 points, force
angle 0.2, incompressible-orthotropic: kb1, kb3; and orthotropic, r free) and a no-slip layer (h = 6, 4 depths
x 41 points, vertical force, orthotropic: kb1, kb3, r), both with a force scale.

Run: python benchmarks/components.py [--json FILE]   (about a minute)
"""

from __future__ import annotations

import argparse
import os
import sys

import numpy as np

sys.path.insert(0, os.path.dirname(__file__))
from _report import emit  # noqa: E402

CASES = {
    "halfplane": dict(scene=("halfplane", dict(angle=0.2)), depths=(1.0, 2.0, 3.0), family="incompressible-orthotropic",
                      fabric=dict(kb1=0.2, kb3=-0.1)),
    "halfplane, r free": dict(scene=("halfplane", dict(angle=0.2)), depths=(1.0, 2.0, 3.0), family="orthotropic",
                              fabric=dict(r=0.4, kb1=0.2, kb3=-0.1)),
    "layer": dict(scene=("layer", dict(thickness=6.0, base="no-slip")), depths=(1.0, 2.5, 4.0, 5.5),
                  family="orthotropic", fabric=dict(r=0.4, kb1=0.2, kb3=-0.1)),
}  # fmt: skip


def errors(case: dict, component: str) -> dict:
    import fabricfit as ff

    kind, kw = case["scene"]
    scene = ff.HalfPlane(**kw) if kind == "halfplane" else ff.Layer(**kw)
    fab = case["fabric"]
    truth = (ff.Fabric.incompressible(kb1=fab["kb1"], kb3=fab["kb3"]) if "r" not in fab
             else ff.Fabric.with_ratio(fab["r"], kb1=fab["kb1"], kb3=fab["kb3"]))  # fmt: skip
    x, depths = np.linspace(-4, 4, 41), np.asarray(case["depths"])
    v = np.asarray(ff.response.component_of(ff.stress(truth, scene, x, depths), component))
    d = ff.Profiles.from_arrays(np.repeat(depths, x.size), np.tile(x, depths.size), v.ravel(),
                                0.02 * np.abs(v).max(), scene=scene, component=component)  # fmt: skip
    r = ff.fit(d, case["family"], consistency=False)
    err = {n: float(r.errors[n]) for n in r.names if n != "force_scale"}
    return {n: (e if np.isfinite(e) else None) for n, e in err.items()} | {"status": r.status}  # None: undetermined


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", default=None)
    args = ap.parse_args(argv)
    from fabricfit.response import COMPONENTS

    rows = [dict(experiment=name, component=c, **errors(case, c)) for name, case in CASES.items() for c in COMPONENTS]
    emit({"rows": rows, "command": "python benchmarks/components.py --json benchmarks/components.json"}, args.json)
    return 0


if __name__ == "__main__":
    sys.exit(main())
