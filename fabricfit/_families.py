"""Fabric families for fitting: named physical parameters, the fabric they make, and a smooth
bijection from unconstrained reals onto their admissible range.

Every family has kb0 = 1 (responses do not depend on the overall stiffness scale).

* ``incompressible-orthotropic``: kb1, kb3; kb2 = kb4 = 0 and k = 2 kb (Fig. 1's family, r = 2/3).
* ``orthotropic``: kb1, kb3, r = k_perp/k_par (k_i = r/(1-r) kb_i, :meth:`Fabric.with_ratio`).
* ``rotated``: kb1, kb3, r, phi (the orthotropic fabric turned by phi, :meth:`Fabric.rotate`).
* ``general``: k0, k1, k2, kb1, kb2, kb3, kb4 (every moment but the scale).

Admissible ranges (kb0 = 1): rho1 = kb1 in (-1, 1) and rho2 = 4 kb3 in [2 rho1^2 - 1, 1] for the
orthotropic pair, reached as rho1 = D(z1), D(z) = z/sqrt(1+z^2), and rho2 = rho1^2 + (1 - rho1^2) sin(z2):
both faces of the rho2 range (two-direction lattices, e.g. a square lattice) are reached at finite
z2 = -+pi/2, so a fit whose truth lies on the boundary converges there instead of sending z2 to
infinity (rho1 = +-1, a columnar packing, is unstable and stays excluded). r = sigmoid(z); phi = z.
The general family uses :func:`fabricfit.from_unconstrained` (a bijection onto the open interior).
"""

from __future__ import annotations

import dataclasses
from typing import Callable

import jax
import jax.numpy as jnp
import numpy as np

from ._admissible import from_unconstrained, to_unconstrained
from ._fabric import Fabric


def _disc(z):
    return z / jnp.sqrt(1.0 + z * z)


def _disc_inv(d):
    return d / jnp.sqrt(1.0 - d * d)


def _kb1_bound(fixed):
    """The admissible bound on |kb1|: 1, or sqrt((1 + 4 kb3)/2) when kb3 is held fixed."""
    if fixed and "kb3" in fixed and "kb1" not in fixed:
        return jnp.sqrt(0.5 * (1.0 + 4.0 * jnp.asarray(fixed["kb3"], dtype=float)))
    return 1.0


def admissible_range(name: str, kb1=None, kb3=None):
    """(lo, hi, closed) of one orthotropic-family parameter, kb0 = 1, given the values it depends on.

    kb1 in (-b, b) with b = 1, or b = sqrt((1 + 4 kb3)/2) when ``kb3`` is given (held);
    kb3 in [(2 kb1^2 - 1)/4, 1/4] when ``kb1`` is given, [-1/4, 1/4] otherwise (Toeplitz /
    Cauchy-Schwarz: 2 rho1^2 - 1 <= rho2 <= 1); r in (0, 1); anything else (phi, nuisances) unbounded.
    ``closed`` says whether the ends are admissible. Works elementwise on arrays of kb1 / kb3.
    """
    if name == "kb1":
        b = np.sqrt(0.5 * (1.0 + 4.0 * np.asarray(kb3, dtype=float))) if kb3 is not None else 1.0
        return -b, b, False
    if name == "kb3":
        lo = (2.0 * np.asarray(kb1, dtype=float) ** 2 - 1.0) / 4.0 if kb1 is not None else -0.25
        return lo, 0.25, True
    if name == "r":
        return 0.0, 1.0, False
    return -np.inf, np.inf, False


def _orth_fabric(p):
    r = p.get("r", 2.0 / 3.0)
    f = Fabric.with_ratio(r, kb0=1.0, kb1=p["kb1"], kb3=p["kb3"]) if "r" in p else Fabric.incompressible(kb1=p["kb1"], kb3=p["kb3"])
    return f.rotate(p["phi"]) if "phi" in p else f


def _general_fabric(p):
    return Fabric(p["k0"], p["k1"], p["k2"], jnp.ones_like(p["k0"]), p["kb1"], p["kb2"], p["kb3"], p["kb4"])


@dataclasses.dataclass(frozen=True)
class Family:
    """A fabric family: ``params`` (names), ``fabric(p)`` (dict of physical values -> Fabric), and
    ``to_physical`` / ``from_physical`` between unconstrained reals (one per name) and the values."""

    name: str
    params: tuple[str, ...]
    fabric: Callable[[dict], Fabric]
    neutral: dict

    def to_physical(self, z: dict, fixed: dict | None = None) -> dict:
        """Unconstrained reals -> physical values, always admissible (see the module docstring).

        With kb3 in ``fixed`` and kb1 free, kb1 ranges over the admissible |kb1| < sqrt((1 + 4 kb3)/2):
        kb1 = sqrt((1 + 4 kb3)/2) D(z) (a profile in kb3 keeps every iterate admissible)."""
        if self.name == "general":
            full = jnp.stack([jnp.asarray(0.5413248546129181)] + [z[n] for n in ("k0", "k1", "k2", "kb1", "kb2", "kb3", "kb4")])
            f = from_unconstrained(full)  # z0 = softplus^-1(1): kb0 = 1
            return {n: getattr(f, n) for n in self.params}
        p = {}
        rho1 = _disc(z["kb1"]) * _kb1_bound(fixed)
        p["kb1"] = rho1
        p["kb3"] = 0.25 * (rho1**2 + (1.0 - rho1**2) * jnp.sin(z["kb3"]))
        if "r" in self.params:
            p["r"] = jax.nn.sigmoid(z["r"])
        if "phi" in self.params:
            p["phi"] = z["phi"]
        return p

    def from_physical(self, p: dict, fixed: dict | None = None) -> dict:
        """Inverse of :meth:`to_physical` for values strictly inside the admissible range."""
        if self.name == "general":
            zz = to_unconstrained(_general_fabric({n: jnp.asarray(p[n], dtype=float) for n in self.params}))
            return dict(zip(("k0", "k1", "k2", "kb1", "kb2", "kb3", "kb4"), [zz[i] for i in range(1, 8)]))
        rho1 = jnp.asarray(p["kb1"], dtype=float)
        rho2 = 4.0 * jnp.asarray(p["kb3"], dtype=float)
        bound = jnp.asarray(_kb1_bound(fixed))
        z = {"kb1": _disc_inv(rho1 / jnp.where(bound > 0, bound, 1.0)), "kb3": jnp.arcsin(jnp.clip((rho2 - rho1**2) / (1.0 - rho1**2), -1.0, 1.0))}
        if "r" in self.params:
            r = jnp.asarray(p["r"], dtype=float)
            z["r"] = jnp.log(r) - jnp.log1p(-r)
        if "phi" in self.params:
            z["phi"] = jnp.asarray(p["phi"], dtype=float)
        return z


FAMILIES = {
    "incompressible-orthotropic": Family("incompressible-orthotropic", ("kb1", "kb3"), _orth_fabric, {"kb1": 0.0, "kb3": 0.0}),
    "orthotropic": Family("orthotropic", ("kb1", "kb3", "r"), _orth_fabric, {"kb1": 0.0, "kb3": 0.0, "r": 0.5}),
    "rotated": Family("rotated", ("kb1", "kb3", "r", "phi"), _orth_fabric, {"kb1": 0.0, "kb3": 0.0, "r": 0.5, "phi": 0.0}),
    "general": Family("general", ("k0", "k1", "k2", "kb1", "kb2", "kb3", "kb4"), _general_fabric,
                      {"k0": 1.0, "k1": 0.0, "k2": 0.0, "kb1": 0.0, "kb2": 0.0, "kb3": 0.0, "kb4": 0.0}),
}


def family(name: str) -> Family:
    """The family called ``name`` (one-line ValueError listing the choices otherwise)."""
    if name not in FAMILIES:
        raise ValueError(f"unknown family {name!r}: choose one of {', '.join(FAMILIES)}")
    return FAMILIES[name]


def starts(fam: Family, n: int) -> list[dict]:
    """Deterministic multi-start points: the neutral start, then a Halton sequence over z in [-1.2, 1.2]."""
    out = [fam.from_physical(fam.neutral)]
    primes = [2, 3, 5, 7, 11, 13, 17, 19]
    for i in range(1, n):
        z = {}
        for j, name in enumerate(fam.params):
            b, k, v, den = primes[j], i, 0.0, 1.0
            while k:
                den *= b
                k, rem = divmod(k, b)
                v += rem / den
            z[name] = jnp.asarray(2.4 * v - 1.2)
        out.append(z)
    return out[:n]
