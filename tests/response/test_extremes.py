"""The extremes table, asserted: finite values and gradients, and rtol met, at every extreme of the inputs.

The full table (every fabric x load footprint x precision) is ``python benchmarks/extremes.py``;
here every value of every axis is swept at least once against a converged float64 reference
(``fabricfit.validation.accuracy.audit``): fabrics at h/a = 1 with gradients, the footprint extremes
h/a = 1e-2 and 1e4 on the hardest fabrics, float32 on all, depth/h in {1e-3, 0.5, 1} everywhere.
"""

import jax.numpy as jnp
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.validation.accuracy import EXTREME_FABRICS, audit

DEPTHS = np.array([1e-3, 0.5, 1.0])
RTOL = 1e-6
# float32 rounding (eps 6e-8) amplified by the conditioning of the 4x4 base solve and of the roots
FLOAT32_TOL = 1e-4  # measured worst 8e-6 (benchmarks/extremes.py)


def layer_case(ratio, h=1.0):
    a = h / ratio
    return ff.Layer(thickness=h, load_width=a), np.linspace(-1.0, 1.0, 33) * (3 * h + a)


@pytest.mark.parametrize("name", list(EXTREME_FABRICS))
def test_layer_meets_rtol_with_finite_gradients(name):
    scene, x = layer_case(1.0)
    a = audit(EXTREME_FABRICS[name](), scene, x, DEPTHS, rtol=RTOL)
    assert a.value_finite and a.grad_finite
    assert np.all(a.error <= RTOL), a.error


@pytest.mark.parametrize("ratio", [1e-2, 1e4])
@pytest.mark.parametrize("name", ["isotropic", "1e-6 from boundary, rotated", "square 45°, r = 0.001"])
def test_load_footprint_extremes(name, ratio):
    scene, x = layer_case(ratio)
    a = audit(EXTREME_FABRICS[name](), scene, x, DEPTHS, rtol=RTOL, gradient=False)
    assert a.value_finite
    assert np.all(a.error <= RTOL), a.error


FLOAT32_GRADIENTS = (
    "isotropic",
    "1e-6 from boundary, rotated",
    "square 45°, r = 0.001",
)  # the rest: benchmarks/extremes.py


@pytest.mark.parametrize("name", list(EXTREME_FABRICS))
def test_float32_runs_finite_and_close(name):
    scene, x = layer_case(1.0)
    a = audit(
        EXTREME_FABRICS[name](), scene, x, DEPTHS, rtol=RTOL, dtype=jnp.float32, gradient=name in FLOAT32_GRADIENTS
    )
    assert a.value_finite and a.grad_finite
    assert np.all(a.error <= FLOAT32_TOL), a.error


@pytest.mark.parametrize("dtype", [jnp.float64, jnp.float32])
@pytest.mark.parametrize("name", list(EXTREME_FABRICS))
def test_halfplane_closed_route_at_the_extremes(name, dtype):
    a = audit(EXTREME_FABRICS[name](), ff.HalfPlane(angle=0.2), np.linspace(-3, 3, 33), DEPTHS, dtype=dtype)
    assert a.value_finite and a.grad_finite
    assert np.all(a.error <= (1e-12 if dtype == jnp.float64 else FLOAT32_TOL)), a.error


def test_extreme_fabrics_are_what_their_names_say():
    f = {k: make() for k, make in EXTREME_FABRICS.items()}
    iso = np.asarray(ff.Fabric.isotropic().to_array())
    # kb1 = kb2 = 1e-8 and kb3 = -1e-8, so k1 = k2 = 2e-8 (incompressible grains, k = 2 kb)
    assert np.max(np.abs(np.asarray(f["1e-8 from isotropic"].to_array()) - iso)) == pytest.approx(2e-8)
    for name in ("1e-6 from boundary", "1e-6 from boundary, rotated"):
        assert 0 < float(ff.fabric.admissibility_margin(f[name])) < 1e-6
    for r in ("0.1", "0.01", "0.001"):
        g = f[f"square 45°, r = {r}"]
        assert float(g.k0 / (g.k0 + g.kb0)) == pytest.approx(float(r))  # k_perp/k_par = r
        assert abs(float(ff.fabric.admissibility_margin(g))) < 1e-12  # a two-direction lattice: on the boundary
    col = f["columnar-like"]
    assert float(col.kb1) / float(col.kb0) < -0.98  # nearly all contacts vertical
    assert all(bool(ff.fabric.is_stable(v)) for v in f.values())
