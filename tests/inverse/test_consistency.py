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


def test_linearised_refits_of_a_linear_model_are_the_exact_refits():
    """For r = A p - b the linearised refit is the refit: least squares without group g's rows, from NumPy's
    lstsq, minus the full solution; the chi^2 drop is the difference of the two minima."""
    from fabricfit.inverse.consistency import linearised_refits

    rng = np.random.default_rng(3)
    A, b = rng.normal(size=(30, 3)), rng.normal(size=30)
    p_full = np.linalg.lstsq(A, b, rcond=None)[0]
    p_start = p_full + np.array([0.3, -0.2, 0.1])  # not at the optimum: the common step cancels
    groups = [np.arange(0, 10), np.arange(10, 20), np.arange(20, 30)]
    shift, drop = linearised_refits(A, A @ p_start - b, groups)
    for g, idx in enumerate(groups):
        keep = np.setdiff1d(np.arange(30), idx)
        p_g = np.linalg.lstsq(A[keep], b[keep], rcond=None)[0]
        np.testing.assert_allclose(shift[g], p_g - p_full, atol=1e-12)
        chi2_full, chi2_g = np.sum((A @ p_full - b) ** 2), np.sum((A[keep] @ p_g - b[keep]) ** 2)
        np.testing.assert_allclose(drop[g], chi2_full - chi2_g, rtol=1e-12)


def test_linearised_shift_matches_a_real_refit_of_the_other_depths():
    """Independent of the linearisation: fitting the dataset without depth g moves the family parameters by the
    check's shift, Delta_g = (shift / sd) sd with sd^2 the diagonal of C_(-g) - C (from the two fits' own
    covariances), to a tenth of that sd."""
    y = np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=0.1, kb3=0.0), ff.HalfPlane(), X, DEPTHS))
    err = 0.03 * np.abs(y) + 1e-3
    y = y + err * np.random.default_rng(5).normal(size=y.shape)
    full = ff.fit(ff.Profiles.from_arrays(DEPTHS, X, y, err, scene=ff.HalfPlane()), n_starts=1)
    c = full.consistency
    C = np.asarray(full.covariance)
    for g in (0, 3):
        keep = np.arange(4) != g
        part = ff.fit(ff.Profiles.from_arrays(DEPTHS[keep], X, y[keep], err[keep], scene=ff.HalfPlane()),
                      n_starts=1, consistency=False)  # fmt: skip
        C_g = np.asarray(part.covariance)
        for k, name in enumerate(c["parameters"]):
            sd = np.sqrt(C_g[k, k] - C[k, k])
            moved = part.values[name] - full.values[name]
            assert abs(moved - c["shift_over_sigma"][g][k] * sd) < 0.1 * sd, (g, name, moved, sd)
