"""The newcomer's traps (issue 29, section 5): one default family, errors in the command line's words, the
report's units, margin, imposed constraint and its words on data without uncertainties, help and the docs' text."""

import json
import pathlib
import re
import shlex

import numpy as np
import pytest

import fabricfit as ff
from fabricfit import cli

ROOT = pathlib.Path(__file__).resolve().parents[1]
README = (ROOT / "README.md").read_text()
DOCS = "\n".join(
    p.read_text() for p in [ROOT / "README.md", *sorted((ROOT / "docs").glob("*.md"))]
)  # README + the site
STARTED = (ROOT / "docs" / "getting-started.md").read_text()
X = np.linspace(-3, 3, 13)
DEPTHS = np.array([1.0, 2.0, 3.0])
TRUTH = ff.Fabric.incompressible(kb1=0.15, kb3=-0.1)


def _halfplane(err=0.01, noise=0.002):
    s = np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), X, DEPTHS))
    s = s + noise * np.random.default_rng(0).standard_normal(s.shape)
    return ff.Profiles.from_arrays(DEPTHS, X, s, err, scene=ff.HalfPlane(), units={"length": "mm", "force": "N"})


def _cli(args, capsys):
    code = cli.main(args)
    cap = capsys.readouterr()
    return code, cap.err.strip(), cap.out


def test_the_command_line_and_fit_choose_the_same_default_family(tmp_path, capsys):
    data = _halfplane()
    path, _ = data.to_csv(tmp_path / "d.csv")
    code, _, out = _cli(["fit", str(path), "--starts", "1", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 0
    via_cli = json.loads((tmp_path / "r.json").read_text())["family"]
    assert via_cli == ff.fit(data, n_starts=1).family == ff.inverse.api.default_family(data)
    layer = ff.load_example("square45_r0.1")
    assert ff.inverse.api.default_family(layer) == "orthotropic" != via_cli
    help_text = " ".join(cli.commands.family_help().split())
    for kind, cls in ff.scenes.SCENES.items():
        assert f"{cls.default_family} for a {kind}" in help_text
    assert "One rule chooses the default family in `ff.fit`" in DOCS


def test_command_line_errors_name_flags_the_path_as_given_and_null(tmp_path, capsys):
    sub = tmp_path / "sub"
    sub.mkdir()
    _halfplane().to_csv(sub / "d.csv")
    (sub / "d.json").unlink()
    given = str(sub / "." / "d.csv")  # as typed: the "./" stays in the message
    code, err, _ = _cli(["fit", given, "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and given in err and "--scene halfplane" in err and "scene=" not in err
    side = {"scene": {"type": "halfplane", "thickness": 40.0, "base": "no-slip"}}
    (sub / "d.json").write_text(json.dumps(side))
    code, err, _ = _cli(["fit", given, "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and "use type 'layer'" in err and "drop thickness and base" in err
    (sub / "d.json").write_text(json.dumps({"name": None, "scene": {"type": "halfplane"}}))
    code, err, _ = _cli(["fit", given, "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and "got null" in err and "None" not in err
    (sub / "d.json").write_text(json.dumps({"scene": {"type": "halfplane", "force": None}}))
    code, err, _ = _cli(["fit", given, "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and "got null" in err and "None" not in err
    assert not (tmp_path / "r.json").exists()


def test_the_readmes_free_example_runs_as_written(tmp_path, capsys):
    found = re.search(r"`(fabricfit fit --free [^`]*)`", DOCS)
    assert found, "the documentation's --free example"
    argv = shlex.split(found.group(1))[1:]
    code, err, out = _cli([*argv, "--starts", "1", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 0, err
    assert json.loads((tmp_path / "r.json").read_text())["names"][:2] == ["kb1", "kb3"]


def test_the_report_carries_units_the_margins_meaning_and_the_imposed_constraint():
    text = ff.fit(_halfplane(), n_starts=1).report()
    assert "units              = length: mm; force: N" in text
    assert "admissibility margin" in text and "distance to the admissible boundary" in text
    assert "kappa = 2 kappa-bar" in text and "imposed by the family" in text
    assert "reduced chi-square" in text and "residuals' scatter" not in text
    free_r = ff.fit(_halfplane(), "orthotropic", fixed={"r": 0.3}, n_starts=1).report()
    assert "imposed by the family" not in free_r


def test_without_uncertainties_the_report_says_chi2_tests_nothing():
    data = _halfplane()
    bare = ff.Profiles.from_arrays(data.depth, data.x, data.sigma_yy, None, scene=ff.HalfPlane())
    r = ff.fit(bare, n_starts=1)
    assert not r.errors_given and ff.FitResult.from_json(r.to_json()).errors_given is False
    text = r.report()
    assert "residuals' scatter" in text and "chi^2 tests nothing here" in text
    assert "reduced chi-square" not in text


def test_sample_help_says_what_auto_does(capsys):
    with pytest.raises(SystemExit):
        cli.main(["sample", "--help"])
    text = " ".join(capsys.readouterr().out.split())
    for method in ff.inverse.chains.CHAIN_METHODS:
        assert method in text
    assert "parallel on a CPU with several cores, sequential on one, vectorized on an accelerator" in text


def test_readme_names_no_machine_path_and_counts_the_bundled_examples():
    block = STARTED[STARTED.index("## The main job") :]
    block = block[: block.index("```", block.index("```text") + 3)]
    assert "data: bundled example square45_r0.1" in block and "/work/" not in block and "/home/" not in block
    words = {3: "three", 4: "four", 5: "five", 6: "six", 7: "seven"}
    names = ff.io.example_names()
    assert f"{words[len(names)]} virtual experiments" in DOCS
    assert all(f"`{n}`" in DOCS for n in names)


def test_printed_data_line_for_the_bundled_example_has_no_path(tmp_path, capsys):
    code, _, out = _cli(["fit", "--starts", "1", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 0 and out.splitlines()[0].startswith("data: bundled example square45_r0.1 (")


def test_the_figure_carries_the_sidecars_units_and_the_reports_names():
    import matplotlib

    matplotlib.use("Agg")
    from fabricfit import plot

    data = _halfplane()
    result = ff.fit(data, n_starts=1, consistency=False)
    fig = plot.fit_figure(data, result)
    profile, residuals, domain = fig.axes[:3]
    assert profile.get_xlabel() == "x (mm)" and "(N / mm)" in profile.get_ylabel()
    assert residuals.get_xlabel() == "x (mm)"
    assert domain.get_xlabel().startswith("kb1 =") and domain.get_ylabel().startswith("4 kb3 =")
    assert all(n in result.report() for n in ("kb1", "kb3"))  # the names the domain's axes use
    assert plot.unit_labels({}) == ("", "") and plot.unit_labels({"length": "mm", "stress": "kPa"}) == (
        " (mm)",
        " (kPa)",
    )
    matplotlib.pyplot.close(fig)


def test_a_joint_report_without_uncertainties_prints_no_reduced_chi_square_per_dataset():
    data = _halfplane()
    bare = [ff.Profiles.from_arrays(data.depth, data.x, data.sigma_yy * k, None, scene=ff.HalfPlane(), name=n)
            for k, n in ((1.0, "a"), (1.1, "b"))]  # fmt: skip
    text = ff.fit(bare, n_starts=1, consistency=False).report()
    rows = [line for line in text.splitlines() if line.strip().startswith("dataset ")]
    assert len(rows) == 2 and all("residual sum of squares" in r and "reduced" not in r for r in rows)
    assert "reduced chi-square" not in text


def test_a_misspelled_sidecar_field_warns_and_a_semicolon_csv_says_what_to_do(tmp_path):
    rows = "1,0,1\n1,1,1\n1,2,1\n"
    (tmp_path / "b.csv").write_text("depth,x,sigma_yy\n" + rows)
    (tmp_path / "b.json").write_text(json.dumps({"scene": {"type": "halfplane"}, "fabirc": None, "notes": "kept"}))
    with pytest.warns(UserWarning, match=r"key 'fabirc' is not one fabricfit reads \(did you mean 'fabric'\?\)"):
        data = ff.Profiles.from_csv(tmp_path / "b.csv")
    assert data.meta == {"fabirc": None, "notes": "kept"}  # an unrelated key passes without a word
    (tmp_path / "c.csv").write_text("depth;x;sigma_yy\n" + rows.replace(",", ";"))
    with pytest.raises(ValueError, match="separate the values with commas, and write decimals with a point"):
        ff.Profiles.from_csv(tmp_path / "c.csv", scene=ff.HalfPlane())
    (tmp_path / "d.csv").write_text("Depth,x,sigma_yy\n" + rows)
    with pytest.raises(ValueError, match="the names are exact, lower case, without units"):
        ff.Profiles.from_csv(tmp_path / "d.csv", scene=ff.HalfPlane())


def test_a_result_reads_back_from_its_file_and_the_known_moments_heading(tmp_path, capsys):
    data = _halfplane()
    path, _ = data.replace(fabric=TRUTH).to_csv(tmp_path / "d.csv")
    code, err, out = _cli(["fit", str(path), "--starts", "1", "--out", str(tmp_path / "r.json")], capsys)
    assert code == 0, err
    assert "[[Against the known moments (the sidecar's fabric)]]" in out and "fixed by the family or held" in out
    back = ff.FitResult.from_json(tmp_path / "r.json")
    assert (
        back
        == ff.FitResult.from_json(str(tmp_path / "r.json"))
        == ff.FitResult.from_json((tmp_path / "r.json").read_text())
    )
    with pytest.raises(ValueError, match="neither JSON text nor a file"):
        ff.FitResult.from_json(str(tmp_path / "missing.json"))
