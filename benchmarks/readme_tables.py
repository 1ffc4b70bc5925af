"""Regenerate the README's measured tables from the benchmark JSON (no hand-copied numbers).

Run: python benchmarks/readme_tables.py [--check]
  Rewrites the block between ``<!-- first_answer:begin -->`` and ``<!-- first_answer:end -->`` in
  README.md from benchmarks/first_answer.json; ``--check`` exits 1 if the README is out of date.
"""

from __future__ import annotations

import argparse
import json
import pathlib
import sys

ROOT = pathlib.Path(__file__).resolve().parents[1]
BEGIN, END = "<!-- first_answer:begin -->", "<!-- first_answer:end -->"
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
    ("fit_seconds_layer_compiled", "the repeated, compiled fit", None),
    ("fit_first_solve_seconds_layer", "that first fit's solve, compile included (`FitResult.seconds`)", None),
    ("fit_first_analysis_seconds_layer", "that first fit's analysis, compile included", None),
    ("fit_steps_layer", "that fit's LM iterations (the best of 4 vmapped starts)", None),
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


def render(readme: str, table: str) -> str:
    i, j = readme.index(BEGIN) + len(BEGIN), readme.index(END)
    return readme[:i] + "\n" + table + "\n" + readme[j:]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--check", action="store_true", help="exit 1 if README.md is out of date")
    args = ap.parse_args(argv)
    data = json.loads((ROOT / "benchmarks" / "first_answer.json").read_text())
    path = ROOT / "README.md"
    old = path.read_text()
    new = render(old, first_answer_table(data))
    if args.check:
        return int(new != old)
    path.write_text(new)
    return 0


if __name__ == "__main__":
    sys.exit(main())
