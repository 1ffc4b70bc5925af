"""The Box scene through the whole pipeline, which asks the scene protocol and never the type: a fit recovers
the fabric it was made from (the walls matter: a Layer fitted to the same data is biased), a joint fit with a
half-plane, an experiment design among boxes, a short posterior, the figure, the sidecar and the command line."""

import json

import numpy as np
import pytest

import fabricfit as ff

TRUTH = ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.12)
BOX = ff.Box(width=3.0, thickness=1.5, base="no-slip", load_x=0.4)  # point sensors: the windows cost time
X, DEPTHS = np.linspace(-1.45, 1.45, 16), np.array([0.4, 0.8, 1.2])


def _data(scene=BOX, noise=0.0, seed=0, name="box"):
    s = np.asarray(ff.sigma_yy(TRUTH, scene, X, DEPTHS, rtol=1e-10))
    err = 0.01 * np.abs(s).max()
    s = s + noise * err * np.random.default_rng(seed).standard_normal(s.shape)
    return ff.Profiles.from_arrays(DEPTHS, X, s, err, scene=scene, name=name)


@pytest.fixture(scope="module")
def box_fit():
    return ff.fit(_data(), n_starts=2)  # the default family of a box: orthotropic


def test_a_box_fit_recovers_its_fabric_and_a_layer_fit_of_the_same_data_does_not(box_fit):
    r = box_fit
    assert r.family == "orthotropic" and r.status == "converged" and r.scene["type"] == "box"
    np.testing.assert_allclose([r.values[k] for k in ("kb1", "kb3", "r")], [0.15, -0.12, 0.3], atol=1e-5)
    layer = ff.Layer(thickness=1.5, base="no-slip")
    shifted = _data().replace(scene=layer, x=_data().x - 0.4)  # the same points seen from the load, no walls
    wrong = ff.fit(shifted, n_starts=2, consistency=False)
    assert wrong.reduced_chi2 > 100 * max(r.reduced_chi2, 1e-6)


def test_a_box_result_predicts_and_round_trips(box_fit):
    back = ff.FitResult.from_json(box_fit.to_json())
    assert back.scene == BOX.to_dict()
    np.testing.assert_allclose(back.predict(X[:5], DEPTHS[:1]), box_fit.predict(X[:5], DEPTHS[:1]), rtol=1e-12)
    np.testing.assert_allclose(box_fit.predict(X, DEPTHS), _data().sigma_yy.reshape(3, -1), rtol=1e-6, atol=1e-9)
    import warnings

    with warnings.catch_warnings():  # the modes reach rtol's tail at the fitted fabric too: no false warning
        warnings.simplefilter("error", ff.ResolutionWarning)
        box_fit.predict(X, DEPTHS)


def test_the_offset_nuisance_moves_the_load_between_fixed_walls():
    truth = ff.Box(width=3.0, thickness=1.5, base="no-slip", load_x=0.5)
    data = _data(truth).replace(scene=BOX)  # the experimenter thinks the load is at 0.4
    r = ff.fit(data, nuisances=("force_scale", "offset"), n_starts=2, consistency=False)
    np.testing.assert_allclose(r.values["offset"], 0.1, atol=1e-6)
    np.testing.assert_allclose(r.values["kb1"], 0.15, atol=1e-5)
    # the curve moves the load between the walls as the fit did (moving the sensors instead: 5 % off, NaN past a wall)
    want = _data(truth).sigma_yy.reshape(DEPTHS.size, -1)
    np.testing.assert_allclose(r.predict(X, DEPTHS), want, rtol=0, atol=1e-5 * np.abs(want).max())


def test_a_load_fitted_beyond_a_wall_is_read_as_its_mirror_image():
    """The walls are mirror planes: a load at W/2 + d has the field of one at W/2 - d (the same numbers), so a
    fitted offset may land beyond a wall; the report says so and where the load is read to be."""
    from fabricfit.inverse.analysis import scene_warnings
    from fabricfit.inverse.model import build_model

    inside, beyond = ff.Box(width=3.0, thickness=1.5, load_x=1.42), ff.Box(width=3.0, thickness=1.5, load_x=1.5)
    at = ff.response.points_of(np.full(X.size, 0.8), X)
    moved = beyond.offset(at, 0.08)[0]  # the load at 1.58, 0.08 beyond the wall: the field of one at 1.42
    np.testing.assert_allclose(ff.response.stress_points(TRUTH, moved, at).yy,
                               ff.response.stress_points(TRUTH, inside, at).yy, rtol=1e-10, atol=1e-12)  # fmt: skip
    assert inside.offset_note(0.05) == "" and BOX.offset_note(-1.0) == ""
    note = beyond.offset_note(0.08)
    assert "x = 1.58, beyond the box's wall at x = 1.5" in note and "at x = 1.42" in note and "offset -0.08" in note
    model = build_model(_data(beyond), "orthotropic", nuisances=("force_scale", "offset"))
    words = scene_warnings(model, model.layout, {"kb1": 0.1, "kb3": 0.0, "r": 0.3, "force_scale": 1.0, "offset": 0.08})
    assert len(words) == 1 and words[0].startswith("offset: the fitted load lies at x = 1.58")


def test_a_joint_fit_of_a_box_and_a_half_plane():
    half = ff.HalfPlane()
    s = np.asarray(ff.sigma_yy(TRUTH, half, X, DEPTHS))
    hp = ff.Profiles.from_arrays(DEPTHS, X, s, 0.01 * np.abs(s).max(), scene=half, name="hp")
    r = ff.fit([_data(), hp], n_starts=1)
    assert [d["scene"]["type"] for d in r.datasets] == ["box", "halfplane"]
    np.testing.assert_allclose([r.values[k] for k in ("kb1", "kb3", "r")], [0.15, -0.12, 0.3], atol=1e-4)


def test_a_design_among_boxes_and_the_figure():
    pytest.importorskip("matplotlib")
    from fabricfit import plot

    d = ff.design(ff.Fabric.with_ratio(0.3, kb1=0.1, kb3=-0.1), [BOX, ff.Box(width=6.0, thickness=1.5)], n=3,
                  x=X, depth_range=(0.2, None), min_spacing=0.1, starts=2, steps=20)  # fmt: skip
    assert d.scene.kind == "box" and np.all(d.depths <= 1.5)
    assert d.family == "orthotropic"  # fit()'s rule: the family a box's data can determine (r = 0.3 is in it)
    assert "box W = " in d.report()
    fig = plot.fit_figure(_data(), ff.fit(_data(), n_starts=1, consistency=False))
    assert fig is not None


def test_the_command_line_takes_a_box(tmp_path, capsys):
    from fabricfit.cli import main

    data = _data()
    path, side = data.to_csv(tmp_path / "b.csv")
    assert json.loads(side.read_text())["scene"]["type"] == "box"
    code = main(["fit", str(path), "--starts", "1", "--out", str(tmp_path / "r.json")])
    assert code == 0 and json.loads((tmp_path / "r.json").read_text())["scene"]["type"] == "box"
    code = main(["fit", str(path), "--scene", "box", "--width", "3", "--thickness", "1.5", "--load-x", "0.4",
                 "--sensor-width", "0.05", "--starts", "1"])  # fmt: skip
    assert code == 0
    code = main(["fit", str(path), "--scene", "layer", "--width", "3", "--thickness", "1.5"])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and err == ["fabricfit fit: error: --width describes a box: use --scene box"]


def test_a_box_refuses_the_families_it_cannot_take():
    with pytest.raises(ValueError, match="the rotated family has fabrics that are not mirror-symmetric"):
        ff.fit(_data(), "rotated")


def test_a_short_posterior_of_a_box():
    """Sampling asks the protocol too (kept short: r held at the truth, shallow trees, one chain)."""
    post = ff.sample(_data(noise=1.0), "orthotropic", fixed={"r": 0.3}, draws=20, warmup=20, chains=1, seed=1,
                     max_tree_depth=4, quadrature_tol=0.0)  # fmt: skip
    assert post.summary["kb1"]["mean"] == pytest.approx(0.15, abs=0.05)
    assert post.fit.scene["type"] == "box"
