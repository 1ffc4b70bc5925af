"""The leave-one-out consistency check: calibrated on continuum data, and naming the part that disagrees."""

import pathlib
import sys

import numpy as np

import fabricfit as ff

sys.path.insert(0, str(pathlib.Path(__file__).resolve().parents[2] / "benchmarks"))

X = np.linspace(-6, 6, 41)
DEPTHS = np.array([1.0, 2.0, 3.0, 4.0])


def test_false_alarms_on_continuum_data_stay_below_alpha():
    """benchmarks/consistency.py's first check on 100 datasets (the README quotes its 500): flagged at
    most 5 % + 3 binomial standard errors, and T_g / dof averages 1 (the statistic is a chi^2)."""
    import consistency

    out = consistency.false_alarms(100, seed=7)
    assert out["false_alarm_rate"] <= 0.05 + 3 * np.sqrt(0.05 * 0.95 / 100)
    assert abs(out["mean_statistic_over_dof"] - 1.0) < 0.2


def test_a_depth_from_another_fabric_is_flagged_and_named():
    good, other = ff.Fabric.incompressible(kb1=0.1, kb3=0.0), ff.Fabric.incompressible(kb1=-0.2, kb3=0.05)
    y = np.array(ff.sigma_yy(good, ff.HalfPlane(), X, DEPTHS))
    y[1] = np.asarray(ff.sigma_yy(other, ff.HalfPlane(), X, DEPTHS[1:2]))[0]
    err = 0.03 * np.abs(y) + 1e-3
    y = y + err * np.random.default_rng(0).normal(size=y.shape)
    r = ff.fit(ff.Profiles.from_arrays(DEPTHS, X, y, err, scene=ff.HalfPlane()), n_starts=1)
    c = r.consistency
    assert not c["consistent"] and c["groups"] == "depth" and c["worst"] == "2"
    assert any("not consistent with one fabric" in w and "depth 2" in w for w in r.warnings)
    assert "[[Consistency]]" in r.report()


def test_in_a_joint_fit_the_dataset_that_disagrees_is_named():
    good, other = ff.Fabric.incompressible(kb1=0.1, kb3=0.0), ff.Fabric.incompressible(kb1=-0.2, kb3=0.05)
    sets = []
    for name, f, sc, seed in (("a", good, ff.HalfPlane(), 1), ("b", good, ff.HalfPlane(angle=0.3), 2),
                              ("c", other, ff.HalfPlane(angle=-0.2), 3)):  # fmt: skip
        y = np.asarray(ff.sigma_yy(f, sc, X, DEPTHS[:2]))
        err = 0.03 * np.abs(y) + 1e-3
        y = y + err * np.random.default_rng(seed).normal(size=y.shape)
        sets.append(ff.Profiles.from_arrays(DEPTHS[:2], X, y, err, scene=sc, name=name))
    r = ff.fit(sets, n_starts=1)
    assert r.consistency["groups"] == "dataset" and not r.consistency["consistent"]
    assert r.consistency["worst"] == "c"
    clean = ff.fit(sets[:2], n_starts=1)
    assert clean.consistency["consistent"]
