"""A fit's model on a grid (:meth:`FitResult.predict <fabricfit.FitResult.predict>`), drawn by the fit's own program.

A fit evaluates its model by one compiled program per scene kind (:func:`~fabricfit.inverse.kernel.moment_response`)
at its data points padded to a point and a depth bucket. A grid of any size is the same program's points in chunks of
that point bucket and its depths in groups of that depth bucket, so drawing a fitted curve (the command line's figure,
a report's residuals) compiles nothing after the fit; the derivative columns the program also returns are dropped.
With ``grid=True`` the curve is :func:`fabricfit.stress`'s grid program instead (a program of its own, compiled once,
then cheaper per call: a posterior's many draws). Both are the fit's model: the load moved by the fitted offset as
the fit moved it (:meth:`~fabricfit.scenes.Scene.offset`), at the fit's resolution; they agree to rounding.
"""

from __future__ import annotations

import numpy as np

from ..fabric import FIELDS, family
from ..response import Points, component_of, stress
from ..response.checks import check_grid
from ..scenes import scene_from_dict
from .kernel import DEPTH_BUCKET, POINT_BUCKET, bucket, moment_response, padded, program_of


def curve(program, moments, x0, x, depths, n_points: int = 0, n_depths: int = 0) -> np.ndarray:
    """The measured component on the grid ``depths`` x ``x``, shape (len(depths), len(x)), at the load offset
    ``x0``, by the program of ``program`` (:func:`~fabricfit.inverse.kernel.program_of`) at the point and depth
    buckets of a fit of ``n_points`` points at ``n_depths`` depths (:func:`~fabricfit.inverse.kernel.padded`): the
    grid's points in chunks of that point bucket, its depths in groups of that depth bucket."""
    scene, resolution, route, offset, q, component = program
    x, depths = np.asarray(x, float).reshape(-1), np.asarray(depths, float).reshape(-1)
    nb, db = bucket(n_points, POINT_BUCKET), bucket(n_depths, DEPTH_BUCKET)
    m, T, x0 = np.asarray(moments, float), np.zeros((8, q)), np.float64(x0)
    out = np.empty((depths.size, x.size))
    for g in range(0, depths.size if x.size else 0, db):  # a group of depths, its points in chunks
        d = depths[g : g + db]
        xs, i_d = np.tile(x, d.size), np.repeat(np.arange(d.size), x.size)
        row = []
        for c in range(0, xs.size, nb):
            pts = padded(Points(d, xs[c : c + nb], i_d[c : c + nb]), nb, db)
            yy = moment_response(scene, resolution, m, x0, T, pts, route=route, offset=offset, component=component)[0]
            row.append(np.asarray(yy)[: min(nb, xs.size - c)])
        out[g : g + d.size] = np.concatenate(row).reshape(d.size, x.size)
    return out


def predicted(result, x, depths=None, dataset: int = 0, grid: bool = False) -> np.ndarray:
    """:meth:`FitResult.predict <fabricfit.FitResult.predict>` of ``result``: by the fit's own program
    (:func:`curve`), or with ``grid`` by :func:`fabricfit.stress`'s grid program."""
    info = result.datasets[dataset] if result.datasets else {}
    fitted = np.asarray(info.get("depths", result.depths), dtype=float)
    own = info.get("parameters") or {n: n for n in result.names}  # own name -> the result's name
    value = lambda n, default: result.values[own[n]] if n in own else default  # noqa: E731
    du = np.asarray(fitted if depths is None else depths, dtype=float).reshape(-1)
    base = np.zeros(du.size)
    if "baseline[0]" in own:  # the dataset's own names: force_scale, offset, baseline[d] (params.Layout)
        idx = [int(np.argmin(np.abs(fitted - d))) for d in du]
        if not np.allclose(fitted[idx], du, rtol=1e-12, atol=0):
            raise ValueError("this fit has per-depth baselines: predict only at its fitted depths")
        base = np.array([value(f"baseline[{i}]", 0.0) for i in idx])
    scene, res = scene_from_dict(info.get("scene", result.scene)), info.get("resolution", result.resolution)
    x, x0, component = np.asarray(x, dtype=float), value("offset", 0.0), info.get("component", "sigma_yy")
    fam, fabric = family(result.family), result.fabric
    if grid:
        moved, at = scene.offset(Points(du, x.reshape(-1), np.zeros(x.size, int)), x0)  # as the fit moved the load
        out = stress(fabric, moved, at.x.reshape(x.shape), du, n_k=int(res["n_k"]), tail=float(res["tail"]))
        s = np.asarray(component_of(out, component)).reshape(du.size, -1)
    else:
        route = scene.route_for(fam)
        resolution = scene.resolution_for(int(res["n_k"]), float(res["tail"]), method=route)
        nf = sum(n in fam.params for n in result.names)
        program = program_of(scene, route, resolution, component, nf, "offset" in own)
        check_grid(fabric, scene, x, du, program[2])  # fabricfit.stress's checks and warnings
        if resolution.n_k:
            scene.check_resolution(fabric, x - x0, du, resolution, method=route)
        moments = np.array([float(result.moments[k]) for k in FIELDS])
        s = curve(program, moments, x0, x, du, info.get("n_points", 0), fitted.size)
    return (value("force_scale", 1.0) * s + base[:, None]).reshape(du.shape + x.shape)
