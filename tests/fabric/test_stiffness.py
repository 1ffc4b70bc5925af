import jax
import numpy as np
from _util import random_density

import fabricfit as ff


def slow_stiffness(mu, k_par, k_perp, D, n=1024):
    """M the slow way: quadrature of Q and P, omega from torque balance, sigma = (eps - Omega) Q + P eps."""
    a = np.arange(n) * 2 * np.pi / n
    w = 2 * np.pi / n
    muq = k_perp(a) * D(a) ** 2 * mu(a) * w
    mup = (k_par(a) - k_perp(a)) * D(a) ** 2 * mu(a) * w
    nv = np.stack([np.cos(a), np.sin(a)], -1)
    Q = np.einsum("c,ci,cj->ij", muq, nv, nv)
    P = np.einsum("c,ci,cj,ck,cl->ijkl", mup, nv, nv, nv, nv)
    M = np.zeros((3, 3))
    for col, (exx, eyy, gxy) in enumerate(np.eye(3)):
        eps = np.array([[exx, gxy / 2], [gxy / 2, eyy]])
        omega = ((Q[0, 0] - Q[1, 1]) * eps[0, 1] + Q[0, 1] * (eps[1, 1] - eps[0, 0])) / np.trace(Q)
        Om = np.array([[0.0, -omega], [omega, 0.0]])
        sig = (eps - Om) @ Q + np.einsum("ijkl,kl->ij", P, eps)
        assert abs(sig[0, 1] - sig[1, 0]) <= 1e-12 * np.abs(sig).max()  # torque balance = symmetric stress
        M[:, col] = [sig[0, 0], sig[1, 1], sig[0, 1]]
    return M


def test_closed_form_matches_tensor_integration_for_random_fabrics():
    rng = np.random.default_rng(0)
    worst = 0.0
    for i in range(120):
        dens = random_density(rng, orthotropic=(i % 4 == 0))
        f = ff.Fabric.from_density(*dens, n=1024)
        m_fast = np.asarray(ff.stiffness(f))
        m_slow = slow_stiffness(*dens)
        worst = max(worst, np.max(np.abs(m_fast - m_slow)) / np.max(np.abs(m_slow)))
    assert worst <= 1e-12, worst


def test_isotropic_lame_constants():
    f = ff.Fabric.isotropic(kb0=1.3, k0=0.7)
    lam, G = 1.3 / 4, 0.7 / 2 + 1.3 / 4
    np.testing.assert_allclose(ff.stiffness(f), [[lam + 2 * G, lam, 0], [lam, lam + 2 * G, 0], [0, 0, G]], atol=1e-15)


def test_fabric_tensors_from_moments():
    rng = np.random.default_rng(1)
    dens = random_density(rng)
    f = ff.Fabric.from_density(*dens, n=1024)
    n = 1024
    a = np.arange(n) * 2 * np.pi / n
    mu, kp, kt, D = dens
    muq = kt(a) * D(a) ** 2 * mu(a) * 2 * np.pi / n
    mup = (kp(a) - kt(a)) * D(a) ** 2 * mu(a) * 2 * np.pi / n
    nv = np.stack([np.cos(a), np.sin(a)], -1)
    Q, P = ff.fabric.fabric_tensors(f)
    np.testing.assert_allclose(Q, np.einsum("c,ci,cj->ij", muq, nv, nv), rtol=1e-12)
    np.testing.assert_allclose(P, np.einsum("c,ci,cj,ck,cl->ijkl", mup, nv, nv, nv, nv), rtol=1e-12, atol=1e-14)


def test_stress_strain_maps_and_reorientation():
    f = ff.Fabric.from_density(*random_density(np.random.default_rng(2)), n=512)
    eps = np.array([0.3, -0.2, 0.5])
    sig = ff.fabric.stress_from_strain(f, eps)
    np.testing.assert_allclose(ff.fabric.strain_from_stress(f, sig), eps, rtol=1e-12)
    np.testing.assert_allclose(ff.fabric.compliance(f) @ ff.stiffness(f), np.eye(3), atol=1e-12)
    Q, _ = ff.fabric.fabric_tensors(f)
    exy = eps[2] / 2
    expected = ((Q[0, 0] - Q[1, 1]) * exy + Q[0, 1] * (eps[1] - eps[0])) / np.trace(Q)
    np.testing.assert_allclose(ff.fabric.reorientation(f, eps), expected, rtol=1e-13)
    # no reorientation under any strain for an isotropic Q
    assert float(ff.fabric.reorientation(ff.Fabric.isotropic(), eps)) == 0.0


def test_frictionless_limit_is_continuous_and_differentiable():
    m0 = ff.stiffness(ff.Fabric.with_ratio(0.0, kb1=0.2, kb3=-0.1))
    m1 = ff.stiffness(ff.Fabric.with_ratio(1e-9, kb1=0.2, kb3=-0.1))
    assert np.all(np.isfinite(m0))
    np.testing.assert_allclose(m0, m1, atol=1e-8)
    g = jax.grad(lambda r: ff.stiffness(ff.Fabric.with_ratio(r, kb1=0.2, kb3=-0.1)).sum())(0.0)
    assert np.isfinite(g)
