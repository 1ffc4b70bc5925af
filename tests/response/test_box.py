"""The Box scene (a layer between frictionless rigid walls): closed forms, invariants and independent routes.

Independent routes: the layer's own solver summed over the mirror images of the load (a no-slip layer's field
decays exponentially away from its load, so the image sum converges; a frictionless base's mean strain is
removed by its exact uniform mode), scikit-fem with roller sides (u_x = 0, no shear: a frictionless wall), and
the infinite layer as the walls move away. Nothing is compared with numbers the box code produced itself.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.fabric import compliance, strain_from_stress

FAB = ff.Fabric.with_ratio(0.3, kb1=0.2, kb3=-0.15)
ISO = ff.Fabric.isotropic()
H = 1.0
X = np.linspace(-1.2, 1.2, 32)  # one shape, one resolution for most calls: one compiled box program
DEPTHS = np.array([0.2, 0.5, 1.0])


def _at(box, rtol=1e-11):
    """The resolution both fabrics need in ``box`` for ``rtol`` (one program for both)."""
    both = ff.Fabric.from_array(np.stack([ISO.to_array(), FAB.to_array()]))
    r = box.resolution(both, None, None, rtol)
    return dict(n_k=r.n_k, tail=r.tail)


def _gl(a, b, n, panels):
    """Composite Gauss-Legendre nodes and weights on [a, b]."""
    t, w = np.polynomial.legendre.leggauss(n)
    edges = np.linspace(a, b, panels + 1)
    x = np.concatenate([0.5 * (e1 - e0) * t + 0.5 * (e0 + e1) for e0, e1 in zip(edges[:-1], edges[1:])])
    return x, np.concatenate([0.5 * (e1 - e0) * w for e0, e1 in zip(edges[:-1], edges[1:])])


def _image_sum(fabric, box, x, depth, images=12):
    """The box by the layer's solver: the load at x_L + n L and its mirror (angle reversed) at W - x_L + n L, at
    one resolution for every image (the farthest one's: one compiled program)."""
    W, xl, L = float(box.width), float(box.load_x), 2 * float(box.width)
    layer = lambda angle: ff.Layer(thickness=box.thickness, base=box.base, force=box.force, angle=angle)  # noqa: E731
    far = x - (W - xl + images * L)
    both = ff.Fabric.from_array(np.stack([ISO.to_array(), FAB.to_array()]))
    r = layer(0.0).resolution(both, np.concatenate([far, -far]), depth, 1e-10)
    total = 0.0
    for n in range(-images, images + 1):
        for pos, angle in ((xl + n * L, box.angle), (W - xl + n * L, -box.angle)):
            total = total + np.asarray(ff.sigma_yy(fabric, layer(angle), x - pos, depth, n_k=r.n_k, tail=r.tail))
    return total


@pytest.mark.parametrize("fabric", [ISO, FAB], ids=["isotropic", "orthotropic"])
@pytest.mark.parametrize("load_x, angle", [(0.0, 0.0), (0.7, 0.3)], ids=["centred", "off-centre oblique"])
def test_a_no_slip_box_is_the_layer_summed_over_the_mirror_images(fabric, load_x, angle):
    box = ff.Box(width=3.0, thickness=H, base="no-slip", load_x=load_x, angle=angle)
    got = np.asarray(ff.sigma_yy(fabric, box, X, DEPTHS, **_at(box)))
    want = _image_sum(fabric, box, X, DEPTHS)
    np.testing.assert_allclose(got, want, rtol=0, atol=1e-9 * np.abs(want).max())


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
def test_walls_far_apart_give_the_layer(base):
    x, depth = np.linspace(-2.0, 2.0, 21), np.array([0.3, 0.7, 1.0])
    layer = np.asarray(ff.stress(FAB, ff.Layer(thickness=H, base=base, angle=0.2), x, depth, rtol=1e-9).yy)
    box = np.asarray(ff.stress(FAB, ff.Box(width=40.0, thickness=H, base=base, angle=0.2), x, depth, rtol=1e-9).yy)
    np.testing.assert_allclose(box, layer, rtol=0, atol=1e-7 * np.abs(layer).max())


@pytest.mark.parametrize("base", ["no-slip", "frictionless"])
@pytest.mark.parametrize("fabric", [ISO, FAB], ids=["isotropic", "orthotropic"])
def test_on_the_walls_no_shear_no_displacement_and_the_force_is_carried(fabric, base):
    """sigma_xy = 0 on both walls; int eps_xx dx over the width = u_x(W/2) - u_x(-W/2) = 0 (each wall holds
    u_x = 0); at every depth y, int sigma_yy dx = P cos(angle), and the slab above y balances the horizontal
    force: P sin(angle) = int sigma_xy(x, y) dx + int_0^y (sigma_xx(W/2) - sigma_xx(-W/2)) dy' (the walls push
    back through their normal stress)."""
    W, angle = 2.5, 0.35
    box = ff.Box(width=W, thickness=H, base=base, load_x=0.4, angle=angle)
    depth = DEPTHS
    x, w = _gl(-W / 2, W / 2, 24, 20)
    sides = [_gl(0.0, y, 24, 4) for y in depth]  # the nodes down each wall to each depth
    # one grid, one compiled program (three shapes compiled three): across the width and on both walls, at the
    # depths and down the walls
    every = ff.stress(
        fabric, box, np.r_[x, -W / 2, W / 2], np.concatenate([depth, *(yy for yy, _ in sides)]), **_at(box)
    )
    every = {c: np.asarray(getattr(every, c)) for c in ("xx", "yy", "xy")}
    np.testing.assert_allclose(every["xy"][: depth.size, -2:], 0.0, atol=1e-10)  # the walls at the depths
    s = {c: v[: depth.size, :-2] for c, v in every.items()}
    eps = np.asarray(strain_from_stress(fabric, jnp.stack([-s["xx"], -s["yy"], -s["xy"]], -1)))  # tension-positive
    np.testing.assert_allclose(eps[..., 0] @ w, 0.0, atol=1e-9 * np.abs(eps[..., 0]).max())
    np.testing.assert_allclose(s["yy"] @ w, np.cos(angle), rtol=1e-9)
    start = depth.size
    for j, (yy, wy) in enumerate(sides):
        side = every["xx"][start : start + yy.size, -2:]
        start += yy.size
        push = (side[:, 1] - side[:, 0]) @ wy
        np.testing.assert_allclose(s["xy"][j] @ w + push, np.sin(angle), rtol=1e-8)


def test_a_centred_vertical_load_gives_a_symmetric_field():
    box = ff.Box(width=3.0, thickness=H, base="frictionless")
    s = ff.stress(FAB, box, X, DEPTHS, **_at(box))
    np.testing.assert_allclose(np.asarray(s.yy), np.asarray(s.yy)[:, ::-1], rtol=1e-11)
    np.testing.assert_allclose(np.asarray(s.xy), -np.asarray(s.xy)[:, ::-1], atol=1e-12)


def test_a_load_at_a_wall_is_its_own_mirror_image():
    """At the wall the load and its mirror coincide: the box's field is finite inside, carries the force and has
    no shear on the walls; a load a hair from the wall gives the same field."""
    box = ff.Box(width=3.0, thickness=H, base="no-slip", load_x=1.5)
    at = ff.stress(FAB, box, X, DEPTHS, **_at(box))
    near = ff.stress(FAB, ff.Box(width=3.0, thickness=H, base="no-slip", load_x=1.5 - 1e-7), X, DEPTHS, **_at(box))
    assert np.all(np.isfinite(np.asarray(at.yy)))
    np.testing.assert_allclose(np.asarray(near.yy), np.asarray(at.yy), rtol=1e-5)
    xs, w = _gl(-1.5, 1.5, 24, 40)
    np.testing.assert_allclose(np.asarray(ff.sigma_yy(FAB, box, xs, DEPTHS, **_at(box))) @ w, 1.0, rtol=1e-8)


def test_scikit_fem_with_roller_sides_is_the_box():
    pytest.importorskip("skfem")
    from fabricfit.validation import fem

    a = 0.05
    mesh = fem.layer_mesh(H, a, **{**fem.mesh_options(2, H, a), "width": 2.0})
    W = 2 * mesh.half_width
    sol = fem.layer_fem(FAB, H, "no-slip", load_width=a, mesh=mesh, sides="roller")
    x, depth = np.linspace(-0.9 * W / 2, 0.9 * W / 2, 201), np.array([0.5, 0.75, 1.0])
    want = sol.sigma_yy(x, depth)
    got = np.asarray(ff.sigma_yy(FAB, ff.Box(width=W, thickness=H, base="no-slip", load_width=a), x, depth, rtol=1e-9))
    np.testing.assert_array_less(fem.relative_l2(got, want), 4e-3)
    # the layer (no walls) is farther from the FE box than the box is
    layer = np.asarray(ff.sigma_yy(FAB, ff.Layer(thickness=H, load_width=a), x, depth, rtol=1e-9))
    assert np.all(fem.relative_l2(layer, want) > 3 * fem.relative_l2(got, want)), (layer, got)


def test_gradients_against_finite_differences():
    at = _at(ff.Box(width=3.0, thickness=H))

    def f(v):
        fab = ff.Fabric.with_ratio(v[0], kb1=v[1], kb3=v[2])
        box = ff.Box(width=v[3], thickness=H, base="no-slip", load_x=v[4], angle=0.2, sensor_width=0.1)
        return jnp.sum(ff.sigma_yy(fab, box, X, DEPTHS, **at) ** 2)

    v = np.array([0.3, 0.2, -0.15, 3.0, 0.3])
    g = np.asarray(jax.jit(jax.grad(f))(v))  # one program (an eager grad of a jit compiles two)
    rng = np.random.default_rng(1)
    for d in (np.eye(v.size)[3], rng.standard_normal(v.size)):  # the width alone, then every entry at once
        h = 1e-6 / np.linalg.norm(d)
        fd = (float(f(v + h * d)) - float(f(v - h * d))) / (2 * h)
        np.testing.assert_allclose(g @ d, fd, rtol=1e-5)


@pytest.mark.parametrize(
    "make, match",
    [
        (lambda: ff.sigma_yy(FAB, ff.Box(width=2.0, load_x=1.2), np.zeros(2), np.ones(1)), "between the walls"),
        (
            lambda: ff.sigma_yy(FAB, ff.Box(width=2.0, load_x=0.9, load_width=0.4), np.zeros(2), np.ones(1)),
            "the load footprint",
        ),
        (lambda: ff.sigma_yy(FAB, ff.Box(width=0.0), np.zeros(2), np.ones(1)), r"width must be > 0"),
        (lambda: ff.sigma_yy(FAB.rotate(0.3), ff.Box(width=2.0), np.zeros(2), np.ones(1)), "mirror planes"),
        (lambda: ff.scenes.scene_from_dict({"type": "box", "thickness": 1.0, "base": "no-slip"}), "needs 'width'"),
    ],
    ids=["load outside", "footprint outside", "width 0", "rotated fabric", "no width"],
)
def test_bad_input(make, match):
    with pytest.raises(ValueError, match=match):
        make()


def test_points_outside_the_walls_are_nan_and_refused_as_data():
    box = ff.Box(width=2.0, thickness=H)
    s = np.asarray(ff.sigma_yy(FAB, box, np.array([-1.5, 0.5, 1.5]), np.array([0.5])))
    assert np.isnan(s[0, 0]) and np.isfinite(s[0, 1]) and np.isnan(s[0, 2])
    with pytest.raises(ValueError, match=r"column x: 1.5 lies outside the box's walls"):
        ff.Profiles.from_arrays(0.5, [-0.5, 0.0, 1.5], [1.0, 1.0, 1.0], 0.1, scene=box)


def test_a_sensor_rounded_onto_a_wall_is_on_it():
    """A position a rounding beyond the wall (accepted as data) is evaluated on the wall, where the field is
    finite, never NaN: the fit of such data is not 'nonfinite'."""
    box = ff.Box(width=2.0, thickness=H)
    on, past = np.asarray(ff.sigma_yy(FAB, box, np.array([1.0, 1.0 * (1 + 1e-13)]), np.array([0.5])))[0]
    assert np.isfinite(past) and past == on
    ff.Profiles.from_arrays(0.5, [-0.5, 0.0, 1.0 + 1e-13], [1.0, 1.0, 1.0], 0.1, scene=box)  # accepted


def test_a_traced_fabric_that_is_not_mirror_symmetric_gives_nan():
    """Eagerly such a fabric is refused (test_bad_input); under jit, where it cannot be, the field is NaN (the
    NaN policy of traced input), not the finite field of a problem the box does not solve."""
    box = ff.Box(width=3.0, thickness=1.5)
    f = jax.jit(lambda a: ff.sigma_yy(ff.Fabric.from_array(a), box, X, DEPTHS, n_k=64, tail=30.0))
    assert np.all(np.isnan(np.asarray(f(FAB.rotate(0.4).to_array()))))
    assert np.all(np.isfinite(np.asarray(f(FAB.to_array()))))


def test_the_offset_sensitivity_moves_the_load_not_the_walls():
    """ff.sensitivity's offset is the fit's offset nuisance (Scene.offset): in a box the load moves, so it equals
    the load_x map; a shift of the sensors would move the walls too."""
    box = ff.Box(width=3.0, thickness=1.5, load_x=0.4)
    maps = ff.sensitivity(FAB, box, X, DEPTHS, rtol=1e-8)
    np.testing.assert_allclose(maps["offset"], maps["load_x"], rtol=1e-10, atol=1e-12)
    flat = ff.sensitivity(FAB, ff.HalfPlane(), X, DEPTHS)
    h = 1e-6
    fd = (np.asarray(ff.sigma_yy(FAB, ff.HalfPlane(), X - h, DEPTHS))
          - np.asarray(ff.sigma_yy(FAB, ff.HalfPlane(), X + h, DEPTHS))) / (2 * h)  # fmt: skip
    np.testing.assert_allclose(flat["offset"], fd, rtol=1e-6, atol=1e-8)


def test_the_sidecar_form_round_trips():
    box = ff.Box(width=30.0, thickness=14.0, base="frictionless", load_x=2.5, sensor_width=1.0)
    d = box.to_dict()
    assert d == {"type": "box", "width": 30.0, "thickness": 14.0, "base": "frictionless", "load_x": 2.5,
                 "force": 1.0, "angle": 0.0, "load_width": None, "sensor_width": 1.0,
                 "sensor_kernel": "box"}  # fmt: skip
    assert ff.scenes.scene_from_dict(d) == box
    assert box.describe() == "box W = 30, h = 14 (frictionless), load at x = 2.5, angle 0, sensor 1"


def test_row_sum_is_the_half_plane_summed_over_a_row():
    """(pi/L) cot(pi z/L) = sum_n 1/(z - nL): the row's sigma_yy (images decay like n^-4) against the direct sum."""
    from fabricfit.response import box as box_mod
    from fabricfit.response.potentials import components, halfplane_coefficients, stress_tension
    from fabricfit.response.roots import upper_factor

    for fab in (ISO, FAB):
        s, q = upper_factor(compliance(fab))
        b0, b1 = halfplane_coefficients(s, 0.0, 1.0)
        x, y, L = jnp.array([0.1, 0.5, 0.9]), jnp.array([0.2, 0.7, 1.5]), 2.0
        row = box_mod.row_tension(s, q, components(s, q, b0, b1), x, y, L)[1]
        n = jnp.arange(-3000, 3001)[:, None]
        direct = jnp.sum(stress_tension(s, q, b0, b1, x[None] - n * L, y[None])[1], axis=0)
        np.testing.assert_allclose(np.asarray(row), np.asarray(direct), rtol=1e-11)
