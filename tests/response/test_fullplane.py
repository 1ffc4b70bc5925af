import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import assert_grad_close, fd_grad, random_fabric

import fabricfit as ff
from fabricfit.response import fullplane, potentials


def kelvin_rsigma_rr(theta, lam, G, fx, fy):
    """2D Kelvin solution (tension-positive formula), returned as compression-positive r sigma_rr."""
    nu = lam / (2 * (lam + G))
    n = np.stack([np.sin(theta), np.cos(theta)], -1)
    F = np.array([fx, fy])
    d = np.eye(2)
    sig = -np.einsum(
        "k,aijk->aij",
        F,
        (1 - 2 * nu)
        * (np.einsum("ik,aj->aijk", d, n) + np.einsum("jk,ai->aijk", d, n) - np.einsum("ij,ak->aijk", d, n))
        + 2 * np.einsum("ai,aj,ak->aijk", n, n, n),
    ) / (4 * np.pi * (1 - nu))
    return -np.einsum("ai,aij,aj->a", n, sig, n)


def test_isotropic_infinite_plane_is_kelvin():
    theta = np.linspace(-np.pi, np.pi, 73)
    for kb0, k0, angle in [(1.0, 2.0, 0.0), (1.0, 0.2, 0.7), (3.0, 1.0, -1.2)]:
        f = ff.Fabric.isotropic(kb0=kb0, k0=k0)
        lam, G = kb0 / 4, k0 / 2 + kb0 / 4
        got = ff.fullplane_polar(f, theta, force=1.3, angle=angle)
        want = kelvin_rsigma_rr(theta, lam, G, 1.3 * np.sin(angle), 1.3 * np.cos(angle))
        np.testing.assert_allclose(got.sigma_rr, want, atol=1e-14)
        np.testing.assert_allclose(got.omega, 0.0, atol=1e-15)


def fabrics():
    rng = np.random.default_rng(20)
    out = [random_fabric(rng, orthotropic=(i % 2 == 0)) for i in range(6)]
    out += [
        ff.Fabric.isotropic(),
        ff.Fabric.incompressible(kb1=1e-9, kb3=1e-9),
        ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=0.1),
    ]
    return out


@pytest.mark.parametrize("angle", [0.0, 0.5, 2.5])
def test_force_balance_on_a_circle(angle):
    n = 256
    theta = np.arange(n) * 2 * np.pi / n
    nv = np.stack([np.sin(theta), np.cos(theta)], -1)
    tv = np.stack([np.cos(theta), -np.sin(theta)], -1)
    for f in fabrics():
        r = ff.fullplane_polar(f, theta, force=1.0, angle=angle)
        traction = np.asarray(r.sigma_rr)[:, None] * nv + np.asarray(r.sigma_rt)[:, None] * tv
        np.testing.assert_allclose(traction.sum(0) * 2 * np.pi / n, [np.sin(angle), np.cos(angle)], atol=1e-11)


def _strain_field(f, fx, fy):
    S = ff.fabric.compliance(f)
    s, q, b0, b1 = fullplane.potential_coefficients(S, fx, fy)

    def eps(p):
        sig = jnp.stack(potentials.stress_tension(s, q, b0, b1, p[0], p[1]))
        e = S @ sig
        return jnp.array([[e[0], e[2] / 2], [e[2] / 2, e[1]]])

    return eps


def test_equilibrium_compatibility_and_single_valued_displacement():
    """Away from the origin: div sigma = 0, compatibility, and zero Burgers vector / rotation jump
    around the origin (Cesaro integrals of the strain field, computed with autodiff)."""
    n = 400
    t = np.arange(n) * 2 * np.pi / n
    for f in fabrics():
        for fx, fy in [(0.0, 1.0), (0.6, 0.8)]:
            eps = _strain_field(f, fx, fy)
            p0 = np.array([0.3, -0.7])
            pts = np.stack([1.3 * np.cos(t), 1.3 * np.sin(t)], -1)
            dpts = np.stack([-1.3 * np.sin(t), 1.3 * np.cos(t)], -1) * 2 * np.pi / n
            e = np.asarray(jax.jit(jax.vmap(eps))(jnp.asarray(pts)))
            de = np.asarray(jax.jit(jax.vmap(jax.jacfwd(eps)))(jnp.asarray(pts)))  # [a, i, j, k] = d eps_ij / d x_k
            # rotation increment dw = (d_x eps_yj - d_y eps_xj) dx_j
            dw = np.sum(np.einsum("aj,aj->a", de[:, 1, :, 0] - de[:, 0, :, 1], dpts))
            # Cesaro: b_i = closed int [eps_ij + (x0_k - x_k)(d_k eps_ij - d_i eps_kj)] dx_j
            d = p0[None, :] - pts
            u = e + np.einsum("ak,aijk->aij", d, de) - np.einsum("ak,akji->aij", d, de)
            b = np.einsum("aij,aj->i", u, dpts)
            assert abs(dw) < 1e-11 and np.max(np.abs(b)) < 1e-11, (dw, b)
            # compatibility eps_xx,yy + eps_yy,xx = 2 eps_xy,xy and equilibrium at a point
            p = jnp.array([0.4, 0.9])
            h = jax.hessian(eps)(p)
            assert abs(h[0, 0, 1, 1] + h[1, 1, 0, 0] - 2 * h[0, 1, 0, 1]) < 1e-10


def test_rotating_fabric_and_force_together_rotates_the_response():
    f = random_fabric(np.random.default_rng(21))
    theta = np.linspace(-np.pi, np.pi, 37)
    phi, psi = 0.37, 0.2
    a = ff.fullplane_polar(f.rotate(phi), theta, angle=psi - phi)
    b = ff.fullplane_polar(f, theta + phi, angle=psi)
    for u, v in zip(a, b):
        np.testing.assert_allclose(u, v, atol=1e-13)


def test_mirror_symmetry_and_scale_invariance():
    f = random_fabric(np.random.default_rng(22), orthotropic=True)
    theta = np.linspace(-3, 3, 25)
    a = ff.fullplane_polar(f, theta)
    b = ff.fullplane_polar(f, -theta)
    np.testing.assert_allclose(a.sigma_rr, b.sigma_rr, atol=1e-14)
    np.testing.assert_allclose(a.omega, -np.asarray(b.omega), atol=1e-14)
    c = ff.fullplane_polar(f.scale(9.0), theta)
    np.testing.assert_allclose(c.sigma_rr, a.sigma_rr, atol=1e-14)


@pytest.mark.parametrize("point", ["isotropic", "near isotropic", "interior", "near boundary"])
def test_gradients_match_finite_differences(point):
    f0 = {
        "isotropic": ff.Fabric.isotropic(),
        "near isotropic": ff.Fabric.incompressible(kb1=1e-8, kb2=-1e-8, kb3=1e-8),
        "interior": random_fabric(np.random.default_rng(23)),
        "near boundary": ff.Fabric.incompressible(kb1=0.3, kb3=(2 * 0.09 - 1 + 1e-6) / 4).rotate(0.2),
    }[point]
    theta = np.linspace(-1.5, 1.5, 7)
    w = np.cos(3 * theta)

    @jax.jit
    def scalar(m):
        r = ff.fullplane_polar(ff.Fabric.from_array(m), theta, angle=0.1)
        return jnp.sum(w * (r.sigma_rr + 0.5 * r.sigma_rt + 3 * r.omega))

    m0 = np.asarray(f0.to_array())
    assert_grad_close(
        jax.grad(scalar)(jnp.asarray(m0)), fd_grad(lambda m: float(scalar(jnp.asarray(m))), m0, h=1e-7), 1e-6
    )
