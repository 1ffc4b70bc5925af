"""fabricfit.io: reading, writing and validating measured sigma_yy depth profiles."""

import importlib.resources
import json
import math
import os
import textwrap

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.io import Profiles, example_names, load_example
from fabricfit.io import csv as csv_format

LAYER = ff.Layer(thickness=40.0, base="no-slip", force=1.0, angle=0.0, load_width=None, sensor_width=1.0)
HALF = ff.HalfPlane(force=2.5, angle=0.1, load_width=0.5, sensor_width=None)
SIDECAR = {
    "name": "square",
    "units": {"length": "mm"},
    "grain_diameter": 1.0,
    "scene": {
        "type": "layer",
        "thickness": 40.0,
        "base": "no-slip",
        "force": 1.0,
        "angle": 0.0,
        "load_width": None,
        "sensor_width": 1.0,
    },
}
GOOD_ROWS = ["depth,x,sigma_yy,sigma_err"] + [
    f"{d},{x},{0.1 + 0.01 * x},0.01" for d in (5.0, 10.0) for x in (-1.0, 0.0, 1.0)
]


def _write(tmp_path, rows, side=SIDECAR, name="square"):
    p = tmp_path / f"{name}.csv"
    p.write_text("\n".join(rows) + "\n")
    if side is not None:
        (tmp_path / f"{name}.json").write_text(side if isinstance(side, str) else json.dumps(side, indent=2))
    return p


def _random(rng, n_depth=3, n_x=7, err=True, scene=LAYER, **kw):
    depths = np.sort(rng.uniform(1.0, 30.0, n_depth))
    xs = np.sort(rng.normal(size=n_x)) * 5
    s = rng.normal(size=(n_depth, n_x))
    e = rng.uniform(0.1, 1.0, (n_depth, n_x)) if err else None
    return Profiles.from_arrays(depths, xs, s, e, scene=scene, **kw)


# ------------------------------------------------------------------------------ bundled data
@pytest.mark.parametrize("name", example_names())
def test_bundled_examples(name):
    p = load_example(name)
    side = json.loads((importlib.resources.files("fabricfit.io") / "data" / f"{name}.json").read_text())
    assert p.name == name
    assert p.n_points == p.depth.size == p.x.size == p.sigma_yy.size == p.sigma_err.size > 100
    assert p.depths.size >= 4 and np.all(np.diff(p.depths) > 0)
    assert isinstance(p.scene, ff.Layer)
    assert p.scene.thickness == side["scene"]["thickness"] and p.scene.base == side["scene"]["base"]
    assert p.scene.sensor_width == side["scene"]["sensor_width"] and p.scene.load_width is None
    assert p.depths.max() <= p.scene.thickness
    assert p.grain_diameter == 1.0 and p.units == side["units"]
    assert set(p.meta) == {"description", "generator"}
    assert p.fabric is not None and bool(ff.is_admissible(p.fabric))
    assert p.fabric.kb3 == side["fabric"]["kb3"]
    assert np.all(p.sigma_err > 0) and np.all(p.weights() == 1 / p.sigma_err)
    assert p.depth.dtype == np.float64 and not p.depth.flags.writeable


def test_example_names_and_unknown():
    names = example_names()
    assert {"square45_r0.1", "triangular_r0.5", "square45_r0.1_disordered"} <= set(names)
    with pytest.raises(ValueError, match="unknown example 'nope'") as exc:
        load_example("nope")
    for n in names:
        assert n in str(exc.value)


@pytest.mark.parametrize("name", example_names())
def test_grid_gather_reproduces_data(name):
    p = load_example(name)
    du, xu, i_d, i_x = p.grid()
    assert np.array_equal(du, p.depths) and np.all(np.diff(xu) > 0)
    assert np.array_equal(du[i_d], p.depth) and np.array_equal(xu[i_x], p.x)
    # a model on the grid gathered at (i_d, i_x) is the model at the data points
    model = lambda x, y: np.exp(-(x**2) / y) / (1 + y)
    m = model(xu[None, :], du[:, None])
    assert m.shape == (du.size, xu.size)
    np.testing.assert_array_equal(m[i_d, i_x], model(p.x, p.depth))
    # the measured values themselves placed on the grid come back exactly
    g = np.full(m.shape, np.nan)
    g[i_d, i_x] = p.sigma_yy
    assert np.array_equal(g[i_d, i_x], p.sigma_yy)


def test_at_and_weights():
    p = load_example("triangular_r0.5")
    x, s, e = p.at(p.depths[1])
    m = p.depth == p.depths[1]
    assert np.all(np.diff(x) > 0) and x.size == m.sum()
    order = np.argsort(p.x[m])
    assert np.array_equal(s, p.sigma_yy[m][order]) and np.array_equal(e, p.sigma_err[m][order])
    with pytest.raises(ValueError, match="no profile at depth 12.*depths are"):
        p.at(12.0)
    q = p.replace(sigma_err=None)
    assert q.at(p.depths[0])[2] is None and np.array_equal(q.weights(), np.ones(p.n_points))


# ------------------------------------------------------------------------------ round trip
def test_round_trip_bundled(tmp_path):
    p = load_example("square45_r0.1_disordered")
    c, j = p.to_csv(tmp_path / "out.csv")
    assert c.exists() and j.exists() and j.name == "out.json"
    q = Profiles.from_csv(c)
    assert q == p and q.source == str(c)
    assert np.array_equal(q.sigma_yy, p.sigma_yy) and q.meta == p.meta
    assert q.fabric.kb3 == p.fabric.kb3


def test_round_trip_halfplane_no_err(tmp_path):
    rng = np.random.default_rng(0)
    p = _random(
        rng,
        err=False,
        scene=HALF,
        name="half",
        units={"length": "m"},
        meta={"note": [1, 2.5, None]},
        fabric=ff.Fabric.incompressible(kb1=-0.2, kb3=-0.2),
    )
    p.to_csv(tmp_path / "h.csv")
    assert (tmp_path / "h.csv").read_text().splitlines()[1] == "depth,x,sigma_yy"
    q = Profiles.from_csv(tmp_path / "h.csv")
    assert q == p and q.sigma_err is None and isinstance(q.scene, ff.HalfPlane)
    assert q.scene == ff.HalfPlane(force=2.5, angle=0.1, load_width=0.5, sensor_width=None)
    assert q.fabric.kb1 == -0.2 and q.meta == {"note": [1, 2.5, None]}
    # awkward floats survive bit for bit
    r = p.replace(sigma_yy=p.sigma_yy * math.pi * 1e-300, x=np.nextafter(p.x, np.inf))
    r.to_csv(tmp_path / "r.csv")
    assert Profiles.from_csv(tmp_path / "r.csv") == r
    assert Profiles.from_csv(tmp_path / "r.csv") != p


def test_equality_and_replace():
    rng = np.random.default_rng(1)
    p = _random(rng)
    assert p == p.replace() and p != p.replace(name="other")
    assert p != p.replace(scene=ff.Layer(thickness=41.0, base="no-slip", sensor_width=1.0))
    with pytest.raises(ValueError, match="column sigma_err: must be > 0"):
        p.replace(sigma_err=np.zeros(p.n_points))
    with pytest.raises(ValueError, match="reserved key 'scene'"):
        p.replace(meta={"scene": 1})


# ------------------------------------------------------------------------------ from_arrays
def test_from_arrays_forms_agree():
    rng = np.random.default_rng(2)
    depths = np.array([3.0, 7.0, 12.0])
    xs = np.linspace(-4, 4, 9)
    s = rng.normal(size=(3, 9))
    e = rng.uniform(0.1, 1, (3, 9))
    b = Profiles.from_arrays(depths, xs, s, e, scene=LAYER)
    a = Profiles.from_arrays(np.repeat(depths, 9), np.tile(xs, 3), s.ravel(), e.ravel(), scene=LAYER)
    c = Profiles.from_arrays(list(depths), [xs] * 3, list(s), list(e), scene=LAYER)
    c2 = Profiles.from_arrays([np.full(9, d) for d in depths], [xs] * 3, list(s), list(e), scene=LAYER)
    assert a == b == c == c2
    assert a.n_points == 27 and np.array_equal(a.depths, depths)
    # ragged blocks (different x per depth) and scalar depth / scalar sigma_err
    r = Profiles.from_arrays([1.0, 2.0], [xs[:4], xs], [s[0, :4], s[1]], 0.5, scene=HALF)
    assert r.n_points == 13 and np.all(r.sigma_err == 0.5)
    one = Profiles.from_arrays(5.0, xs, s[0], scene=HALF)
    assert np.all(one.depth == 5.0) and one.sigma_err is None and one.source == "<arrays>"


@pytest.mark.parametrize(
    "args, match",
    [
        ((np.ones(40), np.arange(40.0), np.ones(39)), "x has 40 points but sigma_yy has 39"),
        ((np.ones(39), np.arange(40.0), np.ones(40)), "x has 40 points but depth has 39"),
        ((1.0, np.arange(40.0), np.ones(40), np.ones(38)), "x has 40 points but sigma_err has 38"),
        (([1.0, 2.0], np.arange(5.0), np.ones((3, 5))), r"sigma_yy has shape \(3, 5\) .*expected \(2, 5\)"),
        (([1.0, 2.0], [np.arange(5.0)] * 2, [np.ones(5), np.ones(4)]), "block 1: x has 5 points but sigma_yy has 4"),
        (([1.0], [np.arange(5.0)] * 2, [np.ones(5)] * 2), "x has 2 depth blocks but depth has 1"),
        ((1.0, np.arange(2.0), np.ones(2)), "depth 1 has only 2 points; each depth needs at least 3"),
        (
            (np.array([1.0, 1.0, 1.0]), np.array([0.0, 1.0, 0.0]), np.ones(3)),
            r"point 2 .*duplicate point depth=1, x=0 \(also at point 0\)",
        ),
        ((-1.0, np.arange(3.0), np.ones(3)), "negative depth"),
        ((41.0, np.arange(3.0), np.ones(3)), "below the layer's base"),
        ((1.0, [0.0, 1.0, np.nan], np.ones(3)), "point 2.*column x: NaN"),
        ((1.0, np.arange(3.0), np.ones(3), [1.0, -1.0, 1.0]), "point 1.*column sigma_err: must be > 0"),
    ],
)
def test_from_arrays_errors(args, match):
    with pytest.raises(ValueError, match=match):
        Profiles.from_arrays(*args, scene=LAYER)


def test_from_arrays_bad_scene_and_fields():
    with pytest.raises(ValueError, match=r"fabricfit\.HalfPlane, fabricfit\.Layer or fabricfit\.Box"):
        Profiles.from_arrays(1.0, np.arange(3.0), np.ones(3), scene="layer")
    with pytest.raises(ValueError, match="thickness must be > 0"):
        Profiles.from_arrays(0.0, np.arange(3.0), np.ones(3), scene=ff.Layer(thickness=-1.0))
    with pytest.raises(ValueError, match="sensor_width must be > 0"):
        Profiles.from_arrays(1.0, np.arange(3.0), np.ones(3), scene=ff.HalfPlane(sensor_width=-1.0))
    with pytest.raises(ValueError, match="grain_diameter must be > 0"):
        Profiles.from_arrays(1.0, np.arange(3.0), np.ones(3), scene=HALF, grain_diameter=0.0)
    with pytest.raises(ValueError, match="no data points"):
        Profiles.from_arrays(np.zeros(0), np.zeros(0), np.zeros(0), scene=HALF)


# ------------------------------------------------------------------------------ file validation
def _rows(*replace, drop=None, header=None):
    rows = list(GOOD_ROWS)
    if header is not None:
        rows[0] = header
    for i, r in replace:
        rows[i] = r
    if drop is not None:
        rows = [r for k, r in enumerate(rows) if k not in drop]
    return ["# a comment line", "# another"] + rows  # data line k is file line k + 3


BAD_CSV = [
    (
        "missing column",
        _rows(header="depth,x,sigma"),
        r"square\.csv:3: expected header depth,x,sigma_yy\|sigma_xx\|sigma_xy\|pressure\[,sigma_err\], got "
        r"'depth,x,sigma'",
    ),
    ("misspelled column", _rows(header="depth,x,sigma_yy,sigma_error"), r"square\.csv:3: expected header"),
    ("no header", _rows(drop={0}), r"square\.csv:3: expected header"),
    (
        "field count",
        _rows((3, "5.0,1.0,0.1")),
        r"square\.csv:6: expected 4 fields \(depth,x,sigma_yy,sigma_err\), got 3",
    ),
    ("not a number", _rows((2, "5.0,0.0,abc,0.01")), r"square\.csv:5: column sigma_yy: not a number: 'abc'"),
    ("NaN", _rows((5, "10.0,0.0,NaN,0.01")), r"square\.csv:8: column sigma_yy: NaN"),
    ("inf", _rows((1, "5.0,-inf,0.1,0.01")), r"square\.csv:4: column x: -inf \(not finite\)"),
    ("overflow", _rows((5, "10.0,0.0,1e400,0.01")), r"square\.csv:8: column sigma_yy: 1e400 \(not finite\)"),
    ("negative depth", _rows((4, "-10.0,-1.0,0.1,0.01")), r"square\.csv:7: column depth: negative depth -10"),
    (
        "beyond thickness",
        _rows(*[(k, f"50.0,{x},0.1,0.01") for k, x in ((4, -1.0), (5, 0.0), (6, 1.0))]),
        r"square\.csv:7: column depth: 50 lies below the layer's base \(thickness 40 from square\.json\)",
    ),
    ("zero sigma_err", _rows((6, "10.0,1.0,0.1,0")), r"square\.csv:9: column sigma_err: must be > 0, got 0"),
    ("negative sigma_err", _rows((6, "10.0,1.0,0.1,-0.5")), r"square\.csv:9: column sigma_err: must be > 0"),
    (
        "few points",
        _rows(drop={5}),
        r"square\.csv:7: column depth: depth 10 has only 2 points; each depth needs at least 3",
    ),
    ("duplicate", _rows((6, "10.0,0.0,0.3,0.01")), r"square\.csv:9: duplicate point depth=10, x=0 \(also at line 8\)"),
    ("no data rows", _rows(drop=set(range(1, 7))), r"square\.csv: no data rows after the header"),
    ("empty", [], r"square\.csv: empty file"),
    ("only comments", ["# nothing here", ""], r"square\.csv: empty file"),
]


@pytest.mark.parametrize("case, rows, match", BAD_CSV, ids=[c[0] for c in BAD_CSV])
def test_bad_csv(tmp_path, case, rows, match):
    p = _write(tmp_path, rows)
    with pytest.raises(ValueError, match=match) as exc:
        Profiles.from_csv(p)
    assert "\n" not in str(exc.value)


def _side(**scene_changes):
    d = json.loads(json.dumps(SIDECAR))
    for k, v in scene_changes.items():
        if v is ...:
            del d["scene"][k]
        else:
            d["scene"][k] = v
    return d


BAD_SIDECAR = [
    (
        "invalid JSON",
        '{\n  "name": "square",\n  "scene" {"type": "layer"}\n}',
        r"square\.json: invalid JSON at line 3 column 11: Expecting ':' delimiter",
    ),
    ("not an object", "[1, 2]", r"square\.json: must hold a JSON object"),
    (
        "unknown type",
        _side(type="slab"),
        r"square\.json: scene: unknown type 'slab': choose 'halfplane', 'layer' or 'box'",
    ),
    (
        "unknown base",
        _side(base="sticky"),
        r"square\.json: scene: unknown base 'sticky': choose one of no-slip, frictionless",
    ),
    ("missing base", _side(base=...), r"square\.json: scene: a layer needs 'base'"),
    ("missing thickness", _side(thickness=...), r"square\.json: scene: a layer needs 'thickness'"),
    ("zero thickness", _side(thickness=0.0), r"square\.json: scene: thickness must be > 0, got 0\.0"),
    ("negative thickness", _side(thickness=-3), r"square\.json: scene: thickness must be > 0"),
    ("string thickness", _side(thickness="40"), r"square\.json: scene: thickness must be a number, got '40'"),
    ("negative sensor width", _side(sensor_width=-1.0), r"square\.json: scene: sensor_width must be > 0"),
    ("negative load width", _side(load_width=-0.5), r"square\.json: scene: load_width must be > 0"),
    ("misspelled key", _side(thicknes=40.0), r"square\.json: scene: unknown key 'thicknes'"),
    ("bad angle", _side(angle=2.0), r"square\.json: scene: angle must lie in \(-pi/2, pi/2\)"),
    ("halfplane with thickness", _side(type="halfplane"), r"square\.json: scene: a halfplane has no thickness"),
    (
        "fabric missing keys",
        dict(SIDECAR, fabric={"k0": 0.1, "k1": 0, "k2": 0, "kb0": 1, "kb1": 0, "kb2": 0}),
        r"square\.json: fabric: missing kb3, kb4 \(needs all of k0 k1 k2 kb0 kb1 kb2 kb3 kb4\)",
    ),
    (
        "fabric bad value",
        dict(SIDECAR, fabric=dict.fromkeys(("k0", "k1", "k2", "kb0", "kb1", "kb2", "kb3", "kb4"), "x")),
        r"square\.json: fabric: k0 must be a finite number",
    ),
    ("grain diameter", dict(SIDECAR, grain_diameter=-1), r"square\.json: grain_diameter must be > 0"),
    ("units", dict(SIDECAR, units="mm"), r"square\.json: units must be an object"),
    ("no scene key", {k: v for k, v in SIDECAR.items() if k != "scene"}, r"square\.json: no scene"),
]


@pytest.mark.parametrize("case, side, match", BAD_SIDECAR, ids=[c[0] for c in BAD_SIDECAR])
def test_bad_sidecar(tmp_path, case, side, match):
    p = _write(tmp_path, GOOD_ROWS, side=side)
    with pytest.raises(ValueError, match=match) as exc:
        Profiles.from_csv(p)
    assert "\n" not in str(exc.value)


def test_scene_argument_and_missing_sidecar(tmp_path):
    p = _write(tmp_path, GOOD_ROWS, side=None)
    with pytest.raises(ValueError, match=r"^square\.csv: no scene: give scene= or a sidecar square\.json$"):
        Profiles.from_csv(p)
    q = Profiles.from_csv(p, scene=HALF)
    assert isinstance(q.scene, ff.HalfPlane) and q.name == "square" and q.units == {} and q.fabric is None
    assert q.n_points == 6 and np.array_equal(q.depths, [5.0, 10.0])
    # the scene argument overrides the sidecar's, even a broken one, and is checked against the depths
    _write(tmp_path, GOOD_ROWS, side=_side(type="slab"))
    assert isinstance(Profiles.from_csv(p, scene=HALF).scene, ff.HalfPlane)
    with pytest.raises(
        ValueError, match=r"square\.csv:2: column depth: 5 lies below the layer's base \(thickness 2, from scene=\)"
    ):
        Profiles.from_csv(p, scene=ff.Layer(thickness=2.0))
    # an explicit sidecar path or dict
    other = tmp_path / "meta.json"
    other.write_text(json.dumps(dict(SIDECAR, name="renamed")))
    assert Profiles.from_csv(p, sidecar=other).name == "renamed"
    assert Profiles.from_csv(p, sidecar=dict(SIDECAR, name="d")).name == "d"
    with pytest.raises(ValueError, match="does not exist"):
        Profiles.from_csv(p, sidecar=tmp_path / "missing.json")


def test_csv_tolerances(tmp_path):
    """Blank lines, comments between rows, CRLF, spaces around fields, a BOM and a missing sigma_err column."""
    text = "\ufeff# c\r\n\r\ndepth, x ,sigma_yy\r\n5,-1,1e-3\r\n# mid\r\n5, 0 ,2E-3\r\n\r\n5,1,.5\r\n"
    p = tmp_path / "square.csv"
    p.write_bytes(text.encode("utf-8"))
    (tmp_path / "square.json").write_text(json.dumps(SIDECAR))
    q = Profiles.from_csv(p)
    assert np.array_equal(q.sigma_yy, [1e-3, 2e-3, 0.5]) and q.sigma_err is None


def test_csv_trailing_comments_and_quoted_fields(tmp_path):
    """The rules of every fabricfit table (io.csv.parse_table): '#' starts a comment anywhere on a line, a field
    may be double-quoted (as a spreadsheet writes it)."""
    text = 'depth,x,sigma_yy # the header\n5,-1,1e-3  # left\n"5","0",2e-3\n5,1,.5#\n'
    p = tmp_path / "square.csv"
    p.write_text(text)
    (tmp_path / "square.json").write_text(json.dumps(SIDECAR))
    q = Profiles.from_csv(p)
    assert np.array_equal(q.x, [-1.0, 0.0, 1.0]) and np.array_equal(q.sigma_yy, [1e-3, 2e-3, 0.5])


def test_docstring_example(tmp_path):
    """The format example in the module docstring (copied into docs/data-format.md) is a valid dataset."""
    blocks = csv_format.__doc__.split("::\n")[1:3]
    csv_text, json_text = (textwrap.dedent(b.split("\n\n")[0]).strip("\n") for b in blocks)
    (tmp_path / "data.csv").write_text(csv_text + "\n")
    (tmp_path / "data.json").write_text(json_text)
    p = Profiles.from_csv(tmp_path / "data.csv")
    assert p.name == "my-experiment" and p.n_points == 6 and isinstance(p.scene, ff.Layer)
    assert p.meta == {"description": "any further keys are kept, unchanged, in Profiles.meta"}
    assert bool(ff.is_admissible(p.fabric))


# ------------------------------------------------------------------------------ atomic output
def test_to_csv_atomic(tmp_path, monkeypatch):
    p = _random(np.random.default_rng(3))
    with pytest.raises(ValueError, match="output folder does not exist"):
        p.to_csv(tmp_path / "missing" / "out.csv")
    assert not (tmp_path / "missing").exists()

    def boom(*a, **k):
        raise RuntimeError("disk full")

    monkeypatch.setattr(json, "dump", boom)
    with pytest.raises(RuntimeError, match="disk full"):
        p.to_csv(tmp_path / "out.csv")
    assert os.listdir(tmp_path) == []
    monkeypatch.undo()
    # a meta value JSON cannot hold fails before anything lands, too
    with pytest.raises(TypeError):
        p.replace(meta={"bad": object()}).to_csv(tmp_path / "out.csv")
    with pytest.raises(ValueError):
        p.replace(meta={"bad": float("nan")}).to_csv(tmp_path / "out.csv")
    assert os.listdir(tmp_path) == []
    p.to_csv(tmp_path / "out.csv")
    assert sorted(os.listdir(tmp_path)) == ["out.csv", "out.json"]
    # a failed overwrite leaves the previous pair untouched
    before = [(tmp_path / f).read_bytes() for f in ("out.csv", "out.json")]
    monkeypatch.setattr(json, "dump", boom)
    with pytest.raises(RuntimeError):
        p.replace(name="new").to_csv(tmp_path / "out.csv")
    monkeypatch.undo()
    assert [(tmp_path / f).read_bytes() for f in ("out.csv", "out.json")] == before
    assert sorted(os.listdir(tmp_path)) == ["out.csv", "out.json"]
    assert Profiles.from_csv(tmp_path / "out.csv") == p
