"""Bad or extreme inputs (issue 15's table): each a one-line error naming the problem, exit 2 from the
command line, and no file left behind. The row numbers are the issue's."""

import json
import os
import stat

import numpy as np
import pytest

import fabricfit as ff
from fabricfit import cli
from fabricfit.io import atomic_path

X = np.linspace(-3, 3, 13)
DEPTHS = np.array([1.0, 2.0])
TRUTH = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)


def _dataset(tmp_path, scene=None, fabric=None, sigma=None, rows=None):
    scene = ff.HalfPlane() if scene is None else scene
    s = np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), X, DEPTHS)) if sigma is None else sigma
    data = ff.Profiles.from_arrays(DEPTHS, X, s, 0.01, scene=scene)
    path, side = data.to_csv(tmp_path / "d.csv")
    if fabric is not None or rows is not None:
        d = json.loads(side.read_text())
        if fabric is not None:
            d["fabric"] = fabric
        side.write_text(json.dumps(d))
    if rows is not None:
        path.write_text(path.read_text() + "".join(f"{r}\n" for r in rows))
    return path


def _cli(args, capsys):
    code = cli.main(args)
    err = capsys.readouterr().err.strip().splitlines()
    return code, err


def test_row1_out_is_a_folder_nothing_is_written(tmp_path, capsys):
    (tmp_path / "res").mkdir()
    code, err = _cli(["fit", "--out", str(tmp_path / "res"), "--plot", str(tmp_path / "fit.png")], capsys)
    assert code == 2 and len(err) == 1 and "is a folder, not a file" in err[0]
    assert not (tmp_path / "fit.png").exists()


def test_row2_the_same_output_twice_is_refused(tmp_path, capsys):
    same = str(tmp_path / "same.png")
    code, err = _cli(["fit", "--out", same, "--plot", same], capsys)
    assert code == 2 and len(err) == 1 and "the same file is named twice" in err[0]
    assert os.listdir(tmp_path) == []


def test_row15_an_unwritable_destination_is_named_before_the_fit(capsys):
    code, err = _cli(["fit", "--out", "/proc/result.json"], capsys)
    assert code == 2 and len(err) == 1 and err[0].startswith("fabricfit fit: error: /proc/result.json: cannot write")


def test_row16_files_honour_the_umask(tmp_path):
    old = os.umask(0o022)
    try:
        with atomic_path(tmp_path / "a.json") as tmp:
            open(tmp, "w").write("{}")
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(tmp_path / "a.json").st_mode) == 0o644
    assert os.listdir(tmp_path) == ["a.json"]  # no temporary file left


@pytest.mark.parametrize(
    "fabric, match",
    [
        ({"k0": 0.0, "k1": 0.0, "k2": 0.0, "kb0": 0.0, "kb1": 0.0, "kb2": 0.0, "kb3": 0.0, "kb4": 0.0}, "unstable"),
        ({"k0": 2.0, "k1": 0.0, "k2": 0.0, "kb0": 1.0, "kb1": 2.0, "kb2": 0.0, "kb3": 0.0, "kb4": 0.0}, "inadmissible"),
    ],
    ids=["row10 kb0 = 0", "row11 kb1 = 2"],
)
def test_rows10_11_reference_moments_are_checked_when_the_file_is_read(tmp_path, capsys, fabric, match):
    path = _dataset(tmp_path, fabric=fabric)
    with pytest.raises(ValueError, match=rf"^d\.json: fabric: {match}"):
        ff.Profiles.from_csv(path)
    code, err = _cli(["fit", str(path), "--out", str(tmp_path / "r.json")], capsys)
    assert code == 2 and len(err) == 1 and match in err[0] and not (tmp_path / "r.json").exists()


def test_row12_a_zero_width_flag_is_refused_before_the_fit(tmp_path, capsys):
    path = _dataset(tmp_path)
    code, err = _cli(["fit", str(path), "--scene", "halfplane", "--sensor-width", "0"], capsys)
    assert code == 2 and len(err) == 1 and "sensor_width must be > 0" in err[0]
    assert "[[Fit]]" not in capsys.readouterr().out


def test_row14_result_json_is_standard_json_and_round_trips():
    s = np.asarray(ff.sigma_yy(TRUTH, ff.HalfPlane(), X, DEPTHS))
    data = ff.Profiles.from_arrays(DEPTHS, X, s * (1 + 0.01 * np.cos(7 * X)), 0.01, scene=ff.HalfPlane())
    with pytest.warns(ff.IdentifiabilityWarning):
        r = ff.fit(data, "orthotropic", n_starts=1)
    assert not np.isfinite(r.errors["r"])  # half-plane data do not determine kb3 and r apart
    text = r.to_json()

    def refuse(token):
        raise ValueError(f"non-standard JSON token {token}")

    json.loads(text, parse_constant=refuse)
    back = ff.FitResult.from_json(text)
    assert back.errors["r"] == np.inf and back.values == r.values and back.family == r.family


def test_row20_fit_of_a_path_names_what_it_needs():
    with pytest.raises(TypeError, match=r"must be a fabricfit.Profiles \(read a file with fabricfit.Profiles.from_csv"):
        ff.fit("data.csv")


@pytest.mark.parametrize("force", [0.0, -1.0])
def test_rows13_21_the_force_must_push_into_the_packing(tmp_path, force):
    with pytest.raises(ValueError, match=r"scene\.force must be > 0"):
        ff.sigma_yy(TRUTH, ff.HalfPlane(force=force), X, DEPTHS)
    path = _dataset(tmp_path)
    d = json.loads(path.with_suffix(".json").read_text())
    d["scene"]["force"] = force
    path.with_suffix(".json").write_text(json.dumps(d))
    with pytest.raises(ValueError, match=r"^d\.json: scene: force must be > 0"):
        ff.Profiles.from_csv(path)


def test_row9_data_without_signal_are_refused():
    data = ff.Profiles.from_arrays(DEPTHS, X, np.zeros((2, X.size)), 0.01, scene=ff.HalfPlane())
    with pytest.raises(ValueError, match=r"every sigma_yy is 0: the data carry no signal"):
        ff.fit(data)


def test_row5_the_load_point_itself_is_refused_with_its_line(tmp_path):
    path = _dataset(tmp_path, rows=["0.0,0.5,0.1,0.01", "0.0,0.0,1.0,0.01", "0.0,-0.5,0.1,0.01"])
    with pytest.raises(ValueError, match=r"^d\.csv:\d+: the point depth=0, x=0 is the point force itself"):
        ff.Profiles.from_csv(path)
    # with a load footprint the surface point is a finite stress, and allowed
    ff.Profiles.from_arrays(
        [0.0, 0.0, 0.0], [-0.5, 0.0, 0.5], [0.1, 1.0, 0.1], 0.01, scene=ff.HalfPlane(load_width=0.2)
    )


def test_row3_ctrl_c_stops_the_fit_promptly_with_one_line_and_no_file(tmp_path):
    import signal
    import subprocess
    import sys
    import time

    # the child logs its compilations: the signal is sent when the layer fit's program starts compiling (>= 10 s on
    # any machine, a cold cache), not after a fixed sleep (the cold main job takes ~20 s: a race on a quiet machine)
    code = (
        "import sys, jax; jax.config.update('jax_log_compiles', True); "
        "from fabricfit.cli import main; sys.exit(main(sys.argv[1:]))"
    )
    args = ["fit", "--out", "r.json", "--plot", "f.png"]
    env = {k: v for k, v in os.environ.items() if k != "JAX_COMPILATION_CACHE_DIR"}
    env["FABRICFIT_CACHE"] = "off"  # a cold compilation: the signal lands inside it
    p = subprocess.Popen([sys.executable, "-c", code, *args], cwd=tmp_path, stderr=subprocess.PIPE, text=True, env=env)
    seen = []
    for line in p.stderr:  # up to the fit program's compilation
        seen.append(line)
        if line.startswith("Compiling") and "moment_response" in line:
            break
    assert p.poll() is None, "".join(seen)
    t = time.perf_counter()
    p.send_signal(signal.SIGINT)
    err = p.communicate(timeout=120)[1]
    assert time.perf_counter() - t < 5.0  # prompt, not after the compilation
    own = [x for x in err.strip().splitlines() if not x.startswith(("Compiling", "Finished", "Persistent", "Not "))]
    assert p.returncode == 130 and own == ["fabricfit: interrupted (Ctrl-C): nothing written"], err[-2000:]
    assert os.listdir(tmp_path) == []


def test_row4_rtol_refuses_a_resolution_beyond_the_cap():
    with pytest.raises(ValueError, match=r"positions reach 2.5e\+05 layer thicknesses: rtol=1e-08 would need n_k"):
        ff.spectral_resolution(TRUTH, ff.Layer(thickness=4.0), np.array([-1e6, 0.0, 1e6]), np.array([1.0]), 1e-8)


def test_row22_a_long_rtol_sweep_compiles_once_and_does_not_grow_memory_maps():
    scene, x, d = ff.Layer(thickness=1.0), np.linspace(-2, 2, 40), np.array([0.3, 0.7])
    fabrics = [ff.Fabric.incompressible(kb1=0.3 * np.sin(i), kb3=-0.1 + 0.05 * np.cos(i)) for i in range(300)]
    n_k = {ff.spectral_resolution(f, scene, x, d, 1e-8)[0] for f in fabrics}
    for f in fabrics[:5]:  # one call per node bucket, warm
        ff.sigma_yy(f, scene, x, d, rtol=1e-8)
    for k in n_k:
        ff.sigma_yy(
            next(f for f in fabrics if ff.spectral_resolution(f, scene, x, d, 1e-8)[0] == k), scene, x, d, rtol=1e-8
        )
    maps = lambda: sum(1 for _ in open("/proc/self/maps"))  # noqa: E731
    before = maps()
    for f in fabrics:
        assert np.all(np.isfinite(np.asarray(ff.sigma_yy(f, scene, x, d, rtol=1e-8))))
    assert maps() - before < 50, (before, maps())


@pytest.mark.parametrize("method", ["closed", "orthotropic"])
@pytest.mark.parametrize("y", [1e-300, 1e-160, 1e160])
def test_row17_extreme_depths_give_the_self_similar_value(method, y):
    """A point-load half-plane field has degree -1: sigma(x, y) = sigma(x/y, 1)/y, which is representable
    at y = 1e-300 (~1e300) and 1e160 (~1e-160) although x^2 + y^2 is not (it gave -inf and 0)."""
    f = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
    u = np.array([0.0, 1.0, -3.0, 40.0])
    got = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), u * y, np.array([y]), method=method))
    unit = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), u, np.array([1.0]), method=method)) / y
    assert np.all(np.isfinite(got)) and np.all(got > 0)
    np.testing.assert_allclose(got, unit, rtol=1e-12)  # the complex form cancels ~1e-13 far out (x = 40 y)


@pytest.mark.parametrize(
    "make",
    [
        lambda: ff.Fabric.incompressible(kb1=np.nan),
        lambda: ff.Fabric.incompressible(kb1=2),
        lambda: ff.Fabric.with_ratio(0.5, kb1=2),
        lambda: ff.Fabric.isotropic(kb0=np.nan),
        lambda: ff.stiffness(ff.Fabric.incompressible(kb1=2, check=False)),
        lambda: ff.stiffness(ff.Fabric(*([np.nan] * 8))),
    ],
    ids=["incompressible kb1=nan", "incompressible kb1=2", "with_ratio kb1=2", "isotropic nan", "stiffness", "nan M"],
)
def test_row18_eager_constructors_and_stiffness_refuse_nan_or_inadmissible_moments(make):
    with pytest.raises(ValueError, match=r"^[A-Za-z_.]+: (moments must be finite|inadmissible moments)"):
        make()


def test_row18_unchecked_fabrics_and_traced_calls_keep_the_nan_policy():
    import jax

    grid = ff.Fabric.incompressible(kb1=np.array([0.0, 2.0]), check=False)  # grids over the inadmissible region
    assert np.asarray(ff.is_admissible(grid)).tolist() == [True, False]
    M = np.asarray(jax.jit(lambda kb1: ff.stiffness(ff.Fabric.incompressible(kb1=kb1)))(2.0))  # no raise traced
    assert np.min(np.linalg.eigvalsh(M)) < 0  # what the formula gives: an indefinite M
    assert np.isnan(np.asarray(jax.jit(lambda v: ff.stiffness(ff.Fabric.incompressible(kb1=v)))(np.nan))).any()
    good = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)  # a concrete fabric captured by a jitted function
    np.testing.assert_allclose(jax.jit(lambda c: c * ff.stiffness(good))(1.0), ff.stiffness(good), rtol=1e-15)
    columnar32 = jax.tree.map(lambda v: np.asarray(v, np.float32), ff.Fabric.lattice([np.pi / 2]))
    assert np.all(np.isfinite(np.asarray(ff.stiffness(columnar32))))  # on the boundary to float32 rounding
