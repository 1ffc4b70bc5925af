"""A scene's moved free surface (``surface``): the continuum's surface, where the force acts, lies ``surface`` above
the data's depth origin. Checked against the unmoved scene at depth + surface (a layer's and a box's base stays put),
Flamant's closed form, finite differences, the fit's compiled programs, the bundled grain networks' contacts, the
sidecar and the command line."""

import dataclasses
import json
import logging
import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import fd_grad, random_fabric

import fabricfit as ff
from fabricfit.cli import main
from fabricfit.scenes import scene_from_dict

X = np.linspace(-4.0, 4.0, 9)
Y = np.array([0.4, 1.0, 2.5])
D = 0.3


def test_a_half_plane_with_a_moved_surface_is_the_unmoved_one_deeper():
    rng = np.random.default_rng(28)
    for fabric in (random_fabric(rng), ff.Fabric.incompressible(kb1=0.2, kb3=-0.2).rotate(0.3)):
        for kw in ({}, {"angle": 0.35, "sensor_width": 0.5}, {"angle": -0.2, "load_width": 0.3}):
            for delta in (D, -0.25):  # a softer skin: a surface below the origin, every depth still below it
                got = ff.stress(fabric, ff.HalfPlane(surface=delta, **kw), X, Y)
                ref = ff.stress(fabric, ff.HalfPlane(**kw), X, Y + delta)
                for a, b in zip(got, ref):
                    np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)


def test_flamant_at_depth_plus_surface():
    """sigma_yy = 2 P y^3 / (pi (x^2 + y^2)^2) (compression positive) of the isotropic half-plane, at y + surface."""
    P, y = 1.7, np.array([0.0, *Y])  # depth 0 (the top row) is D below the continuum's surface: finite under the load
    got = ff.sigma_yy(ff.Fabric.isotropic(), ff.HalfPlane(force=P, surface=D), X, y)
    yy = (y + D)[:, None]
    np.testing.assert_allclose(got, 2 * P * yy**3 / (np.pi * (X[None, :] ** 2 + yy**2) ** 2), rtol=1e-12)


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
def test_a_layer_with_a_moved_surface_is_a_thicker_layer_deeper(base):
    fabric, h = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2).rotate(0.2), 3.0
    depth = np.array([0.4, 1.5, h])  # the base too: it does not move
    got = ff.stress(fabric, ff.Layer(thickness=h, base=base, angle=0.3, surface=D), X, depth, n_k=256, tail=30.0)
    ref = ff.stress(fabric, ff.Layer(thickness=h + D, base=base, angle=0.3), X, depth + D, n_k=256, tail=30.0)
    for a, b in zip(got, ref):
        np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-14)
    with pytest.raises(ValueError, match="thickness"):  # below the base (data coordinates): refused as before
        ff.stress(fabric, ff.Layer(thickness=h, base=base, surface=D), X, h + 0.1, n_k=256, tail=30.0)


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
def test_a_box_with_a_moved_surface_keeps_its_width_and_load(base):
    fabric = ff.Fabric.incompressible(kb1=0.2, kb3=-0.1)  # mirror-symmetric: a box's walls
    x = np.linspace(-2.5, 2.5, 7)
    kw = dict(width=5.0, base=base, load_x=0.6, sensor_width=0.4)
    got = ff.sigma_yy(fabric, ff.Box(thickness=2.0, surface=D, **kw), x, Y[:2], rtol=1e-10)
    ref = ff.sigma_yy(fabric, ff.Box(thickness=2.0 + D, **kw), x, Y[:2] + D, rtol=1e-10)
    np.testing.assert_allclose(got, ref, rtol=1e-12, atol=1e-14)


def test_the_fit_points_and_the_grid_agree():
    """The fitter's route (response.stress_points, traced) and ff.stress's grid see the same shift once."""
    from fabricfit.response import Points, stress_points

    fabric, scene = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.Layer(thickness=3.0, surface=D)
    grid = np.asarray(ff.sigma_yy(fabric, scene, X, Y, n_k=256, tail=30.0))
    res = scene.resolution_for(256, 30.0)
    pts = Points(jnp.asarray(Y), jnp.asarray(np.tile(X, Y.size)), jnp.asarray(np.repeat(np.arange(Y.size), X.size)))
    got = jax.jit(lambda s: stress_points(fabric, s, pts, resolution=res).yy)(scene)
    np.testing.assert_allclose(np.asarray(got).reshape(grid.shape), grid, rtol=1e-11, atol=1e-14)


def test_grad_with_respect_to_the_surface_matches_finite_differences():
    fabric = ff.Fabric.incompressible(kb1=0.15, kb3=-0.1)

    def profile(s, kind):
        scene = ff.HalfPlane(angle=0.2, surface=s) if kind == "halfplane" else ff.Layer(thickness=3.0, surface=s)
        return jnp.sum(ff.sigma_yy(fabric, scene, X, Y, n_k=256, tail=30.0) ** 2)

    for kind in ("halfplane", "layer"):
        g = jax.jit(jax.grad(lambda s: profile(s, kind)))(jnp.asarray(D))  # one program, not two
        g_fd = fd_grad(lambda v: float(profile(float(v[0]), kind)), np.array([D]))
        assert abs(float(g) - g_fd[0]) <= 1e-6 * abs(g_fd[0]), (kind, float(g), g_fd)
        assert abs(float(g)) > 1e-3  # the profile does depend on it
    # a traced surface with a sensor whose placement is checked eagerly (a disk, a gaussian): the check skips it
    disk = lambda s: jnp.sum(ff.sigma_yy(fabric, ff.HalfPlane(surface=s, sensor_width=0.2, sensor_kernel="disk"), X, Y))  # noqa: E731
    g = jax.jit(jax.grad(disk))(jnp.asarray(D))  # one program, not two (the surface traced all the same)
    g_fd = fd_grad(lambda v: float(disk(float(v[0]))), np.array([D]))
    assert abs(float(g) - g_fd[0]) <= 1e-6 * abs(g_fd[0])


def _fit(data, surface):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")  # identifiability and discreteness warnings: the values are what is tested
        return ff.fit(data.replace(scene=dataclasses.replace(data.scene, surface=surface)), "orthotropic", n_starts=1)


def test_a_moved_surface_removes_the_triangular_networks_kb1_bias_and_compiles_nothing(caplog):
    """The bundled triangular layer (rows bonded in-row: a stiff surface row) fitted with its surface 0.3 grain
    diameters above the top row's centres: kb1 within its statistical error of the contacts (6 errors off at 0),
    and the second fit, another surface value, is the first's programs (a traced leaf).

    Measured (kb1, kb3, r, force scale: fitted - contacts, in statistical errors) for triangular_r0.5 at surface 0:
    +6.1, +1.7, +0.4, +1.7; at 0.3: +1.0, +0.6, +2.2, +0.1. For the 45-degree square example square45_r0.1 (no
    in-row bonds) a moved surface does not help, it hurts: at 0: -0.5, 0.0, 0.0, 0.0; at 0.3: -16.4, +0.2, -0.2,
    -1.9 (reduced chi^2 1.10 -> 1.74): the shift is for in-row bonded networks only (benchmarks/surface_shift.py)."""
    data = ff.load_example("triangular_r0.5")
    before = _fit(data, 0.0)
    caplog.clear()
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.WARNING):
            after = _fit(data, 0.3)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiled = [r.getMessage() for r in caplog.records if r.getMessage().startswith("Compiling")]
    assert compiled == [], compiled
    assert before.converged and after.converged
    bias = {}
    for name, r in (("before", before), ("after", after)):
        known, fitted, err = r.compare(data.fabric)["kb1"]
        bias[name] = (abs(fitted - known), err)
    assert bias["before"][0] > 3 * bias["before"][1]  # today's bias: beyond 3 statistical errors
    assert bias["after"][0] <= bias["before"][0] / 3 and bias["after"][0] <= 3 * bias["after"][1], bias
    # FitResult.predict (the result's scene dictionary) sees the same shift: the thicker layer deeper
    xs, du = np.linspace(-10.0, 10.0, 5), np.asarray(after.depths)[:2]
    thicker = dataclasses.replace(data.scene, thickness=data.scene.thickness + 0.3)
    res = dict(n_k=int(after.resolution["n_k"]), tail=float(after.resolution["tail"]))
    x0 = after.values.get("offset", 0.0)
    ref = after.values["force_scale"] * np.asarray(ff.sigma_yy(after.fabric, thicker, xs - x0, du + 0.3, **res))
    np.testing.assert_allclose(after.predict(xs, du), ref, rtol=1e-12)


def test_sidecar_form_and_description():
    layer = ff.Layer(thickness=4.0, base="frictionless", sensor_width=1.0)
    assert "surface" not in layer.to_dict() and "surface" not in layer.describe()  # the default: sidecars unchanged
    moved = dataclasses.replace(layer, surface=0.3)
    d = moved.to_dict()
    assert d["surface"] == 0.3 and {k: v for k, v in d.items() if k != "surface"} == layer.to_dict()
    for scene in (layer, moved, ff.HalfPlane(surface=-0.2), ff.Box(width=5.0, thickness=2.0, base="no-slip")):
        assert scene_from_dict(json.loads(json.dumps(scene.to_dict()))) == scene
    assert scene_from_dict({"type": "halfplane", "surface": 0.3}).surface == 0.3
    assert "surface 0.3 above the depth origin" in moved.describe()
    assert "surface" in ff.HalfPlane.keys and "surface" in ff.Layer.keys and "surface" in ff.Box.keys


def test_bad_surfaces_and_depths_above_the_surface_are_one_line_errors():
    fabric = ff.Fabric.isotropic()
    for bad in (float("nan"), float("inf")):
        with pytest.raises(ValueError, match="surface must be finite") as exc:
            ff.sigma_yy(fabric, ff.HalfPlane(surface=bad), X, Y)
        assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="surface") as exc:
        scene_from_dict({"type": "layer", "thickness": 4.0, "base": "no-slip", "surface": "x"})
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match=r"depth 0\.4 lies at or above .*surface -0\.5") as exc:
        ff.sigma_yy(fabric, ff.HalfPlane(surface=-0.5), X, Y)
    assert "\n" not in str(exc.value)
    ff.sigma_yy(fabric, ff.HalfPlane(surface=-0.3), X, Y)  # a softer skin: every depth still below its surface
    with pytest.raises(ValueError, match="at or above the continuum's free surface") as exc:  # a dataset's points
        ff.Profiles.from_arrays(Y, X[:3], np.ones((3, 3)), 0.1, scene=ff.Layer(thickness=4.0, surface=-0.5))
    assert "\n" not in str(exc.value)
    data = ff.Profiles.from_arrays(Y, X[:3], np.ones((3, 3)), 0.1, scene=ff.Layer(thickness=4.0))
    with pytest.raises(ValueError, match=r"dataset 0, point 0: .*at or above the continuum's free surface") as exc:
        ff.fit(data, scene=ff.Layer(thickness=4.0, surface=-0.5))  # a scene given to fit() checks the points too
    assert "\n" not in str(exc.value)


def test_the_command_line_takes_surface(tmp_path, capsys):
    with pytest.raises(SystemExit) as stop:
        main(["fit", "--help"])
    assert stop.value.code == 0
    text = " ".join(capsys.readouterr().out.split())
    assert "--surface SURFACE the continuum's free surface this far above the data's depth origin" in text
    truth, scene = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.Layer(thickness=40.0, surface=D)
    x, d = np.linspace(-30.0, 30.0, 25), np.array([2.0, 6.0, 15.0])
    y = np.asarray(ff.sigma_yy(truth, scene, x, d, rtol=1e-10))
    path = tmp_path / "data.csv"
    ff.Profiles.from_arrays(d, x, y, 1e-4 + 0 * y, scene=ff.HalfPlane(), name="moved").to_csv(path)
    out = tmp_path / "r.json"
    argv = ["fit", str(path), "--scene", "layer", "--thickness", "40", "--surface", "0.3", "--starts", "1"]
    assert main([*argv, "--family", "incompressible-orthotropic", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert r["values"]["kb1"] == pytest.approx(0.2, abs=1e-5) and r["values"]["kb3"] == pytest.approx(-0.2, abs=1e-5)
    capsys.readouterr()
    assert main(["fit", str(path), "--scene", "layer", "--thickness", "40", "--surface", "nan"]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and "surface must be finite" in err[0], err


def test_the_sensitivity_map_of_a_moved_surface_is_the_depth_derivative():
    fabric, x, d = ff.Fabric.incompressible(kb1=0.2, kb3=-0.1), np.linspace(-2.0, 2.0, 5), np.array([0.5, 1.0])
    assert "surface" not in ff.sensitivity(fabric, ff.HalfPlane(angle=0.1), x, d)  # opt-in, as in a sidecar
    maps = ff.sensitivity(fabric, ff.HalfPlane(angle=0.1, surface=D), x, d)
    h = 1e-6
    up, dn = (np.asarray(ff.sigma_yy(fabric, ff.HalfPlane(angle=0.1), x, d + D + e)) for e in (h, -h))
    np.testing.assert_allclose(maps["surface"], (up - dn) / (2 * h), rtol=1e-6, atol=1e-8)
