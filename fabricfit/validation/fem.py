"""Finite-element cross-check of the layer scene: P2 triangles, anisotropic plane elasticity.

Longer than 400 lines: the mesh, the assembly and the solve form one independent solver, kept
in one module so that it shares no code with the spectral route it checks.

An independent solver of the scene :class:`fabricfit.Layer` (it shares nothing with the spectral
solver but the stiffness matrix M = :func:`fabricfit.stiffness`). Needs scikit-fem
(``pip install fabricfit[validation]``), imported only when a function here is called.

Scene and conventions (those of fabricfit): x horizontal, y pointing **down**; the layer is
0 <= y <= h, free on top (y = 0) except for the load, on a rigid base at y = h; the domain is
truncated at |x| = L (``width`` = 2L >= 20 h); see :func:`layer_fem` for the side conditions.
The force f = P (sin angle, cos angle) is spread uniformly over the patch |x| <= a/2, y = 0
(``Layer(load_width=a)``), i.e. the applied traction is t = f / a there.

Weak form: find u in V = {u in [P2]^2 : Dirichlet conditions on the base and sides} with

    int_Omega eps(v)^T M eps(u) dA = int_{|x| <= a/2, y = 0} t . v dx    for all v in V_0,

eps(u) = [d_x u_x, d_y u_y, d_y u_x + d_x u_y] (Voigt). The base is ``"no-slip"`` (u = 0) or
``"frictionless"`` (u_y = 0; sigma_xy = 0 holds weakly). M eps is the ordinary tension-positive
stress of this displacement field; everything returned here is **compression-positive**,
sigma = -M eps, like :func:`fabricfit.stress` (so sigma_yy = f_y / a > 0 under the load).

Sampling: the FE stress -M eps(u_h) is piecewise linear and discontinuous across element edges.
``recovery="raw"`` (default) evaluates it exactly with the P2 basis gradients at the sample
point, averaged over four points nudged by +-1e-9 h in x and y (kept inside the layer), so a
point on an edge or a vertex gets the mean of the adjacent elements. ``recovery="projected"``
first L2-projects each component onto the continuous P2 space of the same mesh (one mass-matrix
solve) and evaluates that nodal field.

Mesh: a coarse tensor grid (x spacing c = (a/2) 2^m <= h/4, so the patch ends are mesh vertices
and the load is integrated exactly; y spacing h/(4n) <= c, so y = h/4, h/2, 3h/4 are mesh lines
at every level), refined (red-green-blue, ``MeshTri.refined``) until every
element's longest edge is below the target size
    min(load_mesh_size + grading * dist(patch),  mesh_size + grading * max(|x| - reach, 0)),
i.e. ``load_mesh_size`` at the patch, ``mesh_size`` in the sampled region |x| <= reach, and
coarser (up to c) far from it.
"""

from __future__ import annotations

import dataclasses
import time

import numpy as np

from ..response import Stress
from ..scenes import BASES

SIDES = ("fixed", "roller", "free", "pinned")
_NUDGE = 1e-9


def _skfem():
    try:
        import skfem
    except ImportError as e:  # pragma: no cover - depends on the environment
        raise ImportError("fabricfit.validation.fem needs scikit-fem: pip install fabricfit[validation]") from e
    return skfem


def _voigt(grad):
    """Engineering strain [exx, eyy, 2 exy] from grad[i][j] = d_j u_i."""
    return [grad[0][0], grad[1][1], grad[0][1] + grad[1][0]]


def _longest_edge(p, t):
    e = [np.linalg.norm(p[:, t[i]] - p[:, t[(i + 1) % 3]], axis=0) for i in range(3)]
    return np.max(e, axis=0)


def _segment_distance(x, y, half):
    """Distance from (x, y) to the segment |x| <= half, y = 0."""
    dx = np.maximum(np.abs(x) - half, 0.0)
    return np.hypot(dx, y)


@dataclasses.dataclass
class LayerMesh:
    """A graded P2 mesh of the layer [-L, L] x [0, h] and the stiffness pieces assembled on it.

    ``K[i][j]`` = int eps_i(v) eps_j(u) dA (Voigt components), so the stiffness of any M is
    sum_ij M_ij K[i][j] without reassembly; ``load[c]`` = int_patch v_c dx / a (unit traction
    resultant in direction c); ``side_load`` = int_{x = +-L} v_x dy / (2h) (a unit x resultant
    shared by the two sides). Built by :func:`layer_mesh`.
    """

    thickness: float
    load_width: float
    half_width: float
    mesh_size: float
    load_mesh_size: float
    mesh: object
    basis: object
    K: list
    load: np.ndarray
    side_load: np.ndarray
    build_seconds: float
    _finder: object = None
    _proj: object = None

    @property
    def n_elements(self) -> int:
        return int(self.mesh.t.shape[1])

    @property
    def n_dofs(self) -> int:
        return int(self.basis.N)

    def stiffness_matrix(self, M):
        M = np.asarray(M, dtype=float)
        if M.shape != (3, 3):
            raise ValueError(f"M must be 3x3 (Voigt), got shape {M.shape}")
        A = None
        for i in range(3):
            for j in range(3):
                if M[i, j] != 0.0:
                    term = M[i, j] * self.K[i][j]
                    A = term if A is None else A + term
        return A

    def dirichlet_dofs(self, base, sides):
        """Global dofs fixed to zero for a base condition and a side condition."""
        if base not in BASES:
            raise ValueError(f"unknown base {base!r}: choose one of {', '.join(BASES)}")
        if sides not in SIDES:
            raise ValueError(f"unknown sides {sides!r}: choose one of {SIDES}")
        if base == "frictionless" and sides == "free":
            raise ValueError(
                "a frictionless base with free sides leaves the rigid x translation free: use sides='pinned', "
                "'fixed' or 'roller'"
            )
        h, L, b = self.thickness, self.half_width, self.basis
        tol = 1e-12 * h
        bottom = b.get_dofs(lambda p: np.isclose(p[1], h, rtol=0, atol=tol))
        d = [bottom.all() if base == "no-slip" else bottom.all(["u^2"])]
        if sides in ("fixed", "roller"):
            side = b.get_dofs(lambda p: np.isclose(np.abs(p[0]), L, rtol=0, atol=tol))
            d.append(side.all() if sides == "fixed" else side.all(["u^1"]))
        elif sides == "pinned":  # free sides, u_x = 0 at the base corner (x = L, y = h) only
            corner = np.flatnonzero(
                np.isclose(self.mesh.p[0], L, rtol=0, atol=tol) & np.isclose(self.mesh.p[1], h, rtol=0, atol=tol)
            )
            d.append(b.nodal_dofs[0, corner])
        return np.unique(np.concatenate(d))

    # ----------------------------------------------------------------- sampling
    def _locate(self, x, y):
        if self._finder is None:
            from matplotlib.tri import Triangulation

            p, t = self.mesh.p, self.mesh.t
            self._finder = Triangulation(p[0], p[1], t.T).get_trifinder()
        cells = np.asarray(self._finder(x, y))
        if np.any(cells < 0):
            i = int(np.flatnonzero(cells < 0)[0])
            raise ValueError(
                f"point ({x[i]:g}, {y[i]:g}) lies outside the mesh [-{self.half_width:g}, {self.half_width:g}] x [0, "
                f"{self.thickness:g}]"
            )
        return cells

    def _nudged_points(self, x, depth):
        """Four nudged copies (inside the layer) of every grid point, shape (4, nd, nx) each."""
        h, L = self.thickness, self.half_width
        e = _NUDGE * h
        X, Y = np.meshgrid(np.asarray(x, float), np.asarray(depth, float))
        xs, ys = [], []
        for sx in (-1, 1):
            for sy in (-1, 1):
                xs.append(np.clip(X + sx * e, -L + e, L - e))
                ys.append(np.clip(Y + sy * e, e, h - e))
        return np.stack(xs), np.stack(ys)

    def strain_at(self, u, x, y):
        """Voigt strain of the P2 field u at points (x, y) (1-D arrays), exact per element."""
        b = self.basis
        cells = self._locate(x, y)
        pts = b.mapping.invF(np.array([x, y])[:, :, None], tind=cells)
        grad = np.zeros((2, 2, x.size))
        dofs = b.element_dofs[:, cells]
        for k in range(b.Nbfun):
            g = b.elem.gbasis(b.mapping, pts, k, tind=cells)[0].grad[..., 0]  # (2, 2, n)
            grad += g * u[dofs[k]]
        return np.stack(_voigt(grad))

    def _projector(self):
        """Scalar continuous-P2 basis and the factorised mass matrix (for recovery='projected')."""
        if self._proj is None:
            sk = _skfem()
            from scipy.sparse.linalg import splu

            sb = sk.Basis(self.mesh, sk.ElementTriP2(), intorder=4)
            mass = sk.asm(sk.BilinearForm(lambda u, v, w: u * v), sb)
            self._proj = (sb, splu(mass.tocsc()))
        return self._proj

    def values_at(self, basis, field, x, y):
        """Values of a scalar field on ``basis`` at points (x, y)."""
        cells = self._locate(x, y)
        pts = basis.mapping.invF(np.array([x, y])[:, :, None], tind=cells)
        out = np.zeros(x.size)
        dofs = basis.element_dofs[:, cells]
        for k in range(basis.Nbfun):
            out += basis.elem.gbasis(basis.mapping, pts, k, tind=cells)[0].value[..., 0] * field[dofs[k]]
        return out


def mesh_options(level: int, thickness: float = 1.0, load_width: float = 0.05, reach: float | None = None) -> dict:
    """Mesh sizes of refinement ``level`` (every size halves per level: 2.4-4x the elements).

    Level 0: longest edges h/4 in the bulk and a/2 at the patch, grading 0.5; level l divides
    all three by 2^l. ``reach`` (default 3.5 h) bounds the region held at the bulk size.
    """
    s = 2.0 ** -int(level)
    h = float(thickness)
    return dict(
        mesh_size=h / 4 * s,
        load_mesh_size=float(load_width) / 2 * s,
        grading=0.5 * s,
        reach=3.5 * h if reach is None else float(reach),
    )


def layer_mesh(
    thickness: float = 1.0,
    load_width: float = 0.05,
    *,
    width: float | None = None,
    mesh_size: float | None = None,
    load_mesh_size: float | None = None,
    grading: float = 0.3,
    reach: float | None = None,
) -> LayerMesh:
    """Graded P2 mesh of the layer and its assembled stiffness pieces (see the module docstring).

    Args:
      thickness: h.
      load_width: a, the patch |x| <= a/2 (its ends become mesh vertices).
      width: 2L, the truncated domain width (default 20 h; rounded up to the coarse grid).
      mesh_size: longest element edge in the sampled region |x| <= reach (default h/8).
      load_mesh_size: longest element edge at the patch (default a/4).
      grading: growth of the element size with the distance from the patch (and beyond reach).
      reach: half-width of the region held at ``mesh_size`` (default 5 h).
    """
    sk = _skfem()
    t0 = time.perf_counter()
    h, a = float(thickness), float(load_width)
    if not (h > 0 and a > 0):
        raise ValueError(f"thickness and load_width must be positive, got {h}, {a}")
    width = 20.0 * h if width is None else float(width)
    mesh_size = h / 8 if mesh_size is None else float(mesh_size)
    load_mesh_size = a / 4 if load_mesh_size is None else float(load_mesh_size)
    reach = 5.0 * h if reach is None else float(reach)
    if width < 2 * a or mesh_size <= 0 or load_mesh_size <= 0 or grading <= 0:
        raise ValueError("need width > 2 load_width and positive mesh sizes and grading")
    # coarse spacing: a dyadic multiple of a/2, at most h/4 (so +-a/2 stay vertices under refinement)
    c = a / 2 * 2.0 ** max(0, int(np.floor(np.log2((h / 4) / (a / 2)))))
    n_half = int(np.ceil(width / 2 / c))
    L = n_half * c
    xs = c * np.arange(-n_half, n_half + 1)
    ys = np.linspace(0.0, h, 4 * int(np.ceil(h / (4 * c))) + 1)  # y = h/4, h/2, 3h/4 are mesh lines
    m = sk.MeshTri.init_tensor(xs, ys)

    def target(px, py):
        near = load_mesh_size + grading * _segment_distance(px, py, a / 2)
        bulk = mesh_size + grading * np.maximum(np.abs(px) - reach, 0.0)
        return np.minimum(near, bulk)

    for _ in range(80):
        cen = m.p[:, m.t].mean(axis=1)
        marked = np.flatnonzero(_longest_edge(m.p, m.t) > target(cen[0], cen[1]) * (1 + 1e-9))
        if marked.size == 0:
            break
        m = m.refined(marked)
    else:  # pragma: no cover
        raise RuntimeError("mesh refinement did not converge")

    ev = sk.ElementVector(sk.ElementTriP2())
    basis = sk.Basis(m, ev, intorder=4)
    K = [[None] * 3 for _ in range(3)]
    for i in range(3):
        for j in range(3):
            form = sk.BilinearForm(lambda u, v, w, i=i, j=j: _voigt(v.grad)[i] * _voigt(u.grad)[j])
            K[i][j] = sk.asm(form, basis).tocsr()

    # load patch: top facets whose midpoints lie inside |x| < a/2; its ends must be vertices
    top = m.facets_satisfying(lambda p: np.isclose(p[1], 0.0, rtol=0, atol=1e-12 * h), boundaries_only=True)
    mid = m.p[:, m.facets[:, top]].mean(axis=1)
    patch = top[np.abs(mid[0]) < a / 2]
    ends = m.p[0, m.facets[:, patch]]
    covered = float(np.sum(np.abs(ends[1] - ends[0])))
    if not np.isclose(covered, a, rtol=1e-10):
        raise RuntimeError(f"patch facets cover {covered} instead of load_width {a}")
    fb = sk.FacetBasis(m, ev, facets=patch, intorder=4)
    load = np.stack([sk.asm(sk.LinearForm(lambda v, w, c=c_: v[c] / a), fb) for c_ in range(2)])
    sides = m.facets_satisfying(lambda p: np.isclose(np.abs(p[0]), L, rtol=0, atol=1e-12 * h), boundaries_only=True)
    sb = sk.FacetBasis(m, ev, facets=sides, intorder=4)
    side_load = sk.asm(sk.LinearForm(lambda v, w: v[0] / (2 * h)), sb)
    return LayerMesh(h, a, L, mesh_size, load_mesh_size, m, basis, K, load, side_load, time.perf_counter() - t0)


@dataclasses.dataclass
class LayerFEM:
    """A solved FE layer: displacement ``u`` on ``mesh``; sample it with :meth:`stress`."""

    mesh: LayerMesh
    u: np.ndarray
    M: np.ndarray
    base: str
    sides: str
    force: float
    angle: float
    solve_seconds: float
    _proj_fields: object = None

    def stress(self, x, depth, recovery: str = "raw") -> Stress:
        """Compression-positive (xx, yy, xy) on the grid depth x x, each shape (len(depth), len(x)).

        ``recovery``: ``"raw"`` (the FE field itself, averaged over adjacent elements at edges)
        or ``"projected"`` (L2 projection onto continuous P2 first); see the module docstring.
        """
        x, depth = np.atleast_1d(np.asarray(x, float)), np.atleast_1d(np.asarray(depth, float))
        lm = self.mesh
        if np.any(depth < 0) or np.any(depth > lm.thickness * (1 + 1e-12)) or np.any(np.abs(x) > lm.half_width):
            raise ValueError(
                f"sample points must lie in [-{lm.half_width:g}, {lm.half_width:g}] x [0, {lm.thickness:g}]"
            )
        X, Y = lm._nudged_points(x, depth)
        shape = X.shape
        X, Y = X.ravel(), Y.ravel()
        if recovery == "raw":
            s = -(self.M @ lm.strain_at(self.u, X, Y))
        elif recovery == "projected":
            sb, fields = self._projected()
            s = np.stack([lm.values_at(sb, f, X, Y) for f in fields])
        else:
            raise ValueError(f"recovery must be 'raw' or 'projected', got {recovery!r}")
        s = s.reshape((3,) + shape).mean(axis=1)
        return Stress(s[0], s[1], s[2])

    def sigma_yy(self, x, depth, recovery: str = "raw"):
        """Compression-positive sigma_yy on the grid depth x x (see :meth:`stress`)."""
        return self.stress(x, depth, recovery).yy

    def _projected(self):
        if self._proj_fields is None:
            sk = _skfem()
            sb, lu = self.mesh._projector()
            gu = self.mesh.basis.interpolate(self.u).grad  # (2, 2, nel, nqp) at sb's quadrature
            eps = np.stack(_voigt(gu))
            sig = -np.einsum("ij,j...->i...", self.M, eps)
            fields = []
            for c in range(3):
                rhs = sk.asm(sk.LinearForm(lambda v, w: w["s"] * v), sb, s=sig[c])
                fields.append(lu.solve(rhs))
            self._proj_fields = (sb, fields)
        return self._proj_fields


def layer_fem(
    fabric=None,
    thickness: float = 1.0,
    base: str = "no-slip",
    force: float = 1.0,
    angle: float = 0.0,
    load_width: float = 0.05,
    *,
    stiffness=None,
    sides: str | None = None,
    mesh: LayerMesh | None = None,
    **mesh_options,
) -> LayerFEM:
    """Solve the layer scene ``Layer(thickness, base, force, angle, load_width)`` by P2 finite elements.

    Args:
      fabric: a :class:`fabricfit.Fabric`; M = ``fabricfit.stiffness(fabric)``.
      stiffness: a 3x3 Voigt M to use instead of a fabric (e.g. for negative controls).
      sides: condition at x = +-L: ``"fixed"`` (u = 0), ``"roller"`` (u_x = 0), ``"free"``
        (no-slip base only) or ``"pinned"``: u_x = 0 at the base corner (x = L, y = h) only, the
        sides free except, on a frictionless base, for the far-field traction of the infinite
        layer, a uniform sigma_xx = -+T/(2h) (compression positive, T = P sin angle) on
        x = -+L. Default (None): ``"fixed"`` on a no-slip base (the field decays exponentially
        in |x|/h, the sides do not matter) and ``"pinned"`` on a frictionless one. Why: on a
        frictionless base a uniform sigma_xx = N/h is an exact non-decaying solution, so the
        sides select N. Walls (fixed or roller) give N ~ h/L != 0 whenever the fabric couples
        shear and normal strain (and take an oblique load's T as T/2 + O(h/L) each), whereas
        the infinite layer of fabricfit has sigma_xx -> +-T/(2h); with "pinned" the loads are
        balanced, so the pin's reaction is zero and no wall correction is left.
      mesh: a :class:`LayerMesh` to reuse (its thickness and load width must match); otherwise one
        is built by :func:`layer_mesh` with ``mesh_options`` (width, mesh_size, load_mesh_size,
        grading, reach).

    Returns:
      :class:`LayerFEM`; ``.stress(x, depth)`` gives compression-positive stresses.
    """
    from scipy.sparse.linalg import splu

    if (fabric is None) == (stiffness is None):
        raise ValueError("pass exactly one of fabric and stiffness")
    if stiffness is None:
        from ..fabric import stiffness as _stiffness

        stiffness = _stiffness(fabric)
    M = np.asarray(stiffness, dtype=float)
    if M.shape != (3, 3) or not np.all(np.isfinite(M)):
        raise ValueError(f"stiffness must be a finite 3x3 matrix, got shape {M.shape}")
    if np.min(np.linalg.eigvalsh(0.5 * (M + M.T))) <= 0:
        raise ValueError("stiffness M is not positive definite")
    if mesh is None:
        mesh = layer_mesh(thickness, load_width, **mesh_options)
    elif mesh_options:
        raise ValueError("pass mesh options or a mesh, not both")
    if not (np.isclose(mesh.thickness, thickness) and np.isclose(mesh.load_width, load_width)):
        raise ValueError(f"mesh was built for thickness {mesh.thickness}, load_width {mesh.load_width}")
    t0 = time.perf_counter()
    A = mesh.stiffness_matrix(M)
    f = float(force) * (np.sin(angle) * mesh.load[0] + np.cos(angle) * mesh.load[1])
    if sides is None:
        sides = "pinned" if base == "frictionless" else "fixed"
    if sides == "pinned" and base == "frictionless":
        f = f - float(force) * np.sin(angle) * mesh.side_load
    elif sides in ("free", "pinned") and base == "no-slip":
        pass  # the base takes the whole load
    D = mesh.dirichlet_dofs(base, sides)
    free = np.setdiff1d(np.arange(mesh.n_dofs), D)
    Aff = A[free][:, free].tocsc()
    u = np.zeros(mesh.n_dofs)
    u[free] = splu(Aff, permc_spec="COLAMD").solve(f[free])
    return LayerFEM(mesh, u, M, base, sides, float(force), float(angle), time.perf_counter() - t0)


def relative_l2(approx, exact, axis=-1):
    """||approx - exact|| / ||exact|| along ``axis`` (discrete L2 on the sample points)."""
    approx, exact = np.asarray(approx), np.asarray(exact)
    return np.linalg.norm(approx - exact, axis=axis) / np.linalg.norm(exact, axis=axis)
