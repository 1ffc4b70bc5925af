import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import random_fabric

import fabricfit as ff


def test_orthotropic_bound_of_the_paper():
    """2 (kb1/kb0)^2 - 1 <= 4 kb3/kb0 <= 1, |kb1| <= kb0, reproduced on a grid."""
    xs = np.linspace(-1.2, 1.2, 61)
    ys = np.linspace(-1.5, 1.5, 61)
    X, Y = np.meshgrid(xs, ys)
    f = ff.Fabric.incompressible(kb1=X, kb3=Y / 4, check=False)
    got = np.asarray(ff.is_admissible(f, tol=0.0))
    want = (np.abs(X) <= 1) & (2 * X**2 - 1 <= Y + 1e-12) & (Y <= 1 + 1e-12)
    # points exactly on the boundary are numerically ambiguous: exclude a thin band
    band = (np.abs(2 * X**2 - 1 - Y) < 1e-9) | (np.abs(Y - 1) < 1e-9) | (np.abs(np.abs(X) - 1) < 1e-9)
    assert np.array_equal(got[~band], want[~band])


def test_fig1_fabrics_are_admissible_although_their_truncated_series_is_negative():
    for kb1, kb3 in [(-0.2, -0.2), (0.0, -0.2), (0.2, -0.2), (-0.7, 0.0)]:
        f = ff.Fabric.incompressible(kb1=kb1, kb3=kb3)
        assert bool(ff.is_admissible(f)) and bool(ff.fabric.is_stable(f))
    a = np.linspace(0, 2 * np.pi, 1000)
    assert np.min(2 + 16 * (-0.2) * np.cos(4 * a)) < 0  # truncated 2 pi mu_P goes negative


@pytest.mark.parametrize("angles", [[0.3], [0.0, np.pi / 2], [np.pi / 4, 3 * np.pi / 4], [0.2, 1.1]])
def test_delta_pair_lattices_lie_on_the_boundary(angles):
    f = ff.Fabric.lattice(angles, r=0.5)
    m = float(ff.fabric.admissibility_margin(f))
    assert abs(m) < 1e-14
    assert bool(ff.is_admissible(f))


def test_three_pairs_are_interior_and_densities_always_admissible():
    f = ff.Fabric.lattice([0.0, np.pi / 3, 2 * np.pi / 3])
    assert float(ff.fabric.admissibility_margin(f)) > 0.1
    np.testing.assert_allclose(
        np.asarray(f.to_array())[[1, 2, 4, 5, 6, 7]], 0, atol=1e-15
    )  # n = 3 at 60 deg: isotropic
    rng = np.random.default_rng(0)
    for _ in range(50):
        g = random_fabric(rng, strength=2.0)
        assert float(ff.fabric.admissibility_margin(g)) > 0
        assert bool(ff.fabric.is_stable(g))


def test_outside_points_have_negative_margin():
    assert float(ff.fabric.admissibility_margin(ff.Fabric.incompressible(kb3=0.3, check=False))) < 0  # 4 kb3 > kb0
    assert (
        float(ff.fabric.admissibility_margin(ff.Fabric.incompressible(kb1=0.6, kb3=-0.2, check=False))) < 0
    )  # below 2x^2 - 1
    bad_q = ff.Fabric.incompressible(kb1=0.1).replace(k1=2.5)  # |k1| > k0
    assert float(ff.fabric.admissibility_margin(bad_q)) < 0
    assert float(ff.fabric.admissibility_margin(ff.Fabric.isotropic(kb0=-1.0, check=False))) < 0


def test_stability():
    assert not bool(ff.fabric.is_stable(ff.Fabric.lattice([0.3], r=0.5)))  # columnar: no shear resistance
    assert not bool(ff.fabric.is_stable(ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.0)))  # r -> 0 n = 2 lattice
    assert bool(ff.fabric.is_stable(ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1)))
    assert not bool(ff.fabric.is_stable(ff.Fabric.isotropic().replace(kb3=-3.0)))  # outside, and unstable
    assert float(ff.fabric.stability_margin(ff.Fabric.isotropic())) > 0


def test_bijection_round_trip_and_preimages():
    rng = np.random.default_rng(1)
    for _ in range(100):
        z = rng.normal(size=8) * 2
        f = ff.fabric.from_unconstrained(z)
        np.testing.assert_allclose(ff.fabric.to_unconstrained(f), z, rtol=1e-12, atol=1e-12)
    # every admissible interior point has a preimage that maps back onto it
    for _ in range(100):
        g = random_fabric(rng, strength=2.0)
        z = ff.fabric.to_unconstrained(g)
        assert np.all(np.isfinite(z))
        np.testing.assert_allclose(ff.fabric.from_unconstrained(z).to_array(), g.to_array(), rtol=1e-12, atol=1e-13)


def test_bijection_maps_random_and_huge_vectors_into_the_admissible_stable_set():
    rng = np.random.default_rng(2)
    z = np.concatenate(
        [rng.normal(size=(5000, 8)) * 3, rng.standard_cauchy(size=(4000, 8)) * 100, rng.normal(size=(1000, 8)) * 1e6]
    )
    f = ff.fabric.from_unconstrained(z)
    assert np.all(np.asarray(ff.is_admissible(f)))
    inner = np.all(np.abs(z) < 30, axis=1)
    assert np.all(np.asarray(ff.fabric.is_stable(jax.tree_util.tree_map(lambda v: v[inner], f))))


def test_bijection_jacobian_is_finite_everywhere():
    jac = jax.jacfwd(lambda z: ff.fabric.from_unconstrained(z).to_array())
    rng = np.random.default_rng(3)
    for z in [np.zeros(8), rng.normal(size=8), rng.normal(size=8) * 1e3, np.full(8, 1e8), np.full(8, -50.0)]:
        assert np.all(np.isfinite(np.asarray(jac(jnp.asarray(z)))))
    jac_inv = jax.jacfwd(lambda a: ff.fabric.to_unconstrained(ff.Fabric.from_array(a)))
    assert np.all(np.isfinite(np.asarray(jac_inv(ff.Fabric.isotropic().to_array()))))


def test_the_closed_form_predicates_agree_with_the_eigenvalue_margins():
    """is_admissible / is_stable (LDL pivots, no eigensolver) against their definitions by
    eigenvalues (admissibility_margin >= -tol, stability_margin > tol), on random moments (most
    inadmissible) and on points within 1e-12 and 1e-7 of the admissible boundary."""
    from fabricfit.fabric.admissible import admissibility_margin, stability_margin

    rng = np.random.default_rng(5)
    m = rng.normal(size=(50000, 8))
    m[:, 0], m[:, 3] = np.abs(m[:, 0]) + 0.5, np.abs(m[:, 3]) + 0.5
    edge = np.asarray(ff.fabric.from_unconstrained(rng.normal(size=(20000, 8)) * 40).to_array())
    for arr in (m, edge * (1 + 1e-12 * rng.normal(size=edge.shape)), edge * (1 - 1e-7 * rng.normal(size=edge.shape))):
        f = ff.Fabric.from_array(jnp.asarray(arr))
        for tol in (0.0, 1e-9, 1e-3):
            np.testing.assert_array_equal(ff.is_admissible(f, tol), admissibility_margin(f) >= -tol)
        np.testing.assert_array_equal(ff.fabric.is_stable(f), stability_margin(f) > ff.fabric.admissible.STABILITY_TOL)
