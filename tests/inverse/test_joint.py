"""Joint fits: one fabric, several datasets, each with its own scene and nuisances."""

import json

import numpy as np
import pytest

import fabricfit as ff

TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
X = np.linspace(-6, 6, 41)


def synthetic(scene, depths, scale=1.0, name="a", fabric=TRUTH, noise=0.0, seed=0):
    y = scale * np.asarray(ff.sigma_yy(fabric, scene, X, depths))
    err = 0.02 * np.abs(y) + 1e-3
    y = y + noise * err * np.random.default_rng(seed).normal(size=y.shape)
    return ff.Profiles.from_arrays(depths, X, y, err, scene=scene, name=name)


def test_a_joint_fit_shares_the_fabric_and_keeps_each_datasets_nuisances():
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0, 3.0]), 1.2, "a")
    b = synthetic(ff.HalfPlane(angle=0.3), np.array([1.5, 2.5]), 0.9, "b")
    r = ff.fit([a, b], "incompressible-orthotropic", n_starts=1)
    assert r.names == ["kb1", "kb3", "force_scale[a]", "force_scale[b]"]
    want = {"kb1": 0.2, "kb3": -0.2, "force_scale[a]": 1.2, "force_scale[b]": 0.9}
    for n, v in want.items():
        assert abs(r.values[n] - v) < 1e-9, n
    assert [d["label"] for d in r.datasets] == ["a", "b"]
    assert [d["scene"]["angle"] for d in r.datasets] == [0.0, 0.3]
    assert sum(d["n_points"] for d in r.datasets) == a.n_points + b.n_points
    assert abs(sum(d["dof"] for d in r.datasets) - r.dof) < 1e-9
    assert abs(sum(d["chi2"] for d in r.datasets) - r.chi2) <= 1e-12 + 1e-9 * r.chi2
    for i, d in enumerate((a, b)):  # each dataset's model, at its own scene and force scale
        np.testing.assert_allclose(r.predict(X, dataset=i), d.sigma_yy.reshape(len(d.depths), -1), atol=1e-10)
    back = ff.FitResult.from_json(r.to_json())
    assert back.datasets == json.loads(r.to_json())["datasets"] and back.datasets[1]["scene"]["angle"] == 0.3


def test_grain_diameters_must_agree_where_given():
    """Datasets of one fabric have one grain diameter: two different ones are refused (their lengths are in
    different units), a missing one is unknown, not another unit (the joint fit runs)."""
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0, 3.0]), 1.2, "a").replace(grain_diameter=1.0)
    b = synthetic(ff.HalfPlane(angle=0.3), np.array([1.5, 2.5]), 0.9, "b")
    with pytest.raises(ValueError, match="has grain diameter 2.0, another dataset 1.0: lengths must be in one unit"):
        ff.fit([a, b.replace(grain_diameter=2.0)], "incompressible-orthotropic", n_starts=1)
    for pair in ([a, b], [b, a]):
        r = ff.fit(pair, "incompressible-orthotropic", n_starts=1, consistency=False)
        assert r.converged and abs(r.values["kb1"] - 0.2) < 1e-6


def test_shared_force_scale_is_one_parameter_for_all():
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0]), 1.1, "a")
    b = synthetic(ff.HalfPlane(angle=-0.2), np.array([1.5, 3.0]), 1.1, "b")
    r = ff.fit([a, b], "incompressible-orthotropic", n_starts=1, shared=("force_scale",))
    assert r.names == ["kb1", "kb3", "force_scale"]
    assert abs(r.values["force_scale"] - 1.1) < 1e-9 and abs(r.values["kb1"] - 0.2) < 1e-9
    assert r.datasets[1]["parameters"] == {"force_scale": "force_scale"}


def test_a_joint_fit_of_one_dataset_twice_equals_the_single_fit_with_halved_errors():
    """Two copies of one dataset (as arrays, so not refused as duplicates, with a shared force scale):
    the same optimum as the single fit, chi^2 doubled and errors / sqrt 2 (an exact invariant of the
    Gaussian likelihood)."""
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0, 3.0]), 1.0, "a", noise=1.0, seed=3)
    b = a.replace(name="b", sigma_yy=a.sigma_yy.copy())
    single = ff.fit(a, "incompressible-orthotropic", n_starts=1)
    joint = ff.fit([a, b], "incompressible-orthotropic", n_starts=1, shared=("force_scale",))
    for n in single.names:
        assert abs(joint.values[n] - single.values[n]) < 1e-8
        assert abs(joint.errors[n] * np.sqrt(2) - single.errors[n]) < 1e-6 * single.errors[n]
    assert abs(joint.chi2 - 2 * single.chi2) < 1e-8 * single.chi2


def test_fit_many_of_groups_equals_the_joint_fits_one_by_one():
    scenes = (ff.HalfPlane(), ff.HalfPlane(angle=0.25))
    groups = [
        [synthetic(sc, np.array([1.0, 2.0]), 1.0, nm, noise=1.0, seed=10 * g + j) for j, (sc, nm) in
         enumerate(zip(scenes, "ab"))]
        for g in range(3)
    ]  # fmt: skip
    many = ff.fit_many(groups, "incompressible-orthotropic", progress=False)
    for g, r in zip(groups, many):
        one = ff.fit(g, "incompressible-orthotropic", n_starts=1)
        for n in one.names:
            assert abs(r.values[n] - one.values[n]) < 1e-9


def test_a_joint_fit_determines_what_the_half_plane_alone_does_not():
    """Orthotropic family (kb1, kb3, r): half-plane profiles leave a kb3-r combination undetermined
    (notebook 03); with a thin layer over a no-slip base in the same fit all three are recovered from
    noise-free data to 1e-6."""
    truth = ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.1)
    r_true = 0.3
    hp = synthetic(ff.HalfPlane(), np.array([1.0, 2.0, 3.0]), 1.0, "halfplane", fabric=truth)
    layer = synthetic(ff.Layer(thickness=2.0), np.array([0.5, 1.0, 1.5]), 1.0, "layer", fabric=truth)
    with pytest.warns(ff.IdentifiabilityWarning):
        alone = ff.fit(hp, "orthotropic", n_starts=1)
    assert min(alone.singular_values) < 1e-8
    joint = ff.fit([hp, layer], "orthotropic", n_starts=2)
    assert not joint.undetermined
    for n, v in {"kb1": 0.15, "kb3": -0.1, "r": r_true}.items():
        assert abs(joint.values[n] - v) <= 1e-6, (n, joint.values[n])


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda a: [], "at least one dataset"),
        (lambda a: [a, a], "again"),
        (lambda a: [a, a.replace(units={"length": "mm"}, name="b")], "units"),
        (lambda a: [a.replace(grain_diameter=1.0), a.replace(grain_diameter=2.0, name="b")], "grain diameter"),
        (lambda a: [a, a.replace(sigma_err=None, name="b")], "sigma_err"),
    ],
)
def test_bad_joint_input_names_the_dataset(make, match):
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0]), 1.0, "a")
    with pytest.raises(ValueError, match=match):
        ff.fit(make(a), "incompressible-orthotropic", n_starts=1)


def test_only_force_scale_and_offset_can_be_shared():
    a = synthetic(ff.HalfPlane(), np.array([1.0, 2.0]), 1.0, "a")
    b = synthetic(ff.HalfPlane(angle=0.1), np.array([1.0, 2.0]), 1.0, "b")
    with pytest.raises(ValueError, match="baselines belong"):
        ff.fit([a, b], nuisances=("force_scale", "baseline"), shared=("baseline",))
    with pytest.raises(ValueError, match="not a fitted nuisance"):
        ff.fit([a, b], shared=("offset",))


def test_joint_intervals_are_calibrated_over_noisy_groups():
    """benchmarks/joint_calibration.py's check on 200 groups (the README quotes its 1000): 1-sigma
    coverage 68 % +- 10 %, 2-sigma 95 % +- 5 % (about three binomial standard errors at n = 200)."""
    import sys

    sys.path.insert(0, str(__import__("pathlib").Path(__file__).resolve().parents[2] / "benchmarks"))
    import joint_calibration

    out = joint_calibration.coverage(200, seed=1)
    assert out["converged"] == 200
    for name, c in out["parameters"].items():
        assert abs(c["one_sigma"] - 0.6827) <= 0.10, (name, c)
        assert abs(c["two_sigma"] - 0.9545) <= 0.05, (name, c)
    assert abs(out["mean_reduced_chi2"] - 1.0) < 0.05
