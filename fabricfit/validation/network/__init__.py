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

# lattice -> solve -> build -> homogenise -> cuts: each module imports only from those before it.
# The functions solve and homogenise re-exported here replace the submodules of the same names as
# attributes of the package (net.solve is the function; the modules are in sys.modules).
from .build import layer, periodic_cell, unit_cell
from .cuts import CutProfile, continuum_rows, continuum_scene, cut_profile, grain_stress, row_profiles
from .homogenisation import contacts, effective_stiffness, fabric, homogenise
from .lattice import (  # noqa: F401 (ZERO_MODE_TOL: public, not in __all__, as before)
    ZERO_MODE_TOL,
    Disorder,
    Lattice,
    Packing,
    ZeroModeError,
    reference_lattices,
    rhombic,
    square,
    triangular,
)
from .mechanics import Response, contact_forces, solve, stiffness_matrix

__all__ = [
    "Lattice",
    "Disorder",
    "Packing",
    "Response",
    "CutProfile",
    "ZeroModeError",
    "square",
    "triangular",
    "rhombic",
    "reference_lattices",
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
