"""Sampling coordinates: bijections p = phi(w) of R^k onto the open admissible set, in which NUTS runs.

Box coordinates map each parameter on its own: the solver's bijection (:mod:`fabricfit.fabric.families`) with
kb3's z = gd(w) (the Gudermannian, onto the open interval (-pi/2, pi/2) where the solver's sin map is one-to-one);
the rotated family's phi = w (its prior, uniform over a period, is periodic in w). The general family's solver map
has polynomial prior tails (a uniform disc through v/sqrt(1 + |v|^2) has density (1 + |v|^2)^-2 in v), which NUTS
explores slowly: its box coordinates are k0 = e^w (r = k0/(1 + k0) = sigmoid(w): logistic tails) and, for each
disc pair, the point u tanh|u|/|u| (:func:`disc_pair`; exponential tails).
Ridge coordinates (:class:`Ridge`) map kb3 and r together along the ridge the data leave between them, bent to
follow the data's valley. The sampler's density in w carries log |det dphi/dw|, so the prior is what it says in p.
"""

from __future__ import annotations

import dataclasses

import jax
import jax.numpy as jnp
import numpy as np

from ..fabric import GeneralFamily, OrthotropicFamily
from ..fabric.admissible import softplus_inverse

EDGE = 1e-6  # a start on the boundary is moved this far (in gd, and in s and t) inside
RIDGE_START = 2.0  # chains start at |logit t| <= 2 (t in [0.12, 0.88]): not in the tail of t's logistic prior
RIDGE_CORRELATION = 0.9  # coordinates="auto" aligns the sampler with a kb3-r ridge beyond this |correlation|
VALLEY_NODES = 7  # Chebyshev nodes in t at which the ridge's valley is found (a degree-6 curve)
VALLEY_STEPS = 12  # Levenberg-Marquardt steps from the start to the valley at each node
VALLEY_PRECISION = 0.25  # the weak pull (1/2^2 in w) that keeps the valley finite where the data are flat
VALLEY_OFF = 25.0  # a node whose chi^2 / s^2 minimum is this far (5 sigma) above the lowest node's is off the valley
PRIOR_PRECISION = 0.25  # a logistic prior's curvature at its mode: the mass matrix's seed where the data may not reach
_SINHC_TERMS = 10  # sinh(x)/x = sum x^2n/(2n+1)! for x^2 < 1: 1/21! < 1e-19


def gd(w):
    """The Gudermannian gd(w) = 2 arctan(tanh(w/2)): a bijection of R onto (-pi/2, pi/2)."""
    return 2.0 * jnp.arctan(jnp.tanh(0.5 * w))


def gd_inverse(z):
    return 2.0 * jnp.arctanh(jnp.tan(0.5 * z))


def disc_pair(u1, u2):
    """The solver's disc coordinates v = u sinh|u|/|u| of the sampling pair u = (u1, u2): the solver's point
    v/sqrt(1 + |v|^2) is then u tanh|u|/|u| (a bijection of R^2 onto the open disc, smooth at u = 0: sinh(x)/x
    by its series in x^2 below x^2 = 1)."""
    r2 = u1 * u1 + u2 * u2
    small = r2 < 1.0
    x2 = jnp.where(small, r2, 0.0)
    series = jnp.zeros_like(r2)
    for n in range(_SINHC_TERMS, 0, -1):
        series = (series + 1.0) * x2 / ((2 * n) * (2 * n + 1))
    x = jnp.sqrt(jnp.where(small, 1.0, r2))  # double where: no sqrt at u = 0
    f = jnp.where(small, series + 1.0, jnp.sinh(x) / x)
    return u1 * f, u2 * f


def _disc_pair_inverse(v1, v2):
    """Inverse of :func:`disc_pair` (host): u = v asinh|v|/|v|."""
    r = np.hypot(v1, v2)
    f = np.arcsinh(r) / r if r > 0 else 1.0
    return v1 * f, v2 * f


def _bounded(model) -> tuple[int, ...]:
    """Positions in the vector of the parameters whose solver coordinate goes through gd (kb3 of the
    orthotropic families: its sin map is periodic)."""
    if not isinstance(model.family, OrthotropicFamily):
        return ()
    return tuple(i for i, n in enumerate(model.free) if n == "kb3")


def to_solver(model, w):
    """The solver's unconstrained vector z of the box coordinates w (module docstring)."""
    if isinstance(model.family, GeneralFamily):  # (k0, k1, k2, kb1, kb2, kb3, kb4) in the family's order
        k0 = jnp.exp(w[0])
        pairs = [disc_pair(w[i], w[i + 1]) for i in (1, 3, 5)]
        z = [softplus_inverse(k0)] + [c for pair in pairs for c in pair]  # k0 = softplus(z) (kb0 = 1)
        return jnp.concatenate([jnp.stack(z), w[7:]])
    idx = _bounded(model)
    return w.at[jnp.asarray(idx, dtype=int)].set(gd(w[jnp.asarray(idx, dtype=int)])) if idx else w


def from_solver(model, z):
    """Inverse of :func:`to_solver` (host); kb3's angle clipped EDGE inside (-pi/2, pi/2)."""
    z = np.asarray(z, dtype=float).copy()
    if isinstance(model.family, GeneralFamily):
        z[0] = np.log(np.logaddexp(0.0, z[0]))
        for i in (1, 3, 5):
            z[i], z[i + 1] = _disc_pair_inverse(z[i], z[i + 1])
        return z
    idx = list(_bounded(model))
    z[idx] = np.asarray(gd_inverse(jnp.clip(z[idx], -np.pi / 2 + EDGE, np.pi / 2 - EDGE)))
    return z


def prior_precision(model, ridge=None) -> np.ndarray:
    """Per coordinate, the precision added to the data's in the Laplace covariance that seeds the mass matrix
    (never in the density): PRIOR_PRECISION where the data may leave a coordinate to its prior — a ridge's t,
    the rotated family's phi, every coordinate of the general family — and 0 elsewhere."""
    out = np.zeros(len(model.names))
    if isinstance(model.family, GeneralFamily):
        out[: len(model.free)] = PRIOR_PRECISION
    if "phi" in model.free:
        out[model.free.index("phi")] = PRIOR_PRECISION
    if ridge is not None:
        out[ridge_slots(model)[1]] = PRIOR_PRECISION
    return out


def chebyshev(x, n: int):
    """T_0(x) ... T_{n-1}(x) (last axis), by the recurrence T_{j+1} = 2 x T_j - T_{j-1}: smooth for every x (NumPy
    for NumPy input, else JAX)."""
    xp = np if isinstance(x, (np.ndarray, float)) else jnp
    T = [xp.ones_like(x), x]
    for _ in range(n - 2):
        T.append(2.0 * x * T[-1] - T[-2])
    return xp.stack(T[:n], axis=-1)


@jax.tree_util.register_dataclass
@dataclasses.dataclass(frozen=True)
class Ridge:
    """Sampling coordinates aligned with a kb3-r ridge. With a = (kb3 - lo)/(hi - lo) in (0, 1) (kb3's place in
    its admissible range [lo, hi] = [(2 kb1^2 - 1)/4, 1/4]) and b = r (or 1 - r where ``flip`` = 1, a ridge of
    positive slope), the open unit square is mapped onto (s, t) in (0, 1)^2, w = logit(s, t):

        L = a + lam b = (1 + lam) s,   a = a_lo(L) + t (a_hi(L) - a_lo(L)),   a_lo = max(0, L - lam), a_hi = min(1, L),

    so s is the combination the data determine (the ridge is a line of constant L of slope -1/lam) and t the
    place along the ridge's admissible segment, whose two ends, on two faces of the admissible set, are t = 0
    and 1. In box coordinates those ends go to infinity along two different axes (an L-shaped thin band that no
    mass matrix fits); here the band is straight. An exact bijection of the open square, smooth except on the
    two lines L = 1 and L = lam (through the square's corners), where its Jacobian's slope jumps.

    ``bend`` (Chebyshev coefficients, (VALLEY_NODES, k)) shears the sampler's coordinates u onto w:

        w = u + c(t),  c_j(t) = sum_n bend[n, j] T_n(2 t - 1),  t = sigmoid(u_t),  c_t = 0,

    with c(t) the valley of the data's chi^2 at each t (:func:`follow_valley`): a real valley is curved (s drifts
    along it by many of its widths), and a straight line of constant s would leave NUTS a banana. The shear is
    triangular with unit diagonal: its Jacobian determinant is 1, so it changes no density. None: no shear."""

    lam: jax.Array
    flip: jax.Array
    bend: jax.Array | None = None

    def square(self, ws, wt):
        """(a, b) of the coordinates (ws, wt). Every quantity and its complement to 1 are formed from the
        sigmoids of +-w (L' = (1 + lam) - L from sigmoid(-ws)), so a and b stay inside the open square and keep
        their relative precision next to the faces (to about 1e-6 near the corners, where L - lam or L - 1
        cancels)."""
        lam = self.lam
        L, Lc = (1.0 + lam) * jax.nn.sigmoid(ws), (1.0 + lam) * jax.nn.sigmoid(-ws)
        t, tc = jax.nn.sigmoid(wt), jax.nn.sigmoid(-wt)
        width = jnp.minimum(jnp.minimum(L, Lc), jnp.minimum(1.0, lam))  # a_hi - a_lo
        a, ac = jnp.maximum(0.0, L - lam) + t * width, jnp.maximum(0.0, Lc - lam) + tc * width
        bt, btc = (jnp.maximum(0.0, L - 1.0) + tc * width) / lam, (jnp.maximum(0.0, Lc - 1.0) + t * width) / lam
        a = jnp.where(a <= 0.5, a, 1.0 - ac)
        bt, btc = jnp.where(bt <= 0.5, bt, 1.0 - btc), jnp.where(btc <= 0.5, btc, 1.0 - bt)
        return a, jnp.where(self.flip > 0.5, btc, bt)

    def coordinates(self, a, b, edge: float = 1e-300):
        """Inverse of :meth:`square` (host); s and t clipped ``edge`` inside (0, 1) (a point on a face)."""
        lam, flip = float(self.lam), float(self.flip)
        b_tilde = b if flip == 0.0 else 1.0 - b
        L = a + lam * b_tilde
        lo, hi = max(0.0, L - lam), min(1.0, L)
        s = np.clip(L / (1.0 + lam), edge, 1.0 - edge)
        t = np.clip((a - lo) / max(hi - lo, 1e-300), edge, 1.0 - edge)
        return float(np.log(s) - np.log1p(-s)), float(np.log(t) - np.log1p(-t))

    def shift(self, wt):
        """c(t) of the shear (zero without a bend) at t = sigmoid(wt); its t entry is set to 0 where it is used
        (:func:`physical_of`), which keeps the shear triangular for any ``bend``."""
        if self.bend is None:
            return 0.0
        return chebyshev(2.0 * jax.nn.sigmoid(wt) - 1.0, self.bend.shape[0]) @ self.bend


def ridge_slots(model):
    """The places in the vector of the ridge's two coordinates: s (in kb3's slot) and t (in r's)."""
    return model.free.index("kb3"), model.free.index("r")


def physical_of(model, w, ridge=None):
    """p = phi(w): sampling coordinates -> physical vector (box coordinates, or along a :class:`Ridge`)."""
    if ridge is None:
        return model.physical(to_solver(model, w))
    i3, ir = ridge_slots(model)
    if ridge.bend is not None:  # the bend, with c_t = 0 (w_t is u_t)
        w = w + ridge.shift(w[ir]).at[ir].set(0.0)
    p = model.physical(w.at[i3].set(0.0).at[ir].set(0.0))  # kb1 and the nuisances; kb3 and r follow
    rho1 = p[model.free.index("kb1")] if "kb1" in model.free else model.fixed["kb1"]
    a, b = ridge.square(w[i3], w[ir])
    return p.at[i3].set(0.25 * (rho1**2 + (1.0 - rho1**2) * (2.0 * a - 1.0))).at[ir].set(b)


def ridge_of(model, values, covariance, coordinates) -> Ridge | None:
    """The :class:`Ridge` (unbent) for ``coordinates`` ("box", "ridge", or "auto": a ridge where the fit's kb3-r
    correlation exceeds RIDGE_CORRELATION) from the fit's values and covariance (name -> index order of
    model.names), or None (box coordinates)."""
    if coordinates == "box" or not {"kb3", "r"} <= set(model.free):
        if coordinates == "ridge":
            raise ValueError("coordinates='ridge' needs kb3 and r free (the orthotropic family)")
        return None
    i3, ir = (model.names.index(n) for n in ("kb3", "r"))
    C = np.asarray(covariance, dtype=float)[np.ix_([i3, ir], [i3, ir])]
    ok = np.all(np.isfinite(C)) and C[0, 0] > 0 and C[1, 1] > 0
    corr = C[0, 1] / np.sqrt(C[0, 0] * C[1, 1]) if ok else 0.0
    if coordinates == "auto" and abs(corr) <= RIDGE_CORRELATION:
        return None
    lo, hi = kb3_range(model, values)
    scale = 1.0 / (hi - lo)  # da / dkb3
    Ca = np.diag([scale, 1.0]) @ C @ np.diag([scale, 1.0]) if ok else np.eye(2)
    _, V = np.linalg.eigh(0.5 * (Ca + Ca.T))
    d = V[:, -1]  # the least determined direction in (a, b)
    lam = float(np.clip(abs(d[0]) / max(abs(d[1]), 1e-300), 1e-2, 1e2))
    return Ridge(lam=jnp.asarray(lam), flip=jnp.asarray(1.0 if d[0] * d[1] > 0 else 0.0))


def kb3_range(model, values) -> tuple[float, float]:
    """kb3's admissible [lo, hi] at the values' kb1 (or the held one): the family's range, whose place a is."""
    kb1 = values["kb1"] if "kb1" in values else float(model.fixed["kb1"])
    lo, hi, _ = model.family.admissible_range("kb3", {"kb1": kb1})
    return float(lo), float(hi)


def ridge_start(model, ridge, values, w):
    """The box start ``w`` with its kb3 and r entries replaced by their (unbent) ridge coordinates."""
    lo, hi = kb3_range(model, values)
    a = np.clip((values["kb3"] - lo) / (hi - lo), 0.0, 1.0)
    i3, ir = ridge_slots(model)
    w = np.array(w, dtype=float)
    w[i3], w[ir] = ridge.coordinates(float(a), float(np.clip(values["r"], 0.0, 1.0)), edge=EDGE)
    return w


def follow_valley(model, evaluate, noise2, ridge, w):
    """The ridge bent along the data's valley, and the start ``w`` (unbent ridge coordinates) in the bent ones.

    At the Chebyshev nodes t_n = (1 + cos(pi (2n + 1) / 2N)) / 2 (N = VALLEY_NODES) the other coordinates are
    moved (VALLEY_STEPS Levenberg-Marquardt steps from w, t held) to the minimum of
    |residual(phi(w))|^2 / noise2 + VALLEY_PRECISION |w - w_start|^2; the valley c(t) interpolates these points
    (Chebyshev series in 2t - 1). The pull is negligible where the data determine a coordinate and keeps c
    bounded where they do not. A node whose minimum lies more than VALLEY_OFF above the lowest node's (where the
    valley ends against a face, say, and LM wanders off to another branch: no posterior mass there) takes the
    point of the nearest node in the valley, so it does not bend the curve where the mass is. The start keeps
    its place off the valley, with |logit t| <= RIDGE_START. ``evaluate(p)`` gives the weighted residuals and
    their Jacobian at the physical vector p (NumPy: the fit's own program, :meth:`HostModel.at_physical
    <fabricfit.inverse.kernel.HostModel.at_physical>`), so the steps run on the host and compile nothing of the
    model (the jitted valley, a vmapped scan of the model's Jacobian, compiled ~50 s on a layer)."""
    _, ir = ridge_slots(model)
    w = np.asarray(w, dtype=float)
    free = np.ones(w.size)
    free[ir] = 0.0  # t is held at its node
    x = np.cos(np.pi * (2.0 * np.arange(VALLEY_NODES) + 1.0) / (2.0 * VALLEY_NODES))
    unbent = dataclasses.replace(ridge, bend=None)
    scale, pull = 1.0 / np.sqrt(noise2), np.sqrt(VALLEY_PRECISION)

    def stacked(u):  # the node's residuals and their Jacobian (NaN where u is not finite)
        if not np.all(np.isfinite(u)):
            return np.full(1, np.nan), None
        p, dp = (np.asarray(a) for a in coordinate_map(model, jnp.asarray(u), unbent))
        r, Jp = evaluate(p)
        J = np.concatenate([scale * Jp @ dp, pull * np.diag(free)])
        return np.concatenate([r * scale, pull * (u - w) * free]), J

    def descend(wt):  # -> the node's point and its objective
        u = w.copy()
        u[ir] = wt
        mu, (r, J) = 1e-3, stacked(u)
        for _ in range(VALLEY_STEPS):
            J = J * free
            H = J.T @ J
            with np.errstate(all="ignore"):
                try:
                    trial = u - np.linalg.solve(H + mu * np.diag(np.diag(H)) + np.diag(1.0 - free), J.T @ r) * free
                except np.linalg.LinAlgError:
                    trial = np.full_like(u, np.nan)
                rt, Jt = stacked(trial)
                better = bool(np.sum(rt**2) < np.sum(r**2))  # NaN: not better
            u, r, J, mu = (trial, rt, Jt, mu / 3.0) if better else (u, r, J, mu * 4.0)
        return u, float(np.sum(r**2))

    t = 0.5 * (1.0 + x)
    nodes = [descend(v) for v in np.log(t) - np.log1p(-t)]
    valley, level = np.stack([u for u, _ in nodes]), np.array([v for _, v in nodes])  # (nodes, k), (nodes,)
    lowest = np.min(level[np.isfinite(level)], initial=np.inf)
    inside = level <= lowest + VALLEY_OFF  # NaN: outside
    gap = np.where(inside[None, :], np.abs(x[:, None] - x[None, :]), np.inf)
    valley = valley[np.argmin(gap, axis=1)]  # each node's nearest node in the valley (itself when inside)
    bend = np.linalg.solve(chebyshev(x, VALLEY_NODES), valley * free)
    bent = dataclasses.replace(ridge, bend=jnp.asarray(bend))
    u = w - np.asarray(bent.shift(w[ir]))  # the shear's inverse at w
    u[ir] = np.clip(u[ir], -RIDGE_START, RIDGE_START)
    return bent, u


@jax.jit
def coordinate_map(model, w, ridge=None):
    """(p, dp/dw): :func:`physical_of` and its Jacobian (forward mode; the family and the layout only, no model)."""
    J, p = jax.jacfwd(lambda u: (physical_of(model, u, ridge),) * 2, has_aux=True)(w)
    return p, J
