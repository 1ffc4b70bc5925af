import warnings

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import assert_grad_close, fd_grad, random_fabric

import fabricfit as ff
from fabricfit.response import layer
from fabricfit.scenes import Resolution

FAB = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)


def fabrics():
    rng = np.random.default_rng(30)
    return [
        ff.Fabric.isotropic(),
        FAB,
        random_fabric(rng),
        ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1).rotate(0.2),
    ]


def resultant(f, scene, depth, reach=60.0, n=4001, **kw):
    """int sigma_yy dx over |x| <= reach*h on a sinh grid (dense under the load, trapezoid in t)."""
    h = float(scene.thickness)
    c = 0.005 * h
    t = np.linspace(-np.arcsinh(reach * h / c), np.arcsinh(reach * h / c), n)
    x = c * np.sinh(t)
    s = np.asarray(ff.sigma_yy(f, scene, x, depth, **kw))
    return np.trapezoid(s * c * np.cosh(t), t, axis=-1)


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
def test_force_balance_at_every_depth(base):
    depths = np.array([0.05, 0.3, 0.7, 1.0])
    for f in fabrics():
        for angle in (0.0, 0.4):
            scene = ff.Layer(thickness=1.0, base=base, angle=angle)
            got = resultant(f, scene, depths, rtol=1e-10)
            # beyond |x| = 60 h the layer field decays faster than y^3/x^4: the truncation is < 1e-6
            np.testing.assert_allclose(got, np.cos(angle), atol=2e-6)


def test_transfer_matrix_and_modal_solutions_agree():
    y = jnp.array([0.0, 0.25, 0.8, 1.0])
    for f in fabrics():
        S = ff.fabric.compliance(f)
        s, q = ff.response.upper_factor(S)
        for base in ff.scenes.BASES:
            for k in (0.2, 0.6, 1.5):
                a = layer.transfer_reflected(S, s, q, k, 1.0, y, base, jnp.asarray(-0.3), jnp.asarray(-1.0))
                b = layer.modal_reflected(S, s, q, k, 1.0, y, base, jnp.asarray(-0.3), jnp.asarray(-1.0))
                for u, v in zip(a, b):
                    np.testing.assert_allclose(u, v, atol=1e-13)


def test_deep_layer_tends_to_the_half_plane():
    for h in (1e2, 1e4):
        x = np.linspace(-0.05, 0.05, 21) * h
        d = np.array([0.001, 0.01]) * h
        for f in fabrics():
            a = np.asarray(ff.sigma_yy(f, ff.Layer(thickness=h, angle=0.2), x, d))
            b = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.2), x, d))
            assert np.max(np.abs(a - b) / np.abs(b).max(axis=1, keepdims=True)) < 1e-6


def test_bases_differ_near_the_base_and_agree_near_the_top():
    x = np.linspace(-3, 3, 61)
    ns = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0, "no-slip"), x, np.array([0.02, 1.0])))
    fr = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0, "frictionless"), x, np.array([0.02, 1.0])))
    near_top = np.max(np.abs(ns[0] - fr[0])) / ns[0].max()
    near_base = np.max(np.abs(ns[1] - fr[1])) / ns[1].max()
    assert near_top < 1e-3 < 0.02 < near_base


def test_mirror_symmetry_and_rotated_fabric_asymmetry():
    x = np.linspace(-3, 3, 61)
    d = np.array([0.3, 0.9])
    sym = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0), x, d))
    np.testing.assert_allclose(sym, sym[:, ::-1], atol=1e-13)
    rot = np.asarray(ff.sigma_yy(FAB.rotate(0.3), ff.Layer(1.0), x, d))
    assert np.max(np.abs(rot - rot[:, ::-1])) > 1e-3
    # rotating the fabric one way and the force the other mirrors the response
    a = np.asarray(ff.sigma_yy(FAB.rotate(0.3), ff.Layer(1.0, angle=0.2), x, d))
    b = np.asarray(ff.sigma_yy(FAB.rotate(-0.3), ff.Layer(1.0, angle=-0.2), x, d))
    np.testing.assert_allclose(a, b[:, ::-1], atol=1e-13)


def test_frictionless_base_carries_no_horizontal_force():
    """A tangential load on a frictionless base: s_xx -> +-T/(2h) far away (it does not decay)."""
    T, h = 0.5 * np.sin(0.6), 2.0
    scene = ff.Layer(thickness=h, base="frictionless", force=0.5, angle=0.6)
    far = np.array([-40.0, 40.0]) * h
    sxx = np.asarray(ff.stress(FAB, scene, far, np.array([0.3, 1.0, 1.7]), rtol=1e-10).xx)
    np.testing.assert_allclose(sxx[:, 1], T / (2 * h), rtol=1e-3)
    np.testing.assert_allclose(sxx[:, 0], -T / (2 * h), rtol=1e-3)
    sxx_ns = np.asarray(ff.stress(FAB, ff.Layer(h, "no-slip", 0.5, 0.6), far, np.array([1.0]), rtol=1e-10).xx)
    assert np.max(np.abs(sxx_ns)) < 1e-3 * T / h


def test_traction_free_top_and_base_conditions():
    x = np.linspace(-2, 2, 9)
    st = ff.stress(FAB, ff.Layer(1.0, "frictionless", angle=0.3, load_width=0.2), x, np.array([0.0, 1.0]))
    np.testing.assert_allclose(np.asarray(st.xy)[1], 0.0, atol=1e-12)  # frictionless base: no shear
    outside = np.abs(x) > 0.1
    np.testing.assert_allclose(np.asarray(st.yy)[0, outside], 0.0, atol=1e-12)  # free top outside the load
    np.testing.assert_allclose(np.asarray(st.yy)[0, ~outside], np.cos(0.3) / 0.2, rtol=1e-10)


def test_extreme_thickness_ratios_stay_finite_and_balanced():
    for h_over_a in (1e-2, 1.0, 1e4):
        scene = ff.Layer(thickness=h_over_a, load_width=1.0)
        depths = np.array([1e-3, 0.5, 1.0]) * h_over_a
        reach = max(3.0, 30 * h_over_a)
        x = np.linspace(-reach, reach, 3001)
        s = np.asarray(ff.sigma_yy(FAB, scene, x, depths, rtol=1e-9))
        assert np.all(np.isfinite(s))
        if h_over_a <= 1:
            np.testing.assert_allclose(np.trapezoid(s, x, axis=1), 1.0, atol=2e-4)
    # a layer much thinner than the load passes the pressure P/a straight down
    s = np.asarray(
        ff.sigma_yy(
            FAB, ff.Layer(thickness=0.01, load_width=1.0), np.array([0.0, 0.3]), np.array([0.005, 0.01]), rtol=1e-10
        )
    )
    np.testing.assert_allclose(s, 1.0, atol=1e-3)


def test_point_load_recovered_as_widths_vanish():
    x = np.linspace(-2, 2, 21)
    d = np.array([0.5, 1.0])
    point = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0), x, d))
    tiny = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0, load_width=1e-7, sensor_width=1e-7), x, d))
    np.testing.assert_allclose(tiny, point, atol=1e-11)
    hp = np.asarray(ff.sigma_yy(FAB, ff.HalfPlane(load_width=1e-7, sensor_width=1e-7), x, d))
    np.testing.assert_allclose(hp, np.asarray(ff.sigma_yy(FAB, ff.HalfPlane(), x, d)), atol=1e-11)


def test_windows_match_brute_force_averages():
    """Load footprint and sensor window against dense Gauss-Legendre averages of the point field."""
    a, dw = 0.6, 0.3
    x = np.linspace(-2, 2, 9)
    d = np.array([0.1, 0.8])
    got = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0, load_width=a, sensor_width=dw), x, d))
    t, w = np.polynomial.legendre.leggauss(60)
    shifts = (0.5 * a * t[:, None] + 0.5 * dw * t[None, :]).ravel()
    wts = (0.25 * w[:, None] * w[None, :]).ravel()
    dense = np.asarray(ff.sigma_yy(FAB, ff.Layer(1.0), (x[None, :] + shifts[:, None]).ravel(), d)).reshape(
        2, len(shifts), len(x)
    )
    np.testing.assert_allclose(got, np.einsum("s,dsx->dx", wts, dense), atol=1e-9)


def test_gradients_match_finite_differences():
    x = np.linspace(-2, 2, 9)
    d = np.array([0.3, 0.95])
    w = np.cos(np.arange(9))[None, :] * np.array([[1.0], [0.4]])

    @jax.jit
    def scalar(v):
        f = ff.Fabric.from_array(v[:8])
        scene = ff.Layer(thickness=v[8], base="no-slip", angle=v[9], load_width=v[10], sensor_width=0.1)
        return jnp.sum(w * ff.sigma_yy(f, scene, x, d, n_k=768))

    for f0 in (ff.Fabric.isotropic(), ff.Fabric.incompressible(kb1=0.3, kb3=(2 * 0.09 - 1 + 1e-6) / 4).rotate(0.3)):
        v0 = np.concatenate([np.asarray(f0.to_array()), [1.3, 0.2, 0.25]])
        g = jax.jit(jax.grad(scalar))(jnp.asarray(v0))  # one program (an eager grad of a jit compiles two)
        assert_grad_close(g, fd_grad(lambda v: float(scalar(jnp.asarray(v))), v0, h=1e-7), 1e-6)


def test_bad_input():
    x = np.linspace(-1, 1, 5)
    cases = [
        (lambda: ff.sigma_yy(FAB, ff.Layer(1.0), x, np.array([0.5, 1.5])), "depth must lie in"),
        (lambda: ff.sigma_yy(FAB, ff.Layer(0.0), x, 0.0), "thickness must be > 0"),
        (lambda: ff.sigma_yy(FAB, ff.Layer(-1.0), x, 0.0), "thickness must be > 0"),
        (lambda: ff.sigma_yy(FAB, ff.Layer(1.0, load_width=-0.1), x, 0.5), "load_width must be > 0"),
        (lambda: ff.sigma_yy(FAB, ff.HalfPlane(sensor_width=0.0), x, 0.5), "sensor_width must be > 0"),
        (lambda: ff.Layer(1.0, base="rough"), "unknown base"),
        (lambda: ff.sigma_yy(FAB, ff.Layer(1.0), x, 0.5, method="radial"), "radial"),
        (lambda: ff.sigma_yy(FAB, ff.Layer(1.0), x, 0.5, rtol=2.0), "rtol"),
    ]
    for call, msg in cases:
        with pytest.raises(ValueError, match=msg) as exc:
            call()
        assert "\n" not in str(exc.value)


def test_under_resolved_layer_warns_and_rtol_resolves():
    scene = ff.Layer(thickness=0.05)
    x = np.linspace(-3, 3, 41)
    with pytest.warns(ff.ResolutionWarning, match="n_k=512 <"):
        ff.sigma_yy(FAB, scene, x, np.array([0.05]))
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        ff.sigma_yy(FAB, scene, x, np.array([0.05]), rtol=1e-8)


def test_the_transfer_solver_runs_on_every_node_that_needs_it_and_nowhere_else_matters():
    """transfer_nodes: the nodes with k h max|p| < 1 (the transfer solver's; k = u / h, u = x tail / min Im p, in
    floating point as layer_stress forms it) lie in its leading count for every fabric (isotropic, anisotropic,
    near the low-friction rays), thickness and tail, composite rules included (n_k = 3073 puts a node exactly on
    x = 1/8); below the lowest tier every node of the rule; and the stress on that prefix equals the stress with the
    transfer solver on every node (to rounding), also where a node sits on the bound."""
    from fabricfit.response.quadrature import gauss_legendre01
    from fabricfit.response.roots import slowest_decay

    fabs = fabrics() + [ff.Fabric.with_ratio(0.002, kb0=1.0, kb1=0.1, kb3=-0.2)]
    decays = [tuple(float(v) for v in slowest_decay(ff.fabric.compliance(f))) for f in fabs]  # once a fabric
    for n_k in (256, 1024, 3073, 4096):
        x = gauss_legendre01(n_k)[0]
        assert layer.transfer_nodes(n_k, layer.tail_tier(7.9)) == x.size
        for tail in (8.0, 20.0, 32.0, 40.0):
            n = layer.transfer_nodes(n_k, layer.tail_tier(tail))
            assert n < x.size / 2
            for f, (beta, _, pmax) in zip(fabs, decays):
                for h in (1.0, 49.0, 1e-3):
                    k = (tail / beta) * x / h
                    small = k * h * pmax < 1.0
                    assert small.any() and not small[n:].any(), (n_k, tail, h, f)
    xs, depth = jnp.linspace(-3, 3, 41), jnp.asarray([0.05, 0.5, 1.0])
    cases = [(f, ff.Layer(thickness=1.0, base="no-slip", angle=0.3, sensor_width=0.1), 512, 36.0) for f in fabs]
    cases.append((ff.Fabric.isotropic(), ff.Layer(thickness=49.0, base="no-slip"), 3073, 8.0))  # a node on the bound
    for f, scene, n_k, tail in cases:
        d = depth * float(scene.thickness)
        part = layer.layer_stress(f, scene, xs, d, scene.resolution_for(n_k, tail), 8)
        every = layer.layer_stress(f, scene, xs, d, Resolution(n_k, tail, None), 8)  # no tier: every node
        for a, b in zip(part, every):
            np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=0, atol=1e-13 * float(np.max(np.abs(b))))
