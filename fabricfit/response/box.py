"""A layer between two frictionless rigid walls (:class:`Box`): a periodic problem, solved exactly.

For a fabric symmetric under x -> -x (M13 = M23 = 0) a frictionless wall (u_x = 0, sigma_xy = 0) is a mirror
plane. With walls at x = -+W/2 and the force f = (f_x, f_y) at x_L on the surface, the box's field is that of
a layer loaded by the force and its mirror images: a row of period L = 2W of the load f at x_L + nL and of its
mirror (-f_x, f_y) at x_m + nL, x_m = W - x_L. So

    sigma_box = sigma_direct + images + reflected,

* sigma_direct: the closed-form half-plane field of the load itself (exact window averages,
  :mod:`fabricfit.response.potentials`);
* images: the rest of the two rows of half-plane loads in closed form: a row's sum of 1/(z_j - nL) is
  (pi/L) cot(pi z_j/L), written, like every field here, in the symmetric functions of the root pair through
  e_j = e^{2 i pi z_j / L} (|e_j| <= 1: no overflow at any depth), exact at the isotropic double root; windows
  averaged by Gauss-Legendre (``n_window`` nodes: the images are smooth inside the box);
* reflected: the base's reflection of both rows, the layer's spectral integral become an exact Fourier series,
  (1/pi) int_0^inf dk -> (2/L) sum_{n >= 1} at k_n = 2 pi n / L, with the rows' phases e^{-i k_n x_L} and
  e^{-i k_n x_m} in the surface tractions (the layer's solve is linear in them: one solve per mode);
* the mean (n = 0): u_x = 0 at both walls makes the x-average of eps_xx vanish at every depth, so
  <sigma_xx> = -(S12/S11) <sigma_yy> with <sigma_yy> = P cos(angle)/W and <sigma_xy> = 0; the rows carry
  2 pi Im(alpha_xx)/L each (tension-positive), the reflected field the difference.

Modes: n <= N with e^{-k_N h min Im p} <= e^{-tail} (the reflected field decays like e^{-k (2h - y) Im p}):
N = tail L / (2 pi h min Im p), a power of two (:class:`~fabricfit.scenes.Resolution`'s n_k). The modes are
fixed by L, not by the fabric (a layer's nodes scale with it), so which of them are small (k h max|p| < 1:
the transfer solver's) changes with the fabric a fit visits: both solvers run on every mode and the fabric's
own max|p| chooses.
"""

from __future__ import annotations

import dataclasses
import warnings
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import axis_asymmetry, compliance
from ..guards import is_concrete
from ..kernels import SHAPES
from ..scenes import BASES, SENSOR_KERNEL, WIDTHS, BaseValue, Resolution, Scene, disk_averaged
from .halfplane import route_stress
from .layer import SAMPLING_N_K, Layer, reflected_at, synthesis_grid, synthesis_points
from .potentials import components, halfplane_coefficients, point_values
from .quadrature import MAX_RTOL_N_K, ResolutionWarning, root_summary, window_factor
from .roots import exp_pair, upper_factor

MIRROR_TOL = 1e-12  # |k2|, |kb2|, |kb4| relative to k0 + kb0 that a box takes as mirror-symmetric
WALL_TOL = 1e-12  # a sensor within this fraction of the half-width beyond a wall is on the wall (rounding)


def row_sums(s, q, x, y, L):
    """(G_s, G_d): the sum g(z1) + g(z2) and the divided difference (g(z1) - g(z2))/(p1 - p2) of
    g(z) = (pi/L) cot(pi z/L) = -i (pi/L) (1 + e)/(1 - e), e = e^{2 i pi z/L}, over the root pair z_j = x + p_j y;
    with E = e^{2 i pi x/L}, lam = 2 i pi y/L and (EC, ES) = :func:`~fabricfit.response.roots.exp_pair`:
    G_s = -2i (pi/L) (1 - E^2 e^{lam s}) / D, G_d = -2i (pi/L) E lam ES / D, D = 1 - 2 E EC + E^2 e^{lam s}."""
    m, w2 = 0.5 * s, 0.25 * s * s - q
    lam = 2j * jnp.pi * y / L
    ec, es = exp_pair(lam, m, w2)
    E = jnp.exp(2j * jnp.pi * x / L)
    e_s = jnp.exp(lam * s)
    D = 1.0 - 2.0 * E * ec + E * E * e_s
    c = -2j * jnp.pi / L
    return c * (1.0 - E * E * e_s) / D, c * E * lam * es / D


def row_tension(s, q, comps, x, y, L):
    """Tension-positive (xx, yy, xy) of a row of point loads at x = n L (period L): 2 Re[alpha (G_s/2 +
    s G_d/2) - beta G_d] per component (the half-plane's 2 Re[(alpha x + beta y)/Z] with 1/z_j summed over the
    row)."""
    gs, gd = row_sums(s, q, x, y, L)
    return tuple(2 * jnp.real(a * (0.5 * gs + 0.5 * s * gd) - b * gd) for a, b in comps.values())


def _window_rule(scene, n_gl: int, dtype):
    """(weights, shifts) of the product Gauss-Legendre rule averaging over the scene's successive windows (and over
    each box of a gaussian or Lucy sensor's mixture, :meth:`~fabricfit.scenes.Scene.sensor_mixture`)."""
    nodes, weights = (jnp.asarray(v, dtype=dtype) for v in np.polynomial.legendre.leggauss(n_gl))
    w, t = jnp.ones(1, dtype), jnp.zeros(1, dtype)
    for width in scene.widths:
        w = (w[:, None] * 0.5 * weights[None, :]).ravel()
        t = (t[:, None] + 0.5 * width * nodes[None, :]).ravel()
    mixture = scene.sensor_mixture(2 * n_gl)
    if mixture is not None:
        mw, mwidth, _ = mixture
        w = (w[:, None, None] * mw[None, :, None] * 0.5 * weights[None, None, :]).ravel()
        t = (t[:, None, None] + 0.5 * mwidth[None, :, None] * nodes[None, None, :]).ravel()
    return w, t


def images_tension(fabric, scene, x, y, n_window):
    """The two rows of half-plane loads less the load itself, tension-positive, at (x, y) (broadcast), window
    averages by the product Gauss-Legendre rule."""
    S = compliance(fabric)
    s, q = upper_factor(S)
    fx, fy = scene.force_vector()
    L = 2.0 * scene.width
    x_m = scene.width - scene.load_x
    b0, b1 = halfplane_coefficients(s, fx, fy)
    own = components(s, q, b0, b1)
    mirror = components(s, q, *halfplane_coefficients(s, -fx, fy))
    weights, shifts = _window_rule(scene, n_window, jnp.result_type(x))
    X = jnp.asarray(x)[None] + shifts.reshape((-1,) + (1,) * jnp.ndim(x))
    Y = jnp.asarray(y)[None]
    u = X - scene.load_x
    direct = point_values(s, q, own, u, Y)
    rows = [row_tension(s, q, own, u, Y, L), row_tension(s, q, mirror, X - x_m, Y, L)]
    out = []
    for c, name in enumerate(("xx", "yy", "xy")):
        v = rows[0][c] - 2 * jnp.where((u == 0) & (Y == 0), 0.0, direct[name]) + rows[1][c]
        out.append(jnp.tensordot(weights, v, axes=1))
    return tuple(out)


def box_amplitudes(fabric, scene, depth, resolution):
    """The reflected series at the distinct ``depth``: (k_n, A) with A (N, 3, D) such that the reflected field
    is Re sum_n A[n, c, d] e^{i k_n x} (the factor 2/L, the window factors and both rows' phases included), and
    the mean-mode correction (3,) (tension-positive; only xx is not 0)."""
    S = compliance(fabric)
    s, q = upper_factor(S)
    fx, fy = scene.force_vector()
    L = 2.0 * scene.width
    h = scene.thickness
    x_m = scene.width - scene.load_x
    n = int(resolution.n_k)
    k = 2.0 * jnp.pi * jnp.arange(1, n + 1, dtype=jnp.result_type(L)) / L
    ph_l, ph_m = jnp.exp(-1j * k * scene.load_x), jnp.exp(-1j * k * x_m)
    tx, ty = -fx * (ph_l - ph_m), -fy * (ph_l + ph_m)
    refl = reflected_at(fabric, scene.base, h, k, depth, tx, ty, n)  # both solvers on every mode: see below
    amp = refl * (window_factor(k, scene.windows) * 2.0 / L)[:, None, None]
    # the mean: the box's <sigma_xx> less the two rows' (tension-positive)
    alpha_xx = lambda f_x: components(s, q, *halfplane_coefficients(s, f_x, fy))["xx"][0]  # noqa: E731
    rows_xx = 2.0 * jnp.pi * (jnp.imag(alpha_xx(fx)) + jnp.imag(alpha_xx(-fx))) / L
    mean_yy = -2.0 * fy / L
    mean = jnp.stack([-(S[0, 1] / S[0, 0]) * mean_yy - rows_xx, 0.0 * rows_xx, 0.0 * rows_xx])
    return k, amp, mean


def box_stress(fabric, scene, x, y, mean, reflected, n_window):
    """Compression-positive (xx, yy, xy): the load's own half-plane field (exact windows), its images and the
    ``reflected`` series (tension-positive, (3,) + the points' shape) plus the mean correction."""
    direct = route_stress(fabric, scene, x - scene.load_x, y, "closed", 0, Resolution(), n_window)
    images = images_tension(fabric, scene, x, y, n_window)
    return tuple(direct[c] - images[c] - reflected[c] - mean[c] for c in range(3))


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Box(Scene):
    """A layer 0 <= y <= ``thickness`` between two frictionless rigid walls at x = -+``width``/2, on a rigid base.

    The force acts on the top surface at x = ``load_x``. A mirror-symmetric fabric only (k2 = kb2 = kb4 = 0: the
    walls are mirror planes); the field is an exact image and Fourier series (module docstring).

    Attributes
    ----------
    width : float or jax.Array
        W > 0, the distance between the walls.
    thickness : float or jax.Array
        h > 0.
    base : Base, str or BaseValue
        ``"no-slip"`` or ``"frictionless"`` (a :class:`~fabricfit.scenes.Base` or its name; a traced
        :class:`~fabricfit.scenes.BaseValue`).
    load_x : float or jax.Array
        Where the force acts, |load_x| <= W/2 (with a footprint, inside the walls).
    force, angle, load_width, sensor_width, sensor_kernel, surface
        As in :class:`~fabricfit.HalfPlane` (a moved surface: the continuum is ``thickness + surface`` thick, its
        width and load_x unchanged).
    """

    kind: ClassVar[str] = "box"
    leaves: ClassVar[tuple[str, ...]] = ("width", "thickness", "load_x", "force", "angle", *WIDTHS, "surface")
    keys: ClassVar[tuple[str, ...]] = ("width", "thickness", "base", "load_x", "force", "angle", *WIDTHS,
                                       SENSOR_KERNEL, "surface")  # fmt: skip
    required: ClassVar[tuple[str, ...]] = ("width", "thickness", "base")
    flags: ClassVar[dict] = {
        "width": "distance between the box's frictionless walls",
        "load_x": "where the force acts in a box (x = 0 is its centre)",
        **Layer.flags,
    }
    choices: ClassVar[dict] = {"base": BASES, SENSOR_KERNEL: SHAPES}
    default_family: ClassVar[str] = "orthotropic"

    width: jax.Array = 1.0
    thickness: jax.Array = 1.0
    base: BaseValue = "no-slip"
    load_x: jax.Array = 0.0
    force: jax.Array = 1.0
    angle: jax.Array = 0.0
    load_width: jax.Array | None = None
    sensor_width: jax.Array | None = None
    sensor_kernel: str = dataclasses.field(default="box", metadata=dict(static=True))
    surface: jax.Array = 0.0

    def __post_init__(self):
        object.__setattr__(self, "base", BaseValue.of(self.base))

    @classmethod
    def leaf_rule(cls, name, a) -> str:
        if name in ("width", "thickness") and np.all(np.isfinite(a)) and np.any(a <= 0):
            return "must be > 0"
        return super().leaf_rule(name, a)

    def relation_problem(self) -> str:
        W, x_l = float(self.width), float(self.load_x)
        half = 0.0 if self.load_width is None else 0.5 * float(self.load_width)
        if abs(x_l) + half > 0.5 * W:
            what = "load_x" if half == 0 else "the load footprint (load_x -+ load_width/2)"
            return f"{what} must lie between the walls at x = -+{0.5 * W:g}, got load_x = {x_l:g}"
        return ""

    @property
    def depth_limit(self):
        return self.thickness

    def inside(self, x, y):
        """Between the walls (to WALL_TOL of the half-width: a sensor rounded onto a wall is on it) and above
        the base."""
        return (y >= 0) & (y <= self.thickness) & (jnp.abs(x) <= 0.5 * self.width * (1 + WALL_TOL))

    def at_load(self, x, y):
        return (x == self.load_x) & (y == 0)

    def check_points(self, depth, x, loc, scene_src: str = "") -> None:
        super().check_points(depth, x, loc, scene_src)
        half = 0.5 * float(self.width)
        bad = np.abs(x) > half * (1 + WALL_TOL)
        if bad.any():
            i = int(np.argmax(bad))
            raise ValueError(f"{loc(i)}: column x: {x[i]:.10g} lies outside the box's walls at x = -+{half:.10g}")
        if self.sensor_kernel == "disk" and self.sensor_width is not None:  # a grain cannot reach through a wall
            r = float(self.sensor_width)
            bad = np.abs(x) > (half - r) * (1 + WALL_TOL)
            if bad.any():
                i = int(np.argmax(bad))
                raise ValueError(f"{loc(i)}: column x: a disk sensor of radius {r:.10g} at x = {x[i]:.10g} reaches "
                                 f"through the box's walls at x = -+{half:.10g}")  # fmt: skip

    def check_fabric(self, fabric, where: str = "fabric") -> None:
        if not is_concrete(fabric):
            return
        off = float(np.max(axis_asymmetry(fabric)))
        if off > MIRROR_TOL:
            raise ValueError(
                f"{where}: a box's frictionless walls are mirror planes only for a fabric symmetric under x -> -x "
                f"(k2 = kb2 = kb4 = 0), got {off:.3g} of the scale (a rotated or tilted fabric): use a Layer"
            )

    def check_family(self, family) -> None:
        if not family.axis_symmetric:
            raise ValueError(
                f"the {family.name} family has fabrics that are not mirror-symmetric, which a box's frictionless "
                "walls cannot take: use the orthotropic families (or a Layer)"
            )

    def offset(self, points, x0):
        """The load moved by ``x0`` (a fit's offset nuisance); the walls and the sensors stay where they are."""
        return dataclasses.replace(self, load_x=self.load_x + x0), points

    def offset_note(self, x0: float) -> str:
        """A load moved beyond a wall is read as its mirror image in it (the walls are mirror planes: the field of
        a load at x = W/2 + d is that of one at W/2 - d, so the fit cannot tell them apart)."""
        half, at = 0.5 * float(self.width), float(self.load_x) + x0
        if abs(at) <= half:
            return ""
        inside = np.sign(at) * (2.0 * half - abs(at))
        return (
            f"the fitted load lies at x = {at:.6g}, beyond the box's wall at x = {np.sign(at) * half:g}: a box cannot "
            f"tell it from its mirror image in the wall, at x = {inside:.6g} "
            f"(offset {inside - float(self.load_x):.6g}); read the load as there"
        )

    def _fields(self, fabric, x, y, depths, i_depth, resolution, n_window, grid):
        half = 0.5 * self.width
        x = jnp.clip(x, -half, half)  # within WALL_TOL beyond a wall (inside() masks the rest): on the wall
        k, amp, mean = box_amplitudes(fabric, self, depths, resolution)
        reflected = synthesis_grid(k, amp, x[0]) if grid else synthesis_points(k, amp, x, i_depth)
        mean = mean.reshape((3,) + (1,) * jnp.ndim(x))
        out = box_stress(fabric, self, x, y, mean, reflected, n_window)
        # a traced fabric that is not mirror-symmetric (check_fabric refuses a concrete one): NaN, not a wrong field
        bad = axis_asymmetry(fabric, jnp) > MIRROR_TOL
        return tuple(jnp.where(bad, jnp.nan, c) for c in out)

    @disk_averaged
    def stress_grid(self, fabric, x, depth, resolution, method, n_theta, n_window):
        return self._fields(fabric, x[None, :], depth[:, None], depth, None, resolution, n_window, True)

    @disk_averaged
    def stress_points(self, fabric, points, resolution, method, n_theta, n_window):
        x, d, i_d = points.x, points.depths, points.i_depth
        return self._fields(fabric, x, d[i_d], d, i_d, resolution, n_window, False)

    def modes_needed(self, fabric, rtol: float) -> tuple[int, float]:
        """(N, tail): the modes the reflected series needs for ``rtol``, as a power of two, and the tail (in decay
        lengths of the slowest mode at the base) that ``rtol`` asks the series to reach, which
        :meth:`check_resolution` holds any later fabric to (the series' values depend on the modes only; the tail
        the modes reached for this fabric was stored once, and a fitted fabric with a slower mode was then warned
        about although its modes reached ``rtol``'s tail)."""
        if not (0 < rtol < 1):
            raise ValueError(f"rtol must lie in (0, 1), got {rtol}")
        tail = float(max(np.log(1.0 / rtol) + 2.0, 8.0))
        L, h = 2.0 * float(self.width), float(self.thickness)
        beta = min(root_summary(a)[0] for a in fabric.host_array().reshape(-1, 8))
        need = tail * L / (2.0 * np.pi * h * beta)
        n = int(2 ** np.ceil(np.log2(max(need, 8.0))))
        if n > MAX_RTOL_N_K:
            raise ValueError(
                f"a box {L / 2 / h:.3g} times wider than thick needs {n} modes for rtol={rtol:g} (more than "
                f"{MAX_RTOL_N_K}): use a Layer for walls that far apart"
            )
        return n, tail

    def resolution(self, fabric, x, depth, rtol: float, method: str | None = None) -> Resolution:
        n, tail = self.modes_needed(fabric, rtol)
        return self.resolution_for(n, tail)

    def check_resolution(self, fabric, x, depth, resolution: Resolution, method: str | None = None) -> None:
        """Warn when the modes reach fewer than ``resolution.tail`` decay lengths of this fabric's slowest mode."""
        L, h = 2.0 * float(self.width), float(self.thickness)
        beta = root_summary(fabric.host_array())[0]
        need = 0.97 * float(resolution.tail) * L / (2.0 * np.pi * h * beta)  # 3 % slack: a nearby fabric's roots
        if resolution.n_k < need:
            warnings.warn(
                f"box series under-resolved: n_k={resolution.n_k} modes < {int(np.ceil(need))} needed for tail "
                f"{float(resolution.tail):.3g} (pass rtol=... or n_k={int(2 ** np.ceil(np.log2(need)))})",
                ResolutionWarning,
                stacklevel=6,
            )

    def refine(self, resolution: Resolution, fabrics, x, depth, rtol: float) -> Resolution:
        r = self.resolution(fabrics, x, depth, rtol)  # a batch of fabrics: the finest any needs
        return r if r.n_k > resolution.n_k else resolution

    def coarser(self, resolution: Resolution) -> list[Resolution]:
        return [self.resolution_for(n, resolution.tail * n / resolution.n_k) for n in SAMPLING_N_K
                if n < resolution.n_k]  # fmt: skip

    def resolution_for(self, n_k: int, tail, method: str | None = None) -> Resolution:
        return Resolution(int(n_k), tail)

    def noun(self) -> str:
        d = self.to_dict()
        out = f"box W = {d['width']:.3g}, h = {d['thickness']:.3g} ({self.base})"
        return out + (f", load at x = {d['load_x']:.3g}" if d["load_x"] else "")

    def undetermined_advice(self) -> tuple[int, str]:
        return self.base.advice


__all__ = ["Box", "row_sums"]
