"""Low friction: as r = k_perp/k_par -> 0 an n = 2 lattice's response collapses onto the rays x = +-c0 y."""

import warnings

import numpy as np
import pytest

import fabricfit as ff


def lattice(alpha0, r):
    return ff.Fabric.lattice([alpha0, np.pi - alpha0], r=r)


@pytest.mark.parametrize("alpha0", [np.pi / 4, np.pi / 3, 0.4])
def test_ray_slope_is_the_cotangent_of_the_contact_angle(alpha0):
    # contacts at +-alpha0 from the horizontal carry force along themselves: x/y = cot(alpha0)
    for r in (0.5, 0.01):
        assert float(ff.response.ray_slope(lattice(alpha0, r))) == pytest.approx(1 / np.tan(alpha0), rel=1e-12)


def test_ray_limit_puts_half_the_load_on_each_ray():
    lim = ff.response.ray_limit(lattice(np.pi / 3, 0.01), np.array([0.5, 2.0]), force=3.0)
    c0 = 1 / np.sqrt(3)
    np.testing.assert_allclose(lim.positions, [[-0.5 * c0, 0.5 * c0], [-2 * c0, 2 * c0]], rtol=1e-12)
    np.testing.assert_allclose(lim.weights.sum(-1), 3.0, rtol=1e-15)


def test_ray_slope_rejects_fabrics_without_rays():
    with pytest.raises(ValueError, match="symmetric about the x and y axes"):
        ff.response.ray_slope(lattice(np.pi / 4, 0.1).rotate(0.2))
    with pytest.raises(ValueError, match="two-direction"):
        ff.response.ray_slope(ff.Fabric.isotropic())
    with pytest.raises(ValueError, match="two-direction"):
        ff.response.ray_slope(ff.Fabric.lattice([0.3, np.pi - 0.3, np.pi / 2], r=0.1))


def peak_shape(f, y, scene=None, half_span=3.0, n=6001):
    """Right-hand peak position and FWHM, and the load within |x - c0 y| <= y/2, from a fine grid."""
    scene = scene or ff.HalfPlane()
    x = np.linspace(0.0, half_span * y, n)
    s = np.asarray(ff.sigma_yy(f, scene, x, np.array([y])))[0]
    i = int(np.argmax(s))
    above = s >= 0.5 * s[i]
    lo, hi = i, i
    while lo > 0 and above[lo - 1]:
        lo -= 1
    while hi < n - 1 and above[hi + 1]:
        hi += 1
    c0 = float(ff.response.ray_slope(f))
    load = np.trapezoid(np.where(np.abs(x - c0 * y) <= 0.5 * y, s, 0.0), x)
    return x[i], x[hi] - x[lo], load


def test_peaks_sharpen_and_move_onto_the_rays_as_r_falls():
    c0 = float(ff.response.ray_slope(lattice(np.pi / 4, 0.1)))
    shapes = [peak_shape(lattice(np.pi / 4, r), 1.0, n=30001) for r in (0.1, 0.01, 0.001)]
    offsets = np.array([abs(p - c0) for p, _, _ in shapes])
    widths = np.array([w for _, w, _ in shapes])
    deficits = np.array([0.5 - load for _, _, load in shapes])
    assert offsets[0] > offsets[1] > offsets[2] and offsets[2] < 0.01 * c0
    assert widths[0] > widths[1] > widths[2]
    # the finite-r width falls like sqrt(r) (the hyperbolic limit is singular in r) ...
    np.testing.assert_allclose(widths[1] / widths[2], np.sqrt(10), rtol=0.15)
    # ... and so does the load missing from each ray's P/2 (heavy, Lorentzian-like flanks)
    assert np.all(deficits > 0) and deficits[2] < 0.03
    assert 2 < deficits[0] / deficits[1] < 5 and 2 < deficits[1] / deficits[2] < 5


def test_peak_width_grows_linearly_with_depth():
    f = lattice(np.pi / 4, 0.01)
    depths = np.array([0.5, 1.0, 2.0, 4.0])
    widths = np.array([peak_shape(f, y)[1] for y in depths])
    # linear in depth (homogeneous medium), not sqrt(depth) as in a diffusive picture
    slope = np.polyfit(np.log(depths), np.log(widths), 1)[0]
    assert abs(slope - 1.0) < 0.01, slope
    # near the top of a deep layer the base does not change that
    layer = ff.Layer(thickness=50.0)
    wl = np.array([peak_shape(f, y, layer, n=1501)[1] for y in (0.5, 1.0, 2.0)])
    np.testing.assert_allclose(wl / depths[:3], widths[:3] / depths[:3], rtol=0.03)


def test_spectral_solvers_refuse_to_alias_narrow_peaks_silently():
    f = lattice(np.pi / 4, 0.001)
    x, depth = np.linspace(-3, 3, 41), np.array([1.0])
    with pytest.warns(ff.ResolutionWarning, match=r"n_k=512 < \d+ needed"):
        ff.sigma_yy(f, ff.HalfPlane(), x, depth, method="spectral")
    with pytest.warns(ff.ResolutionWarning, match=r"n_k=512 < \d+ needed"):
        ff.sigma_yy(f, ff.Layer(thickness=1.0), x, depth)
    # asking for an accuracy picks the resolution instead, and it is met
    with warnings.catch_warnings():
        warnings.simplefilter("error", ff.ResolutionWarning)
        got = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, depth, method="spectral", rtol=1e-6))
    exact = np.asarray(ff.sigma_yy(f, ff.HalfPlane(), x, depth))
    assert np.max(np.abs(got - exact)) <= 1e-6 * np.max(np.abs(exact))
