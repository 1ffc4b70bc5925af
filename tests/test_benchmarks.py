"""The benchmark command runs end to end (smoke sizes; no timing is asserted) and its NumPy baseline is
the same physics as fabricfit."""

import importlib.util
import json
import os
import sys

import numpy as np
import pytest

import fabricfit as ff

sys.path.insert(0, os.path.join(os.path.dirname(__file__), "..", "benchmarks"))


def test_numpy_baseline_is_the_same_closed_form():
    from baselines import numpy_sigma_yy

    x, d = np.linspace(-5, 5, 64), np.linspace(0.5, 4, 4)
    for f in (
        ff.Fabric.incompressible(kb1=0.2, kb3=-0.2),
        ff.Fabric.isotropic(),
        ff.Fabric.with_ratio(0.3, kb1=-0.3, kb3=0.1).rotate(0.4),
    ):
        want = np.asarray(ff.sigma_yy(f, ff.HalfPlane(angle=0.3), x, d))
        np.testing.assert_allclose(
            numpy_sigma_yy(np.asarray(f.to_array()), x, d, angle=0.3), want, rtol=0, atol=1e-13 * np.abs(want).max()
        )


def test_benchmark_smoke_run_writes_every_key(tmp_path):
    import run

    out = tmp_path / "bench.json"
    run.main(["--smoke", "--json", str(out)])
    data = json.loads(out.read_text())
    keys = [
        "forward_speedup_vs_numpy",
        "forward_over_dispatch_floor",
        "forward_batch_speedup_vs_numpy",
        "grad_over_forward",
        "fit_speedup_vs_scipy",
        "compile_seconds_forward",
        "compile_seconds_fit",
        "layer_speedup_vs_fem",
        "fits_per_second_batched",
        "machine",
    ]
    assert all(k in data for k in keys)
    assert all(np.isfinite(data[k]) and data[k] > 0 for k in keys if k != "machine")
    assert data["fit_max_error"] <= 1e-6 and data["scipy_fit_max_error"] <= 1e-6  # equal accuracy, as the ratio assumes
    assert set(data["fits_per_second_by_batch_size"]) == {"16", "64"}
    (row,) = data["fit_tolerance"]
    assert row["rtol"] == 1e-6 and row["max_error_over_sigma"] < 1e-2 and row["mean_steps"] >= 1


def test_readme_tables_are_those_of_the_benchmark_json():
    """The measured tables of the README and docs/*.md are rendered from the benchmark JSON
    (python benchmarks/readme_tables.py): no number copied by hand."""
    import readme_tables

    assert readme_tables.main(["--check"]) == 0


def test_contacts_benchmark_smoke_run(tmp_path):
    """benchmarks/contacts.py at its smallest size writes every timing it reports (none asserted)."""
    import contacts

    out = tmp_path / "contacts.json"
    contacts.main(["--smoke", "--json", str(out)])
    row = json.loads(out.read_text())["rows"][0]
    assert row["contacts"] > 10_000 and all(row[k] >= 0 for k in ("read_s", "box_line_s", "fabric_s"))


def test_components_benchmark_one_case():
    """benchmarks/components.py's measure: the Laplace errors of a noise-free fit of one component, finite."""
    import components

    out = components.errors(components.CASES["halfplane"], "sigma_xx")
    assert out["status"] == "converged" and 0 < out["kb1"] < 0.1 and 0 < out["kb3"] < 0.1


@pytest.mark.skipif(importlib.util.find_spec("lammps") is None, reason="LAMMPS's Python module is not installed")
def test_lammps_study_measures_two_small_packings(tmp_path):
    """benchmarks/lammps_study.py's measurement (no fits) on two small LAMMPS packings (~12 s): with the contacts
    copied one box width to each side, sensors tiling the period carry the load at every depth."""
    import lammps_study

    runs = lammps_study.simulate([1, 2], str(tmp_path), small=True, reuse=False)
    seeds = [lammps_study.read_seed(s, d, info) for s, d, info, _, _ in runs]
    width = seeds[0]["width"]
    x = np.arange(width) - (width - 1) / 2  # box sensors of width 1 tiling the period around the load
    values, errors, balance, integral, fields = lammps_study.measure(seeds, np.array([3.0, 6.0, 12.0]), x)
    assert fields.shape == (2, 3, x.size) and np.all(errors > 0)
    assert np.all(balance < 1e-3), balance  # the force each depth passes is the load (the relaxation's residual)
    np.testing.assert_allclose(integral, 1.0, atol=1e-3)
    assert all(s["stats"]["contacts"] > 600 and 0 <= s["stats"]["at_coulomb_limit_loaded"] <= 1 for s in seeds)


def test_discrete_study_smoke(tmp_path):
    """benchmarks/discrete_study.py --smoke (one 60-row 45 deg square layer; ~1.5 min with a cold compilation cache,
    mostly compiling its layer fit): every key is written, the truth is the contacts' fabric (the lattice's exact
    moments; the bond-anisotropic lattice's too), and the noise-free fit of this thick layer lands within 2 of its
    errors of the contacts' kb1, kb3, r and the unit force, with chi^2 far below dof and no flag expected."""
    import discrete_study

    import fabricfit.validation.network as net

    out = tmp_path / "discrete.json"
    discrete_study.main(["--smoke", "--json", str(out)])
    data = json.loads(out.read_text())
    for key in ("command", "noise", "depth_sets", "summary", "noisy_confirmation", "records", "cpu_seconds"):
        assert key in data, key
    assert set(data["summary"]["overall"]) == set(discrete_study.PARAMS)
    assert {"base", "lattice", "depth_set", "h_over_grain", "base_rotation"} <= set(data["summary"]["by"])
    (square,) = data["records"]
    np.testing.assert_allclose([square["truth"][k] for k in ("kb1", "kb3", "r")], [0.0, -0.25, 0.2], atol=1e-9)
    f = square["fits"]["spread"]
    assert all(set(f["params"][p]) == {"fit", "error", "truth", "bias_over_sigma"} for p in discrete_study.PARAMS)
    for p in discrete_study.PARAMS:
        assert abs(f["params"][p]["bias_over_sigma"]) < 2, (p, f["params"][p])
    assert f["chi2"] < 0.05 * f["dof"] and f["dof"] > 100 and f["consistent"]
    assert f["flag_power_chi2"] < 0.1 and f["flag_power_consistency"] < 0.5
    (row,) = data["noisy_confirmation"]
    assert len(row["noisy"]["kb1"]) == row["seeds"] == 2
    fab = net.fabric(net.layer(discrete_study.lattice_of("aniso", 0.3), 30.0, 12.0))  # in-row bonds 2.5x stiffer
    np.testing.assert_allclose(
        [fab.kb1 / fab.kb0, fab.kb3 / fab.kb0, fab.k0 / (fab.k0 + fab.kb0)], [1 / 3, 1 / 12, 0.3]
    )
