import inspect

import jax
import numpy as np

import fabricfit as ff


def test_every_public_name_has_a_docstring():
    for name in ff.__all__:
        obj = getattr(ff, name)
        assert inspect.getdoc(obj), f"fabricfit.{name} has no docstring"


def test_scene_pytree_roundtrip_through_jit():
    scene = ff.HalfPlane(force=2.0, angle=0.1)
    leaves, tree = jax.tree_util.tree_flatten(scene)
    assert len(leaves) == 3  # force, angle and the free surface's position (the widths are None)
    back = jax.tree_util.tree_unflatten(tree, leaves)
    assert back.force == 2.0 and back.angle == 0.1
    out = jax.jit(lambda s: s.force_vector())(scene)
    np.testing.assert_allclose(out, [2 * np.sin(0.1), 2 * np.cos(0.1)])


def test_upper_factor_closed_form_in_the_orthotropic_case():
    """Orthotropic: s = i sqrt(b + 2 sqrt(c)), q = -sqrt(c) with b = (2 S12 + S33)/S11, c = S22/S11."""
    for kb1, kb3 in [(0.2, -0.2), (-0.7, 0.0), (0.0, 0.0), (0.5, 0.2)]:
        S = np.asarray(ff.fabric.compliance(ff.Fabric.incompressible(kb1=kb1, kb3=kb3)))
        b, c = (2 * S[0, 1] + S[2, 2]) / S[0, 0], S[1, 1] / S[0, 0]
        s, q = ff.response.upper_factor(S)
        np.testing.assert_allclose(complex(s), 1j * np.sqrt(b + 2 * np.sqrt(c)), atol=1e-14)
        np.testing.assert_allclose(complex(q), -np.sqrt(c), atol=1e-14)


def test_upper_factor_gradient_at_the_double_root():
    """d(s, q)/dS is finite at isotropy (double root) and matches finite differences."""
    S0 = np.asarray(ff.fabric.compliance(ff.Fabric.isotropic()))

    def fun(v):
        S = jax.numpy.asarray(S0).at[0, 2].add(v[0]).at[2, 0].add(v[0]).at[1, 1].add(v[1])
        s, q = ff.response.upper_factor(S)
        return jax.numpy.real(s * (1 + 0.3j)) + jax.numpy.imag(q) + jax.numpy.real(q)

    g = jax.grad(fun)(jax.numpy.zeros(2))
    h = 1e-6
    fd = [
        (fun(jax.numpy.array([h, 0.0])) - fun(jax.numpy.array([-h, 0.0]))) / (2 * h),
        (fun(jax.numpy.array([0.0, h])) - fun(jax.numpy.array([0.0, -h]))) / (2 * h),
    ]
    np.testing.assert_allclose(g, fd, rtol=1e-7, atol=1e-9)


def test_every_response_works_under_jit_vmap_and_grad():
    theta = np.linspace(-1.2, 1.2, 9)
    batch = ff.Fabric.incompressible(kb1=np.linspace(-0.2, 0.2, 3), kb3=-0.2)
    for fun in (
        lambda f: ff.fullplane_polar(f, theta, angle=0.2).sigma_rr,
        lambda f: ff.halfplane_polar(f, theta, angle=0.2).omega,
        lambda f: ff.stiffness(f).ravel(),
        lambda f: ff.fabric.admissibility_margin(f)[None] * 1.0,
        lambda f: ff.fabric.reorientation(f, np.array([0.1, 0.2, 0.3]))[None],
    ):
        out = jax.jit(jax.vmap(fun))(batch)
        assert out.shape[0] == 3 and np.all(np.isfinite(out))
        g = jax.grad(lambda m: fun(ff.Fabric.from_array(m)).sum())(
            ff.Fabric.incompressible(kb1=0.1, kb3=-0.1).to_array()
        )
        assert np.all(np.isfinite(g))
    z = jax.jit(jax.vmap(ff.fabric.from_unconstrained))(np.zeros((4, 8)))
    assert np.all(np.asarray(jax.jit(ff.is_admissible)(z)))


def test_moments_given_as_python_floats_run_in_float64():
    """Fabric(k0=2.0, ...) of weakly typed Python floats (as FitResult.fabric builds it) computes in
    float64, like the named constructor: JAX's promotion of a weak float with float32 is float32,
    which once ran such fabrics in single precision (errors ~1e-8); only all-float32 moments run in float32."""
    import jax.numpy as jnp

    named = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    floats = ff.Fabric(**{k: float(getattr(named, k)) for k in ff.fabric.FIELDS})
    weak = ff.Fabric(**{k: jnp.asarray(float(getattr(named, k))) for k in ff.fabric.FIELDS})
    x, d = np.linspace(-3, 3, 31), np.array([0.5, 1.5])
    for scene in (ff.HalfPlane(angle=0.3), ff.HalfPlane()):
        ref = np.asarray(ff.sigma_yy(named, scene, x, d))
        for f in (floats, weak):
            out = ff.sigma_yy(f, scene, x, d)
            assert out.dtype == np.float64
            np.testing.assert_allclose(np.asarray(out), ref, rtol=1e-14, atol=1e-15)
    single = jax.tree_util.tree_map(lambda v: jnp.asarray(v, jnp.float32), named)
    assert ff.sigma_yy(single, ff.HalfPlane(), x, d).dtype == np.float32


def test_factorise_is_the_roots_once():
    """factorise(S) holds upper_factor(S), slowest_decay(S) and the roots' half-difference w: for a general
    fabric p1,2 = s/2 +- w are the two upper roots of the quartic (Im p > 0); at isotropy (double root) w = 1
    by convention (every caller takes its series branch there) and its derivative is finite."""
    from fabricfit.response.roots import abs2, factorise, quartic, root_gap, slowest_decay

    S = ff.fabric.compliance(ff.Fabric(2.1, 0.2, 0.1, 1.0, 0.15, 0.05, -0.08, 0.02))
    f = factorise(S)
    s, q = ff.response.upper_factor(S)
    assert complex(f.s) == complex(s) and complex(f.q) == complex(q)
    assert [float(v) for v in (f.beta, f.re_max, f.p_max)] == [float(v) for v in slowest_decay(S)]
    p = np.array([complex(f.s) / 2 + complex(f.w), complex(f.s) / 2 - complex(f.w)])
    a = np.asarray(quartic(S))
    np.testing.assert_allclose([np.polyval(np.r_[1.0, a], r) for r in p], 0, atol=1e-13)
    assert np.all(p.imag > 0)
    assert complex(root_gap(0j)) == 1 and np.isfinite(complex(jax.grad(lambda v: root_gap(v + 0j).real)(0.0)))
    assert float(abs2(3 + 4j)) == 25.0


def test_exp_pair_with_the_gap_given_is_the_same():
    """exp_pair with w precomputed (outside a loop over wavenumbers) equals it computed inside, in value and
    derivative, on both branches and at the double root."""
    from fabricfit.response.roots import exp_pair, root_gap

    lam = 1j * np.array([0.01, 0.5, 3.0, 40.0])
    for m, w2 in [(1j, 0.0j), (0.9j, 0.3 + 0.1j), (0.2 + 1.1j, -0.4 + 0.05j)]:
        for a, b in zip(exp_pair(lam, m, w2), exp_pair(lam, m, w2, root_gap(w2))):
            np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
        d = [jax.jvp(lambda t: exp_pair(lam, m, w2 + t, None if g else root_gap(w2 + t))[1], (0.0j,), (1.0 + 0j,))[1]
             for g in (True, False)]  # fmt: skip
        np.testing.assert_allclose(np.asarray(d[0]), np.asarray(d[1]), rtol=1e-14)


def test_exp_pair_against_its_closed_form():
    """exp_pair (gap given or not) against (e1 + e2)/2 and (e1 - e2)/(lam (p1 - p2)) in complex128, and at the double
    root against its Taylor coefficients: d EC/d w2 = e^{lam m} lam^2/2, d ES/d w2 = e^{lam m} lam^2/6."""
    from fabricfit.response.roots import exp_pair, root_gap

    lam = 1j * np.array([0.01, 0.5, 3.0, 40.0])
    for m, w2 in [(0.9j, 0.3 + 0.1j), (0.2 + 1.1j, -0.4 + 0.05j), (1j, 1e-3 + 0j)]:
        w = np.sqrt(complex(w2))
        e1, e2 = np.exp(lam * (m + w)), np.exp(lam * (m - w))
        for gap in (None, root_gap(w2)):
            ec, es = exp_pair(lam, m, w2, gap)
            np.testing.assert_allclose(np.asarray(ec), (e1 + e2) / 2, rtol=1e-12)
            np.testing.assert_allclose(np.asarray(es), (e1 - e2) / (lam * 2 * w), rtol=1e-10)
    m, em = 1j, np.exp(lam * 1j)
    for gap in (True, False):
        f = lambda t: exp_pair(lam, m, t, root_gap(t) if gap else None)  # noqa: E731
        (ec, es), (dec, des) = jax.jvp(f, (0.0j,), (1.0 + 0j,))
        np.testing.assert_allclose(np.asarray(ec), em, rtol=1e-14)
        np.testing.assert_allclose(np.asarray(es), em, rtol=1e-14)
        np.testing.assert_allclose(np.asarray(dec), em * lam**2 / 2, rtol=1e-12)
        np.testing.assert_allclose(np.asarray(des), em * lam**2 / 6, rtol=1e-12)
