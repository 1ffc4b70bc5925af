"""Any stress component as the measurement (issue 27): sigma_xx, sigma_xy and the pressure beside sigma_yy, checked
against Flamant's closed forms, the horizontal force balance of a layer, and fits that recover a known fabric."""

import re

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.response import COMPONENTS, component_of

TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.1)
X = np.linspace(-4, 4, 41)
DEPTHS = np.array([1.0, 2.0, 3.0])


def data(component, scene=ff.HalfPlane(angle=0.2), noise=0.0, seed=0):
    v = np.asarray(component_of(ff.stress(TRUTH, scene, X, DEPTHS), component))
    err = 0.02 * np.abs(v).max() * np.ones_like(v)
    v = v + noise * err * np.random.default_rng(seed).standard_normal(v.shape)
    return ff.Profiles.from_arrays(np.repeat(DEPTHS, X.size), np.tile(X, DEPTHS.size), v.ravel(), err.ravel(),
                                   scene=scene, component=component)  # fmt: skip


def test_each_component_is_flamant_for_an_isotropic_half_plane():
    """sigma_rr = 2P cos(theta)/(pi r), so sigma_ab = 2P y x_a x_b/(pi r^4) (compression positive), the pressure
    their half trace; an unknown component is one line."""
    x, y = np.linspace(-3, 3, 13), np.array([0.5, 2.0])
    s = ff.stress(ff.Fabric.isotropic(), ff.HalfPlane(), x, y)
    X, Y = np.meshgrid(x, y)
    r4 = (X**2 + Y**2) ** 2
    want = {"sigma_xx": 2 * Y * X**2 / (np.pi * r4), "sigma_yy": 2 * Y**3 / (np.pi * r4),
            "sigma_xy": 2 * X * Y**2 / (np.pi * r4)}  # fmt: skip
    want["pressure"] = 0.5 * (want["sigma_xx"] + want["sigma_yy"])
    for c in COMPONENTS:
        np.testing.assert_allclose(np.asarray(component_of(s, c)), want[c], rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="unknown stress component 'sigma_zz'"):
        component_of(s, "sigma_zz")


def test_a_layer_passes_the_horizontal_force_through_its_shear():
    """Under an oblique load, int sigma_xy dx = P sin(angle) at every depth of a layer (horizontal balance), an
    invariant of the shear component independent of its computation."""
    scene = ff.Layer(thickness=3.0, base="no-slip", angle=0.3)
    x = np.linspace(-60, 60, 6001)
    s = np.asarray(ff.stress(ff.Fabric.with_ratio(0.4, kb1=0.2, kb3=-0.05), scene, x, np.array([0.7, 1.5, 2.6])).xy)
    np.testing.assert_allclose(s.sum(1) * (x[1] - x[0]), np.sin(0.3), rtol=2e-3)


@pytest.mark.parametrize("component", ["sigma_xx", "sigma_xy", "pressure"])
def test_a_fit_of_each_component_recovers_the_fabric(component):
    """Noise-free data of an oblique load: the fabric to 1e-8; noisy data: within 4 sigma."""
    exact = ff.fit(data(component), "incompressible-orthotropic", consistency=False)
    assert exact.converged and abs(exact.values["kb1"] - 0.2) < 1e-8 and abs(exact.values["kb3"] + 0.1) < 1e-8
    noisy = ff.fit(data(component, noise=1.0, seed=3), "incompressible-orthotropic", consistency=False)
    for name, want in (("kb1", 0.2), ("kb3", -0.1)):
        assert abs(noisy.values[name] - want) < 4 * noisy.errors[name], (component, name, noisy.values[name])


def test_a_joint_fit_of_two_components_and_the_files(tmp_path):
    """sigma_yy and sigma_xx of one experiment fitted jointly (one fabric, a force scale each); predict gives each
    dataset's own component; the CSV names the component and reads back equal; an unknown column is one line."""
    yy, xx = data("sigma_yy", noise=1.0, seed=1), data("sigma_xx", noise=1.0, seed=2)
    r = ff.fit([yy, xx], "incompressible-orthotropic", consistency=False)
    assert r.converged and [d["component"] for d in r.datasets] == ["sigma_yy", "sigma_xx"]
    single = ff.fit(yy, "incompressible-orthotropic", consistency=False)
    assert r.errors["kb3"] < single.errors["kb3"]  # the second component adds information
    want = np.asarray(ff.stress(r.fabric, ff.HalfPlane(angle=0.2), X - 0.0, DEPTHS).xx) * r.values["force_scale[1]"]
    # sigma_xx vanishes under the load (x = 0): there the two routes' zeros differ by rounding (-0.0 against 1e-81)
    np.testing.assert_allclose(r.predict(X, dataset=1), want, rtol=1e-10, atol=1e-14 * np.abs(want).max())
    path = tmp_path / "xx.csv"
    xx.to_csv(path)
    assert path.read_text().splitlines()[1] == "depth,x,sigma_xx,sigma_err"
    back = ff.Profiles.from_csv(path)
    assert back == xx and back.component == "sigma_xx"
    path.write_text(path.read_text().replace("sigma_xx", "sigma_zz"))
    with pytest.raises(ValueError, match=re.escape("expected header depth,x,sigma_yy|sigma_xx|sigma_xy|pressure")):
        ff.Profiles.from_csv(path)


def test_fit_many_refuses_groups_of_another_component():
    """fit_many compiles one model for every group: a group measuring another component is one line."""
    with pytest.raises(ValueError, match="measures sigma_xx, dataset 0 sigma_yy: fit_many needs one component"):
        ff.fit_many([data("sigma_yy"), data("sigma_xx")], "incompressible-orthotropic")


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
def test_the_layer_resolution_serves_every_component(base):
    """The layer's default resolution (chosen for sigma_yy's tolerance) gives sigma_xx and sigma_xy within 1e-9 of
    their peak too, against 8192 wavenumber nodes, under an oblique load (sigma_xx tends to a constant on a
    frictionless base: the hard case)."""
    f = ff.Fabric.with_ratio(0.4, kb1=0.2, kb3=-0.05)
    scene = ff.Layer(thickness=3.0, base=base, angle=0.3)
    x, d = np.linspace(-5, 5, 21), np.array([0.5, 1.5, 2.5])
    a, b = ff.stress(f, scene, x, d), ff.stress(f, scene, x, d, n_k=8192)
    for c in ("xx", "xy"):
        u, v = np.asarray(getattr(a, c)), np.asarray(getattr(b, c))
        assert np.abs(u - v).max() <= 1e-9 * np.abs(v).max(), (base, c)


def test_a_joint_fit_of_profiles_and_the_base_load_cells():
    """The base reaction of a layer is sigma_yy at depth = thickness, as a row of load cells of width 1 measures it
    (box sensors; the data averaged by brute-force quadrature of the point field, not by the scene's windows);
    fitted jointly with point profiles inside the layer, one fabric with r free is recovered within its errors, and
    the base row adds information about r."""
    from fabricfit.response import points_of, stress_points

    truth = ff.Fabric.with_ratio(0.5, kb1=0.2, kb3=-0.05)
    h, x, depths = 4.0, np.linspace(-6, 6, 17), np.array([1.0, 2.0, 3.0])
    point = ff.Layer(thickness=h, base="no-slip")
    t, w = np.polynomial.legendre.leggauss(24)
    px, py = (x[:, None] + 0.5 * t[None, :]).ravel(), np.full(x.size * t.size, h)
    res = point.resolution(truth, px, py, 1e-12)
    cells = (np.asarray(stress_points(truth, point, points_of(py, px), resolution=res).yy).reshape(x.size, -1)
             @ (0.5 * w))[None]  # fmt: skip
    inner = np.asarray(ff.stress(truth, point, x, depths).yy)

    def profiles(v, d, scene, seed):
        err = 0.01 * np.abs(v).max() * np.ones_like(v)
        noisy = v + err * np.random.default_rng(seed).standard_normal(v.shape)
        return ff.Profiles.from_arrays(np.repeat(d, x.size), np.tile(x, d.size), noisy.ravel(), err.ravel(),
                                       scene=scene)  # fmt: skip

    inside = profiles(inner, depths, point, 1)
    base = profiles(cells, np.array([h]), ff.Layer(thickness=h, base="no-slip", sensor_width=1.0), 2)
    joint = ff.fit([inside, base], "orthotropic", consistency=False, shared=("force_scale",))  # one load
    alone = ff.fit(inside, "orthotropic", consistency=False)
    assert joint.converged and joint.reduced_chi2 < 1.6
    for name, want in (("kb1", 0.2), ("kb3", -0.05), ("r", 0.5)):
        assert abs(joint.values[name] - want) < 4 * joint.errors[name], (name, joint.values[name], joint.errors[name])
    assert joint.errors["r"] < alone.errors["r"]


@pytest.mark.parametrize("name", ["isotropic", "1e-6 from boundary, rotated"])
def test_each_component_is_differentiable_at_isotropy_and_at_the_boundary(name):
    """The gradient of every component with respect to the eight moments against central finite differences, at the
    double root of isotropy (the potentials' series) and 1e-6 from the admissible boundary, under an oblique load
    seen through a sensor of finite width (the window averages' own branches)."""
    import jax

    from fabricfit.validation.accuracy import EXTREME_FABRICS

    m0 = np.asarray(EXTREME_FABRICS[name]().to_array())
    scene = ff.HalfPlane(angle=0.2, sensor_width=0.3)
    x, d = np.array([-1.0, 0.4, 2.5]), np.array([0.8, 2.0])
    for c in COMPONENTS:
        f = lambda m: component_of(ff.stress(ff.Fabric.from_array(m), scene, x, d), c).sum()  # noqa: B023, E731
        g = np.asarray(jax.grad(f)(m0))
        h = 1e-5 if name == "isotropic" else 1e-7  # fourth-order differences, well inside the 1e-6 margin

        def fd(e):
            one, two = float(f(m0 + h * e)) - float(f(m0 - h * e)), float(f(m0 + 2 * h * e)) - float(f(m0 - 2 * h * e))
            return (8 * one - two) / (12 * h)

        want = np.array([fd(e) for e in np.eye(8)])
        assert np.all(np.isfinite(g)), (name, c)
        np.testing.assert_allclose(g, want, rtol=0, atol=1e-6 * np.abs(want).max(), err_msg=f"{name} {c}")
