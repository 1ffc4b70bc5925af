"""A discrete grain network: the "virtual experiment" behind fabricfit's validation and example data.

Grains are disks with two translations and one rotation each, ``(u_x, u_y, theta)``; bonded
contacts are linear springs with a normal stiffness ``k_par`` and a tangential stiffness
``k_perp``. Coordinates are those of the continuum scenes: x horizontal, **y pointing down**,
theta counter-clockwise in the (x, y) frame (from +x towards +y), z = x^ cross y^.

Contact law. A contact c joins grain i to grain j with branch vector D = x_j - x_i (plus a
period shift in periodic cells), n = D/|D|, t = z^ x n = (-n_y, n_x), and lever arms l_i, l_j
(contact point at x_i + l_i n = x_j - l_j n; l_i = l_j = |D|/2, i.e. the grain radius for
touching equal disks). The relative displacement of the two contact points is::

    delta = u_j - u_i - (l_i theta_i + l_j theta_j) t

(the material point of i at l_i n moves by u_i + theta_i z^ x (l_i n) = u_i + l_i theta_i t, that
of j at -l_j n by u_j - l_j theta_j t). The contact stores the energy
E_c = 1/2 k_par (delta.n)^2 + 1/2 k_perp (delta.t)^2 and carries the **tension force**::

    f = k_par (delta.n) n + k_perp (delta.t) t

which is the force exerted *on i* by j (pulling i towards j when the contact is stretched); j
feels -f. The torques about the centres are tau_i = l_i (f.t) and tau_j = l_j (f.t) (a tangential
force turns both grains the same way). The stiffness matrix is K = B^T diag(k) B with B the
rows delta.n, delta.t above; the static problem K U = F is solved with SuperLU (scipy.sparse).

Stress. Love's formula, tension positive: sigma = (1/A) sum_c f_c (x) D_c (each contact once).
For a single grain g (its cell area A_g): sigma_g = (1/A_g) sum_{c at g} l_g f_c (x) n_c, so the
grain stresses of a cell sum to the cell stress. The continuum scenes report sigma_yy
**compression positive**, so the network reports ``sigma_yy = -sigma_yy(Love)``.

Homogenisation (see :func:`effective_stiffness`). Under a uniform strain eps on a periodic cell
with one grain per cell, the centres move affinely and the rotation theta is uniform, so
delta = (eps - Omega) D with Omega D = theta z^ x D; then sigma = (eps - Omega) Q + P : eps with
Q = (1/A) sum k_perp |D|^2 n n and P = (1/A) sum (k_par - k_perp) |D|^2 n n n n, each contact
counted **once** -- exactly the normalisation of :meth:`fabricfit.Fabric.from_contacts`, and the
tension-positive M = :func:`fabricfit.stiffness`. Torque balance, sum_c |D_c| (f_c.t_c) = 0, gives
theta = :func:`fabricfit.reorientation`.

Layer experiment (see :func:`layer` and :func:`solve`). Lattice sites with 0 <= y <= h and
|x| <= width/2 (or x periodic with that period); the bottom row (y = h) is a rigid base: fixed
(u = 0, theta = 0, "no-slip") or resting on a frictionless wall (u_y = 0 only; one u_x pinned to
remove the rigid slide). A force P (sin angle, cos angle) acts on the centre of the top-centre
grain at the origin. **Depth is measured from the centres of the top row**, where the force
acts; the layer thickness of the matching continuum scene is the distance from the top row to the
base row centres. Row profiles (:func:`row_profiles`) are the per-grain Love stresses
sigma_yy,g at the grain's lattice site (x_g, y_g): sigma_yy,g is the average over the grain's
cell, i.e. the mean of the vertical forces entering from the row above and leaving to the row
below, per unit length of row; without position jitter every interior row integrates exactly to
P (sum_g sigma_yy,g s_x = P, s_x the in-row spacing). The top row integrates to P/2 (its cell
extends half a row above the force, where there is no material). Being a cell average, a grain
value compares best with the continuum averaged over the cell width, ``sensor_width = s_x``
(:func:`continuum_rows` does this; the example data declare it). Near-surface effects of this
choice, measured on 300 d x 60 d layers (benchmarks/network_vs_continuum.py): for the 45 deg
square lattice (no in-row bonds) the best depth shift is 0 and the error falls ~1/y^2 (1e-3 at
10 d); rows with horizontal bonds (triangular) act as a stiffer surface skin: the network
responds as if its surface were 0.30 d above the top row, an error ~0.3 d / y (2 % at 10 d,
0.7 % at 30 d). :func:`cut_profile` gives the alternative horizontal-cut estimator (forces of
the contacts crossing a line y = const, at their crossing points; exact balance with jitter).

Lattices at any other orientation (no horizontal lattice vector, e.g. ``square(0.3)``, the
non-orthotropic fabrics) are cut along the slab (:func:`layer`): no rows, a fixed base band one
bond length L thick, loose surface grains pruned, the force on the grain at the lattice origin,
and the continuum base at the top of the base band. Their profiles come from :func:`cut_profile`
with ``spread=True`` (each crossing spread over its bond family's crossing spacing; plain bins
of 1-4 d carry 5-50 % sampling noise on these quasi-periodic cuts). Measured for ``square(0.3,
r=0.3)``, 120 d x 30 d, no-slip, 1 d bins, |x| <= 20 against the continuum Layer (thickness 29 d,
sensor_width 1) of the network's own fabric: 3.0 / 2.3 / 1.2 / 0.8 % at depth 5 / 10 / 15 / 20 d;
moving the continuum base by +-0.25 d changes this by <= 0.1 %, while a surface depth shift of
-0.3 d (continuum depth y - 0.3) would lower it to 1.2 % at 10 d. The profiles are strongly
asymmetric: |s(x) - s(-x)| / |s| = 0.49 at 10 d (the continuum's own: 0.48). ``triangular(0.2,
r=0.5)`` (isotropic fabric), same set-up: 1.8 / 0.7 / 0.5 / 0.3 %, asymmetry 0.6 % at 10 d.

Linear bonded contacts carry tension as well as compression: the network is the linear response
about a prestressed state (bonded or preloaded contacts), not a cohesionless packing, and its
stresses can have either sign (under a point force on a 120 d x 30 d layer, 33 % of the loaded
contacts of the triangular lattice are stretched, the largest at 8 % of the largest compression;
45 deg square lattice: 18 % and 1 %).

Disorder breaks the one-grain-per-cell exactness: grains then relax non-affinely, and the relaxed
network is softer than, and differently anisotropic from, the affine theory built on its contacts
(measured in the benchmark: tr M drops to 0.87 / 0.65 / 0.29 of the affine value at the benchmark's
disorder levels s = 0.25 / 0.5 / 1, and the relaxed M is not reachable by any admissible fabric).
This is physics, not a bug: disordered data fitted with the affine theory give an effective fabric.

Zero modes (mechanisms) are detected, not solved through: the symmetric LDL^T pivots of K
(SuperLU with diagonal pivoting) are compared with its largest diagonal entry; a pivot below
``ZERO_MODE_TOL`` times that means K is singular, and the null vectors (shift-invert Lanczos)
are classified -- "gear" modes (alternating grain rotations with zero slip, as in a square
lattice whose base rotations are free), "rotation" modes (k_perp = 0 leaves rotations free) or
localised mechanisms (e.g. chains of two-contact grains after bond removal) -- and a one-line
:class:`ZeroModeError` names them.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import scipy.sparse as sp
import scipy.sparse.linalg as spla

ZERO_MODE_TOL = 1e-9

__all__ = [
    "Lattice",
    "Disorder",
    "Packing",
    "Response",
    "Profile",
    "ZeroModeError",
    "square",
    "triangular",
    "rhombic",
    "unit_cell",
    "periodic_cell",
    "layer",
    "stiffness_matrix",
    "solve",
    "homogenise",
    "effective_stiffness",
    "contacts",
    "fabric",
    "grain_stress",
    "row_profiles",
    "cut_profile",
    "continuum_scene",
    "continuum_rows",
    "contact_forces",
]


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
    return Lattice((c, s), (-s, c), ((1, 0, ka, r * ka), (0, 1, kb, r * kb)), name=f"square({math.degrees(angle):.6g} deg)")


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
        raise ValueError(f"rhombic opening must lie in (60, 120) deg for two contact families, got {math.degrees(opening):.6g} deg")
    t1, t2 = angle - opening / 2, angle + opening / 2
    ka, kb = k_par
    return Lattice((math.cos(t1), math.sin(t1)), (math.cos(t2), math.sin(t2)), ((1, 0, ka, r * ka), (0, 1, kb, r * kb)),
                   name=f"rhombic({math.degrees(opening):.6g} deg)")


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


def _apply_disorder(rng, positions, bi, bj, kp, kt, n_grains, disorder, movable, protect=None):
    """Jitter movable positions, scale stiffnesses, remove bonds; all draws from ``rng`` in a fixed order."""
    positions = positions.copy()
    if disorder.jitter > 0:
        dx = rng.normal(scale=disorder.jitter, size=positions.shape)
        positions[movable] += dx[movable]
    if disorder.stiffness > 0:
        s = 1.0 + disorder.stiffness * rng.uniform(-1.0, 1.0, size=kp.shape)
        kp, kt = kp * s, kt * s
    keep = np.ones(bi.shape, dtype=bool)
    if disorder.remove > 0:
        target = int(round(disorder.remove * bi.size))
        order = rng.permutation(bi.size)
        deg = np.bincount(bi, minlength=n_grains) + np.bincount(bj, minlength=n_grains)
        removed = 0
        for c in order:
            if removed >= target:
                break
            a, b = bi[c], bj[c]
            if protect is not None and protect[c]:
                continue
            if deg[a] > disorder.min_contacts and deg[b] > disorder.min_contacts:
                keep[c] = False
                deg[a] -= 1
                deg[b] -= 1
                removed += 1
    return positions, keep, kp, kt


def _levers(length):
    return 0.5 * length, 0.5 * length


def unit_cell(lattice: Lattice) -> Packing:
    """One grain per periodic cell (the Bravais cell): every bond joins the grain to an image of itself."""
    shifts = np.array([lattice.vector(m, n) for (m, n, _, _) in lattice.bonds], dtype=float)
    c = len(lattice.bonds)
    length = np.hypot(shifts[:, 0], shifts[:, 1])
    li, lj = _levers(length)
    z = np.zeros(c, dtype=int)
    return Packing(
        positions=np.zeros((1, 2)), site=np.zeros((1, 2)), i=z, j=z, shift=shifts,
        k_par=np.array([b[2] for b in lattice.bonds], float), k_perp=np.array([b[3] for b in lattice.bonds], float),
        lever_i=li, lever_j=lj, row=np.array([-1]), fixed=np.zeros((1, 3), bool), cell_area=lattice.cell_area,
        period=(tuple(lattice.a1), tuple(lattice.a2)), info=dict(kind="unit_cell", lattice=lattice.name),
    )


def periodic_cell(lattice: Lattice, n1: int, n2: int, disorder: Disorder = Disorder(), seed=None) -> Packing:
    """A periodic supercell of n1 x n2 Bravais cells (periods n1 a1 and n2 a2), optionally disordered."""
    if n1 < 1 or n2 < 1:
        raise ValueError(f"periodic_cell needs n1, n2 >= 1, got {n1}, {n2}")
    m, n = np.meshgrid(np.arange(n1), np.arange(n2), indexing="ij")
    m, n = m.ravel(), n.ravel()
    a1, a2 = np.array(lattice.a1), np.array(lattice.a2)
    site = m[:, None] * a1 + n[:, None] * a2
    index = lambda mm, nn: (mm % n1) * n2 + (nn % n2)
    bi, bj, sh, kp, kt = [], [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        mj, nj = m + dm, n + dn
        wrap = (mj // n1)[:, None] * (n1 * a1) + (nj // n2)[:, None] * (n2 * a2)
        bi.append(index(m, n)); bj.append(index(mj, nj)); sh.append(wrap)
        kp.append(np.full(m.size, kpar)); kt.append(np.full(m.size, kperp))
    bi, bj, sh, kp, kt = (np.concatenate(v) for v in (bi, bj, sh, kp, kt))
    rng = np.random.default_rng(seed)
    pos, keep, kp, kt = _apply_disorder(rng, site, bi, bj, kp, kt, site.shape[0], disorder, np.ones(site.shape[0], bool))
    bi, bj, sh, kp, kt = bi[keep], bj[keep], sh[keep], kp[keep], kt[keep]
    d = pos[bj] + sh - pos[bi]
    length = np.hypot(d[:, 0], d[:, 1])
    li, lj = _levers(length)
    return Packing(
        positions=pos, site=site, i=bi, j=bj, shift=sh, k_par=kp, k_perp=kt, lever_i=li, lever_j=lj,
        row=np.full(site.shape[0], -1), fixed=np.zeros((site.shape[0], 3), bool), cell_area=lattice.cell_area,
        period=(tuple(n1 * a1), tuple(n2 * a2)),
        info=dict(kind="periodic_cell", lattice=lattice.name, n1=n1, n2=n2, seed=seed, disorder=dataclasses.asdict(disorder)),
    )


def layer(
    lattice: Lattice,
    width: float,
    thickness: float,
    *,
    base: str = "no-slip",
    periodic: bool = False,
    disorder: Disorder = Disorder(),
    seed=None,
) -> Packing:
    """A layer of the lattice: sites with 0 <= y <= thickness (y down), |x| <= width/2.

    **Lattices with horizontal rows** (a horizontal lattice vector of index <= 12, spacing s_x;
    row spacing s_y = cell_area/s_x: the square lattice at 0 or 45 deg, the triangular and
    symmetric rhombic lattices). Rows are k = 0 (top, through the origin, where the force acts)
    ... K (the base, at y = K s_y <= thickness). ``base``: "no-slip" fixes (u_x, u_y, theta) of
    the base row; "frictionless" fixes only u_y there (plus u_x of the base grain under the load,
    against the rigid slide). ``periodic``: x periodic with period ``width`` (rounded to a
    multiple of s_x), else free sides. ``disorder`` (seeded by ``seed``) jitters all grains but
    the base row and the loaded grain, scales stiffnesses and removes bonds (never bonds of the
    top two rows, where removal leaves surface mechanisms; each grain keeps >=
    ``disorder.min_contacts`` contacts).

    **Any other orientation** (e.g. ``square(0.3)``, ``triangular(0.2)``, a tilted rhombic
    lattice): the lattice is cut along the slab, with no rows (``row`` = -1, ``row_spacing`` =
    None; use :func:`cut_profile` for profiles, :func:`row_profiles` raises).

    - Sites: 0 <= y <= thickness and |x| <= width/2. ``periodic=True`` raises (no lattice
      period along x); ``base="frictionless"`` raises (the base is a band of grains at
      different depths, not a row on a wall: pinning only their u_y leaves the band's own
      springs as a stiff skin, not sigma_xy = 0).
    - Base: the grains within one bond length L (the longest bond) of the bottom,
      y > thickness - L, all fixed (u, theta = 0; "no-slip"). Every free grain then has all its
      downward bonds (length <= L) inside the packing.
    - Loose surface grains: a free grain with fewer than 2 non-collinear contacts (cut off at the
      top surface or at a side corner) is removed, repeatedly until none is left. Then, while the
      free stiffness is singular (the pivot test and null vectors of :func:`solve`'s zero-mode
      detection), the grains with <= 2 contacts that move in a zero mode (e.g. a chain of three
      two-contact grains along a side) are removed too, repeatedly (skipped when some k_perp = 0:
      free rotations are left for :func:`solve` to report). The count is ``info["pruned"]``; any
      mechanism left is reported by :func:`solve` (ZeroModeError). Pruning comes before disorder,
      whose bond removal keeps the ``disorder.min_contacts`` rule.
    - Loaded grain: after pruning, the free grain nearest x = 0, the top-most among ties (in
      practice the lattice origin, at y = 0); depth is measured from its centre.
    - Continuum thickness ``info["thickness"]``: from the loaded grain to the *top* of the base
      band, thickness - L (the best of the choices measured, see the module docstring);
      ``info["slab"]`` keeps the requested thickness, ``info["bond_length"]`` is L.
    - Disorder as above, with "the top two rows" read as "bonds with an end less than L below
      the loaded grain".
    """
    if base not in ("no-slip", "frictionless"):
        raise ValueError(f"unknown base {base!r}: choose 'no-slip' or 'frictionless'")
    if lattice.row_period() is None:
        return _cut_layer(lattice, width, thickness, base, periodic, disorder, seed)
    return _row_layer(lattice, width, thickness, base, periodic, disorder, seed)


def _row_layer(lattice, width, thickness, base, periodic, disorder, seed):
    """:func:`layer` for a lattice with horizontal rows (unchanged row construction)."""
    p, q, sx = lattice.row_period()
    sy = lattice.cell_area / sx
    n_rows = int(math.floor(thickness / sy + 1e-9)) + 1
    if n_rows < 3:
        raise ValueError(f"thickness {thickness} holds fewer than 3 rows (row spacing {sy:.6g})")
    # enumerate integer sites (m, n) covering the box
    a = np.array([lattice.a1, lattice.a2]).T  # columns a1, a2
    ainv = np.linalg.inv(a)
    half = width / 2 + 1e-9
    ymax = (n_rows - 1) * sy + 1e-9
    corners = np.array([[-half, -1e-9], [half, -1e-9], [-half, ymax], [half, ymax]]) @ ainv.T
    lo, hi = np.floor(corners.min(0)) - 1, np.ceil(corners.max(0)) + 1
    mm, nn = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    mm, nn = mm.ravel().astype(np.int64), nn.ravel().astype(np.int64)
    xy = np.stack([mm, nn], 1) @ a.T
    rows = np.rint(xy[:, 1] / sy)
    if periodic:
        n_per = max(int(round(width / sx)), 2)
        width = n_per * sx
        ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (xy[:, 0] >= -width / 2 - 1e-9) & (xy[:, 0] < width / 2 - 1e-9)
    else:
        ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (np.abs(xy[:, 0]) <= half)
    mm, nn, xy, rows = mm[ok], nn[ok], xy[ok], rows[ok].astype(int)
    order = np.lexsort((xy[:, 0], rows))
    mm, nn, xy, rows = mm[order], nn[order], xy[order], rows[order]
    key = {(int(a_), int(b_)): k for k, (a_, b_) in enumerate(zip(mm, nn))}
    bi, bj, sh, kp, kt = [], [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        for g in range(mm.size):
            tm, tn = int(mm[g] + dm), int(nn[g] + dn)
            s = np.zeros(2)
            if periodic:
                x = xy[g, 0] + lattice.vector(dm, dn)[0]
                w = math.floor((x + width / 2) / width + 1e-9)
                tm, tn = tm - w * n_per * p, tn - w * n_per * q
                s = np.array([w * width, 0.0])
            h = key.get((tm, tn))
            if h is None or h == g:
                continue
            bi.append(g); bj.append(h); sh.append(s); kp.append(kpar); kt.append(kperp)
    bi, bj = np.array(bi, dtype=np.int64), np.array(bj, dtype=np.int64)
    sh, kp, kt = np.array(sh, float).reshape(-1, 2), np.array(kp, float), np.array(kt, float)
    # free sides: drop (iteratively) non-base grains left with a single contact at the corners
    while True:
        deg = np.bincount(bi, minlength=xy.shape[0]) + np.bincount(bj, minlength=xy.shape[0])
        drop = (deg < 2) & (rows != n_rows - 1)
        if not np.any(drop):
            break
        keep_g = ~drop
        new_index = np.cumsum(keep_g) - 1
        keep_b = keep_g[bi] & keep_g[bj]
        bi, bj, sh, kp, kt = new_index[bi[keep_b]], new_index[bj[keep_b]], sh[keep_b], kp[keep_b], kt[keep_b]
        xy, rows = xy[keep_g], rows[keep_g]
    base_row = rows == n_rows - 1
    loaded = int(np.flatnonzero((rows == 0) & (np.abs(xy[:, 0]) < 1e-9))[0])
    movable = ~base_row
    movable[loaded] = False
    rng = np.random.default_rng(seed)
    protect = (rows[bi] <= 1) | (rows[bj] <= 1)  # removal near the free surface leaves mechanisms
    pos, keep, kp, kt = _apply_disorder(rng, xy, bi, bj, kp, kt, xy.shape[0], disorder, movable, protect)
    bi, bj, sh, kp, kt = bi[keep], bj[keep], sh[keep], kp[keep], kt[keep]
    fixed = np.zeros((xy.shape[0], 3), bool)
    if base == "no-slip":
        fixed[base_row] = True
    else:
        fixed[base_row, 1] = True
        below = np.flatnonzero(base_row)[np.argmin(np.abs(xy[base_row, 0]))]
        fixed[below, 0] = True
    d = pos[bj] + sh - pos[bi]
    length = np.hypot(d[:, 0], d[:, 1])
    li, lj = _levers(length)
    return Packing(
        positions=pos, site=xy, i=bi, j=bj, shift=sh, k_par=kp, k_perp=kt, lever_i=li, lever_j=lj,
        row=rows, fixed=fixed, cell_area=lattice.cell_area, row_spacing=sy, row_step=sx,
        period=(width if periodic else None),
        info=dict(kind="layer", lattice=lattice.name, width=width, thickness=(n_rows - 1) * sy, n_rows=n_rows,
                  base=base, periodic=periodic, seed=seed, disorder=dataclasses.asdict(disorder), loaded=loaded),
    )


def _drop_grains(drop, xy, is_base, bi, bj, kp, kt):
    """Remove the grains flagged in ``drop`` and their bonds, renumbering the remaining bonds."""
    keep_g = ~drop
    new_index = np.cumsum(keep_g) - 1
    keep_b = keep_g[bi] & keep_g[bj]
    return xy[keep_g], is_base[keep_g], new_index[bi[keep_b]], new_index[bj[keep_b]], kp[keep_b], kt[keep_b]


def _loose_grains(n_grains, bi, bj, n, candidates, tol=1e-6):
    """Grains among ``candidates`` with fewer than 2 non-collinear contacts (normals ``n`` per bond)."""
    g = np.concatenate([bi, bj])
    nn = np.concatenate([n, n])  # collinearity ignores the sign of the normal
    first = np.full(n_grains, -1)
    order = np.argsort(g, kind="stable")
    gs = g[order]
    starts = np.flatnonzero(np.r_[True, gs[1:] != gs[:-1]]) if gs.size else np.zeros(0, int)
    first[gs[starts]] = order[starts]
    spread = np.zeros(n_grains)
    ref = nn[first[g]]
    np.maximum.at(spread, g, np.abs(ref[:, 0] * nn[:, 1] - ref[:, 1] * nn[:, 0]))
    return candidates & (spread <= tol)


def _mechanism_grains(xy, bi, bj, kp, kt, is_base):
    """Grains with <= 2 contacts that move in a zero mode of the free stiffness (None: no zero mode).

    Uses the pivot test of :func:`_factorize` and the null vectors of :func:`_diagnose`."""
    n_g = xy.shape[0]
    d = xy[bj] - xy[bi]
    length = np.hypot(d[:, 0], d[:, 1])
    li, lj = _levers(length)
    z = np.zeros((n_g, 3), bool)
    z[is_base] = True
    p = Packing(positions=xy, site=xy, i=bi, j=bj, shift=np.zeros((bi.size, 2)), k_par=kp, k_perp=kt, lever_i=li,
                lever_j=lj, row=np.full(n_g, -1), fixed=z, cell_area=1.0)
    free = ~z.ravel()
    kff = stiffness_matrix(p)[free][:, free]
    try:
        _factorize(p, kff, free, True)
        return None
    except ZeroModeError:
        pass
    scale = float(np.max(np.abs(kff.diagonal())))
    n = kff.shape[0]
    k = min(6, n - 1)
    if n <= 600:
        w, v = np.linalg.eigh(kff.toarray())
        w, v = w[:k], v[:, :k]
    else:
        w, v = spla.eigsh(kff.tocsc(), k=k, sigma=-1e-6 * scale, which="LM")
    modes = v[:, np.abs(w) < 1e-7 * scale]
    if modes.shape[1] == 0:
        return np.zeros(n_g, bool)
    full = np.zeros((3 * n_g, modes.shape[1]))
    full[free] = modes
    amp = np.sqrt(np.sum(full.reshape(n_g, 3, -1) ** 2, axis=(1, 2)))
    return (amp > 1e-3 * amp.max()) & (p.coordination() <= 2) & ~is_base


def _cut_layer(lattice, width, thickness, base, periodic, disorder, seed):
    """:func:`layer` for a lattice without horizontal rows: a slab cut from the lattice."""
    if periodic:
        raise ValueError(f"periodic=True needs a lattice period along x, and {lattice.name} has no horizontal lattice vector: "
                         "use periodic=False (free sides) or a lattice with horizontal rows")
    if base != "no-slip":
        raise ValueError(f"base={base!r} needs horizontal grain rows (a base row on a wall); {lattice.name} has none: "
                         "use base='no-slip' (a fixed base band) or a lattice with horizontal rows")
    bond = np.array([lattice.vector(m, n) for (m, n, _, _) in lattice.bonds], dtype=float)
    blen = float(np.max(np.hypot(bond[:, 0], bond[:, 1])))
    if thickness < 3 * blen:
        raise ValueError(f"thickness {thickness} is less than 3 bond lengths ({blen:.6g}): no free grains above the base band")
    a = np.array([lattice.a1, lattice.a2]).T
    ainv = np.linalg.inv(a)
    half = width / 2 + 1e-9
    ymax = thickness + 1e-9
    corners = np.array([[-half, -1e-9], [half, -1e-9], [-half, ymax], [half, ymax]]) @ ainv.T
    lo, hi = np.floor(corners.min(0)) - 1, np.ceil(corners.max(0)) + 1
    mm, nn = np.meshgrid(np.arange(lo[0], hi[0] + 1), np.arange(lo[1], hi[1] + 1), indexing="ij")
    mm, nn = mm.ravel().astype(np.int64), nn.ravel().astype(np.int64)
    xy = np.stack([mm, nn], 1) @ a.T
    ok = (xy[:, 1] > -1e-9) & (xy[:, 1] < ymax) & (np.abs(xy[:, 0]) <= half)
    mm, nn, xy = mm[ok], nn[ok], xy[ok]
    order = np.lexsort((xy[:, 0], xy[:, 1]))
    mm, nn, xy = mm[order], nn[order], xy[order]
    key = {(int(a_), int(b_)): k for k, (a_, b_) in enumerate(zip(mm, nn))}
    bi, bj, kp, kt = [], [], [], []
    for dm, dn, kpar, kperp in lattice.bonds:
        for g in range(mm.size):
            h = key.get((int(mm[g] + dm), int(nn[g] + dn)))
            if h is None or h == g:
                continue
            bi.append(g); bj.append(h); kp.append(kpar); kt.append(kperp)
    bi, bj = np.array(bi, dtype=np.int64), np.array(bj, dtype=np.int64)
    kp, kt = np.array(kp, float), np.array(kt, float)
    is_base = xy[:, 1] > thickness - blen + 1e-9
    # loose surface grains (top surface, side corners): fewer than 2 non-collinear contacts; iterate
    pruned = 0
    while True:
        d = xy[bj] - xy[bi]
        drop = _loose_grains(xy.shape[0], bi, bj, d / np.hypot(d[:, 0], d[:, 1])[:, None], ~is_base)
        if not np.any(drop):
            break
        pruned += int(np.sum(drop))
        xy, is_base, bi, bj, kp, kt = _drop_grains(drop, xy, is_base, bi, bj, kp, kt)
    # mechanisms left by the cut (e.g. a chain of >= 3 two-contact grains along a side): the null
    # vectors of the free stiffness (the zero-mode detection of solve) name them; drop their grains
    # with <= 2 contacts and repeat. Skipped when some k_perp = 0 (free rotations: solve reports them).
    while np.all(kt > 0) and bi.size:
        mech = _mechanism_grains(xy, bi, bj, kp, kt, is_base)
        if mech is None or not np.any(mech):
            break
        pruned += int(np.sum(mech))
        xy, is_base, bi, bj, kp, kt = _drop_grains(mech, xy, is_base, bi, bj, kp, kt)
    free_g = np.flatnonzero(~is_base)
    loaded = int(free_g[np.lexsort((xy[free_g, 1], np.round(np.abs(xy[free_g, 0]), 9)))[0]])
    y0 = float(xy[loaded, 1])
    xy = xy - np.array([0.0, y0])
    movable = ~is_base
    movable[loaded] = False
    rng = np.random.default_rng(seed)
    protect = (xy[bi, 1] < blen - 1e-9) | (xy[bj, 1] < blen - 1e-9)  # removal near the free surface leaves mechanisms
    pos, keep, kp, kt = _apply_disorder(rng, xy, bi, bj, kp, kt, xy.shape[0], disorder, movable, protect)
    bi, bj, kp, kt = bi[keep], bj[keep], kp[keep], kt[keep]
    fixed = np.zeros((xy.shape[0], 3), bool)
    fixed[is_base] = True
    sh = np.zeros((bi.size, 2))
    d = pos[bj] + sh - pos[bi]
    length = np.hypot(d[:, 0], d[:, 1])
    li, lj = _levers(length)
    h_cont = thickness - blen - y0  # continuum base: the top of the base band (module docstring)
    return Packing(
        positions=pos, site=xy, i=bi, j=bj, shift=sh, k_par=kp, k_perp=kt, lever_i=li, lever_j=lj,
        row=np.full(xy.shape[0], -1), fixed=fixed, cell_area=lattice.cell_area, row_spacing=None, row_step=None,
        period=None,
        info=dict(kind="layer", lattice=lattice.name, width=width, thickness=h_cont, slab=thickness, n_rows=None,
                  base=base, periodic=False, seed=seed, disorder=dataclasses.asdict(disorder), loaded=loaded,
                  bond_length=blen, base_top=thickness - blen - y0, pruned=pruned),
    )


# ----------------------------------------------------------------------------- mechanics
def _compatibility(packing: Packing, rotations: bool = True):
    """B (2C x 3N): rows delta.n and delta.t of every contact, columns (u_x, u_y, theta) per grain."""
    _, _, n, t = packing.branch()
    c = packing.n_contacts
    i, j = packing.i, packing.j
    rows_n, rows_t = 2 * np.arange(c), 2 * np.arange(c) + 1
    r, col, val = [], [], []
    for k in range(2):
        r += [rows_n, rows_n, rows_t, rows_t]
        col += [3 * j + k, 3 * i + k, 3 * j + k, 3 * i + k]
        val += [n[:, k], -n[:, k], t[:, k], -t[:, k]]
    if rotations:
        r += [rows_t, rows_t]
        col += [3 * i + 2, 3 * j + 2]
        val += [-packing.lever_i, -packing.lever_j]
    b = sp.coo_matrix((np.concatenate(val), (np.concatenate(r), np.concatenate(col))), shape=(2 * c, 3 * packing.n_grains))
    return b.tocsr()


def _spring_diag(packing: Packing):
    k = np.empty(2 * packing.n_contacts)
    k[0::2], k[1::2] = packing.k_par, packing.k_perp
    return k


def stiffness_matrix(packing: Packing, rotations: bool = True):
    """K = B^T diag(k_par, k_perp) B (3N x 3N, sparse CSR), DOFs (u_x, u_y, theta) per grain."""
    b = _compatibility(packing, rotations)
    return (b.T @ sp.diags(_spring_diag(packing)) @ b).tocsr()


def _describe_grain(packing, g):
    s = f"grain {g}"
    if packing.row[g] >= 0:
        s += f" (row {packing.row[g]}, x={packing.site[g, 0]:.4g})"
    elif packing.info.get("kind") == "layer":
        s += f" (x={packing.site[g, 0]:.4g}, y={packing.site[g, 1]:.4g})"
    return s


def _diagnose(packing, kff, free, rotations, scale):
    """Classify the null space of the free-DOF stiffness; return a one-line description."""
    n = kff.shape[0]
    kmodes = min(6, n - 1)
    try:
        if n <= 600:
            w, v = np.linalg.eigh(kff.toarray())
            w, v = w[:kmodes], v[:, :kmodes]
        else:
            w, v = spla.eigsh(kff, k=kmodes, sigma=-1e-6 * scale, which="LM")
    except Exception:  # pragma: no cover - diagnosis is best effort
        return "singular stiffness (zero pivot); could not compute its null vectors"
    zero = np.abs(w) < 1e-7 * scale
    modes = v[:, zero] if np.any(zero) else v[:, np.argsort(np.abs(w))[:1]]
    count = f"{'>= ' if np.all(zero) and kmodes < n else ''}{max(int(np.sum(zero)), 1)} zero mode(s)"
    full = np.zeros((3 * packing.n_grains, modes.shape[1]))
    full[free] = modes
    u = full.reshape(packing.n_grains, 3, -1)
    amp = np.sqrt(np.sum(u**2, axis=(1, 2)))
    active = np.flatnonzero(amp > 1e-3 * amp.max())
    top = active[np.argsort(-amp[active])][:2]
    where = ", ".join(_describe_grain(packing, g) for g in top)
    th = u[:, 2, :]
    rot_only = np.sum(th**2) > (1 - 1e-8) * np.sum(u**2)
    if rotations and rot_only:
        slip = packing.lever_i[:, None] * th[packing.i] + packing.lever_j[:, None] * th[packing.j]
        if np.all(np.abs(slip) < 1e-6 * np.abs(th).max()):
            return (f"{count}: gear mode (alternating rotations of {active.size} grains with zero slip at every contact, "
                    f"e.g. {where}); fix some rotation (e.g. base='no-slip') or use a non-bipartite packing")
        return f"{count}: free grain rotations ({active.size} grains, e.g. {where})"
    deg = packing.coordination()
    two = int(np.sum(deg[active] <= 2))
    return (f"{count}: mechanism spanning {active.size} grain(s), e.g. {where}; {two} of them have <= 2 contacts "
            "(chains of two-contact grains, or too few contacts for central-force rigidity)")


def _factorize(packing, kff, free, rotations):
    """SuperLU with diagonal pivoting (LDL^T pivots for SPD K); raise ZeroModeError on a zero pivot."""
    scale = float(np.max(np.abs(kff.diagonal()))) if kff.shape[0] else 1.0
    cnt = packing.coordination()
    free_g = np.unique(np.flatnonzero(free) // 3)
    lonely = free_g[cnt[free_g] == 0]
    if lonely.size:
        raise ZeroModeError(f"singular network: {lonely.size} free grain(s) without contacts, e.g. {_describe_grain(packing, lonely[0])}")
    if rotations and np.any(free[2::3]):
        kt_max = np.zeros(packing.n_grains)
        np.maximum.at(kt_max, packing.i, packing.k_perp)
        np.maximum.at(kt_max, packing.j, packing.k_perp)
        spin = np.flatnonzero(free[2::3] & (kt_max == 0))
        if spin.size:
            raise ZeroModeError(f"singular network: {spin.size} zero mode(s): free grain rotations, k_perp = 0 at every contact of "
                                f"{_describe_grain(packing, spin[0])} and others; pass rotations=False (torque-free grains)")
    try:
        lu = spla.splu(kff.tocsc(), permc_spec="MMD_AT_PLUS_A", diag_pivot_thresh=0.0, options=dict(SymmetricMode=True))
        piv = np.abs(lu.U.diagonal())
        bad = piv.min() < ZERO_MODE_TOL * scale
    except RuntimeError:
        lu, bad = None, True
    if bad:
        raise ZeroModeError("singular network: " + _diagnose(packing, kff, free, rotations, scale))
    return lu


@dataclasses.dataclass(frozen=True)
class Response:
    """Solution of a layer experiment: ``u (N, 2)``, ``theta (N,)`` (grain reorientations,
    counter-clockwise in the (x, y-down) frame), ``force (C, 2)`` the tension force f on grain i of
    each contact, ``reaction (N, 3)`` the forces and torque the base exerts on each grain, ``load``
    the applied force vector and the loaded grain."""

    u: np.ndarray
    theta: np.ndarray
    force: np.ndarray
    reaction: np.ndarray
    load: tuple
    loaded: int


def contact_forces(packing: Packing, u, theta):
    """Tension forces f = k_par (delta.n) n + k_perp (delta.t) t on grain i of every contact."""
    _, _, n, t = packing.branch()
    du = u[packing.j] - u[packing.i]
    dn = np.sum(du * n, axis=1)
    dt = np.sum(du * t, axis=1) - packing.lever_i * theta[packing.i] - packing.lever_j * theta[packing.j]
    return (packing.k_par * dn)[:, None] * n + (packing.k_perp * dt)[:, None] * t


def solve(packing: Packing, force: float = 1.0, angle: float = 0.0, grain: int | None = None, rotations: bool = True) -> Response:
    """Static response to a force P (sin angle, cos angle) (y down) on the centre of ``grain``
    (default: the layer's top-centre grain). ``rotations=False`` freezes every theta at 0.

    Raises :class:`ZeroModeError` (one line, naming the mode) if the free stiffness is singular.
    """
    g = packing.info.get("loaded") if grain is None else grain
    if g is None:
        raise ValueError("solve needs a loaded grain (a layer packing, or grain=...)")
    k = stiffness_matrix(packing, rotations)
    fixed = packing.fixed.copy()
    if not rotations:
        fixed[:, 2] = True
    free = ~fixed.ravel()
    if packing.period is not None and np.all(packing.fixed[:, 0] == False) and packing.info.get("kind") == "layer":  # noqa: E712
        raise ValueError("an x-periodic layer needs a base that fixes u_x somewhere")
    kff = k[free][:, free]
    lu = _factorize(packing, kff, free, rotations)
    f = np.zeros(3 * packing.n_grains)
    f[3 * g] = force * math.sin(angle)
    f[3 * g + 1] = force * math.cos(angle)
    x = np.zeros(3 * packing.n_grains)
    x[free] = lu.solve(f[free])
    reaction = (k @ x - f).reshape(-1, 3)  # K x = f + R: R is what the supports exert on the grains
    reaction[free.reshape(-1, 3)] = 0.0
    uu = x.reshape(-1, 3)
    return Response(u=uu[:, :2].copy(), theta=uu[:, 2].copy(), force=contact_forces(packing, uu[:, :2], uu[:, 2]),
                    reaction=reaction, load=(force * math.sin(angle), force * math.cos(angle)), loaded=g)


# ----------------------------------------------------------------------------- homogenisation
def _voigt(strain):
    e = np.asarray(strain, dtype=float)
    return np.array([[e[0], e[2] / 2], [e[2] / 2, e[1]]])


def _gear_possible(packing: Packing) -> bool:
    """True when alternating rotations theta_i = +-1 give zero slip everywhere: a bipartite contact
    graph (2-colourable, no self-image bonds) with equal lever arms at every contact."""
    if np.any(packing.i == packing.j) or not np.allclose(packing.lever_i, packing.lever_j):
        return False
    g = sp.coo_matrix((np.ones(packing.n_contacts), (packing.i, packing.j)), shape=(packing.n_grains,) * 2)
    colour = np.full(packing.n_grains, -1)
    adj = (g + g.T).tocsr()
    for start in range(packing.n_grains):
        if colour[start] >= 0:
            continue
        colour[start], stack = 0, [start]
        while stack:
            a = stack.pop()
            for b in adj.indices[adj.indptr[a]:adj.indptr[a + 1]]:
                if colour[b] < 0:
                    colour[b] = 1 - colour[a]
                    stack.append(b)
                elif colour[b] == colour[a]:
                    return False
    return True


def homogenise(packing: Packing, strain, relax: str = "rotations", pin_gear: bool = True):
    """Stress of a periodic packing under a uniform strain (Voigt [exx, eyy, 2 exy]).

    Centres move as u = eps x + v (v periodic); ``relax``: "none" (v = 0, theta = 0: affine and
    frozen rotations), "rotations" (v = 0, theta by torque balance) or "all" (v and theta by force
    and torque balance; one grain's translation pinned, and with ``pin_gear`` its rotation too when
    the packing admits the alternating-rotation gear mode, which never couples to a uniform strain,
    so pinning it changes no stress). Returns (sigma, theta): the Love stress
    (tension positive, Voigt [sxx, syy, sxy] of the symmetric part) per unit area of the cell and
    the grain rotations. Zero modes raise :class:`ZeroModeError`.
    """
    if relax not in ("none", "rotations", "all"):
        raise ValueError(f"relax must be 'none', 'rotations' or 'all', got {relax!r}")
    eps = _voigt(strain)
    d, _, n, t = packing.branch()
    ed = d @ eps.T  # eps . D
    delta0 = np.concatenate([np.sum(ed * n, 1)[:, None], np.sum(ed * t, 1)[:, None]], 1).ravel()  # (dn, dt) interleaved
    kd = _spring_diag(packing)
    N = packing.n_grains
    x = np.zeros(3 * N)
    if relax != "none":
        b = _compatibility(packing, True)
        free = np.zeros(3 * N, bool)
        free[2::3] = True
        if relax == "all":
            free[3:] = True
        if pin_gear and N > 1 and _gear_possible(packing):
            free[2] = False  # the gear mode does not couple to eps: pinning theta_0 loses nothing
        bf = b[:, free]
        kff = (bf.T @ sp.diags(kd) @ bf).tocsr()
        rhs = -(bf.T @ (kd * delta0))
        lu = _factorize(packing, kff, free, True)
        x[free] = lu.solve(rhs)
    uu = x.reshape(-1, 3)
    u_fluct, theta = uu[:, :2], uu[:, 2]
    # total relative displacement: affine part plus fluctuations and rotations
    f = contact_forces(packing, u_fluct, theta)
    f = f + (packing.k_par * delta0[0::2])[:, None] * n + (packing.k_perp * delta0[1::2])[:, None] * t
    area = packing.cell_area * N
    s = f.T @ d / area  # s_ab = (1/A) sum f_a D_b
    return np.array([s[0, 0], s[1, 1], 0.5 * (s[0, 1] + s[1, 0])]), theta


def effective_stiffness(packing_or_lattice, relax: str = "rotations", pin_gear: bool = True):
    """The 3x3 Voigt stiffness of a periodic packing (or a Lattice's unit cell), tension positive:
    columns are the stresses of the unit strains. Compare with ``fabricfit.stiffness(fabric(p))``."""
    p = unit_cell(packing_or_lattice) if isinstance(packing_or_lattice, Lattice) else packing_or_lattice
    return np.stack([homogenise(p, e, relax, pin_gear)[0] for e in np.eye(3)], axis=1)


# ----------------------------------------------------------------------------- fabric
def contacts(packing: Packing, margin: float = 2.0) -> dict:
    """The contact list for :meth:`fabricfit.Fabric.from_contacts`: angles (from +x, y down),
    k_par, k_perp, lengths |D| and the area it covers, each contact counted **once**.

    Periodic cells: all contacts, area = N cell_area. Layers: the contacts *owned* by (generated
    from) free grains at least ``margin`` from free sides, area = (number of those grains) x
    cell_area -- the bulk fabric, without the deficit of the surface and the sides. (Row layers own
    no upward bonds, so their top row counts in full; a cut layer, see :func:`layer`, also drops the
    grains less than ``margin`` below its top, whose upward bonds were cut.)
    """
    d, length, _, _ = packing.branch()
    if packing.info.get("kind") == "layer":
        region = ~packing.fixed.all(axis=1) & ~(packing.fixed[:, 1] & (packing.row == packing.row.max()))
        if packing.period is None:
            half = packing.info["width"] / 2
            region &= np.abs(packing.site[:, 0]) <= half - margin
        if packing.row_spacing is None:  # a cut layer: its top grains miss their upward bonds
            region &= packing.site[:, 1] >= margin
        sel = region[packing.i]
        area = float(np.sum(region)) * packing.cell_area
    else:
        sel = np.ones(packing.n_contacts, bool)
        area = packing.n_grains * packing.cell_area
    return dict(angles=np.arctan2(d[sel, 1], d[sel, 0]), k_par=packing.k_par[sel], k_perp=packing.k_perp[sel],
                lengths=length[sel], area=area)


def fabric(packing: Packing, margin: float = 2.0):
    """``fabricfit.Fabric.from_contacts(**contacts(packing, margin))``."""
    from ._fabric import Fabric

    return Fabric.from_contacts(**contacts(packing, margin))


# ----------------------------------------------------------------------------- stress read-out
def grain_stress(packing: Packing, response: Response):
    """Per-grain Love stress, **compression positive**, shape (N, 3) Voigt [sxx, syy, sxy]:
    sigma_g = -(1/A_g) sum_{c at g} l_g f_c (x) n_c (A_g = cell_area; base reactions and the
    load act at grain centres and add nothing)."""
    _, _, n, _ = packing.branch()
    f = response.force
    out = np.zeros((packing.n_grains, 2, 2))
    for g_idx, lev in ((packing.i, packing.lever_i), (packing.j, packing.lever_j)):
        contrib = lev[:, None, None] * f[:, :, None] * n[:, None, :]
        np.add.at(out, g_idx, contrib)
    out = -out / packing.cell_area
    return np.stack([out[:, 0, 0], out[:, 1, 1], 0.5 * (out[:, 0, 1] + out[:, 1, 0])], axis=1)


@dataclasses.dataclass(frozen=True)
class Profile:
    """One grain row: its depth (from the top row), the grains' lattice x, sigma_yy (compression
    positive, force per unit length per grain diameter) and the grain indices."""

    depth: float
    x: np.ndarray
    sigma_yy: np.ndarray
    grains: np.ndarray


def row_profiles(packing: Packing, response: Response, include_base: bool = False):
    """Per-row sigma_yy profiles from the per-grain Love stresses (see the module docstring).

    Row k sits at depth k s_y; its grains at their lattice sites x (jitter ignored). Without
    position jitter each interior row satisfies sum sigma_yy s_x = P cos(angle) exactly and the top
    row gives half of it; with jitter this holds on average (use :func:`cut_profile` for an exact
    balance).
    """
    if packing.row_spacing is None:
        if packing.info.get("kind") == "layer":
            raise ValueError(f"row_profiles needs grain rows, and this layer of {packing.info['lattice']} has none (no horizontal "
                             "lattice vector): use cut_profile(packing, response, depth, bin_width, spread=True)")
        raise ValueError("row_profiles needs a layer packing (grain rows); use cut_profile otherwise")
    syy = grain_stress(packing, response)[:, 1]
    last = packing.row.max() + (1 if include_base else 0)
    out = []
    for k in range(last):
        g = np.flatnonzero(packing.row == k)
        g = g[np.argsort(packing.site[g, 0])]
        out.append(Profile(depth=k * packing.row_spacing, x=packing.site[g, 0].copy(), sigma_yy=syy[g], grains=g))
    return out


def cut_profile(packing: Packing, response: Response, depth: float, bin_width: float | None = None, spread: bool = False):
    """Horizontal-cut estimator at ``depth``: every contact whose branch segment crosses the line
    y = depth passes its vertical force (compression positive) at the crossing x. Returns
    (x_crossings, forces) or, with ``bin_width``, (bin centres, force/bin_width) on bins centred
    at 0. The forces sum to P cos(angle) for any cut through the free grains (strictly between
    grain centres, above the base: a cut through a fixed base band misses what its upper grains
    take up).

    ``spread=True`` (needs ``bin_width``) spreads each crossing's force uniformly over
    w_c = cell_area/|D_y|, the spacing of the crossings of its bond family on any horizontal line of
    a Bravais lattice (the projection of the lattice along a lattice vector is a 1-D lattice), so
    each family tiles the line and a uniform stress gives a uniform profile; binning then adds no
    sampling noise. Use it for lattices without rows, whose crossings are quasi-periodic (plain
    bins of a few grain diameters pick up one crossing more or less of a family: an error of
    ~ w_c / bin_width). The total is unchanged (exact force balance)."""
    d, _, _, _ = packing.branch()
    yi = packing.positions[packing.i, 1]
    yj = yi + d[:, 1]
    lo, hi = np.minimum(yi, yj), np.maximum(yi, yj)
    cross = (lo < depth) & (hi > depth)
    s = (depth - yi[cross]) / d[cross, 1]
    xc = packing.positions[packing.i[cross], 0] + s * d[cross, 0]
    # force transmitted downward across the cut by the part above it: the force on the lower grain
    # from the upper one, y component; f is the force on i, so the lower grain feels -f if it is j
    fy = response.force[cross, 1]
    lower_is_j = d[cross, 1] > 0
    fdown = np.where(lower_is_j, -fy, fy)
    if packing.period is not None and not isinstance(packing.period, tuple):
        w = packing.period
        xc = (xc + w / 2) % w - w / 2
    if spread:
        if bin_width is None:
            raise ValueError("cut_profile(spread=True) needs a bin_width")
        wc = packing.cell_area / np.abs(d[cross, 1])
        if packing.period is not None and not isinstance(packing.period, tuple):
            w = packing.period
            xc, fdown, wc = np.concatenate([xc - w, xc, xc + w]), np.tile(fdown, 3), np.tile(wc, 3)
            keep = np.abs(xc) - wc / 2 < w / 2
            xc, fdown, wc = xc[keep], fdown[keep], wc[keep]
        edges_n = int(math.ceil((np.max(np.abs(xc) + wc / 2) + bin_width / 2) / bin_width))
        centres = np.arange(-edges_n, edges_n + 1) * bin_width
        edges = np.append(centres - bin_width / 2, centres[-1] + bin_width / 2)
        # integral of each crossing's box up to every edge, summed over crossings
        cum = np.clip(edges[None, :] - (xc - wc / 2)[:, None], 0.0, wc[:, None]) * (fdown / wc)[:, None]
        return centres, np.diff(cum.sum(0)) / bin_width
    if bin_width is None:
        order = np.argsort(xc)
        return xc[order], fdown[order]
    edges_n = int(math.ceil((np.max(np.abs(xc)) + bin_width / 2) / bin_width))
    centres = np.arange(-edges_n, edges_n + 1) * bin_width
    idx = np.rint(xc / bin_width).astype(int) + edges_n
    sums = np.bincount(idx, weights=fdown, minlength=centres.size)
    return centres, sums / bin_width


def continuum_scene(packing: Packing, force: float = 1.0, angle: float = 0.0, sensor_width=None):
    """The fabricfit.Layer matching a layer packing: thickness = top row to base row, same base."""
    from ._scenes import Layer

    return Layer(thickness=packing.info["thickness"], base=packing.info["base"], force=force, angle=angle,
                 load_width=None, sensor_width=sensor_width)


def continuum_rows(packing: Packing, profiles, fabric=None, force: float = 1.0, angle: float = 0.0,
                   sensor_width=None, xmax=None, rtol: float = 1e-6, scene=None, depth_shift: float = 0.0):
    """The continuum prediction ``fabricfit.sigma_yy`` of the matching Layer at each profile's
    grains (|x| <= xmax), in one call (union of the rows' x, all their depths; both padded to
    multiples of 128 and 4 so that repeated calls reuse one compilation). ``fabric`` defaults to the
    packing's own :func:`fabric`, ``scene`` to :func:`continuum_scene`; ``depth_shift`` is added
    to the row depths. Returns a list of (x, sigma_net, sigma_cont)."""
    import fabricfit as ff

    fab = globals()["fabric"](packing) if fabric is None else fabric
    scene = continuum_scene(packing, force, angle, sensor_width) if scene is None else scene
    xmax = np.inf if xmax is None else xmax
    sel = [np.abs(p.x) <= xmax + 1e-9 for p in profiles]
    xs = np.unique(np.round(np.concatenate([p.x[s] for p, s in zip(profiles, sel)]), 9))
    depth = np.array([p.depth for p in profiles]) + depth_shift
    nx, nd = -(-xs.size // 128) * 128, -(-depth.size // 4) * 4
    xq = np.concatenate([xs, np.full(nx - xs.size, xs[-1])])
    dq = np.concatenate([depth, np.full(nd - depth.size, depth[-1])])
    c = np.asarray(ff.sigma_yy(fab, scene, xq, dq, rtol=rtol))
    out = []
    for k, (p, s) in enumerate(zip(profiles, sel)):
        idx = np.searchsorted(xs, np.round(p.x[s], 9))
        out.append((p.x[s], p.sigma_yy[s], c[k, idx]))
    return out
