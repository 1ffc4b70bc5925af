"""Posterior sampling (NUTS): the Laplace result where it holds, admissible draws at the boundary,
reproducibility, a small simulation-based calibration, joint datasets, reports and bad input."""

import functools
import json
import pathlib
import sys

import numpy as np
import pytest
from _util import Compiles

import fabricfit as ff

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "benchmarks"))

X, DEPTHS = np.linspace(-6, 6, 41), np.array([1.0, 2.0, 3.0, 4.0])


def dataset(kb1, kb3, seed=0, scene=ff.HalfPlane(), scale=1.0):
    f = ff.Fabric.incompressible(kb1=kb1, kb3=kb3)
    y = scale * np.asarray(ff.sigma_yy(f, scene, X, DEPTHS))
    err = 0.03 * np.abs(y) + 1e-3
    noisy = y + err * np.random.default_rng(seed).standard_normal(y.shape)
    return ff.Profiles.from_arrays(DEPTHS, X, noisy, err, scene=scene, name=f"d{seed}")


@functools.cache
def well_determined():
    return ff.inverse.sample(dataset(0.2, -0.1), draws=1000, chains=4, warmup=400, seed=0)


def test_posterior_equals_the_laplace_result_on_a_well_determined_dataset():
    """Far from the boundary and with 3 % noise the likelihood is nearly Gaussian: mean within 0.1 sigma of the
    fit, standard deviation within 10 % of its error, converged chains, no warnings."""
    post = well_determined()
    for n in post.names:
        q = post.summary[n]
        assert abs(q["mean"] - post.fit.values[n]) < 0.1 * post.fit.errors[n]
        assert abs(q["sd"] / post.fit.errors[n] - 1) < 0.1
        assert q["rhat"] < 1.01 and q["ess_bulk"] > 400
        assert q["hdi95"][0] < q["hdi68"][0] < q["median"] < q["hdi68"][1] < q["hdi95"][1]
    assert post.warnings == [] and not post.divergent.any()
    assert post.values.shape == (4, 1000, 3) and post.draws("kb1").size == 4000
    assert np.allclose(post.draws("k1"), 2 * post.draws("kb1"))  # the incompressible family: k = 2 kb


def test_every_draw_is_admissible_when_the_truth_sits_on_the_boundary():
    """kb3 on its lower face (2 kb1^2 - 1)/4: the posterior piles against the face and never crosses it."""
    import posterior as bench

    kb1 = 0.3
    post = ff.inverse.sample(dataset(kb1, (2 * kb1**2 - 1) / 4, seed=2), draws=300, chains=2, warmup=300, seed=1)
    assert np.all(bench.margins_of(post) >= 0)
    kb1_d, kb3_d = post.draws("kb1"), post.draws("kb3")
    assert np.all(kb3_d > (2 * kb1_d**2 - 1) / 4) and np.all(np.abs(kb1_d) < 1)
    assert np.all(np.isfinite(post.stiffness))


def flat_data(seed=9):
    """Data whose errors are so large that the likelihood is flat: the posterior is the prior. Ten of the points
    (two depths, five sensors) are as flat as all 164, and the sampler's program, compiled for each test's family
    and coordinates, compiles faster over fewer points."""
    d = dataset(0.2, -0.1, seed=seed)
    keep = np.isin(d.depth, DEPTHS[:2]) & np.isin(d.x, X[::10])
    return ff.Profiles.from_arrays(d.depth[keep], d.x[keep], d.sigma_yy[keep], np.full(keep.sum(), 1e6), scene=d.scene)


def mc_error(q):
    """The Monte Carlo error of the mean of draws q (chains, draws), by q's own effective sample size (that of a
    function of the parameters, kb1^2 say, can be half the parameters' least)."""
    from fabricfit.inverse.convergence import ess

    return np.std(q) / np.sqrt(float(ess(np.asarray(q)[None])[0]))


def test_with_flat_data_the_draws_are_the_uniform_admissible_prior():
    """Uniform on {|kb1| < 1, (2 kb1^2 - 1)/4 <= kb3 <= 1/4}: E[kb1] = 0, E[kb1^2] = 1/5, E[kb3] = 1/20, and
    u = (kb3 - lo(kb1))/(1/4 - lo(kb1)) uniform (mean 1/2, variance 1/12). Without the log-Jacobian of the
    sampling coordinates these fail by far. With kb1 held at 0.6, kb3 is uniform on [-0.07, 1/4]."""
    post = ff.inverse.sample(flat_data(), nuisances=(), draws=2000, chains=2, warmup=500, seed=3)
    kb1, kb3 = (post.values[..., post.names.index(n)] for n in ("kb1", "kb3"))  # (chains, draws)
    u = (kb3 - (2 * kb1**2 - 1) / 4) / (0.25 - (2 * kb1**2 - 1) / 4)
    assert abs(kb1.mean()) < 4 * mc_error(kb1) and abs(np.mean(kb1**2) - 0.2) < 4 * mc_error(kb1**2)
    assert abs(kb3.mean() - 0.05) < 4 * mc_error(kb3)
    assert abs(u.mean() - 0.5) < 4 * mc_error(u) and abs(u.var() - 1 / 12) < 0.01
    held = ff.inverse.sample(flat_data(), nuisances=(), fixed={"kb1": 0.6}, draws=2000, chains=2, warmup=500, seed=4)
    k = held.draws("kb3")
    assert held.names == ["kb3"] and k.min() >= -0.07 and k.max() <= 0.25
    assert abs(k.mean() - 0.09) < 4 * 0.0924 / np.sqrt(held.summary["kb3"]["ess_bulk"])
    assert abs(k.std() - 0.32 / np.sqrt(12)) < 0.01


def test_a_log_prior_is_added_in_the_data_units():
    """Flat data and a Gaussian log_prior on kb1 (0.3, 0.05): the posterior is that Gaussian (inside the set);
    data and errors in other units (x 2^30) give the same force-scale prior in those units."""
    lp = lambda v: -0.5 * ((v["kb1"] - 0.3) / 0.05) ** 2  # noqa: E731
    post = ff.inverse.sample(flat_data(), nuisances=(), log_prior=lp, draws=1000, chains=2, warmup=300, seed=5)
    assert abs(post.summary["kb1"]["mean"] - 0.3) < 0.01 and abs(post.summary["kb1"]["sd"] / 0.05 - 1) < 0.1
    assert post.settings["user_log_prior"]
    d = dataset(0.2, -0.1, seed=10)
    big = d.replace(sigma_yy=d.sigma_yy * 2.0**30, sigma_err=d.sigma_err * 2.0**30)
    seen = lambda v: -0.5 * ((v["force_scale"] - 2.0**30) / 2.0**20) ** 2  # noqa: E731  (a prior near the truth)
    post = ff.inverse.sample(big, log_prior=seen, draws=200, chains=2, warmup=200, seed=6)
    assert abs(post.summary["force_scale"]["mean"] / 2.0**30 - 1) < 0.01


def test_data_without_uncertainties_use_the_fits_noise_level():
    d = dataset(0.2, -0.1, seed=12).replace(sigma_err=None)
    post = ff.inverse.sample(d, draws=300, chains=2, warmup=300, seed=1)
    assert post.settings["noise_variance"] == pytest.approx(post.fit.reduced_chi2, rel=1e-9)
    for n in ("kb1", "kb3"):
        assert abs(post.summary[n]["sd"] / post.fit.errors[n] - 1) < 0.2


def test_the_same_seed_gives_the_same_draws():
    data = dataset(0.1, 0.0, seed=4)
    a, b = (ff.inverse.sample(data, draws=300, chains=2, warmup=300, seed=7) for _ in range(2))  # the program
    c = ff.inverse.sample(data, draws=300, chains=2, warmup=300, seed=8)  # of the boundary test: no compile
    assert np.array_equal(a.values, b.values) and not np.array_equal(a.values, c.values)


def test_simulation_based_calibration_small():
    """benchmarks/posterior.py's calibration (the README quotes its 200 datasets) on 30: ranks of the truth
    not far from uniform, central-interval coverage within 3 binomial standard errors, every draw admissible."""
    import posterior as bench

    out = bench.calibration(30, seed=11, draws=150, chains=2, warmup=200, bins=5)
    assert out["draws_outside_admissible"] == 0
    for p, c in out["parameters"].items():
        assert c["chi2_p_value"] > 0.001, (p, c)
        assert abs(c["coverage_95"] - 0.95) < 3 * np.sqrt(0.95 * 0.05 / 30) + 1 / 30, (p, c)
        assert abs(c["coverage_68"] - 0.68) < 3 * np.sqrt(0.68 * 0.32 / 30), (p, c)


def test_joint_datasets_sample_one_fabric_with_a_force_scale_each():
    a, b = dataset(0.2, -0.1, seed=5, scale=1.2), dataset(0.2, -0.1, seed=6, scene=ff.HalfPlane(angle=0.35))
    post = ff.inverse.sample([a, b], draws=400, chains=2, warmup=300, seed=2)
    assert post.names == ["kb1", "kb3", "force_scale[d5]", "force_scale[d6]"]
    for n in post.names:
        assert abs(post.summary[n]["mean"] - post.fit.values[n]) < 0.25 * post.fit.errors[n]
    assert abs(post.summary["force_scale[d5]"]["mean"] - 1.2) < 4 * post.fit.errors["force_scale[d5]"]


def test_sequential_vectorized_and_parallel_chains_take_the_same_steps():
    """chain_method: chains stepped together (jax.vmap), one after another (jax.lax.map) or in sequential groups in
    threads at once (what "auto" takes on a CPU with several cores) run the same NUTS steps from the same keys and
    starts, in another floating-point order: the same positions (to 1e-8), tree sizes and step sizes (to 1e-7:
    dual averaging sums the rounding); and a chain run alone, or in another group, is the same chain (no key or
    start is swapped between chains)."""
    import jax
    import jax.numpy as jnp

    from fabricfit.inverse import chains, coordinates, sampling
    from fabricfit.inverse.problem import prepare

    cpu = "parallel" if sampling.cpu_cores() > 1 else "sequential"
    assert well_determined().settings["chain_method"] == (cpu if jax.default_backend() == "cpu" else "vectorized")
    pb = prepare([dataset(0.2, -0.1, seed=13)], "incompressible-orthotropic", fixed=None, nuisances=("force_scale",))
    w = coordinates.from_solver(pb.model, np.asarray(pb.model.unconstrained(jnp.asarray([0.2, -0.1, 1.0]))))
    W0 = jnp.asarray(w + 0.01 * np.random.default_rng(0).standard_normal((3, w.size)))
    keys = jax.random.split(jax.random.key(0), 3)
    data = (pb.model, pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0]), 1.0, jnp.ones(w.size))
    run = lambda W, K, method: sampling.run_chains(  # noqa: E731
        *data, W, 1e-4 * jnp.eye(w.size), K, None, warmup=15, draws=6, log_prior=None, max_tree_depth=10,
        chain_method=method,
    )  # fmt: skip
    (pos_v, lp_v, _, n_v), step_v = run(W0, keys, "vectorized")
    (pos_s, lp_s, _, n_s), step_s = run(W0, keys, "sequential")
    np.testing.assert_allclose(np.asarray(pos_s), np.asarray(pos_v), rtol=0, atol=1e-8)
    np.testing.assert_array_equal(np.asarray(n_s), np.asarray(n_v))
    for k in ("step_size", "warmup_steps"):
        np.testing.assert_allclose(np.asarray(step_s[k]), np.asarray(step_v[k]), rtol=1e-7)
    (pos_1, _, _, _), _ = run(W0[2:], keys[2:], "sequential")
    np.testing.assert_allclose(np.asarray(pos_1[0]), np.asarray(pos_s[2]), rtol=0, atol=1e-8)
    # the draws run in blocks of one program: a longer run's first draws are these (step i's key is the same)
    (pos_long, _, _, _), _ = sampling.run_chains(
        *data, W0, 1e-4 * jnp.eye(w.size), keys, None, warmup=15, draws=6 + 2 * chains.BLOCK, log_prior=None,
        max_tree_depth=10, chain_method="sequential",
    )  # fmt: skip
    np.testing.assert_array_equal(np.asarray(pos_long)[:, :6], np.asarray(pos_s))
    W4, keys4 = jnp.concatenate([W0, W0[:1] + 0.01]), jax.random.split(jax.random.key(1), 4)  # 4: groups on 2 cores
    (pos_p, _, _, n_p), step_p = sampling.run_parallel(
        *data, W4, 1e-4 * jnp.eye(w.size), keys4, None, warmup=15, draws=6, log_prior=None, max_tree_depth=10
    )
    (pos_q, _, _, n_q), step_q = run(W4, keys4, "sequential")
    np.testing.assert_allclose(np.asarray(pos_p), np.asarray(pos_q), rtol=0, atol=1e-8)
    np.testing.assert_array_equal(np.asarray(n_p), np.asarray(n_q))
    for k in ("step_size", "warmup_steps"):
        np.testing.assert_allclose(np.asarray(step_p[k]), np.asarray(step_q[k]), rtol=1e-7)


def test_another_number_of_draws_warmup_steps_or_seed_compiles_nothing():
    """The chains run as blocks of one compiled program whose plan (Stan's schedule, adapting or drawing, padding)
    is data, the derived quantities in fixed chunks, the diagnostics in NumPy: after one sample of a model, another
    with other draws, warmup steps, seed and chain count of the same parity compiles no program at all."""
    data = dataset(0.2, -0.1, seed=21)
    first = ff.inverse.sample(data, "incompressible-orthotropic", draws=40, warmup=30, chains=2, seed=0)
    with Compiles() as log:
        again = ff.inverse.sample(data, "incompressible-orthotropic", draws=75, warmup=140, chains=2, seed=5)
    assert log.names == [], log.names
    assert again.values.shape == (2, 75, 3) and first.values.shape == (2, 40, 3)
    assert np.all(np.isfinite(again.values)) and abs(again.summary["kb1"]["mean"] - 0.2) < 5 * again.fit.errors["kb1"]


def test_stan_schedule_is_blackjaxs_build_schedule():
    """The warmup's schedule, built in NumPy (no compilation per warmup length), equals blackjax's build_schedule
    (stage and slow-window ends) for every length from 1 to 400 and at longer ones."""
    from blackjax.adaptation.window_adaptation import build_schedule

    from fabricfit.inverse import chains

    for n in [*range(1, 401), 500, 777, 1000, 1999, 5000]:
        np.testing.assert_array_equal(chains.stan_schedule(n), np.asarray(build_schedule(n)).astype(int), err_msg=n)


def test_a_layer_is_sampled_at_the_fewest_wavenumber_nodes_that_keep_each_residual_within_tolerance():
    """sampling_resolution: a 6-unit layer, fitted at 256 nodes, has a quadrature error of ~1e-5 noise sd at 32
    nodes and ~1e-13 at 64 (against rtol=1e-12), so with a tolerance of 1e-7 the chains run at 64. At other
    points than the probes the choice was made at, the model at that resolution agrees with an independent eager
    evaluation at rtol=1e-12 to 10 x the tolerance; a tolerance of 0 keeps the fit's resolution."""
    import warnings

    import jax.numpy as jnp

    from fabricfit.inverse import coordinates, sampling
    from fabricfit.inverse.problem import prepare

    scene = ff.Layer(thickness=6.0, base="no-slip")
    data, tol = dataset(0.2, -0.1, seed=4, scene=scene), 1e-7
    pb = prepare([data], "incompressible-orthotropic", fixed=None, nuisances=("force_scale",))
    w = coordinates.from_solver(pb.model, np.asarray(pb.model.unconstrained(jnp.asarray([0.2, -0.1, 1.0]))))
    rng = np.random.default_rng(0)
    probes, others = (w + 0.05 * rng.standard_normal((n, w.size)) for n in (5, 4))
    args = (pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0]), 1.0)
    model, error = sampling.sampling_resolution(pb.model, *args, jnp.asarray(probes), None, tol)
    assert pb.model.resolution.n_k == 256 and model.resolution.n_k == 64 and error <= tol
    assert sampling.sampling_resolution(pb.model, *args, jnp.asarray(probes), None, 0.0) == (pb.model, 0.0)
    err = 0.03 * np.abs(np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=0.2, kb3=-0.1), scene, X, DEPTHS))) + 1e-3
    for p in np.asarray(jnp.stack([coordinates.physical_of(pb.model, jnp.asarray(u), None) for u in others])):
        f = ff.Fabric.incompressible(kb1=p[0], kb3=p[1])
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ff.ResolutionWarning)  # 64 nodes: below the error model's 1e-8 count
            r = model.resolution
            coarse = np.asarray(ff.sigma_yy(f, scene, X, DEPTHS, n_k=r.n_k, tail=r.tail))
        exact = np.asarray(ff.sigma_yy(f, scene, X, DEPTHS, rtol=1e-12))
        assert np.max(np.abs(coarse - exact) * p[2] / err) <= 10 * tol


def test_report_json_and_draws_by_name():
    post = well_determined()
    text = post.report()
    assert "[[Posterior]]" in text and "NUTS" in text and "R-hat" in text and "coordinates        = box" in text
    out = json.loads(post.to_json())
    assert out["names"] == post.names and len(out["draws"]["kb1"]) == 4 and len(out["draws"]["kb1"][0]) == 1000
    assert out["summary"]["M[1][1]"]["sd"] > 0 and out["fit"]["family"] == "incompressible-orthotropic"
    with pytest.raises(ValueError, match="no quantity 'kb9'"):
        post.draws("kb9")


def test_to_arviz_holds_the_draws_and_arviz_agrees_with_the_diagnostics():
    """The ArviZ export (arviz is in the test extra): every parameter and moment as (chain, draw), the sampler's
    statistics; ArviZ's own rank-normalised split R-hat and bulk/tail ESS (an independent implementation) agree
    with the ones the Posterior reports from blackjax."""
    import arviz as az

    post = well_determined()
    idata = post.to_arviz()
    assert idata.posterior["kb1"].shape == (4, 1000) and idata.sample_stats["diverging"].shape == (4, 1000)
    np.testing.assert_array_equal(idata.posterior["kb3"].values.ravel(), post.draws("kb3"))
    np.testing.assert_allclose(idata.posterior["kb1"].values * 2, idata.posterior["k1"].values, rtol=1e-15)
    names = dict(var_names=post.names)  # not the moments held constant by the family (0 / 0 in R-hat)
    rhat = az.rhat(idata, **names)
    bulk, tail = az.ess(idata, method="bulk", **names), az.ess(idata, method="tail", **names)
    for n in post.names:
        q = post.summary[n]
        assert float(rhat[n]) == pytest.approx(q["rhat"], abs=2e-3)
        assert float(bulk[n]) == pytest.approx(q["ess_bulk"], rel=0.02)
        # the tail ESS is that of the indicators x <= q_5% and x >= q_95%, whose quantiles the two libraries estimate
        # their own way: on the same draws they agreed to 1e-15 for one realisation of the chains and differed by
        # 3.5 % on force_scale for another (the fit's optimum moved by 1e-11): 5 %
        assert float(tail[n]) == pytest.approx(q["ess_tail"], rel=0.05)


def test_posterior_predictive_bands_hold_the_fit_and_widen_with_the_fabric_uncertainty():
    from fabricfit import plot

    post = well_determined()
    q = post.predictive(X, DEPTHS, n=100)
    assert q.shape == (5, DEPTHS.size, X.size) and np.all(np.diff(q, axis=0) >= 0)
    fit_curve = post.fit.predict(X, DEPTHS)
    assert np.all((q[1] <= fit_curve + 1e-3) & (fit_curve - 1e-3 <= q[3]))
    assert np.max(q[4] - q[0]) > 0 and np.max(np.abs(q[2] - fit_curve)) < 0.2 * np.max(q[4] - q[0])
    fig = plot.predictive_figure(dataset(0.2, -0.1), post, n=50)
    assert len(fig.axes) == DEPTHS.size
    assert len(plot.corner_figure(post).axes) == 9


def test_with_flat_data_the_general_family_draws_its_proper_uniform_admissible_prior():
    """The general family's prior (Family.log_prior): r = k0/(1 + k0) uniform, (k1, k2)/k0 uniform on the unit disc
    (|.|^2 uniform), mu_P uniform on the Toeplitz set: |rho1|^2 with density 3 (1 - u)^2 (mean 1/4, variance
    3/80) and a1 = (rho2 - rho1^2)/(1 - |rho1|^2) uniform on the disc. Each fails by far without the log-Jacobian
    of the box coordinates or without the prior's k0 terms."""
    with pytest.warns(ff.IdentifiabilityWarning):
        post = ff.inverse.sample(flat_data(), "general", nuisances=(), draws=1000, chains=2, warmup=300, seed=3)
    se = 1 / np.sqrt(min(post.summary[n]["ess_bulk"] for n in post.names))
    k0 = post.draws("k0")
    rho1 = post.draws("kb1") + 1j * post.draws("kb2")
    rho2 = 4 * (post.draws("kb3") + 1j * post.draws("kb4"))
    u1 = np.abs(rho1) ** 2
    for x, mean, var in (
        (k0 / (1 + k0), 0.5, 1 / 12),
        ((post.draws("k1") ** 2 + post.draws("k2") ** 2) / k0**2, 0.5, 1 / 12),
        (u1, 0.25, 3 / 80),
        (np.abs((rho2 - rho1**2) / (1 - u1)) ** 2, 0.5, 1 / 12),
    ):
        assert abs(x.mean() - mean) < 4 * np.sqrt(var) * se and abs(x.var() - var) < 0.15 * var
    assert np.all(np.asarray(ff.is_admissible(ff.Fabric.from_array(post.moments.reshape(-1, 8)))))


def rotated_data(seed=0):
    """A tilted lattice's profiles (the rotated family's kb1 = 0.25, kb3 = -0.1, phi = 0.3, r = 2/3), 3 % noise."""
    truth = ff.Fabric.incompressible(kb1=0.25, kb3=-0.1).rotate(0.3)
    y = np.asarray(ff.sigma_yy(truth, ff.HalfPlane(), X, DEPTHS))
    err = 0.03 * np.abs(y) + 1e-3
    noisy = y + err * np.random.default_rng(seed).standard_normal(y.shape)
    return truth, ff.Profiles.from_arrays(DEPTHS, X, noisy, err, scene=ff.HalfPlane())


def test_the_rotated_family_reports_each_fabric_once_and_agrees_with_the_laplace_result():
    """phi is periodic and (kb1, phi) is the fabric of (-kb1, phi + pi/2): every draw is reported within pi/4 of the
    fit's phi, the moments drawn are the family's fabric of the values reported, and on these well-determined data
    the posterior's mean and sd agree with the fit's (0.15 sigma, 15 %), the truth's moments inside it."""
    truth, data = rotated_data()
    post = ff.inverse.sample(data, "rotated", fixed={"r": 2 / 3}, draws=500, chains=2, warmup=300, seed=0)
    lo, hi = post.settings["phi_window"]
    assert hi - lo == pytest.approx(np.pi / 2) and lo + np.pi / 4 == pytest.approx(post.fit.values["phi"])
    phi = post.draws("phi")
    assert np.all((phi >= lo) & (phi <= hi))
    fam = ff.fabric.family("rotated")
    vals = {n: post.values[..., i] for i, n in enumerate(post.names) if n in fam.params}
    made = fam.fabric({"r": 2 / 3, **vals})
    np.testing.assert_allclose(np.asarray(made.to_array()), post.moments, rtol=0, atol=1e-12)
    for n in post.names:
        q = post.summary[n]
        assert abs(q["mean"] - post.fit.values[n]) < 0.15 * post.fit.errors[n], n
        assert abs(q["sd"] / post.fit.errors[n] - 1) < 0.15, n
    for n in ("kb2", "kb4", "kb1 (moment)", "kb3 (moment)"):
        q = post.summary[n]
        assert abs(q["mean"] - float(getattr(truth, n.split()[0]))) < 4 * q["sd"], n
    assert "phi                = in [" in post.report() and "kb1 (moment)" in post.report()


@pytest.mark.parametrize(
    "family, w",
    [
        ("general", np.zeros(7)),  # k0 = 1, every disc pair at its centre (the series branch of sinh(x)/x)
        ("general", np.array([0.4, 0.3, -0.2, 0.5, 0.1, -0.6, 0.9])),  # beside and beyond |u| = 1 (both branches)
        ("rotated", np.array([0.3, 0.2, 0.5, 0.4])),
        ("rotated", np.array([0.0, 0.2, 0.5, 0.4])),  # kb1 = 0: phi turns only the 4-fold harmonic
    ],
)
def test_log_density_gradient_of_the_general_and_rotated_families_equals_finite_differences(family, w):
    """The general family's box coordinates (k0 = e^w, disc pairs u tanh|u|/|u|) and the rotated family's:
    round trip through the solver's coordinates, and the log density's gradient (prior terms included) against
    central differences."""
    import jax
    import jax.numpy as jnp

    from fabricfit.inverse import chains, coordinates
    from fabricfit.inverse.problem import prepare

    pb = prepare([dataset(0.2, -0.1, seed=13)], family, fixed=None, nuisances=("force_scale",))
    w = jnp.asarray(np.r_[w, 1.0])
    z = coordinates.to_solver(pb.model, w)
    np.testing.assert_allclose(coordinates.from_solver(pb.model, np.asarray(z)), np.asarray(w), atol=1e-12)
    args = (pb.model, pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0]), 1.0, jnp.ones(w.size), None)
    f = jax.jit(lambda u: chains.log_density(u, *args))
    g = np.asarray(jax.jit(jax.grad(f))(w))
    h = 1e-6
    fd = np.array([(float(f(w + h * e)) - float(f(w - h * e))) / (2 * h) for e in np.eye(w.size)])
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))


@pytest.mark.parametrize(
    "kw, message",
    [
        (dict(family="cubic"), "unknown family 'cubic'"),
        (dict(prior="jeffreys"), "unknown prior 'jeffreys'"),
        (dict(draws=0), "draws must be an integer >= 1"),
        (dict(warmup=0), "warmup must be an integer >= 1"),
        (dict(fixed={"kb3": -0.25}), "density is -inf at the fit's optimum"),
        (dict(chains=1.5), "chains must be an integer >= 1"),
        (dict(seed="a"), "seed must be an integer"),
        (dict(coordinates="polar"), "coordinates must be 'auto', 'box' or 'ridge'"),
        (dict(coordinates="ridge"), "coordinates='ridge' needs kb3 and r free"),  # incompressible: no r
        (dict(chain_method="threads"), "chain_method must be one of auto, vectorized, sequential, parallel"),
    ],
)
def test_bad_input_is_a_one_line_error(kw, message):
    with pytest.raises(ValueError, match=message) as e:
        ff.inverse.sample(dataset(0.2, -0.1), **kw)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "family, truth, ridge",
    [
        ("incompressible-orthotropic", (0.0, 0.0, None), None),  # isotropy
        ("incompressible-orthotropic", (0.3, (2 * 0.3**2 - 1) / 4 + 1e-6, None), None),  # next to the face
        ("orthotropic", (0.1, -0.1, 0.02), None),  # r -> 0
        ("orthotropic", (0.1, (2 * 0.1**2 - 1) / 4 + 1e-6, 0.02), (0.7, 0.0)),  # a ridge's corner of two faces
        ("orthotropic", (0.2, 0.05, 0.3), (1.0, 1.0)),  # a ridge of positive slope (flip), off its kink lines
        ("orthotropic", (0.2, -0.1, 0.2), (0.5, 0.0, "bent")),  # a ridge bent along a (made-up) valley
    ],
)
def test_log_density_gradient_equals_finite_differences_at_degenerate_points(family, truth, ridge):
    """What NUTS integrates: the gradient of the log density in the sampling coordinates (likelihood and the
    log-Jacobian of the bijection) against central differences, at isotropy, beside the face and at small r."""
    import jax
    import jax.numpy as jnp

    from fabricfit.inverse import chains, coordinates
    from fabricfit.inverse.problem import prepare

    kb1, kb3, r = truth
    data = dataset(0.2, -0.1, seed=13)
    pb = prepare([data], family, fixed=None, nuisances=("force_scale",))
    values = {"kb1": kb1, "kb3": kb3, **({"r": r} if r is not None else {})}
    p = jnp.asarray([values[n] for n in pb.model.free] + [1.0])
    w = coordinates.from_solver(pb.model, np.asarray(pb.model.unconstrained(p)))
    if ridge is not None:
        bend = None
        if len(ridge) == 3:  # the shear u -> u + c(t): its Chebyshev coefficients, zero in the t slot
            bend = 0.3 * np.random.default_rng(1).standard_normal((coordinates.VALLEY_NODES, w.size))
            bend[:, pb.model.free.index("r")] = 0.0
            bend = jnp.asarray(bend)
        ridge = coordinates.Ridge(jnp.asarray(ridge[0]), jnp.asarray(ridge[1]), bend)
        a = (kb3 - (2 * kb1**2 - 1) / 4) / (0.25 - (2 * kb1**2 - 1) / 4)
        w[pb.model.free.index("kb3")], w[pb.model.free.index("r")] = ridge.coordinates(a, r)
        w = w - np.asarray(ridge.shift(w[pb.model.free.index("r")]))  # the bend's exact inverse
        np.testing.assert_allclose(np.asarray(coordinates.physical_of(pb.model, jnp.asarray(w), ridge)), p, atol=1e-12)
    w = jnp.asarray(w)
    args = (pb.model, pb.points, jnp.asarray(pb.targets[0]), jnp.asarray(pb.weights[0]), 1.0, jnp.ones(w.size), None)
    f = lambda u: chains.log_density(u, *args, ridge)  # noqa: E731
    g = np.asarray(jax.grad(f)(w))
    h = 1e-6
    fd = np.array([(float(f(w + h * e)) - float(f(w - h * e))) / (2 * h) for e in np.eye(w.size)])
    assert np.all(np.isfinite(g))
    np.testing.assert_allclose(g, fd, rtol=1e-5, atol=1e-6 * max(1.0, np.abs(fd).max()))


# ----------------------------------------------------------------------------- ridge coordinates
@pytest.mark.parametrize("lam, flip", [(0.01, 0.0), (1.0, 1.0), (3.0, 0.0), (100.0, 1.0)])
def test_ridge_coordinates_are_an_exact_bijection_of_the_unit_square(lam, flip):
    """(a, b) -> w -> (a, b) to 1e-13, near the faces too; every w lands in the open square (in the closed one where
    float64 cannot hold 1 - w's sigmoid);
    the Jacobian never vanishes; s = logit^-1(w_s) is the combination (a + lam b~)/(1 + lam), constant along the
    ridge."""
    import jax
    import jax.numpy as jnp

    from fabricfit.inverse.coordinates import Ridge

    R = Ridge(lam=jnp.asarray(lam), flip=jnp.asarray(flip))
    rng = np.random.default_rng(0)
    pts = np.r_[rng.uniform(0, 1, (300, 2)), [[1e-9, 0.3], [0.4, 1e-9], [1 - 1e-9, 0.5], [0.5, 1 - 1e-9]]]
    for a, b in pts:
        w = R.coordinates(a, b)
        np.testing.assert_allclose(np.asarray(R.square(*w), dtype=float), [a, b], rtol=0, atol=1e-13)
    square = jax.jit(jax.vmap(lambda w: jnp.stack(R.square(w[0], w[1]))))
    ab = np.asarray(square(jnp.asarray(rng.uniform(-12, 12, (2000, 2)))))
    assert np.all((ab > 0) & (ab < 1))
    far = np.asarray(square(jnp.asarray(rng.uniform(-40, 40, (2000, 2)))))  # 1 - 1e-17 rounds to 1: closed
    assert np.all((far >= 0) & (far <= 1))
    W = jnp.asarray(rng.uniform(-4, 4, (500, 2)))
    det = np.asarray(jax.vmap(lambda w: jnp.linalg.det(jax.jacfwd(lambda u: jnp.stack(R.square(u[0], u[1])))(w)))(W))
    assert np.all(det * np.sign(det[0]) > 0)  # never singular, one orientation throughout
    for ws in (-3.0, 0.2, 2.5):  # along the ridge (w_t varies) the combination stays logit^-1(w_s)
        a, b = np.asarray(square(jnp.asarray(np.c_[np.full(50, ws), np.linspace(-8, 8, 50)]))).T
        bt = b if flip == 0.0 else 1 - b
        np.testing.assert_allclose((a + lam * bt) / (1 + lam), 1 / (1 + np.exp(-ws)), rtol=1e-12)
        L = (1 + lam) / (1 + np.exp(-ws))  # ... while t sweeps the segment: a over its width min(L, L', 1, lam)
        span = (1 / (1 + np.exp(-8.0)) - 1 / (1 + np.exp(8.0))) * min(L, 1 + lam - L, 1.0, lam)
        np.testing.assert_allclose([np.ptp(a), np.ptp(bt)], [span, span / lam], rtol=1e-9)


def test_ridge_is_chosen_for_a_strong_kb3_r_correlation_with_its_slope_and_orientation():
    from fabricfit.inverse.coordinates import ridge_of
    from fabricfit.inverse.problem import prepare

    model = prepare([dataset(0.2, -0.1)], "orthotropic", fixed=None, nuisances=("force_scale",)).model
    values = {"kb1": 0.6, "kb3": -0.1, "r": 0.1, "force_scale": 1.0}

    def cov(corr, sa=0.1, sr=0.3125):
        C = np.diag([1e-4, sa**2, sr**2, 1e-4])
        C[1, 2] = C[2, 1] = corr * sa * sr
        return C

    assert ridge_of(model, values, cov(-0.5), "auto") is None and ridge_of(model, values, cov(-0.99), "box") is None
    for corr, flip in ((-0.999, 0.0), (0.999, 1.0)):
        R = ridge_of(model, values, cov(corr), "auto")
        assert float(R.flip) == flip
        # the ridge's direction in (a, b): da/dkb3 = 2 / (1 - kb1^2) = 3.125, so |da/db| = 3.125 sa / sr = 1
        assert float(R.lam) == pytest.approx(1.0, rel=0.02)
    assert ridge_of(model, values, cov(-0.3), "ridge") is not None
    assert ridge_of(model, values, np.full((4, 4), np.inf), "auto") is None  # undetermined: box coordinates
    inc = prepare([dataset(0.2, -0.1)], "incompressible-orthotropic", fixed=None, nuisances=()).model
    assert ridge_of(inc, {"kb1": 0.0, "kb3": 0.0}, np.eye(2), "auto") is None
    with pytest.raises(ValueError, match="coordinates='ridge' needs kb3 and r free"):
        ridge_of(inc, {"kb1": 0.0, "kb3": 0.0}, np.eye(2), "ridge")


@pytest.mark.parametrize("wall", [0.0, 0.03])
def test_bent_ridge_coordinates_follow_a_curved_valley_and_change_no_density(wall):
    """A valley in closed form: residuals (kb3 - f(r)) / 1e-3 with f a parabola from the face kb3 = lo (r = 0.1) to
    the face r = 0 that bulges 30 widths off the straight line between its ends, kb1 held near 0.3 and the force
    scale near 1.1. follow_valley bends the ridge so that its points u = (0, ..., u_t, ..., 0) lie on the valley
    within 0.1 of its width for every u_t (the straight ridge leaves it by > 10 widths); the start is mapped to the
    same physical point; and the shear's Jacobian determinant is 1 (log|det| as the straight ridge's there).
    With a wall that ends the valley at r = 0.03 (a steep penalty below it: the nodes beyond it find their minima
    far above the valley's, on another branch) the bent ridge stays within one width of the valley up to 0.01 from
    the wall; without the rule that such nodes take their nearest valley node's point, it misses by hundreds."""
    import jax
    import jax.numpy as jnp

    from fabricfit.inverse import coordinates as C
    from fabricfit.inverse.problem import prepare

    model = prepare([dataset(0.2, -0.1)], "orthotropic", fixed=None, nuisances=("force_scale",)).model
    lo, width = (2 * 0.3**2 - 1) / 4, 1e-3
    f = lambda r: lo + 0.04 * (1 - r / 0.1) + 0.06 * (r / 0.1) * (1 - r / 0.1)  # noqa: E731

    def residual(p):
        valley = [(p[1] - f(p[2])) / width, (p[0] - 0.3) / 0.01, (p[3] - 1.1) / 0.01]
        return jnp.stack(valley + [1e5 * jnp.maximum(0.0, wall - p[2])])

    ridge = C.Ridge(jnp.asarray(0.04 / (0.25 - lo) / 0.1), jnp.asarray(0.0))  # the chord's slope in (a, b)
    values = {"kb1": 0.3, "kb3": f(0.05), "r": 0.05, "force_scale": 1.1}
    p0 = jnp.asarray([values[n] for n in model.names])
    w = C.ridge_start(model, ridge, values, C.from_solver(model, np.asarray(model.unconstrained(p0))))

    def evaluate(p):  # the host's (r, J_p), as HostModel.at_physical gives them
        p = jnp.asarray(p)
        return np.asarray(residual(p)), np.asarray(jax.jacfwd(residual)(p))

    bent, u0 = C.follow_valley(model, evaluate, 1.0, ridge, w)
    u0 = jnp.asarray(u0)
    np.testing.assert_allclose(np.asarray(C.physical_of(model, u0, bent)), p0, rtol=1e-9)
    ir = model.free.index("r")
    along = jnp.zeros((81, 4)).at[:, ir].set(jnp.linspace(-6, 6, 81))
    P = np.asarray(jax.vmap(lambda v: C.physical_of(model, v, bent))(along))
    miss, valley = np.abs(P[:, 1] - f(P[:, 2])) / width, P[:, 2] >= wall + 0.01
    assert miss[valley].max() < (1.0 if wall else 0.1) and np.abs(P[valley, 0] - 0.3).max() < 1e-3
    assert np.ptp(P[:, 2]) > 0.09  # the chord's end points: the valley's two faces
    if wall:
        return
    straight = along + jnp.asarray(w).at[ir].set(0.0)
    P = np.asarray(jax.vmap(lambda v: C.physical_of(model, v, ridge))(straight))
    assert np.max(np.abs(P[:, 1] - f(P[:, 2]))) / width > 10
    logdet = lambda R, v: jnp.linalg.slogdet(jax.jacfwd(lambda x: C.physical_of(model, x, R))(v))[1]  # noqa: E731
    for v in np.random.default_rng(2).uniform(-2, 2, (5, 4)):
        v = jnp.asarray(v)
        assert float(logdet(bent, v)) == pytest.approx(float(logdet(ridge, v + bent.shift(v[ir]))), abs=1e-9)


@pytest.mark.parametrize("lam, flip", [(0.01, 0.0), (1.0, 1.0)])
def test_with_flat_data_the_ridge_coordinates_give_the_uniform_admissible_prior(monkeypatch, lam, flip):
    """The orthotropic family sampled along a ridge (slopes 0.01 and 1, both orientations): on flat data the draws
    are uniform on the admissible set, r uniform on (0, 1) independently of u, the place of kb3 in its range.
    The log-Jacobian of the ridge map carries this; without it the draws pile where the map is steep."""
    import jax.numpy as jnp

    from fabricfit.inverse import coordinates, sampling

    monkeypatch.setattr(sampling, "ridge_of", lambda *a: coordinates.Ridge(jnp.asarray(lam), jnp.asarray(flip)))
    post = ff.inverse.sample(flat_data(), "orthotropic", nuisances=(), draws=1500, chains=2, warmup=400, seed=7)
    assert post.settings["coordinates"] == "ridge" and post.settings["ridge"]["lam"] == lam
    kb1, kb3, r = (post.values[..., post.names.index(n)] for n in ("kb1", "kb3", "r"))  # (chains, draws)
    se = 1 / np.sqrt(min(post.summary[n]["ess_bulk"] for n in post.names))
    u = (kb3 - (2 * kb1**2 - 1) / 4) / (0.25 - (2 * kb1**2 - 1) / 4)

    assert abs(r.mean() - 0.5) < 4 * mc_error(r) and abs(r.var() - 1 / 12) < 0.012
    assert abs(u.mean() - 0.5) < 4 * mc_error(u) and abs(u.var() - 1 / 12) < 0.012
    assert abs(np.corrcoef(u.ravel(), r.ravel())[0, 1]) < 4 * se
    assert abs(np.mean(kb1**2) - 0.2) < 4 * mc_error(kb1**2)
