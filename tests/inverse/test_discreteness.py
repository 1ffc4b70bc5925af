"""The discreteness systematic (fabricfit.inverse.discreteness): the bundled table is the network study's, its
lookup at the extremes, its place in FitResult and the report, and its coverage on network fits it was not built on
(the bundled virtual experiments, outside the study's grid: tests/inverse/test_examples_fit.py; a half-plane
without one: tests/inverse/test_fit.py).
"""

import json
import pathlib
import sys

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.inverse import discreteness as dz

ROOT = pathlib.Path(__file__).resolve().parents[2]
STUDY = ROOT / "benchmarks" / "discrete_study.json"


def _records():
    return json.loads(STUDY.read_text())["records"]


def test_bundled_table_is_rebuilt_from_the_study():
    """The table shipped with the package is build_table over the committed study (benchmarks/discrete_budget.py
    --write-table), not numbers typed in."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from discrete_budget import SOURCE

    assert dz.build_table(_records(), source=SOURCE) == dz.table()


def _record(base, thickness, deltas, p="kb1", lattice="square45"):
    fits = {f"set{i}": {"params": {q: ({"fit": d, "error": 1.0, "truth": 0.0} if q == p else
                                       {"fit": 0.0, "error": None, "truth": 0.0}) for q in dz.PARAMETERS}}
            for i, d in enumerate(deltas)}  # fmt: skip
    return {"config": {"lattice": lattice, "base": base}, "thickness": thickness, "fits": fits}


def test_build_table_takes_the_quantile_of_the_absolute_bias_per_band():
    deltas = [-0.4, 0.1, 0.2, -0.3, 0.05]
    recs = [_record("no-slip", 20.0, deltas), _record("no-slip", 15.0, [1.0]), _record("frictionless", 70.0, [2.0])]
    t = dz.build_table(recs, quantile=0.5)
    assert t["systematic"]["no-slip"]["kb1"] == [None, pytest.approx(0.25), None, None]  # 15.0 opens the 15-30 band
    assert t["counts"]["no-slip"]["kb1"] == [0, 6, 0, 0]
    assert t["systematic"]["frictionless"]["kb1"] == [None, None, None, 2.0]
    assert "kb3" not in t["systematic"]["no-slip"]  # an undetermined parameter (error None) adds nothing
    assert t["thickness_range"] == [15.0, 70.0]
    assert dz.build_table(recs, quantile=1.0)["systematic"]["no-slip"]["kb1"][1] == 1.0


def test_dataset_systematic_applies_to_layers_with_a_grain_size_only():
    layer = ff.Layer(thickness=40.0).to_dict()
    s, regime, notes = dz.dataset_systematic(layer, 2.0)  # h = 20 d: the 15-30 band
    t = dz.table()["systematic"]["no-slip"]
    assert s == {p: t[p][1] for p in dz.PARAMETERS} and regime == "h = 20 d on a no-slip base" and notes == []
    assert dz.dataset_systematic(ff.HalfPlane().to_dict(), 1.0)[0] is None
    assert "grain diameter" in dz.dataset_systematic(layer, None)[1]
    assert dz.dataset_systematic(layer, float("nan"))[0] is None
    assert "sigma_yy only" in dz.dataset_systematic(layer, 1.0, "sigma_xx")[1]
    lo, hi = dz.table()["thickness_range"]
    thin, _, notes = dz.dataset_systematic(ff.Layer(thickness=lo / 2).to_dict(), 1.0)
    assert thin == {p: t[p][0] for p in dz.PARAMETERS} and "lower estimate" in notes[0]
    thick, _, notes = dz.dataset_systematic(ff.Layer(thickness=10 * hi).to_dict(), 1.0)
    assert thick == {p: t[p][-1] for p in dz.PARAMETERS} and "extrapolated" in notes[0]
    moved = dz.dataset_systematic(ff.Layer(thickness=40.0, surface=0.3).to_dict(), 2.0)
    assert moved[0] == s and "surface 0" in moved[2][0] and "larger on packings without" in moved[2][0]
    frictionless = dz.dataset_systematic(ff.Layer(thickness=40.0, base="frictionless").to_dict(), 1.0)[0]
    assert set(frictionless) == {"force_scale"}  # the study's frictionless fits determine only the force scale


def test_a_joint_result_takes_each_parameters_smallest_systematic():
    thin, thick = ff.Layer(thickness=12.0).to_dict(), ff.Layer(thickness=80.0).to_dict()
    infos = [dict(scene=thin, parameters={"force_scale": "force_scale[a]"}),
             dict(scene=thick, parameters={"force_scale": "force_scale[b]"})]  # fmt: skip
    values = {"kb1": 0.1, "kb3": -0.1, "r": 0.3, "force_scale[a]": 1.0, "force_scale[b]": -250.0}
    got = dz.systematics(infos, [1.0, 1.0], values)
    s, t = got["parameters"], dz.table()["systematic"]["no-slip"]
    assert s["kb1"] == min(t["kb1"][0], t["kb1"][3]) and got["notes"] == []
    # the force scale's systematic is relative (the study's true force scale is 1): data in other units scale it
    assert s["force_scale[a]"] == t["force_scale"][0] and s["force_scale[b]"] == 250.0 * t["force_scale"][3]
    assert "none" in dz.systematics([dict(scene=ff.HalfPlane().to_dict())], [1.0], {"kb1": 0.1})
    other = dz.systematics(infos[:1], [1.0], {"kb1": 0.1}, family="incompressible-orthotropic")
    assert "indicative" in other["notes"][0]


def test_leave_one_lattice_out_coverage_meets_the_goals():
    """The small version of benchmarks/discrete_budget.py (no fit: the committed study's fits): built without a
    lattice and applied to it, the total error covers >= 60 % of the unflagged fits at 1 and >= 90 % at 2 total
    errors, and at most a third of the honest fits (every parameter within one total error) are flagged."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from discrete_budget import cross_validated

    cv = cross_validated(_records())
    assert cv["all"]["cover1_total"] >= 0.6 and cv["all"]["cover2_total"] >= 0.9
    assert cv["all"]["cover2_stat"] < 0.9  # the statistical error alone does not
    assert cv["honest_fits"]["flagged_share"] <= 1 / 3
    assert cv["all"]["over3_unflagged_total"] <= 0.01 * cv["all"]["unflagged"]


def test_the_warning_names_the_test_of_the_continuum_and_only_when_a_systematic_dominates():
    from types import SimpleNamespace

    sys_ = {"parameters": {"kb1": 0.04, "kb3": 0.01}, "regime": "h = 40 d on a no-slip base"}
    one = SimpleNamespace(systematics=sys_, errors={"kb1": 0.002, "kb3": 0.1}, datasets=[{}])
    w = dz.systematic_warning(one)
    assert w.startswith("discreteness:") and "kb1 0.04 (20 x its error)" in w and "kb3" not in w
    assert "a second layer of another thickness or on the other base" in w
    joint = SimpleNamespace(**{**vars(one), "datasets": [{}, {}]})
    assert "this joint fit's consistency check" in dz.systematic_warning(joint)
    assert dz.systematic_warning(SimpleNamespace(**{**vars(one), "errors": {"kb1": 0.1, "kb3": 0.1}})) == ""
    assert dz.systematic_warning(SimpleNamespace(**{**vars(one), "errors": {"kb1": np.inf, "kb3": np.nan}})) == ""
    assert dz.systematic_warning(SimpleNamespace(systematics={"none": "a half-plane"}, errors={}, datasets=[])) == ""
