"""Finite elements (fabricfit.validation.fem, P2 scikit-fem) against the spectral layer solution.

The reference is always ``fabricfit.sigma_yy`` on a Layer (an independent solver); nothing here
compares the FE code with numbers it produced itself. Sampled lines: y/h = 1/4, 1/2, 3/4 and
the base, |x| <= 3h (every point is at least h/4 = 5a from the load patch). Error measure:
discrete relative L2 over 601 points (spacing h/100). CI mesh = ``fem.mesh_options(2)``
(about 15k P2 triangles, 60k dofs); the coarser level 1 only for the refinement check.

Measured on the CI mesh (sigma_yy, y/h = 1/4, 1/2, 3/4, 1): at most 1.7e-3, 1.5e-3, 6.2e-4,
6.7e-4 over the fabrics and bases below. TOL leaves a factor >= 2 of margin; every negative
control (wrong sign, wrong base, M of another fabric or of the mirror fabric, M with the
xx-yy term flipped, the tensor-shear Voigt slip D M D) exceeds TOL by a factor > 5 at some
depth (the base condition shows mostly at depth: 3e-3 at y = h/4, 1e-2 at h/2, 0.1 at the base).
"""

import functools
import sys

import numpy as np
import pytest

pytest.importorskip("skfem")

import fabricfit as ff  # noqa: E402
from fabricfit.validation import fem  # noqa: E402

H, A = 1.0, 0.05
DEPTHS = np.array([0.25, 0.5, 0.75, 1.0]) * H
X = np.linspace(-3.0, 3.0, 601) * H
TOL = np.array([4e-3, 4e-3, 2e-3, 2e-3])  # per depth, CI mesh
CI, COARSE = 2, 1  # mesh levels
FAB = ff.Fabric.incompressible(kb1=0.2, kb3=-0.2)
FABRICS = {
    "isotropic": ff.Fabric.isotropic(),
    "fig1": FAB,
    "fig1 rotated 0.3": FAB.rotate(0.3),
    "fig1 rotated -0.3": FAB.rotate(-0.3),
}
CASES = [
    ("isotropic", "no-slip"),
    ("isotropic", "frictionless"),
    ("fig1", "no-slip"),
    ("fig1 rotated 0.3", "no-slip"),
    ("fig1 rotated 0.3", "frictionless"),
]


@functools.cache
def mesh(level):
    return fem.layer_mesh(H, A, **fem.mesh_options(level, H, A))


@functools.cache
def library(name, base, angle=0.0):
    scene = ff.Layer(thickness=H, base=base, load_width=A, angle=angle)
    return ff.stress(FABRICS[name], scene, X, DEPTHS, rtol=1e-6)


@functools.cache
def fe(name, base, level=CI, angle=0.0, sides=None):
    sol = fem.layer_fem(FABRICS[name], H, base, load_width=A, angle=angle, mesh=mesh(level), sides=sides)
    return sol.stress(X, DEPTHS)


def fe_stiffness(M, base, level=CI):
    return fem.layer_fem(stiffness=M, thickness=H, base=base, load_width=A, mesh=mesh(level)).sigma_yy(X, DEPTHS)


def err(sigma_yy, name, base, angle=0.0):
    return fem.relative_l2(sigma_yy, np.asarray(library(name, base, angle).yy))


def fmt(e):
    return np.array2string(np.asarray(e), formatter={"float": lambda v: f"{v:.1e}"})


def fails(e):
    """A negative control must exceed the tolerance clearly at one depth at least."""
    return np.max(e / TOL) > 5.0


@pytest.mark.parametrize("name, base", CASES)
def test_fe_sigma_yy_matches_the_spectral_layer(name, base):
    e = err(fe(name, base).yy, name, base)
    print(f"{name:18s} {base:12s} rel L2 sigma_yy at y/h = 1/4, 1/2, 3/4, 1:", fmt(e))
    assert np.all(e < TOL), e


def test_all_components_and_an_oblique_load():
    # frictionless + oblique: sigma_xx -> -+T/(2h) far away (the split fabricfit assumes); the
    # FE sides carry that traction ("pinned"), so any error there shows as an offset
    for base in ("no-slip", "frictionless"):
        name, angle = "fig1 rotated 0.3", 0.3
        got, ref = fe(name, base, angle=angle), library(name, base, angle)
        scale = np.linalg.norm(np.asarray(ref.yy), axis=-1)
        for c in range(3):
            e = np.linalg.norm(got[c] - np.asarray(ref[c]), axis=-1) / scale
            print(base, "xx yy xy"[3 * c : 3 * c + 2], fmt(e))
            assert np.all(e < TOL), (base, c, e)


def test_refinement_lowers_the_error():
    for name, base in (("fig1 rotated 0.3", "no-slip"), ("isotropic", "frictionless")):
        e0 = err(fe(name, base, level=COARSE).yy, name, base)
        e1 = err(fe(name, base, level=CI).yy, name, base)
        print(name, base, f"level {COARSE}:", fmt(e0), f"level {CI}:", fmt(e1))
        # all element sizes halve: P2 stresses gain ~4x (measured 3.2-4.8x)
        assert np.all(e1 < 0.5 * e0), (e0, e1)


def test_side_conditions_do_not_matter_for_sigma_yy():
    name = "fig1 rotated 0.3"
    for base, a, b in (("no-slip", "fixed", "free"), ("frictionless", "pinned", "fixed")):
        d = fem.relative_l2(fe(name, base, sides=a).yy, fe(name, base, sides=b).yy)
        print(base, a, "vs", b, fmt(d))
        assert np.all(d < 0.05 * TOL), d


# ---------------------------------------------------------------------------- negative controls
def test_control_wrong_sign():
    for name, base in CASES[:2]:
        assert fails(err(-fe(name, base).yy, name, base))  # tension-positive M eps


def test_control_wrong_base():
    for name in ("isotropic", "fig1 rotated 0.3"):
        e1 = err(fe(name, "frictionless").yy, name, "no-slip")
        e2 = err(fe(name, "no-slip").yy, name, "frictionless")
        print(name, "swapped bases:", fmt(e1), fmt(e2))
        assert fails(e1) and fails(e2)


def test_control_wrong_stiffness():
    name, base = "fig1 rotated 0.3", "no-slip"
    M = np.asarray(ff.stiffness(FABRICS[name]))
    flipped = M.copy()
    flipped[0, 1] *= -1
    flipped[1, 0] *= -1
    D = np.diag([1.0, 1.0, 0.5])  # tensor shear strain in place of 2 exy
    controls = {
        "M of the unrotated fabric": fe("fig1", base).yy,
        "M of the mirror fabric (rotation -0.3)": fe("fig1 rotated -0.3", base).yy,
        "M01 flipped": fe_stiffness(flipped, base),
        "D M D (Voigt shear factor)": fe_stiffness(D @ M @ D, base),
    }
    for label, s in controls.items():
        e = err(s, name, base)
        print(label, fmt(e))
        assert fails(e), label
    # isotropic: flipping lambda keeps M's eigenvalues (and Flamant's half-plane) yet the layer sees it
    Mi = np.asarray(ff.stiffness(FABRICS["isotropic"]))
    Mi_flipped = Mi.copy()
    Mi_flipped[0, 1] *= -1
    Mi_flipped[1, 0] *= -1
    np.testing.assert_allclose(np.linalg.eigvalsh(Mi_flipped), np.linalg.eigvalsh(Mi))
    e = err(fe_stiffness(Mi_flipped, "no-slip"), "isotropic", "no-slip")
    print("isotropic, lambda flipped", fmt(e))
    assert fails(e)


def test_input_checks():
    with pytest.raises(ValueError, match="exactly one"):
        fem.layer_fem(None, H, "no-slip", load_width=A, mesh=mesh(COARSE))
    with pytest.raises(ValueError, match="positive definite"):
        fem.layer_fem(stiffness=-np.eye(3), thickness=H, load_width=A, mesh=mesh(COARSE))
    with pytest.raises(ValueError, match="rigid x translation"):
        fem.layer_fem(FAB, H, "frictionless", load_width=A, mesh=mesh(COARSE), sides="free")
    with pytest.raises(ValueError, match="thickness"):
        fem.layer_fem(FAB, 2 * H, "no-slip", load_width=A, mesh=mesh(COARSE))
    with pytest.raises(ValueError, match="lie in"):
        fem.layer_fem(FAB, H, "no-slip", load_width=A, mesh=mesh(COARSE)).stress([0.0], [1.5 * H])


def test_missing_scikit_fem_names_the_extra(monkeypatch):
    monkeypatch.setitem(sys.modules, "skfem", None)  # makes "import skfem" raise ImportError
    with pytest.raises(ImportError, match=r"pip install fabricfit\[validation\]"):
        fem.layer_mesh(H, A)
