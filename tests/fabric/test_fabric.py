import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import random_fabric

import fabricfit as ff
from fabricfit.fabric import FIELDS


def test_pytree_roundtrip_and_jit():
    f = ff.Fabric.incompressible(kb1=0.1, kb3=-0.1)
    leaves, tree = jax.tree_util.tree_flatten(f)
    assert len(leaves) == 8
    g = jax.tree_util.tree_unflatten(tree, leaves)
    assert g == f or np.allclose(g.to_array(), f.to_array())
    h = jax.jit(lambda fab: fab.scale(2.0))(f)
    np.testing.assert_allclose(h.to_array(), 2 * f.to_array())
    np.testing.assert_array_equal(ff.Fabric.from_array(f.to_array()).to_array(), f.to_array())


def test_vmap_over_a_batch_of_fabrics():
    batch = ff.Fabric.incompressible(kb1=jnp.linspace(-0.3, 0.3, 5), kb3=-0.1)
    m = jax.vmap(ff.stiffness)(batch)
    assert m.shape == (5, 3, 3)
    np.testing.assert_allclose(m[2], ff.stiffness(ff.Fabric.incompressible(kb1=0.0, kb3=-0.1)), atol=1e-15)


def test_family_constructors():
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2, kb2=0.05, kb4=0.01)
    np.testing.assert_allclose([f.k0, f.k1, f.k2], [2 * f.kb0, 2 * f.kb1, 2 * f.kb2], rtol=1e-15)
    g = ff.Fabric.with_ratio(0.25, kb0=2.0, kb1=0.3)
    np.testing.assert_allclose([g.k0, g.k1], [2.0 / 3.0, 0.1], rtol=1e-15)
    iso = ff.Fabric.isotropic(kb0=3.0, k0=1.5)
    assert float(iso.k0) == 1.5 and float(iso.kb0) == 3.0
    assert all(float(getattr(iso, n)) == 0 for n in FIELDS if n not in ("k0", "kb0"))


def test_from_density_matches_analytic_moments():
    # mu = (1 + a cos 2x + b sin 4x), k_perp = 1/2, k_par = 1, D = 1: kb0 = 1/2 int mu = pi (k_par-k_perp)...
    a, b = 0.4, 0.3
    f = ff.Fabric.from_density(lambda x: 1 + a * np.cos(2 * x) + b * np.sin(4 * x), 1.0, 0.5, 1.0, n=64)
    w = 0.5  # k_par - k_perp = k_perp = 0.5
    np.testing.assert_allclose(f.kb0, 0.5 * 2 * np.pi * w, rtol=1e-14)
    np.testing.assert_allclose(f.kb1, 0.5 * np.pi * a * w, rtol=1e-14)
    np.testing.assert_allclose(f.kb4, 0.125 * np.pi * b * w, rtol=1e-14)
    np.testing.assert_allclose([f.kb2, f.kb3], [0, 0], atol=1e-14)
    np.testing.assert_allclose(f.k0, f.kb0, rtol=1e-14)


def test_contacts_and_lattice_agree_and_delta_pair_moments():
    # a delta pair at a0: kb0 = 1, kb1 = cos 2a0, kb3 = cos 4a0 / 4 (the paper's example)
    a0 = 0.37
    f = ff.Fabric.lattice([a0], r=0.5)
    np.testing.assert_allclose(
        [f.kb0, f.kb1, f.kb2, f.kb3, f.kb4],
        [1, np.cos(2 * a0), np.sin(2 * a0), np.cos(4 * a0) / 4, np.sin(4 * a0) / 4],
        atol=1e-15,
    )
    # contacts counted once, at either orientation: same moments for alpha and alpha + pi
    angles = np.array([0.1, 1.2, 2.0])
    c1 = ff.Fabric.from_contacts(angles, 1.0, 0.4, 1.0, area=2.0)
    c2 = ff.Fabric.from_contacts(angles + np.pi, 1.0, 0.4, 1.0, area=2.0)
    np.testing.assert_allclose(c1.to_array(), c2.to_array(), atol=1e-15)
    lat = ff.Fabric.lattice(angles, weights=0.6 / 2.0 / 2, r=0.4)  # (k_par-k_perp) D^2/A/2 per pair
    np.testing.assert_allclose(c1.to_array(), lat.to_array(), atol=1e-15)


def test_rotation_turns_the_density():
    rng = np.random.default_rng(3)
    from _util import random_density

    mu, kp, kt, d = random_density(rng)
    phi = 0.41
    f = ff.Fabric.from_density(mu, kp, kt, d, n=512)
    shift = lambda fun: lambda a: fun(a - phi)
    g = ff.Fabric.from_density(*[shift(h) for h in (mu, kp, kt, d)], n=512)
    np.testing.assert_allclose(f.rotate(phi).to_array(), g.to_array(), rtol=1e-12, atol=1e-13)
    np.testing.assert_allclose(ff.fabric.rotate(f, 2 * np.pi).to_array(), f.to_array(), atol=1e-13)
    np.testing.assert_allclose(f.rotate(phi).rotate(-phi).to_array(), f.to_array(), atol=1e-14)


def test_rotating_a_fabric_rotates_its_stiffness():
    f = random_fabric(np.random.default_rng(5))
    phi = 0.3
    c, s = np.cos(phi), np.sin(phi)
    # Voigt rotation of stress for axes turned by phi (counter-clockwise in x, y)
    t = np.array([[c * c, s * s, -2 * s * c], [s * s, c * c, 2 * s * c], [s * c, -s * c, c * c - s * s]])
    m = np.asarray(ff.stiffness(f))
    # strain Voigt (2 exy) transforms with the inverse transpose
    te = np.linalg.inv(t).T
    expected = t @ m @ np.linalg.inv(te)
    np.testing.assert_allclose(ff.stiffness(f.rotate(phi)), expected, rtol=1e-12, atol=1e-13)


def test_bad_ratio_rejected():
    with pytest.raises(ValueError, match="r must lie"):
        ff.Fabric.with_ratio(1.0)
    with pytest.raises(ValueError, match="r must lie"):
        ff.Fabric.with_ratio(-0.1)
    with pytest.raises(ValueError, match="area"):
        ff.Fabric.from_contacts([0.0], 1.0, 0.5, 1.0, area=0.0)


def test_dictionary_round_trip_and_errors():
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.1).rotate(0.3)
    d = f.to_dict()
    assert set(d) == set(ff.fabric.FIELDS) and all(isinstance(v, float) for v in d.values())
    np.testing.assert_array_equal(ff.Fabric.from_dict(d).to_array(), f.to_array())
    with pytest.raises(ValueError, match="^sidecar: fabric: missing kb4"):
        ff.Fabric.from_dict({k: 0.0 for k in ff.fabric.FIELDS if k != "kb4"}, "sidecar: fabric")
    with pytest.raises(ValueError, match="unknown key 'kb5'"):
        ff.Fabric.from_dict({**d, "kb5": 0.0})
    with pytest.raises(ValueError, match="kb1 must be a finite number"):
        ff.Fabric.from_dict({**d, "kb1": float("nan")})
    with pytest.raises(ValueError, match="one fabric, not a batch"):
        ff.Fabric.from_array(np.ones((2, 8))).to_dict()


def test_axis_asymmetry_is_zero_exactly_for_fabrics_symmetric_about_the_axes():
    import jax.numpy as jnp

    f = ff.Fabric.with_ratio(0.3, kb1=0.2, kb3=-0.15)
    assert ff.fabric.axis_asymmetry(f) == 0.0 and ff.fabric.axis_asymmetry(f.rotate(np.pi / 2)) < 1e-15
    turned = f.rotate(np.pi / 8)  # kb2 = 0.2 sin(pi/4), kb4 = -0.15 sin(pi/2); |k0| + |kb0| = 3/7 + 1
    np.testing.assert_allclose(ff.fabric.axis_asymmetry(turned), 0.15 / (1 + 3 / 7), rtol=1e-12)
    np.testing.assert_allclose(ff.fabric.axis_asymmetry(turned, jnp), ff.fabric.axis_asymmetry(turned), rtol=1e-15)
