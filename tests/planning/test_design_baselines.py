"""Experiment design with a nuisance of each depth's own (a baseline): the errors the design predicts, for its
depths and for evenly spaced ones, are the errors a fit of noise-free data at those depths reports."""

import numpy as np
import pytest

import fabricfit as ff

SCENE = ff.HalfPlane(angle=0.35)
X = np.arange(-15.0, 16.0)
NUISANCES = ("force_scale", "baseline")


def fitted_errors(d, depths):
    clean = np.asarray(ff.sigma_yy(d.fabric, SCENE, d.x, depths))
    err = np.sqrt((d.noise[0] * clean) ** 2 + d.noise[1] ** 2)
    data = ff.Profiles.from_arrays(depths, d.x, clean, err, scene=SCENE)
    return ff.fit(data, d.family, nuisances=NUISANCES, n_starts=1).errors


def test_per_depth_baselines_are_each_depths_own_in_the_table_too():
    """The exchange's table holds one depth per entry but the model one baseline per place: each entry's
    baseline is moved to the place the depth takes (planning.information.slotted). Before, a table depth beyond
    the n-th shared the last place's baseline: the evenly spaced design's information was singular (its errors
    infinite) and the exchange ranked designs by a wrong criterion."""
    d = ff.design({"kb1": 0.2, "kb3": -0.1}, SCENE, n=3, x=X, depth_range=(2.0, 30.0), nuisances=NUISANCES)
    assert d.names[3:] == ("baseline[0]", "baseline[1]", "baseline[2]")
    for depths, errors in ((d.depths, d.errors), (np.asarray(d.naive["depths"]), d.naive["errors"])):
        fitted = fitted_errors(d, depths)
        for n in d.names:
            assert errors[n] == pytest.approx(fitted[n], rel=1e-7), (depths, n)
    assert d.log_det >= d.naive["log_det"] and np.isfinite(d.naive["log_det"])


def test_slotted_moves_only_the_own_nuisance():
    """slotted: place i sees slot own[0]'s row and column in slot own[i], every other entry as it was; with no
    per-depth nuisance, no copies."""
    from fabricfit.planning.information import information_of, slotted

    rng = np.random.default_rng(0)
    A = rng.standard_normal((5, 6, 6))
    T = np.einsum("gij,gkj->gik", A, A)
    T[:, 4:, :] = T[:, :, 4:] = 0.0  # the table's baselines other than slot 3 are empty
    own = [3, 4, 5]
    tabs = slotted(T, own)
    np.testing.assert_array_equal(tabs[0], T)
    np.testing.assert_array_equal(tabs[2][:, 5, :3], T[:, 3, :3])
    np.testing.assert_array_equal(tabs[2][:, 3], 0)
    F = information_of(T, [1, 0, 4], np.eye(6), own)
    np.testing.assert_allclose(F[[3, 4, 5], [3, 4, 5]], 1 + T[[1, 0, 4], 3, 3])
    assert slotted(T, []) is None
    np.testing.assert_array_equal(information_of(T, [1, 2], np.zeros((6, 6))), T[1] + T[2])


def test_a_chosen_baseline_is_scored_in_depth_order(monkeypatch):
    """parameters= naming a baseline: the model gives baseline[i] to the i-th shallowest depth, so the exchange
    scores designs with their places sorted, and finds the best triple of its table (brute force over every
    triple of table depths far enough apart), whose value it reports."""
    import itertools

    from fabricfit.planning import information, plan

    seen = []

    def recorded(table, grid, n, spacing, sel, F0, starts, own=()):
        out = information.exchange(table, grid, n, spacing, sel, F0, starts, own)
        seen.append((table, grid, n, spacing, sel, F0, own, out))
        return out

    monkeypatch.setattr(plan, "exchange", recorded)
    ff.design({"kb1": 0.2, "kb3": -0.1}, SCENE, n=3, x=X, depth_range=(2.0, 30.0), nuisances=NUISANCES,
              parameters=("kb1", "baseline[2]"), steps=1)  # fmt: skip
    ((table, grid, n, spacing, sel, F0, own, (idx, value)),) = seen
    score = lambda c: float(information.log_det_numpy(information.information_of(table, c, F0, own), sel))  # noqa: E731
    triples = [list(c) for c in itertools.combinations(range(grid.size), n)]
    triples = [c for c in triples if np.min(np.diff(grid[c])) >= spacing - 1e-9]
    assert value == pytest.approx(score(list(idx)), abs=1e-12)
    assert value >= max(score(c) for c in triples) - 1e-9
