"""The scene's sensor kernel (box, tent, gaussian, lucy, disk) against brute-force quadrature of the point field.

The reference averages the model's own *point* field (point sensors) with many-node quadrature, so it shares none
of the kernel code: the mixtures of boxes, the tent's two windows, the exact Fourier factors in the spectral parts.
"""

import jax
import numpy as np
import pytest
from numpy.polynomial.legendre import leggauss

import fabricfit as ff
from fabricfit.kernels import SHAPES, Kernel
from fabricfit.response import points_of, stress_points

TILTED = ff.Fabric(2.0, 0.3, 0.1, 1.0, 0.2, 0.05, 0.04, 0.02)  # no symmetry: every term of the field
ORTHO = ff.Fabric(2.0, 0.3, 0.0, 1.0, 0.2, 0.0, 0.04, 0.0)  # a box's walls need x -> -x symmetry
WIDTH = {"box": 0.8, "tent": 0.8, "gaussian": 0.3, "lucy": 0.8, "disk": 0.5}
AT = np.array([[0.3, 2.0], [1.5, 1.0], [-2.0, 3.0]])  # (x, depth)


def point_field(fabric, scene, x, y, method="closed"):
    """sigma_yy of point sensors at scattered (x, y)."""
    res = scene.resolution(fabric, x, y, 1e-12, method)  # a bounded scene's spectral part, to 1e-12
    return np.asarray(stress_points(fabric, scene, points_of(y, x), method=method, resolution=res).yy)


def brute(fabric, scene, shape, w, x0, y0, method="closed"):
    """The kernel's average of the point field at every (x0, y0) (arrays, broadcast) by 400-node composite
    Gauss-Legendre (a disk: polar, 48 x 96), all nodes in one evaluation of the point field."""
    k = Kernel(shape, w)
    if shape == "disk":
        t, wt = leggauss(48)
        r, wr = 0.5 * w * (t + 1), 0.5 * w * wt
        phi = np.arange(96) * 2 * np.pi / 96
        R, P = np.meshgrid(r, phi, indexing="ij")
        W = ((wr * r)[:, None] * (2 * np.pi / 96) / (np.pi * w * w) * np.ones_like(P)).ravel()
        dx, dy = (R * np.cos(P)).ravel(), (R * np.sin(P)).ravel()
    else:
        t, wt = leggauss(40)
        edges = np.linspace(-k.reach, k.reach, 11)
        mid, half = 0.5 * (edges[1:] + edges[:-1]), 0.5 * np.diff(edges)
        dx = (mid[:, None] + half[:, None] * t[None, :]).ravel()
        W = (half[:, None] * wt[None, :]).ravel() * k.density(dx)
        dy = np.zeros_like(dx)
    x0, y0 = (np.ravel(a) for a in np.broadcast_arrays(np.asarray(x0, float), np.asarray(y0, float)))
    x, y = (x0[:, None] + dx[None, :]).ravel(), (y0[:, None] + dy[None, :]).ravel()
    return point_field(fabric, scene, x, y, method).reshape(x0.size, W.size) @ W


def kernel_values(fabric, scene, method="closed"):
    return np.array([float(ff.stress(fabric, scene, [x], [y], method=method).yy[0, 0]) for x, y in AT])


SCENES = {
    "halfplane": (TILTED, lambda **k: ff.HalfPlane(angle=0.2, **k), ("closed", "spectral")),
    "layer": (TILTED, lambda **k: ff.Layer(thickness=6.0, base="no-slip", angle=0.2, **k), ("closed",)),
    "box": (ORTHO, lambda **k: ff.Box(width=10.0, thickness=6.0, base="frictionless", angle=0.2, **k), ("closed",)),
}


# every kernel in the half-plane's routes and a layer; in a box (its own image and Fourier parts) the mixtures
CASES = [(k, s) for k in ("halfplane", "layer") for s in SHAPES] + [("box", "gaussian"), ("box", "disk")]


@pytest.mark.parametrize("kind, shape", CASES)
def test_every_kernel_is_the_quadrature_of_the_point_field(kind, shape):
    fabric, make, methods = SCENES[kind]
    point, sensed = make(), make(sensor_width=WIDTH[shape], sensor_kernel=shape)
    for method in methods:
        got = kernel_values(fabric, sensed, method)
        want = brute(fabric, point, shape, WIDTH[shape], AT[:, 0], AT[:, 1])  # closed point field
        scale = float(ff.stress(fabric, point, [0.0], [1.0], method=method).yy[0, 0])
        np.testing.assert_allclose(got, want, rtol=0, atol=1e-10 * scale, err_msg=f"{kind} {method} {shape}")
        assert np.all(np.abs(got - kernel_values(fabric, point, method)) > 1e-5 * scale)  # the kernel does act


@pytest.mark.parametrize("shape", SHAPES)
def test_at_the_extremes_a_narrow_kernel_is_the_point_value_and_a_wide_one_stays_accurate(shape):
    point = ff.HalfPlane(angle=0.2)
    narrow = kernel_values(TILTED, ff.HalfPlane(angle=0.2, sensor_width=1e-7, sensor_kernel=shape))
    np.testing.assert_allclose(narrow, kernel_values(TILTED, point), rtol=1e-9)
    wide = 0.5 if shape in ("gaussian", "disk") else 1.8  # reach ~ the depth of the shallowest point (y = 1)
    if shape == "disk":
        wide = 0.9  # a grain of radius 0.9 at depth 1
    got = kernel_values(TILTED, ff.HalfPlane(angle=0.2, sensor_width=wide, sensor_kernel=shape))
    want = brute(TILTED, point, shape, wide, AT[:, 0], AT[:, 1])
    tol = {"disk": 2e-3, "gaussian": 1e-5}.get(shape, 1e-9)  # the mixtures' error at their widest (module doc)
    np.testing.assert_allclose(got, want, rtol=tol)


@pytest.mark.parametrize("kind, shape", [("halfplane", s) for s in SHAPES] + [("layer", "gaussian")])
def test_the_width_gradient_matches_finite_differences(kind, shape):
    w0, make = WIDTH[shape], SCENES[kind][1]

    def f(w):
        scene = make(sensor_width=w, sensor_kernel=shape)
        return ff.stress(TILTED, scene, np.array([0.3, 1.5]), np.array([2.0])).yy.sum()

    g = float(jax.jit(jax.grad(f))(w0))  # one program (an eager grad of a jit compiles two)
    h = 1e-4
    fd = (float(f(w0 + h)) - float(f(w0 - h))) / (2 * h)
    assert np.isfinite(g) and g == pytest.approx(fd, rel=1e-5, abs=1e-9)


def test_the_sensor_kernel_is_part_of_the_scene_in_every_form():
    scene = ff.Layer(thickness=5.0, base="no-slip", sensor_width=0.4, sensor_kernel="lucy")
    d = scene.to_dict()
    assert d["sensor_kernel"] == "lucy" and ff.scenes.scene_from_dict(d) == scene
    assert "lucy 0.4" in scene.describe()
    assert ff.scenes.scene_from_dict({"type": "halfplane"}).sensor_kernel == "box"  # old sidecars: a box
    with pytest.raises(ValueError, match="sensor_kernel must be one of box, tent"):
        ff.scenes.scene_from_dict({"type": "halfplane", "sensor_width": 1.0, "sensor_kernel": "cauchy"})
    with pytest.raises(ValueError, match="a gaussian sensor needs its sensor_width"):
        ff.stress(TILTED, ff.HalfPlane(sensor_kernel="gaussian"), [0.0], [1.0])
    with pytest.raises(ValueError, match="point-load half-plane route"):
        ff.stress(ORTHO, ff.HalfPlane(sensor_width=0.5, sensor_kernel="tent"), [0.0], [1.0], method="orthotropic")


def test_a_disk_must_lie_inside_the_packing():
    scene = ff.Layer(thickness=5.0, base="no-slip", sensor_width=0.5, sensor_kernel="disk")
    for depth in (0.3, 4.7):
        with pytest.raises(ValueError, match="a disk sensor of radius 0.5 at depth .* leaves the packing"):
            ff.Profiles.from_arrays([depth, depth], [0.0, 1.0], [1.0, 1.0], [0.1, 0.1], scene=scene)


def test_a_fit_with_the_experiments_kernel_recovers_the_fabric_and_a_box_does_not():
    truth = ff.Fabric(2.0, 0.0, 0.0, 1.0, 0.25, 0.0, 0.05, 0.0)
    depths, x = np.array([1.5, 2.5, 4.0]), np.linspace(-5, 5, 21)
    point = ff.HalfPlane()
    clean = brute(truth, point, "gaussian", 0.6, x[None, :], depths[:, None]).reshape(depths.size, x.size)
    err = 0.002 * clean.max() * np.ones_like(clean)
    noisy = clean + err * np.random.default_rng(4).standard_normal(clean.shape)

    def fitted(scene):
        data = ff.Profiles.from_arrays(np.repeat(depths, x.size), np.tile(x, depths.size), noisy.ravel(), err.ravel(),
                                       scene=scene)  # fmt: skip
        return ff.fit(data, family="incompressible-orthotropic")

    right = fitted(ff.HalfPlane(sensor_width=0.6, sensor_kernel="gaussian"))
    wrong = fitted(ff.HalfPlane(sensor_width=0.6))  # a box of the same width
    print(right.chi2 / right.dof, wrong.chi2 / wrong.dof, right.compare(truth))
    assert right.chi2 / right.dof < 1.6 and wrong.chi2 / wrong.dof > 3 * right.chi2 / right.dof
    # the truth's sigma_yy is the fitted one's: the half-plane determines it, not each moment (PHYSICS.md)
    np.testing.assert_allclose(right.predict(x, depths), clean, atol=3 * err.max())


def test_the_command_line_takes_the_kernel(tmp_path):
    import subprocess
    import sys

    x, d = np.linspace(-4, 4, 17), np.array([1.5, 3.0])
    scene = ff.HalfPlane(sensor_width=0.5, sensor_kernel="lucy")
    v = np.asarray(ff.stress(ff.Fabric.incompressible(kb1=0.1), scene, x, d).yy)
    data = ff.Profiles.from_arrays(np.repeat(d, x.size), np.tile(x, d.size), v.ravel(), 0.01 + 0 * v.ravel(),
                                   scene=ff.HalfPlane())  # fmt: skip
    data.to_csv(tmp_path / "p.csv")
    run = lambda *a: subprocess.run([sys.executable, "-m", "fabricfit", "fit", str(tmp_path / "p.csv"), *a],  # noqa: E731
                                    capture_output=True, text=True)  # fmt: skip
    ok = run("--scene", "halfplane", "--sensor-kernel", "lucy", "--sensor-width", "0.5", "--out", str(tmp_path / "r"))
    assert ok.returncode == 0, ok.stderr
    assert "'sensor_kernel': 'lucy'" in ok.stdout and "kb1            =  0.1 +/-" in ok.stdout  # the exact answer
    bad = run("--scene", "halfplane", "--sensor-kernel", "lucy")
    assert bad.returncode == 2 and "a lucy sensor needs its sensor_width" in bad.stderr


@pytest.mark.parametrize("shape", ["gaussian", "disk"])
def test_float32_stays_float32_and_close(shape):
    import jax.numpy as jnp

    f32 = ff.Fabric.from_array(jnp.asarray(TILTED.to_array(), jnp.float32))
    scene = ff.HalfPlane(angle=0.2, sensor_width=0.5, sensor_kernel=shape)
    x, d = jnp.linspace(-2, 2, 5, dtype=jnp.float32), jnp.asarray([1.0, 2.0], jnp.float32)
    s = ff.stress(f32, scene, x, d).yy
    want = np.asarray(ff.stress(TILTED, scene, np.asarray(x, float), np.asarray(d, float)).yy)
    assert s.dtype == jnp.float32 and np.max(np.abs(np.asarray(s) - want)) < 1e-5 * np.abs(want).max()


def test_the_sensor_rules_hold_in_every_entry_point():
    """A disk that leaves the packing is refused by stress() as by Profiles, also through a box's walls; a design's
    depths keep a disk inside; a gaussian wider than half a depth warns on the closed route (whose mixture is then
    inexact) and not on the spectral one; n_window is checked."""
    import warnings

    disk = ff.HalfPlane(sensor_width=3.0, sensor_kernel="disk")
    with pytest.raises(ValueError, match="a disk sensor of radius 3 at depth 2 leaves the packing"):
        ff.stress(TILTED, disk, [0.0], [2.0])
    box = ff.Box(width=6.0, thickness=8.0, sensor_width=1.0, sensor_kernel="disk")
    with pytest.raises(ValueError, match="reaches through the box's walls"):
        ff.Profiles.from_arrays([3.0] * 3, [-2.5, 0.0, 2.5], [1.0] * 3, [0.1] * 3, scene=box)
    d = ff.design({"kb1": 0.1, "kb3": 0.0}, ff.HalfPlane(sensor_width=2.0, sensor_kernel="disk"), n=3,
                  x=np.arange(-6.0, 7.0), depth_range=(0.3, 6.0), steps=5, starts=2)  # fmt: skip
    assert d.depths.min() >= 2.0 - 1e-9
    wide = ff.HalfPlane(sensor_width=1.5, sensor_kernel="gaussian")
    with pytest.warns(ff.ResolutionWarning, match="wider than half the shallowest depth"):
        ff.stress(TILTED, wide, [0.0], [2.0])
    with warnings.catch_warnings():
        warnings.simplefilter("error", ff.ResolutionWarning)
        ff.stress(TILTED, wide, [0.0], [2.0], method="spectral")
        ff.stress(TILTED, wide, [0.0], [3.0])
    for bad in (0, -1, 2.5, 65, True):
        with pytest.raises(ValueError, match=r"n_window must be an integer in \[1, 64\]"):
            ff.stress(TILTED, wide, [0.0], [3.0], n_window=bad)


def test_a_joint_report_names_each_datasets_scene_and_sensor():
    t = ff.Fabric.incompressible(kb1=0.1)
    x, d = np.linspace(-4, 4, 17), np.array([1.5, 3.0])
    sets = []
    for k in ("gaussian", "disk"):
        scene = ff.HalfPlane(sensor_width=0.4, sensor_kernel=k)
        v = np.asarray(ff.stress(t, scene, x, d).yy)
        sets.append(ff.Profiles.from_arrays(np.repeat(d, x.size), np.tile(x, d.size), v.ravel(), 0.01 + 0 * v.ravel(),
                                            scene=scene, name=k))  # fmt: skip
    report = ff.fit(sets, consistency=False).report()
    assert "(half-plane, angle 0, sensor gaussian 0.4)" in report and "(half-plane, angle 0, sensor disk 0.4)" in report
