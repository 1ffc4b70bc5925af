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


def test_canonical_rotated_values_are_the_same_fabric_nearest_the_center():
    """(kb1, phi) and (-kb1, phi + pi/2) are one rotated fabric: canonical() moves phi by n pi/2 (kb1 by (-1)^n)
    into [c - pi/4, c + pi/4] and keeps every moment; with kb1 held the period is pi (pi/2 when held at 0).
    Other families: unchanged."""
    fam = FAMILIES["rotated"]
    rng = np.random.default_rng(5)
    p = {"kb1": rng.uniform(-0.9, 0.9, 200), "kb3": rng.uniform(0.17, 0.25, 200), "r": rng.uniform(0, 1, 200)}
    p["phi"] = rng.uniform(-20, 20, 200)
    for c in (0.0, 1.3, -7.0):
        q = fam.canonical(p, {"phi": c})
        assert np.all(np.abs(q["phi"] - c) <= np.pi / 4 + 1e-12) and np.array_equal(q["r"], p["r"])
        moments = lambda v: np.asarray(fam.fabric({k: jnp.asarray(x) for k, x in v.items()}).to_array())  # noqa: E731
        np.testing.assert_allclose(moments(q), moments(p), rtol=0, atol=1e-12)
        assert np.any(q["kb1"] != p["kb1"])  # some draws did change representation
    held = fam.canonical({k: p[k] for k in ("kb3", "phi")}, {"phi": 0.5}, {"kb1": 0.3})
    assert np.all(np.abs(held["phi"] - 0.5) <= np.pi / 2 + 1e-12) and np.allclose(
        np.cos(2 * held["phi"]), np.cos(2 * p["phi"])
    )
    at_zero = fam.canonical({k: p[k] for k in ("kb3", "phi")}, {"phi": 0.5}, {"kb1": 0.0})  # kb1 held at 0: pi/2
    assert np.all(np.abs(at_zero["phi"] - 0.5) <= np.pi / 4 + 1e-12)
    assert FAMILIES["orthotropic"].canonical(p, {"phi": 0.0}) is p


def test_log_priors_are_uniform_admissible_and_the_general_one_is_proper():
    """Orthotropic families: uniform (0). General: proportional to (1 + k0)^-2 (pi k0^2)^-1 (log prior -2 log(1 + k0)
    - 2 log k0, the constant 1/pi dropped), so over the disc k1^2 + k2^2 < k0^2 (area pi k0^2) and k0 in (0, inf)
    it integrates to pi, and r = k0/(1 + k0) is uniform."""
    from scipy.integrate import quad

    assert FAMILIES["orthotropic"].log_prior({"kb1": 0.1, "kb3": 0.0, "r": 0.3}) == 0.0
    lp = lambda k0: float(FAMILIES["general"].log_prior({"k0": jnp.asarray(k0)}))  # noqa: E731
    total = quad(lambda k0: np.exp(lp(k0)) * np.pi * k0**2, 0, np.inf)[0]
    assert total == pytest.approx(np.pi, rel=1e-8)
    r_density = lambda r: np.exp(lp(r / (1 - r))) * np.pi * (r / (1 - r)) ** 2 / (1 - r) ** 2  # noqa: E731
    assert [r_density(r) for r in (0.01, 0.5, 0.99)] == pytest.approx([np.pi] * 3, rel=1e-9)
