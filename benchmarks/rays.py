"""Low friction: the 45-degree square lattice's peaks converging onto the hyperbolic rays x = +-c0 y.

    python benchmarks/rays.py

Half-plane, closed route, point force, depth y = 1, 30001 points on 0 <= x <= 3. Prints, per r,
the peak position, its FWHM, and the vertical load within |x - c0 y| <= y/2 (P/2 in the limit).
"""

import numpy as np

import fabricfit as ff


def main():
    x = np.linspace(0.0, 3.0, 30001)
    print("| r = k_perp/k_par | peak x / y (ray: c0 = 1) | FWHM / y | load within y/2 of the ray (limit 0.5) |")
    print("|---|---|---|---|")
    for r in (0.1, 0.01, 0.001):
        f = ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=r)
        c0 = float(ff.response.ray_slope(f))
        s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, 1.0))
        i = int(np.argmax(s))
        above = np.flatnonzero(s >= 0.5 * s[i])
        fwhm = x[above.max()] - x[above.min()]
        load = np.trapezoid(np.where(np.abs(x - c0) <= 0.5, s, 0.0), x)
        print(f"| {r:g} | {x[i]:.4f} | {fwhm:.3f} | {load:.3f} |")


if __name__ == "__main__":
    main()
