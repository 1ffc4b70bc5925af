"""The rules every measured point obeys (finite, depth >= 0 and inside the scene, sigma_err > 0 and within
1e100 of the data's scale, no duplicates, >= MIN_POINTS_PER_DEPTH points a depth, not the load point itself),
each broken one reported with the point's location (``data.csv:17`` or ``point 16 (depth=1, x=0)``)."""

from __future__ import annotations

import numpy as np

MIN_POINTS_PER_DEPTH = 3
ERR_RANGE = 1e-100  # sigma_err / max|sigma_yy| must lie in [ERR_RANGE, 1/ERR_RANGE]: chi^2 stays within float64


def fmt(v) -> str:
    return f"{float(v):.10g}"


def check_points(depth, x, s, e, scene, loc, *, scene_src=""):
    """Validate flat arrays; ``loc(i)`` names point i ("data.csv:17" or "point 16")."""
    if depth.size == 0:
        raise ValueError(f"{loc(None)}: no data points")
    cols = (("depth", depth), ("x", x), ("sigma_yy", s)) + ((("sigma_err", e),) if e is not None else ())
    for name, a in cols:
        bad = ~np.isfinite(a)
        if bad.any():
            i = int(np.argmax(bad))
            what = "NaN" if np.isnan(a[i]) else "inf"
            raise ValueError(f"{loc(i)}: column {name}: {what}")
    bad = depth < 0
    if bad.any():
        i = int(np.argmax(bad))
        raise ValueError(
            f"{loc(i)}: column depth: negative depth {fmt(depth[i])} (depth is measured down from the surface, >= 0)"
        )
    bad = (depth == 0) & (x == 0)
    if bad.any() and scene.load_width is None and scene.sensor_width is None:
        i = int(np.argmax(bad))
        raise ValueError(
            f"{loc(i)}: the point depth=0, x=0 is the point force itself (its stress is infinite): drop it, or give "
            "the load a width"
        )
    if e is not None:
        bad = ~(e > 0)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{loc(i)}: column sigma_err: must be > 0, got {fmt(e[i])}")
        peak = float(np.max(np.abs(s)))
        if peak > 0:
            ratio = e / peak
            bad = (ratio < ERR_RANGE) | (ratio > 1.0 / ERR_RANGE)
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(
                    f"{loc(i)}: column sigma_err: {fmt(e[i])} is {ratio[i]:.1e} times the largest |sigma_yy| "
                    f"({fmt(peak)}): an uncertainty must lie within {1 / ERR_RANGE:.0e} of the data's scale (its "
                    "weight would overflow or vanish in chi^2); check the column's units"
                )
    scene.check_points(depth, x, loc, scene_src)
    # duplicates: lexsort is stable, so within a run of equal keys the indices increase
    order = np.lexsort((x, depth))
    ds, xs = depth[order], x[order]
    dup = (ds[1:] == ds[:-1]) & (xs[1:] == xs[:-1])
    if dup.any():
        k = np.nonzero(dup)[0]
        j = int(np.argmin(order[k + 1]))
        first, second = int(order[k[j]]), int(order[k[j] + 1])
        raise ValueError(
            f"{loc(second)}: duplicate point depth={fmt(depth[second])}, x={fmt(x[second])} (also at "
            f"{loc(first, short=True)})"
        )
    du, first_idx, counts = np.unique(depth, return_index=True, return_counts=True)
    few = counts < MIN_POINTS_PER_DEPTH
    if few.any():
        cand = np.nonzero(few)[0]
        j = cand[int(np.argmin(first_idx[cand]))]
        i = int(first_idx[j])
        raise ValueError(
            f"{loc(i)}: column depth: depth {fmt(du[j])} has only {int(counts[j])} "
            f"point{'s' if counts[j] != 1 else ''}; "
            f"each depth needs at least {MIN_POINTS_PER_DEPTH}"
        )


def array_loc(depth=None, x=None):
    def loc(i, short=False):
        if i is None:
            return "Profiles"
        if short or depth is None:
            return f"point {i}"
        return f"point {i} (depth={fmt(depth[i])}, x={fmt(x[i])})"

    return loc
