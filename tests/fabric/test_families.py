"""fabricfit.fabric.families: family objects own their ranges, projection, starts and bijection."""

import jax.numpy as jnp
import numpy as np
import pytest

import fabricfit as ff
from fabricfit.fabric import FAMILIES, GeneralFamily, OrthotropicFamily, family, orthotropic_rho2_range


def test_lookup_and_kinds():
    assert family("orthotropic") is FAMILIES["orthotropic"] and family(FAMILIES["rotated"]) is FAMILIES["rotated"]
    assert isinstance(FAMILIES["general"], GeneralFamily) and isinstance(FAMILIES["orthotropic"], OrthotropicFamily)
    assert not FAMILIES["general"].can_fix and not FAMILIES["general"].can_project
    with pytest.raises(ValueError, match="unknown family 'cubic'"):
        family("cubic")
    hash(FAMILIES["rotated"])  # static part of a jitted model


@pytest.mark.parametrize("name", list(FAMILIES))
def test_bijection_round_trip_and_admissible_images(name):
    fam = FAMILIES[name]
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = {n: jnp.asarray(rng.normal(scale=1.5)) for n in fam.params}
        p = fam.to_physical(z)
        f = fam.fabric(p)
        assert bool(ff.is_admissible(f)) and float(f.kb0) == 1.0
        back = fam.to_physical(fam.from_physical(p))
        for n in fam.params:
            assert abs(float(back[n]) - float(p[n])) < 1e-9, (n, back[n], p[n])


def test_orthotropic_ranges_against_the_toeplitz_bound():
    fam = FAMILIES["orthotropic"]
    assert fam.admissible_range("r") == (0.0, 1.0, False)
    assert fam.admissible_range("force_scale")[:2] == (-np.inf, np.inf)
    lo, hi, closed = fam.admissible_range("kb3", {"kb1": 0.6})
    assert closed and np.isclose(lo, (2 * 0.36 - 1) / 4) and hi == 0.25
    # on each end the Toeplitz matrix is singular (margin 0), just outside it is not PSD
    for kb3 in (lo, hi):
        assert abs(float(ff.fabric.admissibility_margin(ff.Fabric.incompressible(kb1=0.6, kb3=kb3)))) < 1e-12
        assert not bool(
            ff.is_admissible(ff.Fabric.incompressible(kb1=0.6, kb3=kb3 + (1e-6 if kb3 == hi else -1e-6), check=False))
        )
    lo1, hi1, _ = fam.admissible_range("kb1", fixed={"kb3": 0.0})
    assert np.isclose(hi1, np.sqrt(0.5)) and lo1 == -hi1
    np.testing.assert_allclose(orthotropic_rho2_range(np.array([0.0, 1.0])), ([-1.0, 1.0], [1.0, 1.0]))


def test_projection_lands_on_the_admissible_set_and_fixes_inside_points():
    fam = FAMILIES["incompressible-orthotropic"]
    rng = np.random.default_rng(0)
    for _ in range(50):
        q = {"kb1": jnp.asarray(rng.uniform(-1.5, 1.5)), "kb3": jnp.asarray(rng.uniform(-0.6, 0.6))}
        p = fam.project(q)
        lo, hi, _ = fam.admissible_range("kb3", {"kb1": float(p["kb1"])})
        assert lo - 1e-12 <= float(p["kb3"]) <= hi + 1e-12 and abs(float(p["kb1"])) < 1
        inside = lo <= float(q["kb3"]) <= hi and abs(float(q["kb1"])) < 1
        if inside:
            assert float(p["kb1"]) == float(q["kb1"]) and float(p["kb3"]) == float(q["kb3"])
        else:  # the foot of the perpendicular: no admissible point nearer (checked on a grid of the boundary)
            d = np.hypot(float(p["kb1"] - q["kb1"]), float(p["kb3"] - q["kb3"]))
            x = np.linspace(-1, 1, 20001)
            bx = np.concatenate([x, x])
            by = np.concatenate([(2 * x**2 - 1) / 4, np.full_like(x, 0.25)])
            assert d <= np.min(np.hypot(bx - float(q["kb1"]), by - float(q["kb3"]))) + 1e-6


def test_check_fixed_and_starts():
    fam = FAMILIES["orthotropic"]
    fam.check_fixed({"kb1": 0.9, "kb3": 0.2})
    with pytest.raises(ValueError, match="fixed kb3 = -0.2 is inadmissible"):
        fam.check_fixed({"kb1": 0.9, "kb3": -0.2})
    with pytest.raises(ValueError, match="cannot fix 'kb2'"):
        fam.check_fixed({"kb2": 0.0})
    with pytest.raises(ValueError, match="general family cannot fix single moments"):
        FAMILIES["general"].check_fixed({"k1": 0.0})
    starts = fam.starts(5)
    assert len(starts) == 5 and all(set(s) == set(fam.params) for s in starts)
    np.testing.assert_allclose([float(v) for v in fam.to_physical(starts[0]).values()], [0.0, 0.0, 0.5], atol=1e-12)
    assert len({tuple(float(v) for v in s.values()) for s in starts}) == 5  # distinct


@pytest.mark.parametrize("name", ["incompressible-orthotropic", "orthotropic", "general"])
def test_values_of_inverts_fabric_at_any_scale(name):
    fam = family(name)
    rng = np.random.default_rng(3)
    for _ in range(20):
        z = {p: jnp.asarray(rng.normal()) for p in fam.params}
        p = {k: float(v) for k, v in fam.to_physical(z).items()}
        f = fam.fabric({k: jnp.asarray(v) for k, v in p.items()}).scale(2.5)  # kb0 = 2.5: the family scales to 1
        got = fam.values_of(f)
        assert got.keys() == p.keys() and all(abs(got[k] - p[k]) < 1e-12 for k in p)


def test_values_of_refuses_a_fabric_outside_the_family():
    with pytest.raises(ValueError, match="is not in the incompressible-orthotropic family"):
        family("incompressible-orthotropic").values_of(ff.Fabric.with_ratio(0.1, kb0=1.0, kb1=0.0, kb3=-0.2))
    with pytest.raises(ValueError, match="is not in the orthotropic family"):
        family("orthotropic").values_of(ff.Fabric(0.3, 0.0, 0.05, 1.0, 0.1, 0.02, -0.1, 0.0))
    with pytest.raises(ValueError, match="rotated family cannot read its parameters"):
        family("rotated").values_of(ff.Fabric.with_ratio(0.1, kb0=1.0, kb1=0.0, kb3=-0.2))
