"""The inverse fitter beyond single fits: fit_many, calibration of the uncertainties, profiles,
the projected solver's projection, the rotated and general families, offset and baseline nuisances."""

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.inverse import batching, joint
from fabricfit.inverse.model import residual

X = np.linspace(-6, 6, 41)
DEPTHS = np.array([1.0, 2.0, 3.0, 4.0])
TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)


def noisy(fabric, scene, seeds, rel=0.03, floor=1e-3, force_scale=1.0, x=X, depths=DEPTHS):
    """Datasets with Gaussian noise of known standard deviation err = rel |s| + floor."""
    s = force_scale * np.asarray(ff.sigma_yy(fabric, scene, x, depths))
    err = rel * np.abs(s) + floor
    out = []
    for seed in seeds:
        rng = np.random.default_rng(seed)
        out.append(ff.Profiles.from_arrays(depths, x, s + err * rng.normal(size=s.shape), err, scene=scene))
    return out


def test_fit_many_agrees_with_one_fit_at_a_time():
    data = noisy(TRUTH, ff.HalfPlane(), range(3))
    many = ff.fit_many(data, "incompressible-orthotropic", batch_size=2, progress=False)  # a padded last batch
    assert len(many) == 3
    for d, m in zip(data, many):
        one = ff.fit(d, "incompressible-orthotropic", n_starts=1)
        for n in one.names:
            assert m.values[n] == pytest.approx(one.values[n], abs=1e-9)
            assert m.errors[n] == pytest.approx(one.errors[n], rel=1e-6)
        assert m.chi2 == pytest.approx(one.chi2, rel=1e-9)


def test_large_batches_solve_in_compacted_passes_with_the_answers_of_single_fits(monkeypatch):
    """Batches of >= 64 fits run LM in passes, the unconverged continuing in a compacted batch: the answers
    equal those of single fits (one pass) far inside their error bars, whatever the batch. (Passes of 8
    steps here: these fits converge within the default 25.)"""
    monkeypatch.setattr(batching, "LM_PASS_STEPS", 8)
    data = noisy(TRUTH, ff.HalfPlane(), range(96))
    many = ff.fit_many(data, nuisances=(), batch_size=96, progress=False)
    assert max(r.steps for r in many) > batching.LM_PASS_STEPS  # some continued past the first pass
    again = ff.fit_many(data[::-1], nuisances=(), batch_size=80, progress=False)[::-1]  # other batches, other chunks
    by_steps = sorted(range(len(data)), key=lambda i: -many[i].steps)[:6]  # the slowest ones, and a few
    for i in by_steps + [0, 1]:
        one = ff.fit(data[i], nuisances=(), n_starts=1)
        for n in one.names:
            assert abs(many[i].values[n] - one.values[n]) <= 1e-5 * one.errors[n], (i, n, many[i].steps)
            assert many[i].values[n] == again[i].values[n]
    assert all(r.converged for r in many if r.steps < 200)


def test_fit_many_rejects_datasets_of_another_shape():
    a = noisy(TRUTH, ff.HalfPlane(), [0])[0]
    b = noisy(TRUTH, ff.HalfPlane(), [1], x=X[:-1])[0]
    with pytest.raises(ValueError, match="dataset 1 .*other depths or positions"):
        ff.fit_many([a, b])
    with pytest.raises(ValueError, match="at least one dataset"):
        ff.fit_many([])
    c = a.replace(sigma_err=None)
    with pytest.raises(ValueError, match="whether it carries sigma_err"):
        ff.fit_many([a, c])


def test_uncertainties_are_calibrated_over_a_thousand_noisy_datasets():
    """1-sigma intervals cover the truth 68 % +- 5 % of the time, 2-sigma ones 95 % +- 3 % (binomial
    standard errors at n = 1000: 1.5 % and 0.7 %), for every free parameter."""
    n = 1000
    data = noisy(TRUTH, ff.HalfPlane(), range(10_000, 10_000 + n), force_scale=1.2)
    res = ff.fit_many(data, "incompressible-orthotropic", batch_size=250, progress=False)
    assert all(r.converged for r in res)
    truth = {"kb1": 0.2, "kb3": -0.2, "force_scale": 1.2}
    for name, t in truth.items():
        z = np.array([(r.values[name] - t) / r.errors[name] for r in res])
        one, two = np.mean(np.abs(z) <= 1), np.mean(np.abs(z) <= 2)
        assert abs(one - 0.6827) <= 0.05, (name, one)
        assert abs(two - 0.9545) <= 0.03, (name, two)
    chi2 = np.array([r.reduced_chi2 for r in res])
    assert abs(chi2.mean() - 1.0) < 0.02  # dof = 161: the mean of chi^2/dof is 1 +- 0.0035


def test_offset_and_per_depth_baselines_are_recovered():
    scene = ff.HalfPlane()
    s = 1.1 * np.asarray(ff.sigma_yy(TRUTH, scene, X - 0.3, DEPTHS)) + np.array([0.01, -0.02, 0.005, 0.0])[:, None]
    data = ff.Profiles.from_arrays(DEPTHS, X, s, 0.01 + 0 * s, scene=scene)
    r = ff.fit(data, "incompressible-orthotropic", nuisances=("force_scale", "offset", "baseline"), n_starts=1)
    assert r.converged and r.names[-4:] == [f"baseline[{i}]" for i in range(4)]
    want = {
        "kb1": 0.2,
        "kb3": -0.2,
        "force_scale": 1.1,
        "offset": 0.3,
        "baseline[0]": 0.01,
        "baseline[1]": -0.02,
        "baseline[2]": 0.005,
        "baseline[3]": 0.0,
    }
    for name, v in want.items():
        assert r.values[name] == pytest.approx(v, abs=1e-6), name
    np.testing.assert_allclose(
        r.predict(X), s, rtol=0, atol=1e-7
    )  # the result reproduces the data (parameters to ~1e-8)
    with pytest.raises(ValueError, match="baselines"):
        r.predict(X, [1.5])


def test_the_rotated_family_recovers_the_fabric_orientation():
    truth = ff.Fabric.incompressible(kb1=0.25, kb3=-0.1).rotate(0.3)
    scene = ff.HalfPlane()
    s = np.asarray(ff.sigma_yy(truth, scene, X, DEPTHS))
    data = ff.Profiles.from_arrays(DEPTHS, X, s, 0.01 + 0 * s, scene=scene)
    r = ff.fit(data, "rotated", fixed={"r": 2 / 3}, n_starts=3)
    assert r.converged and r.starts_agree and not r.undetermined
    np.testing.assert_allclose(np.asarray(r.fabric.to_array()), np.asarray(truth.to_array()), atol=1e-6)
    # phi is known modulo pi (phi + pi/2 with -kb1 is the same fabric, which the assertion above allows)
    phi = r.values["phi"] if r.values["kb1"] > 0 else r.values["phi"] - np.pi / 2
    assert np.mod(phi - 0.3 + np.pi / 2, np.pi) - np.pi / 2 == pytest.approx(0, abs=1e-6)


def test_the_general_family_fits_and_names_what_half_plane_data_leave_open():
    truth = ff.fabric.from_unconstrained(np.array([0.0, 0.3, -0.2, 0.1, 0.4, -0.3, 0.2, 0.1]))
    truth = truth.scale(1 / float(truth.kb0))
    scene = ff.HalfPlane(angle=0.2)
    s = np.asarray(ff.sigma_yy(truth, scene, X, DEPTHS))
    data = ff.Profiles.from_arrays(DEPTHS, X, s, 0.01 + 0 * s, scene=scene)
    with pytest.warns(ff.IdentifiabilityWarning, match="not determined"):
        r = ff.fit(data, "general", n_starts=1, max_steps=400)
    assert r.chi2 < 1e-12 and bool(ff.is_admissible(r.fabric))
    np.testing.assert_allclose(r.predict(X), s, atol=1e-7)


@pytest.mark.parametrize("fixed", [{}, {"kb3": -0.1}, {"kb1": 0.5}])
def test_projection_is_the_nearest_admissible_point(fixed):
    data = noisy(TRUTH, ff.HalfPlane(), [0])[0]
    model = ff.inverse.build_model(data, "orthotropic", fixed=fixed, nuisances=("force_scale",))
    rng = np.random.default_rng(1)
    # brute force: the nearest of many admissible points in the free (kb1, kb3) coordinates
    g1, g3 = np.meshgrid(np.linspace(-1, 1, 801), np.linspace(-0.25, 0.25, 801))
    kb1 = g1 if "kb1" not in fixed else np.full_like(g1, fixed["kb1"])
    kb3 = g3 if "kb3" not in fixed else np.full_like(g3, fixed["kb3"])
    ok = (4 * kb3 >= 2 * kb1**2 - 1) & (np.abs(kb1) < 1)
    for _ in range(20):
        p = np.concatenate([rng.uniform(-1.6, 1.6, len(model.free)), [1.3]])
        q = np.asarray(model.project(p))
        assert np.all(np.isfinite(q)) and q[-1] == 1.3
        vals = {**fixed, **dict(zip(model.free, q))}
        assert bool(ff.is_admissible(model.family.fabric(vals)))
        np.testing.assert_allclose(model.project(q), q, atol=1e-12)  # idempotent
        if "r" in model.free:
            assert 0 < vals["r"] < 1
        pts = {"kb1": kb1[ok], "kb3": kb3[ok]}
        free = [n for n in ("kb1", "kb3") if n in model.free]
        i = [model.free.index(n) for n in free]
        d_brute = np.min(sum((pts[n] - p[j]) ** 2 for n, j in zip(free, i)))
        d_proj = sum((q[j] - p[j]) ** 2 for j in i)
        assert d_proj <= d_brute + 2e-3 * np.sqrt(d_brute + 1e-12) + 1e-9


def test_profile_interval_matches_the_covariance_inside_and_is_one_sided_at_the_boundary():
    data = noisy(TRUTH, ff.HalfPlane(), [4])[0]
    best = ff.fit(data, "incompressible-orthotropic", n_starts=1)
    prof = ff.profile(data, "kb1", family="incompressible-orthotropic", n_values=15)
    lo, hi = prof.interval()
    e = best.errors["kb1"]
    assert lo == pytest.approx(best.values["kb1"] - e, rel=0, abs=0.1 * e)
    assert hi == pytest.approx(best.values["kb1"] + e, rel=0, abs=0.1 * e)
    # a square lattice sits on the boundary 4 kb3 = 2 kb1^2 - 1 (kb1 = 0): with its noise-free data
    # (uncertainties as above) the kb3 profile starts at the boundary and is one-sided there
    square = ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=2 / 3)
    s = np.asarray(ff.sigma_yy(square, ff.HalfPlane(), X, DEPTHS))
    sq = ff.Profiles.from_arrays(DEPTHS, X, s, 0.03 * np.abs(s) + 1e-3, scene=ff.HalfPlane())
    best = ff.fit(sq, "incompressible-orthotropic", n_starts=1)
    assert best.at_boundary
    prof = ff.profile(sq, "kb3", family="incompressible-orthotropic", n_values=9)
    lo, hi = prof.interval()
    assert prof.lo_bound and lo == -0.25 and not prof.hi_bound
    assert -0.25 < hi < -0.25 + 3 * best.errors["kb3"]
    assert np.all(np.diff(prof.chi2) > 0)  # the profile rises away from the boundary
    with pytest.raises(ValueError, match="cannot profile 'force_scale'"):
        ff.profile(sq, "force_scale")


@pytest.mark.parametrize("z_kb3", [0.3, -np.pi / 2])  # interior, and the kb3 boundary face (square lattice)
def test_the_solvers_forward_jacobian_matches_finite_differences(z_kb3):
    data = noisy(TRUTH, ff.HalfPlane(), [0])[0]
    model = ff.inverse.build_model(data, "orthotropic", nuisances=("force_scale", "offset"))
    grid = data.points()
    t, e = joint.data_arrays(data)
    w = 1.0 / e
    z = np.array([0.2, z_kb3, -2.0, 1.1, 0.05])  # r = sigmoid(-2) = 0.12: low friction
    import jax

    J = np.asarray(jax.jacfwd(lambda u: residual(u, model, grid, t, w))(z))
    g = np.asarray(jax.grad(lambda u: 0.5 * (residual(u, model, grid, t, w) ** 2).sum())(z))
    h = 1e-6
    fd = np.stack(
        [
            (np.asarray(residual(z + h * e, model, grid, t, w)) - np.asarray(residual(z - h * e, model, grid, t, w)))
            / (2 * h)
            for e in np.eye(z.size)
        ],
        axis=1,
    )
    np.testing.assert_allclose(J, fd, rtol=0, atol=1e-6 * np.abs(fd).max())
    r = np.asarray(residual(z, model, grid, t, w))
    np.testing.assert_allclose(g, fd.T @ r, rtol=0, atol=1e-6 * np.abs(fd.T @ r).max())  # the reverse mode (transpose)
