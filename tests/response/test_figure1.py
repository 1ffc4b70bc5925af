"""The shape claims of the paper's Fig. 1, asserted on the numbers (infinite plane)."""

import numpy as np

import fabricfit as ff

THETA = np.linspace(-np.pi / 2, np.pi / 2, 1801)


def curve(kb1, kb3, polar=ff.fullplane_polar):
    y = np.asarray(polar(ff.Fabric.incompressible(kb1=kb1, kb3=kb3), THETA).sigma_rr)
    return y / y.max()


def peaks(y):
    return [i for i in range(1, len(y) - 1) if y[i] > y[i - 1] and y[i] >= y[i + 1]]


def width(y, level):
    inside = THETA[y >= level]
    return inside.max() - inside.min()


ISO = curve(0.0, 0.0)


def test_top_curve_is_a_single_wide_flat_topped_peak():
    y = curve(-0.2, -0.2)
    assert [THETA[i] for i in peaks(y)] == [0.0]
    assert width(y, 0.9) > 1.2 * width(ISO, 0.9)


def test_middle_curve_is_a_shallow_double_peak():
    y = curve(0.0, -0.2)
    p = peaks(y)
    assert len(p) == 2 and np.isclose(THETA[p[0]], -THETA[p[1]])
    assert 0.95 < y[900] < 0.999  # central dip of a few per cent at most


def test_bottom_curve_is_a_pronounced_double_peak():
    y, mid = curve(0.2, -0.2), curve(0.0, -0.2)
    p, pm = peaks(y), peaks(mid)
    assert len(p) == 2
    assert y[900] < mid[900] - 0.03  # deeper dip than the middle curve
    assert abs(THETA[p[0]]) > abs(THETA[pm[0]]) + np.radians(5)  # peaks further apart


def test_dotted_curve_is_narrower_than_isotropic():
    y = curve(-0.7, 0.0)
    assert len(peaks(y)) == 1
    assert width(y, 0.5) < 0.7 * width(ISO, 0.5)


def test_geometry_choice_half_plane_makes_the_top_curve_narrower_instead():
    """Why Fig. 1 is the infinite plane: in the half-plane the kb1 = -1/5 peak is narrower than isotropic."""
    half = curve(-0.2, -0.2, ff.halfplane_polar)
    assert width(half, 0.5) < width(curve(0.0, 0.0, ff.halfplane_polar), 0.5)
    assert width(curve(-0.2, -0.2), 0.5) > 0.97 * width(ISO, 0.5)


def test_sigma_yy_profiles_are_single_peaked_for_every_fig1_case():
    x = np.linspace(-4, 4, 801)
    for kb1, kb3 in [(-0.2, -0.2), (0.0, -0.2), (0.2, -0.2), (-0.7, 0.0)]:
        s = np.asarray(ff.sigma_yy(ff.Fabric.incompressible(kb1=kb1, kb3=kb3), ff.HalfPlane(), x, 1.0))
        assert len(peaks(s)) == 1


def test_reorientation_panel_is_odd_and_nonzero():
    th = np.linspace(-np.pi, np.pi, 721)
    om = np.asarray(ff.fullplane_polar(ff.Fabric.incompressible(kb1=0.2, kb3=-0.2), th).omega)
    np.testing.assert_allclose(om, -om[::-1], atol=1e-15)
    assert np.max(np.abs(om)) > 1e-3
