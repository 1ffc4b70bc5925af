"""Every solver of SOLVERS on one set of problems, driven by the one loop (inverse.solvers.iterative_solve):
well posed, on the admissible boundary, with a direction the data cannot see, and from a non-finite start.
The truths are the fabrics the data were made from (closed-form half-plane profiles, no noise)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.inverse import SOLVERS, as_solver, build_model
from fabricfit.inverse.solvers import RESULTS

X, DEPTHS = np.linspace(-3, 3, 21), np.array([1.0, 2.0, 3.0])
FIRST_ORDER = ("adam", "projected-adam")  # slow to converge: more steps, looser tolerances


def _data(fabric, scene=None):
    scene = scene or ff.HalfPlane()
    s = np.asarray(ff.sigma_yy(fabric, scene, X, DEPTHS))
    return ff.Profiles.from_arrays(DEPTHS, X, s, 0.01 * np.abs(s).max(), scene=scene)


def _solver(name):
    return as_solver(name, max_steps=4000 if name in FIRST_ORDER else 400, rtol=1e-14 if name in FIRST_ORDER else None)


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_solver_recovers_a_well_posed_fabric(name):
    truth = dict(kb1=0.15, kb3=-0.1)
    r = ff.fit(_data(ff.Fabric.incompressible(**truth)), "incompressible-orthotropic", solver=_solver(name),
               n_starts=1, consistency=False)  # fmt: skip
    tol = 2e-3 if name in FIRST_ORDER else 1e-7
    assert r.status == "converged", (name, r.status)
    np.testing.assert_allclose([r.values["kb1"], r.values["kb3"]], [0.15, -0.1], atol=tol)
    np.testing.assert_allclose(r.values["force_scale"], 1.0, atol=tol)


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_solver_reaches_the_admissible_boundary(name):
    """A square lattice at 45 degrees: kb1 = 0 and kb3 = -1/4 on the Toeplitz face (a two-direction lattice)."""
    lattice = ff.Fabric.lattice([np.pi / 4, 3 * np.pi / 4])
    lattice = ff.Fabric.incompressible(kb1=float(lattice.kb1 / lattice.kb0), kb3=float(lattice.kb3 / lattice.kb0))
    r = ff.fit(_data(lattice), "incompressible-orthotropic", solver=_solver(name), n_starts=1, consistency=False)
    tol = 5e-3 if name in FIRST_ORDER else 1e-5
    np.testing.assert_allclose([r.values["kb1"], r.values["kb3"]], [0.0, -0.25], atol=tol)
    assert r.fabric is not None and bool(ff.is_admissible(r.fabric, tol=1e-9))


@pytest.mark.parametrize("name", list(SOLVERS))
def test_every_solver_stays_finite_along_a_direction_the_data_cannot_see(name):
    """Half-plane data cannot separate kb3 from r (orthotropic family): a solver ends at a finite chi^2 no worse
    than the truth's, on an admissible fabric, whatever it does along the unseen direction."""
    truth = ff.Fabric.with_ratio(0.4, kb1=0.1, kb3=-0.05)
    with pytest.warns(ff.IdentifiabilityWarning):
        r = ff.fit(_data(truth), "orthotropic", solver=_solver(name), n_starts=1, consistency=False)
    assert np.isfinite(r.chi2) and r.chi2 <= 1e-6 + (1e-2 if name in FIRST_ORDER else 0.0)
    assert r.status in ("converged", "max_steps", "stalled") and bool(ff.is_admissible(r.fabric, tol=1e-9))


@pytest.mark.parametrize("name", list(SOLVERS))
def test_a_non_finite_start_is_reported_as_such(name):
    """A start with NaN in it: the pair's result is nonfinite (it was max_steps), the others unaffected."""
    data = _data(ff.Fabric.incompressible(kb1=0.1, kb3=-0.1))
    model = build_model(data, "incompressible-orthotropic")
    pts, t, w = data.points(), jnp.asarray(data.sigma_yy), jnp.asarray(1.0 / data.sigma_err)
    z0 = jnp.asarray([[0.0, 0.0, 1.0], [np.nan, 0.0, 1.0]])
    sol = jax.jit(lambda z: _solver(name).run(model, z, pts, jnp.stack([t, t]), jnp.stack([w, w])))(z0)
    result = [RESULTS(int(c)).name for c in np.asarray(sol.result)]
    assert result[1] == "nonfinite" and result[0] in ("converged", "max_steps"), result
    assert bool(sol.converged[0]) == (result[0] == "converged") and not bool(sol.converged[1])
