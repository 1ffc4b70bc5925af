"""Property-based tests over the whole admissible domain (hypothesis draws the bijection's preimages)."""

import warnings

import jax
import jax.numpy as jnp
import numpy as np
from hypothesis import HealthCheck, example, given, settings
from hypothesis import strategies as st

import fabricfit as ff

# z in R^8 -> interior of the admissible set; |z| up to 6 reaches within ~1e-3 of every boundary face
Z = st.lists(st.floats(-6.0, 6.0, allow_nan=False), min_size=8, max_size=8).map(np.array)
ANGLE = st.floats(-1.2, 1.2)
# near-frictionless, strong kb3, stability margin 4e-4: a central difference at h = 1e-6 errs by 1.4e-6 here
NEAR_SINGULAR = np.array([0.0, -4.0, 0.0, -4.0, 0.0, -4.0, 4.0, 1.0])
SETTINGS = settings(max_examples=30, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.too_slow])

X = np.linspace(-4.0, 4.0, 17)
DEPTHS = np.array([0.25, 1.0])


def over_admissible_domain(test):
    """Run ``test(fabric, angle)`` on drawn admissible fabrics; admissible but unstable draws (singular M,
    rejected by the library with a clear error) are skipped."""

    @SETTINGS
    @given(Z, ANGLE)
    @example(NEAR_SINGULAR, 0.0)
    def wrapped(z, angle):
        f = ff.fabric.from_unconstrained(jnp.asarray(z))
        if bool(ff.fabric.is_stable(f)):
            test(f, angle)

    wrapped.__name__ = test.__name__
    return wrapped


@over_admissible_domain
def test_every_admissible_stable_fabric_gives_finite_stresses(f, angle):
    for scene in (ff.HalfPlane(angle=angle), ff.Layer(thickness=1.5, base="frictionless", angle=angle)):
        with warnings.catch_warnings():  # finiteness at a fixed, possibly coarse, resolution
            warnings.simplefilter("ignore", ff.ResolutionWarning)
            out = ff.stress(f, scene, X, DEPTHS, n_k=256)
        assert all(np.all(np.isfinite(np.asarray(c))) for c in out)


@over_admissible_domain
def test_force_balance_holds_everywhere_in_the_domain(f, angle):
    # sinh grid: dense under the load, reaching |x| = 2e4 y where the 1/x^2 tail leaves < 1e-4 of P
    t = np.linspace(-np.arcsinh(2e4 / 0.01), np.arcsinh(2e4 / 0.01), 6001)
    x = 0.01 * np.sinh(t)
    s = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=angle), x, 1.0))
    total = np.trapezoid(s * 0.01 * np.cosh(t), t)
    np.testing.assert_allclose(total, np.cos(angle), atol=2e-4)


WEIGHTS = np.cos(np.arange(X.size * DEPTHS.size)).reshape(DEPTHS.size, X.size)


@jax.jit
def weighted_profile(a, angle):
    return jnp.sum(WEIGHTS * ff.sigma_yy(ff.Fabric.from_array(a), ff.HalfPlane(angle=angle), X, DEPTHS))


@over_admissible_domain
def test_gradient_agrees_with_finite_differences_everywhere(f, angle):
    a0 = np.asarray(f.scale(1.0 / f.kb0).to_array())  # kb0 = 1: the response is scale-free
    g = np.asarray(jax.grad(weighted_profile)(jnp.asarray(a0), angle))
    assert np.all(np.isfinite(g))
    # finite differences only where the step keeps the fabric admissible and stable. The response is
    # analytic with singularities a distance ~ margin away, so a central difference errs by ~ (h/margin)^2:
    # a five-point stencil with h = 1e-2 margin keeps the truncation error ~ 1e-8 even at margin 1e-4.
    margin = min(float(ff.fabric.admissibility_margin(f)), float(ff.fabric.stability_margin(f)))
    if margin < 1e-4:
        return
    steps = min(1e-5, 1e-2 * margin) * np.maximum(np.abs(a0), 1e-2)
    value = lambda a: float(weighted_profile(jnp.asarray(a), angle))

    def five_point(e, h):
        return (8 * (value(a0 + e) - value(a0 - e)) - (value(a0 + 2 * e) - value(a0 - 2 * e))) / (12 * h)

    fd = np.array([five_point(e, e[i]) for i, e in enumerate(np.diag(steps))])
    assert np.max(np.abs(g - fd)) <= 1e-6 * np.max(np.abs(fd)) + 1e-9, (g, fd)
