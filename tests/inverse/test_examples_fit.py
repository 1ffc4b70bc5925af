"""Fits of the bundled virtual experiments (grain-network layers, fabricfit/data/) against the moments
measured from their contacts, and noise-free recovery on the same layer grids (the compiled solver is
shared: one compilation per dataset shape)."""

import warnings

import numpy as np
import pytest

import fabricfit as ff

#: Stated agreement with the contacts (absolute, on kb1/kb0, kb3/kb0 and r = k_perp/k_par), measured
#: with `python benchmarks/examples_fit.py`. The network's continuum limit is exactly the fabric
#: theory (tests/validation/test_network.py); at these depths (5-30 grains, one-grain sensors) discreteness
#: remains. The 45-degree square lattice agrees to < 1e-3; the triangular lattice, whose isotropic
#: fabric leaves r weakly determined, shows a 6-sigma kb1 bias of 0.057 (and kb3 0.023, r 0.05):
#: a systematic model error of the continuum at 10-30 grains that its error bars do not include.
ORDERED_TOL = {
    "square45_r0.1": {"kb1": 3e-3, "kb3": 3e-3, "r": 3e-3},
    "triangular_r0.5": {"kb1": 0.08, "kb3": 0.04, "r": 0.08},
}


@pytest.mark.parametrize("name", ["square45_r0.1", "triangular_r0.5"])
def test_ordered_lattice_fit_recovers_the_contact_moments(name):
    data = ff.load_example(name)
    # noise-free recovery on the same grid and scene, from the neutral start (truth off the neutral point)
    truth = ff.Fabric.with_ratio(0.3, kb1=0.15, kb3=-0.1)
    clean = data.replace(sigma_yy=_evaluate(truth, data))
    with warnings.catch_warnings():  # these grids determine kb3 - r only to ~1e-3 relative: fine without noise
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        r = ff.fit(clean, "orthotropic", n_starts=1)
    assert r.converged
    np.testing.assert_allclose(
        [r.values[n] for n in ("kb1", "kb3", "r", "force_scale")], [0.15, -0.1, 0.3, 1.0], atol=1e-6
    )
    # the virtual experiment against its own contacts
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)
        r = ff.fit(data, "orthotropic", n_starts=1)
    assert r.converged and 0.8 < r.reduced_chi2 < 1.3
    total = r.total_errors()  # with the discreteness systematic (fabricfit.inverse.discreteness)
    for n, (known, fitted, err) in r.compare(data.fabric).items():
        assert abs(fitted - known) <= ORDERED_TOL[name][n], (name, n, known, fitted, err)
        # these layers are not in the network study's grid: its systematic covers them (kb1 of the triangular
        # one is 6 statistical errors off, 1.3 total errors)
        assert total[n] == pytest.approx(np.hypot(err, r.systematics["parameters"][n]))
        assert abs(fitted - known) <= 2 * total[n], (name, n, known, fitted, err, total[n])
    text = r.report()
    assert "[[Model error: discreteness]]" in text and r.systematics["regime"] in text
    best = ff.inverse.continuum_tests(r)[0]  # the second experiment the study ranks first, named in the report
    assert best.scene.thickness < data.scene.thickness and f"test of the continuum: {best.words()}" in text
    assert ff.FitResult.from_json(r.to_json()).systematics == r.systematics
    with warnings.catch_warnings():  # the same question without the grain size: the same program, and the report
        warnings.simplefilter("ignore", ff.IdentifiabilityWarning)  # says why there is no systematic
        bare = ff.fit(data.replace(grain_diameter=None), "orthotropic", n_starts=1, consistency=False).report()
    assert "[[Model error: discreteness]] not estimated: the data's grain diameter is unknown" in bare
    if name == "triangular_r0.5":  # the statistical error alone fails, and the report says so
        known, fitted, err = r.compare(data.fabric)["kb1"]
        assert abs(fitted - known) > 3 * err
        assert any(w.startswith("discreteness:") for w in r.warnings)


def _evaluate(fabric, data):
    """sigma_yy of ``fabric`` at the data's points, in the data's scene (the fitter's default resolution)."""
    du, xu, i_d, i_x = data.grid()
    n_k, tail = ff.spectral_resolution(fabric, data.scene, xu, du, 1e-10)
    s = np.asarray(ff.sigma_yy(fabric, data.scene, xu, du, n_k=n_k, tail=tail))
    return s[i_d, i_x]
