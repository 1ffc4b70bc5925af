"""Readers of MercuryDPM and PeGS2 output (issue 27): a grain network's equilibrium contacts, written by the test in
each format with the format's own conventions (each pair from both grains' sides, one side missing where MercuryDPM
skips a fixed particle, wall lines, MercuryDPM's y up, PeGS's tangential sense in either rotation), read back equal
the generic tables' reading of the same contacts pair by pair, give the same profiles, and bad input is one line."""

import json
import math
import subprocess
import sys

import numpy as np
import pytest

from fabricfit.cli import main
from fabricfit.io.coarse import profiles_from_contacts
from fabricfit.io.grains import read_contacts, read_grains
from fabricfit.io.mercury import read_data, read_fstat
from fabricfit.io.pegs import read_adjacency, read_positions
from fabricfit.io.sides import merge_sides
from fabricfit.kernels import Kernel
from fabricfit.validation import network as nw

ANGLE = 0.2
R = 0.5  # the network's grain radius


@pytest.fixture(scope="module")
def packing():
    """A jittered triangular layer (k_perp/k_par = 0.5, so tangential forces) under an oblique force, solved."""
    pk = nw.layer(nw.triangular(r=R), 16.0, 8.0, base="no-slip", disorder=nw.Disorder(jitter=0.03), seed=3)
    return pk, nw.solve(pk, force=1.0, angle=ANGLE)


@pytest.fixture(scope="module")
def reference(packing, tmp_path_factory):
    """The same contacts through the generic tables (ids = the network's rows), read by read_grains/read_contacts."""
    pk, res = packing
    folder = tmp_path_factory.mktemp("tables")
    d, _, _, _ = pk.branch()
    g = folder / "grains.csv"
    g.write_text(
        "id,x,y,radius\n" + "".join(f"{k},{float(x)!r},{float(y)!r},{R}\n" for k, (x, y) in enumerate(pk.positions))
    )
    c = folder / "contacts.csv"
    rows = [[pk.i[k], pk.j[k], *res.force[k], *d[k]] for k in range(pk.n_contacts)]
    c.write_text("i,j,fx,fy,bx,by\n" + "".join(",".join([str(r[0]), str(r[1])] + [repr(float(v)) for v in r[2:]])
                                                + "\n" for r in rows))  # fmt: skip
    grains = read_grains(g)
    return grains, read_contacts(c, grains)


def pairs(contacts, offset=0):
    """Each contact as (lower id, higher id) with the force on the lower-id grain and the branch from it, sorted."""
    ids_i, ids_j = contacts.grains.id[contacts.i] - offset, contacts.grains.id[contacts.j] - offset
    s = np.where(ids_i < ids_j, 1.0, -1.0)[:, None]
    lo, hi = np.minimum(ids_i, ids_j), np.maximum(ids_i, ids_j)
    order = np.lexsort((hi, lo))
    return np.stack([lo, hi], 1)[order], (s * contacts.force)[order], (s * contacts.branch)[order]


def assert_same_contacts(got, want, offset=0, rtol=1e-9):
    gi, gf, gb = pairs(got, offset)
    wi, wf, wb = pairs(want)
    np.testing.assert_array_equal(gi, wi)
    np.testing.assert_allclose(gf, wf, rtol=rtol, atol=rtol * np.abs(wf).max())
    np.testing.assert_allclose(gb, wb, rtol=rtol, atol=rtol)


def fixed_grains(pk):
    """Base grains MercuryDPM would hold fixed (their own lines skipped): no two of them in contact."""
    chosen = set()
    base = np.flatnonzero(pk.fixed.all(1))
    for g in base[np.argsort(pk.positions[base, 0])]:
        partners = set(pk.j[pk.i == g]) | set(pk.i[pk.j == g])
        if not partners & chosen:
            chosen.add(int(g))
    return chosen


# ----------------------------------------------------------------------------- MercuryDPM
def mercury_lines(pk, res, t, scale, fixed, zoom=1.0):
    """The .fstat lines of one snapshot, MercuryDPM's frame (y up): n from j towards i, force on i = fn n + ft t;
    the packing's positions scaled by ``zoom`` (the overlaps change, the normals not)."""
    out = [f"# {t} 1", "# -9 -9 0 9 1 0", f"# {R} {R} 0 0 0 0"]
    up = np.array([1.0, -1.0])
    d, length, _, _ = pk.branch()
    d, length = zoom * d, zoom * length
    for c in range(pk.n_contacts):
        f, dm = scale * res.force[c] * up, d[c] * up  # on i by j; the branch i -> j
        n = -dm / length[c]
        fn = f @ n
        tang = f - fn * n
        ft = math.hypot(*tang)
        tt = tang / ft if ft > 0 else np.zeros(2)
        cp = zoom * pk.positions[pk.i[c]] * up + dm / 2
        delta = 2 * R - length[c]
        for p, q, sign in ((pk.i[c], pk.j[c], 1.0), (pk.j[c], pk.i[c], -1.0)):
            if p not in fixed:  # MercuryDPM skips a fixed particle's line
                v = (*cp, 0, delta, 0, fn, ft, *(sign * n), 0, *(sign * tt), 0)
                out.append(f"{t} {p} {q} " + " ".join(repr(float(a)) for a in v))
    for g in np.flatnonzero(np.abs(res.reaction[:, :2]).max(1) > 0):  # the base's reactions: wall 0 (j = -1)
        if g not in fixed:
            fw = scale * res.reaction[g, :2] * up
            out.append(f"{t} {g} -1 0 0 0 0 0 {float(fw[1])!r} {float(abs(fw[0]))!r} 0 -1 0 {np.sign(fw[0])} 0 0")
    return out


def write_mercury(folder, pk, res, times=(0.5, 1.0), zooms=(1.0, 1.0)):
    """A .data (2D) and a .fstat with one snapshot per time, the forces at time t scaled by t, the positions by
    its zoom."""
    fixed = fixed_grains(pk)
    data, fstat = [], []
    for t, z in zip(times, zooms):
        data.append(f"{pk.n_grains} {t} -9 -1 9 9 ")
        data += [f"{float(z * x)!r} {float(-z * y)!r} 0 0 {R} 0 0 0" for x, y in pk.positions]  # y up
        fstat += mercury_lines(pk, res, t, t, fixed, z)
    (folder / "run.data").write_text("\n".join(data) + "\n")
    (folder / "run.fstat").write_text("\n".join(fstat) + "\n")
    return folder / "run.data", folder / "run.fstat"


@pytest.fixture(scope="module")
def mercury(packing, tmp_path_factory):
    return write_mercury(tmp_path_factory.mktemp("mercury"), *packing)


def test_mercury_equals_the_generic_tables_and_its_profiles(packing, reference, mercury):
    """Read with y_up, each pair once: the forces and branches of the tables, wall lines dropped and counted, the
    fixed grains' pairs from one side; an earlier time gives its own (halved) forces; the same profiles."""
    pk, res = packing
    gref, cref = reference
    grains = read_data(mercury[0], y_up=True)
    np.testing.assert_allclose(np.stack([grains.x, grains.y], 1), pk.positions, rtol=0, atol=1e-15)
    got = read_fstat(mercury[1], grains, y_up=True)
    assert_same_contacts(got, cref)
    fixed = fixed_grains(pk)
    assert got.one_sided == int(np.sum(np.isin(pk.i, list(fixed)) | np.isin(pk.j, list(fixed))))
    assert got.walls == int(np.sum(np.abs(res.reaction[:, :2]).max(1) > 0)) - len(fixed) and got.walls > 0
    assert got.snapshot == 1.0 and got.mismatch < 1e-12 and "wall contacts dropped" in got.note()
    half = read_fstat(mercury[1], read_data(mercury[0], y_up=True, time=0.5), y_up=True, time=0.5)
    np.testing.assert_allclose(pairs(half)[1], 0.5 * pairs(cref)[1], rtol=1e-9, atol=1e-12)
    load = int(res.loaded)
    kw = dict(kernel=Kernel("box", 1.0), x=np.arange(-6.0, 6.5, 1.0))
    a = profiles_from_contacts([got], load, [2.0, 3.5, 5.0], **kw)
    b = profiles_from_contacts([cref], load, [2.0, 3.5, 5.0], **kw)
    np.testing.assert_allclose(a.values, b.values, rtol=1e-9, atol=1e-12)
    np.testing.assert_allclose(a.force_passed, math.cos(ANGLE), rtol=1e-9)  # the load, passed at every depth


def test_mercury_periodic_wrap_takes_the_branch_from_the_contact(packing, tmp_path):
    """A contact whose far grain is listed at its own place across a periodic side: the branch is -(r_i + r_j -
    delta) n, not the centres' difference."""
    from fabricfit.io.grains import Grains

    g = Grains(np.arange(3), np.array([0.0, 9.6, 0.3]), np.array([0.0, 0.0, 1.0]), np.full(3, R))
    delta = 1.0 - 0.4  # grain 1 sits at x = 9.6 in a period of 10: its image 0.4 from grain 0, overlap 0.6
    lines = ["# 2 1", "# 0 0 0 10 10 0", "# 0.5 0.5 0 0 0 0", f"2 0 1 0 0 0 {delta} 0 0.3 0 1 0 0 0 0 0",
             f"2 1 0 0 0 0 {delta} 0 0.3 0 -1 0 0 0 0 0"]  # fmt: skip
    (tmp_path / "p.fstat").write_text("\n".join(lines) + "\n")
    c = read_fstat(tmp_path / "p.fstat", g)
    assert c.n == 1 and c.branch[0] == pytest.approx([-0.4, 0.0]) and c.force[0] == pytest.approx([0.3, 0.0])


def test_mercury_3d_monolayer_and_legacy_header(tmp_path):
    """A 3D .data of a monolayer (z = const) reads its x, y, r; a packing spread in z is refused; a legacy .fstat
    (``# time 0`` only) reads; the wall line's count is kept."""
    rows = ["2 0.1 0 0 0 2 2 1", "0.5 0.5 0.25 0 0 0 0.5 0 0 0 0 0 0 0", "1.4 0.5 0.25 0 0 0 0.5 0 0 0 0 0 0 0"]
    (tmp_path / "a.data").write_text("\n".join(rows) + "\n")
    g = read_data(tmp_path / "a.data")
    assert g.x.tolist() == [0.5, 1.4] and g.radius.tolist() == [0.5, 0.5] and g.source == "a.data@t=0.1"
    (tmp_path / "b.data").write_text("\n".join(rows[:2] + [rows[2].replace(" 0.25 ", " 0.75 ", 1)]) + "\n")
    with pytest.raises(ValueError, match="a 3D packing"):
        read_data(tmp_path / "b.data")
    lines = ["# 0.1 0", "0.1 0 1 0.95 0.5 0.25 0.1 0 2.0 0 -1 0 0 0 0 0",  # n from 1 towards 0: -x
             "0.1 1 0 0.95 0.5 0.25 0.1 0 2.0 0 1 0 0 0 0 0",
             "0.1 1 -2 0.95 0.5 0.25 0.1 0 2.0 0 0 1 0 0 0 0"]  # fmt: skip
    (tmp_path / "a.fstat").write_text("\n".join(lines) + "\n")
    c = read_fstat(tmp_path / "a.fstat", g)
    assert c.n == 1 and c.force[0] == pytest.approx([-2.0, 0.0]) and c.walls == 1 and c.one_sided == 0


def edit(path, dst, line, fn):
    """``dst``: ``path`` with its line number ``line`` (0-based, among the non-blank lines) changed by ``fn``."""
    lines = path.read_text().strip().split("\n")
    lines[line] = fn(lines[line])
    dst.write_text("\n".join(lines) + "\n")
    return dst


def field(k, new):
    def fn(s):
        sep = "," if "," in s else " "
        v = s.split(sep)
        v[k] = new(v[k]) if callable(new) else new
        return sep.join(v)

    return fn


def test_mercury_bad_input_is_one_line(packing, mercury, tmp_path):
    pk, _ = packing
    data, fstat = mercury
    grains = read_data(data, y_up=True, time=0.5)
    assert not {int(pk.i[0]), int(pk.j[0])} & fixed_grains(pk)  # the first contact is listed from both sides
    first = 3  # its first line (0-based; after the snapshot's three '#' lines): line 4
    bad = [
        (lambda: read_data(data, time=0.7), "no snapshot at time 0.7 (the file has 0.5, 1)"),
        (lambda: read_fstat(fstat, grains, time=0.3), "no snapshot at time 0.3"),
        (lambda: read_fstat(edit(fstat, tmp_path / "a.fstat", first, lambda s: s.rsplit(" ", 1)[0]), grains, time=0.5),
         "a.fstat:4: expected 16 columns"),
        (lambda: read_fstat(edit(fstat, tmp_path / "b.fstat", first, field(8, "nan")), grains, time=0.5),
         ":4: column fn: nan (not finite)"),
        (lambda: read_fstat(edit(fstat, tmp_path / "c.fstat", first, field(8, lambda v: repr(1.1 * float(v)))),
                            grains, time=0.5, y_up=True), "disagree"),
        (lambda: read_fstat(edit(fstat, tmp_path / "d.fstat", first, field(2, "9999")), grains, time=0.5),
         ":4: particle 9999 is not in the positions file"),
        (lambda: read_fstat(fstat, read_data(edit(data, tmp_path / "e.data", 1 + 40, field(0, lambda v: repr(
            float(v) + 0.2))), y_up=True, time=0.5), y_up=True, time=0.5), "not the same snapshot"),
        (lambda: read_data(edit(data, tmp_path / "f.data", 0, field(0, "999"))), "999 particles announced"),
        (lambda: read_data(edit(data, tmp_path / "g.data", 2, field(4, "x")), time=0.5),
         "g.data:3: column r: not a number"),
    ]  # fmt: skip
    for call, msg in bad:
        with pytest.raises(ValueError) as exc:
            call()
        assert msg in str(exc.value) and "\n" not in str(exc.value), (msg, str(exc.value))
    averaged = read_fstat(tmp_path / "c.fstat", grains, time=0.5, y_up=True, tolerance=0.5)
    assert 1e-6 < averaged.mismatch < 0.5
    off = pairs(averaged)[1] - pairs(read_fstat(fstat, grains, time=0.5, y_up=True))[1]
    fn = float(fstat.read_text().split("\n")[first].split()[8])
    assert np.count_nonzero(np.abs(off).max(1) > 1e-15) == 1  # the two sides averaged: half the edit
    assert np.hypot(*off.T).max() == pytest.approx(0.05 * abs(fn), rel=1e-9)


# ----------------------------------------------------------------------------- PeGS2
def write_pegs(folder, pk, res, sense="ccw", frames=(1, 2), forces=None, name="Adjacency_list.txt"):
    """particle_positions.txt (ids = rows + 1, y down as the image) and an adjacency list written from both sides in
    shuffled order: normal = compressive, tangential along n rotated by +90 deg ('ccw') or -90 deg ('cw'); the base's
    reactions as wall lines (id2 = -1); frame k's forces scaled by k / frames[-1]. ``forces``: (C, 2) (normal,
    tangential) to write instead of the network's."""
    d, length, _, _ = pk.branch()
    n = d / length[:, None]
    t = np.stack([-n[:, 1], n[:, 0]], 1) * (1.0 if sense == "ccw" else -1.0)
    if forces is None:
        forces = np.stack([-np.sum(res.force * n, 1), np.sum(res.force * t, 1)], 1)
    pos, adj = [], []
    rng = np.random.default_rng(5)
    for fr in frames:
        s = fr / frames[-1]
        pos += [f"{fr},{k + 1},{float(x)!r},{float(y)!r},{R},0" for k, (x, y) in enumerate(pk.positions)]
        rows = [f"{fr},{a + 1},{b + 1},{float(s * forces[c, 1])!r},{float(s * forces[c, 0])!r}"
                for c in range(pk.n_contacts) for a, b in ((pk.i[c], pk.j[c]), (pk.j[c], pk.i[c]))]  # fmt: skip
        rows += [f"{fr},{g + 1},-1,{float(s * res.reaction[g, 0])!r},{float(s * res.reaction[g, 1])!r}"
                 for g in np.flatnonzero(np.abs(res.reaction[:, :2]).max(1) > 0)]  # fmt: skip
        adj += [rows[k] for k in rng.permutation(len(rows))]
    (folder / "particle_positions.txt").write_text("\n".join(pos) + "\n")
    (folder / name).write_text("\n".join(adj) + "\n")
    return folder / "particle_positions.txt", folder / name


@pytest.mark.parametrize("sense", ["ccw", "cw"])
def test_pegs_finds_the_tangential_sense_and_equals_the_generic_tables(packing, reference, tmp_path, sense):
    """Written with either rotational sense, the force balance finds it: the true forces back, pair by pair, the
    same profiles; the wrong sense given by hand gives other forces; frame 1 its own (halved) forces."""
    pk, res = packing
    _, cref = reference
    ppath, apath = write_pegs(tmp_path, pk, res, sense)
    grains = read_positions(ppath)
    got = read_adjacency(apath, grains)
    assert got.tangential == sense and "found from the force balance" in got.tangential_how
    assert_same_contacts(got, cref, offset=1)
    assert got.walls == int(np.sum(np.abs(res.reaction[:, :2]).max(1) > 0)) and got.one_sided == 0
    wrong = read_adjacency(apath, grains, tangential="cw" if sense == "ccw" else "ccw")
    assert np.abs(pairs(wrong, 1)[1] - pairs(cref)[1]).max() > 0.01
    early = read_adjacency(apath, read_positions(ppath, frame=1), frame=1)
    np.testing.assert_allclose(pairs(early, 1)[1], 0.5 * pairs(cref)[1], rtol=1e-9, atol=1e-12)
    kw = dict(kernel=Kernel("box", 1.0), x=np.arange(-6.0, 6.5, 1.0))
    a = profiles_from_contacts([got], int(res.loaded) + 1, [2.0, 3.5, 5.0], **kw)
    b = profiles_from_contacts([cref], int(res.loaded), [2.0, 3.5, 5.0], **kw)
    np.testing.assert_allclose(a.values, b.values, rtol=1e-9, atol=1e-12)


def test_pegs_ambiguous_sense_is_refused_and_no_tangential_force_needs_none(packing, reference, tmp_path):
    """Forces out of balance (random, each pair's two sides consistent): neither sense is better, refused unless
    given; no tangential force at all: no sense needed, the normal forces read back."""
    pk, res = packing
    _, cref = reference
    rng = np.random.default_rng(2)
    ppath, apath = write_pegs(tmp_path, pk, res, forces=np.abs(rng.normal(size=(pk.n_contacts, 2))), frames=(1,))
    with pytest.raises(ValueError, match=r"tangential sense is ambiguous: .* pass tangential='ccw' or 'cw'") as exc:
        read_adjacency(apath, read_positions(ppath))
    assert "\n" not in str(exc.value)
    assert read_adjacency(apath, read_positions(ppath), tangential="cw").tangential == "cw"
    d, length, _, _ = pk.branch()
    n = d / length[:, None]
    fn = -np.sum(res.force * n, 1)
    ppath, apath = write_pegs(tmp_path, pk, res, forces=np.stack([fn, np.zeros_like(fn)], 1), frames=(1,))
    got = read_adjacency(apath, read_positions(ppath))
    assert got.tangential is None and "zero" in got.tangential_how
    order = np.lexsort((np.maximum(pk.i, pk.j), np.minimum(pk.i, pk.j)))  # pairs()'s order of the network's
    b = pairs(cref)[2]  # from the lower id to the higher
    np.testing.assert_allclose(pairs(got, 1)[1], -fn[order, None] * b / np.hypot(*b.T)[:, None], rtol=1e-9,
                               atol=1e-12)  # fmt: skip


def test_pegs_bad_input_is_one_line(packing, tmp_path):
    pk, res = packing
    ppath, apath = write_pegs(tmp_path, pk, res, frames=(1,))
    grains = read_positions(ppath)
    lines = apath.read_text().strip().split("\n")
    k = next(m for m, s in enumerate(lines) if int(s.split(",")[2]) > 0)  # a grain-grain line
    a, b = lines[k].split(",")[1:3]
    partner = next(m for m, s in enumerate(lines) if s.split(",")[1:3] == [b, a])
    bad = [
        (lambda: read_positions(ppath, frame=7), "no frame 7 (the file has 1)"),
        (lambda: read_adjacency(apath, grains, frame=3), "no frame 3"),
        (lambda: read_adjacency(edit(apath, tmp_path / "a.txt", k, lambda s: s.rsplit(",", 1)[0]), grains),
         f"a.txt:{k + 1}: expected 5 fields"),
        (lambda: read_adjacency(edit(apath, tmp_path / "b.txt", k, field(4, "NaN")), grains),
         f"b.txt:{k + 1}: column normal_force: NaN (not finite)"),
        (lambda: read_adjacency(edit(apath, tmp_path / "c.txt", k, field(4, lambda v: repr(1.2 * float(v) + 0.01))),
                                grains, tolerance=1e-6), "disagree"),
        (lambda: read_adjacency(edit(apath, tmp_path / "e.txt", k, field(4, lambda v: repr(9.0 * float(v) + 1.0))),
                                grains), "disagree"),
        (lambda: read_adjacency(edit(apath, tmp_path / "d.txt", partner, field(1, "9999")), grains),
         f"d.txt:{partner + 1}: grain 9999 is not in the positions file"),
        (lambda: read_adjacency(apath, grains, tangential="left"), "tangential must be 'ccw', 'cw' or None"),
        (lambda: read_positions(edit(ppath, tmp_path / "p.txt", 3, field(1, "2.5"))), "column id: 2.5 is not an"),
    ]  # fmt: skip
    for call, msg in bad:
        with pytest.raises(ValueError) as exc:
            call()
        assert msg in str(exc.value) and "\n" not in str(exc.value), (msg, str(exc.value))
    averaged = read_adjacency(tmp_path / "c.txt", grains)  # the photoelastic case: sides averaged by default
    assert 1e-3 < averaged.mismatch < 0.5 and averaged.tangential == "ccw"


# ----------------------------------------------------------------------------- the command line
def run_cli(*args):
    return subprocess.run([sys.executable, "-m", "fabricfit", *args], capture_output=True, text=True)


def test_cli_profiles_from_mercury_and_pegs(packing, reference, mercury, tmp_path):
    """``fabricfit profiles --format mercury --y-up`` writes the profiles of the generic tables' contacts; ``--format
    pegs`` prints the sense it found and why; a time not in the files is one line, exit 2, nothing written."""
    pk, res = packing
    _, cref = reference
    out = tmp_path / "m.csv"
    r = run_cli("profiles", *map(str, mercury), "--format", "mercury", "--y-up", "--load-grain", str(res.loaded),
                "--depths", "2,4", "--out", str(out))  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "wall contacts dropped" in r.stdout and "pairs listed from one side only" in r.stdout
    rows = [s for s in out.read_text().splitlines() if not s.startswith("#")]
    assert rows[0] == "depth,x,sigma_yy"
    want = profiles_from_contacts([cref], int(res.loaded), [2.0, 4.0], kernel=Kernel("box", 1.0))
    got = {(d, x): v for d, x, v in (map(float, s.split(",")) for s in rows[1:])}
    for k, d in enumerate(want.depths):
        np.testing.assert_allclose([got[(d, x)] for x in want.x], want.values[k], rtol=1e-9, atol=1e-12)
    assert json.loads(out.with_suffix(".json").read_text())["measurement"]["force_passed"] == pytest.approx(
        [math.cos(ANGLE)] * 2, rel=1e-9)  # fmt: skip
    ppath, apath = write_pegs(tmp_path, pk, res, "cw")
    r = run_cli("profiles", str(ppath), str(apath), "--format", "pegs", "--load-grain", str(res.loaded + 1),
                "--depths", "2,4", "--frame", "1")  # fmt: skip
    assert r.returncode == 0 and "tangential sense cw: found from the force balance" in r.stdout, r.stderr
    bad = tmp_path / "bad.csv"
    for extra, msg in (("--time=0.7", "no snapshot at time 0.7"),):
        r = run_cli("profiles", *map(str, mercury), "--format", "mercury", "--y-up", "--load-grain",
                    str(res.loaded), "--depths", "2", extra, "--out", str(bad))  # fmt: skip
        assert r.returncode == 2 and msg in r.stderr and len(r.stderr.strip().splitlines()) == 1, r.stderr
        assert not bad.exists()


def test_mercury_reference_on_the_grains_of_its_own_snapshot(packing, tmp_path):
    """``--reference`` at another time is checked against the grains file's snapshot at that time, whose overlaps
    differ from the loaded one's by ~1e-3 (a load's increment), not against the loaded snapshot's centres."""
    pk, res = packing
    data, fstat = write_mercury(tmp_path, pk, res, zooms=(1.001, 1.0))
    ref = tmp_path / "ref.fstat"
    ref.write_text(fstat.read_text())
    out = tmp_path / "inc.csv"
    args = ["profiles", str(data), str(fstat), "--format", "mercury", "--y-up", "--load-grain", str(res.loaded),
            "--depths", "2,4", "--reference", str(ref), "--reference-time", "0.5", "--out", str(out)]  # fmt: skip
    assert main(args) == 0
    passed = json.loads(out.with_suffix(".json").read_text())["measurement"]["force_passed"]
    assert passed == pytest.approx([0.5 * math.cos(ANGLE)] * 2, rel=1e-6)  # loaded minus reference: half the load


def test_far_pairs_and_wall_lines_are_named_by_their_line(tmp_path):
    """A pair too far apart to touch is refused at its line in the format's words (not by a merged contact's index
    with a table's advice); a PeGS wall line of an unknown grain names its line."""
    (tmp_path / "pos.txt").write_text("1,1,0,0,0.5,0\n1,2,1,0,0.5,0\n1,3,5,0,0.5,0\n")
    adj = ["1,1,2,0,1", "1,2,1,0,1", "1,2,3,0,1", "1,3,2,0,1", "1,7,-1,0,1"]
    (tmp_path / "adj.txt").write_text("\n".join(adj) + "\n")
    grains = read_positions(tmp_path / "pos.txt")
    with pytest.raises(ValueError, match=r"^adj\.txt:5: grain 7 is not in the positions file"):
        read_adjacency(tmp_path / "adj.txt", grains)
    (tmp_path / "adj.txt").write_text("\n".join(adj[:4]) + "\n")
    with pytest.raises(ValueError, match=r"^adj\.txt:3: the contact \(2, 3\): its branch is 4 long") as exc:
        read_adjacency(tmp_path / "adj.txt", grains)
    assert "centres in pos.txt@frame=1" in str(exc.value) and "LAMMPS" not in str(exc.value)
    (tmp_path / "f.data").write_text("2 1 0 0 9 9\n0 0 0 0 0.5 0 0 0\n5 0 0 0 0.5 0 0 0\n")
    (tmp_path / "f.fstat").write_text("# 1 0\n1 0 1 0 0 0 -3 0 1 0 -1 0 0 0 0 0\n1 1 0 0 0 0 -3 0 1 0 1 0 0 0 0 0\n")
    with pytest.raises(ValueError, match=r"^f\.fstat:2: the contact \(0, 1\): its branch is 4 long.* overlap delta"):
        read_fstat(tmp_path / "f.fstat", read_data(tmp_path / "f.data"))


def test_snapshot_and_tolerance_arguments_are_checked_alike(packing, mercury, tmp_path):
    pk, res = packing
    ppath, apath = write_pegs(tmp_path, pk, res, frames=tuple(range(1, 11)))
    grains = read_positions(ppath, frame=np.int64(3))
    assert grains.source == "particle_positions.txt@frame=3"
    bad = [
        (lambda: read_positions(ppath, frame=math.inf), ValueError, "frame must be finite, got inf"),
        (lambda: read_positions(ppath, frame=math.nan), ValueError, "frame must be finite, got nan"),
        (lambda: read_positions(ppath, frame="1"), TypeError, "frame must be an integer, got '1'"),
        (lambda: read_adjacency(apath, grains, frame=1.5), ValueError, "frame must be an integer, got 1.5"),
        (lambda: read_positions(ppath, frame=11), ValueError, "no frame 11 (the file has 1, 2, 3, 4, 5, 6, 7, 8, ..., "
         "10 (10 in all))"),
        (lambda: read_adjacency(apath, grains, frame=3, tolerance=math.nan), ValueError, "tolerance must be finite"),
        (lambda: merge_sides(grains, [1], [2], [[0.0, 1.0]], [1], label="x", source="x", tolerance="x"), TypeError,
         "tolerance must be a real number, got 'x'"),
        (lambda: read_data(mercury[0], time="0.5"), TypeError, "time must be a real number, got '0.5'"),
        (lambda: read_fstat(mercury[1], read_data(mercury[0]), time=math.nan), ValueError, "time must be finite"),
    ]  # fmt: skip
    for call, kind, msg in bad:
        with pytest.raises(kind) as exc:
            call()
        assert msg in str(exc.value) and "\n" not in str(exc.value), (msg, str(exc.value))


def test_each_file_is_read_once_per_command_and_again_when_it_changes(packing, tmp_path, monkeypatch, capsys):
    """The snapshot readers scan a file for its snapshots and then read one, for several contact files: one read
    of each file per command (``profiles --format mercury`` / ``pegs``); outside a command nothing is kept, so a file
    edited in place (the same size, within the file system's clock tick) is read anew."""
    import pathlib

    pk, res = packing
    reads = {}
    original = pathlib.Path.read_bytes

    def counted(self):
        reads[self.name] = reads.get(self.name, 0) + 1
        return original(self)

    monkeypatch.setattr(pathlib.Path, "read_bytes", counted)
    data, fstat = write_mercury(tmp_path, pk, res)
    args = ["--format", "mercury", "--y-up", "--load-grain", str(res.loaded), "--depths", "2,4"]
    assert main(["profiles", str(data), str(fstat), *args, "--out", str(tmp_path / "m.csv")]) == 0
    assert reads == {"run.data": 1, "run.fstat": 1}
    ppath, apath = write_pegs(tmp_path, pk, res, "cw")
    reads.clear()
    args = ["--format", "pegs", "--load-grain", str(res.loaded + 1), "--depths", "2,4", "--frame", "1"]
    assert main(["profiles", str(ppath), str(apath), *args, "--out", str(tmp_path / "p.csv")]) == 0
    assert reads == {"particle_positions.txt": 1, "Adjacency_list.txt": 1}
    before = read_positions(ppath, frame=1)
    text = ppath.read_text()
    ppath.write_text(text.replace(f",{R},0\n", f",{R + 0.1},0\n", 1))  # one radius: the same size, at once
    assert read_positions(ppath, frame=1).radius[0] == pytest.approx(before.radius[0] + 0.1)  # outside a command
    capsys.readouterr()
