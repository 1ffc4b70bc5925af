"""Lattices, disorder and packings: the geometry the network is built from.

:class:`Lattice` (Bravais lattices of equal disks: :func:`square`, :func:`triangular`,
:func:`rhombic`), :class:`Disorder`, :class:`Packing` (grains and contacts), and the zero-mode
constant and error shared by building and solving.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

ZERO_MODE_TOL = 1e-9


class ZeroModeError(ValueError):
    """The network has a mechanism (a zero-energy mode): its static problem is singular."""


# ----------------------------------------------------------------------------- lattices
@dataclasses.dataclass(frozen=True)
class Lattice:
    """A Bravais lattice of equal grains: primitive vectors and bond families.

    ``a1``, ``a2``: primitive vectors (grain diameters, y down). ``bonds``: tuples
    ``(m, n, k_par, k_perp)``, one per family: grain at site s bonds to site s + m a1 + n a2.
    """

    a1: tuple
    a2: tuple
    bonds: tuple
    name: str = "lattice"

    @property
    def cell_area(self) -> float:
        """|a1 x a2|: the area per grain."""
        return abs(self.a1[0] * self.a2[1] - self.a1[1] * self.a2[0])

    def vector(self, m, n):
        return np.array(self.a1) * m + np.array(self.a2) * n

    def row_period(self, max_index: int = 12):
        """Shortest horizontal lattice vector (p, q) with p a1 + q a2 = (s_x, 0), s_x > 0, or None."""
        best = None
        for p in range(-max_index, max_index + 1):
            for q in range(-max_index, max_index + 1):
                v = self.vector(p, q)
                if abs(v[1]) < 1e-12 and v[0] > 1e-12 and (best is None or v[0] < best[2] - 1e-12):
                    best = (p, q, float(v[0]))
        return best


def square(angle=0.0, r=0.5, k_par=(1.0, 1.0)) -> Lattice:
    """Square lattice turned by ``angle`` (radians): contacts at alpha = angle and angle + 90 deg.

    ``k_par`` gives the normal stiffness of the two families (two bond stiffnesses if they differ);
    k_perp = r k_par. ``angle = pi/4`` is the paper's 45 degree lattice.
    """
    c, s = math.cos(angle), math.sin(angle)
    ka, kb = k_par
    return Lattice(
        (c, s), (-s, c), ((1, 0, ka, r * ka), (0, 1, kb, r * kb)), name=f"square({math.degrees(angle):.6g} deg)"
    )


def triangular(angle=0.0, r=0.5, k_par=1.0) -> Lattice:
    """Triangular lattice: contacts at alpha = angle, angle + 60, angle + 120 deg (isotropic fabric)."""
    a1 = (math.cos(angle), math.sin(angle))
    a2 = (math.cos(angle + math.pi / 3), math.sin(angle + math.pi / 3))
    b = (k_par, r * k_par)
    return Lattice(a1, a2, ((1, 0) + b, (0, 1) + b, (-1, 1) + b), name=f"triangular({math.degrees(angle):.6g} deg)")


def rhombic(opening, angle=math.pi / 2, r=0.5, k_par=(1.0, 1.0)) -> Lattice:
    """Two contact families at alpha = angle -/+ opening/2 (60 < opening < 120 deg keeps exactly two).

    The default ``angle = pi/2`` centres the rhombus on the vertical (an orthotropic fabric).
    """
    if not (math.pi / 3 < opening < 2 * math.pi / 3):
        raise ValueError(
            f"rhombic opening must lie in (60, 120) deg for two contact families, got {math.degrees(opening):.6g} deg"
        )
    t1, t2 = angle - opening / 2, angle + opening / 2
    ka, kb = k_par
    return Lattice(
        (math.cos(t1), math.sin(t1)),
        (math.cos(t2), math.sin(t2)),
        ((1, 0, ka, r * ka), (0, 1, kb, r * kb)),
        name=f"rhombic({math.degrees(opening):.6g} deg)",
    )


def reference_lattices(r) -> list[Lattice]:
    """The ten lattices the homogenisation is checked on (tests/validation/test_network.py) and reported
    for (benchmarks/network_vs_continuum.py): square at four orientations, triangular at two, two rhombic
    (one rotated off the axes), two squares with unequal contact families; tangential ratio ``r``."""
    return [
        square(0.0, r),
        square(math.pi / 4, r),
        square(0.37, r),
        square(1.1, r),
        triangular(0.0, r),
        triangular(0.2, r),
        rhombic(math.radians(75.0), r=r),
        rhombic(math.radians(100.0), angle=0.4, r=r),
        square(0.0, r, k_par=(1.0, 0.4)),
        square(0.3, r, k_par=(1.0, 2.5)),
    ]


@dataclasses.dataclass(frozen=True)
class Disorder:
    """Seeded disorder: ``remove`` fraction of bonds removed (keeping >= ``min_contacts`` per grain),
    ``stiffness`` relative spread of k_par and k_perp (each bond scaled by 1 + stiffness * U(-1, 1)),
    ``jitter`` standard deviation of Gaussian site displacements (grain diameters)."""

    remove: float = 0.0
    stiffness: float = 0.0
    jitter: float = 0.0
    min_contacts: int = 3

    def __post_init__(self):
        if not (0 <= self.remove < 1) or not (0 <= self.stiffness < 1) or self.jitter < 0:
            raise ValueError(f"disorder out of range: {self} (need 0 <= remove < 1, 0 <= stiffness < 1, jitter >= 0)")

    @property
    def none(self) -> bool:
        return self.remove == 0 and self.stiffness == 0 and self.jitter == 0


# ----------------------------------------------------------------------------- packings
@dataclasses.dataclass(frozen=True)
class Packing:
    """Grains and contacts. Arrays: ``positions (N, 2)``; per contact ``i, j, shift (C, 2)``
    (D = x_j + shift - x_i), ``k_par, k_perp, lever_i, lever_j``; per grain ``row`` (-1 when the
    packing has no rows), ``site (N, 2)`` nominal lattice positions, ``fixed (N, 3)`` booleans for
    the constrained (u_x, u_y, theta). ``cell_area`` is the area per grain, ``period`` the cell's
    periodicity (None, an x period, or two lattice vectors), ``info`` how it was built."""

    positions: np.ndarray
    site: np.ndarray
    i: np.ndarray
    j: np.ndarray
    shift: np.ndarray
    k_par: np.ndarray
    k_perp: np.ndarray
    lever_i: np.ndarray
    lever_j: np.ndarray
    row: np.ndarray
    fixed: np.ndarray
    cell_area: float
    row_spacing: float | None = None
    row_step: float | None = None
    period: object = None
    info: dict = dataclasses.field(default_factory=dict)

    @property
    def n_grains(self) -> int:
        return self.positions.shape[0]

    @property
    def n_contacts(self) -> int:
        return self.i.shape[0]

    def branch(self):
        """Branch vectors D (C, 2), lengths |D|, normals n and tangents t = z^ x n."""
        d = self.positions[self.j] + self.shift - self.positions[self.i]
        length = np.hypot(d[:, 0], d[:, 1])
        n = d / length[:, None]
        t = np.stack([-n[:, 1], n[:, 0]], axis=1)
        return d, length, n, t

    def coordination(self):
        """Number of contacts of each grain."""
        return np.bincount(self.i, minlength=self.n_grains) + np.bincount(self.j, minlength=self.n_grains)
