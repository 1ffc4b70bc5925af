"""The next question without a compile: one program per scene kind, the fit's bookkeeping on the host.

A scene's sigma_yy depends on the fabric only through its eight moments m, so a fit's model and its Jacobian
follow from one program per scene kind (:func:`moment_response`) by the chain rule:

    sigma_i = s sigma_yy(m(p_f), scene, x_i - x0, y_i) + b_{d(i)}
    d sigma_i / d p_f = s (d sigma_yy / d m)(d m / d p_f),   d / d s = sigma_yy,   d / d x0 = s d sigma_yy / d x0,
    d / d b_d = [d(i) = d],

with d m / d p_f the family's own tiny Jacobian (:func:`family_map`, one small program per family and free set;
the fixed values traced). :func:`moment_response` takes the scene's leaves (thickness, width, force angle, sensor
widths: traced), the moments and the offset (traced) and the points padded to a bucket (:func:`padded`: points
and distinct depths rounded up to a power of two, at least :data:`POINT_BUCKET` and :data:`DEPTH_BUCKET`), so its
compile key is the scene kind (and which of its widths are set), the route and the resolution tier, the point,
depth and tangent buckets, and the offset mode; a layer's base is a traced index
(:class:`~fabricfit.scenes.BaseValue`). The scene says which program it is
(:meth:`~fabricfit.scenes.Scene.kernel_form`): a half-plane one for every family, angle and nuisance (the general
closed route, the widest tangent bucket, the offset a column of the same pass) and one for windowed data; what
depends on the moments alone (M, dM/dm, the margin) is :func:`moment_map`, one program for every family. The
traced program is kept on disk (:func:`~fabricfit.cache.traced_once`): a new process does not trace it again.
Levenberg-Marquardt then runs on the host (:func:`solve`, the same algorithm as
:class:`~fabricfit.inverse.solvers.LevenbergMarquardt`, its bookkeeping in float64 whatever the model's precision;
paths can part at rounding level near the optimum: a tie accepted or not): the family, which parameters are free, the
nuisances, a joint fit's datasets and the number of depths or points change NumPy arrays, not a program.
:func:`fit() <fabricfit.fit>` solves this way; :func:`fit_many() <fabricfit.fit_many>` keeps the vmapped,
compiled solve, whose throughput an ensemble needs.
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..cache import traced_once
from ..fabric import Fabric, stiffness
from ..fabric.admissible import admissibility_margin
from ..response import Points, component_of, stress_points
from .joint import is_joint, part_points, parts_of
from .model import family_starts
from .solvers import MAX_STEP, MU_MAX, RESULTS, TAU, LevenbergMarquardt

POINT_BUCKET = 256  # the fewest points one evaluation is padded to (then powers of two)
DEPTH_BUCKET = 8  # the fewest distinct depths one evaluation is padded to (then powers of two)


def bucket(n: int, smallest: int) -> int:
    """The bucket ``n`` is padded to: ``smallest``, or the next power of two above it."""
    return max(smallest, 1 << max(int(n) - 1, 0).bit_length())


def padded(points: Points, n_points: int = 0, n_depths: int = 0) -> Points:
    """The points (host arrays) padded to their buckets, or to those of ``n_points`` points at ``n_depths`` depths
    where larger (a fit's, for a curve drawn by its program): extra points repeat the first point, extra depths the
    deepest one (both evaluated and discarded), so any grid of a bucket reuses one compiled program."""
    depths, x, i_d = (np.asarray(a) for a in points)
    n, d = x.shape[0], depths.shape[0]
    nb, db = bucket(max(n, n_points), POINT_BUCKET), bucket(max(d, n_depths), DEPTH_BUCKET)
    depths = np.concatenate([depths, np.repeat(depths[-1:], db - d)])
    x = np.concatenate([x, np.repeat(x[:1], nb - n)])
    i_d = np.concatenate([i_d, np.repeat(i_d[:1], nb - n)])
    return Points(*(jax.device_put(a) for a in (depths, x, i_d)))


TANGENT_BUCKETS = (4, 8)  # the moment directions one evaluation differentiates along (a family's free parameters)


def tangent_bucket(nf: int) -> int:
    """The tangent bucket of ``nf`` free family parameters: the smallest of :data:`TANGENT_BUCKETS` that holds
    them (``nf`` itself above the largest)."""
    return next((b for b in TANGENT_BUCKETS if b >= nf), nf)


OFFSETS = ("none", "separate", "fused")  # how moment_response differentiates in the offset x0


@traced_once(static_argnames=("route", "offset", "component"))
def moment_response(scene, resolution, moments, x0, directions, points, route, offset="none", component="sigma_yy"):
    """sigma(m, scene, x_i - x0, y_i) (the measured ``component``, sigma_yy by default) at the (padded) points,
    its derivatives along ``directions`` T (8, q) in the moments, (d sigma / d m) T (N, q) (forward mode, q
    tangents: a family's dm/dp_f, zero columns to the bucket), and d sigma / d x0 (N,): zeros with
    ``offset="none"``, one more tangent in x0 alone with ``"separate"`` (a second forward pass: the moment tangents
    then carry none through the positions, which a layer's x-synthesis makes expensive), column q+1 of the same
    pass with ``"fused"`` (one program of about half the size, for a cheap response). One program per scene kind,
    route, resolution tier, point, depth and tangent bucket, offset mode and component."""
    if offset not in OFFSETS:
        raise ValueError(f"offset must be one of {OFFSETS}, got {offset!r}")
    q = directions.shape[1]
    x0 = jnp.asarray(x0, moments.dtype)

    def yy(u, x):
        sc, at = scene.offset(points, x)
        f = Fabric.from_array(moments + directions @ u[:q])
        return component_of(stress_points(f, sc, at, method=route, resolution=resolution), component)

    if offset == "fused":
        J, value = jax.jacfwd(lambda u: (yy(u, x0 + u[q]),) * 2, has_aux=True)(jnp.zeros(q + 1, moments.dtype))
        return value, J[:, :q], J[:, q]
    u0 = jnp.zeros(q, moments.dtype)
    J, value = jax.jacfwd(lambda u: (yy(u, x0),) * 2, has_aux=True)(u0)
    dx = jax.jvp(lambda x: yy(u0, x), (x0,), (jnp.ones_like(x0),))[1] if offset == "separate" else jnp.zeros_like(value)
    return value, J, dx


def _family_moments(family, free, fixed, pf):
    """The moments m(p_f) at physical free values and G = dm/dp_f."""

    def moments(u):
        return family.fabric({**fixed, **{n: u[i] for i, n in enumerate(free)}}).to_array()

    return moments(pf), jax.jacfwd(moments)(pf)


@functools.partial(jax.jit, static_argnames=("family", "free"))
def family_map(family, free, fixed, zf):
    """The family's part of the chain rule at unconstrained free values ``zf`` (nf,): the physical values p_f,
    dp_f/dz_f, the moments m(p_f) and G = dm/dp_f. The fixed values enter traced: another fixed value compiles
    nothing; what depends on the moments alone is :func:`moment_map`, one program for every family."""
    zfix = family.from_physical({**family.neutral, **fixed})

    def physical(u):
        z = {n: (u[free.index(n)] if n in free else zfix[n]) for n in family.params}
        out = family.to_physical(z, fixed)
        return jnp.stack([out[n] for n in free]) if free else jnp.zeros(0, u.dtype)

    pf = physical(zf)
    m, G = _family_moments(family, free, fixed, pf)
    return dict(p=pf, dp=jax.jacfwd(physical)(zf), moments=m, G=G)


@functools.partial(jax.jit, static_argnames=("family", "free"))
def family_moments(family, free, fixed, pf):
    """:func:`family_map` at physical free values ``pf`` (no bijection): the moments m(p_f) and G = dm/dp_f."""
    m, G = _family_moments(family, free, fixed, pf)
    return dict(moments=m, G=G)


def program_of(scene, route, resolution, component, nf, offset_fitted) -> tuple:
    """Which :func:`moment_response` evaluates ``scene`` in a fit of ``nf`` free family parameters whose route is
    ``route`` (:meth:`~fabricfit.scenes.Scene.route_for`), the offset fitted or not: (scene, resolution, route,
    offset mode, tangent bucket, component), its arguments beside the moments, offset, directions and points. The
    one rule of a fit's datasets (:class:`HostModel`) and of :meth:`FitResult.predict
    <fabricfit.FitResult.predict>`, which draws with the fit's own program."""
    scene, route, single = scene.kernel_form(route)
    offset = "fused" if single else "separate" if offset_fitted else "none"
    q = max(TANGENT_BUCKETS[-1], nf) if single else tangent_bucket(nf)
    return (scene, resolution, route, offset, q, component)


@jax.jit
def moment_map(moments):
    """What the analysis needs of the moments m (8,), whatever the family: M (flattened), dM/dm and the
    admissibility margin (:func:`~fabricfit.fabric.admissible.admissibility_margin`)."""
    Mf = lambda m: stiffness(Fabric.from_array(m)).reshape(-1)  # noqa: E731
    return dict(M=Mf(moments), dM=jax.jacfwd(Mf)(moments), margin=admissibility_margin(Fabric.from_array(moments)))


class HostModel:
    """A model (single or joint) as NumPy bookkeeping over :func:`moment_response`: per dataset its padded points,
    the columns its entries fill in the joint vector, and how each entry enters (family, force scale, offset,
    baseline); :meth:`evaluate` gives (p, r, J_p, J_z) at an unconstrained vector z."""

    def __init__(self, model, points, target, weights):
        self.model = model
        self.family, self.free, self.fixed = model.family, tuple(model.free), model.fixed
        self.nf = len(self.free)
        self.n = model.layout.size
        self.target, self.weights = np.asarray(target, float), np.asarray(weights, float)
        self.parts = []
        for i, (part, g) in enumerate(zip(parts_of(model), part_points(model, points))):
            index = np.arange(self.n, dtype=float)
            cols = model.part_vector(index, i) if is_joint(model) else index
            cols = np.rint(np.asarray(cols)).astype(int)
            entries = list(enumerate(part.layout.entries))  # how each of the dataset's entries enters
            fitted = any(e.kind == "offset" for _, e in entries)
            key = program_of(part.scene, part.route, part.resolution, part.component, self.nf, fitted)
            self.parts.append((key, part.n_depths, g.n_points, padded(g), np.asarray(g.i_depth), cols, entries))

    def family_at(self, zf):
        """The family's chain-rule factors at zf (:func:`family_map`) and the moments' (:func:`moment_map`):
        p, dp, moments, G = dm/dp_f, M, GM = dM/dp_f, margin, as host arrays."""
        out = family_map(self.family, self.free, self.fixed, np.asarray(zf, float))
        out = {k: np.asarray(v) for k, v in out.items()}
        mm = {k: np.asarray(v) for k, v in moment_map(out["moments"]).items()}
        return dict(out, M=mm["M"], GM=mm["dM"] @ out["G"], margin=mm["margin"])

    def evaluate(self, z):
        """(p, r, J_p, J_z, family dict) at unconstrained z: one :func:`moment_response` per dataset."""
        z = np.asarray(z, float)
        fam = self.family_at(z[: self.nf])
        p = np.concatenate([fam["p"], z[self.nf :]])
        r, Jp = self._residual(p, fam)
        Jz = Jp.copy()
        Jz[:, : self.nf] = Jp[:, : self.nf] @ fam["dp"]
        return p, r, Jp, Jz, fam

    def at_physical(self, p):
        """(r, J_p) at the physical vector p (the sampler's start maps its coordinates onto p:
        ``sampling.start_point``); the family's moments and G = dm/dp_f from :func:`family_moments`, the responses
        from the same programs."""
        p = np.asarray(p, float)
        fam = family_moments(self.family, self.free, self.fixed, p[: self.nf])
        return self._residual(p, {k: np.asarray(v) for k, v in fam.items()})

    def _residual(self, p, fam):
        """The weighted residuals and J_p at p, the family's moments and G given."""
        m = fam["moments"]
        preds, jacs = [], []
        for (scene, resolution, route, offset, q, component), n_depths, n, pts, i_depth, cols, entries in self.parts:
            pp = p[cols]
            s, x0, base = 1.0, 0.0, np.zeros(n_depths)
            for j, e in entries:
                if e.kind == "force_scale":
                    s = pp[j]
                elif e.kind == "offset":
                    x0 = pp[j]
                elif e.kind == "baseline":
                    base[e.depth] = pp[j]
            T = np.zeros((8, q))
            T[:, : self.nf] = fam["G"]
            yy, dy, dx = moment_response(scene, resolution, m, np.float64(x0), T, pts, route=route, offset=offset,
                                         component=component)  # fmt: skip
            yy, dy, dx = np.asarray(yy)[:n], np.asarray(dy)[:n], np.asarray(dx)[:n]
            J = np.zeros((n, self.n))
            J[:, : self.nf] = s * dy[:, : self.nf]
            for j, e in entries:
                if e.kind == "force_scale":
                    J[:, cols[j]] += yy
                elif e.kind == "offset":
                    J[:, cols[j]] += s * dx
                elif e.kind == "baseline":
                    J[:, cols[j]] += i_depth == e.depth
            preds.append(s * yy + base[i_depth])
            jacs.append(J)
        w = self.weights
        return (np.concatenate(preds) - self.target) * w, np.concatenate(jacs) * w[:, None]


JOIN = 1e-7  # a later start within this of an earlier start's optimum (relative, every signature entry) has joined it


def joined(fam, p, nf, reference) -> bool:
    """Whether an accepted point's signature (moments, nuisances) lies within ``JOIN`` (1 + |s|) of ``reference``,
    an earlier start's converged optimum: the start has entered that optimum's basin, where LM can only converge to
    it again (the fit's agreement test between starts is 1e-4, a thousand times coarser)."""
    if reference is None:
        return False
    sig = np.concatenate([fam["moments"], p[nf:]])
    return bool(np.all(np.abs(sig - reference) <= JOIN * (1 + np.abs(reference))))


def levenberg_marquardt(hm: HostModel, z0, solver: LevenbergMarquardt, reference=None):
    """:class:`~fabricfit.inverse.solvers.LevenbergMarquardt` for one start on the host (see its docstring:
    Nielsen's damping, the QR step capped at MAX_STEP in the family coordinates, the Cauchy tests in z
    and in p). With ``reference`` (an earlier start's converged signature), the start stops, converged, at the first
    accepted point that has :func:`joined` it: the tail of iterations that would polish the same optimum again (a
    third of a layer fit's evaluations) is skipped. Returns the final state's dict (z, p, r, Jp, chi, i, result,
    fam)."""
    n, nf = z0.shape[0], hm.nf
    eps, tiny = np.finfo(float).eps, np.finfo(float).tiny
    c = dict(z=np.asarray(z0, float), p=np.zeros(n), r=None, Jp=None, Jz=None, chi=np.inf, mu=1.0, nu=2.0,
             dz=np.zeros(n), i=0, done=False, result=int(RESULTS.max_steps), fam=None)  # fmt: skip

    def small(dz, z):
        return bool(np.all(np.abs(dz) <= solver.atol + solver.rtol * np.abs(z)))

    from scipy.linalg import solve_triangular  # here: scipy.linalg costs 0.1 s of `import fabricfit`

    def next_step(r, J, mu):
        A = np.concatenate([J, np.sqrt(mu) * np.eye(n)])
        b = np.concatenate([-r, np.zeros(n)])
        Q, R = np.linalg.qr(A)
        with np.errstate(all="ignore"):
            dz = solve_triangular(R, Q.T @ b, check_finite=False)
        big = np.max(np.abs(dz[:nf])) if nf else 0.0
        return dz * min(1.0, MAX_STEP / max(big, tiny)) if np.isfinite(big) else dz

    while not c["done"] and c["i"] < solver.max_steps:
        zt = c["z"] + c["dz"]
        with np.errstate(all="ignore"):
            pt, rt, Jpt, Jzt, fam = hm.evaluate(zt)
            chit = float(np.sum(rt * rt))
            first = not np.isfinite(c["chi"])
            if first:
                pred, rho = np.nan, np.nan
            else:
                jd = c["Jz"] @ c["dz"]
                pred = -(2 * np.sum(c["r"] * jd) + np.sum(jd * jd))
                rho = (c["chi"] - chit) / (pred if pred > 0 else np.inf)
            tie = abs(chit - c["chi"]) <= 16 * eps * c["chi"]
            accept = np.isfinite(chit) and bool(np.all(np.isfinite(Jzt))) and (first or chit < c["chi"] or tie)
            step_small = small(c["dz"], c["z"]) or small(pt - c["p"], c["p"])
            chi_before = c["chi"]
            if accept:
                c.update(z=zt, p=pt, r=rt, Jp=Jpt, Jz=Jzt, chi=chit, fam=fam)
                if joined(fam, pt, nf, reference):
                    c.update(i=c["i"] + 1, done=True, result=int(RESULTS.converged))
                    break
            shrink = max(1 / 3, 1 - (2 * rho - 1) ** 3) if (not first and rho > 0) else 1.0
            mu = c["mu"] * shrink if accept else c["mu"] * c["nu"]
            if first and c["Jz"] is not None:
                mu = max(TAU * float(np.max(np.sum(c["Jz"] ** 2, axis=0), initial=0.0)), tiny)
            nu = 2.0 if accept else 2.0 * c["nu"]
            failed = first and not accept
            if failed:  # the start has no finite residuals: nothing to step from
                c.update(mu=mu, nu=nu, i=c["i"] + 1, done=True, result=int(RESULTS.nonfinite))
                break
            dz = next_step(c["r"], c["Jz"], mu)
            g = c["Jz"].T @ c["r"]
            tiny_change = abs(chi_before - chit) <= solver.atol + solver.rtol * c["chi"]
            cauchy = accept and not first and step_small and tiny_change
            ok = np.isfinite(c["chi"]) and (cauchy or np.max(np.abs(g), initial=0.0) <= solver.atol
                                            or (accept and small(dz, c["z"])))  # fmt: skip
            stalled = not ok and not (mu < MU_MAX)
        result = RESULTS.converged if ok else RESULTS.stalled if stalled else RESULTS.max_steps
        c.update(mu=mu, nu=nu, dz=dz, i=c["i"] + 1, done=ok or stalled, result=int(result))
    if not c["done"]:
        c["result"] = int(RESULTS.max_steps)
    return c


def solve(model, z, points, target, weights, solver, n_starts=0) -> dict:
    """:func:`~fabricfit.inverse.batching.solve_batch` for one dataset (or one joint group) on the host: the same
    dict of arrays, leading axes (1, starts), from the rows of ``z`` (1, starts, n) or, with z None, the family's
    ``n_starts`` deterministic starts and the neutral nuisances."""
    hm = HostModel(model, points, np.asarray(target)[0], np.asarray(weights)[0])
    if z is None:
        zf = np.asarray(family_starts(model.family, tuple(model.free), model.fixed, n_starts))
        nuis = np.asarray(model.neutral_vector())[len(model.free) :]
        z = np.concatenate([zf, np.broadcast_to(nuis, (zf.shape[0], nuis.size))], axis=1)[None]
    z = np.asarray(z, float)
    rows, reference, best = [], None, np.inf
    for z0 in z[0]:
        c = levenberg_marquardt(hm, z0, solver, reference)
        if c["fam"] is None:  # not one finite evaluation: the start's own values
            p, r, Jp, fam = _nan_state(hm, z0)
        else:
            p, r, Jp, fam = c["p"], c["r"], c["Jp"], c["fam"]
        nuis = p[hm.nf :]
        G = np.zeros((8, hm.n))
        G[:, : hm.nf] = fam["G"]
        GM = np.zeros((fam["M"].size, hm.n))
        GM[:, : hm.nf] = fam["GM"]
        rows.append(dict(
            z=c["z"], p=p, converged=c["result"] == int(RESULTS.converged), result=c["result"], steps=c["i"],
            chi2=c["chi"], J=Jp, r=r,
            signature=np.concatenate([fam["moments"], nuis]), moments=fam["moments"], G=G, M=fam["M"], GM=GM,
            margin=fam["margin"],
        ))  # fmt: skip
        if rows[-1]["converged"] and c["chi"] < best:  # the best converged optimum so far: later starts may join it
            reference, best = rows[-1]["signature"], c["chi"]
    return {k: np.stack([np.asarray(row[k]) for row in rows])[None] for k in rows[0]}


def _nan_state(hm: HostModel, z0):
    """(p, r, J_p, family dict) of a start at which the model is not finite: zero residuals and Jacobian (the
    compiled solver's initial state; the fit is ``nonfinite`` and carries no uncertainties)."""
    fam = hm.family_at(z0[: hm.nf])
    p = np.concatenate([fam["p"], z0[hm.nf :]])
    m = hm.target.size
    return p, np.zeros(m), np.zeros((m, hm.n)), fam


def solvable(model, solver, n_datasets: int) -> bool:
    """Whether :func:`solve` serves this solve: one dataset (or joint group) with the default Levenberg-Marquardt
    (the other solvers and ensembles keep the compiled, vmapped solve)."""
    return n_datasets == 1 and type(solver) is LevenbergMarquardt
