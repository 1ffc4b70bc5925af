"""Accuracy of the two half-plane routes against their resolution parameters.

Run: python benchmarks/halfplane_accuracy.py
Prints the max error (relative to the profile maximum) for |x|/y <= 20 at one depth, for the
isotropic fabric (against Flamant), the Fig. 1 fabrics and a 45-degree square lattice at r = 0.1,
against the radial route at n_theta = 4096 (itself checked against Flamant to 1e-16).
"""

import numpy as np

import fabricfit as ff

FABRICS = {
    "isotropic": ff.Fabric.isotropic(),
    "fig1 (1/5,-1/5)": ff.Fabric.incompressible(kb1=0.2, kb3=-0.2),
    "fig1 (-7/10,0)": ff.Fabric.incompressible(kb1=-0.7, kb3=0.0),
    "square 45deg r=0.1": ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1),
    "rotated near boundary": ff.Fabric.incompressible(kb1=0.3, kb3=(2 * 0.09 - 1 + 1e-6) / 4).rotate(0.4),
}


def main():
    x = np.linspace(-20, 20, 801)
    d = np.array([1.0])
    print("radial route: error vs n_theta")
    print(f"{'fabric':24s}" + "".join(f"{n:>10d}" for n in (16, 32, 64, 128, 256)))
    for name, f in FABRICS.items():
        ref = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, d, n_theta=4096))
        errs = [
            np.max(np.abs(np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, d, n_theta=n)) - ref)) / ref.max()
            for n in (16, 32, 64, 128, 256)
        ]
        print(f"{name:24s}" + "".join(f"{e:10.1e}" for e in errs))
    print("\nspectral route (tail = 36): error vs n_k, for |x|/y <= 5 / <= 20")
    nks = (128, 256, 512, 1024)
    print(f"{'fabric':24s}" + "".join(f"{n:>18d}" for n in nks))
    for name, f in FABRICS.items():
        ref = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, d, n_theta=4096))
        row = []
        for n in nks:
            e = (
                np.abs(np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, d, method="spectral", n_k=n)) - ref)
                / ref.max()
            )
            row.append(f"{e[:, np.abs(x) <= 5].max():8.1e}/{e.max():8.1e}")
        print(f"{name:24s}" + "".join(f"{r:>18s}" for r in row))


if __name__ == "__main__":
    main()
