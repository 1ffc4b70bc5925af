"""The discreteness systematic (fabricfit.inverse.discreteness): the bundled table is the network study's, its
lookup at the extremes, its place in FitResult and the report, and its coverage on network fits it was not built on
(the bundled virtual experiments, outside the study's grid: tests/inverse/test_examples_fit.py; a half-plane
without one: tests/inverse/test_fit.py).
"""

import dataclasses
import json
import pathlib
import re
import sys
import warnings

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.fabric import FIELDS
from fabricfit.inverse import discreteness as dz
from fabricfit.inverse.continuum import best_words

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


def _record(base, thickness, deltas, p="kb1", lattice="square45", shallowest=0.1):
    fits = {f"set{i}": {"params": {q: ({"fit": d, "error": 1.0, "truth": 0.0} if q == p else
                                       {"fit": 0.0, "error": None, "truth": 0.0}) for q in dz.PARAMETERS},
                        "depths": [shallowest * thickness, 0.9 * thickness]}
            for i, d in enumerate(deltas)}  # fmt: skip
    return {"config": {"lattice": lattice, "base": base}, "thickness": thickness, "fits": fits}


def test_the_systematic_is_the_depth_classs_quantile_where_the_study_has_enough_fits():
    """By depth class: on the committed study, a no-slip cell's deep value is the 68 % quantile of |fit - contacts|
    over the fits whose shallowest depth is at least DEEP_FROM h, computed here from the records; a dataset's depths
    choose it (deep depths a smaller kb1 systematic than shallow ones, in every band); a cell with fewer than
    MIN_CELL fits takes the band's pooled value."""
    recs, t = _records(), dz.table()
    for band in range(4):
        deep = [abs(f["params"]["kb1"]["fit"] - f["params"]["kb1"]["truth"]) for r in recs for f in r["fits"].values()
                if r["config"]["base"] == "no-slip" and dz.h_band(r["thickness"]) == band
                and min(f["depths"]) >= dz.DEEP_FROM * r["thickness"]]  # fmt: skip
        assert len(deep) >= dz.MIN_CELL
        assert dz.lookup(t, "no-slip", band, "deep")["kb1"] == pytest.approx(np.quantile(deep, dz.QUANTILE), rel=1e-12)
        assert dz.lookup(t, "no-slip", band, "deep")["kb1"] < dz.lookup(t, "no-slip", band, "upper")["kb1"]
    layer = ff.Layer(thickness=40.0, base="no-slip").to_dict()
    s_deep, words, _ = dz.dataset_systematic(layer, 1.0, depths=[20.0, 30.0])
    s_up, up_words, _ = dz.dataset_systematic(layer, 1.0, depths=[4.0, 30.0])
    assert s_deep == dz.lookup(t, "no-slip", 2, "deep") and s_up == dz.lookup(t, "no-slip", 2, "upper")
    assert "(deep)" in words and "(upper)" in up_words
    assert dz.dataset_systematic(layer, 1.0)[0] == {p: v[2] for p, v in t["systematic"]["no-slip"].items() if v[2]}
    few = dz.build_table([_record("no-slip", 20.0, [0.1] * 20), _record("no-slip", 20.0, [0.5] * 3, shallowest=0.6)])
    assert few["depth_counts"]["deep"]["no-slip"]["kb1"][1] == 3 < dz.MIN_CELL
    assert dz.lookup(few, "no-slip", 1, "deep")["kb1"] == few["systematic"]["no-slip"]["kb1"][1]
    assert dz.lookup(few, "no-slip", 1, "upper")["kb1"] == pytest.approx(0.1)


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
    thin, _, notes = dz.dataset_systematic(ff.Layer(thickness=lo / 1.5).to_dict(), 1.0)
    assert thin == {p: t[p][0] for p in dz.PARAMETERS} and "lower estimate" in notes[0]
    thick, _, notes = dz.dataset_systematic(ff.Layer(thickness=1.5 * hi).to_dict(), 1.0)
    assert thick == {p: t[p][-1] for p in dz.PARAMETERS} and "extrapolated" in notes[0]
    moved = dz.dataset_systematic(ff.Layer(thickness=40.0, surface=0.3).to_dict(), 2.0)
    assert moved[0] == s and "surface 0" in moved[2][0] and "larger on packings without" in moved[2][0]
    frictionless = dz.dataset_systematic(ff.Layer(thickness=40.0, base="frictionless").to_dict(), 1.0)[0]
    assert set(frictionless) == {"force_scale"}  # the study's frictionless fits determine only the force scale


@pytest.mark.parametrize("factor", [1.05, 1.9, 2.1, 10.0, 1e4])
@pytest.mark.parametrize("side", ["thin", "thick"])
def test_a_thickness_beyond_twice_the_studys_range_has_no_systematic(side, factor):
    """The rule (docs/discreteness.md): outside the study's range of layer thicknesses [lo, hi] (grain diameters)
    but within a factor 2 of it, the nearest band's systematic with a note; further out none, with the reason
    naming the study's range."""
    lo, hi = dz.table()["thickness_range"]
    h = lo / factor if side == "thin" else hi * factor
    grain = 0.25  # the rule is in grain diameters, not in the data's length unit
    s, why, notes = dz.dataset_systematic(ff.Layer(thickness=h * grain).to_dict(), grain)
    t = dz.table()["systematic"]["no-slip"]
    if factor <= 2:
        assert s == {p: t[p][0 if side == "thin" else -1] for p in dz.PARAMETERS}
        assert ("lower estimate" if side == "thin" else "extrapolated") in notes[0]
    else:
        assert s is None and notes == [] and dz.OUTSIDE_STUDY in why
        assert f"{lo:.3g}-{hi:.3g} grain diameters" in why and ("thinner" if side == "thin" else "thicker") in why
        whole = dz.systematics([dict(scene=ff.Layer(thickness=h * grain).to_dict())], [grain], {"kb1": 0.1})
        assert whole == {"none": why}


def test_a_joint_fit_with_one_dataset_outside_the_study_takes_the_others_systematic():
    inside, outside = ff.Layer(thickness=40.0).to_dict(), ff.Layer(thickness=40.0).to_dict()
    infos = [dict(label="a", scene=inside), dict(label="b", scene=outside)]
    got = dz.systematics(infos, [1.0, 1e6], {"kb1": 0.1, "kb3": -0.1, "r": 0.3})  # b: h = 4e-5 d
    assert got["parameters"]["kb1"] == dz.table()["systematic"]["no-slip"]["kb1"][2]  # a's 30-60 band
    assert len(got["regimes"]) == 1 and any(n.startswith("dataset b has none") and dz.OUTSIDE_STUDY in n
                                            for n in got["notes"])  # fmt: skip
    # neither applies: the reason given is the regime's, not the half-plane's
    half = dict(label="c", scene=ff.HalfPlane().to_dict())
    assert dz.OUTSIDE_STUDY in dz.systematics([half, infos[1]], [1.0, 1e6], {"kb1": 0.1})["none"]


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
    assert "a second layer of another thickness tests the continuum" in w
    joint = SimpleNamespace(**{**vars(one), "datasets": [{}, {}]})
    assert "this joint fit's consistency check" in dz.systematic_warning(joint)
    assert dz.systematic_warning(SimpleNamespace(**{**vars(one), "errors": {"kb1": 0.1, "kb3": 0.1}})) == ""
    assert dz.systematic_warning(SimpleNamespace(**{**vars(one), "errors": {"kb1": np.inf, "kb3": np.nan}})) == ""
    assert dz.systematic_warning(SimpleNamespace(systematics={"none": "a half-plane"}, errors={}, datasets=[])) == ""


# ----------------------------------------------------------------------------- second experiments (issue 28, part 4)
def test_bundled_difference_table_is_rebuilt_from_the_study():
    sys.path.insert(0, str(ROOT / "benchmarks"))
    from discrete_budget import SOURCE

    assert dz.build_differences(_records(), source=SOURCE) == dz.differences()


def test_build_differences_pairs_the_same_packing_in_two_regimes():
    """|bias_A - bias_B| of the same packing and depth set: a bias both regimes share cancels; another packing
    (here another lattice) is never paired."""
    a, b = _record("no-slip", 20.0, [0.5, 0.1]), _record("no-slip", 70.0, [0.5, -0.2])
    b["fits"]["set1"]["params"]["kb1"]["error"] = 3.0
    other = _record("no-slip", 70.0, [9.0, 9.0], lattice="triangular")
    for r in (a, b, other):
        r["config"].update(r=0.5, rotation="default", angle=0.0, disordered=False)
    t = dz.build_differences([a, b, other], quantile=1.0)
    cell = t["pairs"]["no-slip:1"]["no-slip:3"]["kb1"]
    assert cell["difference"] == pytest.approx(0.3) and cell["count"] == 2 and cell["error_ratio"] == 2.0
    assert t["pairs"]["no-slip:3"]["no-slip:1"]["kb1"]["error_ratio"] == pytest.approx(2 / 3)  # median of 1, 1/3
    assert set(t["pairs"]) == {"no-slip:1", "no-slip:3"} and "kb3" not in cell  # kb3 undetermined: not paired


def _result(h=40.0, base="no-slip", errors=None, grain=1.0):
    """A one-layer result as continuum_tests reads it (no fit: the ranking is table arithmetic)."""
    from types import SimpleNamespace

    scene = ff.Layer(thickness=h, base=base).to_dict()
    errors = errors or {"kb1": 0.01, "kb3": 0.01, "r": 0.1, "force_scale": 0.003}
    regimes = [dict(base=base, h_over_d=h / grain, grain_diameter=grain)]
    sys_ = {"parameters": {"kb1": 0.04}, "regime": f"h = {h / grain:.3g} d on a {base} base", "regimes": regimes}
    return SimpleNamespace(systematics=sys_, errors=errors, datasets=[dict(scene=scene)], scene=scene,
                           consistency={"parameters": ["kb1", "kb3", "r"]})  # fmt: skip


def test_continuum_tests_ranks_the_defaults_and_names_what_it_cannot_rank():
    ranked = ff.inverse.continuum_tests(_result(40.0, grain=2.0))  # h = 20 d: the 15-30 band
    hs = [c.scene.thickness for c in ranked]
    assert sorted(hs[:3]) == [20.0, 80.0, 160.0] and hs[3] == 40.0  # h/d = 10, 40, 80 on no-slip; then frictionless
    assert [c.power for c in ranked[:3]] == sorted((c.power for c in ranked[:3]), reverse=True)
    assert all(0 < c.power <= 1 and c.parameter in c.z and c.pairs > 0 for c in ranked[:3])
    best = ranked[0]
    d, e = best.difference[best.parameter], _result().errors[best.parameter]
    assert best.z[best.parameter] == pytest.approx(d / np.hypot(e, best.errors[best.parameter]))
    assert "fitted jointly, would see" in best.words() and "h = " in best.words()
    last = ranked[-1]
    assert last.scene.base == "frictionless" and last.parameter is None and last.power == 0
    assert "frictionless layer alone does not determine" in last.reason and "not ranked" in last.words()


def test_continuum_tests_at_its_extremes():
    from fabricfit.inverse.consistency import DEFAULT_ALPHA

    res = _result(40.0)
    own = ff.inverse.continuum_tests(res, [ff.Layer(thickness=45.0)])[0]  # the same band and base
    assert own.parameter is None and set(own.z.values()) == {0.0} and own.power == pytest.approx(DEFAULT_ALPHA / 2)
    assert "own regime" in own.reason
    table = {**dz.differences(), "bases": ["no-slip"]}  # a study without the frictionless base
    unknown = ff.inverse.continuum_tests(res, ff.Layer(thickness=40.0, base="frictionless"), table=table)[0]
    assert unknown.power == 0 and "has no frictionless base" in unknown.reason
    half = ff.inverse.continuum_tests(res, [ff.HalfPlane()])[0]
    assert half.parameter is None and "layers only" in half.reason
    # more precise data: more power against the same difference
    sharp = ff.inverse.continuum_tests(_result(40.0, errors={"kb1": 1e-3, "kb3": 1e-3, "r": 1e-2}), ff.Layer(10.0))
    assert sharp[0].power > ff.inverse.continuum_tests(res, ff.Layer(10.0))[0].power
    with pytest.raises(ValueError, match="does not apply to this fit: a half-plane"):
        ff.inverse.continuum_tests(type(res)(**{**vars(res), "systematics": {"none": "a half-plane"}}))
    with pytest.raises(ValueError, match="joint fit"):
        ff.inverse.continuum_tests(type(res)(**{**vars(res), "datasets": [{}, {}]}))
    with pytest.raises(ValueError, match="determines none of kb1, kb3, r"):
        ff.inverse.continuum_tests(_result(errors={"kb1": np.inf, "kb3": np.inf, "r": np.inf, "force_scale": 1e-3}))
    with pytest.raises(ValueError, match="candidates must be scenes"):
        ff.inverse.continuum_tests(res, [40.0])
    for alpha in (0.0, 1.0, 2.0, float("nan"), "0.05"):  # a level in (0, 1), else every power is meaningless
        with pytest.raises(ValueError, match="alpha must be a level in"):
            ff.inverse.continuum_tests(res, alpha=alpha)
    # a candidate outside the study's thickness range is not ranked as the nearest band's (no bias measured there)
    lo, hi = dz.table()["thickness_range"]
    for h, side in ((lo / 5, "thinner than"), (hi * 100, "thicker than")):
        out = ff.inverse.continuum_tests(res, ff.Layer(thickness=h))[0]
        assert out.parameter is None and out.power == 0 and side in out.reason, out
    box = ff.inverse.continuum_tests(res, ff.Box(width=160.0, thickness=20.0))[0]
    assert box.parameter is None and box.regime == "a box" and "layers only" in box.reason


def test_a_held_study_parameter_makes_the_systematic_indicative():
    """The study fitted kb1, kb3 and r free: with r held fixed (or another family) the systematic carries a note."""
    info = [dict(scene=ff.Layer(thickness=40.0).to_dict(), component="sigma_yy")]
    free = dz.systematics(info, [1.0], {"kb1": 0.1, "kb3": -0.1, "r": 0.3, "force_scale": 1.0}, "orthotropic")
    assert free["notes"] == []
    held = dz.systematics(info, [1.0], {"kb1": 0.1, "kb3": -0.1, "force_scale": 1.0}, "orthotropic")
    assert any("with r held fixed" in n for n in held["notes"]) and "r" not in held["parameters"]
    other = dz.systematics(info, [1.0], {"kb1": 0.1, "kb3": -0.1, "force_scale": 1.0}, "incompressible-orthotropic")
    assert any("for incompressible-orthotropic the estimate is indicative" in n for n in other["notes"])


def test_the_ranking_holds_on_a_lattice_it_was_not_built_on():
    """Leave one lattice out: the table built from the other lattices ranks the no-slip second layers for each band
    of the left-out one, at that lattice's median errors; the left-out lattice's own matched packings (computed here
    from the study's records, pair by pair with their own errors) give the check's actual power. The candidate
    ranked first is the most powerful in >= 3/4 of the cases, and >= 3/4 of the pairwise orderings agree. (The
    power's level does not transfer: the table does not know the lattice, docs/discreteness.md.)"""
    from scipy.special import chdtri, chndtr

    records, crit = _records(), chdtri(3, 0.01 / 2)
    thick = {0: 12.0, 1: 24.0, 2: 48.0, 3: 80.0}  # one thickness in each h/d band
    band = lambda r: int(np.searchsorted([15.0, 30.0, 60.0], r["thickness"], side="right"))  # noqa: E731
    key = lambda r: (r["config"]["lattice"], r["config"]["r"], r["config"]["rotation"], r["config"]["angle"],
                     r["config"]["disordered"])  # fmt: skip
    top_is_best, cases, agree = 0, 0, []
    for lat in ("aniso", "square45", "triangular"):
        table = dz.build_differences([r for r in records if r["config"]["lattice"] != lat])
        mine = [r for r in records if r["config"]["lattice"] == lat and r["config"]["base"] == "no-slip"]
        for a in range(4):
            at_a = [r for r in mine if band(r) == a]
            errors = {p: float(np.median([f["params"][p]["error"] for r in at_a for f in r["fits"].values()]))
                      for p in ("kb1", "kb3", "r")}  # fmt: skip
            others = [ff.Layer(thickness=thick[b]) for b in range(4) if b != a]
            ranked = ff.inverse.continuum_tests(_result(thick[a], errors=errors), others, table=table)
            actual = []
            for c in ranked:
                b, powers = dz.h_band(c.scene.thickness), []
                for ra in at_a:
                    for rb in (r for r in mine if band(r) == b and key(r) == key(ra)):
                        for name, fa in ra["fits"].items():
                            qa, qb = fa["params"], rb["fits"][name]["params"]
                            d = {p: (qa[p]["fit"] - qa[p]["truth"]) - (qb[p]["fit"] - qb[p]["truth"]) for p in qa}
                            lam = max(d[p] ** 2 / (qa[p]["error"] ** 2 + qb[p]["error"] ** 2) for p in dz.COMPARED)
                            powers.append(1 - chndtr(crit, 3, lam))
                actual.append(np.mean(powers))
            top_is_best += actual[0] == max(actual)
            cases += 1
            for i in range(len(actual)):  # ranked i before j: does the actual power agree?
                for j in range(i + 1, len(actual)):
                    agree.append(actual[i] >= actual[j])
    # measured: the first is the most powerful in 9 of 12 cases, 30 of 36 orderings agree (a coin: half)
    assert top_is_best >= 0.75 * cases and np.mean(agree) >= 0.75, (top_is_best, cases, np.mean(agree))


def test_the_warning_names_the_best_second_experiment_when_the_study_ranks_one():
    res = _result(40.0, errors={"kb1": 0.002, "kb3": 0.1, "r": 0.5, "force_scale": 0.003})
    res.systematics["parameters"] = {"kb1": 0.04}
    w = dz.systematic_warning(res, best_words(res))
    best = ff.inverse.continuum_tests(res)[0]
    assert best.power >= 0.2 and best.words() in w and "the test of the continuum the study ranks first" in w
    assert "a second layer of another thickness" not in w


# ----------------------------------------------------------------------------- a real layer fit and its posterior
@pytest.fixture(scope="module")
def layer():
    """The bundled main job (square45_r0.1: h = 39.6 d, grain diameter 1, no-slip) and its fit."""
    data = ff.load_example("square45_r0.1")
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        return data, ff.fit(data, "orthotropic", n_starts=1, consistency=False)


@pytest.mark.parametrize("grain", [1e6, 39.6e-6])  # h = 4e-5 d and h = 1e6 d: a grain diameter in the wrong unit
def test_an_absurd_grain_size_gives_no_systematic_and_the_report_says_why(layer, grain):
    data, _ = layer
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        r = ff.fit(data.replace(grain_diameter=grain), "orthotropic", n_starts=1, consistency=False)
    why = r.systematics["none"]
    assert set(r.systematics) == {"none"} and dz.OUTSIDE_STUDY in why
    assert why.startswith(f"h = {data.scene.thickness / grain:.3g} d")
    assert f"[[Model error: discreteness]] not estimated: {why}" in r.report()
    assert r.total_errors() == r.errors and not any(w.startswith("discreteness:") for w in r.warnings)


def _posterior(fit, sd, chains=4, draws=250, seed=0):
    """A Posterior of synthetic draws about the fit's values whose sample sd is exactly ``sd`` (name -> sd)."""
    rng = np.random.default_rng(seed)
    z = rng.standard_normal((chains * draws, len(fit.names)))
    z = (z - z.mean(0)) / z.std(0, ddof=1)
    values = np.array([fit.values[n] for n in fit.names]) + z * np.array([sd[n] for n in fit.names])
    values = values.reshape(chains, draws, -1)
    moments = np.broadcast_to([fit.moments[n] for n in FIELDS], (chains, draws, 8)).copy()
    for n in ("kb1", "kb3"):  # the orthotropic family's kb1, kb3 are the moments themselves
        moments[..., list(FIELDS).index(n)] = values[..., fit.names.index(n)]
    stiffness = np.broadcast_to(np.ravel(fit.stiffness), (chains, draws, 9)).copy()
    return ff.inverse.Posterior.from_draws(
        family=fit.family, names=list(fit.names), values=values, moments=moments, stiffness=stiffness,
        log_density=np.zeros((chains, draws)), divergent=np.zeros((chains, draws), bool),
        integration_steps=np.full((chains, draws), 7), step_size=np.full(chains, 0.3), fit=fit,
        settings=dict(draws=draws, chains=chains, warmup=0, seed=seed, prior="uniform", user_log_prior=False),
    )  # fmt: skip


def test_the_posterior_report_sets_the_systematic_against_the_posterior_sd(layer):
    data, fit = layer
    t = dz.table()["by_depths"]["upper"]["no-slip"]  # depths from 0.125 h: the upper class
    s = fit.systematics["parameters"]  # h = 39.6 d: the study's 30-60 band (the force scale's is relative)
    assert {n: s[n] for n in ("kb1", "kb3", "r")} == {n: t[n][2] for n in ("kb1", "kb3", "r")}
    assert s["force_scale"] == pytest.approx(t["force_scale"][2] * abs(fit.values["force_scale"]))
    sd = {n: 10 * s.get(n, 1.0) for n in fit.names}
    sd["kb1"] = s["kb1"] / 4  # the only systematic beyond its posterior sd
    post = _posterior(fit, sd)
    assert all(post.summary[n]["sd"] == pytest.approx(sd[n]) for n in fit.names)
    text = post.report()
    head = next(ln for ln in text.splitlines() if ln.startswith("[[Model error: discreteness]]"))
    assert fit.systematics["regime"] in head and "total = sqrt(sd^2 + s^2)" in head
    for n, v in s.items():
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"{n} ") and " s = " in ln)
        got = re.search(r"s = (\S+)\s+\((\S+) x its posterior sd; total (\S+)\)", line)
        assert got, line
        assert float(got[1]) == pytest.approx(v, rel=5e-3) and float(got[2]) == pytest.approx(v / sd[n], rel=0.05)
        assert float(got[3]) == pytest.approx(np.hypot(sd[n], v), rel=5e-3)
        assert post.total_errors()[n] == pytest.approx(np.hypot(sd[n], v), rel=1e-9)
    warned = [w for w in post.warnings if w.startswith("discreteness:")]
    assert len(warned) == 1 and "kb1" in warned[0] and "4 x its posterior sd" in warned[0]
    assert "kb3" not in warned[0] and "Posterior.total_errors()" in warned[0] and warned[0] in text
    best = ff.inverse.continuum_tests(post.discreteness_view())[0]  # ranked at the posterior's sds
    if best.power >= 0.2:
        assert f"test of the continuum: {best.words()}" in text and best.words() in warned[0]
    # the same section as the fit's report would give at these errors: one function, not a copy
    fit_section = dz.report_lines(dataclasses.replace(fit, errors=sd), best_words)
    post_section = dz.report_lines(post.discreteness_view(), best_words, kind="posterior")
    assert [ln.replace("error", "posterior sd") for ln in fit_section[1:]] == post_section[1:]
    # wide posteriors: no warning
    wide = _posterior(fit, {n: 10 * s.get(n, 1.0) for n in fit.names})
    assert not any(w.startswith("discreteness:") for w in wide.warnings)
    out = json.loads(post.to_json())
    assert out["systematics"] == fit.systematics
    assert out["total_errors"] == pytest.approx({n: float(np.hypot(sd[n], s.get(n, 0.0))) for n in fit.names})
    assert ff.FitResult.from_json(json.dumps(out["fit"])).systematics == fit.systematics


def test_a_posterior_without_a_systematic_says_why(layer):
    data, _ = layer
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        bare = ff.fit(data.replace(grain_diameter=None), "orthotropic", n_starts=1, consistency=False)
    post = _posterior(bare, {n: 0.1 * max(bare.errors[n], 1e-6) for n in bare.names})
    assert f"[[Model error: discreteness]] not estimated: {dz.NO_GRAIN_SIZE}" in post.report()
    assert post.total_errors() == {n: post.summary[n]["sd"] for n in post.names}
    assert not any(w.startswith("discreteness:") for w in post.warnings)
    assert json.loads(post.to_json())["systematics"] == {"none": dz.NO_GRAIN_SIZE}
