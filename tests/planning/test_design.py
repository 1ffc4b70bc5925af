"""Experiment design: the criterion against finite differences of the public forward model, closed forms,
brute force, the errors a fit reports and the spread of simulated fits."""

import functools
import itertools

import numpy as np
import pytest

import fabricfit as ff

PRIOR = {"kb1": 0.2, "kb3": -0.1}
X = np.arange(-15.0, 16.0)
OPTIONS = dict(n=3, x=X, depth_range=(2.0, 30.0))
OBLIQUE = ff.HalfPlane(angle=0.35)


@functools.cache
def oblique_design():
    return ff.design(PRIOR, OBLIQUE, **OPTIONS)


def fd_information(scene, depths, x=X, noise=ff.planning.NOISE, h=1e-6):
    """Per-depth information (depths, 3, 3) for (kb1, kb3, force_scale) by central differences of ff.sigma_yy:
    an independent route to the design's forward-mode Jacobian."""
    depths = np.asarray(depths, dtype=float)
    sig = lambda kb1, kb3: np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=kb1, kb3=kb3), scene, x, depths))  # noqa: E731
    s0 = sig(PRIOR["kb1"], PRIOR["kb3"])
    d1 = (sig(PRIOR["kb1"] + h, PRIOR["kb3"]) - sig(PRIOR["kb1"] - h, PRIOR["kb3"])) / (2 * h)
    d3 = (sig(PRIOR["kb1"], PRIOR["kb3"] + h) - sig(PRIOR["kb1"], PRIOR["kb3"] - h)) / (2 * h)
    J = np.stack([d1, d3, s0], axis=-1) / np.sqrt((noise[0] * s0) ** 2 + noise[1] ** 2)[..., None]
    return np.einsum("dmk,dml->dkl", J, J)


def log_det_kb(F):
    """log det of the (kb1, kb3) information with the force scale marginalised (the Schur complement)."""
    return np.linalg.slogdet(F)[1] - np.log(F[..., 2, 2])


def test_the_criterion_equals_finite_differences_of_the_forward_model_and_the_depths_are_a_local_optimum():
    d = oblique_design()
    assert d.parameters == ("kb1", "kb3") and d.names == ("kb1", "kb3", "force_scale")
    F = fd_information(OBLIQUE, d.depths).sum(0)
    assert abs(log_det_kb(F) - d.log_det) < 1e-6
    np.testing.assert_allclose(np.sqrt(np.diag(np.linalg.inv(F))), [d.errors[n] for n in d.names], rtol=1e-6)
    for j, step in itertools.product(range(3), (-0.05, 0.05)):  # no single depth moved (spacing kept) improves it
        y = d.depths.copy()
        y[j] += step
        if np.min(np.diff(y)) < 1.0 or y[0] < 2.0 or y[-1] > 30.0:
            continue
        assert log_det_kb(fd_information(OBLIQUE, y).sum(0)) <= d.log_det + 1e-9


def test_no_design_on_a_fine_grid_beats_it_and_it_beats_even_spacing():
    """Brute force: every triple of depths 1 apart on a grid of 0.25 (the table is a different grid)."""
    d = oblique_design()
    grid = np.arange(2.0, 30.0 + 1e-9, 0.25)
    T = fd_information(OBLIQUE, grid)
    idx = np.array([c for c in itertools.combinations(range(grid.size), 3) if np.min(np.diff(grid[list(c)])) >= 1])
    best = log_det_kb(T[idx].sum(1)).max()
    assert best <= d.log_det + 1e-6 and best > d.log_det - 0.01  # the grid's optimum is near the design's
    naive = log_det_kb(fd_information(OBLIQUE, np.linspace(2, 30, 3)).sum(0))
    assert abs(naive - d.naive["log_det"]) < 1e-6
    assert d.gain == pytest.approx(np.exp((d.log_det - naive) / 4)) and d.gain > 1


def test_closed_forms_of_the_force_scale_error():
    """With the fabric fixed: relative noise only gives err(s) = rel / sqrt(N) wherever the depths are (and
    a gain of exactly 1); a noise floor only gives floor / sqrt(sum sigma^2), and one profile under a dense,
    wide sensor grid is best at the shallowest depth (sum sigma^2 ~ (1/dx) int sigma^2 dx ~ 1/y)."""
    kw = dict(fixed=PRIOR, parameters=("force_scale",), depth_range=(2.0, 30.0))
    d = ff.design(PRIOR, ff.HalfPlane(), n=3, x=X, noise=(0.03, 0.0), **kw)
    assert d.errors["force_scale"] == pytest.approx(0.03 / np.sqrt(3 * X.size), rel=1e-10)
    assert d.gain == pytest.approx(1.0, abs=1e-10)
    dense = np.linspace(-400, 400, 8001)
    d = ff.design(PRIOR, ff.HalfPlane(), n=1, x=dense, noise=(0.0, 1e-3), **kw)
    assert d.depths[0] < 2.0 + 0.01 * 28
    s = np.asarray(ff.sigma_yy(ff.Fabric.incompressible(**PRIOR), ff.HalfPlane(), dense, d.depths))
    assert d.errors["force_scale"] == pytest.approx(1e-3 / np.sqrt(np.sum(s**2)), rel=1e-9)


def test_predicted_errors_are_the_errors_a_fit_reports_at_the_truth():
    d = oblique_design()
    clean = np.asarray(ff.sigma_yy(d.fabric, d.scene, d.x, d.depths))
    err = np.sqrt((0.03 * clean) ** 2 + 2e-4**2)
    r = ff.fit(ff.Profiles.from_arrays(d.depths, d.x, clean, err, scene=d.scene), n_starts=1)
    for n in d.names:
        assert r.errors[n] == pytest.approx(d.errors[n], rel=1e-6)


@pytest.mark.parametrize("component", ["sigma_xx", "pressure"])
def test_a_design_for_another_component_predicts_the_errors_its_fit_reports(component):
    """A design for sensors that measure sigma_xx or the pressure: its predicted errors are those a fit of that
    component at the truth reports (the model built for the component, not sigma_yy); simulate draws that
    component; an unknown one is one line."""
    d = ff.design(PRIOR, OBLIQUE, component=component, **OPTIONS)
    assert d.component == component and f"measuring {component}" in d.report()
    clean = np.asarray(ff.response.component_of(ff.stress(d.fabric, d.scene, d.x, d.depths), component))
    err = np.sqrt((0.03 * clean) ** 2 + 2e-4**2)
    data = ff.Profiles.from_arrays(d.depths, d.x, clean, err, scene=d.scene, component=component)
    r = ff.fit(data, n_starts=1, consistency=False)
    for n in d.names:
        assert r.errors[n] == pytest.approx(d.errors[n], rel=1e-6), n
    sim = d.simulate(seed=3)
    assert sim.component == component and np.std(sim.sigma_yy - clean.ravel()) < 0.1 * np.abs(clean).max()
    assert d.errors != oblique_design().errors  # the component changes what the experiment determines
    with pytest.raises(ValueError, match="unknown stress component 'sigma_zz'"):
        ff.design(PRIOR, OBLIQUE, component="sigma_zz", **OPTIONS)


def test_spread_of_simulated_fits_matches_the_predicted_errors():
    """benchmarks/design.py's check (there: 200 layer datasets per experiment) on 150 half-plane datasets of
    the design and of even spacing: the standard deviation of the fits within 20 % of the prediction."""
    d = oblique_design()
    for depths, errors, seed in ((d.depths, d.errors, 1), (d.naive["depths"], d.naive["errors"], 2)):
        fits = ff.fit_many(d.simulate(150, seed=seed, depths=depths), n_starts=1, progress=False)
        P = np.array([[r.values[k] for k in d.parameters] for r in fits])
        ratio = P.std(axis=0, ddof=1) / np.array([errors[k] for k in d.parameters])
        assert np.all(np.abs(ratio - 1) < 0.2), ratio


def test_simulate_draws_the_noise_model_reproducibly():
    d = oblique_design()
    a, b = d.simulate(40, seed=3), d.simulate(40, seed=3)
    assert all(p == q for p, q in zip(a, b)) and a[0] != d.simulate(1, seed=4)[0]
    assert isinstance(d.simulate(seed=3), ff.Profiles) and np.allclose(a[0].depths, d.depths)
    clean = np.asarray(ff.sigma_yy(d.fabric, d.scene, d.x, d.depths)).reshape(-1)
    z = np.concatenate([(p.sigma_yy - clean) / p.sigma_err for p in a])
    assert abs(z.mean()) < 4 / np.sqrt(z.size) and abs(z.std() - 1) < 0.05
    assert np.allclose(a[0].sigma_err, np.sqrt((0.03 * clean) ** 2 + 2e-4**2))


def test_candidates_are_enumerated_and_mirror_angles_tie():
    """An axis-symmetric fabric under the force at +psi and -psi: mirror images, the same information."""
    d = ff.design(PRIOR, [ff.HalfPlane(), ff.HalfPlane(angle=0.35), ff.HalfPlane(angle=-0.35)], **OPTIONS)
    lds = [c["log_det"] for c in d.candidates]
    assert lds == sorted(lds, reverse=True) and d.log_det == lds[0]
    by_angle = {c["scene"]["angle"]: c["log_det"] for c in d.candidates}
    assert by_angle[0.35] == pytest.approx(by_angle[-0.35], abs=1e-6)
    assert by_angle[0.35] == pytest.approx(oblique_design().log_det, abs=1e-6)


def test_information_already_in_hand_is_added_to_the_experiments():
    """With ``given`` a fit, the design's information is the new experiment's (finite differences at its depths)
    plus the inverse of that fit's covariance of kb1, kb3 (its force scale marginalised); a name is accepted
    as the one parameter."""
    d = oblique_design()
    r = ff.fit(d.simulate(seed=5), n_starts=1)
    more = ff.design(PRIOR, OBLIQUE, given=r, **OPTIONS)
    F = fd_information(OBLIQUE, more.depths).sum(0)
    F[:2, :2] += np.linalg.inv(np.asarray(r.covariance)[:2, :2])
    np.testing.assert_allclose(np.linalg.inv(more.covariance), F, rtol=1e-6)
    assert more.log_det > d.log_det + np.log(1.5)
    one = ff.design(PRIOR, OBLIQUE, parameters="kb1", **OPTIONS)
    assert one.parameters == ("kb1",)
    assert one.log_det == pytest.approx(-np.log(one.covariance[0, 0]), rel=1e-9)


def test_a_layer_design_separates_kb3_and_r_where_a_half_plane_cannot():
    """The theory's statement (notebook 03): half-plane data leave a kb3-r combination undetermined at any
    depths, a layer on a no-slip base separates them (benchmarks/design.py adds a frictionless base, which
    does not either)."""
    prior = {"kb1": 0.1, "kb3": -0.15, "r": 0.3}
    opts = dict(n=2, x=np.arange(-10.0, 11.0), depth_range=(2.0, 7.0), family="orthotropic")
    d = ff.design(prior, [ff.HalfPlane(), ff.Layer(thickness=8.0)], **opts)
    assert d.scene.kind == "layer" and np.all((2.0 <= d.depths) & (d.depths <= 7.0)) and np.isfinite(d.log_det)
    assert d.candidates[-1]["scene"]["type"] == "halfplane" and d.candidates[-1]["log_det"] == -np.inf
    assert all(np.isfinite(d.errors[k]) for k in ("kb1", "kb3", "r"))
    assert "[[Design]]" in d.report() and "half-plane" in d.report()
    # the layer criterion against central differences of the public forward model at a finer resolution
    fine = dict(n_k=2048, tail=40.0)
    sig = lambda q: np.asarray(  # noqa: E731
        ff.sigma_yy(ff.Fabric.with_ratio(q[2], kb0=1.0, kb1=q[0], kb3=q[1]), d.scene, d.x, d.depths, **fine)
    )
    q0, h = np.array([prior["kb1"], prior["kb3"], prior["r"]]), 1e-6
    cols = [(sig(q0 + h * e) - sig(q0 - h * e)) / (2 * h) for e in np.eye(3)]
    s0 = sig(q0)
    J = np.stack(cols + [s0], axis=-1).reshape(-1, 4) / np.sqrt((0.03 * s0) ** 2 + 2e-4**2).reshape(-1, 1)
    np.testing.assert_allclose(np.linalg.inv(J.T @ J), d.covariance, rtol=1e-6)
    with pytest.raises(ValueError, match="no candidate determines kb1, kb3, r"):
        ff.design(prior, ff.HalfPlane(), **opts)


@pytest.mark.parametrize(
    "change, message",
    [
        (dict(prior={"kb1": 0.9, "kb3": -0.25}), "prior"),
        (dict(prior=ff.Fabric.with_ratio(0.1, kb0=1.0, kb1=0.0, kb3=-0.2)), "not in the incompressible-orthotropic"),
        (dict(prior={"kb1": 0.1}), "no value for kb3"),
        (dict(prior="square"), "prior must be a Fabric"),
        (dict(candidates=[]), "candidates must be a scene or a non-empty list of scenes"),
        (dict(candidates=["halfplane"]), "candidates must be a scene or a non-empty list of scenes"),
        (dict(n=0), "n .the number of depths. must be an integer"),
        (dict(depth_range=(0.0, 5.0)), "depth_range must be 0 < lo < hi"),
        (dict(depth_range=(5.0, 2.0)), "depth_range must be 0 < lo < hi"),
        (dict(depth_range=(2.0, None)), "half-plane: give depth_range"),
        (dict(n=10, min_spacing=5.0), "10 depths 5 apart do not fit between 2 and 30"),
        (dict(parameters=("kb9",)), "parameters must be distinct names among kb1, kb3, force_scale"),
        (dict(parameters=("kb1", "kb1")), "parameters must be distinct names"),
        (dict(noise=(0.0, 0.0)), "noise"),
        (dict(noise=(-0.1, 1e-3)), "noise"),
        (dict(x=np.array([])), "x must be a 1-D array of at least 3"),
        (dict(x=np.array([0.0, 1.0])), "x must be a 1-D array of at least 3"),
        (dict(x=np.array([0.0, 1.0, np.nan])), "x must be a 1-D array of at least 3"),
        (dict(given="fit.json"), "given must be a FitResult"),
        (dict(starts=0), "starts must be an integer"),
    ],
)
def test_bad_input_is_a_one_line_error(change, message):
    kw = dict(prior=PRIOR, candidates=OBLIQUE, **OPTIONS) | change
    with pytest.raises(ValueError, match=message) as e:
        ff.design(kw.pop("prior"), kw.pop("candidates"), **kw)
    assert "\n" not in str(e.value)


@pytest.mark.parametrize(
    "family, prior",
    [
        ("incompressible-orthotropic", {"kb1": 0.0, "kb3": 0.0}),  # isotropy: the quartic's double root
        ("incompressible-orthotropic", {"kb1": 0.3, "kb3": (2 * 0.3**2 - 1) / 4}),  # on the admissible face
        ("orthotropic", {"kb1": 0.1, "kb3": -0.1, "r": 0.02}),  # r -> 0: towards the rays
    ],
)
def test_depth_slopes_equal_finite_differences_at_degenerate_fabrics(family, prior):
    """The slopes dF_j/dy_j the ascent follows (one forward-mode tangent) against central differences of the
    per-depth information, at isotropy, on the boundary and at small r."""
    import jax.numpy as jnp

    from fabricfit.inverse.model import build_model
    from fabricfit.planning.information import depth_information

    fam = ff.fabric.family(family)
    depths, x = np.array([2.0, 3.5, 6.0]), np.arange(-8.0, 9.0)
    data = ff.Profiles.from_arrays(depths, x, np.ones((3, x.size)), scene=OBLIQUE)
    model = build_model(data, fam)
    p0 = jnp.asarray([prior[k] for k in fam.params] + [1.0])
    noise = jnp.asarray(ff.planning.NOISE)
    F, dF = (np.asarray(a) for a in depth_information(model, p0, jnp.asarray(x), jnp.asarray(depths), noise))
    h = 1e-5
    up, down = (
        np.asarray(depth_information(model, p0, jnp.asarray(x), jnp.asarray(depths + s), noise)[0]) for s in (h, -h)
    )
    fd = (up - down) / (2 * h)
    assert np.all(np.isfinite(dF))
    np.testing.assert_allclose(dF, fd, rtol=1e-5, atol=1e-7 * np.abs(F).max())
