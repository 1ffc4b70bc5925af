"""The next question without a compile (issue 26): one program per scene kind, Levenberg-Marquardt on the host.

Checked against independent paths: the compiled, vmapped solve (the same algorithm traced whole), JAX's own
forward derivatives of the stress, and XLA's compile log for the questions a user asks after a first fit."""

import jax
import numpy as np
import pytest
from _util import Compiles

import fabricfit as ff
from fabricfit.fabric import Fabric
from fabricfit.inverse import kernel
from fabricfit.response import Points, points_of, stress_points
from fabricfit.scenes import Resolution

X = np.linspace(-4, 4, 41)
TRUTH = ff.Fabric.with_ratio(0.5, kb1=0.2, kb3=-0.1)


def profiles(scene, depths=(1.0, 2.0, 3.0), x=X, noise=0.02, seed=0, fabric=TRUTH, offset=0.0):
    depths = np.asarray(depths, float)
    s = np.asarray(ff.sigma_yy(fabric, scene, x - offset, depths))
    err = max(noise, 0.01) * np.abs(s).max() * np.ones_like(s)
    noisy = s + (noise > 0) * err * np.random.default_rng(seed).standard_normal(s.shape)
    return ff.Profiles.from_arrays(np.repeat(depths, x.size), np.tile(x, depths.size), noisy.ravel(), err.ravel(),
                                   scene=scene)  # fmt: skip


def compiled(monkeypatch, fn):
    """``fn()`` with every solve on the compiled, vmapped path (the host path switched off)."""
    with monkeypatch.context() as m:
        m.setattr(kernel, "solvable", lambda *a: False)
        return fn()


def same_fit(a, b, rtol=1e-9, sigmas=1e-6):
    """Values to ``rtol`` or ``sigmas`` of their error: on the host a later start stops where it joins an earlier
    one's optimum (:func:`kernel.joined`), so of two starts polished to the solver's tolerance a different one may
    be reported; errors to 1e-6, chi^2 to 1e-9."""
    assert a.status == b.status == "converged" and list(a.names) == list(b.names)
    for n in a.names:
        tol = rtol * max(1.0, abs(b.values[n])) + sigmas * b.errors[n]
        assert abs(a.values[n] - b.values[n]) <= tol, (n, a.values[n], b.values[n])
        assert abs(a.errors[n] - b.errors[n]) <= 1e-6 * abs(b.errors[n]) + 1e-14, (n, a.errors[n], b.errors[n])
    assert abs(a.chi2 - b.chi2) <= 1e-9 * b.chi2
    assert a.starts_agree == b.starts_agree


HP = profiles(ff.HalfPlane())
HP5 = profiles(ff.HalfPlane(), depths=(1.0, 1.5, 2.0, 2.5, 3.0), seed=1)
ROT = profiles(ff.HalfPlane(angle=0.1), offset=0.05)


@pytest.mark.parametrize(
    "family, options",
    [
        ("incompressible-orthotropic", {}),
        ("orthotropic", {"fixed": {"r": 0.3}}),
        ("rotated", {"fixed": {"r": 0.5}, "nuisances": ("force_scale", "offset", "baseline")}),
    ],
)
def test_the_host_fit_is_the_compiled_fit(monkeypatch, family, options):
    """The host's Levenberg-Marquardt over one program per scene kind lands where the compiled, vmapped solve of
    the whole model does: values to 1e-9, errors to 1e-6 (the same algorithm; the Jacobian by the chain rule
    through the eight moments instead of forward mode through the family)."""
    data = ROT if family == "rotated" else HP
    host = ff.fit(data, family, n_starts=2, **options)
    same_fit(host, compiled(monkeypatch, lambda: ff.fit(data, family, n_starts=2, **options)))


def test_a_joint_host_fit_is_the_compiled_fit(monkeypatch):
    """A joint fit (one fabric, a shared force scale, a baseline per depth of one dataset): the columns of each
    dataset's entries land where the joint layout puts them."""
    opts = dict(nuisances=("force_scale", "baseline"), shared=("force_scale",), n_starts=2)
    host = ff.fit([HP, HP5], "incompressible-orthotropic", **opts)
    same_fit(host, compiled(monkeypatch, lambda: ff.fit([HP, HP5], "incompressible-orthotropic", **opts)))


@pytest.mark.parametrize("offset", ["separate", "fused"])
@pytest.mark.parametrize("scene", [ff.HalfPlane(angle=0.3), ff.HalfPlane(sensor_width=0.4)])
def test_moment_response_is_the_stress_and_its_derivatives(scene, offset):
    """sigma_yy, its derivatives along moment directions and in x0 (a second pass, or one more tangent of the
    same pass) equal JAX's forward derivatives of stress_points itself (padding changes nothing of the real
    points)."""
    fab = Fabric(2.1, 0.2, 0.1, 1.0, 0.15, 0.05, -0.08, 0.02)  # a general (non-orthotropic) fabric
    pts = points_of(np.repeat([0.7, 1.9], 5), np.tile(np.linspace(-2, 2, 5), 2))
    m = np.asarray(fab.to_array())
    T = np.zeros((8, 4))
    T[:, :3] = np.random.default_rng(0).normal(size=(8, 3))
    x0 = 0.03
    yy, dy, dx = kernel.moment_response(scene, Resolution(), m, x0, T, kernel.padded(pts), route="closed",
                                        offset=offset)  # fmt: skip

    def direct(v):
        p = Points(pts.depths, pts.x - v[8], pts.i_depth)
        return stress_points(Fabric.from_array(v[:8]), scene, p, method="closed").yy

    v = np.concatenate([m, [x0]])
    J = np.asarray(jax.jacfwd(direct)(v))
    n = pts.n_points
    np.testing.assert_allclose(np.asarray(yy)[:n], np.asarray(direct(v)), rtol=1e-13)
    np.testing.assert_allclose(np.asarray(dy)[:n], J[:, :8] @ T, rtol=1e-11, atol=1e-13)
    np.testing.assert_allclose(np.asarray(dx)[:n], J[:, 8], rtol=1e-11, atol=1e-13)


@pytest.mark.parametrize("fabric", [ff.Fabric.isotropic(), ff.Fabric.with_ratio(0.02, kb1=0.3, kb3=0.0)],
                         ids=["isotropic", "r-0.02"])  # fmt: skip
def test_halfplane_kernel_derivatives_at_degenerate_fabrics(fabric):
    """Where the half-plane kernel's general closed route meets a double root (isotropy: every family's neutral
    start) or a nearly degenerate ratio, its value and its derivatives along the orthotropic directions equal the
    real orthotropic closed form's (an independent formula) and central finite differences (step 1e-5)."""
    pts = points_of(np.repeat([0.5, 2.0], 7), np.tile(np.linspace(-3, 3, 7), 2))
    m = np.asarray(fabric.to_array(), float)
    T = np.zeros((8, 8))
    T[[0, 3, 4, 6], [0, 1, 2, 3]] = 1.0  # k0, kb0, kb1, kb3
    yy, dy, _ = kernel.moment_response(ff.HalfPlane(), Resolution(), m, 0.0, T, kernel.padded(pts), route="closed",
                                       offset="fused")  # fmt: skip
    n = pts.n_points

    def ortho(v):
        return np.asarray(stress_points(Fabric.from_array(v), ff.HalfPlane(), pts, method="orthotropic").yy)

    np.testing.assert_allclose(np.asarray(yy)[:n], ortho(m), rtol=1e-12)
    h = 1e-5
    fd = np.stack([(ortho(m + h * T[:, j]) - ortho(m - h * T[:, j])) / (2 * h) for j in range(4)], 1)
    np.testing.assert_allclose(np.asarray(dy)[:n, :4], fd, rtol=1e-6, atol=1e-9 * np.abs(fd).max())


def test_moment_response_without_the_offset_and_a_bad_mode():
    """offset="none" gives zeros for d sigma / d x0 and the same value and moment derivatives; an unknown mode is
    a one-line error naming the choices."""
    pts = kernel.padded(points_of([1.0, 2.0], [0.3, -0.4]))
    m, T = np.asarray(ff.Fabric.with_ratio(0.4, kb1=0.1).to_array()), np.eye(8)[:, :4]
    a = kernel.moment_response(ff.HalfPlane(), Resolution(), m, 0.0, T, pts, route="closed", offset="none")
    b = kernel.moment_response(ff.HalfPlane(), Resolution(), m, 0.0, T, pts, route="closed", offset="fused")
    assert not np.any(np.asarray(a[2]))
    np.testing.assert_allclose(np.asarray(a[0]), np.asarray(b[0]), rtol=1e-14)
    np.testing.assert_allclose(np.asarray(a[1]), np.asarray(b[1]), rtol=1e-12, atol=1e-15)
    with pytest.raises(ValueError, match="offset must be one of"):
        kernel.moment_response(ff.HalfPlane(), Resolution(), m, 0.0, T, pts, route="closed", offset="both")


def test_halfplane_kernel_form():
    """A half-plane fit evaluates the general closed route with every tangent and the offset: point data as they
    are, a footprint alone as the equal sensor window (one window program), both windows as they are."""
    sc, route, single = ff.HalfPlane(angle=0.2).kernel_form("orthotropic")
    assert (route, single, sc.widths) == ("closed", True, ())
    sc, _, _ = ff.HalfPlane(load_width=0.5).kernel_form("closed")
    assert sc.load_width is None and float(sc.sensor_width) == 0.5
    both = ff.HalfPlane(load_width=0.5, sensor_width=0.2)
    assert both.kernel_form("closed")[0] is both
    fab = ff.Fabric.with_ratio(0.3, kb1=0.25, kb3=-0.05)  # the footprint field is the sensor-averaged point field
    x, depth = np.linspace(-2, 2, 9), np.array([0.1, 0.6, 2.0])
    np.testing.assert_allclose(np.asarray(ff.sigma_yy(fab, ff.HalfPlane(load_width=0.5), x, depth)),
                               np.asarray(ff.sigma_yy(fab, sc, x, depth)), rtol=1e-12)  # fmt: skip
    assert ff.Layer(thickness=3.0).kernel_form("modal")[1:] == ("modal", False)
    # independently: the isotropic footprint and sensor windows are the Flamant field 2y^3/(pi (x^2+y^2)^2)
    # averaged by quadrature over the window, on both of window_stress's branches (shallow and deep)
    from scipy.integrate import quad

    a, xs, ds = 0.5, np.array([-0.7, -0.25, 0.0, 0.1, 0.3, 1.5]), np.array([0.02, 0.1, 0.6, 2.0])
    flamant = lambda X, y: 2 * y**3 / (np.pi * (X**2 + y**2) ** 2)  # noqa: E731
    ref = np.array([[quad(lambda t: flamant(x - t, y), -a / 2, a / 2, points=[x] if abs(x) < a / 2 else None,
                          limit=200)[0] / a for x in xs] for y in ds])  # fmt: skip
    for scene in (ff.HalfPlane(load_width=a), ff.HalfPlane(sensor_width=a)):
        got = np.asarray(ff.sigma_yy(ff.Fabric.isotropic(), scene, xs, ds))
        np.testing.assert_allclose(got, ref, rtol=0, atol=1e-9 * np.abs(ref).max())


class Counted:
    """``HostModel.evaluate`` counted."""

    def __init__(self, monkeypatch):
        self.n, evaluate = 0, kernel.HostModel.evaluate

        def counted(hm, z):
            self.n += 1
            return evaluate(hm, z)

        monkeypatch.setattr(kernel.HostModel, "evaluate", counted)


@pytest.mark.parametrize("family", ["incompressible-orthotropic", "orthotropic"])
def test_a_later_start_stops_where_it_joins_an_earlier_optimum(monkeypatch, family):
    """Four starts on the half-plane (on the bundled layer the join saves a third of the evaluations).
    incompressible-orthotropic: every start ends at one optimum, and with the join the later ones skip the
    iterations that polish it again (fewer evaluations); orthotropic: the starts end in two minima, and a start in
    the other basin is not stopped (the starts still disagree). Either way the answer is the one every start
    polished to the end gives (JOIN = 0: no start ever joins), to 1e-6 of its error."""
    calls = Counted(monkeypatch)
    joined = ff.fit(HP, family, n_starts=4)
    n_joined = calls.n
    monkeypatch.setattr(kernel, "JOIN", 0.0)
    calls.n = 0
    full = ff.fit(HP, family, n_starts=4)
    assert joined.starts_agree == full.starts_agree == (family == "incompressible-orthotropic")
    assert n_joined + 4 * joined.starts_agree <= calls.n, (n_joined, calls.n)
    if joined.starts_agree:
        same_fit(joined, full)
    else:  # a direction the data cannot see: infinite errors; the same optimum
        assert all(abs(joined.values[n] - full.values[n]) <= 1e-9 for n in full.names) and joined.chi2 == full.chi2


def test_joined_at_its_edges():
    """No reference: never joined; every signature entry within JOIN (1 + |s|): joined; one entry just outside, or
    a NaN: not."""
    fam, p, ref = {"moments": np.full(8, 0.2)}, np.array([0.1, 0.2, 1.0, 0.05]), np.r_[np.full(8, 0.2), 1.0, 0.05]
    assert not kernel.joined(fam, p, 2, None)
    assert kernel.joined(fam, p, 2, ref) and kernel.joined(fam, p, 2, ref * (1 + 0.5 * kernel.JOIN))
    off = ref.copy()
    off[-1] += 2 * kernel.JOIN * (1 + abs(ref[-1]))
    assert not kernel.joined(fam, p, 2, off)
    off[-1] = np.nan
    assert not kernel.joined(fam, p, 2, off)


def test_a_start_in_another_basin_is_not_stopped():
    """A reference far from the start's own optimum changes nothing: the same iterations, the same point."""
    from fabricfit.inverse.model import build_model, family_starts
    from fabricfit.inverse.solvers import LevenbergMarquardt

    model = build_model(HP, "orthotropic", nuisances=("force_scale",))
    hm, solver = kernel.HostModel(model, HP.points(), HP.sigma_yy, HP.weights()), LevenbergMarquardt()
    z0 = np.r_[np.asarray(family_starts(model.family, tuple(model.free), model.fixed, 1))[0], 1.0]
    alone = kernel.levenberg_marquardt(hm, z0, solver)
    far = np.concatenate([alone["fam"]["moments"], alone["p"][hm.nf :]]) + 0.3
    beside = kernel.levenberg_marquardt(hm, z0, solver, reference=far)
    assert alone["result"] == int(kernel.RESULTS.converged)
    assert beside["i"] == alone["i"] and np.array_equal(beside["z"], alone["z"])
    near = kernel.levenberg_marquardt(hm, z0, solver, reference=far - 0.3)
    assert near["i"] < alone["i"] and near["result"] == alone["result"]


def test_buckets_at_their_edges():
    """Points pad to 256 then powers of two, depths to 8 then powers of two; the padding repeats a real point."""
    assert [kernel.bucket(n, 256) for n in (1, 255, 256, 257, 1024, 1025)] == [256, 256, 256, 512, 1024, 2048]
    assert [kernel.bucket(n, 8) for n in (1, 8, 9)] == [8, 8, 16]
    p = kernel.padded(points_of([1.0, 2.0, 2.0], [0.5, -1.0, 1.0]))
    assert p.x.shape == (256,) and p.depths.shape == (8,)
    assert float(p.x[-1]) == 0.5 and int(p.i_depth[-1]) == 0 and float(p.depths[-1]) == 2.0


def test_host_solver_at_its_extremes():
    """One step is max_steps (no answer claimed); noise-free data from the neutral start converge to the truth;
    the start counts as a step, as in the compiled solver."""
    one = ff.fit(HP, "incompressible-orthotropic", max_steps=1, n_starts=1)
    assert one.status == "max_steps" and not one.converged and one.steps == 1
    clean = profiles(ff.HalfPlane(), noise=0.0, fabric=ff.Fabric.incompressible(kb1=0.2, kb3=-0.1))
    r = ff.fit(clean, "incompressible-orthotropic", n_starts=1)
    assert r.converged and abs(r.values["kb1"] - 0.2) < 1e-8 and abs(r.values["kb3"] + 0.1) < 1e-8
    # every family parameter fixed: the force scale alone (the leave-one-out check has no family block to compare)
    only = ff.fit(clean, "incompressible-orthotropic", fixed={"kb1": 0.2, "kb3": -0.1}, n_starts=1)
    assert only.converged and list(only.names) == ["force_scale"] and abs(only.values["force_scale"] - 1.0) < 1e-10


def test_the_next_halfplane_question_compiles_no_model():
    """After the first fit of a half-plane, the questions of issue 26 compile no model program: another fixed
    value, more depths, more points a depth, a baseline nuisance, a joint fit and the leave-one-out check compile
    nothing; another family or free set compiles only its tiny family map and starts."""
    x57 = np.linspace(-4, 4, 57)
    ff.fit(HP, "incompressible-orthotropic", n_starts=2)
    ff.fit(HP, "orthotropic", fixed={"r": 0.3}, n_starts=2)
    more = profiles(ff.HalfPlane(), x=x57, seed=3)
    with Compiles() as log:
        ff.fit(HP, "orthotropic", fixed={"r": 0.2}, n_starts=2)
        ff.fit(HP5, "incompressible-orthotropic", n_starts=2)
        ff.fit(more, "incompressible-orthotropic", n_starts=2, consistency=False)
        ff.fit(HP, "incompressible-orthotropic", nuisances=("force_scale", "baseline"), n_starts=2)
        ff.fit([HP, HP5], "incompressible-orthotropic", n_starts=2)
    assert [n for n in log.names if n not in ("concatenate", "reshape")] == [], log.names
    with Compiles() as log:
        ff.fit(HP5, "orthotropic", fixed={"r": 0.4}, n_starts=3)  # same family and free set, new start count
        ff.fit(HP5, "orthotropic", fixed={"kb3": -0.1, "r": 0.4}, n_starts=2)  # a new free set
        ff.fit(HP, "incompressible-orthotropic", nuisances=("force_scale", "offset"), n_starts=2)  # the offset
        ff.fit(ROT, "rotated", fixed={"r": 0.5}, n_starts=2)  # another family, a force angle
    # besides the family's tiny programs, the rotated family's eager scalar arithmetic of the force angle (float64[]
    # cos, sin, add, subtract, multiply: compiled here unless an earlier test in this process compiled them)
    assert set(log.names) <= {"family_map", "family_starts", "cos", "sin", "add", "subtract", "multiply"}, log.names


def test_a_new_sensor_width_compiles_nothing():
    """A sensor width is a traced value of the half-plane's window program, and a footprint alone shares it."""
    a = profiles(ff.HalfPlane(sensor_width=0.3), depths=(1.0, 2.0), x=np.linspace(-3, 3, 21), noise=0.01)
    b = profiles(ff.HalfPlane(sensor_width=0.45), depths=(1.0, 2.0), x=np.linspace(-3, 3, 21), noise=0.01, seed=2)
    c = profiles(ff.HalfPlane(load_width=0.2), depths=(1.0, 2.0), x=np.linspace(-3, 3, 21), noise=0.01, seed=3)
    ff.fit(a, "incompressible-orthotropic", n_starts=1)
    with Compiles() as log:
        rb = ff.fit(b, "incompressible-orthotropic", n_starts=1)
        rc = ff.fit(c, "incompressible-orthotropic", n_starts=1)
    assert rb.converged and rc.converged
    assert [n for n in log.names if n not in ("concatenate", "reshape")] == [], log.names


def test_a_new_layer_thickness_compiles_nothing():
    """A layer's thickness, its force angle and the number of depths within a bucket are traced values of its
    one program: a second layer compiles nothing (a short fit: 3 depths x 31 points, one start)."""
    x = np.linspace(-30, 30, 31)
    a = profiles(ff.Layer(thickness=20.0, angle=0.02), depths=(3.0, 6.0, 10.0), x=x, noise=0.01)
    b = profiles(ff.Layer(thickness=20.7, angle=0.05), depths=(3.0, 6.0, 10.0, 14.0), x=x, noise=0.01, seed=2)
    ra = ff.fit(a, "orthotropic", n_starts=1, consistency=False)
    with Compiles() as log:
        rb = ff.fit(b, "orthotropic", n_starts=1, consistency=False)
    assert ra.converged and rb.converged
    assert log.names == [], log.names


def stress_route(r, x, depths, dataset=0):
    """What FitResult.predict drew before it used the fit's program: fabricfit.sigma_yy on the grid at the fit's
    resolution, times the force scale, plus the baselines (the offset moves the sensors: not a box)."""
    info = r.datasets[dataset]
    own = info["parameters"]
    value = lambda n, default: r.values[own[n]] if n in own else default  # noqa: E731
    scene, res = ff.scenes.scene_from_dict(info["scene"]), info["resolution"]
    s = ff.sigma_yy(r.fabric, scene, np.asarray(x) - value("offset", 0.0), depths, n_k=res["n_k"], tail=res["tail"])
    fitted = list(info["depths"])
    base = [value(f"baseline[{fitted.index(d)}]", 0.0) if "baseline[0]" in own else 0.0 for d in depths]
    return value("force_scale", 1.0) * np.asarray(s) + np.asarray(base)[:, None]


def test_a_fitted_curve_compiles_nothing_after_the_fit():
    """FitResult.predict draws with the fit's own program (points in chunks of its point bucket, depths in groups of
    its depth bucket): after a layer fit, curves of new lengths, more depths than a bucket and the command line's
    figure compile nothing, and they equal the grid route's (fabricfit.sigma_yy) to 1e-10."""
    from fabricfit.plot import fit_figure

    x = np.linspace(-30, 30, 31)
    data = profiles(ff.Layer(thickness=20.0, angle=0.02), depths=(3.0, 6.0, 10.0), x=x, noise=0.01)
    r = ff.fit(data, "orthotropic", n_starts=1, consistency=False)
    long, deep = np.linspace(-35.0, 35.0, 613), np.linspace(0.5, 19.5, 11)  # 3 chunks of 256; 2 groups of 8 depths
    with Compiles() as log:
        curves = [r.predict(long), r.predict(x[:7], deep), r.predict(np.float64(1.5), [4.0])]
        fit_figure(data, r)
    assert log.names == [], log.names
    assert [c.shape for c in curves] == [(3, 613), (11, 7), (1,)]
    for c, (xs, ds) in zip(curves, [(long, data.depths), (x[:7], deep), ([1.5], [4.0])]):
        want = stress_route(r, xs, ds)
        np.testing.assert_allclose(c.reshape(want.shape), want, rtol=0, atol=1e-10 * np.abs(want).max())


def test_a_halfplane_curve_with_its_nuisances_is_the_fit_s_model():
    """A joint half-plane fit with an offset and per-depth baselines: each dataset's curve by the fit's program (no
    compile) equals the grid route's to 1e-10, and at the data points the fit's own residuals."""
    opts = dict(nuisances=("force_scale", "offset", "baseline"), shared=("force_scale",), n_starts=2)
    other = profiles(ff.HalfPlane(angle=0.1), depths=(1.5, 2.5), offset=-0.1, seed=4)
    r = ff.fit([ROT, other], "rotated", fixed={"r": 0.5}, **opts)
    xs = np.linspace(-5.0, 5.0, 300)
    with Compiles() as log:
        curves = [r.predict(xs, dataset=i) for i in (0, 1)] + [r.predict(X)]
    assert [n for n in log.names if n not in ("concatenate", "reshape")] == [], log.names
    for i, d in enumerate((ROT, other)):
        want = stress_route(r, xs, d.depths, dataset=i)
        np.testing.assert_allclose(curves[i], want, rtol=0, atol=1e-10 * np.abs(want).max())
    model = curves[2].ravel()  # ROT's rows: depth-major over X
    chi2 = float(np.sum(((model - ROT.sigma_yy) / ROT.sigma_err) ** 2))
    np.testing.assert_allclose(chi2, r.datasets[0]["chi2"], rtol=1e-9)


@pytest.mark.parametrize(
    "family, fixed, zf", [("orthotropic", {}, [0.3, -4.8, -8.64]), ("rotated", {"r": 0.5}, [0.2, -4.8, -1.0])]
)
def test_host_jacobian_at_the_admissible_boundary(family, fixed, zf):
    """The host model's J_z (the family's chain rule dM/dm G dp/dz through the one program) against central finite
    differences of its own residuals, where the fabric is within ~1e-3 of the admissible boundary."""
    from fabricfit.inverse.model import build_model

    model = build_model(ROT, family, fixed=fixed, nuisances=("force_scale", "offset"))
    hm = kernel.HostModel(model, ROT.points(), ROT.sigma_yy, ROT.weights())
    z = np.concatenate([zf, [1.1, 0.05]])
    margin = hm.family_at(z[: hm.nf])["margin"]
    assert 0 < margin < 3e-3, margin
    _, _, _, Jz, _ = hm.evaluate(z)
    h = 1e-6
    fd = np.stack([(hm.evaluate(z + h * e)[1] - hm.evaluate(z - h * e)[1]) / (2 * h) for e in np.eye(z.size)], 1)
    np.testing.assert_allclose(Jz, fd, rtol=1e-5, atol=1e-7 * np.abs(fd).max())
