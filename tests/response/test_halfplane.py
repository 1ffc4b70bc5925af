import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import assert_grad_close, fd_grad, random_fabric

import fabricfit as ff

X = np.linspace(-4.0, 4.0, 33)
DEPTHS = np.array([0.5, 1.0, 2.0, 3.0])


def flamant(x, y, P=1.0):
    return 2 * P * y**3 / (np.pi * (x**2 + y**2) ** 2)


@pytest.mark.parametrize("method,tol", [("closed", 1e-12), ("radial", 1e-12), ("spectral", 1e-11)])
def test_isotropic_half_plane_is_flamant(method, tol):
    for f in (ff.Fabric.isotropic(), ff.Fabric.isotropic(kb0=2.0, k0=0.3)):
        got = np.asarray(ff.sigma_yy(f, ff.HalfPlane(force=1.7), X, DEPTHS, method=method))
        want = flamant(X[None, :], DEPTHS[:, None], 1.7)
        assert np.max(np.abs(got - want) / want.max(axis=1, keepdims=True)) < tol


def test_shape_and_scalars():
    f = ff.Fabric.isotropic()
    assert ff.sigma_yy(f, ff.HalfPlane(), X, DEPTHS).shape == (4, 33)
    assert ff.sigma_yy(f, ff.HalfPlane(), 0.0, 1.0).shape == ()
    np.testing.assert_allclose(ff.sigma_yy(f, ff.HalfPlane(), 0.0, 1.0), 2 / np.pi, rtol=1e-14)
    surface = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), np.array([-1.0, 0.0, 1.0]), 0.0))
    assert surface[0] == 0 and surface[2] == 0 and np.isinf(surface[1])


def random_fabrics(n, seed=0):
    rng = np.random.default_rng(seed)
    return [random_fabric(rng, orthotropic=(i % 3 == 0)) for i in range(n)]


def test_two_routes_agree_on_random_fabrics_and_oblique_forces():
    x = np.linspace(-5, 5, 41)
    worst = 0.0
    for i, f in enumerate(random_fabrics(20)):
        scene = ff.HalfPlane(force=1.0, angle=0.6 * np.sin(i))
        a = np.asarray(ff.sigma_yy(f, scene, x, DEPTHS))
        b = np.asarray(ff.sigma_yy(f, scene, x, DEPTHS, method="spectral", n_k=1024))
        worst = max(worst, np.max(np.abs(a - b)) / np.max(np.abs(a)))
    assert worst < 1e-8, worst


def vertical_resultant(f, scene, depth, method, n=400):
    """int sigma_yy dx by Gauss-Legendre in x = y tan(t): an integral the routes never do themselves."""
    t, w = np.polynomial.legendre.leggauss(n)
    t = 0.5 * np.pi * t
    w = 0.5 * np.pi * w
    x = depth * np.tan(t)
    s = np.asarray(ff.sigma_yy(f, scene, x, depth, method=method))
    return np.sum(w * s * depth / np.cos(t) ** 2)


@pytest.mark.parametrize("method", ["radial", "spectral"])
def test_vertical_force_balance_at_every_depth(method):
    for i, f in enumerate(random_fabrics(6, seed=1)):
        angle = 0.0 if i % 2 == 0 else 0.4
        for depth in (0.3, 1.0, 7.0):
            if method == "spectral":  # the Fourier route is only resolved for |x|/y below ~20 at n_k = 512
                # 2001 points (spacing y/50, the field's width is ~y): both routes on the same nodes, so the sums
                # compare the routes point by point as 8001 did, at a quarter of the n_k = 2048 synthesis
                x = np.linspace(-20, 20, 2001) * depth
                s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=angle), x, depth, method=method, n_k=2048))
                rad = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=angle), x, depth))
                # the same truncated integral for both routes: compare them, the radial one is balanced below
                np.testing.assert_allclose(np.trapezoid(s, x), np.trapezoid(rad, x), rtol=1e-8)
            else:
                got = vertical_resultant(f, ff.HalfPlane(angle=angle), depth, method)
                np.testing.assert_allclose(got, np.cos(angle), rtol=1e-8)


def test_mirror_symmetry_for_orthotropic_fabric_and_vertical_force():
    rng = np.random.default_rng(4)
    for method in ("radial", "spectral"):
        f = random_fabric(rng, orthotropic=True)
        s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), X, DEPTHS, method=method))
        np.testing.assert_allclose(s, s[:, ::-1], rtol=1e-11, atol=1e-14)
        g = random_fabric(rng, orthotropic=False)
        sg = np.asarray(ff.sigma_yy(g, ff.HalfPlane(), X, DEPTHS, method=method))
        assert np.max(np.abs(sg - sg[:, ::-1])) > 1e-4 * np.max(sg)  # a non-orthotropic fabric is not symmetric


def test_scale_invariance_and_linearity_in_the_force():
    f = random_fabrics(1, seed=7)[0]
    a = ff.sigma_yy(f, ff.HalfPlane(angle=0.2), X, DEPTHS)
    np.testing.assert_allclose(
        ff.sigma_yy(f.scale(37.0), ff.HalfPlane(angle=0.2), X, DEPTHS), a, rtol=1e-12, atol=1e-13 * float(np.max(a))
    )
    np.testing.assert_allclose(
        ff.sigma_yy(f, ff.HalfPlane(force=2.5, angle=0.2), X, DEPTHS),
        2.5 * np.asarray(a),
        rtol=1e-13,
        atol=1e-13 * float(np.max(a)),
    )


def test_polar_form_matches_the_cartesian_spectral_route():
    f = random_fabrics(1, seed=8)[0]
    theta = np.linspace(-1.3, 1.3, 27)
    r = ff.halfplane_polar(f, theta, force=1.0, angle=0.3)
    np.testing.assert_allclose(r.sigma_tt, 0.0)
    syy = np.array(
        [ff.sigma_yy(f, ff.HalfPlane(angle=0.3), np.sin(t), np.cos(t), method="spectral", n_k=2048) for t in theta]
    )
    np.testing.assert_allclose(np.asarray(r.sigma_rr) * np.cos(theta) ** 2, syy, rtol=1e-9, atol=1e-12)
    # isotropic: r sigma_rr = 2 P cos(theta - angle) / pi and no reorientation
    iso = ff.halfplane_polar(ff.Fabric.isotropic(), theta, angle=0.3)
    np.testing.assert_allclose(iso.sigma_rr, 2 * np.cos(theta - 0.3) / np.pi, atol=1e-14)
    np.testing.assert_allclose(iso.omega, 0.0, atol=1e-15)


def test_reorientation_matches_the_strain_of_the_radial_stress():
    f = random_fabrics(1, seed=9)[0]
    theta = np.linspace(-1.0, 1.0, 5)
    r = ff.halfplane_polar(f, theta)
    S = np.asarray(ff.fabric.compliance(f))
    for t, srr, om in zip(theta, np.asarray(r.sigma_rr), np.asarray(r.omega)):
        n = np.array([np.sin(t), np.cos(t)])
        eps = S @ (-srr * np.array([n[0] ** 2, n[1] ** 2, n[0] * n[1]]))
        np.testing.assert_allclose(om, float(ff.fabric.reorientation(f, eps)), rtol=1e-12)


# ------------------------------------------------------------------ gradients
def near_boundary(rotated=False):
    x = 0.3
    f = ff.Fabric.incompressible(kb1=x, kb3=(2 * x * x - 1 + 1e-6) / 4)
    return f.rotate(0.4) if rotated else f


GRAD_POINTS = {
    "isotropic": lambda: ff.Fabric.isotropic(),
    "1e-8 from isotropic": lambda: ff.Fabric.incompressible(kb1=1e-8, kb3=-1e-8, kb2=1e-8),
    "random interior": lambda: random_fabrics(1, seed=11)[0],
    "1e-6 from boundary": near_boundary,
    "1e-6 from boundary, rotated": lambda: near_boundary(True),
}


@pytest.mark.parametrize("method", ["radial", "spectral"])
@pytest.mark.parametrize("point", list(GRAD_POINTS))
def test_gradient_matches_finite_differences(point, method):
    f0 = GRAD_POINTS[point]()
    x = np.linspace(-3, 3, 13)
    d = np.array([0.7, 1.5])
    wts = np.cos(np.arange(x.size))[None, :] * np.array([[1.0], [0.5]])

    @jax.jit
    def scalar(moments):
        s = ff.sigma_yy(ff.Fabric.from_array(moments), ff.HalfPlane(angle=0.2), x, d, method=method)
        return jnp.sum(wts * s)

    m0 = np.asarray(f0.to_array())
    g = jax.grad(scalar)(jnp.asarray(m0))
    g_fd = fd_grad(lambda m: float(scalar(jnp.asarray(m))), m0, h=1e-7)
    assert_grad_close(g, g_fd, 1e-6)


def test_gradients_with_respect_to_force_angle_and_positions_are_finite():
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    fun = lambda a, xx: ff.sigma_yy(f, ff.HalfPlane(angle=a), xx, jnp.array([1.0])).sum()
    ga, gx = jax.grad(fun, argnums=(0, 1))(0.1, jnp.linspace(-2, 2, 9))
    assert np.isfinite(ga) and np.all(np.isfinite(gx))
    np.testing.assert_allclose(
        ga,
        (float(fun(0.1 + 1e-6, jnp.linspace(-2, 2, 9))) - float(fun(0.1 - 1e-6, jnp.linspace(-2, 2, 9)))) / 2e-6,
        rtol=1e-7,
    )


def test_no_nan_on_the_admissible_boundary_and_for_stiff_anisotropy():
    for f in (
        ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1),
        ff.Fabric.lattice([0.2, 1.4], r=0.5),
        ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=2 / 3).rotate(0.1),
    ):
        for method in ("radial", "spectral"):
            s = ff.sigma_yy(f, ff.HalfPlane(angle=0.1), X, DEPTHS, method=method)
            g = jax.grad(
                lambda m: ff.sigma_yy(ff.Fabric.from_array(m), ff.HalfPlane(), X, DEPTHS, method=method).sum()
            )(f.to_array())
            assert np.all(np.isfinite(s)) and np.all(np.isfinite(g))


def test_jit_vmap_and_float32():
    batch = ff.Fabric.incompressible(kb1=jnp.linspace(-0.2, 0.2, 4), kb3=-0.2)
    out = jax.vmap(lambda f: ff.sigma_yy(f, ff.HalfPlane(), X, DEPTHS))(batch)
    assert out.shape == (4, 4, 33)
    np.testing.assert_allclose(
        out[1], ff.sigma_yy(jax.tree_util.tree_map(lambda v: v[1], batch), ff.HalfPlane(), X, DEPTHS), rtol=1e-13
    )
    f32 = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float32), ff.Fabric.incompressible(kb1=0.2, kb3=-0.2))
    for method in ("closed", "radial", "spectral"):
        s32 = ff.sigma_yy(
            f32,
            ff.HalfPlane(force=jnp.float32(1), angle=jnp.float32(0)),
            X.astype(np.float32),
            DEPTHS.astype(np.float32),
            method=method,
        )
        s64 = ff.sigma_yy(ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.HalfPlane(), X, DEPTHS)
        assert s32.dtype == jnp.float32
        assert np.max(np.abs(np.asarray(s32) - np.asarray(s64))) / np.max(np.asarray(s64)) < 1e-4


# ------------------------------------------------------------------ bad input
def test_bad_input_raises_one_line_errors():
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    cases = [
        (lambda: ff.sigma_yy(ff.Fabric.incompressible(kb3=0.3), ff.HalfPlane(), X, DEPTHS), "inadmissible"),
        (lambda: ff.sigma_yy(ff.Fabric.lattice([0.3]), ff.HalfPlane(), X, DEPTHS), "unstable"),
        (lambda: ff.sigma_yy(f, ff.HalfPlane(), X, np.array([1.0, -0.5])), "depth must be >= 0"),
        (lambda: ff.sigma_yy(f, ff.HalfPlane(), np.array([0.0, np.nan]), DEPTHS), "x contains NaN"),
        (lambda: ff.sigma_yy(f, ff.HalfPlane(), X, np.array([np.nan])), "depth contains NaN"),
        (lambda: ff.sigma_yy(f, ff.HalfPlane(angle=2.0), X, DEPTHS), "angle"),
        (lambda: ff.sigma_yy(f, ff.HalfPlane(), X, DEPTHS, method="fft"), "method"),
        (lambda: ff.halfplane_polar(ff.Fabric.incompressible(kb3=0.3), X), "inadmissible"),
        (lambda: ff.fullplane_polar(f, np.array([np.nan])), "theta contains NaN"),
    ]
    for call, msg in cases:
        with pytest.raises(ValueError, match=msg) as exc:
            call()
        assert "\n" not in str(exc.value)


def test_under_jit_bad_input_gives_nan_not_garbage():
    fun = jax.jit(lambda m, d: ff.sigma_yy(ff.Fabric.from_array(m), ff.HalfPlane(), X, d))
    good = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2).to_array()
    bad = ff.Fabric.incompressible(kb3=0.3, check=False).to_array()
    assert np.all(np.isnan(fun(bad, DEPTHS)))
    out = np.asarray(fun(good, jnp.array([1.0, -1.0])))
    assert np.all(np.isfinite(out[0])) and np.all(np.isnan(out[1]))


ERROR_MODEL_FABRICS = [
    ff.Fabric.isotropic(),
    ff.Fabric.incompressible(kb1=-0.7),
    ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1),
    ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.01),
    near_boundary(True),
]


@pytest.mark.parametrize("ratio", [3.0, 20.0])
def test_spectral_error_model(ratio):
    """At the node count the error model asks for, the spectral route is within 1e-11 of the
    radial route; below it, the call warns with the count it needs."""
    from fabricfit.response.quadrature import spectral_nodes_needed

    x = np.linspace(-ratio, ratio, 301)
    for f in ERROR_MODEL_FABRICS:
        need = spectral_nodes_needed(f, ratio)
        ref = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, 1.0, n_theta=4096))
        got = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, 1.0, method="spectral", n_k=need))
        assert np.max(np.abs(got - ref)) / ref.max() < 1e-11
        with pytest.warns(ff.ResolutionWarning, match=f"n_k={need // 2} < {need}"):
            coarse = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, 1.0, method="spectral", n_k=need // 2))
        assert np.max(np.abs(coarse - ref)) / ref.max() > 1e-9  # the warning is not a false alarm


@pytest.mark.parametrize("r", [0.1, 1e-2, 1e-3, 1e-4])
def test_radial_route_error_model_towards_the_rays(r):
    """The radial route's trapezoid error falls as e^{-2 n d}, d = min Im arctan p: at the n_theta that
    radial_nodes_needed gives for 1e-12 it matches the closed route to 1e-11, at half of it not, and an
    eager call below it warns (at r = 1e-4 the default 256 nodes err by 5 %)."""
    import warnings

    from fabricfit.response import quadrature

    f = ff.Fabric.with_ratio(r, kb1=0.0, kb3=-0.25)
    x, d = np.linspace(-3, 3, 121), np.array([1.0, 2.0])
    ref = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, d))
    need = quadrature.radial_nodes_needed(f, 1e-12)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, d, method="radial", n_theta=need))
    assert np.max(np.abs(s - ref)) <= 1e-11 * np.max(np.abs(ref))
    with pytest.warns(ff.ResolutionWarning, match=f"n_theta={need}"):
        coarse = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, d, method="radial", n_theta=need // 4))
    assert np.max(np.abs(coarse - ref)) > 1e-11 * np.max(np.abs(ref))
    with pytest.warns(ff.ResolutionWarning, match="radial route under-resolved"):
        ff.halfplane_polar(f, np.linspace(-1, 1, 5), n_theta=need // 4)


ORTHOTROPIC = {
    "isotropic": ff.Fabric.isotropic(),
    "Fig. 1": ff.Fabric.incompressible(kb1=0.2, kb3=-0.2),
    "square lattice r = 0.1 (admissible boundary)": ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1),
    "square lattice r = 0.001 (towards the rays)": ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.001),
    "1e-8 from isotropic": ff.Fabric.with_ratio(0.4, kb1=1e-8, kb3=-1e-8),
    "r = 0.3, vertical contacts": ff.Fabric.with_ratio(0.3, kb1=-0.5, kb3=0.1),
}


@pytest.mark.parametrize("name", list(ORTHOTROPIC))
def test_orthotropic_closed_form_equals_the_general_route_values_and_gradients(name):
    """The real closed form (P/pi) Pr sqrt(S + 2 Pr) y^3 / (x^4 + S x^2 y^2 + Pr^2 y^4) against the complex
    potentials, every component, to 1e-12; gradients with respect to the moments and the force too."""
    f = ORTHOTROPIC[name]
    x, d = np.linspace(-3, 3, 41), np.array([0.0, 0.3, 1.0, 2.5])
    scene = ff.HalfPlane(force=1.3)
    a = ff.stress(f, scene, x, d)
    b = ff.stress(f, scene, x, d, method="orthotropic")
    fin = np.isfinite(np.asarray(a.yy))
    assert np.array_equal(fin, np.isfinite(np.asarray(b.yy)))  # the same delta at the load point
    for u, v in zip(a, b):
        u, v = np.asarray(u), np.asarray(v)
        assert np.max(np.abs(u[fin] - v[fin])) <= 1e-12 * np.max(np.abs(u[fin]))

    def total(method):
        def fun(m, force):
            s = ff.stress(ff.Fabric.from_array(m), ff.HalfPlane(force=force), x, d[1:], method=method).yy
            return jnp.sum(s * jnp.cos(x))

        return jax.grad(fun, argnums=(0, 1))(f.to_array(), 1.3)

    (ga, pa), (gb, pb) = total("closed"), total("orthotropic")
    # the closed form is exact for axis-symmetric fabrics only: compare along the moments it keeps
    keep = np.array([True, True, False, True, True, False, True, False])  # k0 k1 kb0 kb1 kb3
    np.testing.assert_allclose(np.asarray(gb)[keep], np.asarray(ga)[keep], rtol=1e-10, atol=1e-12 * np.abs(ga).max())
    np.testing.assert_allclose(pb, pa, rtol=1e-12)


def test_orthotropic_route_refuses_what_it_cannot_do():
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    x, d = np.linspace(-1, 1, 5), np.array([1.0])
    with pytest.raises(ValueError, match="needs a vertical load"):
        ff.sigma_yy(f, ff.HalfPlane(angle=0.1), x, d, method="orthotropic")
    with pytest.raises(ValueError, match="needs k2 = kb2 = kb4 = 0"):
        ff.sigma_yy(f.rotate(0.2), ff.HalfPlane(), x, d, method="orthotropic")
    with pytest.raises(ValueError, match="point-load half-plane route"):
        ff.sigma_yy(f, ff.HalfPlane(sensor_width=0.1), x, d, method="orthotropic")


def test_orthotropic_fits_take_the_fast_route():
    from fabricfit.inverse import build_model

    x, d = np.linspace(-4, 4, 21), np.array([1.0, 2.0])
    s = np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), ff.HalfPlane(), x, d))
    data = ff.Profiles.from_arrays(d, x, s, 0.01, scene=ff.HalfPlane())
    assert build_model(data, "orthotropic").route == "orthotropic"
    assert build_model(data, "incompressible-orthotropic").route == "orthotropic"
    assert build_model(data, "rotated").route == "closed" and build_model(data, "general").route == "closed"
    assert build_model(data.replace(scene=ff.HalfPlane(angle=0.2)), "orthotropic").route == "closed"
    assert build_model(data.replace(scene=ff.HalfPlane(sensor_width=0.1)), "orthotropic").route == "closed"
    r = ff.fit(data, "incompressible-orthotropic", n_starts=1)
    np.testing.assert_allclose([r.values["kb1"], r.values["kb3"]], [0.2, -0.2], atol=1e-8)
