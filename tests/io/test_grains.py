"""Grain-level data in (issue 27): the generic grains/contacts tables, coarse-grained profiles and the contacts'
fabric, checked against the project's own grain network (its cut estimator, force balance, Fabric.from_contacts)
and against brute-force integration of the kernels along the branch vectors."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

import fabricfit as ff
from fabricfit.io.coarse import contact_stress, profiles_from_contacts
from fabricfit.io.contact_fabric import contact_fabric
from fabricfit.io.grains import Contacts, Grains, Region, read_contacts, read_grains
from fabricfit.kernels import SHAPES, Kernel
from fabricfit.validation import network as nw

ANGLE = 0.2


@pytest.fixture(scope="module")
def packing():
    """A triangular layer (k_perp/k_par = 0.5) under an oblique force on its top-centre grain, solved by the
    project's network solver; ids offset by 100 (ids are labels, not rows)."""
    pk = nw.layer(nw.triangular(r=0.5), 30.0, 14.0, base="no-slip")
    return pk, nw.solve(pk, force=1.0, angle=ANGLE)


def write_tables(folder, pk, res, stiffness=True, branch=True, scale=1.0):
    ids = np.arange(pk.n_grains) + 100
    d, _, _, _ = pk.branch()
    g = folder / "grains.csv"
    rows = [f"{i},{float(x)!r},{float(y)!r},0.5" for i, (x, y) in zip(ids, pk.positions)]
    g.write_text("# a network layer\nid,x,y,radius\n" + "\n".join(rows) + "\n")
    cols = ["i", "j", "fx", "fy"] + (["bx", "by"] if branch else []) + (["kn", "kt"] if stiffness else [])
    lines = [",".join(cols)]
    for c in range(pk.n_contacts):
        v = [ids[pk.i[c]], ids[pk.j[c]], scale * res.force[c, 0], scale * res.force[c, 1]]
        v += [d[c, 0], d[c, 1]] if branch else []
        v += [pk.k_par[c], pk.k_perp[c]] if stiffness else []
        lines.append(",".join(str(int(a)) if k < 2 else repr(float(a)) for k, a in enumerate(v)))
    c = folder / "contacts.csv"
    c.write_text("\n".join(lines) + "\n")
    return g, c, int(ids[res.loaded])


@pytest.fixture(scope="module")
def tables(packing, tmp_path_factory):
    folder = tmp_path_factory.mktemp("grains")
    return (folder, *write_tables(folder, *packing))


def test_round_trip_equals_the_network_cut_and_balances_the_load(packing, tables):
    """Read back, the box kernel on the line equals the network's binned cut estimator (an independent code), and
    at every interior depth int sigma_yy dx equals the load's vertical component for every kernel and band."""
    pk, res = packing
    folder, gpath, cpath, load = tables
    grains = read_grains(gpath)
    contacts = read_contacts(cpath, grains)
    assert grains.n == pk.n_grains and contacts.n == pk.n_contacts and contacts.has_stiffness
    origin = tuple(pk.positions[res.loaded])
    depths = np.array([2.3, 5.1, 8.6]) * pk.row_spacing
    xs = np.arange(-12.0, 13.0)
    s = contact_stress(contacts, depths, xs, Kernel("box", 1.0), 0.0, origin)
    for k, d in enumerate(depths):
        cx, cf = nw.cut_profile(pk, res, d, bin_width=1.0)
        ref = dict(zip(np.round(cx, 9), cf))
        np.testing.assert_allclose(s["yy"][k], [ref.get(round(v, 9), 0.0) for v in xs], atol=1e-14)
    fine = np.arange(-24.0, 24.0 + 1e-9, 0.005)
    Fy = math.cos(ANGLE)
    for shape in SHAPES:
        for band in (0.0, 0.8) if shape != "disk" else (0.0,):
            s = contact_stress(contacts, depths, fine, Kernel(shape, 0.6), band, origin)
            np.testing.assert_allclose(s["force_passed"], Fy, rtol=1e-12)
            if shape != "disk":  # the disk's chord has square-root edges: the fine sum converges slowly
                np.testing.assert_allclose(s["yy"].sum(1) * 0.005, Fy, rtol=1e-6)
                # the shear traction passes the horizontal load: ties the contacts' sigma_xy sign to the model's
                np.testing.assert_allclose(s["xy"].sum(1) * 0.005, math.sin(ANGLE), rtol=1e-6)


def test_line_weights_against_brute_force_integration():
    """Each contact's weight int_0^1 phi(r - r_i - s D) ds (band and disk) against a midpoint sum over s, one of the
    branches vertical to 1e-9 (the near-vertical case of a box's edge)."""
    g = Grains(np.arange(4), np.array([0.0, 0.7, -0.4, 0.2 + 1e-9]), np.array([0.0, 0.9, 1.3, 0.95]), np.full(4, 0.5))
    c = Contacts.from_ids(g, [0, 0, 1, 0], [1, 2, 2, 3], [0.3, -0.2, 0.5, 0.1], [1.0, 0.4, -0.7, 0.6])
    xs, y = np.linspace(-1.5, 1.5, 13), 0.75
    s = (np.arange(200000) + 0.5) / 200000
    for kernel, band in [(Kernel("gaussian", 0.3), 0.5), (Kernel("lucy", 0.8), 0.3), (Kernel("tent", 0.9), 1.0),
                         (Kernel("box", 0.4), 0.25), (Kernel("disk", 0.6), 0.0)]:  # fmt: skip
        got = contact_stress(c, [y], xs, kernel, band)
        want = np.zeros((c.n, xs.size))
        for k in range(c.n):
            px = c.contact_point()[k, 0] + s * c.branch[k, 0]
            py = c.contact_point()[k, 1] + s * c.branch[k, 1]
            for m, x in enumerate(xs):
                if kernel.shape == "disk":
                    phi = ((px - x) ** 2 + (py - y) ** 2 < 0.36) / (math.pi * 0.36)
                else:
                    phi = kernel.density(x - px) * (np.abs(py - y) < band / 2) / band
                want[k, m] = phi.mean()
        f, d = c.force, c.branch
        np.testing.assert_allclose(got["yy"][0], -(f[:, 1] * d[:, 1]) @ want, rtol=2e-4, atol=2e-5)
        np.testing.assert_allclose(got["xx"][0], -(f[:, 0] * d[:, 0]) @ want, rtol=2e-4, atol=2e-5)
        np.testing.assert_allclose(got["xy"][0], -(f[:, 0] * d[:, 1]) @ want, rtol=2e-4, atol=2e-5)


def test_fabric_is_from_contacts_of_the_same_contacts(packing, tables):
    """The contacts' fabric equals Fabric.from_contacts of the contacts counted in the region (the library's own
    normalisation); the ratio is found uniform; its Poisson-bootstrap errors match a drawn bootstrap."""
    pk, _ = packing
    _, gpath, cpath, _ = tables
    contacts = read_contacts(cpath, read_grains(gpath))
    region = Region(-10.0, 10.0, 2.0, 10.0)
    cf = contact_fabric([contacts], region)
    d, length, _, _ = pk.branch()
    mid = pk.positions[pk.i] + 0.5 * d
    keep = region.holds(mid[:, 0], mid[:, 1])
    want = ff.Fabric.from_contacts(np.arctan2(d[keep, 1], d[keep, 0]), pk.k_par[keep], pk.k_perp[keep],
                                   length[keep], region.area)  # fmt: skip
    for k, v in want.to_dict().items():
        assert abs(cf.fabric.to_dict()[k] - v) <= 1e-12, k
    assert cf.r == pytest.approx(0.5) and cf.n_contacts == int(keep.sum())
    rng = np.random.default_rng(0)
    a = np.arctan2(d[keep, 1], d[keep, 0])
    w = length[keep] ** 2 / region.area * (pk.k_par[keep] - pk.k_perp[keep])
    boot = [0.5 * np.sum(rng.poisson(1.0, a.size) * w * np.cos(2 * a)) for _ in range(4000)]
    assert cf.errors["kb1"] == pytest.approx(np.std(boot), rel=0.06)


def test_realisations_give_standard_errors_and_geometric_fabric_needs_a_ratio(packing, tables, tmp_path):
    """Two realisations: the mean and its standard error; without stiffnesses the fabric needs the ratio."""
    pk, res = packing
    _, gpath, cpath, load = tables
    grains = read_grains(gpath)
    (tmp_path / "a").mkdir()
    (tmp_path / "b").mkdir()
    _, c1, _ = write_tables(tmp_path / "a", pk, res, stiffness=False, branch=False)
    _, c2, _ = write_tables(tmp_path / "b", pk, res, stiffness=False, branch=False, scale=1.1)
    one, two = read_contacts(c1, grains), read_contacts(c2, grains)
    out = profiles_from_contacts([one, two], load, [3.0, 6.0], kernel=Kernel("box", 1.0), ratio=0.5)
    a = profiles_from_contacts([one], load, [3.0, 6.0], kernel=Kernel("box", 1.0)).values
    np.testing.assert_allclose(out.values, 1.05 * a, rtol=1e-12)
    assert np.all(out.balance_error < 1e-9)  # each realisation against its own load (1 and 1.1)
    err = np.abs(a) * 0.1 / 2  # std (ddof 1) of (a, 1.1 a) over sqrt(2)
    floor = np.array([0.1 * np.median(e[e > 0]) for e in err])[:, None]  # where the realisations agree
    np.testing.assert_allclose(out.errors, np.maximum(err, floor), rtol=1e-9)
    with pytest.raises(ValueError, match="give the ratio"):
        contact_fabric([two])
    prof = out.profiles()
    assert prof.scene.sensor_width == 1.0 and prof.scene.angle == pytest.approx(ANGLE * 1.0, rel=1e-9)
    assert prof.meta["measurement"]["kernel"] == {"shape": "box", "width": 1.0}


def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fabricfit", *args], capture_output=True, text=True)


def test_cli_profiles_then_fit_and_fabric(tables, tmp_path):
    """profiles writes a CSV and sidecar a fit reads; fabric prints and writes the moments."""
    folder, gpath, cpath, load = tables
    out = tmp_path / "p.csv"
    r = run_cli("profiles", str(gpath), str(cpath), "--load-grain", str(load), "--depths", "2,4,6", "--out", str(out))
    assert r.returncode == 0, r.stderr
    side = json.loads(out.with_suffix(".json").read_text())
    assert side["measurement"]["component"] == "sigma_yy" and side["scene"]["sensor_width"] == 1.0
    data = ff.Profiles.from_csv(out)
    assert data.depths.tolist() == [2.0, 4.0, 6.0] and data.fabric is not None
    r = run_cli("fabric", str(gpath), str(cpath), "--out", str(tmp_path / "f.json"))
    assert r.returncode == 0 and "kb1" in r.stdout
    assert set(json.loads((tmp_path / "f.json").read_text())) == {"fabric", "fabric_measurement"}


@pytest.mark.parametrize(
    "edit, flags, message",
    [
        (("contacts", "\n101,", "\n99999,"), (), "grain 99999, which is not in the grains table"),
        (("contacts", ",0.", ",nan,0."), (), "expected 8 fields"),
        (("nan", None, None), (), "fx: nan (not finite)"),
        (("dup", None, None), (), "is listed more than once"),
        (("negate", None, None), (), "does not push into the packing"),
        (("far", None, None), (), "more than 1.5 x the radii's sum"),
        (("grains", "\n101,", "\n9007199254740993,"), (), "ids of 2^53 or more are not supported"),
        (("contacts", "i,j,fx,fy", "i,j,fx,fz"), (), "header lacks column fy"),
        (("grains", "\n101,", "\n100,"), (), "grain id 100 occurs 2 times"),
        (("grains", ",0.5\n", ",0.0\n"), (), "radius must be > 0"),
        (None, ("--load-grain", "5"), "load grain 5 is not in the grains table"),
        (None, ("--depths", "40"), "below the deepest grain centre"),
        (None, ("--depths", "-1"), "above the loaded grain"),
        (None, ("--depths", "2,x"), "--depths: expected comma-separated numbers"),
        (None, ("--component", "sigma_xx", "--band", "0"), "give a band > 0"),
        (None, ("--kernel", "cone"), "invalid choice"),
        (None, ("--width", "-1"), "width must be finite and > 0"),
        (None, ("--x", "1e4,1.1e4,1.2e4"), "x = 10000 lies outside the packing"),
        (None, ("--depths", "2,,4"), "--depths: an empty field in '2,,4'"),
    ],
)
def test_cli_bad_input_is_one_line_exit_2_nothing_written(tables, tmp_path, edit, flags, message):
    folder, gpath, cpath, load = tables
    if edit is not None:
        which, old, new = edit
        src = gpath if which == "grains" else cpath  # every other edit is the contacts file's
        dst = tmp_path / src.name
        lines = src.read_text().strip().split("\n")
        if which == "nan":  # the first contact's fx
            lines[1] = ",".join(v if k != 2 else "nan" for k, v in enumerate(lines[1].split(",")))
            dst.write_text("\n".join(lines))
        elif which == "dup":  # the first contact again, as (j, i) with the opposite force
            i, j, fx, fy, bx, by, *k = lines[1].split(",")
            neg = lambda v: v[1:] if v.startswith("-") else "-" + v  # noqa: E731
            dst.write_text("\n".join(lines + [",".join([j, i, neg(fx), neg(fy), neg(bx), neg(by), *k])]))
        elif which == "negate":  # forces on j by i: the load seems to pull
            rows = [line.split(",") for line in lines[1:]]
            neg = lambda v: v[1:] if v.startswith("-") else "-" + v  # noqa: E731
            dst.write_text("\n".join([lines[0]] + [",".join(r[:2] + [neg(r[2]), neg(r[3])] + r[4:]) for r in rows]))
        elif which == "far":  # a "contact" between grains far apart, its branch from the centres
            dst.write_text("i,j,fx,fy\n100,400,0.1,0.2\n")
        else:
            dst.write_text(src.read_text().replace(old, new, 1))
        gpath, cpath = (dst, cpath) if which == "grains" else (gpath, dst)
    args = {"--load-grain": str(load), "--depths": "2,4"}
    args.update(dict(zip(flags[::2], flags[1::2])))
    out = tmp_path / "p.csv"
    r = run_cli("profiles", str(gpath), str(cpath), *[a for kv in args.items() for a in kv], "--out", str(out))
    assert r.returncode == 2 and message in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
    assert not out.exists() and not out.with_suffix(".json").exists()


def test_tables_by_the_shared_parser_and_y_up_in_one_place(tmp_path):
    """The grains and contacts tables follow the profiles CSV's rules (a BOM, CRLF, comments, columns in any
    order, quoted fields; file:line: column for a bad value); y_up negates y, fy and by in Grains.from_columns
    and Contacts.from_ids, which every reader uses; a branch too long for a contact says where it came from."""
    g = tmp_path / "g.csv"
    g.write_bytes(
        "\ufeff# grains\r\nradius,id,y,x # any order\r\n0.5,1,0.0,0.0\r\n\r\n0.5,2,-1.0,0.0 # below\r\n".encode()
    )
    grains = read_grains(g, y_up=True)
    assert grains.id.tolist() == [1, 2] and grains.y.tolist() == [0.0, 1.0]
    c = tmp_path / "c.csv"
    c.write_text('i,j,fx,fy,bx,by\n1,2,"0.1",-0.5,0.0,-1.0\n')
    read = read_contacts(c, grains, y_up=True)
    direct = Contacts.from_ids(grains, [1], [2], [0.1], [-0.5], [0.0], [-1.0], y_up=True)
    for con in (read, direct):
        assert con.force.tolist() == [[0.1, 0.5]] and con.branch.tolist() == [[0.0, 1.0]]
    assert Grains.from_columns([1, 2], [0.0, 0.0], [0.0, -1.0], [0.5, 0.5], y_up=True).y.tolist() == [0.0, 1.0]
    for text, message in (
        ("i,j,fx,fy\n1,2,0.1,inf\n", "c.csv:2: column fy: inf (not finite)"),
        ("i,j,fx,fy\n# none\n", "c.csv: no data rows after the header"),
        ("i,j,fx\n1,2,0.1\n", "c.csv:1: header lacks column fy"),
        ("i,j,fx,fy\n1,2,0.1,x\n", "c.csv:2: column fy: not a number: 'x'"),
    ):
        c.write_text(text)
        with pytest.raises(ValueError) as exc:
            read_contacts(c, grains)
        assert message in str(exc.value) and "\n" not in str(exc.value), str(exc.value)
    far = Grains.from_columns([1, 2], [0.0, 5.0], [0.0, 0.0], [0.5, 0.5], source="far.csv")
    with pytest.raises(
        ValueError,
        match=r"far: contact 1 \(1, 2\): branch length 5 is more than 1.5 x the radii's "
        r"sum, too long for grains in contact \(its branch is the centres' difference: .*bx,by\)",
    ):
        Contacts.from_ids(far, [1], [2], [0.0], [1.0], source="far")
    with pytest.raises(ValueError, match=r"too long for grains in contact \(its branch vector is the one given"):
        Contacts.from_ids(grains, [1], [2], [0.0], [1.0], [5.0], [0.0])


def test_kernels_at_their_extremes():
    """Normalised, even, their CDF's derivative is the density, their Fourier factor is 1 at k = 0 and matches
    quadrature; a bad shape or width is one line."""
    from scipy.integrate import quad

    for shape in SHAPES:
        K = Kernel(shape, 0.7)
        assert quad(K.density, -K.reach, K.reach, points=[0.0], limit=200)[0] == pytest.approx(1.0, abs=1e-10)
        u = np.linspace(-K.reach * 0.99, K.reach * 0.99, 11)
        h = 1e-6
        np.testing.assert_allclose((K.cdf(u + h) - K.cdf(u - h)) / (2 * h), K.density(u), rtol=1e-5, atol=1e-6)
        assert K.cdf(-K.reach * 1.01) == pytest.approx(0.0, abs=1e-15) and K.cdf(K.reach * 1.01) == 1.0
        for k in (0.0, 1e-6, 0.9, 1.1, 6.0):  # lucy's series and closed form meet at kc = 1
            want = quad(lambda t: K.density(t) * math.cos(k * t), -K.reach, K.reach, points=[0.0], limit=400)[0]
            assert float(K.fourier(k)) == pytest.approx(want, abs=1e-12), (shape, k)
        v = quad(lambda t: t * t * K.density(t), -K.reach, K.reach, points=[0.0], limit=200)[0]
        assert K.variance == pytest.approx(v, rel=1e-9)
    for bad, msg in [(("cone", 1.0), "unknown kernel"), (("box", 0.0), "> 0"), (("box", float("nan")), "> 0"),
                     (("box", True), "a number")]:  # fmt: skip
        with pytest.raises(ValueError, match=msg):
            Kernel(*bad)


def test_lammps_dumps_of_a_real_run():
    """A real LAMMPS run (tests/io/data/lammps): the pairs read through a column map give each atom's total force
    as the atoms dump has it, and the periodic pair's branch vector is the minimum image (from dx, dy)."""
    import pathlib

    from fabricfit.io.lammps import read_atoms, read_pairs, snapshots

    here = pathlib.Path(__file__).parent / "data" / "lammps"
    grains = read_atoms(here / "atoms.dump", timestep=1)  # step 1: the tangential forces (p1..p3) are not zero
    cmap = {"i": "c_1[1]", "j": "c_1[2]", "fx": "c_2[6]+c_2[9]", "fy": "c_2[7]+c_2[10]", "bx": "-c_2[2]",
            "by": "-c_2[3]"}  # fmt: skip
    pairs = read_pairs(here / "pairs.dump", grains, columns=cmap, timestep=1)
    assert np.abs(snapshots(here / "pairs.dump", "ENTRIES")[1][2][:, 14]).max() > 0.1  # c_2[10]: p2, tangential
    _, labels, rows = snapshots(here / "atoms.dump", "ATOMS")[1]
    total = np.zeros((grains.n, 2))
    np.add.at(total, pairs.i, pairs.force)
    np.add.at(total, pairs.j, -pairs.force)
    order = np.argsort(rows[:, labels.index("id")])
    want = rows[order][:, [labels.index("fx"), labels.index("fy")]]
    # pair/local recomputes the forces at dump time with end-of-step velocities: damping makes them differ from the
    # forces applied by a few per cent (LAMMPS's documented caveat); a wrong sign or a missing tangential part would not
    np.testing.assert_allclose(total[np.argsort(grains.id)], want, rtol=0.05, atol=0.05 * np.abs(want).max())
    k = int(np.flatnonzero(np.isin(grains.id[pairs.i], [4, 5]) & np.isin(grains.id[pairs.j], [4, 5]))[0])
    assert abs(pairs.branch[k, 0]) == pytest.approx(0.8, abs=0.01)  # across the periodic side (not 9.2)
    with pytest.raises(ValueError, match="no timestep 7"):
        read_atoms(here / "atoms.dump", timestep=7)
    with pytest.raises(TypeError, match="timestep must be an integer, got '1'"):
        read_atoms(here / "atoms.dump", timestep="1")
    with pytest.raises(ValueError, match="timestep must be an integer, got 1.5"):
        read_pairs(here / "pairs.dump", grains, columns=cmap, timestep=1.5)
    with pytest.raises(ValueError, match="'c_9' .* is not in the dump"):
        read_pairs(here / "pairs.dump", grains, columns={**cmap, "fx": "c_9"})
    with pytest.raises(ValueError, match="not a dump local of pairs"):
        snapshots(here / "atoms.dump", "ENTRIES")


def test_incremental_response_is_the_difference_pair_by_pair(packing):
    """Loaded = the load's forces plus a second state's (the network is linear: superposition); minus that second
    state listed in reversed orientation, shuffled, and missing a contact whose force is zero, gives the load's
    forces back, contact by contact; profiles of it balance the load."""
    from fabricfit.io.grains import incremental

    pk, res = packing
    other = nw.solve(pk, force=0.7, angle=-0.4, grain=int(np.argmin(np.abs(pk.positions[:, 0] - 6.0)
                                                                      + np.abs(pk.positions[:, 1]))))  # fmt: skip
    g = Grains(np.arange(pk.n_grains) * 3, pk.positions[:, 0], pk.positions[:, 1], np.full(pk.n_grains, 0.5))
    d, _, _, _ = pk.branch()
    fo = other.force.copy()
    fo[7] = 0.0
    loaded = Contacts(g, pk.i, pk.j, res.force + fo, d)
    order = np.random.default_rng(1).permutation(pk.n_contacts)
    order = order[order != 7]
    unloaded = Contacts(g, pk.j[order], pk.i[order], -fo[order], -d[order])
    inc = incremental(loaded, unloaded)
    lo, hi = np.minimum(pk.i, pk.j), np.maximum(pk.i, pk.j)
    want = np.where((pk.i < pk.j)[:, None], res.force, -res.force)
    pos = np.searchsorted(inc.i * pk.n_grains + inc.j, lo * pk.n_grains + hi)
    np.testing.assert_allclose(inc.force[pos], want, atol=1e-13)
    s = contact_stress(inc, [3.0], np.arange(-20.0, 20.01, 0.02), Kernel("gaussian", 0.5), 0.0,
                       tuple(pk.positions[res.loaded]))  # fmt: skip
    assert s["force_passed"][0] == pytest.approx(math.cos(ANGLE), rel=1e-12)


def test_cli_inputs_once_outputs_never_an_input_and_the_y_up_frame(packing, tables, tmp_path):
    """A file given twice, --out over the reference or the sidecar over an input, realisations with and without
    stiffnesses, --ratio beside kn, kt: one line, exit 2; with --y-up, --origin and --region are in the files'
    frame (the same answer as the y-down files)."""
    pk, res = packing
    folder, gpath, cpath, load = tables
    _, bare, _ = write_tables(tmp_path, pk, res, stiffness=False, scale=1.1)
    g_json = tmp_path / "g.json"
    g_json.write_text(gpath.read_text())
    base = ["profiles", "--load-grain", str(load), "--depths", "2,4"]
    cases = [
        ([str(gpath), str(cpath), str(cpath)], "given twice"),
        ([str(gpath), str(cpath), "--reference", str(bare), "--out", str(bare)], "is the input"),
        ([str(g_json), str(cpath), "--out", str(tmp_path / "g.csv")], "is the input"),
        ([str(gpath), str(cpath), str(bare)], "lacks the stiffness columns"),
        ([str(gpath), str(cpath), "--ratio", "0.5"], "give no ratio"),
    ]
    for args, msg in cases:
        r = run_cli(base[0], *args, *base[1:])
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, (args, r.stderr)
    assert bare.read_text().startswith("i,j") and g_json.read_text() == gpath.read_text()
    flipped = tmp_path / "up"
    flipped.mkdir()
    up_g = flipped / "grains.csv"
    rows = gpath.read_text().strip().split("\n")
    up_g.write_text("\n".join(rows[:2] + [",".join([a, b, repr(-float(c)), d]) for a, b, c, d in
                                          (line.split(",") for line in rows[2:])]))  # fmt: skip
    rows = cpath.read_text().strip().split("\n")
    up_c = flipped / "contacts.csv"
    neg = lambda v: repr(-float(v))  # noqa: E731
    up_c.write_text("\n".join(rows[:1] + [",".join([r[0], r[1], r[2], neg(r[3]), r[4], neg(r[5]), r[6], r[7]])
                                          for r in (line.split(",") for line in rows[1:])]))  # fmt: skip
    ox, oy = pk.positions[res.loaded] + np.array([0.3, 0.0])
    outs = []
    for g, c, extra in ((gpath, cpath, []), (up_g, up_c, ["--y-up"])):
        y = -oy if extra else oy
        out = tmp_path / f"p{len(outs)}.csv"
        r = run_cli("profiles", str(g), str(c), *base[1:], f"--origin={ox},{y}", *extra, "--out", str(out),
                    f"--region=-8,8,{-9 if extra else 2},{-2 if extra else 9}")  # fmt: skip
        assert r.returncode == 0, r.stderr
        outs.append(json.loads(out.with_suffix(".json").read_text()))
    assert outs[0]["fabric"] == pytest.approx(outs[1]["fabric"], rel=1e-12, abs=1e-15)
    assert outs[0]["measurement"]["force_passed"] == pytest.approx(outs[1]["measurement"]["force_passed"], rel=1e-12)
