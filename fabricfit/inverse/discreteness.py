"""The continuum's own error on discrete packings: a systematic for every layer fit, from the network study.

A continuum fit of a grain network is off by more than its statistical error in about half the cases the study
``benchmarks/discrete_study.py`` measured (docs/discreteness.md), while chi^2/dof ~ 1. The study fitted noise-free
network profiles, so its |fit - contacts| is the estimator's bias itself, independent of the noise. Its
distribution, for each base and band of thickness in grain diameters h/d, is the **discreteness systematic**
s_p of parameter p: the :data:`QUANTILE` quantile of |fit - contacts| over the study's lattices, r values, base
rotations, force angles and depth sets in that band (for the force scale, relative: the study's true force scale is
1, and a result's systematic is s times its fitted force scale). A result reports s_p beside its statistical error
sigma_p and
the total sqrt(sigma_p^2 + s_p^2) (:meth:`FitResult.total_errors <fabricfit.inverse.result.FitResult.total_errors>`).

Leave-one-lattice-out (``benchmarks/discrete_budget.py``: the table built without a lattice, tested on it), the
total error covers the network fits that neither chi^2 nor the consistency check flags as docs/discreteness.md
states. The table (``data/discreteness.json``) is built from the study's JSON by :func:`build_table`; a test
rebuilds it. It applies to layers only (the study's scenes), needs the data's grain diameter (the sidecar's
``grain_diameter``), and measured sigma_yy. A layer within a factor :data:`OUTSIDE_FACTOR` (2) of the study's thickness
range in grain diameters (its thinnest and its thickest layer) but outside it takes its nearest band's systematic
with a note; one further out (e.g. h = 4e-5 d: a grain diameter in the wrong unit) gets none, ``{"none": reason}``
with :data:`OUTSIDE_STUDY` in the reason, since the study says nothing about that regime.
"""

from __future__ import annotations

import functools
import json
from importlib import resources

import numpy as np

#: the quantile of |fit - contacts| taken as the 1-sigma-like systematic (see the module docstring)
QUANTILE = 0.68
#: the study's fitted quantities (the fit's names: kb1, kb3 normalised by kb0; r = k_perp/k_par; the force scale)
PARAMETERS = ("kb1", "kb3", "r", "force_scale")
#: h / d band edges, in grain diameters
H_EDGES = (15.0, 30.0, 60.0)
#: a dataset whose shallowest depth is at least this fraction of the thickness is "deep" (the study's deep depth set,
#: 0.5-0.85 h), else "upper" (its shallow and spread sets, from 0.1 h): the study's biases are 2-10 x smaller on deep
#: depths alone (the docs' table)
DEEP_FROM = 0.45
DEPTH_CLASSES = ("upper", "deep")
#: the fewest study fits a (depth class, base, band) cell needs; a smaller one takes the band's pooled value
MIN_CELL = 8
TABLE_FILE = "discreteness.json"
#: why a layer fit has no systematic when its data carry no grain diameter (the report says so)
NO_GRAIN_SIZE = "the data's grain diameter is unknown (give the sidecar a grain_diameter)"
#: the parameters a joint fit's consistency check compares (the family's; a force scale is each dataset's own)
COMPARED = ("kb1", "kb3", "r")
#: the quantile levels of |bias difference| kept per regime pair (the distribution the power is averaged over)
LEVELS = tuple(round(0.05 + 0.1 * i, 2) for i in range(10))
DIFFERENCES_FILE = "discreteness_differences.json"
#: a layer more than this factor thinner than the study's thinnest layer, or thicker than its thickest (in grain
#: diameters, the table's ``thickness_range``), has no systematic: the regime is not the study's; within it a layer
#: outside the range takes its nearest band's with a note
OUTSIDE_FACTOR = 2.0
#: the words of every reason given for a thickness beyond :data:`OUTSIDE_FACTOR` (the report shows that reason)
OUTSIDE_STUDY = "outside the network study's regime"
#: the words of a report or warning on a fit's statistical errors and on a posterior's standard deviations
KINDS = {
    "fit": dict(error="error", symbol="error", errors="this fit's statistical error", quote="FitResult.total_errors()"),
    "posterior": dict(error="posterior sd", symbol="sd", errors="the posterior's standard deviation",
                      quote="Posterior.total_errors()"),
}  # fmt: skip


def h_band(thickness_over_grain: float) -> int:
    """The index of the h/d band (:data:`H_EDGES`) holding ``thickness_over_grain``."""
    return int(np.searchsorted(H_EDGES, thickness_over_grain, side="right"))


def depth_class(shallowest_over_h: float) -> str:
    """``"deep"`` when the shallowest depth is at least :data:`DEEP_FROM` of the thickness, else ``"upper"``."""
    return "deep" if shallowest_over_h >= DEEP_FROM else "upper"


def study_fits(records):
    """(lattice, base, h/d, parameter, fit - contacts, depth class) of every determined parameter of the study's
    fits (``records`` of benchmarks/discrete_study.json; a disordered ensemble counts as its lattice)."""
    for rec in records:
        c = rec["config"]
        for f in rec["fits"].values():
            cls = depth_class(min(f["depths"]) / float(rec["thickness"]))  # both in grain diameters
            for p in PARAMETERS:
                q = f["params"][p]
                if q["error"] is not None and np.isfinite(q["error"]):
                    yield c["lattice"], c["base"], float(rec["thickness"]), p, float(q["fit"] - q["truth"]), cls


def build_table(records, quantile: float = QUANTILE, source: str = "") -> dict:
    """The systematic table from the study's records: base -> parameter -> per h/d band the ``quantile`` of
    |fit - contacts| (None where the study has no determined fit), with the counts and the thickness range;
    ``by_depths`` and ``depth_counts``: the same per depth class (:func:`depth_class`) first."""
    empty = lambda: [[] for _ in range(len(H_EDGES) + 1)]  # noqa: E731
    cells: dict = {}
    by: dict = {c: {} for c in DEPTH_CLASSES}
    hs = []
    for _, base, h, p, delta, cls in study_fits(records):
        cells.setdefault(base, {}).setdefault(p, empty())[h_band(h)].append(abs(delta))
        by[cls].setdefault(base, {}).setdefault(p, empty())[h_band(h)].append(abs(delta))
        hs.append(h)

    def quantiles(cs):
        return {b: {p: [float(np.quantile(v, quantile)) if v else None for v in bands] for p, bands in ps.items()}
                for b, ps in cs.items()}  # fmt: skip

    def counts(cs):
        return {b: {p: [len(v) for v in bands] for p, bands in ps.items()} for b, ps in cs.items()}

    return dict(source=source, quantile=quantile, h_edges=list(H_EDGES), thickness_range=[min(hs), max(hs)],
                systematic=quantiles(cells), counts=counts(cells), deep_from=DEEP_FROM,
                by_depths={c: quantiles(v) for c, v in by.items()},
                depth_counts={c: counts(v) for c, v in by.items()})  # fmt: skip


def lookup(t: dict, base: str, band: int, cls: str | None) -> dict:
    """Parameter -> s of a table ``t`` (:func:`build_table`) for a base, h/d band and depth class (None: the band's
    pooled value): the class's cell where it holds at least :data:`MIN_CELL` study fits, else the pooled one."""
    pooled = t["systematic"].get(base) or {}
    own = (t.get("by_depths") or {}).get(cls, {}).get(base, {}) if cls else {}
    n = (t.get("depth_counts") or {}).get(cls, {}).get(base, {}) if cls else {}
    out = {}
    for p, v in pooled.items():
        cell = own.get(p, [None] * len(v))[band] if (n.get(p) or [0] * len(v))[band] >= MIN_CELL else None
        value = cell if cell is not None else v[band]
        if value is not None:
            out[p] = value
    return out


def regime_key(base: str, band: int) -> str:
    """The key of a (base, h/d band) regime in the difference table, e.g. ``"no-slip:2"``."""
    return f"{base}:{int(band)}"


def matched_differences(records):
    """((regime A, regime B, parameter) -> [(|bias_A - bias_B|, sigma_B / sigma_A), ...]) over the study's matched
    pairs: the same packing (lattice, r, base rotation, force angle, disorder) and depth set (depths in units of h),
    in two different regimes (base x h/d band), both fits determining the parameter (bias = fit - contacts)."""

    def same(c):
        return c["lattice"], c["r"], c["rotation"], c["angle"], c["disordered"]

    out: dict = {}
    for a in records:
        ra = regime_key(a["config"]["base"], h_band(a["thickness"]))
        for b in records:
            rb = regime_key(b["config"]["base"], h_band(b["thickness"]))
            if ra == rb or same(a["config"]) != same(b["config"]):
                continue
            for name, fa in a["fits"].items():
                fb = b["fits"].get(name)
                for p in COMPARED if fb else ():
                    qa, qb = fa["params"][p], fb["params"][p]
                    if not all(q["error"] is not None and 0 < q["error"] < np.inf for q in (qa, qb)):
                        continue
                    d = abs((qa["fit"] - qa["truth"]) - (qb["fit"] - qb["truth"]))
                    out.setdefault((ra, rb, p), []).append((float(d), qb["error"] / qa["error"]))
    return out


def build_differences(records, quantile: float = QUANTILE, source: str = "") -> dict:
    """The bias-difference table from the study's records: regime A -> regime B -> parameter -> {``difference``: the
    ``quantile`` of |bias_A - bias_B| over the matched pairs (:func:`matched_differences`), ``levels``: its
    quantiles at :data:`LEVELS`, ``count``, ``error_ratio``: the median sigma_B / sigma_A}. A bias both regimes
    share cancels from the difference: a joint fit of the two cannot see it."""
    pairs: dict = {}
    for (ra, rb, p), v in sorted(matched_differences(records).items()):
        d, ratio = np.array(v).T
        pairs.setdefault(ra, {}).setdefault(rb, {})[p] = dict(
            difference=float(np.quantile(d, quantile)), levels=[float(x) for x in np.quantile(d, LEVELS)],
            count=int(d.size), error_ratio=float(np.median(ratio)))  # fmt: skip
    bases = sorted({r["config"]["base"] for r in records})
    return dict(source=source, quantile=quantile, h_edges=list(H_EDGES), levels=list(LEVELS), bases=bases,
                pairs=pairs)  # fmt: skip


@functools.lru_cache(maxsize=1)
def differences() -> dict:
    """The bundled bias-difference table (``fabricfit/inverse/data/discreteness_differences.json``)."""
    return json.loads(resources.files(__package__).joinpath("data", DIFFERENCES_FILE).read_text())


@functools.lru_cache(maxsize=1)
def table() -> dict:
    """The bundled table (``fabricfit/inverse/data/discreteness.json``)."""
    return json.loads(resources.files(__package__).joinpath("data", TABLE_FILE).read_text())


def dataset_systematic(scene: dict, grain_diameter, component: str = "sigma_yy", depths=None):
    """(parameter -> s_p, regime words, notes) of one dataset, or (None, reason, []) where the study does not
    apply (a thickness beyond :data:`OUTSIDE_FACTOR` of the study's range among them: see the module docstring).

    ``scene``: the dataset's scene as a dict (``Scene.to_dict``); ``grain_diameter``: its length unit's grain size
    (None: unknown); ``depths``: the data's depths (the depth class's cell, :func:`lookup`; None: the band's pooled
    value)."""
    t = table()
    if scene.get("type") != "layer":
        return None, f"the network study covers layers only (this scene: {scene.get('type')})", []
    if grain_diameter is None or not np.isfinite(grain_diameter) or grain_diameter <= 0:
        return None, NO_GRAIN_SIZE, []
    if component != "sigma_yy":
        return None, f"the network study measured sigma_yy only (these data: {component})", []
    h = float(scene["thickness"]) / float(grain_diameter)
    lo, hi = t["thickness_range"]
    if not lo / OUTSIDE_FACTOR <= h <= hi * OUTSIDE_FACTOR:  # NaN too: no band to take
        side = f"thinner than its thinnest layer ({lo:.3g} d)" if h < lo else (
            f"thicker than its thickest layer ({hi:.3g} d)")  # fmt: skip
        return None, (
            f"h = {h:.3g} d is {OUTSIDE_STUDY} (its layers span {lo:.3g}-{hi:.3g} grain diameters; this one is more "
            f"than a factor {OUTSIDE_FACTOR:g} {side}): check the grain diameter's unit and the thickness"
        ), []  # fmt: skip
    if scene.get("base") not in t["systematic"]:
        return None, f"the network study has no {scene.get('base')} base", []
    cls = depth_class(min(depths) / float(scene["thickness"])) if depths is not None and len(depths) else None
    out = lookup(t, scene["base"], h_band(h), cls)
    notes = []
    if scene.get("surface", 0.0):  # the study's fits put the surface at the top row
        notes.append(
            "the study's fits had surface 0: a moved surface makes the bias smaller on rows bonded along the "
            "surface and larger on packings without such rows (docs/discreteness.md)"
        )
    if h < lo:
        notes.append(f"thinner than the study's thinnest layer ({lo:.3g} d): a lower estimate")
    elif h > hi:
        notes.append(f"thicker than the study's thickest layer ({hi:.3g} d): extrapolated from its thickest band")
    where = "" if cls is None else f", depths from {min(depths) / float(scene['thickness']):.2g} h ({cls})"
    return out, f"h = {h:.3g} d on a {scene['base']} base{where}", notes


def systematics(infos, grains, values, family: str = "orthotropic") -> dict:
    """A result's ``systematics`` field: {"parameters": name -> s, "regime", "notes", "regimes" (per dataset the
    study applies to: base, h_over_d, grain_diameter), "source"}, or {} with only
    ``{"none": reason}`` where the study does not apply to any dataset.

    ``infos``: the result's per-dataset records (label, scene, component, ``parameters``: own name -> the result's
    name); ``grains``: each dataset's grain diameter; ``values``: the result's fitted values (a force scale's
    systematic is relative to it); ``family``: the fitted family (the study fitted the orthotropic one: another
    family's estimate carries a note). A joint fit takes,
    for each parameter, the smallest of its datasets' systematics (the study fitted one dataset at a time: the
    joint fit's own is not known, and a joint fit of different thicknesses or bases tests the continuum)."""
    per, reasons, regimes, notes, where = {}, [], [], [], []
    for info, d in zip(infos, grains):
        scene = info.get("scene") or {}
        got = dataset_systematic(scene, d, info.get("component", "sigma_yy"), info.get("depths"))
        if got[0] is None:
            reasons.append(got[1])
            notes += [f"dataset {info.get('label')} has none: {got[1]}"] if OUTSIDE_STUDY in got[1] else []
            continue
        own = info.get("parameters") or {}
        regimes.append(got[1])
        where.append(dict(base=scene["base"], h_over_d=float(scene["thickness"]) / float(d), grain_diameter=float(d)))
        notes += got[2]
        for p, s in got[0].items():
            name = own.get(p, p) if p == "force_scale" else p
            if name in values:
                s = s * abs(float(values[name])) if p == "force_scale" else s
                per[name] = min(per.get(name, np.inf), s)
    if not per:  # a thickness outside the study's regime is the reason to give first (a grain size's wrong unit)
        reasons.sort(key=lambda why: OUTSIDE_STUDY not in why)
        return {"none": reasons[0] if reasons else "no parameter of this fit was measured by the network study"}
    held = [p for p in ("kb1", "kb3", "r") if p not in values]
    if family != "orthotropic":
        notes.append(f"the study fitted the orthotropic family with r free; for {family} the estimate is indicative")
    elif held:
        notes.append(f"the study fitted kb1, kb3 and r free; with {', '.join(held)} held fixed the estimate is "
                     "indicative")  # fmt: skip
    t = table()
    return dict(parameters=per, regime="; ".join(regimes), notes=notes, regimes=where,
                source=f"{t['source']}; the {t['quantile']:.0%} quantile of |fit - contacts|")  # fmt: skip


def total_errors(errors: dict, systematics: dict) -> dict:
    """Name -> sqrt(error^2 + s^2) of every name in ``errors`` (a fit's errors, a posterior's sds) with the
    systematic s of ``systematics`` (a result's field: the error alone where it has none)."""
    s = (systematics or {}).get("parameters") or {}
    return {n: float(np.hypot(e, s.get(n, 0.0))) for n, e in errors.items()}


def systematic_warning(result, best: str = "", kind: str = "fit") -> str:
    """One warning when some systematic exceeds its parameter's statistical error, else ''. ``best``: the second
    experiment that would test the continuum, in words (:func:`fabricfit.inverse.continuum.best_words`), or '' for
    the generic advice; ``kind``: ``"fit"`` (``result.errors`` are a fit's errors) or ``"posterior"`` (a posterior's
    standard deviations: :meth:`Posterior.report <fabricfit.inverse.posterior.Posterior.report>`)."""
    w = KINDS[kind]
    s = (result.systematics or {}).get("parameters") or {}
    big = [(n, v, v / result.errors[n]) for n, v in s.items() if 0 < result.errors.get(n, 0) < v]
    if not big:
        return ""
    words = ", ".join(f"{n} {v:.2g} ({k:.2g} x its {w['error']})" for n, v, k in big)
    if len(result.datasets) > 1:
        test = (
            "this joint fit's consistency check over its datasets tests the continuum where their regimes' biases "
            "differ (thick layers share theirs: fabricfit.inverse.continuum_tests ranks second layers)"
        )
    else:
        test = (
            f"the test of the continuum the study ranks first: {best} (fabricfit.inverse.continuum_tests ranks others)"
            if best
            else "a joint fit with a second layer of another thickness tests the continuum"
        )
    return (
        f"discreteness: on the network study's grain packings of this regime ({result.systematics['regime']}) the "
        f"continuum's own error is typically larger than {w['errors']}: {words}; quote "
        f"{w['quote']}; {test} (docs/discreteness.md)"
    )


def report_lines(result, rank=None, kind: str = "fit") -> list[str]:
    """The ``[[Model error: discreteness]]`` section of :meth:`FitResult.report
    <fabricfit.inverse.result.FitResult.report>` and :meth:`Posterior.report
    <fabricfit.inverse.posterior.Posterior.report>`: each systematic s, its ratio to ``result.errors`` (a fit's
    errors, or with ``kind="posterior"`` the posterior's sds), the total; the second experiment the study ranks
    first (``rank``: result -> its words, :func:`fabricfit.inverse.continuum.best_words`, passed in since that
    module imports this one; None: not named); the notes. Where there is no systematic, one "not estimated" line
    with the reason when the data lack a grain diameter or lie outside the study's regime, else nothing (a
    half-plane of continuum data)."""
    w = KINDS[kind]
    s = result.systematics or {}
    if "parameters" not in s:  # a layer without its grain size, or far outside the study: say why
        why = s.get("none") or ""
        shown = why == NO_GRAIN_SIZE or OUTSIDE_STUDY in why
        return [f"[[Model error: discreteness]] not estimated: {why}"] if shown else []
    lines = [f"[[Model error: discreteness]] ({s['regime']}; {s['source']}; total = sqrt({w['symbol']}^2 + s^2))"]
    for n, v in s["parameters"].items():
        e = result.errors[n]
        ratio = f"{v / e:.2g} x its {w['error']}" if 0 < e < np.inf else f"its {w['error']} is not finite and positive"
        lines.append(f"    {n:14s} s = {v:.3g}   ({ratio}; total {np.hypot(e, v):.3g})")
    best = rank(result) if rank is not None and len(result.datasets or []) <= 1 else ""  # a joint fit: its own check
    lines += [f"    test of the continuum: {best}"] if best else []
    return lines + [f"    note: {n}" for n in s.get("notes", [])]
