"""The discrete grain network (fabricfit.validation.network): homogenisation, layer experiment, zero modes,
continuum agreement and the bundled example data.

Every check compares with a closed form, an invariant or an independent computation: the spring
network's effective stiffness against the library's closed-form M (paper eq. "compliance"), the
fabric of a lattice against Fabric.lattice, forces and torques against equilibrium, the layer
profiles against the spectral continuum solve.
"""

import importlib.util
import json
import math
import pathlib

import numpy as np
import pytest

import fabricfit as ff
import fabricfit.validation.network as net

ROOT = pathlib.Path(__file__).resolve().parents[2]

R_VALUES = (0.05, 0.3, 2.0 / 3.0, 0.9)


lattices = net.reference_lattices


def rel(a, b):
    return np.linalg.norm(np.asarray(a) - np.asarray(b)) / np.linalg.norm(np.asarray(b))


# ----------------------------------------------------------------------------- homogenisation
@pytest.mark.parametrize("r", R_VALUES)
def test_homogenisation_equals_closed_form_M(r):
    for lat in lattices(r):
        cell = net.unit_cell(lat)
        fab = net.fabric(cell)
        assert bool(ff.is_admissible(fab)), lat.name  # two-direction lattices sit on the boundary
        assert bool(ff.fabric.is_stable(fab)), lat.name
        m_net = net.effective_stiffness(cell, relax="rotations")
        m_th = np.asarray(ff.stiffness(fab))
        assert rel(m_net, m_th) <= 1e-10, (lat.name, r, rel(m_net, m_th))
        # the relaxed rotation is the paper's reorientation (eq. "angle")
        e = np.array([0.3, -0.2, 0.5])
        _, theta = net.homogenise(cell, e, relax="rotations")
        assert theta[0] == pytest.approx(float(ff.fabric.reorientation(fab, e)), abs=1e-14)


def test_lattice_fabric_normalisation():
    """Each contact counted once per unit area: a unit cell with n families of unit bonds (k_par = 1)
    has mu_P = (1-r) sum_f delta(a - a_f), i.e. Fabric.lattice (which puts kb0 = w per delta *pair*)
    with weights (1-r)/2 per family."""
    r = 0.3
    for lat, angles, area in [
        (net.square(0.37, r), [0.37, 0.37 + math.pi / 2], 1.0),
        (net.triangular(0.2, r), [0.2, 0.2 + math.pi / 3, 0.2 + 2 * math.pi / 3], math.sqrt(3) / 2),
    ]:
        got = np.asarray(net.fabric(net.unit_cell(lat)).to_array())
        want = np.asarray(ff.Fabric.lattice(angles, weights=(1 - r) / (2 * area), r=r).to_array())
        np.testing.assert_allclose(got, want, atol=1e-14)


def test_supercell_full_relaxation_equals_unit_cell():
    """A periodic 4x4 supercell with every translation and rotation relaxed gives the unit-cell M
    (one grain per cell: the theory is exact), with the gear mode pinned where it exists."""
    for lat in (
        net.triangular(0.1, 0.3),
        net.rhombic(math.radians(80.0), r=0.2),
        net.square(0.0, 0.3, k_par=(1.0, 0.5)),
    ):
        m1 = net.effective_stiffness(lat)
        m2 = net.effective_stiffness(net.periodic_cell(lat, 4, 4), relax="all")
        assert rel(m2, m1) <= 1e-10, lat.name


@pytest.mark.parametrize("r", (0.1, 0.5))
def test_negative_control_frozen_rotations(r):
    """Freezing rotations breaks the equality exactly when the torque-balance rotation is non-zero:
    an anisotropic Q (rhombic, two bond stiffnesses), not the uniform square or triangular lattices."""
    for lat in (
        net.rhombic(math.radians(75.0), r=r),
        net.square(0.0, r, k_par=(1.0, 0.4)),
        net.square(0.3, r, k_par=(1.0, 2.5)),
    ):
        m_th = np.asarray(ff.stiffness(net.fabric(net.unit_cell(lat))))
        assert rel(net.effective_stiffness(lat, relax="none"), m_th) > 1e-3, lat.name
    for lat in (net.square(0.0, r), net.square(0.37, r), net.triangular(0.2, r)):
        m_th = np.asarray(ff.stiffness(net.fabric(net.unit_cell(lat))))
        assert rel(net.effective_stiffness(lat, relax="none"), m_th) <= 1e-10, lat.name


def test_frictionless_limit_r0():
    """k_perp = 0: rotations carry no torque; the frozen-rotation cell gives M of the P-only fabric."""
    lat = net.rhombic(math.radians(80.0), r=0.0)
    fab = net.fabric(net.unit_cell(lat))
    assert rel(net.effective_stiffness(lat, relax="none"), np.asarray(ff.stiffness(fab))) <= 1e-10
    with pytest.raises(net.ZeroModeError, match="rotation"):
        net.effective_stiffness(lat, relax="rotations")


# ----------------------------------------------------------------------------- contact mechanics
def small_layer(lat=None, **kw):
    lat = net.square(math.pi / 4, 0.3) if lat is None else lat
    return net.layer(lat, kw.pop("width", 24.0), kw.pop("thickness", 10.0), **kw)


def test_rigid_motion_costs_nothing_and_energy_matches_K():
    """A rigid rotation u = w z x x, theta = w (and a translation) leaves every delta = 0: this pins the
    sign of the l theta t term. And 1/2 U^T K U equals the spring energy summed contact by contact."""
    p = small_layer(disorder=net.Disorder(jitter=0.1, stiffness=0.3), seed=5)
    w, c = 0.01, np.array([0.3, -0.7])
    pos = p.positions
    u = w * np.stack([-pos[:, 1], pos[:, 0]], axis=1) + c
    f = net.contact_forces(p, u, np.full(p.n_grains, w))
    assert np.max(np.abs(f)) < 1e-15
    rng = np.random.default_rng(0)
    U = rng.normal(size=(p.n_grains, 3))
    k = net.stiffness_matrix(p)
    _, length, n, t = p.branch()
    du = U[p.j, :2] - U[p.i, :2]
    dn = np.sum(du * n, 1)
    dt = np.sum(du * t, 1) - p.lever_i * U[p.i, 2] - p.lever_j * U[p.j, 2]
    energy = 0.5 * np.sum(p.k_par * dn**2 + p.k_perp * dt**2)
    assert 0.5 * U.ravel() @ (k @ U.ravel()) == pytest.approx(energy, rel=1e-12)


def test_layer_equilibrium_of_every_grain():
    """Contact forces (tension f on i, -f on j) and torques l (f.t) balance the load on every free grain."""
    for lat, base in ((net.square(math.pi / 4, 0.3), "no-slip"), (net.triangular(0.0, 0.2), "frictionless")):
        p = small_layer(lat, base=base, disorder=net.Disorder(jitter=0.05, stiffness=0.2), seed=2)
        res = net.solve(p, force=1.3, angle=0.2)
        _, _, n, t = p.branch()
        tot = np.zeros((p.n_grains, 3))
        np.add.at(tot[:, :2], p.i, res.force)
        np.add.at(tot[:, :2], p.j, -res.force)
        ft = np.sum(res.force * t, 1)
        np.add.at(tot[:, 2], p.i, p.lever_i * ft)
        np.add.at(tot[:, 2], p.j, p.lever_j * ft)
        tot[res.loaded, :2] += res.load
        tot += res.reaction
        assert np.max(np.abs(tot)) < 1e-11
        # the base carries the whole load
        np.testing.assert_allclose(res.reaction[:, :2].sum(0), -np.array(res.load), atol=1e-11)


def test_row_force_balance():
    """Every interior row integrates to P cos(angle), the top row to half of it (exact on lattice sites,
    whatever the stiffnesses); every horizontal cut passes P cos(angle), also with jittered positions."""
    for lat in (net.square(math.pi / 4, 0.2), net.triangular(0.0, 0.5), net.square(0.0, 0.4, k_par=(1.0, 0.5))):
        for periodic in (False, True):
            p = small_layer(lat, periodic=periodic, disorder=net.Disorder(stiffness=0.3, remove=0.05), seed=1)
            res = net.solve(p, force=2.0, angle=0.3)
            prof = net.row_profiles(p, res)
            sums = np.array([np.sum(pr.sigma_yy) * p.row_step for pr in prof])
            np.testing.assert_allclose(sums[1:], 2.0 * math.cos(0.3), rtol=1e-10)
            assert sums[0] == pytest.approx(math.cos(0.3), rel=1e-10)
            p = small_layer(lat, periodic=periodic, disorder=net.Disorder(jitter=0.05, stiffness=0.3), seed=1)
            res = net.solve(p, force=2.0, angle=0.3)
            for depth in (0.31 * p.row_spacing, 3.5 * p.row_spacing, p.info["thickness"] - 0.4 * p.row_spacing):
                _, fy = net.cut_profile(p, res, depth)
                assert fy.sum() == pytest.approx(2.0 * math.cos(0.3), rel=1e-10)


def test_mirror_symmetry():
    for lat in (net.square(math.pi / 4, 0.2), net.triangular(0.0, 0.5), net.rhombic(math.radians(80.0), r=0.3)):
        p = small_layer(lat)
        res = net.solve(p)
        x, y = p.site[:, 0], p.site[:, 1]
        key = {(round(a, 6), round(b, 6)): g for g, (a, b) in enumerate(zip(x, y))}
        mirror = np.array([key[(round(-a, 6), round(b, 6))] for a, b in zip(x, y)])
        scale = np.max(np.abs(res.u))
        np.testing.assert_allclose(res.u[mirror, 0], -res.u[:, 0], atol=1e-12 * scale)
        np.testing.assert_allclose(res.u[mirror, 1], res.u[:, 1], atol=1e-12 * scale)
        np.testing.assert_allclose(res.theta[mirror], -res.theta, atol=1e-12 * scale)  # mirror flips rotation sense
        s = net.grain_stress(p, res)[:, 1]
        np.testing.assert_allclose(s[mirror], s, atol=1e-12 * np.max(np.abs(s)))


def test_linearity_in_the_force():
    p = small_layer(net.triangular(0.0, 0.3), disorder=net.Disorder(jitter=0.1, stiffness=0.3, remove=0.05), seed=7)
    r1 = net.solve(p, force=1.0, angle=0.0)
    r2 = net.solve(p, force=-2.5, angle=0.0)
    rh = net.solve(p, force=1.0, angle=math.pi / 2)
    ro = net.solve(p, force=1.7, angle=0.4)
    np.testing.assert_allclose(r2.u, -2.5 * r1.u, rtol=0, atol=1e-12 * np.abs(r1.u).max())
    np.testing.assert_allclose(r2.force, -2.5 * r1.force, rtol=0, atol=1e-12 * np.abs(r1.force).max())
    comb = 1.7 * (math.cos(0.4) * r1.theta + math.sin(0.4) * rh.theta)
    np.testing.assert_allclose(ro.theta, comb, rtol=0, atol=1e-12 * np.abs(comb).max())


def test_seeded_disorder_reproducible():
    d = net.Disorder(remove=0.1, stiffness=0.3, jitter=0.1)
    a = small_layer(disorder=d, seed=11)
    b = small_layer(disorder=d, seed=11)
    c = small_layer(disorder=d, seed=12)
    for f in ("positions", "i", "j", "k_par", "k_perp"):
        np.testing.assert_array_equal(getattr(a, f), getattr(b, f))
    assert not np.array_equal(a.positions, c.positions)
    np.testing.assert_array_equal(net.solve(a).force, net.solve(b).force)
    # bond removal honoured, every grain keeps >= 3 contacts where it had more
    full = small_layer()
    assert a.n_contacts == full.n_contacts - round(0.1 * full.n_contacts)


# ----------------------------------------------------------------------------- zero modes
def test_zero_modes_are_detected():
    # gear mode: square lattice on a frictionless wall (base rotations free)
    with pytest.raises(net.ZeroModeError, match="gear mode"):
        net.solve(small_layer(base="frictionless"))
    # ... which the non-bipartite triangular lattice does not have
    net.solve(small_layer(net.triangular(0.0, 0.3), base="frictionless"))
    # k_perp = 0: rotations are free
    with pytest.raises(net.ZeroModeError, match="rotation"):
        net.solve(small_layer(net.square(math.pi / 4, 0.0)))
    # ... and with rotations frozen the central-force square lattice is itself a mechanism
    with pytest.raises(net.ZeroModeError, match="mechanism"):
        net.solve(small_layer(net.square(math.pi / 4, 0.0)), rotations=False)
    # heavy dilution: chains of two-contact grains
    p = small_layer(net.triangular(0.0, 0.3), disorder=net.Disorder(remove=0.45, min_contacts=2), seed=1)
    with pytest.raises(net.ZeroModeError, match="mechanism"):
        net.solve(p)
    # periodic supercell of a bipartite lattice without pinning: the gear mode is reported
    with pytest.raises(net.ZeroModeError, match="gear mode"):
        net.effective_stiffness(net.periodic_cell(net.square(0.0, 0.3), 4, 4), relax="all", pin_gear=False)


def test_zero_mode_message_is_one_line():
    with pytest.raises(net.ZeroModeError) as e:
        net.solve(small_layer(base="frictionless"))
    assert "\n" not in str(e.value) and str(e.value).startswith("singular network")


# ----------------------------------------------------------------------------- continuum vs network
def test_small_continuum_vs_network():
    """45 deg square (r = 0.3, 0.1) and triangular lattices, 80 d wide, ~20 d thick, no-slip base:
    per-grain rows vs the continuum Layer of the network's own fabric (cell-width sensor),
    |x| <= 20. Measured: square <= 0.3 % (r = 0.3) and <= 0.9 % (r = 0.1) at depth >= 5; triangular
    3.9 / 1.9 / 1.4 % at depth 5 / 10 / 15 (a surface depth shift of ~0.27 d, see the benchmark).
    A wrong fabric (isotropic, or turned by 45 deg) or a 3x thicker layer misses by >= 3x the tolerance."""
    cases = [
        (net.square(math.pi / 4, 0.3), [0.01, 0.01, 0.01], True),
        (net.square(math.pi / 4, 0.1), [0.02, 0.01, 0.01], True),
        (net.triangular(0.0, 0.5), [0.06, 0.03, 0.025], False),
    ]
    for lat, tol, strict in cases:
        p = net.layer(lat, 80.0, 20.0)
        prof = net.row_profiles(p, net.solve(p))
        rows = [prof[int(round(d / p.row_spacing))] for d in (5.0, 10.0, 15.0)]
        out = net.continuum_rows(p, rows, sensor_width=p.row_step, xmax=20.0, rtol=1e-5)
        errs = [rel(a, c) for _, a, c in out]
        assert all(e <= t for e, t in zip(errs, tol)), (lat.name, errs)
        if strict:  # the comparison can fail: a wrong fabric, its anisotropy turned by 45 deg, or h/2
            for wrong in (ff.Fabric.isotropic(1.0, 1.0), net.fabric(p).rotate(math.pi / 4)):
                w = net.continuum_rows(p, rows, fabric=wrong, sensor_width=p.row_step, xmax=20.0, rtol=1e-5)
                assert rel(w[-1][1], w[-1][2]) > 3 * tol[-1]
            half = ff.Layer(3 * p.info["thickness"], "no-slip", 1.0, 0.0, None, p.row_step)
            w = net.continuum_rows(p, rows, scene=half, xmax=20.0, rtol=1e-5)
            assert rel(w[-1][1], w[-1][2]) > 3 * tol[-1]


# ----------------------------------------------------------------------------- example data
def _script():
    spec = importlib.util.spec_from_file_location("make_example_data", ROOT / "scripts" / "make_example_data.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def _same_json(a, b, rtol=1e-12):
    """JSON values equal, floats to ``rtol`` (the last digits of a float depend on the machine's BLAS)."""
    if isinstance(a, float) and isinstance(b, float):
        return a == b or abs(a - b) <= rtol * max(abs(a), abs(b))
    if isinstance(a, dict) and isinstance(b, dict):
        return a.keys() == b.keys() and all(_same_json(a[k], b[k], rtol) for k in a)
    if isinstance(a, list) and isinstance(b, list):
        return len(a) == len(b) and all(_same_json(u, v, rtol) for u, v in zip(a, b))
    return a == b


def test_example_data_regenerates(tmp_path):
    """The script rebuilds every bundled dataset: the same points and metadata, every number to 1e-12 of the
    profile's peak (bit for bit on the machine that made them; a CPU with other BLAS kernels differs in the last
    digits, 5e-16 absolute on a tail value of 1e-5)."""
    mod = _script()
    data = ROOT / "fabricfit" / "io" / "data"
    assert len(mod.DATASETS) >= 2
    for name in mod.DATASETS:
        pooled = mod.make(name, tmp_path)
        new, old = (ff.Profiles.from_csv(folder / f"{name}.csv") for folder in (tmp_path, data))
        assert new.n_points == old.n_points and np.array_equal(new.depth, old.depth) and np.array_equal(new.x, old.x)
        scale = np.max(np.abs(old.sigma_yy))  # tail values are differences: 1e-12 of the profile's peak
        np.testing.assert_allclose(new.sigma_yy, old.sigma_yy, rtol=1e-12, atol=1e-12 * scale)
        np.testing.assert_allclose(new.sigma_err, old.sigma_err, rtol=1e-12, atol=1e-12 * scale)
        new_lines, old_lines = ((f / f"{name}.csv").read_text().splitlines() for f in (tmp_path, data))
        assert new_lines[:2] == old_lines[:2]  # the comment and the header
        sides = [json.loads((f / f"{name}.json").read_text()) for f in (tmp_path, data)]
        assert _same_json(*sides), name
        side = sides[1]
        fab = ff.Fabric.from_contacts(**pooled)
        for k, v in side["fabric"].items():
            assert _same_json(v, float(np.asarray(getattr(fab, k)))), (name, k)
        assert bool(ff.is_admissible(ff.Fabric(**{k: np.float64(v) for k, v in side["fabric"].items()})))
    # independently of the script's pooling: an ordered dataset's fabric is that of a freshly built layer
    spec = mod.DATASETS["triangular_r0.5"]
    p = net.layer(net.triangular(0.0, spec["r"]), spec["width"], spec["thickness"])
    side = json.loads((data / "triangular_r0.5.json").read_text())
    np.testing.assert_allclose(
        [side["fabric"][k] for k in ff.fabric.FIELDS], np.asarray(net.fabric(p).to_array()), rtol=0, atol=1e-15
    )
    # ... which is the triangular lattice's: isotropic, kb0 = (1 - r) * 3 / (2 A), A = sqrt(3)/2
    assert side["fabric"]["kb0"] == pytest.approx((1 - spec["r"]) * 3 / math.sqrt(3), rel=1e-12)
    assert abs(side["fabric"]["kb3"]) < 1e-14 and abs(side["fabric"]["kb1"]) < 1e-14


def test_example_data_format():
    data = ROOT / "fabricfit" / "io" / "data"
    names = sorted(f.stem for f in data.glob("*.csv"))
    assert len(names) >= 2
    for name in names:
        path = data / f"{name}.csv"
        assert path.stat().st_size < 200_000
        lines = [ln for ln in path.read_text().splitlines() if not ln.startswith("#")]
        assert lines[0] == "depth,x,sigma_yy,sigma_err"
        arr = np.array([[float(v) for v in ln.split(",")] for ln in lines[1:]])
        assert len(np.unique(arr[:, 0])) >= 4 and np.all(arr[:, 3] > 0)
        side = json.loads((data / f"{name}.json").read_text())
        assert set(side) >= {"name", "description", "units", "scene", "grain_diameter", "fabric", "generator"}
        assert side["scene"]["type"] == "layer" and side["scene"]["base"] in ("no-slip", "frictionless")
        assert set(side["fabric"]) == {"k0", "k1", "k2", "kb0", "kb1", "kb2", "kb3", "kb4"}
        assert set(side["generator"]) >= {"command", "seed", "lattice", "r", "disorder", "noise"}
        # sigma_err follows the stated model on the noise-free values (3 % relative, absolute floor)
        rel_, floor = side["generator"]["noise"]["relative"], side["generator"]["noise"]["floor"]
        assert np.all(arr[:, 3] >= floor)
        if side["generator"]["realisations"] == 1:
            assert np.all(arr[:, 3] <= np.sqrt((rel_ * (np.abs(arr[:, 2]) + 5 * arr[:, 3])) ** 2 + floor**2))


def test_example_data_match_continuum_within_noise():
    """Reading only the bundled files (CSV + sidecar scene and fabric), the continuum model explains an
    ordered dataset to chi^2/N ~ 1: the data, the declared scene and the declared fabric agree."""
    data = ROOT / "fabricfit" / "io" / "data"
    name = "square45_r0.1"
    side = json.loads((data / f"{name}.json").read_text())
    lines = [ln for ln in (data / f"{name}.csv").read_text().splitlines() if not ln.startswith("#")][1:]
    arr = np.array([[float(v) for v in ln.split(",")] for ln in lines])
    sc = side["scene"]
    scene = ff.Layer(sc["thickness"], sc["base"], sc["force"], sc["angle"], sc["load_width"], sc["sensor_width"])
    fab = ff.Fabric(**{k: np.float64(v) for k, v in side["fabric"].items()})
    xr = np.round(arr[:, 1], 9)  # sites of different rows agree to rounding only
    xs, depths = np.unique(xr), np.unique(arr[:, 0])
    pad = np.full(-(-xs.size // 128) * 128 - xs.size, xs[-1])  # the shape continuum_rows uses: one compilation
    c = np.asarray(ff.sigma_yy(fab, scene, np.concatenate([xs, pad]), depths, rtol=1e-5))
    model = c[np.searchsorted(depths, arr[:, 0]), np.searchsorted(xs, xr)]
    chi2 = np.mean(((arr[:, 2] - model) / arr[:, 3]) ** 2)
    assert 0.7 < chi2 < 1.5, chi2
    # the double peak is in the data: the centre sits well below the maximum at 20 and 30 d
    for d in depths[-2:]:
        m = arr[:, 0] == d
        assert arr[m, 2][np.argmin(np.abs(arr[m, 1]))] < 0.85 * arr[m, 2].max()


# ----------------------------------------------------------------------------- layers at any orientation
def _mirror_fabric(fab):
    """x -> -x: alpha -> pi - alpha flips the sin 2a and sin 4a moments."""
    a = np.asarray(fab.to_array()).copy()
    for k in ("k2", "kb2", "kb4"):
        a[ff.fabric.FIELDS.index(k)] *= -1
    return ff.Fabric(**dict(zip(ff.fabric.FIELDS, a)))


def test_cut_layer_construction():
    """Lattices without horizontal rows: grain at the origin loaded, base band = grains within one bond
    length of the bottom (all fixed), bulk fabric = unit-cell fabric (also when the top grains miss
    upward bonds), clear errors for rows, periodicity and a frictionless base."""
    for lat in (
        net.square(0.3, 0.3),
        net.square(-0.3, 0.3),
        net.triangular(0.2, 0.4),
        net.triangular(-0.2, 0.4),
        net.rhombic(math.radians(80.0), angle=1.2, r=0.3),
    ):
        p = net.layer(lat, 30.0, 10.0)
        assert p.row_spacing is None and np.all(p.row == -1)
        g = p.info["loaded"]
        np.testing.assert_array_equal(p.site[g], [0.0, 0.0])
        base = p.site[:, 1] > 10.0 - p.info["bond_length"]
        np.testing.assert_array_equal(p.fixed, np.repeat(base[:, None], 3, axis=1))
        assert p.info["thickness"] == pytest.approx(10.0 - p.info["bond_length"])
        np.testing.assert_allclose(
            np.asarray(net.fabric(p).to_array()), np.asarray(net.fabric(net.unit_cell(lat)).to_array()), atol=1e-14
        )
        res = net.solve(p)
        with pytest.raises(ValueError, match="cut_profile"):
            net.row_profiles(p, res)
    with pytest.raises(ValueError, match="periodic=True needs a lattice period along x"):
        net.layer(net.square(0.3, 0.3), 30.0, 10.0, periodic=True)
    with pytest.raises(ValueError, match="base='no-slip'"):
        net.layer(net.square(0.3, 0.3), 30.0, 10.0, base="frictionless")


def test_cut_layer_prunes_loose_grains_and_has_no_mechanism():
    """Side corners leave one-contact grains (square) or a chain of two-contact grains (this rhombic
    lattice, found by the zero-mode detection): pruned, every grain then keeps two non-collinear
    contacts and the layer solves (no ZeroModeError)."""
    for lat, width, n_pruned in (
        (net.square(1.0, 0.3), 10.3, 2),
        (net.rhombic(math.radians(70.0), angle=0.9, r=0.3), 17.2, 3),
    ):
        p = net.layer(lat, width, 10.0)
        assert p.info["pruned"] == n_pruned, lat.name
        assert np.all(p.coordination()[~p.fixed[:, 0]] >= 2)
        res = net.solve(p)
        assert np.all(np.isfinite(res.u))


def test_cut_layer_force_balance():
    """Sum of the vertical forces across horizontal cuts = P cos(angle) to 1e-10, at several depths,
    ordered and disordered (jitter, stiffness spread, bond removal), plain and spread estimators."""
    for lat in (net.square(0.3, 0.3), net.triangular(0.2, 0.3)):
        for dis in (net.Disorder(), net.Disorder(jitter=0.05, stiffness=0.3, remove=0.05)):
            p = net.layer(lat, 30.0, 12.0, disorder=dis, seed=3)
            res = net.solve(p, force=2.0, angle=0.3)
            for depth in (0.13, 1.7, 4.31, 7.9, p.info["thickness"] - 0.2):
                _, fy = net.cut_profile(p, res, depth)
                assert fy.sum() == pytest.approx(2.0 * math.cos(0.3), rel=1e-10), (lat.name, depth)
                x, s = net.cut_profile(p, res, depth, bin_width=1.5, spread=True)
                assert s.sum() * 1.5 == pytest.approx(2.0 * math.cos(0.3), rel=1e-10), (lat.name, depth)
            np.testing.assert_allclose(res.reaction[:, :2].sum(0), -np.array(res.load), atol=1e-11)


def test_cut_layer_mirror_images():
    """square(phi) and square(-phi) are mirror images: their cut profiles map onto each other by x -> -x."""
    phi = 0.4
    pa, pb = net.layer(net.square(phi, 0.3), 30.0, 10.0), net.layer(net.square(-phi, 0.3), 30.0, 10.0)
    ra, rb = net.solve(pa), net.solve(pb)
    for depth in (0.5, 2.3, 5.1, 8.0):
        xa, fa = net.cut_profile(pa, ra, depth)
        xb, fb = net.cut_profile(pb, rb, depth)
        np.testing.assert_allclose(xa, -xb[::-1], atol=1e-12)
        np.testing.assert_allclose(fa, fb[::-1], atol=1e-12 * np.abs(fa).max())
        ca, sa = net.cut_profile(pa, ra, depth, bin_width=1.0, spread=True)
        cb, sb = net.cut_profile(pb, rb, depth, bin_width=1.0, spread=True)
        np.testing.assert_allclose(ca, -cb[::-1], atol=1e-12)
        np.testing.assert_allclose(sa, sb[::-1], atol=1e-12 * np.abs(sa).max())
        assert rel(sa, sa[::-1]) > 0.1  # and neither is symmetric itself


def test_rotated_square_continuum_vs_network():
    """square(0.3, r = 0.3), 120 d x 30 d, no-slip: spread cut profiles (1 d bins, |x| <= 20) vs the
    continuum Layer (thickness = loaded grain to the top of the base band, 29 d; sensor_width 1) of
    the network's own (non-orthotropic) fabric. Measured: 2.3 / 1.2 / 0.8 % at depth 10 / 15 / 20
    (3.0 % at 5; a surface effect falling ~1/y, like the triangular rows' skin); tolerance about
    1.3x that. The profiles are strongly asymmetric (|s(x) - s(-x)|/|s| = 0.49 at 10 d, > 10x the
    error), and the mirrored fabric misses by > 10x the tolerance."""
    p = net.layer(net.square(0.3, 0.3), 120.0, 30.0)
    res = net.solve(p)
    fab = net.fabric(p)
    assert abs(float(fab.kb4)) > 0.1  # a rotated, non-orthotropic fabric
    mirrored = np.asarray(net.fabric(net.unit_cell(net.square(-0.3, 0.3))).to_array())
    np.testing.assert_allclose(np.asarray(_mirror_fabric(fab).to_array()), mirrored, atol=1e-14)
    depths, tol = np.array([10.0, 15.0, 20.0]), [0.03, 0.016, 0.01]
    xq = np.arange(-20.0, 21.0)
    scene = ff.Layer(thickness=p.info["thickness"], base="no-slip", sensor_width=1.0)
    c = np.asarray(ff.sigma_yy(fab, scene, xq, depths, rtol=1e-6))
    cm = np.asarray(ff.sigma_yy(_mirror_fabric(fab), scene, xq, depths, rtol=1e-6))
    for k, d in enumerate(depths):
        x, s = net.cut_profile(p, res, d, bin_width=1.0, spread=True)
        s = s[np.abs(x) <= 20.0 + 1e-9]
        err, asym = rel(s, c[k]), rel(s, s[::-1])
        assert err <= tol[k], (d, err)
        assert asym > 10 * err and asym > 0.3, (d, asym, err)
        assert rel(s, cm[k]) > 10 * tol[k], d
