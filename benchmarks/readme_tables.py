"""Regenerate the documentation's measured tables from the benchmark JSON (no hand-copied numbers).

Run: python benchmarks/readme_tables.py [--check]
  Rewrites the blocks between ``<!-- NAME:begin -->`` and ``<!-- NAME:end -->`` in whichever page holds them
  (README.md or docs/*.md, each block in one page):
  ``performance`` from benchmarks/full.json (``python benchmarks/run.py --json benchmarks/full.json``),
  ``first_answer`` from benchmarks/first_answer.json, ``joint`` from benchmarks/joint_calibration.json,
  ``memory`` from benchmarks/memory.json, ``questions`` from benchmarks/questions.json, ``consistency`` from
  benchmarks/consistency.json, ``design`` from
  benchmarks/design.json, ``posterior`` from benchmarks/posterior.json, ``posterior_layer`` from
  benchmarks/posterior_layer.json, ``sampler_gradient`` from benchmarks/sampler_gradient.json and
  ``lammps_study`` from benchmarks/lammps_study.json, ``discrete_study`` from
  benchmarks/discrete_study.json (with the others that exist); ``--check``
  exits 1 if a page is out of date.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
ROWS = [
    ("new_shape_seconds_layer", "eager layer σ_yy, 200 then 230 points", 0.5),
    ("new_bucket_seconds_layer", "200 then 400 points: a new bucket", None),
    ("new_shape_seconds_halfplane", "eager half-plane σ_yy, 200 then 230 points", 0.1),
    ("new_fabric_seconds_layer_rtol", "same grid, new fabric, `rtol=1e-8`", 0.2),
    ("hlo_lines_layer_forward", "the layer model's optimised HLO, lines (bundled grid, n_k = 256)", None),
    ("hlo_lines_layer_jacobian", "… of its Jacobian in the eight moments", None),
    ("compile_seconds_layer_forward", "… compile of the layer model", None),
    ("compile_seconds_layer_jacobian", "… compile of its Jacobian", None),
    ("compile_seconds_fit_layer", "first `fit` of the bundled layer minus a repeated one", 5.0),
    ("fit_seconds_layer_compiled", "the repeated fit (warm)", None),
    ("fit_first_solve_seconds_layer", "that first fit's solve, compile included (`FitResult.seconds`)", None),
    ("fit_first_analysis_seconds_layer", "that first fit's analysis, compile included", None),
    ("fit_steps_layer", "that fit's LM iterations (the best of 4 starts)", None),
    ("compile_seconds_fit_layer_optimistix", 'side by side: `solver="optimistix-lm"`, compile', None),
    ("fit_seconds_layer_compiled_optimistix", "… its repeated, compiled fit", None),
    ("fit_steps_layer_optimistix", "… its LM steps", None),
    ("main_job_seconds_cold", "the main job, empty cache", 15.0),
    ("main_job_seconds_warm", "the main job, cache filled", 4.0),
]


def _s(v, key="") -> str:
    if v is None:
        return "not measured"
    if "steps" in key or "lines" in key:
        return f"{v:,d}"
    return f"{v:.3g} s" if v < 10 else f"{v:.0f} s"


def first_answer_table(data: dict) -> str:
    before, after = data["before"], data["after"]
    lines = [
        f"Before: {before['version']}; after: {after['version']}; {data['machine']}.",
        "",
        "| key | what | before | after | goal |",
        "|---|---|---:|---:|---|",
    ]
    for key, what, goal in ROWS:
        status = "—" if goal is None else f"≤ {goal:g} s: {'met' if after[key] <= goal else 'not met'}"
        lines.append(f"| `{key}` | {what} | {_s(before.get(key), key)} | {_s(after[key], key)} | {status} |")
    if "note" in data:
        lines += ["", data["note"] + "."]
    return "\n".join(lines)


# (key, what, goal as (">=" or "<=", value) or None, unit) of benchmarks/run.py's JSON
PERFORMANCE_ROWS = [
    ("forward_speedup_vs_numpy", "jitted half-plane σ_yy, 8 depths × 256 points, against NumPy", (">=", 1.5), "x"),
    ("forward_seconds", "… its time per call (NumPy: `numpy_forward_seconds`)", None, "s"),
    ("numpy_forward_seconds", "… NumPy's", None, "s"),
    ("dispatch_floor_seconds", "a jitted `x + 1` of the same size", None, "s"),
    ("forward_over_dispatch_floor", "the forward call over that floor", ("<=", 1.5), "x"),
    ("forward_batch_speedup_vs_numpy", "1000 fabrics at once (vmap) against a NumPy loop", (">=", 15), "x"),
    ("grad_over_forward", "reverse-mode gradient in the 8 moments over the forward", ("<=", 2), "x"),
    ("fit_speedup_vs_scipy", "`fit()` end to end against SciPy `least_squares`, both to 1e-6", (">=", 10), "x"),
    ("fit_seconds", "… `fit()`'s time", None, "s"),
    ("scipy_fit_seconds", "… SciPy's", None, "s"),
    ("compile_seconds_forward", "first call of the jitted half-plane forward", ("<=", 5), "s"),
    ("compile_seconds_fit", "first half-plane `fit()`", ("<=", 5), "s"),
    ("fits_per_second_batched", "`fit_many`, two-parameter half-plane fits, batch 64", (">=", 1700), "/s"),
    ("layer_speedup_vs_fem", "spectral layer at rtol 1e-6 against scikit-fem at its last level", (">=", 100), "x"),
    ("layer_error_ratio_fem_over_spectral", "… at an error this many times the spectral one", (">=", 100), "x"),
    ("growth_exponent_points", "log-log slope of the forward time in points", ("<=", 1), ""),
    ("growth_exponent_depths", "… in depths", ("<=", 1), ""),
]


def _v(v, unit) -> str:
    if unit == "s":
        return f"{v * 1e6:.0f} µs" if v < 1e-3 else f"{v * 1e3:.3g} ms" if v < 1 else f"{v:.3g} s"
    text = f"{v:.3g}" if v < 100 else f"{v:.0f}" if v < 1e4 else f"{v:.2g}"
    return text + ("" if unit in ("", "x") else " " + unit)


def performance_table(data: dict) -> str:
    m = data["machine"]
    lines = [
        f"Measured by `python benchmarks/run.py --json benchmarks/full.json` ({data['mode']} run; {m['cpu']}, "
        f"{m['cores']} cores, {m['devices']} {m['backend'].upper()} device, jax {m['jax']}, numpy {m['numpy']}).",
        "",
        "| key | what | measured | goal |",
        "|---|---|---:|---|",
    ]
    for key, what, goal, unit in PERFORMANCE_ROWS:
        if key not in data:
            continue
        v = data[key]
        status = "—"
        if goal is not None:
            op, g = goal
            met = v >= g if op == ">=" else v <= g
            status = f"{'≥' if op == '>=' else '≤'} {g:g}{' s' if unit == 's' else ''}: {'met' if met else 'not met'}"
        lines.append(f"| `{key}` | {what} | {_v(v, unit)} | {status} |")
    if "fits_per_second_by_batch_size" in data:
        by = ", ".join(f"{k}: {v:.0f}/s" for k, v in data["fits_per_second_by_batch_size"].items())
        lines += ["", f"`fit_many` throughput over the batch size (4096 fits each at most): {by}."]
    if data.get("fit_tolerance"):
        rows = "; ".join(
            f"rtol {t['rtol']:g}: {t['max_error_over_sigma']:.1e} σ at {t['fits_per_second']:.0f} fits/s "
            f"({t['mean_steps']:.1f} steps on average, at most {t['max_steps']})"
            for t in data["fit_tolerance"]
        )
        lines += [
            "",
            f"Fit tolerance (max |p − p*| over the datasets in units of each fit's σ, p* at rtol 1e-14): {rows}.",
        ]
    if data.get("pareto"):
        for dt in ("float64", "float32"):
            r = [row for row in data["pareto"] if row["dtype"] == dt]
            pts = ", ".join(f"{row['n_k']}: {row['error']:.1e} in {_v(row['seconds'], 's')}" for row in r)
            lines += ["", f"Spectral layer over n_k ({dt}; n_k: relative L2 error in time per call): {pts}."]
        tails = ", ".join(f"{t['tail_over_chosen']:g}×: {t['error']:.1e}" for t in data["pareto_tail"])
        lines += [
            "",
            f"Over the tail at the n_k = {data['pareto_default_n_k_at_rtol_1e6']} that `rtol=1e-6` picks "
            f"(multiples of the tail it picks: error): {tails}.",
        ]
    return "\n".join(lines)


def joint_table(data: dict) -> str:
    """benchmarks/joint_calibration.py's coverage per parameter."""
    lines = [
        f"`python benchmarks/joint_calibration.py --json benchmarks/joint_calibration.json`: {data['groups']} seeded "
        f"noisy groups (vertical + oblique half-plane, 3 % noise), {data['converged']} converged, "
        f"{data['seconds']:.0f} s; mean χ²/dof {data['mean_reduced_chi2']:.3f}.",
        "",
        "| parameter | 1σ coverage (68.3 %) | 2σ coverage (95.4 %) |",
        "|---|---:|---:|",
    ]
    for name, c in data["parameters"].items():
        lines.append(f"| `{name}` | {100 * c['one_sigma']:.1f} % | {100 * c['two_sigma']:.1f} % |")
    return "\n".join(lines)


def consistency_table(data: dict) -> str:
    """benchmarks/consistency.py's false-alarm rate and its checks of the network's shallow depths."""
    fa = data["false_alarms"]
    lines = [
        f"`python benchmarks/consistency.py --json benchmarks/consistency.json`: on {fa['datasets']} continuum "
        f"datasets the check flags {100 * fa['false_alarm_rate']:.1f} % at alpha = {fa['alpha']:g} "
        f"(T_g/dof averages {fa['mean_statistic_over_dof']:.3f}; {1e3 * fa['seconds_per_fit']:.0f} ms per fit with "
        f"its check){_many_depths(data)}. On the grain network (square lattice at 45°, r = 0.1, a layer 40 rows "
        "deep; σ_yy per grain from the first row below the load), dropping the shallowest depth until the check "
        "passes:",
        "",
        "| shallowest depth (d) | consistent | Bonferroni p | depth that disagrees most | χ²/dof |",
        "|---:|---|---:|---:|---:|",
    ]
    for r in data["network"]["checks"]:
        lines.append(
            f"| {r['shallowest_depth']:.3g} | {'yes' if r['consistent'] else 'no'} | {r['p_bonferroni']:.2g} | "
            f"{r['worst_depth']} | {r['reduced_chi2']:.3g} |"
        )
    return "\n".join(lines)


def _many_depths(data: dict) -> str:
    m = data.get("false_alarms_many_depths")
    if not m:
        return ""
    return (
        f"; on {m['datasets']} datasets of {m['depths']} depths with per-depth sensor positions it flags "
        f"{100 * m['false_alarm_rate']:.1f} % (T_g/dof {m['mean_statistic_over_dof']:.3f}; "
        f"{m['seconds_per_fit']:.2g} s per fit with its {m['depths']} linearised refits)"
    )


def _scene(d: dict) -> str:
    return f"layer h = {d['thickness']:.3g} d ({d['base']})" if d["type"] == "layer" else "half-plane"


def design_table(data: dict) -> str:
    """benchmarks/design.py's predicted against simulated errors of three experiments, and the gains."""
    ps = data["parameters"]
    prior = ", ".join(f"{k} = {v:g}" for k, v in data["prior"].items())
    ranked = "; ".join(f"{_scene(c['scene'])} {c['log_det']:.4g}" for c in data["candidates"])
    lines = [
        f"`python benchmarks/design.py --json benchmarks/design.json`: prior {prior} ({data['family']}), noise "
        f"{100 * data['noise'][0]:g} % + {data['noise'][1]:g}. Candidates by log det of the information of "
        f"({', '.join(ps)}): {ranked}. Design computed in {data['seconds_design_cold']:.0f} s cold (compile "
        f"included), {data['seconds_design_warm']:.1f} s warm; {data['datasets']} simulated datasets per experiment, "
        "each fitted:",
        "",
        "| experiment | depths (d) | parameter | predicted σ | spread of the fits | ratio |",
        "|---|---|---|---:|---:|---:|",
    ]
    words = {"design": "the design", "even_same_scene": "even depths, same scene", "even_usual_scene": "even depths"}
    for key, run in data["runs"].items():
        where = f"{words[key]}, {_scene(run['scene'])}"
        depths = ", ".join(f"{v:.3g}" for v in run["depths"])
        for i, p in enumerate(ps):
            head = f"{where} | {depths}" if i == 0 else " | "
            lines.append(
                f"| {head} | `{p}` | {run['predicted'][p]:.3g} | {run['simulated'][p]:.3g} | {run['ratio'][p]:.3f} |"
            )
    g = data["gain"]
    lines += [
        "",
        f"Largest |ratio − 1|: {data['max_ratio_error']:.3f}. Gain of the design (geometric-mean error of "
        f"{', '.join(ps)}, even / design): over even depths in its own scene {g['even_same_scene']['predicted']:.2f} "
        f"predicted, {g['even_same_scene']['simulated']:.2f} simulated; over even depths in the "
        f"{_scene(data['runs']['even_usual_scene']['scene'])} {g['even_usual_scene']['predicted']:.2f} predicted, "
        f"{g['even_usual_scene']['simulated']:.2f} simulated.",
    ]
    return "\n".join(lines)


def posterior_table(data: dict) -> str:
    """benchmarks/posterior.py's calibration, Laplace agreement and speed."""
    sp, cal = data["speed"], data["calibration"]
    lines = [
        f"`python benchmarks/posterior.py --json benchmarks/posterior.json`. Simulation-based calibration: "
        f"{cal['datasets']} fabrics drawn from the prior, one noisy half-plane dataset each, {cal['chains']} chains x "
        f"{cal['draws_per_chain']} draws ({cal['warmup']} warmup); {cal['draws_outside_admissible']} draws outside "
        f"the admissible set, {cal['divergences']} divergences, largest R-hat {cal['rhat_max']:.3f}, "
        f"{cal['seconds']:.0f} s.",
        "",
        "| parameter | rank χ² p (10 bins) | 68 % interval coverage | 95 % interval coverage |",
        "|---|---:|---:|---:|",
    ]
    for p, c in cal["parameters"].items():
        lines.append(
            f"| `{p}` | {c['chi2_p_value']:.2f} | {100 * c['coverage_68']:.1f} % | {100 * c['coverage_95']:.1f} % |"
        )
    lines += [
        "",
        "| well-determined half-plane dataset | (mean − fit) / error | sd / error |",
        "|---|---:|---:|",
    ]
    for n, q in sp["laplace"].items():
        lines.append(f"| `{n}` | {q['mean_shift_over_error']:+.3f} | {q['sd_over_error']:.3f} |")
    lines += [
        "",
        f"Speed (half-plane, 4 chains x 1000 draws after 500 warmup): {sp['seconds_4x1000']:.1f} s after "
        f"compilation (goal ≤ 10 s; {sp['chain_method']} chains, the default here; "
        + ", ".join(f"{m} {s:.2f} s" for m, s in sp["seconds_4x1000_by_chain_method"].items())
        + f" in the same run), compile "
        f"{sp['seconds_compile']:.0f} s; smallest ESS {sp['min_ess']:.0f}, "
        f"{sp['ess_per_second']:.0f} effective draws per second.",
    ]
    return "\n".join(lines)


def _iv(v) -> str:
    """An interval; a NaN end (a profile that reaches the admissible face before its level) reads "face"."""
    return "[" + ", ".join("face" if v_ != v_ else f"{v_:.3g}" for v_ in v) + "]"


def posterior_layer_table(data: dict) -> str:
    """benchmarks/posterior_layer.py: the bundled layer example's posterior, intervals and timing."""
    lines = [
        f"`python benchmarks/posterior_layer.py --draws {data['draws']} --warmup {data['warmup']} --chains "
        f"{data['chains']} --json benchmarks/posterior_layer.json`: `{data['example']}`, orthotropic family and force "
        f"scale, {data['coordinates']} coordinates (slope {data['ridge']['lam']:.3g}, valley drift "
        f"{data['ridge']['valley_drift']:.2g} in logit s), {data['chain_method']} chains; "
        f"{data['divergences']} divergences, {data['leapfrog_steps_mean']:.1f} leapfrog steps per draw, largest "
        f"R-hat {data['rhat_max']:.3f}, smallest bulk ESS {data['min_ess']:.0f}.",
        "",
        "| parameter | contacts | fit ± error (cut interval) | profile 68 % / 95 % | posterior mean ± sd | "
        "HDI 68 % / 95 % |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for n, q in data["parameters"].items():
        prof = f"{_iv(q['profile68'])} / {_iv(q['profile95'])}" if "profile68" in q else "—"
        lines.append(
            f"| `{n}` | {q['contacts']:.3g} | {q['fit_value']:.3g} ± {q['fit_error']:.2g} {_iv(q['fit_interval'])} | "
            f"{prof} | {q['mean']:.3g} ± {q['sd']:.2g} | {_iv(q['hdi68'])} / {_iv(q['hdi95'])} |"
        )
    lines += [
        "",
        f"Time: {data['seconds_total']:.0f} s in all — the fit and the sampler's set-up {data['seconds_fit']:.0f} s "
        f"(compilation {data['seconds_fit_compile']:.0f} s of it), the chains' compilation "
        f"{data['seconds_compile']:.0f} s, sampling {data['seconds_sampling']:.0f} s at "
        f"{', '.join(str(n) for n in data['resolution'])} wavenumber nodes (quadrature error "
        f"{data['quadrature_error']:.1g} noise sd; the fit's {', '.join(str(n) for n in data['fit_resolution'])}) "
        "— goal: 4 x 1000 draws in ≤ 60 s after "
        f"compilation — {data['ess_per_second']:.1f} effective draws per second of sampling, "
        f"{data['ms_per_leapfrog_step']:.2f} ms per leapfrog step of the chains together (one gradient of the "
        f"layer model's log density each; {data['leapfrog_steps_warmup']} of the steps in warmup).",
    ]
    return "\n".join(lines)


def sampler_gradient_table(data: dict) -> str:
    """benchmarks/sampler_gradient.py: one gradient of the layer log density, three ways, side by side."""
    lines = [
        f"`python benchmarks/sampler_gradient.py --json benchmarks/sampler_gradient.json` (`{data['example']}`, "
        "one gradient of the log density at the neutral start, medians of interleaved calls; compile seconds with "
        "the persistent cache off):",
        "",
        "| wavenumber nodes | forward mode (the fitter's Jacobian) | reverse mode (the sampler's) |",
        "|---:|---:|---:|",
    ]
    for n_k, r in data["rows"].items():
        cells = [f"{r['ms_' + m]:.2f} ms ({r['compile_seconds_' + m]:.0f} s)" for m in ("forward", "reverse")]
        lines.append(f"| {n_k} | " + " | ".join(cells) + " |")
    return "\n".join(lines)


def memory_table(data: dict) -> str:
    """benchmarks/memory.py: peak memory and wall time of the main job against rows, both sensor layouts."""
    lines = [
        "`python benchmarks/memory.py --json benchmarks/memory.json` (a half-plane CSV of D depths, `fabricfit fit` "
        "in a fresh process; wall time includes reading the CSV and compiling the program of each new size, which "
        "dominates up to 10⁵ rows; peak resident memory of the process):",
        "",
        "| rows | depths | sensors | CSV | without the check | with the leave-one-out check |",
        "|---:|---:|---|---:|---:|---:|",
    ]
    cell = lambda r: (  # noqa: E731
        f"{r['seconds']:.1f} s, {r['peak_mb']:.0f} MB" if r["exit"] == 0 else f"exit {r['exit']}: {r['error']}"
    )
    by = {}
    for r in data["rows"]:
        by.setdefault((r["rows"], r["depths"], r["layout"], r["csv_mb"]), {})[r["consistency"]] = r
    for (rows, depths, layout, mb), pair in by.items():
        lines.append(f"| {rows:,} | {depths} | {layout} | {mb:.2g} MB | {cell(pair[False])} | {cell(pair[True])} |")
    return "\n".join(lines)


def contacts_table(data: dict) -> str:
    """benchmarks/contacts.py: grain tables to profiles and fabric, by size."""
    lines = [
        "| contacts | grains | read both tables | σ_yy, box on the line | σ_yy, gaussian | pressure, band | fabric |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in data["rows"]:
        secs = " | ".join(f"{r[k]:.2f} s" for k in ("read_s", "box_line_s", "gaussian_line_s", "pressure_band_s",
                                                     "fabric_s"))  # fmt: skip
        lines.append(f"| {r['contacts']:,} | {r['grains']:,} | {secs} |")
    return "\n".join(lines + ["", "(profiles at 10 depths, every grain diameter across the packing.)"])


def components_table(data: dict) -> str:
    """benchmarks/components.py: the moments' 1-sigma errors from each stress component of one experiment."""
    lines = ["| experiment | measured | σ(κ̄1) | σ(κ̄3) | σ(r) |", "|---|---|---:|---:|---:|"]
    cell = lambda r, k: "—" if k not in r else ("∞" if r[k] is None else f"{r[k]:.3g}")  # noqa: E731
    for r in data["rows"]:
        lines.append(f"| {r['experiment']} | {r['component']} | {cell(r, 'kb1')} | {cell(r, 'kb3')} | {cell(r, 'r')} |")
    return "\n".join(lines + ["", "(∞: the parameter lies on a direction the data do not determine.)"])


def lammps_study_table(data: dict) -> str:
    """benchmarks/lammps_study.py: continuum fits of LAMMPS packings' point-load profiles against their contacts."""
    c, fa = data["contacts"], data["fabric"]["normalised"]
    lines = [
        f"`{data['command']}`: {len(data['seeds'])} seeds of "
        f"{data['grains']:,} grains, box {data['box_width']:g} d wide, h = {data['thickness']:.3g} ± "
        f"{data['thickness_spread']:.2g} d (the loaded grain's centre above the base's top; the surface's median "
        f"{data['surface_thickness']:.3g} d); σ_yy/P at depths {', '.join(f'{d:g}' for d in data['depths'])} d, "
        f"errors from the seeds' spread (an exact model gives χ²/dof ≈ {data['expected_reduced_chi2_if_exact']:.2g});"
        f" contacts' fabric (geometric, r = kt/kn): κ̄2 {fa['kb2'][0]:+.3f} ± {fa['kb2'][1]:.3f}, κ̄4 "
        f"{fa['kb4'][0]:+.3f} ± {fa['kb4'][1]:.3f}.",
        "",
        f"| fit (orthotropic) | χ²/dof | leave-one-depth-out p | κ̄1 (contacts {fa['kb1'][0]:.3f} ± "
        f"{fa['kb1'][1]:.3f}) | κ̄3 (contacts {fa['kb3'][0]:.4f} ± {fa['kb3'][1]:.4f}) | r (contacts "
        f"{fa['r'][0]:.3g}) | force scale |",
        "|---|---:|---:|---:|---:|---:|---:|",
    ]
    words = {"layer": "layer, no-slip base", "layer_r_contacts": "layer, r held", "box": "periodic cell (box)",
             "box_r_contacts": "periodic cell, r held", "box_r_contacts_h_minus_1": "… h − 1",
             "box_r_contacts_h_plus_1": "… h + 1"}  # fmt: skip
    for key, f in data["fits"].items():
        cells = []
        for n in ("kb1", "kb3", "r"):
            v = f["compare"][n]
            if v["pull_fit_error"] is None:
                cells.append(f"{v['fit']:.3g} {'held' if v['held'] else '(no error)'}")
            else:
                cells.append(f"{v['fit']:.3g} ± {v['fit_error']:.2g} ({v['pull_fit_error']:+.1f} σ)")
        p = f"{f['consistency']['p_bonferroni']:.2g}" if "consistency" in f else "—"
        status = "" if f["status"] == "converged" else f" ({f['status']})"
        s, e = f["values"]["force_scale"]
        scale = f"{s:.3g} ± {e:.2g}" if e == e else f"{s:.3g}"  # NaN: a failed fit
        lines.append(f"| {words.get(key, key)}{status} | {f['reduced_chi2']:.3g} | {p} | " + " | ".join(cells)
                     + f" | {scale} |")  # fmt: skip
    for key, f in data["contacts_fabric_unfitted"].items():
        known = " | ".join(f"{f_[0]:.3g}" for f_ in (fa["kb1"], fa["kb3"], fa["r"]))
        lines.append(f"| the contacts' fabric, no fit: {'periodic cell' if key == 'box' else 'layer'} | "
                     f"{f['chi2_over_points']:.3g} | — | {known} | 1 |")  # fmt: skip
    lay, cell = data["fits"]["layer_r_contacts"]["by_depth"], data["fits"]["box_r_contacts"]["by_depth"]
    lines += [
        "",
        "| depth (d) | data's half-width | cell fit (r held): half-width | χ² per point | mean residual / error | "
        "layer fit (r held): χ² per point | force within the period / P |",
        "|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for k, d in enumerate(data["depths"]):
        lines.append(f"| {d:g} | {data['profiles']['data_width'][k]:.3g} | {cell['model_width'][k]:.3g} | "
                     f"{cell['chi2_per_point'][k]:.3g} | {cell['mean_residual_over_error'][k]:+.2f} | "
                     f"{lay['chi2_per_point'][k]:.3g} | {lay['model_force_over_data'][k]:.3g} |")  # fmt: skip
    lines += [
        "",
        f"(σ: the fit's error. At the Coulomb limit: {100 * c['at_coulomb_limit_unloaded']:.2g} % of the contacts "
        f"unloaded, {100 * c['at_coulomb_limit_loaded']:.2g} % loaded; the load opened {c['opened_by_load']:.3g} and "
        f"made {c['made_by_load']:.3g} of {c['contacts']:.4g} contacts a seed (means over the seeds) and changed "
        f"{100 * c['normal_force_changed_over_10_percent']:.2g} % of the normal forces by more than 10 % (at most "
        f"{100 * c['max_relative_normal_force_change']:.3g} % in any seed); z = {c['coordination']:.3g}; P is "
        f"{c['load_over_mean_contact_force']:.2g} of the mean contact force, "
        f"{c['load_over_mean_contact_force_within_3d']:.2g} of that within 3 d of the load; every depth passes P to "
        f"{max(data['profiles']['force_passed_error_max']):.0e}.)",
    ]
    return "\n".join(lines)


def _b(s: dict) -> str:
    """A group's bias/sigma: mean, and the fraction beyond 3 sigma."""
    return "—" if not s.get("n") else f"{s['mean']:+.2f} ({100 * s['over_3']:.0f} %)"


def discrete_study_table(data: dict) -> str:
    """benchmarks/discrete_study.py: noise-free network profiles fitted with 3 % errors; bias over the error."""
    s, names = data["summary"], ("kb1", "kb3", "r", "force_scale")
    sym = {"kb1": "κ̄1", "kb3": "κ̄3", "r": "r", "force_scale": "force scale"}
    lines = [
        f"`{data['command']}`: {s['fits']} noise-free fits of {len(data['records'])} network configurations "
        f"({data['cpu_seconds'] / 60:.0f} min of CPU). Bias/σ = (fit − contacts) / the fit's error; flagged: a noisy "
        f"experiment (3 % noise) is more likely than not to fail χ² or the leave-one-depth-out check at "
        f"p < {data['alpha']:g}.",
        "",
        "| parameter | fits (undetermined) | median \\|bias/σ\\| | \\|bias/σ\\| > 1 | > 3 "
        "| of those > 3: flagged by χ² | … by the check | … by either | mean power |",
        "|---|---:|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for n in names:
        o = s["overall"][n]
        k = o["over_3_count"]
        frac = lambda key: f"{o[key]}/{k}" if k else "—"  # noqa: E731
        power = "—" if o["over_3_mean_power_either"] is None else f"{o['over_3_mean_power_either']:.2f}"
        lines.append(f"| {sym[n]} | {o['n']} ({o['undetermined']}) | {o['median_abs']:.2g} | "
                     f"{100 * o['over_1']:.0f} % | {100 * o['over_3']:.0f} % | {frac('over_3_flagged_chi2')} | "
                     f"{frac('over_3_flagged_consistency')} | {frac('over_3_flagged_either')} | {power} |")  # fmt: skip
    a = s["any_parameter"]
    lines += [
        "",
        f"Any parameter beyond 1σ: {100 * a['over_1']:.0f} % of the fits, beyond 3σ: {100 * a['over_3']:.0f} %; "
        f"flagged: {100 * s['flagged_fraction_all_fits']:.0f} % of all fits.",
        "",
        "| group | fits | " + " | ".join(f"{sym[n]}: mean bias/σ (> 3σ)" for n in names) + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    words = {"rows": "rows", "h_over_grain": "h / d", "base": "base", "lattice": "lattice", "depth_set": "depths",
             "r": "r", "base_rotation": "base rotation", "angle": "force angle"}  # fmt: skip
    for key, groups in s["by"].items():
        if key == "rows":
            continue
        for label, st in groups.items():
            cells = " | ".join(_b(st[n]) for n in names)
            lines.append(f"| {words[key]} {label} | {max(st[n]['n'] for n in names)} | {cells} |")
    lines += [
        "",
        "| configuration (depths 0.1–0.8 h) | seeds | "
        + " | ".join(f"{sym[n]}: noise-free / noisy mean ± sd" for n in names)
        + " |",
        "|---|---:|" + "---:|" * len(names),
    ]
    for row in data["noisy_confirmation"]:
        c = row["config"]
        cells = []
        for n in names:
            nf, m, sd = row["noise_free"][n], row["noisy_mean"][n], row["noisy_sd"][n]
            cells.append("—" if nf is None or m is None else f"{nf:+.2f} / {m:+.2f} ± {sd:.2f}")
        lines.append(f"| {c['lattice']}, {c['rows']} rows, {c['base']}, r = {c['r']:g} | {row['seeds']} | "
                     + " | ".join(cells) + " |")  # fmt: skip
    return "\n".join(lines)


QUESTIONS = [  # (key, the question in words); benchmarks/questions.py asks them in this order
    ("halfplane.first_fit", "half-plane (3 × 41 points): first fit, incompressible-orthotropic"),
    ("halfplane.warm_repeat", "… the same fit again (warm)"),
    ("halfplane.orthotropic_r_fixed_0.3", "orthotropic, r fixed at 0.3"),
    ("halfplane.orthotropic_r_fixed_0.2", "… r fixed at 0.2"),
    ("halfplane.rotated_r_fixed", "rotated, r fixed"),
    ("halfplane.offset_nuisance", "+ offset nuisance"),
    ("halfplane.five_depths", "5 depths instead of 3"),
    ("halfplane.57_points_a_depth", "57 points a depth instead of 41"),
    ("halfplane.sensor_width", "a sensor width of 0.3"),
    ("halfplane.profile_kb1", "profile likelihood of kb1 (9 values)"),
    ("halfplane.joint_with_five_depths", "joint with the 5-depth dataset"),
    ("halfplane.sample_short", "a short posterior (2 chains × 50 draws)"),
    ("halfplane.design", "a design of 3 depths"),
    ("layer.first_fit", "layer (5 × 200 points, h = 40): first fit, orthotropic"),
    ("layer.warm_repeat", "… the same fit again (warm)"),
    ("layer.incompressible_family", "the incompressible family"),
    ("layer.r_fixed_0.4", "r fixed at 0.4"),
    ("layer.thickness_plus_0.87", "thickness + 0.87"),
    ("layer.force_angle_0.05", "force angle 0.05"),
    ("layer.consistency", "`consistency=True`"),
    ("layer.joint_frictionless_base", "joint with the same layer on a frictionless base"),
]


def questions_table(data: dict) -> str:
    """benchmarks/questions.py: each question after the first fit of its scene kind in one fresh process."""
    lines = [
        "`python benchmarks/questions.py --json benchmarks/questions.json` (one fresh process, empty compilation "
        f"cache; `import fabricfit` {data['import_seconds']:.2g} s; SciPy's `least_squares` on the NumPy closed form "
        "answers each half-plane fit question from nothing in the same run):",
        "",
        "| question | seconds | compilations | SciPy | × SciPy | × the warm fit |",
        "|---|---:|---:|---:|---:|---:|",
    ]
    for key, what in QUESTIONS:
        if key not in data:
            continue
        sp = data.get(key + ".scipy")
        ratio = f"{data[key] / sp:.0f}" if sp else "—"
        warm = data.get(key.split(".")[0] + ".warm_repeat")
        to_warm = f"{data[key] / warm:.2g}" if warm and not key.endswith(("first_fit", "warm_repeat")) else "—"
        lines.append(f"| {what} | {data[key]:.3g} | {data['compiles.' + key]} | "
                     f"{f'{sp:.3g}' if sp else '—'} | {ratio} | {to_warm} |")  # fmt: skip
    for scene, tag, what in (("halfplane", "issue.", "issue 26's fit questions"), ("halfplane", "", "every question"),
                             ("layer", "", "every question")):  # fmt: skip
        k = f"summary.{scene}.{tag}"
        if k + "median_seconds" in data:
            x = f", median {data[k + 'median_x_scipy']:.0f}× SciPy" if k + "median_x_scipy" in data else ""
            lines.append(f"\n{scene}, {what} after the first fit: median {data[k + 'median_seconds']:.3g} s, largest "
                         f"{data[k + 'max_seconds']:.3g} s, {data[k + 'compiles']} compilations{x}.")  # fmt: skip
    return "\n".join(lines)


def render(pages: dict, name: str, table: str) -> None:
    """Replace block ``name`` in the one page of ``pages`` (path -> text) that holds it."""
    begin, end = f"<!-- {name}:begin -->", f"<!-- {name}:end -->"
    holders = [path for path, text in pages.items() if begin in text]
    if len(holders) != 1:
        raise SystemExit(f"block {name}: expected in one page, found in {len(holders)}")
    text = pages[holders[0]]
    i, j = text.index(begin) + len(begin), text.index(end)
    pages[holders[0]] = text[:i] + "\n" + table + "\n" + text[j:]


def discrete_budget_table(data: dict) -> str:
    """benchmarks/discrete_budget.py: the discreteness systematic per base and h/d band, and its leave-one-lattice-out
    coverage."""
    t, cv = data["table"], data["leave_one_lattice_out"]
    sym = {"kb1": "κ̄1", "kb3": "κ̄3", "r": "r", "force_scale": "force scale (relative)"}
    e = t["h_edges"]
    bands = [f"h/d < {e[0]:g}", *(f"{a:g}–{b:g}" for a, b in zip(e, e[1:])), f"≥ {e[-1]:g}"]
    lines = [
        f"`{data['command']}`: the systematic s = the {100 * t['quantile']:.0f} % quantile of \\|fit − contacts\\| "
        f"(study fits per cell in brackets; the study's layers span h = {t['thickness_range'][0]:.3g}–"
        f"{t['thickness_range'][1]:.3g} d), by the data's depths: *upper* where the shallowest depth is above "
        f"{t['deep_from']:g} h (the study's shallow and spread sets), *deep* where every depth is at or below it:",
        "",
        "| base | parameter | depths | " + " | ".join(bands) + " |",
        "|---|---|---|" + "---:|" * len(bands),
    ]
    for base, ps in t["systematic"].items():
        for p in ps:
            for cls, by in t["by_depths"].items():
                v, n = by[base][p], t["depth_counts"][cls][base][p]
                cells = " | ".join("—" if s is None else f"{s:.2g} ({k})" for s, k in zip(v, n))
                lines.append(f"| {base} | {sym[p]} | {cls} | {cells} |")
    lines += [
        "",
        "Leave one lattice out (the table built from the other lattices, applied to this one's fits); "
        "unflagged fits, with the statistical error σ alone and with the total √(σ² + s²):",
        "",
        "| parameter | fits (unflagged) | within 1 σ / 1 total | within 2 σ / 2 total | beyond 3: σ / total |",
        "|---|---:|---:|---:|---:|",
    ]
    for p in ("all", *sym):
        c = cv[p]
        lines.append(f"| {'every parameter' if p == 'all' else sym[p]} | {c['n']} ({c['unflagged']}) | "
                     f"{100 * c['cover1_stat']:.0f} % / {100 * c['cover1_total']:.0f} % | "
                     f"{100 * c['cover2_stat']:.0f} % / {100 * c['cover2_total']:.0f} % | "
                     f"{c['over3_unflagged_stat']} / {c['over3_unflagged_total']} |")  # fmt: skip
    h = cv["honest_fits"]
    lines += ["", f"Flagged: {100 * cv['all']['flagged_share']:.0f} % of the fits; of the {h['n']} honest fits (every "
                  f"parameter within one total error) {100 * h['flagged_share']:.0f} %."]  # fmt: skip
    return "\n".join(lines)


def surface_shift_table(data: dict) -> str:
    """benchmarks/surface_shift.py: bias/sigma at the top row (a), a surface 0.3 d higher for rows bonded in-row
    (b), the chi^2-best surface (c)."""
    s = data["summary"]
    b, c = s["b"], s["c"]
    return "\n".join([
        f"`{data['command']}` ({data['cpu_seconds'] / 60:.0f} min of CPU): bias/σ = (fit − contacts) / error of "
        "noise-free network profiles (the example data's 3 % errors), (a) the surface at the top row's centres, "
        f"(b) {data['skin']:g} d above it for rows with in-row bonds (0 for square45), (c) the χ²-best surface δ "
        "(± its Δχ² = 1 half-width); Δχ²(0): how far χ² at the top row lies above the best.",
        "",
        data["table"].rstrip("\n"),
        "",
        f"Of the {b['over_3_at_a']} |bias/σ| > 3 under (a), (b) brings {b['removed']} within 3σ and (c) {c['removed']} "
        f"(none is pushed beyond); median |bias/σ| {s['median_abs']['a']:.2f} (a), {s['median_abs']['b']:.2f} (b), "
        f"{s['median_abs']['c']:.2f} (c).",
    ])  # fmt: skip


TABLES = {  # block name -> (benchmark JSON, renderer); a JSON not yet written leaves its block as it is
    "first_answer": ("first_answer.json", first_answer_table),
    "performance": ("full.json", performance_table),
    "joint": ("joint_calibration.json", joint_table),
    "consistency": ("consistency.json", consistency_table),
    "design": ("design.json", design_table),
    "posterior": ("posterior.json", posterior_table),
    "posterior_layer": ("posterior_layer.json", posterior_layer_table),
    "sampler_gradient": ("sampler_gradient.json", sampler_gradient_table),
    "questions": ("questions.json", questions_table),
    "memory": ("memory.json", memory_table),
    "components": ("components.json", components_table),
    "contacts": ("contacts.json", contacts_table),
    "lammps_study": ("lammps_study.json", lammps_study_table),
    "discrete_study": ("discrete_study.json", discrete_study_table),
    "discrete_budget": ("discrete_budget.json", discrete_budget_table),
    "surface_shift": ("surface_shift.json", surface_shift_table),
}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if a page is out of date")
    args = ap.parse_args(argv)
    bench = ROOT / "benchmarks"
    paths = [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
    old = {path: path.read_text() for path in paths}
    pages = dict(old)
    for name, (source, table) in TABLES.items():
        if (bench / source).exists():
            render(pages, name, table(json.loads((bench / source).read_text())))
    changed = [path for path in paths if pages[path] != old[path]]
    if args.check:
        return int(bool(changed))
    for path in changed:
        path.write_text(pages[path])
    return 0


if __name__ == "__main__":
    sys.exit(main())
