"""The inverse fitter: recovery from noise-free data, identifiability, admissibility, results, CLI."""

import warnings

import numpy as np
import pytest

import fabricfit as ff
from fabricfit import cli

X = np.linspace(-6, 6, 41)
DEPTHS = np.array([1.0, 2.0, 3.0, 4.0])
TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)


def synthetic(fabric, scene, depths=DEPTHS, x=X, noise=0.0, seed=0, force_scale=1.0):
    s = force_scale * np.asarray(ff.sigma_yy(fabric, scene, x, depths))
    err = 0.03 * np.abs(s) + 1e-4
    rng = np.random.default_rng(seed)
    return ff.Profiles.from_arrays(depths, x, s + noise * err * rng.normal(size=s.shape), err, scene=scene)


@pytest.mark.parametrize("solver", ["lm", "lbfgs", "adam", "projected-adam"])
def test_noise_free_halfplane_recovery(solver):
    data = synthetic(TRUTH, ff.HalfPlane(), force_scale=1.3)
    r = ff.fit(
        data, "incompressible-orthotropic", solver=solver, max_steps=3000 if "adam" in solver else 200, n_starts=2
    )
    assert r.converged
    np.testing.assert_allclose([r.values["kb1"], r.values["kb3"], r.values["force_scale"]], [0.2, -0.2, 1.3], atol=1e-6)
    assert r.chi2 < 1e-10 and not r.undetermined


def test_halfplane_with_free_r_warns_and_names_the_direction():
    data = synthetic(TRUTH, ff.HalfPlane())
    with pytest.warns(ff.IdentifiabilityWarning, match=r"kb3, r.*not determined.*fix one of these.*no-slip base"):
        r = ff.fit(data, "orthotropic", n_starts=1)
    assert len(r.undetermined) == 1
    # no finite error for what moves along the blind direction (the pseudo-inverse would drop it): every
    # family parameter and the moments they set; the force scale stays determined
    assert all(np.isinf(r.errors[n]) for n in ("kb1", "kb3", "r")) and np.isfinite(r.errors["force_scale"])
    assert np.isinf(r.moment_errors["k0"]) and r.moment_errors["kb0"] == 0
    assert r.intervals["r"] == [0.0, 1.0] and "+/- inf   (not determined" in r.report()
    with warnings.catch_warnings():
        warnings.simplefilter("error", ff.IdentifiabilityWarning)
        held = ff.fit(data, "orthotropic", fixed={"r": 2 / 3}, n_starts=1)  # fixing r makes it determined
    assert all(np.isfinite(list(held.errors.values())))


def test_random_data_never_give_an_inadmissible_fabric():
    rng = np.random.default_rng(5)
    for seed in range(3):
        noise = rng.normal(size=(DEPTHS.size, X.size))
        data = ff.Profiles.from_arrays(DEPTHS, X, noise, 1.0 + 0 * noise, scene=ff.HalfPlane())
        with warnings.catch_warnings():
            warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
            r = ff.fit(data, "incompressible-orthotropic", n_starts=2, max_steps=50)
        f = r.fabric
        assert bool(ff.is_admissible(f)) and bool(ff.fabric.is_stable(f))
        assert all(np.isfinite(list(r.values.values())))


def test_boundary_truth_is_reached_and_flagged():
    truth = ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4], r=2 / 3)  # square lattice: on the boundary
    data = synthetic(truth, ff.HalfPlane())
    r = ff.fit(data, "incompressible-orthotropic", n_starts=2)
    assert r.at_boundary and abs(r.moments["kb3"] + 0.25) < 1e-6
    assert np.all(np.isfinite(np.asarray(r.covariance)))
    lo, hi = r.intervals["kb3"]
    assert lo >= -0.25 - 1e-12  # the interval is cut at the boundary


def test_uncertainties_scale_with_the_noise_and_chi2_is_sane():
    data = synthetic(TRUTH, ff.HalfPlane(), noise=1.0, seed=3)
    r = ff.fit(data, "incompressible-orthotropic", n_starts=1)
    assert 0.6 < r.reduced_chi2 < 1.5
    assert abs(r.values["kb1"] - 0.2) < 4 * r.errors["kb1"]
    # delta method: kb1 is a moment itself, k1 = 2 kb1
    assert r.moment_errors["kb1"] == pytest.approx(r.errors["kb1"], rel=1e-10)
    assert r.moment_errors["k1"] == pytest.approx(2 * r.errors["kb1"], rel=1e-10)


def test_result_round_trips_through_json_and_reports():
    data = synthetic(TRUTH, ff.HalfPlane())
    r = ff.fit(data, "incompressible-orthotropic", n_starts=1)
    back = ff.FitResult.from_json(r.to_json())
    assert back == r
    text = r.report()
    assert "[[Variables]]" in text and "kb1" in text and "reduced chi-square" in text
    # a half-plane of continuum data: the network study's discreteness systematic does not apply
    assert "parameters" not in r.systematics and r.total_errors() == r.errors and "Model error" not in text


def test_a_given_scene_decides_the_default_family():
    """fit(data, scene=...) fits the given scene's default family, not the data's own scene's (a layer's data
    refitted as a half-plane get incompressible-orthotropic: half-plane sigma_yy cannot separate kb3 from r)."""
    data = synthetic(TRUTH, ff.HalfPlane()).replace(scene=ff.Layer(thickness=50.0))  # a layer's data, far above
    r = ff.fit(data, scene=ff.HalfPlane(), n_starts=1, consistency=False)  # its base: the half-plane's numbers
    assert r.family == "incompressible-orthotropic" and r.scene["type"] == "halfplane"


def test_the_jitted_solver_compiles_once_per_problem_shape():
    from fabricfit.inverse import batching

    fits = lambda kb1: ff.fit(
        synthetic(ff.Fabric.incompressible(kb1=kb1, kb3=-0.1), ff.HalfPlane()), "incompressible-orthotropic", n_starts=3
    )
    before = batching.solve_batch._cache_size()
    fits(0.1)
    first = batching.solve_batch._cache_size()
    fits(-0.1)
    fits(0.05)
    assert first <= before + 1 and batching.solve_batch._cache_size() == first  # one shape: at most one compilation


def _traced_model_calls(monkeypatch, solver, n_x):
    """How many times tracing the whole fit program (starts, solve, what the analysis needs) calls the model."""

    from fabricfit.inverse import batching, joint
    from fabricfit.inverse import model as model_mod

    data = synthetic(TRUTH, ff.HalfPlane(), x=np.linspace(-5, 5, n_x))  # a shape no other test traces
    model = ff.inverse.build_model(data, "orthotropic")
    calls = []
    predict = model_mod.Model.predict
    monkeypatch.setattr(model_mod.Model, "predict", lambda self, p, grid: calls.append(1) or predict(self, p, grid))
    t, e = joint.data_arrays(data)
    w = 1.0 / e
    grid = data.points()
    batching.solve_batch.lower(model, None, grid, t[None], w[None], solver=solver, n_starts=3)
    return len(calls)


def test_the_compiled_fit_holds_the_model_once(monkeypatch):
    """LM evaluates (r, J) at one call site per iteration and hands J at the optimum to the analysis:
    the program traces the model once (optimistix's LM, kept for comparison, traces it more often)."""
    from fabricfit.inverse import LevenbergMarquardt, OptimistixLM

    assert _traced_model_calls(monkeypatch, LevenbergMarquardt(), 37) == 1
    assert _traced_model_calls(monkeypatch, OptimistixLM(), 39) > 1


def test_a_halfplane_fit_is_one_compiled_model_program(caplog):
    """fit() of a new scene kind compiles one model program (inverse.kernel.moment_response) beside the family's
    tiny map and starts, and nothing else; another point count (in the bucket) and the leave-one-depth-out check
    (its refits linearised on the host) compile nothing more."""
    import logging

    import jax

    def compiles(n_points, **kw):
        data = synthetic(TRUTH, ff.HalfPlane(angle=0.05), x=np.linspace(-5, 5, n_points))
        caplog.clear()
        jax.config.update("jax_log_compiles", True)
        try:
            with caplog.at_level(logging.WARNING):
                r = ff.fit(data, "incompressible-orthotropic", n_starts=2, **kw)
        finally:
            jax.config.update("jax_log_compiles", False)
        assert r.converged and abs(r.values["kb1"] - 0.2) < 1e-8
        msgs = [rec.getMessage() for rec in caplog.records if rec.getMessage().startswith("Compiling")]
        return sorted({m.split("jit(")[1].split(")")[0] for m in msgs})

    # (another test in this process may have compiled the kernel already)
    assert "solve_batch" not in compiles(43, consistency=False)
    assert compiles(45) == []


def test_questions_that_are_traced_values_compile_nothing(caplog):
    """After the first fit of a shape, the questions whose answers differ only in traced values compile nothing:
    another fixed value, another force angle (among oblique ones: a vertical load takes the real orthotropic
    closed form, its own program), new data of the same shape, and the consistency check on or off (its refits
    are linearised on the host). benchmarks/questions.py times the questions that still compile (another family,
    free set, nuisance or point count: issue 26)."""
    import logging

    import jax

    x = np.linspace(-5, 5, 47)
    data = synthetic(TRUTH, ff.HalfPlane(), x=x)
    oblique = synthetic(TRUTH, ff.HalfPlane(angle=0.2), x=x)
    ff.fit(data, "orthotropic", fixed={"r": 0.5}, n_starts=2)
    ff.fit(oblique, "orthotropic", fixed={"r": 0.5}, n_starts=2)
    other = synthetic(ff.Fabric.incompressible(kb1=0.1, kb3=0.05), ff.HalfPlane(), x=x)
    steeper = synthetic(ff.Fabric.incompressible(kb1=0.1, kb3=0.05), ff.HalfPlane(angle=0.35), x=x)
    caplog.clear()
    jax.config.update("jax_log_compiles", True)
    try:
        with caplog.at_level(logging.WARNING):
            a = ff.fit(data, "orthotropic", fixed={"r": 0.6}, n_starts=2)
            b = ff.fit(other, "orthotropic", fixed={"r": 2.0 / 3.0}, n_starts=2)
            c = ff.fit(other, "orthotropic", fixed={"r": 2.0 / 3.0}, n_starts=2, consistency=False)
            d = ff.fit(steeper, "orthotropic", fixed={"r": 2.0 / 3.0}, n_starts=2)
    finally:
        jax.config.update("jax_log_compiles", False)
    compiled = [r.getMessage() for r in caplog.records if r.getMessage().startswith("Compiling")]
    assert compiled == [], compiled
    assert a.converged and b.converged and abs(b.values["kb1"] - 0.1) < 1e-7 and c.consistency == {}
    assert b.consistency["consistent"] and abs(d.values["kb1"] - 0.1) < 1e-7


def test_another_fabric_or_angle_s_sensitivity_compiles_nothing():
    """The maps are one program per scene kind, resolution and number of points (fabricfit.response.sensitivity):
    after one, another fabric and another force angle on the same grid compile nothing, and the maps move."""
    from _util import Compiles

    x, d = np.linspace(-2, 2, 9), np.array([0.5, 1.0])
    first = ff.sensitivity(TRUTH, ff.HalfPlane(angle=0.1), x, d)
    other = ff.Fabric.with_ratio(0.4, kb1=-0.1, kb3=0.05)
    with Compiles() as log:
        again = ff.sensitivity(other, ff.HalfPlane(angle=0.3), x, d)
    assert log.names == [], log.names
    assert again.keys() == first.keys() and not np.allclose(again["kb1"], first["kb1"])


def test_sensitivity_maps_match_finite_differences():
    x, d = np.linspace(-2, 2, 9), np.array([0.5, 1.0])
    scene = ff.HalfPlane(angle=0.1)
    sens = ff.sensitivity(TRUTH, scene, x, d)
    assert set(sens) == {"k0", "k1", "k2", "kb0", "kb1", "kb2", "kb3", "kb4", "force", "angle", "offset"}
    h = 1e-6
    up = ff.sigma_yy(TRUTH.replace(kb3=TRUTH.kb3 + h), scene, x, d)
    dn = ff.sigma_yy(TRUTH.replace(kb3=TRUTH.kb3 - h), scene, x, d)
    np.testing.assert_allclose(sens["kb3"], (np.asarray(up) - np.asarray(dn)) / (2 * h), rtol=1e-6, atol=1e-9)
    shifted = lambda x0: np.asarray(ff.sigma_yy(TRUTH, scene, x - x0, d))
    np.testing.assert_allclose(sens["offset"], (shifted(h) - shifted(-h)) / (2 * h), rtol=1e-6, atol=1e-9)
    np.testing.assert_allclose(sens["force"], np.asarray(ff.sigma_yy(TRUTH, scene, x, d)), rtol=1e-12)


def test_bad_input():
    data = synthetic(TRUTH, ff.HalfPlane())
    with pytest.raises(ValueError, match="unknown family 'orthorhombic'"):
        ff.fit(data, "orthorhombic")
    with pytest.raises(ValueError, match="unknown solver"):
        ff.fit(data, solver="newton")
    with pytest.raises(ValueError, match="cannot fix 'phi'"):
        ff.fit(data, "orthotropic", fixed={"phi": 0.1})
    with pytest.raises(ValueError, match="unknown nuisance"):
        ff.fit(data, nuisances=("gain",))


def test_cli_errors_exit_2_and_write_nothing(tmp_path, capsys):
    bad = tmp_path / "bad.csv"
    bad.write_text("depth,x\n1,2\n")
    out, plot = tmp_path / "r.json", tmp_path / "fit.png"
    assert cli.main(["fit", str(bad), "--scene", "halfplane", "--out", str(out), "--plot", str(plot)]) == 2
    assert "error" in capsys.readouterr().err
    empty = tmp_path / "empty.csv"
    empty.write_text("")
    assert cli.main(["fit", str(empty), "--scene", "halfplane", "--out", str(out)]) == 2
    deep = tmp_path / "deep.csv"
    deep.write_text("depth,x,sigma_yy\n" + "".join(f"5,{x},0.1\n" for x in (-1, 0, 1)))
    assert cli.main(["fit", str(deep), "--scene", "layer", "--thickness", "2", "--out", str(out)]) == 2
    with pytest.raises(SystemExit) as stop:  # a bad flag: argparse's one line and exit status 2
        cli.main(["fit", "--family", "nope", "--out", str(out)])
    assert stop.value.code == 2
    assert not out.exists() and not plot.exists()
    assert list(tmp_path.glob(".fabricfit-*")) == []


def test_cli_fits_a_csv_and_writes_result_and_plot(tmp_path, capsys):
    data = synthetic(TRUTH, ff.HalfPlane())
    csv, _ = data.to_csv(tmp_path / "d.csv")
    out, plot = tmp_path / "r.json", tmp_path / "fit.png"
    assert (
        cli.main(
            [
                "fit",
                str(csv),
                "--family",
                "incompressible-orthotropic",
                "--starts",
                "1",
                "--out",
                str(out),
                "--plot",
                str(plot),
            ]
        )
        == 0
    )
    r = ff.FitResult.from_json(out.read_text())
    assert abs(r.values["kb1"] - 0.2) < 1e-6 and plot.stat().st_size > 10_000
    assert "[[Variables]]" in capsys.readouterr().out


def test_inadmissible_fixed_values_and_solver_family_mismatch_are_refused():
    data = synthetic(TRUTH, ff.HalfPlane())
    with pytest.raises(ValueError, match=r"fixed kb3 = -0.3 is inadmissible: it must lie in \[-0.25, 0.25\]"):
        ff.fit(data, "orthotropic", fixed={"kb3": -0.3})
    with pytest.raises(ValueError, match=r"fixed r = 1.5 is inadmissible"):
        ff.fit(data, "orthotropic", fixed={"r": 1.5})
    with pytest.raises(ValueError, match="fixed kb3 = -0.2 is inadmissible"):  # kb1 = 0.9 needs kb3 >= 0.155
        ff.fit(data, "orthotropic", fixed={"kb1": 0.9, "kb3": -0.2})
    with pytest.raises(ValueError, match="projected solver needs an orthotropic family"):
        ff.fit(data, "general", solver="projected-adam")


def test_kb3_held_fixed_keeps_kb1_inside_its_admissible_range():
    data = synthetic(TRUTH, ff.HalfPlane())
    r = ff.fit(data, "incompressible-orthotropic", fixed={"kb3": -0.24}, n_starts=1)  # |kb1| < 0.2 there
    assert abs(r.values["kb1"]) < np.sqrt((1 - 0.96) / 2) and bool(ff.is_admissible(r.fabric))
    assert r.intervals["kb1"][1] <= np.sqrt((1 - 0.96) / 2) + 1e-15


def test_compare_against_a_known_fabric():
    data = synthetic(TRUTH, ff.HalfPlane(), force_scale=1.3)
    r = ff.fit(data, "incompressible-orthotropic", n_starts=1)
    cmp = r.compare(TRUTH.scale(3.0))  # the scale of the known fabric does not matter
    for name, want in {"kb1": 0.2, "kb3": -0.2, "r": 2 / 3}.items():
        known, fitted, err = cmp[name]
        assert known == pytest.approx(want, abs=1e-12) and fitted == pytest.approx(want, abs=1e-6) and err >= 0
    with pytest.raises(ValueError, match=r"compare: no known fabric \(a sidecar's \"fabric\": null") as exc:
        r.compare(None)  # the README's own sidecar has "fabric": null
    assert "\n" not in str(exc.value)
    with pytest.raises(ValueError, match="agreement: the fit determines none of kb1, kb3, r"):
        ff.fit(data, "incompressible-orthotropic", fixed={"kb1": 0.2, "kb3": -0.2}).agreement(TRUTH)


def test_the_known_fabrics_joint_test_is_calibrated_and_has_power():
    """agreement's chi^2 of the truth over 60 noisy half-plane datasets: p-values uniform (the fraction below 0.1
    within its binomial band, a Kolmogorov-Smirnov distance below 0.2); a fabric 3 sigma off along the best
    determined combination of kb1 and kb3 is refused (p < 0.05) in most datasets."""
    p, far = [], []
    for seed in range(60):
        r = ff.fit(synthetic(TRUTH, ff.HalfPlane(), noise=1.0, seed=seed), "incompressible-orthotropic",
                   consistency=False)  # fmt: skip
        a = r.agreement(TRUTH)
        assert a["dof"] == 2 and a["parameters"] == ["kb1", "kb3"] and a["left_out"] == 0
        p.append(a["p_value"])
        C = np.asarray(r.covariance)[:2, :2]  # kb1, kb3: the family's parameters, in names order
        w, V = np.linalg.eigh(C)
        shift = 3.0 * np.sqrt(w[0]) * V[:, 0]  # 3 sigma along the best-determined axis
        off = ff.Fabric.incompressible(kb1=r.values["kb1"] + shift[0], kb3=r.values["kb3"] + shift[1])
        far.append(r.agreement(off)["p_value"])
    p = np.sort(p)
    assert 1 <= np.sum(p < 0.1) <= 14  # 6 expected
    assert np.max(np.abs(p - (np.arange(60) + 0.5) / 60)) < 0.2
    assert np.mean(np.asarray(far) < 0.05) > 0.9


def test_cli_free_list(tmp_path, capsys):
    data = synthetic(TRUTH, ff.HalfPlane())
    csv, _ = data.to_csv(tmp_path / "d.csv")
    out = tmp_path / "r.json"
    assert (
        cli.main(["fit", str(csv), "--family", "orthotropic", "--free", "kb1,kb3", "--starts", "1", "--out", str(out)])
        == 2
    )
    assert "r is neither --free nor fixed" in capsys.readouterr().err and not out.exists()
    assert (
        cli.main(
            [
                "fit",
                str(csv),
                "--family",
                "orthotropic",
                "--free",
                "kb1,kb3",
                "--fix",
                "r=0.6666666666666666",
                "--starts",
                "1",
                "--out",
                str(out),
            ]
        )
        == 0
    )
    r = ff.FitResult.from_json(out.read_text())
    assert r.names == ["kb1", "kb3", "force_scale"] and abs(r.values["kb1"] - 0.2) < 1e-6
    assert cli.main(["fit", str(csv), "--free", "kb1,phi", "--out", str(tmp_path / "x.json")]) == 2
    assert "--free phi" in capsys.readouterr().err


def test_sensitivity_figure_draws_every_map():
    from fabricfit.plot import sensitivity_figure

    x, d = np.linspace(-2, 2, 9), np.array([0.5, 1.0, 2.0])
    maps = ff.sensitivity(TRUTH, ff.HalfPlane(), x, d)
    fig = sensitivity_figure(maps, x, d)
    assert sum(ax.get_visible() for ax in fig.axes if ax.get_label() != "<colorbar>") == len(maps)
    with pytest.raises(ValueError, match="no sensitivity map for kb9"):
        sensitivity_figure(maps, x, d, names=["kb9"])


def test_solver_objects_equal_their_names_and_carry_their_settings():
    from fabricfit.inverse import LBFGS, Adam, LevenbergMarquardt, ProjectedAdam, as_solver

    assert as_solver("lm", rtol=1e-7, max_steps=50) == LevenbergMarquardt(rtol=1e-7, max_steps=50)
    assert as_solver("projected-adam", learning_rate=0.1) == ProjectedAdam(learning_rate=0.1)
    assert isinstance(as_solver("lbfgs"), LBFGS) and as_solver(Adam(max_steps=7)) == Adam(max_steps=7)
    with pytest.raises(ValueError, match="unknown solver 'newton'"):
        as_solver("newton")
    data = synthetic(TRUTH, ff.HalfPlane(), noise=1.0, seed=4)
    by_name = ff.fit(data, "incompressible-orthotropic", solver="lm", n_starts=1)
    by_object = ff.fit(data, "incompressible-orthotropic", solver=LevenbergMarquardt(), n_starts=1)
    assert by_object.solver == "lm" and by_object.values == by_name.values and by_object.errors == by_name.errors
    loose = ff.fit(data, "incompressible-orthotropic", solver=LevenbergMarquardt(max_steps=1), n_starts=1)
    assert loose.steps <= 1 and not loose.converged


def test_fits_are_scale_free_from_ten_to_minus_200_to_plus_200():
    """sigma_yy and sigma_err times 10^k: the same fabric, the same relative errors, the force scale
    times 10^k; without sigma_err chi^2 scales by 10^2k (issue 15, rows 6-8)."""
    base = synthetic(TRUTH, ff.HalfPlane(), noise=1.0, seed=11, force_scale=1.1)
    ref = ff.fit(base, "incompressible-orthotropic", n_starts=1)
    for k in (-200, -30, 30, 200):
        c = 10.0**k
        r = ff.fit(
            base.replace(sigma_yy=base.sigma_yy * c, sigma_err=base.sigma_err * c),
            "incompressible-orthotropic",
            n_starts=1,
        )
        assert r.converged and np.isfinite(r.chi2)
        for n in ("kb1", "kb3"):
            assert abs(r.values[n] - ref.values[n]) < 1e-7 and abs(r.errors[n] / ref.errors[n] - 1) < 1e-6, (k, n)
        assert abs(r.values["force_scale"] / (c * ref.values["force_scale"]) - 1) < 1e-7
        assert abs(r.errors["force_scale"] / (c * ref.errors["force_scale"]) - 1) < 1e-6
        assert abs(r.chi2 / ref.chi2 - 1) < 1e-6
    bare = base.replace(sigma_err=None)
    ref = ff.fit(bare, "incompressible-orthotropic", n_starts=1)
    r = ff.fit(bare.replace(sigma_yy=bare.sigma_yy * 1e100), "incompressible-orthotropic", n_starts=1)
    assert abs(r.values["kb1"] - ref.values["kb1"]) < 1e-7 and abs(r.errors["kb1"] / ref.errors["kb1"] - 1) < 1e-6
    assert abs(r.chi2 / (1e200 * ref.chi2) - 1) < 1e-6
