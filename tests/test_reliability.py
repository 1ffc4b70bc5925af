"""The second battery of bad and extreme inputs (issue 30's table): one test per row, the row numbers the
issue's. Each input is refused with one line naming the problem, or handled right; the command line exits 2
(or 128 + a signal) and leaves nothing behind."""

import json
import os
import signal
import subprocess
import sys
import time

import jax
import numpy as np
import pytest

import fabricfit as ff
from fabricfit import cli
from fabricfit.inverse.analysis import chi2_tail, fit_status, may_be_misfit
from fabricfit.inverse.consistency import distinct_labels, verdict

X = np.linspace(-3, 3, 13)
DEPTHS = np.array([1.0, 2.0, 3.0])
TRUTH = ff.Fabric.incompressible(kb1=0.15, kb3=-0.1)


def _profiles(sign=1.0, err=0.01, scene=None, noise=0.0, seed=0, name="arrays"):
    scene = scene or ff.HalfPlane()
    s = np.asarray(ff.sigma_yy(TRUTH, scene, X, DEPTHS))
    s = s + noise * np.random.default_rng(seed).standard_normal(s.shape)
    return ff.Profiles.from_arrays(DEPTHS, X, sign * s, err, scene=scene, name=name)


def _cli(args, capsys):
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.err.strip().splitlines(), cap.out


# ----------------------------------------------------------------------------- rows 1-2: memory
def _jittered(n_depths, n_x, shared, seed=0):
    """n_depths x n_x points of a half-plane profile, the sensors' x the same at every depth or jittered per depth."""
    rng = np.random.default_rng(seed)
    depths = np.linspace(1.0, 5.0, n_depths)
    x0 = np.linspace(-6, 6, n_x)
    xs = [x0 if shared else x0 + rng.uniform(-0.05, 0.05, n_x) for _ in depths]
    s = [np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), x, np.array([d])))[0] for x, d in zip(xs, depths)]
    return ff.Profiles.from_arrays(list(depths), xs, s, 0.01, scene=ff.HalfPlane())


def _solve_temp_bytes(data):
    """The temporary memory XLA reserves for the compiled fit of ``data`` (its memory analysis)."""
    from fabricfit.inverse.batching import solve_batch
    from fabricfit.inverse.problem import prepare
    from fabricfit.inverse.solvers import LevenbergMarquardt

    pb = prepare([data], "incompressible-orthotropic", fixed={}, nuisances=("force_scale",))
    compiled = solve_batch.lower(
        pb.model, None, pb.points, pb.targets, pb.weights, LevenbergMarquardt(), n_starts=2
    ).compile()
    return compiled.memory_analysis().temp_size_in_bytes


def test_rows1_2_a_fit_s_memory_grows_with_its_points_not_with_depths_times_positions():
    """Per-depth sensor positions (every x distinct) made a tensor grid of depths x all positions: 40 x 40 points
    held 40 x 1600. The compiled fit of the jittered layout now reserves what the shared layout does."""
    shared, jittered = _jittered(40, 40, True), _jittered(40, 40, False)
    assert np.unique(jittered.x).size == 1600 and np.unique(shared.x).size == 40
    b_shared, b_jittered = _solve_temp_bytes(shared), _solve_temp_bytes(jittered)
    assert b_jittered < 1.2 * b_shared, (b_shared, b_jittered)


def test_rows1_2_the_leave_one_out_check_needs_no_memory_beyond_the_fit_s(monkeypatch):
    """The refits were G batched solves (chunked under the budget); linearised at the optimum they are host linear
    algebra on the fit's J: a budget the fit itself fits in is enough for the check of 40 depths."""
    from fabricfit.inverse import memory
    from fabricfit.inverse.problem import prepare

    data = _jittered(40, 15, False)
    pb = prepare([data], "incompressible-orthotropic", fixed={}, nuisances=("force_scale",))
    budget = (memory.BASE_BYTES + 1.5 * memory.pair_bytes(pb.model, pb.points)) / ff.guards.MEMORY_FRACTION
    monkeypatch.setenv("FABRICFIT_MEMORY", str(int(budget)))
    c = ff.fit(data, n_starts=1, consistency=True).consistency
    assert len(c["statistic"]) == 40 and c["consistent"] and c["refits"] == "linearised"


def test_rows1_2_a_fit_beyond_the_memory_is_refused_up_front_with_its_size_and_the_way_out(
    tmp_path, capsys, monkeypatch
):
    data = _jittered(8, 20, False)
    path, _ = data.to_csv(tmp_path / "big.csv")
    monkeypatch.setenv("FABRICFIT_MEMORY", "2M")
    with pytest.raises(ValueError, match=r"needs about .* of memory, more than the 2.1 MB available"):
        ff.fit(data, n_starts=4, consistency=False)
    code, err, _ = _cli(["fit", str(path), "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and len(err) == 1 and "of memory" in err[0] and "FABRICFIT_MEMORY" in err[0]
    assert sorted(os.listdir(tmp_path)) == ["big.csv", "big.json"]


def test_rows1_2_no_consistency_on_the_command_line(tmp_path, capsys):
    path, _ = _profiles(noise=0.002).to_csv(tmp_path / "d.csv")
    code, _, out = _cli(["fit", str(path), "--family", "incompressible-orthotropic", "--no-consistency",
                         "--out", str(tmp_path / "r.json")], capsys)  # fmt: skip
    assert code == 0 and "[[Consistency]]" not in out
    assert json.loads((tmp_path / "r.json").read_text())["consistency"] == {}
    code, _, out = _cli(["fit", str(path), "--family", "incompressible-orthotropic"], capsys)
    assert code == 0 and "[[Consistency]]" in out  # on by default for a half-plane


# ----------------------------------------------------------------------------- rows 3-5, 10: answers
@pytest.mark.parametrize("tiny", [1e-300, 1e-160])
def test_row3_an_uncertainty_far_below_the_data_is_refused_naming_its_row(tmp_path, capsys, tiny):
    path, _ = _profiles().to_csv(tmp_path / "d.csv")
    lines = path.read_text().splitlines()
    fields = lines[5].split(",")
    lines[5] = ",".join(fields[:3] + [repr(tiny)])
    path.write_text("\n".join(lines) + "\n")
    with pytest.raises(ValueError, match=r"^d\.csv:6: column sigma_err: .* times the largest \|sigma_yy\|"):
        ff.Profiles.from_csv(path)
    code, err, _ = _cli(["fit", str(path), "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and len(err) == 1 and "d.csv:6" in err[0] and not (tmp_path / "r.json").exists()


@pytest.mark.parametrize("k", [-60, -9, 9, 60])
def test_row3_a_fit_is_scale_safe_in_the_weights(k):
    """sigma_err times 10^k: the same optimum, errors times 10^k, chi^2 times 10^-2k (LM's absolute tolerances
    stopped a fit of errors 1e9 times too large at its start)."""
    base = _profiles(noise=0.002)
    ref = ff.fit(base, n_starts=1, consistency=False)
    scaled = ff.fit(base.replace(sigma_err=base.sigma_err * 10.0**k), n_starts=1, consistency=False)
    assert scaled.status == "converged" and scaled.steps > 2
    for n in ref.names:
        np.testing.assert_allclose(scaled.values[n], ref.values[n], rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(scaled.errors[n], ref.errors[n] * 10.0**k, rtol=1e-5)
    np.testing.assert_allclose(scaled.chi2, ref.chi2 * 10.0 ** (-2 * k), rtol=1e-6)


def test_row3_a_fit_without_finite_residuals_is_no_answer(tmp_path, capsys, monkeypatch):
    status, notes = fit_status("max_steps", float("inf"), 10, True, True)
    assert status == "nonfinite" and "no start gave finite residuals" in notes[0]
    real = ff.inverse.fit
    data = _profiles(noise=0.002)
    path, _ = data.to_csv(tmp_path / "d.csv")

    def broken(*a, **k):  # a fit whose solve met only non-finite residuals
        r = real(*a, **k)
        status, notes = fit_status("max_steps", float("inf"), r.dof, True, True)
        return ff.FitResult(**{**r.__dict__, "status": status, "converged": False, "warnings": notes})

    monkeypatch.setattr(ff.inverse, "fit", broken)
    code, err, out = _cli(["fit", str(path), "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and len(err) == 1 and "no start gave finite residuals" in err[0] and "nothing written" in err[0]
    assert "[[Fit]]" in out and not (tmp_path / "r.json").exists()


def test_row4_tension_positive_data_with_the_force_held_are_refused(tmp_path, capsys):
    data = _profiles(sign=-1.0)
    with pytest.raises(ValueError, match=r"sigma_yy is mostly negative .* compression-positive.*multiply sigma_yy"):
        ff.fit(data, nuisances=())
    path, _ = data.to_csv(tmp_path / "d.csv")
    code, err, _ = _cli(["fit", str(path), "--nuisance", "none", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and len(err) == 1 and "compression-positive" in err[0] and not (tmp_path / "r.json").exists()


def test_row5_tension_positive_data_with_a_free_force_scale_fit_with_a_warning():
    r = ff.fit(_profiles(sign=-1.0, noise=0.002), n_starts=1)
    assert r.values["force_scale"] < 0
    np.testing.assert_allclose([r.values["kb1"], r.values["kb3"]], [0.15, -0.1], atol=5 * max(r.errors.values()))
    text = " ".join(r.warnings)
    assert "sigma_yy is mostly negative" in text and "force_scale = -" in text and "compression-positive" in text
    assert "[[Warning]] force_scale = -" in r.report()


def test_a_misfit_far_beyond_the_errors_is_a_warning():
    """A layer's profiles fitted as a half-plane at 0.1 % errors: chi^2/dof in the hundreds is itself a warning."""
    layer = ff.Layer(thickness=3.5, base="no-slip")
    s = np.asarray(ff.sigma_yy(TRUTH, layer, X, DEPTHS, rtol=1e-8))
    data = ff.Profiles.from_arrays(DEPTHS, X, s, 1e-3 * s.max(), scene=ff.HalfPlane())
    r = ff.fit(data, n_starts=1, consistency=False)
    assert r.reduced_chi2 > 10
    misfit = [w for w in r.warnings if "does not describe these data within their errors" in w]
    # the half-plane's settings to check: its moved surface among them, no thickness or base (it has none)
    assert misfit and "surface [" in misfit[0] and "thickness" not in misfit[0] and "base" not in misfit[0]
    good = ff.fit(_profiles(noise=0.002, err=0.002), n_starts=1, consistency=False)
    assert not any("within their errors" in w for w in good.warnings)


@pytest.mark.parametrize(
    "scenes, named, absent",
    [
        ([ff.HalfPlane()], ["force angle", "surface [", "widths"], ["thickness", "base"]),
        ([ff.Layer(thickness=3.0)], ["thickness", "base", "force angle", "surface ["], ["load position"]),
        ([ff.Box(width=8.0, thickness=3.0)], ["width,", "thickness", "base", "load position", "surface ["], []),
        ([ff.HalfPlane(), ff.Layer(thickness=3.0)], ["thickness", "base", "surface ["], []),  # a joint fit's
    ],
)
def test_a_misfits_advice_names_the_scenes_settings_surface_included(scenes, named, absent):
    """A chi^2 far beyond the errors asks to check the scene: the settings of the fit's scenes, their ``surface``
    (the continuum's free surface above the depth origin, docs/scenes.md) among them."""
    for agree, status in ((True, "converged"), (False, "failed")):
        got, warnings = fit_status("converged", 1e5, 100, True, agree, scenes)
        advice = next(w for w in warnings if "does not describe these data" in w)
        assert got == status and all(n in advice for n in named) and not any(a in advice for a in absent), advice
        assert "depth origin" in advice[advice.index("surface [") :]


def test_chi2_tail_and_its_prefilter():
    from scipy.stats import chi2

    for dof in (1, 3, 10, 100, 10_000):
        for q in (0.5, 0.9, 1 - 1e-4, 1 - 1e-6, 1 - 1e-9):
            x = chi2.isf(1 - q, dof)
            np.testing.assert_allclose(chi2_tail(x, dof), 1 - q, rtol=1e-6)
            if 1 - q < 1e-5:  # the cheap prefilter never hides a misfit
                assert may_be_misfit(x, dof), (dof, q)
    assert not may_be_misfit(100.0, 100) and chi2_tail(np.inf, 3) == 0.0 and np.isnan(chi2_tail(1.0, 0))


def test_row10_a_window_far_wider_than_the_data_is_no_answer():
    """sensor_width = 1e6: every profile is flat, P/1e6, whatever the fabric; the starts disagree at a chi^2/dof
    of hundreds. The fit says it failed, and the directions it cannot see have no 1e-12 errors."""
    data = _profiles(noise=0.002).replace(scene=ff.HalfPlane(sensor_width=1e6))
    with pytest.warns(ff.inverse.FitFailedWarning):
        r = ff.fit(data, "incompressible-orthotropic", consistency=False)
    assert r.status == "failed" and not r.converged
    assert r.warnings[0].startswith("the fit failed")
    for n in ("kb1", "kb3"):
        assert np.isnan(r.errors[n]) and np.isnan(r.intervals[n][0]), (n, r.errors[n])
    assert "+/- nan   (no uncertainty: the fit found no answer)" in r.report()


# ----------------------------------------------------------------------------- rows 6-9: the command line
def _spawn(tmp_path, prelude, args):
    """The command line in a subprocess, after ``prelude`` (Python run first, e.g. a patch that makes a phase slow
    and says so on stdout)."""
    code = f"import sys\n{prelude}\nfrom fabricfit.cli import main\nsys.exit(main(sys.argv[1:]))"
    return subprocess.Popen(
        [sys.executable, "-c", code, *args], cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True
    )


def _wait_for(p, word, timeout=240):
    t = time.perf_counter()
    while time.perf_counter() - t < timeout:
        line = p.stdout.readline()
        if word in line:
            return
        if p.poll() is not None:
            break
    raise AssertionError(f"no {word!r} from the subprocess: {p.stderr.read()}")


SLOW_SAVE = """
import matplotlib.figure, time
def slow(self, fname, **kw):
    open(fname, "wb").write(b"partial")
    print("SAVING", flush=True)
    time.sleep(60)
matplotlib.figure.Figure.savefig = slow
"""

SLOW_FIT = """
import time, fabricfit.inverse
def slow(*a, **k):
    print("WORKING", flush=True)
    time.sleep(60)
fabricfit.inverse.fit = slow
"""


@pytest.mark.parametrize(
    "prelude, word, sig",
    [
        (SLOW_SAVE, "SAVING", signal.SIGTERM),
        (SLOW_SAVE, "SAVING", signal.SIGHUP),
        (SLOW_FIT, "WORKING", signal.SIGTERM),
    ],
    ids=["SIGTERM while writing", "SIGHUP while writing", "SIGTERM while fitting"],
)
def test_row6_a_signal_leaves_nothing_behind(tmp_path, prelude, word, sig):
    data, _ = _profiles(noise=0.002).to_csv(tmp_path / "d.csv")
    args = ["fit", "d.csv", "--family", "incompressible-orthotropic", "--out", "r.json", "--plot", "f.png"]
    p = _spawn(tmp_path, prelude, args)
    _wait_for(p, word)
    p.send_signal(sig)
    _, err = p.communicate(timeout=60)
    name = signal.Signals(sig).name
    assert p.returncode == 128 + sig, err
    assert err.strip().splitlines() == [f"fabricfit: {cli.SIGNALS[name]}: nothing written"]
    assert sorted(os.listdir(tmp_path)) == ["d.csv", "d.json"]  # no hidden temporary file either


@pytest.mark.parametrize("where", ["array", "scene"])
def test_row7_a_sidecar_nested_beyond_reason_is_one_line(tmp_path, capsys, where):
    path, side = _profiles().to_csv(tmp_path / "d.csv")
    scene = json.dumps(json.loads(side.read_text())["scene"])
    if where == "array":
        side.write_text('{"scene": ' + scene + ', "description": ' + "[" * 100_000 + "]" * 100_000 + "}")
    else:
        side.write_text('{"scene": ' + '{"a": ' * 50_000 + "1" + "}" * 50_000 + "}")
    with pytest.raises(ValueError, match=r"^d\.json: JSON nested too deeply"):
        ff.Profiles.from_csv(path)
    code, err, _ = _cli(["fit", str(path)], capsys)
    assert code == 2 and len(err) == 1 and "nested too deeply" in err[0]


def test_rows8_9_sampler_flags_beyond_range_are_one_line_and_refused_up_front(tmp_path, capsys):
    code, err, _ = _cli(["sample", "--seed", "99999999999999999999", "--out", str(tmp_path / "p.json")], capsys)
    assert code == 2 and len(err) == 1 and "seed must be an integer in [0, 2^63 - 1]" in err[0]
    t = time.perf_counter()
    code, err, _ = _cli(["sample", "--draws", "1000000000", "--out", str(tmp_path / "p.json")], capsys)
    assert code == 2 and len(err) == 1 and "4 chains x (500 warmup + 1000000000 draws) needs about" in err[0]
    assert "--draws" in err[0]
    code, err, _ = _cli(["sample", "--warmup", "100000000", "--draws", "1", "--chains", "1"], capsys)
    assert code == 2 and len(err) == 1 and "(100000000 warmup + 1 draws) needs about" in err[0]
    assert time.perf_counter() - t < 30  # before the fit and the chains
    assert os.listdir(tmp_path) == []


def test_an_unexpected_error_is_one_line_and_debug_shows_the_traceback(capsys, monkeypatch):
    def boom(*a, **k):
        raise RuntimeError("something no check foresaw\nsecond line")

    monkeypatch.setattr(ff.inverse, "fit", boom)
    code, err, _ = _cli(["fit"], capsys)
    assert code == 2 and len(err) == 1
    assert err[0].startswith("fabricfit fit: error: unexpected RuntimeError: something no check foresaw second line")
    with pytest.raises(RuntimeError):
        cli.main(["fit", "--debug"])


# ----------------------------------------------------------------------------- rows 11-17
def test_row11_per_depth_blocks_with_per_depth_errors_of_different_lengths():
    xs = [np.linspace(-3, 3, 5), np.linspace(-3, 3, 7)]
    s = [np.ones(5), np.ones(7)]
    d = ff.Profiles.from_arrays([1.0, 2.0], xs, s, [np.full(5, 0.1), np.full(7, 0.2)], scene=ff.HalfPlane())
    assert d.n_points == 12 and d.sigma_err.tolist() == [0.1] * 5 + [0.2] * 7
    with pytest.raises(ValueError, match=r"block 1: x has 7 points but sigma_err has 6"):
        ff.Profiles.from_arrays([1.0, 2.0], xs, s, [np.full(5, 0.1), np.full(6, 0.2)], scene=ff.HalfPlane())


def test_row12_datasets_named_nan_and_inf_round_trip():
    a = _profiles(noise=0.002, seed=1, name="nan")
    b = _profiles(noise=0.002, seed=2, name="inf", scene=ff.HalfPlane(angle=0.2))
    r = ff.fit([a, b], n_starts=1)
    back = ff.FitResult.from_json(r.to_json())
    assert [d["label"] for d in back.datasets] == ["nan", "inf"]
    assert back.consistency["labels"] == ["nan", "inf"] and back.names == r.names
    assert back.report() == r.report()


@pytest.mark.parametrize(
    "bad, match",
    [
        (dict(sigma_yy=np.ones(39) + 1e-3j), "sigma_yy is complex"),
        (dict(sigma_err=np.ones(39, dtype=bool)), "sigma_err is boolean"),
        (dict(sigma_err=True), "sigma_err is boolean"),
        (dict(x=np.array(["1.0"] * 39)), "x must hold real numbers, got strings"),
    ],
    ids=["row13 complex sigma_yy", "row14 bool sigma_err", "row14 bool scalar", "strings"],
)
def test_rows13_14_arrays_that_are_not_real_numbers_are_refused(bad, match):
    args = dict(depth=np.repeat(DEPTHS, 13), x=np.tile(X, 3), sigma_yy=np.ones(39), sigma_err=0.1)
    with pytest.raises(ValueError, match=match):
        ff.Profiles.from_arrays(**{**args, **bad}, scene=ff.HalfPlane())
    with pytest.raises(ValueError, match=match):
        ff.Profiles(**{**args, "sigma_err": np.full(39, 0.1), **bad}, scene=ff.HalfPlane())


@pytest.mark.parametrize("kw", [dict(n_values=1), dict(n_values=0), dict(values=[0.1])], ids=["1", "0", "values"])
def test_row15_a_profile_needs_two_values(kw):
    with pytest.raises(ValueError, match=r"(n_values must be an integer >= 2|at least 2 finite values)"):
        ff.profile(_profiles(noise=0.002), "kb3", **kw)


def test_row16_depths_a_hair_apart_get_labels_that_tell_them_apart_and_the_warning_quotes_the_named_one():
    assert distinct_labels([1.0, 2.0, 2.5]) == ["1", "2", "2.5"]
    assert distinct_labels([1.0, 1.0000001, 3.0]) == ["1", "1.0000001", "3"]
    other = ff.Fabric.incompressible(kb1=-0.3, kb3=0.05)
    depths = [1.0, 1.0000001, 2.0, 3.0]
    fabrics = [TRUTH, other, TRUTH, TRUTH]
    s = np.concatenate(
        [np.asarray(ff.sigma_yy(f, ff.HalfPlane(), X, np.array([d])))[0] for f, d in zip(fabrics, depths)]
    )
    data = ff.Profiles.from_arrays(np.repeat(depths, X.size), np.tile(X, 4), s, 0.002, scene=ff.HalfPlane())
    r = ff.fit(data, n_starts=1)
    c = r.consistency
    assert c["labels"] == ["1", "1.0000001", "2", "3"] and not c["consistent"]
    message = verdict(c)
    k = int(np.argmin(c["p_values"]))
    assert f"leaving out depth {c['labels'][k]} moves the fabric parameters by T = {c['statistic'][k]:.3g}" in message


def test_row17_the_warning_says_which_depth_decided_the_test_and_which_disagrees_most():
    c = dict(groups="depth", labels=["1", "2", "3"], statistic=[40.0, 9.0, 1.0], dof=[2, 2, 2],
             p_values=[2e-9, 0.011, 0.6], p_bonferroni=6e-9, alpha=0.01, consistent=False, worst="2",
             chi2_drop_excess=[0.5, 7.0, -0.2])  # fmt: skip
    text = verdict(c)
    assert "leaving out depth 1 moves the fabric parameters by T = 40 (chi^2 with 2 dof, p = 2e-09" in text
    assert "the depth that disagrees most with the rest is 2 (leaving it out lowers chi^2 by 7 sd" in text
    assert "its own shift T = 9, p = 0.011" in text
    c["worst"] = "1"
    assert "that depth disagrees with the rest" in verdict(c)


def test_notebook02_compare_is_known_fitted_error():
    """compare returns (known, fitted, standard error): notebook 02's check uses fitted - known against it."""
    r = ff.fit(_profiles(noise=0.002), n_starts=1)
    known, fitted, err = r.compare(TRUTH)["kb1"]
    assert known == pytest.approx(0.15) and fitted == r.values["kb1"] and err == r.errors["kb1"]
    assert jax.numpy.isfinite(err)


# ----------------------------------------------------------------------------- what a new user broke next
def test_a_failed_fit_on_the_command_line_is_one_line_on_stderr(tmp_path, capfd):
    """Python's warnings (FitFailedWarning, IdentifiabilityWarning, numpy's) went to stderr before the error line;
    the report carries them. A subprocess: pytest's own capture would hide them."""
    data = _profiles(noise=0.002).replace(scene=ff.HalfPlane(sensor_width=1e6))
    path, _ = data.to_csv(tmp_path / "d.csv")
    code = "import sys; from fabricfit.cli import main; sys.exit(main(sys.argv[1:]))"
    args = ["fit", str(path), "--family", "incompressible-orthotropic"]
    p = subprocess.run([sys.executable, "-c", code, *args], capture_output=True, text=True)
    assert p.returncode == 2 and len(p.stderr.strip().splitlines()) == 1, p.stderr
    assert "the fit failed" in p.stderr and "[[Warning]]" in p.stdout


def test_a_signal_during_the_imports_ends_the_command(tmp_path):
    """The console script installs its handlers before importing JAX (fabricfit_launch): a Ctrl-C in the first
    second was swallowed by a garbage-collection callback and the fit went on to write its outputs."""
    code = "import sys; from fabricfit_launch import main; sys.argv[0] = 'fabricfit'; main()"
    p = subprocess.Popen([sys.executable, "-c", code, "fit", "--out", "r.json"], cwd=tmp_path, stderr=subprocess.PIPE,
                         text=True)  # fmt: skip
    time.sleep(0.3)
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130 and err.strip().splitlines() == ["fabricfit: interrupted (Ctrl-C): nothing written"]
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("delay", [0.3, 0.8])
def test_a_signal_during_the_imports_of_python_m_fabricfit_ends_the_command(tmp_path, delay):
    """``python -m fabricfit`` imports the package before its __main__: the package installs the console
    script's handlers itself for that command (a new user's Ctrl-C at 0.35-0.9 s was swallowed, exit 0, outputs
    written)."""
    p = subprocess.Popen([sys.executable, "-m", "fabricfit", "fit", "--out", "r.json"], cwd=tmp_path,
                         stderr=subprocess.PIPE, text=True)  # fmt: skip
    time.sleep(delay)
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=60)[1]
    assert p.returncode == 130 and err.strip().splitlines()[-1] == "fabricfit: interrupted (Ctrl-C): nothing written"
    assert os.listdir(tmp_path) == []


def test_importing_fabricfit_leaves_the_signal_handlers_alone():
    """Only the command line installs them: a program that imports fabricfit keeps Python's own."""
    code = ("import signal; h = signal.getsignal(signal.SIGINT); import fabricfit; "
            "print(signal.getsignal(signal.SIGINT) is h)")  # fmt: skip
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True).stdout
    assert out.strip() == "True"


def test_weights_spanning_1e200_fit_without_overflow():
    """Every error 1e100 times the data's peak but one 1e-100 times it (all inside the allowed range): a median
    weight scale put the small one's weight at 1e201 and chi^2 overflowed (status nonfinite)."""
    base = _profiles(noise=0.002)
    peak = np.abs(base.sigma_yy).max()
    e = np.full(base.n_points, 1e100 * peak)
    e[5] = 1e-100 * peak
    r = ff.fit(base.replace(sigma_err=e), n_starts=1, consistency=False)
    assert r.status != "nonfinite" and np.isfinite(r.chi2)


@pytest.mark.parametrize("k", [-306, -300])
def test_data_and_errors_near_the_smallest_floats_fit_as_at_scale_one(k):
    """sigma_yy and sigma_err x 10^k with subnormal errors: 1/sigma_err is not finite, so the weights are formed
    after the data's scale is taken out."""
    base = _profiles(noise=0.002)
    ref = ff.fit(base, n_starts=1, consistency=False)
    tiny = ff.fit(base.replace(sigma_yy=base.sigma_yy * 10.0**k, sigma_err=base.sigma_err * 10.0**k), n_starts=1,
                  consistency=False)  # fmt: skip
    np.testing.assert_allclose([tiny.values["kb1"], tiny.values["kb3"]], [ref.values["kb1"], ref.values["kb3"]],
                               rtol=1e-5)  # fmt: skip


@pytest.mark.parametrize(
    "arrays, match",
    [
        (dict(sigma_yy=[1.0, True, 0.5, 0.2]), "sigma_yy holds booleans"),
        (dict(sigma_err=[0.1, np.True_, 0.1, 0.1]), "sigma_err holds booleans"),
        (dict(sigma_yy=np.ma.masked_array([1.0, 0.8, 0.5, 0.2], [0, 1, 0, 0])), "masked array"),
    ],
    ids=["bool in a list", "numpy bool in a list", "masked"],
)
def test_booleans_in_lists_and_masked_arrays_are_refused(arrays, match):
    args = dict(depth=1.0, x=[-1.0, 0.0, 1.0, 2.0], sigma_yy=[1.0, 0.8, 0.5, 0.2], sigma_err=[0.1] * 4)
    with pytest.raises(ValueError, match=match):
        ff.Profiles.from_arrays(**{**args, **arrays}, scene=ff.HalfPlane())


def test_a_profile_interval_does_not_depend_on_how_coarsely_it_is_scanned():
    """The crossing interpolated in sqrt(chi^2 - min) is exact for a quadratic profile: where the profile is
    quadratic over the scan (errors small against the curvature of the model: 0.1 % here, kb1 +/- 0.007), two
    values bound the same interval as 21 (a linear interpolation of chi^2 made it 3-5 x too narrow). At 1 %
    errors the profile over +/- 4 sigma is not quadratic and a 2-value scan is off by 0.2 of the width: scan
    finer there (the default is 21)."""
    data = _profiles(noise=0.0002, err=0.001)
    fine = ff.profile(data, "kb1", n_values=21).interval()
    coarse = ff.profile(data, "kb1", n_values=2).interval()
    np.testing.assert_allclose(coarse, fine, rtol=0, atol=0.05 * (fine[1] - fine[0]))
    with pytest.raises(ValueError, match="width must be a finite number > 0"):
        ff.profile(data, "kb1", width=-1.0)


def test_a_sidecar_integer_beyond_float_is_one_line_naming_the_file(tmp_path, capsys):
    path, side = _profiles().to_csv(tmp_path / "d.csv")
    for digits in (400, 5000):
        d = json.loads(side.read_text())
        text = json.dumps(d).replace('"force": 1.0', '"force": 1' + "0" * digits)
        side.write_text(text)
        with pytest.raises(ValueError, match=r"^d\.json"):
            ff.Profiles.from_csv(path)
        code, err, _ = _cli(["fit", str(path)], capsys)
        assert code == 2 and len(err) == 1 and "d.json" in err[0]


def test_flag_errors_are_one_line(capsys):
    with pytest.raises(SystemExit) as exc:
        cli.main(["sample", "--seed", "1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert exc.value.code == 2 and len(err) == 1 and "invalid int value: '1.5'" in err[0]


def test_an_output_may_not_overwrite_the_input_or_its_sidecar(tmp_path, capsys):
    path, side = _profiles(noise=0.002).to_csv(tmp_path / "base.csv")
    before = side.read_text()
    code, err, _ = _cli(["fit", str(path), "--out", str(side)], capsys)
    assert code == 2 and len(err) == 1 and "is an input" in err[0] and side.read_text() == before


def test_vacuous_settings_and_checks_are_refused_or_skipped():
    data = _profiles(noise=0.002)
    with pytest.raises(ValueError, match="max_steps must be an integer >= 1"):
        ff.fit(data, max_steps=0)
    with pytest.raises(ValueError, match="n_starts must be an integer >= 1"):
        ff.fit(data, n_starts=True)
    with pytest.raises(ValueError, match="consistency must be True, False or None"):
        ff.fit(data, consistency="no")
    with pytest.raises(ValueError, match="fixed kb3 is a boolean"):
        ff.fit(data, fixed={"kb3": True})
    one = ff.Profiles.from_arrays(2.0, X, np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), X, 2.0)), 0.01,
                                  scene=ff.HalfPlane())  # fmt: skip
    assert ff.fit(one, n_starts=1, consistency=True).consistency == {}  # one depth: nothing to compare
