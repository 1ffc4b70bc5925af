"""Finite layer 0 <= y <= h on a base: the field reflected by the base, in Fourier space.

sigma_layer = sigma_halfplane (closed form, :mod:`fabricfit.response.potentials`) + reflected field,
    reflected(x, y) = (1/pi) Re int_0^inf R(k, y) Lhat(k) What(k) e^{i k x} dk,
R = hat sigma_layer - hat sigma_halfplane, which decays like e^{-k (2h - y) Im p}: no delta
singularity is left in the quadrature. Per wavenumber two solvers, chosen by k h max|p|:

* **modal** (k h max|p| >= 1): four Lekhnitskii modes, the upper pair referenced to the surface
  (lam = i k y) and the lower (conjugate) pair referenced to the base (lam' = i k (y - h)), so no
  exponential exceeds 1 for any k h; pairs written in divided differences (exact at p1 = p2).
  Unknowns are the *corrections* to the half-plane coefficients, so R is computed directly,
  with full relative accuracy even when it is e^{-700} small.
* **transfer** (k h max|p| < 1): the state v = (k u_x, k u_y, s_xy, s_yy) obeys dv/dy = k N v,
  v(y) = expm(k y N) v(0); well conditioned as k h -> 0, where the modal basis degenerates. It runs on the
  leading nodes that can need it only (:func:`transfer_nodes`: about a tenth of them at tail >= 32).

Boundary conditions: free surface with the applied traction at y = 0; at y = h either
``no-slip`` (u = 0) or ``frictionless`` (u_y = 0, s_xy = 0).
"""

from __future__ import annotations

import dataclasses
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import compliance
from ..guards import is_concrete
from ..kernels import SHAPES
from ..scenes import BASES, SENSOR_KERNEL, WIDTHS, BaseValue, Resolution, Scene, disk_averaged
from .halfplane import HalfPlane, route_stress
from .modes import halfplane_amplitudes, mode_fields, pair_sums, pair_sums_at_surface
from .quadrature import check_nodes, gauss_legendre01, nodes_for, reach, window_factor
from .roots import factorise, root_gap


def state_matrix(S):
    """N with dv/dy = k N v for v = (k u_x, k u_y, s_xy, s_yy) (tension-positive Fourier amplitudes)."""
    s11, s12, s13, s22, s23, s33 = S[0, 0], S[0, 1], S[0, 2], S[1, 1], S[1, 2], S[2, 2]
    i = 1j
    # s_xx = c . v with c = (i/S11, 0, -S13/S11, -S12/S11)
    c = jnp.stack([i / s11, 0.0 * s11 + 0j, -s13 / s11 + 0j, -s12 / s11 + 0j])
    e = lambda *v: jnp.stack([jnp.asarray(t, dtype=c.dtype) for t in v])
    row0 = s13 * c + e(0.0, -i, s33, s23)
    row1 = s12 * c + e(0.0, 0.0, s23, s22)
    row2 = -i * c
    row3 = e(0.0, 0.0, -i, 0.0)
    return jnp.stack([row0, row1, row2, row3]), c


def modal_reflected(S, s, q, k, h, y, base, tx0, ty0, w=None):
    """Reflected (tension) amplitudes (R_xx, R_yy, R_xy) at wavenumber k > 0 and depths y (modal); ``base`` a
    :class:`~fabricfit.scenes.Base`, its name or a (traced) :class:`~fabricfit.scenes.BaseValue`; ``w`` the
    roots' :func:`~fabricfit.response.roots.root_gap` when the caller has it (outside the loop over k)."""
    base = BaseValue.of(base)
    m, w2 = 0.5 * s, 0.25 * s * s - q
    mc, w2c, qc = jnp.conj(m), jnp.conj(w2), jnp.conj(q)
    w = root_gap(w2) if w is None else w
    wc = jnp.conj(w)
    ik = 1j * k
    up0 = mode_fields(pair_sums_at_surface(m, w2, q), S)
    upH = mode_fields(pair_sums(ik * h, m, w2, q, w), S)
    lo0 = mode_fields(pair_sums(-ik * h, mc, w2c, qc, wc), S)
    loH = mode_fields(pair_sums_at_surface(mc, w2c, qc), S)
    # half-plane coefficients (upper pair only): -F_one(0) = ty0, F_p(0) = tx0
    a_h = -0.5 * ty0
    b_h = tx0 - s * a_h
    rows, rhs = [], []
    for name in ("one", "p"):  # top: the correction leaves the applied traction unchanged
        rows.append(jnp.stack([up0[name][0], up0[name][1], lo0[name][0], lo0[name][1]]))
        rhs.append(0.0 * a_h)

    def at_base(b):  # the two fields base b holds at zero, and their right-hand sides
        return [(jnp.stack([upH[n][0], upH[n][1], loH[n][0], loH[n][1]]), -(a_h * upH[n][0] + b_h * upH[n][1]))
                for n in b.modal_rows]  # fmt: skip

    for row, r in base.select([at_base(b) for b in BASES.values()]):
        rows.append(row)
        rhs.append(r)
    coef = jnp.linalg.solve(jnp.stack(rows), jnp.stack(rhs))
    upy = mode_fields(pair_sums(ik * y, m, w2, q, w), S)
    loy = mode_fields(pair_sums(ik * (y - h), mc, w2c, qc, wc), S)
    f = lambda n: coef[0] * upy[n][0] + coef[1] * upy[n][1] + coef[2] * loy[n][0] + coef[3] * loy[n][1]
    return -f("p2"), -f("one"), f("p")


_TAYLOR_TERMS = 30


def _expm_powers(N):
    """P_n = N^n / n! for n < _TAYLOR_TERMS: expm(t N) = sum_n t^n P_n (used for |t| max|p| < 1)."""
    powers = [jnp.eye(4, dtype=N.dtype)]
    for n in range(1, _TAYLOR_TERMS):
        powers.append(powers[-1] @ N / n)
    return jnp.stack(powers)


def transfer_reflected(S, s, q, k, h, y, base, tx0, ty0, w=None):
    """Reflected amplitudes at small k h by the transfer matrix expm(k y N) (Taylor series); ``base`` a
    :class:`~fabricfit.scenes.Base`, its name or a (traced) :class:`~fabricfit.scenes.BaseValue`."""
    base = BaseValue.of(base)
    N, c = state_matrix(S)
    P = _expm_powers(N)
    n = jnp.arange(_TAYLOR_TERMS)
    T = jnp.einsum("n,nij->ij", (k * h) ** n, P)
    t0 = jnp.stack([tx0, ty0]).astype(T.dtype)
    rows = base.select([jnp.array(b.transfer_rows) for b in BASES.values()])
    Tr = T[rows]
    u0 = jnp.linalg.solve(Tr[:, :2], -Tr[:, 2:] @ t0)
    v0 = jnp.concatenate([u0, t0])
    V = jnp.einsum("yn,ni->yi", (k * y[:, None]) ** n, P @ v0)
    sxy, syy = V[:, 2], V[:, 3]
    sxx = V @ c
    hxx, hyy, hxy = halfplane_amplitudes(S, s, q, k, y, tx0, ty0, w)
    return sxx - hxx, syy - hyy, sxy - hxy


TRANSFER_TIERS = (32.0, 8.0)  # tails from which the transfer solver runs on the nodes x < 1/tier only


TRANSFER_MARGIN = 1.001  # covers the rounding of k h max|p| at a node on the bound (composite rules put one there)


def tail_tier(tail) -> float | None:
    """The largest of TRANSFER_TIERS at or below ``tail`` (None below them all, or for a traced tail): a
    layer resolution's static part besides n_k."""
    if not is_concrete(tail):
        return None
    return next((t for t in TRANSFER_TIERS if float(tail) >= t), None)


def transfer_nodes(n_k: int, tier: float | None) -> int:
    """How many leading wavenumber nodes can need the transfer solver (k h max|p| < 1). u = k h runs over
    [0, U], U = tail / min Im p, and min Im p <= max |p|, so such a node has x = u / U < 1 / tail: counted
    below TRANSFER_MARGIN / tier for the resolution's tier (:func:`tail_tier`: one compile key per tier), else
    every node of the rule."""
    x = gauss_legendre01(int(n_k))[0]
    return int(x.size) if tier is None else int(np.count_nonzero(x < TRANSFER_MARGIN / tier))


K_CHUNK = 2048  # wavenumbers per vmapped chunk
POINT_CHUNK = 2048  # points per step of the point synthesis (its memory: n_k x 3 x POINT_CHUNK numbers)
DENSE_DEPTHS = 8  # up to this many distinct depths the synthesis forms every depth at every point (real products)


def reflected_at(fabric, base, h, k, depth, tx0, ty0, n_transfer, factor=None):
    """The base's reflected field (tension-positive Fourier amplitudes, (n, 3, len(depth))) at wavenumbers
    ``k`` (n,) > 0 for surface tractions (tx0, ty0) (scalars, or (n,) complex: any combination of loads, the
    solve is linear in them): the transfer matrix below k h max|p| = 1 on the leading ``n_transfer`` nodes (the
    only ones that can be small), the modes above (each guarded: double where), vmapped in chunks (XLA:CPU
    stalls on one batch of > ~8000 pairs of small batched solves). ``factor``: the fabric's
    :class:`~fabricfit.response.roots.Factor` when the caller has it."""
    S, s, q, _, _, pmax, w = factor if factor is not None else factorise(compliance(fabric))
    n = k.shape[0]
    tx0, ty0 = (jnp.broadcast_to(jnp.asarray(v) + 0j, (n,)) for v in (tx0, ty0))
    small = k * h * pmax < 1.0

    def chunks(f, kk, tx, ty):
        return jax.lax.map(lambda a: jnp.stack(f(*a)), (kk, tx, ty), batch_size=min(kk.size, K_CHUNK))

    km = jnp.where(small, 2.0 / (h * pmax), k)
    refl = chunks(lambda v, a, b: modal_reflected(S, s, q, v, h, depth, base, a, b, w), km, tx0, ty0)
    if n_transfer:
        m = int(n_transfer)
        kt = jnp.where(small[:m], k[:m], 0.5 / (h * pmax))
        rt = chunks(lambda v, a, b: transfer_reflected(S, s, q, v, h, depth, base, a, b, w), kt, tx0[:m], ty0[:m])
        refl = refl.at[:m].set(jnp.where(small[:m, None, None], rt, refl[:m]))
    return refl


def reflected_amplitudes(fabric, scene, depth, resolution, factor=None):
    """The layer's reflected field at the distinct ``depth`` values: (k, A) with A of shape (n_k, 3, len(depth))
    such that reflected_c(x, depth_d) = Re sum_j A[j, c, d] e^{i k_j x} (Gauss-Legendre weights over
    u = k h in [0, tail / min Im p], the window factors and 1/(pi h) included; tension-positive)."""
    factor = factor if factor is not None else factorise(compliance(fabric))
    beta = factor.beta
    fx, fy = scene.force_vector()
    h = scene.thickness
    umax = resolution.tail / beta
    xg, wg = gauss_legendre01(int(resolution.n_k))
    u = umax * jnp.asarray(xg, dtype=umax.dtype)
    wu = umax * jnp.asarray(wg, dtype=umax.dtype)
    k = u / h
    n_transfer = transfer_nodes(resolution.n_k, resolution.tier)
    refl = reflected_at(fabric, scene.base, h, k, depth, -fx, -fy, n_transfer, factor)
    kern = window_factor(k, scene.windows) * wu / (jnp.pi * h)  # (nk,)
    return k, refl * kern[:, None, None]


def synthesis_grid(k, amp, x):
    """Re sum_j A[j, c, d] e^{i k_j x} on the grid depth x x: (3, D, len(x)), one product."""
    phase = jnp.exp(1j * k[:, None] * x[None, :])  # (nk, nx)
    return jnp.real(jnp.einsum("kcd,kx->cdx", amp, phase))


def synthesis_points(k, amp, x, i_depth):
    """Re sum_j A[j, c, i_depth_i] e^{i k_j x_i} at each point: (3, N), in steps of POINT_CHUNK points, so
    memory grows with N, not with N times the distinct positions; by two real products over every depth when
    there are at most DENSE_DEPTHS of them, by a gather beyond."""
    n, n_depths = x.shape[0], amp.shape[2]
    ar, ai = jnp.real(amp), jnp.imag(amp)

    def synth(xc, ic):  # Re sum_k A[k, c, d_i] e^{i k x_i} = sum_k Re A cos(k x_i) - Im A sin(k x_i)
        kx = k[:, None] * xc[None, :]
        cos, sin = jnp.cos(kx), jnp.sin(kx)
        if n_depths <= DENSE_DEPTHS:  # every depth at every point by two real products, then each point's own
            full = jnp.einsum("kcd,kn->cdn", ar, cos) - jnp.einsum("kcd,kn->cdn", ai, sin)
            return jnp.take_along_axis(full, ic[None, None, :], axis=1)[:, 0]
        return jnp.sum(ar[:, :, ic] * cos[:, None, :] - ai[:, :, ic] * sin[:, None, :], axis=0)

    if n <= POINT_CHUNK:
        return synth(x, i_depth)
    pad = -n % POINT_CHUNK
    xs = jnp.concatenate([x, jnp.zeros(pad, x.dtype)]).reshape(-1, POINT_CHUNK)
    ids = jnp.concatenate([i_depth, jnp.zeros(pad, i_depth.dtype)]).reshape(-1, POINT_CHUNK)
    return jax.lax.map(lambda a: synth(*a), (xs, ids)).transpose(1, 0, 2).reshape(3, -1)[:, :n]


def layer_stress(fabric, scene, x, depth, resolution, n_window):
    """(sxx, syy, sxy), compression positive, in a Layer scene on the grid depth x x."""
    factor = factorise(compliance(fabric))  # once: the half-plane part and the reflected field share it
    half = route_stress(fabric, scene, x[None, :], depth[:, None], "closed", 0, resolution, n_window, factor)
    k, amp = reflected_amplitudes(fabric, scene, depth, resolution, factor)
    r = synthesis_grid(k, amp, x)
    return tuple(half[c] - r[c] for c in range(3))


def layer_stress_points(fabric, scene, points, resolution, n_window):
    """(sxx, syy, sxy), compression positive, in a Layer scene at scattered :class:`~fabricfit.response.Points`:
    the reflected field is solved at the distinct depths only and synthesised at each point."""
    x, depths, i_d = points.x, points.depths, points.i_depth
    factor = factorise(compliance(fabric))  # once: the half-plane part and the reflected field share it
    half = route_stress(fabric, scene, x, depths[i_d], "closed", 0, resolution, n_window, factor)
    k, amp = reflected_amplitudes(fabric, scene, depths, resolution, factor)
    r = synthesis_points(k, amp, x, i_d)
    return tuple(half[c] - r[c] for c in range(3))


SAMPLING_N_K = (32, 64, 128)  # the wavenumber nodes a sampled layer may try, fewest first
MIN_FIT_N_K = 256  # the fewest wavenumber nodes a layer fit starts from


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Layer(Scene):
    """A layer 0 <= y <= ``thickness`` with a free top surface, resting on a rigid base; the force at x = 0.

    sigma = closed-form half-plane + the field reflected by the base, integrated over wavenumbers
    (:class:`~fabricfit.scenes.Resolution`: n_k Gauss-Legendre nodes up to ``tail`` decay lengths).

    Attributes
    ----------
    thickness : float or jax.Array
        h > 0.
    base : Base, str or BaseValue
        A :class:`~fabricfit.scenes.Base` or its name (held as a traced :class:`~fabricfit.scenes.BaseValue`):
        ``"no-slip"`` (u = 0 at y = h) or
        ``"frictionless"`` (u_y = 0 and sigma_xy = 0 at y = h).
    force, angle, load_width, sensor_width, sensor_kernel, surface
        As in :class:`~fabricfit.HalfPlane` (``thickness`` is the base's depth below the data's origin: a moved
        surface makes the continuum ``thickness + surface`` thick).
    """

    kind: ClassVar[str] = "layer"
    leaves: ClassVar[tuple[str, ...]] = ("thickness", "force", "angle", *WIDTHS, "surface")
    keys: ClassVar[tuple[str, ...]] = ("thickness", "base", "force", "angle", *WIDTHS, SENSOR_KERNEL, "surface")
    required: ClassVar[tuple[str, ...]] = ("thickness", "base")
    flags: ClassVar[dict] = {
        "thickness": "layer thickness",
        "base": "the base under the layer (default no-slip)",
        **HalfPlane.flags,
    }
    choices: ClassVar[dict] = {"base": BASES, SENSOR_KERNEL: SHAPES}
    default_family: ClassVar[str] = "orthotropic"  # the base's reflection separates kb3 from r

    thickness: jax.Array = 1.0
    base: BaseValue = "no-slip"
    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None
    sensor_kernel: str = dataclasses.field(default="box", metadata=dict(static=True))
    surface: jax.Array = 0.0

    def __post_init__(self):  # a BaseValue passes through when JAX rebuilds the pytree (with any leaf)
        object.__setattr__(self, "base", BaseValue.of(self.base))

    @classmethod
    def leaf_rule(cls, name, a) -> str:
        if name == "thickness" and np.all(np.isfinite(a)) and np.any(a <= 0):
            return "must be > 0"
        return super().leaf_rule(name, a)

    @property
    def depth_limit(self):
        """The deepest admissible depth: the base, y = thickness."""
        return self.thickness

    @disk_averaged
    def stress_grid(self, fabric, x, depth, resolution, method, n_theta, n_window):
        return layer_stress(fabric, self, x, depth, resolution, n_window)

    @disk_averaged
    def stress_points(self, fabric, points, resolution, method, n_theta, n_window):
        return layer_stress_points(fabric, self, points, resolution, n_window)

    def _ratio(self, x) -> float:
        return reach(self, x) / float(np.min(np.asarray(self.thickness)))

    def resolution(self, fabric, x, depth, rtol: float, method: str | None = None) -> Resolution:
        """(n_k, tail) for ``rtol``: positions measured in layer thicknesses (the reflected field's scale)."""
        return self.resolution_for(*nodes_for(fabric, self._ratio(x), rtol, "layer thicknesses"))

    def fit_resolution(self, fabric, x, depth, rtol: float) -> Resolution:
        """At least MIN_FIT_N_K nodes: a fit's optima are anisotropic fabrics the neutral start's error model
        underestimates (refined after the solve)."""
        r = self.resolution(fabric, x, depth, rtol)
        return r if r.n_k >= MIN_FIT_N_K else self.resolution_for(MIN_FIT_N_K, r.tail)

    def check_resolution(self, fabric, x, depth, resolution: Resolution, method: str | None = None) -> None:
        check_nodes(fabric, self._ratio(x), resolution.n_k, float(resolution.tail), stacklevel=6)

    def refine(self, resolution: Resolution, fabrics, x, depth, rtol: float) -> Resolution:
        """The finest of ``resolution`` and what the fabrics (a batch) need for ``rtol``."""
        r = self.resolution(fabrics, x, depth, rtol)  # a batch of fabrics: the finest any needs
        return r if r.n_k > resolution.n_k else resolution

    def coarser(self, resolution: Resolution) -> list[Resolution]:
        return [self.resolution_for(n, resolution.tail) for n in SAMPLING_N_K if n < resolution.n_k]

    def resolution_for(self, n_k: int, tail, method: str | None = None) -> Resolution:
        return Resolution(int(n_k), tail, tail_tier(tail))

    def noun(self) -> str:
        return f"layer h = {float(self.thickness):.3g} ({self.base})"

    def undetermined_advice(self) -> tuple[int, str]:
        return self.base.advice
