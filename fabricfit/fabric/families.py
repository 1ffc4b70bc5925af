"""Fabric families for fitting: objects that own their parameters, the fabric they make, their
admissible ranges, the projection onto them, and a smooth bijection from unconstrained reals. Every
family has kb0 = 1; ``help(FAMILIES)`` lists them and what each imposes (:mod:`.registry`).

Orthotropic ranges (kb0 = 1): rho1 = kb1 in (-1, 1) and rho2 = 4 kb3 in [2 rho1^2 - 1, 1]
(:func:`fabricfit.fabric.admissible.orthotropic_rho2_range`), reached as rho1 = D(z1), D(z) = z/sqrt(1+z^2),
and rho2 = rho1^2 + (1 - rho1^2) sin(z2): both faces of the rho2 range (two-direction lattices, e.g. a square
lattice) are reached at finite z2 = -+pi/2, so a fit whose truth lies on the boundary converges there instead of
sending z2 to infinity (rho1 = +-1, a columnar packing, is unstable and stays excluded). r = sigmoid(z); phi = z.
The general family uses :func:`fabricfit.fabric.from_unconstrained` (a bijection onto the open interior).
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from .admissible import from_unconstrained, orthotropic_rho2_range, to_unconstrained
from .core import Fabric
from .registry import Families

_HALTON_PRIMES = (2, 3, 5, 7, 11, 13, 17, 19)
_PROJECTION_EPS = 1e-9


def _disc(z):
    return z / jnp.sqrt(1.0 + z * z)


def _disc_inv(d):
    return d / jnp.sqrt(1.0 - d * d)


def phi_period(values: dict, fixed: dict | None = None) -> float:
    """The rotated family's phi period: pi/2 with kb1 free (phi + pi/2, -kb1: same fabric) or held at 0, else pi."""
    held = (fixed or {}).get("kb1")
    return 0.5 * np.pi if "kb1" in values or (held is not None and float(held) == 0.0) else np.pi


@dataclasses.dataclass(frozen=True)
class Family:
    """A fabric family: named parameters, the fabric they make, and a bijection from unconstrained reals.

    ``fabric(p)`` (dict of physical values -> Fabric), and ``to_physical`` / ``from_physical`` between
    unconstrained reals (one per name) and the values. Hashable: a static part of a jitted model.

    To add a family: subclass as a frozen dataclass, implement :meth:`fabric`, :meth:`to_physical`,
    :meth:`from_physical` (:meth:`project` if ``can_project``), override :attr:`axis_symmetric`,
    :meth:`admissible_range`, :meth:`log_prior`, :meth:`canonical` where they differ; add it to :data:`FAMILIES`.

    Attributes
    ----------
    name : str
        Its name in ``fit(data, name)``, ``--family`` and results.
    params : tuple of str
        The parameter names, in vector order.
    neutral_values : tuple of float
        The neutral (isotropic) values: the first start of every fit.
    can_fix, can_project : bool
        Whether single parameters may be held fixed; whether a cheap projection onto the admissible set exists.
    """

    name: str
    params: tuple[str, ...]
    neutral_values: tuple[float, ...]

    @property
    def neutral(self) -> dict:
        """The neutral (isotropic) parameter values, name -> value."""
        return dict(zip(self.params, self.neutral_values))

    # what the family allows; subclasses override
    can_fix = True  # single parameters may be held fixed
    can_project = True  # a cheap Euclidean projection onto the admissible set exists

    @property
    def axis_symmetric(self) -> bool:
        """Whether every fabric of the family is symmetric about the x and y axes (k2 = kb2 = kb4 = 0)."""
        return False

    def fabric(self, p: dict) -> Fabric:  # pragma: no cover - abstract
        """The fabric of the parameter values.

        Parameters
        ----------
        p : dict
            name -> value (every name of ``params``; values may be traced or batched).

        Returns
        -------
        Fabric
        """
        raise NotImplementedError

    def _values(self, f: Fabric) -> dict:
        raise ValueError(f"the {self.name} family cannot read its parameters off a Fabric: give them as a dict")

    def values_of(self, fabric: Fabric) -> dict:
        """The values of ``fabric`` scaled to kb0 = 1 (inverse of :meth:`fabric`; ValueError off the family)."""
        f = fabric.scale(1.0 / float(fabric.kb0))
        values = {k: float(v) for k, v in self._values(f).items()}
        back = np.asarray(self.fabric({k: jnp.asarray(v) for k, v in values.items()}).to_array())
        if not np.allclose(back, np.asarray(f.to_array(), dtype=float), rtol=1e-9, atol=1e-9):
            raise ValueError(f"the fabric {fabric.to_dict()} is not in the {self.name} family")
        return values

    def to_physical(self, z: dict, fixed: dict | None = None) -> dict:  # pragma: no cover - abstract
        """The admissibility bijection, unconstrained reals -> admissible values (a solver in z stays admissible).

        Parameters
        ----------
        z : dict
            name -> unconstrained real, for every name of ``params``.
        fixed : dict, optional
            The held values (name -> value); a free parameter's range may depend on them.

        Returns
        -------
        dict
            name -> physical value.
        """
        raise NotImplementedError

    def from_physical(self, p: dict, fixed: dict | None = None) -> dict:  # pragma: no cover - abstract
        """The inverse of :meth:`to_physical`, for values strictly inside the admissible set.

        Parameters
        ----------
        p : dict
            name -> physical value.
        fixed : dict, optional
            The held values, as for :meth:`to_physical`.

        Returns
        -------
        dict
            name -> unconstrained real.
        """
        raise NotImplementedError

    def admissible_range(self, name: str, values: dict | None = None, fixed: dict | None = None):
        """(lo, hi, closed) of parameter ``name`` given the values of the others (default: unbounded)."""
        return -np.inf, np.inf, False

    def project(self, q: dict, fixed: dict | None = None) -> dict:  # pragma: no cover - abstract
        """The Euclidean projection of values ``q`` onto the admissible set (the projected solver's step).

        Parameters
        ----------
        q : dict
            name -> value, possibly inadmissible.
        fixed : dict, optional
            The held values.

        Returns
        -------
        dict
            name -> the nearest admissible value.
        """
        raise NotImplementedError

    def log_prior(self, p: dict):
        """log density (up to a constant) of the family's uniform-admissible prior at ``p``: 0, uniform on the
        admissible set (bounded for the orthotropic families; the rotated family's phi uniform over its period)."""
        return 0.0

    def canonical(self, p: dict, center: dict, fixed: dict | None = None) -> dict:
        """The values of the same fabrics in the representation nearest ``center``, where several values of the
        parameters make one fabric (numpy arrays, elementwise; ``fixed``: the held values): as they are."""
        return p

    def check_fixed(self, fixed: dict) -> None:
        """One-line ValueError unless ``fixed`` names parameters of this family at admissible values."""
        for n in fixed:
            if n not in self.params:
                raise ValueError(f"cannot fix {n!r}: family {self.name!r} has parameters {', '.join(self.params)}")
        if fixed and not self.can_fix:
            raise ValueError(f"the {self.name} family cannot fix single moments; choose a narrower family")
        for n, v in fixed.items():
            if isinstance(v, (bool, np.bool_)):
                raise ValueError(f"fixed {n} is a boolean ({v}), not a number")
            v = float(v)
            if not np.isfinite(v):
                raise ValueError(f"fixed {n} is not finite: {v}")
            given = {"kb1": float(fixed["kb1"])} if n == "kb3" and "kb1" in fixed else {}
            lo, hi, closed = self.admissible_range(n, given)
            lo, hi = float(lo), float(hi)
            if not ((lo <= v <= hi) if closed else (lo < v < hi)):
                interval = f"{'[' if closed else '('}{lo:g}, {hi:g}{']' if closed else ')'}"
                raise ValueError(f"fixed {n} = {v:g} is inadmissible: it must lie in {interval}")

    def starts(self, n: int) -> list[dict]:
        """Deterministic multi-start points in unconstrained z: the neutral start, then Halton over [-1.2, 1.2]."""
        out = [self.from_physical(self.neutral)]
        for i in range(1, n):
            z = {}
            for j, name in enumerate(self.params):
                b, k, v, den = _HALTON_PRIMES[j], i, 0.0, 1.0
                while k:
                    den *= b
                    k, rem = divmod(k, b)
                    v += rem / den
                z[name] = jnp.asarray(2.4 * v - 1.2)
            out.append(z)
        return out[:n]


@dataclasses.dataclass(frozen=True)
class OrthotropicFamily(Family):
    """kb1, kb3 (kb2 = kb4 = 0, kb0 = 1), optionally the stiffness ratio r and a rotation phi (fields: Family's)."""

    @property
    def imposed(self) -> str:
        """What the family holds that a fit does not determine, in words ("" when nothing)."""
        return "" if "r" in self.params else "kappa = 2 kappa-bar (r = 2/3)"

    @property
    def axis_symmetric(self) -> bool:
        return "phi" not in self.params

    def fabric(self, p: dict) -> Fabric:
        if "r" in p:
            f = Fabric.with_ratio(p["r"], kb0=1.0, kb1=p["kb1"], kb3=p["kb3"])
        else:
            f = Fabric.incompressible(kb1=p["kb1"], kb3=p["kb3"])
        return f.rotate(p["phi"]) if "phi" in p else f

    def _values(self, f: Fabric) -> dict:
        if "phi" in self.params:
            return super()._values(f)
        out = {"kb1": f.kb1, "kb3": f.kb3}
        if "r" in self.params:
            out["r"] = f.k0 / (f.k0 + 1.0)  # k_i = r/(1 - r) kb_i with kb0 = 1
        return out

    @staticmethod
    def kb1_bound(fixed):
        """The admissible bound on |kb1|: 1, or sqrt((1 + 4 kb3)/2) when kb3 is held fixed."""
        if fixed and "kb3" in fixed and "kb1" not in fixed:
            return jnp.sqrt(0.5 * (1.0 + 4.0 * jnp.asarray(fixed["kb3"], dtype=float)))
        return 1.0

    def to_physical(self, z: dict, fixed: dict | None = None) -> dict:
        """Unconstrained reals -> physical values, always admissible (see the module docstring).

        With kb3 in ``fixed`` and kb1 free, kb1 = sqrt((1 + 4 kb3)/2) D(z) ranges over the admissible
        |kb1| < sqrt((1 + 4 kb3)/2) (a profile in kb3 keeps every iterate admissible)."""
        rho1 = _disc(z["kb1"]) * self.kb1_bound(fixed)
        p = {"kb1": rho1, "kb3": 0.25 * (rho1**2 + (1.0 - rho1**2) * jnp.sin(z["kb3"]))}
        if "r" in self.params:
            p["r"] = jax.nn.sigmoid(z["r"])
        if "phi" in self.params:
            p["phi"] = z["phi"]
        return p

    def canonical(self, p: dict, center: dict, fixed: dict | None = None) -> dict:
        """The rotated family's (kb1, phi) is the fabric of (-kb1, phi + pi/2) (2-fold harmonics turn by -1,
        4-fold by 1): phi moves by n pi/2 (kb1 times (-1)^n) into [phi_c - pi/4, phi_c + pi/4], phi_c =
        center["phi"]; with kb1 held (``fixed``), by n pi into [phi_c -+ pi/2] (n pi/2 if held at 0)."""
        if "phi" not in self.params or "phi" not in p:
            return p
        period = phi_period(p, fixed)
        n = np.round((np.asarray(p["phi"], dtype=float) - float(center["phi"])) / period)
        out = {**p, "phi": p["phi"] - period * n}
        if "kb1" in p:
            out["kb1"] = p["kb1"] * (1.0 - 2.0 * np.mod(n, 2.0))
        return out

    def from_physical(self, p: dict, fixed: dict | None = None) -> dict:
        """Inverse of :meth:`to_physical` for values strictly inside the admissible range."""
        rho1 = jnp.asarray(p["kb1"], dtype=float)
        rho2 = 4.0 * jnp.asarray(p["kb3"], dtype=float)
        bound = jnp.asarray(self.kb1_bound(fixed))
        z = {
            "kb1": _disc_inv(rho1 / jnp.where(bound > 0, bound, 1.0)),
            "kb3": jnp.arcsin(jnp.clip((rho2 - rho1**2) / (1.0 - rho1**2), -1.0, 1.0)),
        }
        if "r" in self.params:
            r = jnp.asarray(p["r"], dtype=float)
            z["r"] = jnp.log(r) - jnp.log1p(-r)
        if "phi" in self.params:
            z["phi"] = jnp.asarray(p["phi"], dtype=float)
        return z

    def admissible_range(self, name: str, values: dict | None = None, fixed: dict | None = None):
        """(lo, hi, closed) of one parameter, kb0 = 1, given the values it depends on.

        kb1 in (-b, b) with b = 1, or b = sqrt((1 + 4 kb3)/2) when kb3 is held (in ``fixed``); kb3 in
        [(2 kb1^2 - 1)/4, 1/4] given kb1 (in ``values`` or ``fixed``), [-1/4, 1/4] otherwise (Toeplitz: 2 rho1^2 - 1
        <= rho2 <= 1); r in (0, 1); anything else (phi, nuisances) unbounded. Elementwise on arrays of values.
        """
        known = {**(fixed or {}), **(values or {})}
        if name == "kb1":
            kb3 = (fixed or {}).get("kb3")
            b = np.sqrt(0.5 * (1.0 + 4.0 * np.asarray(kb3, dtype=float))) if kb3 is not None else 1.0
            return -b, b, False
        if name == "kb3":
            kb1 = known.get("kb1")
            lo, hi = orthotropic_rho2_range(np.asarray(kb1, dtype=float)) if kb1 is not None else (-1.0, 1.0)
            return lo / 4.0, hi / 4.0, True
        if name == "r":
            return 0.0, 1.0, False
        return -np.inf, np.inf, False

    def project(self, q: dict, fixed: dict | None = None) -> dict:
        """Euclidean projection onto the admissible set: (kb1, kb3) onto {(2 kb1^2 - 1)/4 <= kb3 <= 1/4} (the foot
        on the parabola solves x^3/2 + (3/4 - kb3) x - kb1 = 0, by Newton), |kb1| < bound, r into (0, 1)."""
        eps = _PROJECTION_EPS
        q = dict(q)
        if "kb1" in q and "kb3" in q:
            x0, y0 = q["kb1"], q["kb3"]
            x = x0
            for _ in range(30):
                x = x - (0.5 * x**3 + (0.75 - y0) * x - x0) / (1.5 * x**2 + 0.75 - y0)
            x = jnp.clip(x, -1.0 + eps, 1.0 - eps)
            below = y0 < 0.5 * x0**2 - 0.25
            above = y0 > 0.25
            xa = jnp.clip(x0, -1.0 + eps, 1.0 - eps)
            q["kb1"] = jnp.clip(jnp.where(below, x, jnp.where(above, xa, x0)), -1.0 + eps, 1.0 - eps)
            q["kb3"] = jnp.where(below, 0.5 * x**2 - 0.25, jnp.where(above, 0.25, y0))
        elif "kb1" in q:
            b = self.kb1_bound(fixed)
            q["kb1"] = jnp.clip(q["kb1"], -b + eps, b - eps)
        elif "kb3" in q:
            q["kb3"] = jnp.clip(q["kb3"], (2 * fixed["kb1"] ** 2 - 1) / 4, 0.25)
        if "r" in q:
            q["r"] = jnp.clip(q["r"], eps, 1.0 - eps)
        return q


_KB0_ONE = 0.5413248546129181  # softplus^-1(1): the unconstrained z0 that gives kb0 = 1
_GENERAL = ("k0", "k1", "k2", "kb1", "kb2", "kb3", "kb4")


@dataclasses.dataclass(frozen=True)
class GeneralFamily(Family):
    """Every moment but the scale (kb0 = 1): the admissible set is the Toeplitz cone (fields: Family's).

    No closed per-parameter ranges, no cheap projection, no single moments held fixed.
    """

    can_fix = False
    can_project = False

    def fabric(self, p: dict) -> Fabric:
        return Fabric(p["k0"], p["k1"], p["k2"], jnp.ones_like(p["k0"]), p["kb1"], p["kb2"], p["kb3"], p["kb4"])

    def _values(self, f: Fabric) -> dict:
        return {n: getattr(f, n) for n in self.params}

    def to_physical(self, z: dict, fixed: dict | None = None) -> dict:
        f = from_unconstrained(jnp.stack([jnp.asarray(_KB0_ONE)] + [z[n] for n in _GENERAL]))
        return {n: getattr(f, n) for n in self.params}

    def log_prior(self, p: dict):
        """The general family's uniform-admissible prior (k0 unbounded, kb0 = 1): uniform in r = k0/(1 + k0) (the
        orthotropic r, k = r/(1 - r) kb), (k1, k2) on the disc k1^2 + k2^2 < k0^2, (kb1 ... kb4) on the (bounded)
        Toeplitz set: density (1 + k0)^-2 (pi k0^2)^-1 x const, log prior = -2 log(1 + k0) - 2 log k0."""
        return -2.0 * jnp.log1p(p["k0"]) - 2.0 * jnp.log(p["k0"])

    def from_physical(self, p: dict, fixed: dict | None = None) -> dict:
        zz = to_unconstrained(self.fabric({n: jnp.asarray(p[n], dtype=float) for n in self.params}))
        return dict(zip(_GENERAL, [zz[i] for i in range(1, 8)]))


FAMILIES = Families(
    (
        OrthotropicFamily("incompressible-orthotropic", ("kb1", "kb3"), (0.0, 0.0)),
        OrthotropicFamily("orthotropic", ("kb1", "kb3", "r"), (0.0, 0.0, 0.5)),
        OrthotropicFamily("rotated", ("kb1", "kb3", "r", "phi"), (0.0, 0.0, 0.5, 0.0)),
        GeneralFamily("general", _GENERAL, (1.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0)),
    )
)  # help(FAMILIES) lists them (fabricfit.fabric.registry)


def family(name) -> Family:
    """The family called ``name``, or ``name`` itself if it is a Family.

    Parameters
    ----------
    name : str or Family
        A key of :data:`FAMILIES`, or a family.

    Returns
    -------
    Family

    Raises
    ------
    ValueError
        One line naming the families, for an unknown name.
    """
    if isinstance(name, Family):
        return name
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}: choose one of {', '.join(FAMILIES)}")
    return FAMILIES[name]
