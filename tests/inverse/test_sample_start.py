"""The sampler's start on the host (issue 26): the bent ridge, the start's log density and J_w = dr/dw from the
fit's own programs, checked against the jitted definitions they replace (the chains' log density, forward mode
through the whole model) and against XLA's compile log."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from _util import Compiles

import fabricfit as ff
from fabricfit.inverse import chains, coordinates, sampling
from fabricfit.inverse.model import residual_physical

START = sampling.start_point  # the function itself (start_of patches the module's name)
X = np.linspace(-3, 3, 31)
DEPTHS = np.array([1.0, 2.0, 3.0])


def dataset(fabric, seed=0, scene=ff.HalfPlane()):
    y = np.asarray(ff.sigma_yy(fabric, scene, X, DEPTHS))
    err = 0.03 * np.abs(y) + 1e-3
    noisy = y + err * np.random.default_rng(seed).standard_normal(y.shape)
    return ff.Profiles.from_arrays(np.repeat(DEPTHS, X.size), np.tile(X, DEPTHS.size), noisy.ravel(), err.ravel(),
                                   scene=scene)  # fmt: skip


class Stop(Exception):
    pass


def start_of(monkeypatch, data, family, **options):
    """``sample``'s arguments to :func:`sampling.start_point` and what it returned (the sampler stopped there)."""
    seen = {}

    def recorded(*args):
        seen["args"], seen["out"] = args, START(*args)
        raise Stop

    monkeypatch.setattr(sampling, "start_point", recorded)
    with pytest.raises(Stop):
        ff.inverse.sample(data, family, draws=8, warmup=8, chains=1, **options)
    return seen["args"], seen["out"]


@pytest.mark.parametrize("coordinates_", ["ridge", "box"])
def test_the_start_on_the_host_is_the_jitted_definition(monkeypatch, coordinates_):
    """Orthotropic data with a kb3-r ridge: the host's log density at the start equals the chains' own
    (chains.log_density, jitted) to 1e-10, and its J_w forward mode through the whole model to 1e-9; along the
    ridge the start maps to the fit's optimum (the bent ridge moves coordinates, not points, up to the clip of
    logit t)."""
    data = dataset(ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.1))
    (model, points, target, weights, noise2, units, w0, ridge0, log_prior), out = start_of(
        monkeypatch, data, "orthotropic", coordinates=coordinates_
    )
    ridge, w, start, J = out
    assert (ridge is None) == (coordinates_ == "box") and (ridge is None or ridge.bend is not None)
    w = jnp.asarray(w)
    want = jax.jit(chains.log_density, static_argnames="log_prior")(
        w, model, points, target, weights, noise2, units, None, ridge
    )
    assert start == pytest.approx(float(want), rel=1e-10, abs=1e-10)
    residual = lambda u: residual_physical(coordinates.physical_of(model, u, ridge), model, points, target, weights)  # noqa: E731
    J_ref = np.asarray(jax.jit(jax.jacfwd(residual))(w))
    np.testing.assert_allclose(J, J_ref, rtol=1e-9, atol=1e-9 * np.abs(J_ref).max())
    if ridge is not None:  # the start's point is where the unbent ridge put it, unless logit t was clipped
        p_start = np.asarray(coordinates.physical_of(model, w, ridge))
        p_before = np.asarray(coordinates.physical_of(model, jnp.asarray(w0), ridge0))
        if abs(float(w[model.free.index("r")])) < coordinates.RIDGE_START:
            np.testing.assert_allclose(p_start, p_before, rtol=1e-8, atol=1e-10)


def test_after_a_fit_the_start_compiles_nothing_of_the_model(monkeypatch):
    """After a fit of the same data, the start (ridge coordinates: the valley's 7 x 12 steps) compiles only the
    small programs of the coordinate map, the prior terms and the family's moments — no program of the model."""
    data = dataset(ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.1), seed=3)
    ff.fit(data, "orthotropic")
    args, _ = start_of(monkeypatch, data, "orthotropic", coordinates="ridge")  # compiles the small programs once
    with Compiles() as log:
        START(*args)
    assert log.names == [], log.names
    model = args[0]
    hm = ff.inverse.kernel.HostModel(model, args[1], np.asarray(args[2]), np.asarray(args[3]))
    p = np.asarray(model.physical(jnp.zeros(len(model.names))))
    with Compiles() as log:  # another point: still nothing
        r, Jp = hm.at_physical(p * 0.9)
    assert log.names == [] and np.all(np.isfinite(r)) and Jp.shape == (r.size, len(model.names))


def test_a_start_with_no_finite_density_is_minus_infinity(monkeypatch):
    """A user's log prior that is -inf at the optimum: the start's density is -inf (sample then refuses, one line)."""
    data = dataset(ff.Fabric.incompressible(kb1=0.1, kb3=-0.05), seed=5)
    with pytest.raises(ValueError, match="posterior density is -inf at the fit's optimum"):
        ff.inverse.sample(data, "incompressible-orthotropic", draws=8, warmup=8, chains=1,
                          log_prior=lambda v: jnp.where(v["kb1"] > 0, -jnp.inf, 0.0))  # fmt: skip
