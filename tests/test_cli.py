import os
import subprocess
import sys

import pytest

from fabricfit.cli import main


def test_help_for_every_subcommand(capsys):
    for argv in (["--help"], ["figure1", "--help"], ["profiles", "--help"], ["fabric", "--help"], ["sample", "--help"]):
        with pytest.raises(SystemExit) as exc:
            main(argv)
        assert exc.value.code == 0
    assert "Fig. 1" in capsys.readouterr().out


def test_version_and_the_package_files(capsys):
    """``fabricfit --version`` is the package's version, which the installed metadata reports too; the license the
    metadata names is the LICENSE file's, and py.typed ships in the package."""
    import importlib.metadata
    import importlib.resources
    import pathlib

    import fabricfit

    with pytest.raises(SystemExit) as exc:
        main(["--version"])
    assert exc.value.code == 0 and capsys.readouterr().out.strip() == f"fabricfit {fabricfit.__version__}"
    assert importlib.metadata.version("fabricfit") == fabricfit.__version__
    root = pathlib.Path(__file__).resolve().parents[1]
    assert (root / "LICENSE").read_text().startswith("MIT License")
    assert "MIT" in (importlib.metadata.metadata("fabricfit").get("License") or "")
    assert importlib.resources.files("fabricfit").joinpath("py.typed").is_file()
    cff = (root / "CITATION.cff").read_text()
    assert f"version: {fabricfit.__version__}" in cff and "Stress Propagation in Two Dimensional" in cff
    assert "## [Unreleased]" in (root / "CHANGELOG.md").read_text()


def test_an_output_that_is_not_a_regular_file_is_refused_and_left_alone(tmp_path):
    """An atomic write replaces the name it writes: a pipe, a device or a link in its place is refused (one line,
    exit 2) and left as it was (as root, --out /dev/null once replaced /dev/null)."""
    import os

    fifo, target, link = tmp_path / "fifo", tmp_path / "t.json", tmp_path / "link.json"
    os.mkfifo(fifo)
    target.write_text("keep")
    link.symlink_to(target)
    for out in (fifo, link):
        res = subprocess.run([sys.executable, "-m", "fabricfit", "fit", "--out", str(out)], capture_output=True,
                             text=True)  # fmt: skip
        assert res.returncode == 2 and "exists and is not a regular file" in res.stderr, res.stderr
        assert len(res.stderr.strip().splitlines()) == 1
    assert fifo.is_fifo() and link.is_symlink() and target.read_text() == "keep"


def test_console_script_is_installed():
    out = subprocess.run([sys.executable, "-m", "fabricfit.cli", "--help"], capture_output=True, text=True, check=True)
    assert "figure1" in out.stdout


def test_figure1_writes_a_png(tmp_path):
    out = tmp_path / "fig1.png"
    assert main(["figure1", "--out", str(out)]) == 0
    with open(out, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"
    assert os.listdir(tmp_path) == ["fig1.png"]  # no temporary file left behind


def test_figure1_bad_output_exits_2_and_writes_nothing(tmp_path, capsys):
    assert main(["figure1", "--out", str(tmp_path / "missing" / "f.png")]) == 2
    assert main(["figure1", "--out", str(tmp_path / "f.jpgx")]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 2 and all(line.startswith("fabricfit figure1: error:") for line in err)
    assert os.listdir(tmp_path) == []


def _halfplane_files(tmp_path, angles=(0.0, 0.3)):
    import numpy as np

    import fabricfit as ff

    truth = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    x, d = np.linspace(-6, 6, 31), np.array([1.0, 2.0])
    paths = []
    for i, a in enumerate(angles):
        sc = ff.HalfPlane(angle=a)
        y = np.asarray(ff.sigma_yy(truth, sc, x, d))
        err = 0.02 * np.abs(y) + 1e-3
        y = y + err * np.random.default_rng(i).normal(size=y.shape)
        p = tmp_path / f"run{i}.csv"
        ff.Profiles.from_arrays(d, x, y, err, scene=sc, name=f"run{i}").to_csv(p)
        paths.append(str(p))
    return paths


def test_several_files_are_fitted_jointly(tmp_path, capsys):
    import json

    a, b = _halfplane_files(tmp_path)
    out = tmp_path / "r.json"
    assert main(["fit", a, b, "--family", "incompressible-orthotropic", "--starts", "1", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert [d["label"] for d in r["datasets"]] == ["run0", "run1"] and "force_scale[run1]" in r["names"]
    assert main(["fit", a, b, "--family", "incompressible-orthotropic", "--starts", "1", "--share", "force_scale"]) == 0
    assert "force_scale[run0]" not in capsys.readouterr().out.split("[[Variables]]")[-1]


def test_a_file_given_twice_or_without_scene_exits_2_and_writes_nothing(tmp_path, capsys):
    a, b = _halfplane_files(tmp_path)
    out = tmp_path / "r.json"
    assert main(["fit", a, a, "--out", str(out)]) == 2
    assert "given twice" in capsys.readouterr().err and not out.exists()
    os.remove(b[:-4] + ".json")
    assert main(["fit", a, b, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert "run1.csv" in err and not out.exists()


def test_sample_writes_the_posterior_and_a_corner_plot(tmp_path, capsys):
    import json

    (a,) = _halfplane_files(tmp_path, angles=(0.0,))
    os.remove(a[:-4] + ".json")  # a CSV without its sidecar: the scene from the flags, as for fit
    out, plot = tmp_path / "post.json", tmp_path / "corner.png"
    argv = ["sample", a, "--scene", "halfplane", "--family", "incompressible-orthotropic", "--free", "kb1,kb3",
            "--draws", "100", "--chains", "2", "--warmup", "100"]  # fmt: skip
    assert main(argv + ["--chain-method", "vectorized", "--out", str(out), "--plot", str(plot)]) == 0
    text = capsys.readouterr().out
    assert "[[Posterior]]" in text and f"wrote {out}" in text
    post = json.loads(out.read_text())
    assert post["settings"]["chains"] == 2 and len(post["draws"]["kb1"][0]) == 100
    assert post["settings"]["chain_method"] == "vectorized"
    with open(plot, "rb") as fh:
        assert fh.read(8) == b"\x89PNG\r\n\x1a\n"


def test_sample_bad_input_exits_2_and_writes_nothing(tmp_path, capsys):
    (a,) = _halfplane_files(tmp_path, angles=(0.0,))
    before = sorted(os.listdir(tmp_path))
    out = tmp_path / "post.json"
    with pytest.raises(SystemExit) as stop:  # --family's choices: argparse's one line, exit status 2
        main(["sample", a, "--family", "cubic", "--out", str(out)])
    assert stop.value.code == 2
    assert main(["sample", a, "--draws", "0", "--out", str(out)]) == 2
    ridge_without_r = ["--family", "incompressible-orthotropic", "--coordinates", "ridge"]
    assert main(["sample", a, *ridge_without_r, "--out", str(out)]) == 2
    assert main(["sample", a, "--family", "orthotropic", "--free", "kb1,kb3", "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 4 and all(line.startswith("fabricfit sample: error:") for line in err)
    assert "needs kb3 and r free" in err[2] and "r is neither --free nor fixed" in err[3]
    assert sorted(os.listdir(tmp_path)) == before


def test_joint_example_determines_what_neither_dataset_does_alone(tmp_path, capsys):
    """The bundled pair (one packing, one load cell): on a frictionless base the data leave the kb3-r
    combination undetermined (a traction-only problem by mirror symmetry); the deep no-slip layer alone pins
    them to no better than the admissible range (its base signal is confounded with the force scale and the
    other two combinations); jointly they are determined, within their errors of the packing's contacts."""
    import json

    import numpy as np

    import fabricfit as ff
    from fabricfit.cli import JOINT_EXAMPLE
    from fabricfit.fabric import family

    frictionless, deep = (ff.load_example(n) for n in JOINT_EXAMPLE)
    assert frictionless.scene.base == "frictionless" and deep.scene.base == "no-slip"
    truth = family("orthotropic").values_of(deep.fabric)
    assert truth == pytest.approx(family("orthotropic").values_of(frictionless.fabric), abs=1e-12)  # one packing
    with pytest.warns(ff.IdentifiabilityWarning, match="not determined"):
        alone = ff.fit(frictionless, "orthotropic", n_starts=1)
    assert np.isinf(alone.errors["kb3"]) and np.isinf(alone.errors["r"])
    with pytest.warns(ff.IdentifiabilityWarning, match="poorly determined"):
        alone = ff.fit(deep, "orthotropic", n_starts=1)
    assert alone.errors["r"] > 1 / np.sqrt(12) and alone.errors["kb3"] > 0.5 / np.sqrt(12)  # > a uniform prior's sd
    out = tmp_path / "joint.json"
    assert main(["fit", "--joint-example", "--starts", "1", "--out", str(out)]) == 0
    r = json.loads(out.read_text())
    assert [d["label"] for d in r["datasets"]] == list(JOINT_EXAMPLE) and "force_scale" in r["names"]  # shared
    for k in ("kb3", "r"):
        assert r["errors"][k] < alone.errors[k] / 3
        assert abs(r["values"][k] - truth[k]) < 2 * r["errors"][k]


def test_replaced_scene_note_from_the_sidecar_as_read(tmp_path, capsys):
    """--scene's note takes the sidecar the dataset was read with (not a second reading of the file); a sidecar
    without a scene object gives no note."""
    import fabricfit as ff
    from fabricfit.cli.commands import note_replaced_scene

    side = {"scene": {"type": "halfplane", "force": 1.0, "angle": 0.2, "sensor_width": 1.0, "load_width": "x"}}
    note_replaced_scene(tmp_path / "d.csv", side, ff.HalfPlane())  # no d.json on disk: the dict is what counts
    out = capsys.readouterr().out
    assert "note: --scene replaces d.json's scene, whose angle 0.2, sensor_width 1 this fit" in out, out
    for side in (None, {}, {"scene": "layer"}):
        note_replaced_scene(tmp_path / "d.csv", side, ff.HalfPlane())
    assert capsys.readouterr().out == ""
    disk = {"scene": {"type": "layer", "sensor_width": 0.5, "sensor_kernel": "disk"}}  # --sensor-kernel left out
    note_replaced_scene(tmp_path / "d.csv", disk, ff.Layer(thickness=8.0, sensor_width=0.5))
    assert "whose sensor_kernel disk this fit does not use" in capsys.readouterr().out
    note_replaced_scene(tmp_path / "d.csv", disk, ff.Layer(thickness=8.0, sensor_width=0.5, sensor_kernel="disk"))
    assert capsys.readouterr().out == ""


def test_a_point_width_in_the_words_of_where_it_was_given(tmp_path, capsys):
    """A sensor width of 0 from the flags: leave the flag out; from a sidecar: JSON's null or no key."""
    import json

    (path,) = _halfplane_files(tmp_path, angles=(0.0,))
    assert main(["fit", path, "--scene", "halfplane", "--sensor-width", "0"]) == 2
    err = capsys.readouterr().err
    assert "sensor_width must be > 0 (leave the flag out for a point)" in err and "null" not in err
    side = tmp_path / "run0.json"
    d = json.loads(side.read_text())
    d["scene"]["sensor_width"] = 0.0
    side.write_text(json.dumps(d))
    assert main(["fit", path]) == 2
    err = capsys.readouterr().err
    assert "scene: sensor_width must be > 0 (use null, or omit the key, for a point)" in err and "flag" not in err


@pytest.mark.parametrize(
    "flags, message",
    [
        (
            ["--format", "mercury", "--pair-tolerance", "nan"],
            "--pair-tolerance: expected a finite number >= 0, got nan",
        ),
        (["--format", "pegs", "--pair-tolerance", "-1"], "--pair-tolerance: expected a finite number >= 0, got -1"),
        (["--format", "pegs", "--frame", "x"], "--frame: expected an integer frame with --format pegs, got 'x'"),
        (["--format", "mercury", "--time", "nan"], "--time: expected a finite time with --format mercury, got 'nan'"),
        (["--format", "pegs", "--reference", "REF", "--reference-frame=1.5"], "--reference-frame: expected an integer"),
        (["--frame", "2"], "--frame goes with --format lammps, mercury or pegs"),
    ],
)
def test_grain_flags_are_named_as_typed(tmp_path, capsys, flags, message):
    files = [tmp_path / name for name in ("grains.txt", "contacts.txt", "ref.txt")]
    for f in files:
        f.write_text("")
    flags = [str(files[2]) if f == "REF" else f for f in flags]
    code = main(["profiles", str(files[0]), str(files[1]), "--load-grain", "1", "--depths", "1", *flags])
    err = capsys.readouterr().err.strip().splitlines()
    assert code == 2 and len(err) == 1 and message in err[0] and "--timestep" not in err[0], err
