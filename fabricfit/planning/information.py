"""The Fisher information of an experiment and its D-optimal depths.

For a model (scene, family, nuisances) at the prior theta0 and profiles at depths y_1..y_n with sensors x,

    F = F0 + sum_j F_j(y_j),   F_j = J_j^T W_j J_j,   J_j = d sigma_model(x, y_j; theta) / d theta at theta0,

W_j = diag(sigma_err^-2) with sigma_err = sqrt((rel sigma)^2 + floor^2), F0 the information already in hand.
The criterion is log det of the Schur complement F_S|N = F_SS - F_SN F_NN^-1 F_NS of the chosen parameters S
(the inverse of the S block of F^-1). Depths are searched in two stages: a coordinate exchange over a table
of F_j on a grid of depths (Fedorov's exchange; host arithmetic on k x k matrices), then a gradient ascent
through the model from the best exchange design (Adam in the coordinates of :func:`depth_coordinates`, with
the exact slopes dF_j/dy_j by one forward-mode tangent).
"""

from __future__ import annotations

import functools

import jax
import jax.numpy as jnp
import numpy as np

from ..inverse.result import FitResult
from ..response import Points

TABLE_SIZE = 48  # depths in the exchange table (about; the evenly spaced design is always on it)


def weighted_jacobian(model, p0, x, depths, noise, own=()):
    """J_j / sigma_err (n, m, k): the weighted Jacobian of the profile at every depth y_j at the prior p0. With
    ``own`` (the indices of the per-depth nuisances, the baselines, in place order) every depth's own nuisance is
    put in slot ``own[0]``: a table of candidate depths, whose entries :func:`slotted` moves to the place each
    depth takes in a design (the model has one such nuisance per place, not per table depth)."""
    n, m = depths.shape[0], x.shape[0]
    at = Points(depths, jnp.tile(x, n), jnp.repeat(jnp.arange(n), m))  # every sensor at every depth
    f = lambda p: (model.predict(p, at),) * 2  # noqa: E731
    J, sigma = jax.jacfwd(f, has_aux=True)(p0)
    weight = 1.0 / jnp.sqrt((noise[0] * sigma) ** 2 + noise[1] ** 2)
    Jw = J * weight[:, None]
    if own:  # d model / d (the depth's own baseline) = 1 at its points
        Jw = Jw.at[:, jnp.asarray(own)].set(0.0).at[:, own[0]].set(weight)
    return Jw.reshape(n, m, -1)


def depth_information(model, p0, x, depths, noise):
    """(F_j, dF_j/dy_j) for every depth j: the information of the profile at y_j and its derivative in y_j.
    A profile depends only on its own depth, so one forward-mode tangent (all depths at once) gives every slope."""
    Jw, dJw = jax.jvp(lambda y: weighted_jacobian(model, p0, x, y, noise), (depths,), (jnp.ones_like(depths),))
    dF = jnp.einsum("jmk,jml->jkl", dJw, Jw)
    return jnp.einsum("jmk,jml->jkl", Jw, Jw), dF + jnp.swapaxes(dF, 1, 2)


def log_det_information(F, sel):
    """log det F_S|N = log det F - log det F_NN, both by Cholesky after scaling F to unit diagonal (NaN where
    F is singular). ``sel``: the indices S, a tuple."""
    d = jnp.sqrt(jnp.diag(F))
    Fn = F / (d[:, None] * d[None, :])
    rest = jnp.asarray([i for i in range(F.shape[0]) if i not in sel], dtype=int)
    logdet = lambda A: 2.0 * jnp.sum(jnp.log(jnp.diag(jnp.linalg.cholesky(A))))  # noqa: E731
    out = logdet(Fn) + 2.0 * jnp.sum(jnp.log(d[jnp.asarray(sel)]))
    return out - logdet(Fn[jnp.ix_(rest, rest)]) if rest.size else out


SINGULAR = 1e-12  # a scaled information whose smallest eigenvalue is below this fraction of its largest


def log_det_numpy(F, sel) -> np.ndarray:
    """:func:`log_det_information` for a stack of matrices (..., k, k) on the host: -inf where F (scaled to
    unit diagonal) or its nuisance block is singular (smallest eigenvalue < SINGULAR x the largest)."""
    rest = [i for i in range(F.shape[-1]) if i not in sel]
    d = np.sqrt(np.clip(np.diagonal(F, axis1=-2, axis2=-1), 1e-300, None))
    Fn = F / (d[..., :, None] * d[..., None, :])

    def logdet(A):
        lam = np.linalg.eigvalsh(A)
        ok = lam[..., 0] > SINGULAR * lam[..., -1]
        return np.where(ok, np.sum(np.log(np.clip(lam, 1e-300, None)), axis=-1), -np.inf), ok

    full, ok = logdet(Fn)
    out = full + 2.0 * np.sum(np.log(d[..., list(sel)]), axis=-1)
    if rest:
        sub, ok_sub = logdet(Fn[..., rest, :][..., :, rest])
        ok = ok & ok_sub
        out = out - np.where(ok_sub, sub, 0.0)
    return np.where(ok & np.isfinite(out), out, -np.inf)


def depth_coordinates(u, lo, hi, spacing):
    """Ordered depths lo <= y_1 < ... < y_n <= hi with gaps >= spacing, from unconstrained u (n + 1 entries):
    y_i = lo + (i - 1) spacing + L sum_{j <= i} w_j, w = softmax(u) (the last slot is the slack below hi),
    L = hi - lo - (n - 1) spacing."""
    n = u.shape[-1] - 1
    L = hi - lo - (n - 1) * spacing
    return lo + spacing * jnp.arange(n) + L * jnp.cumsum(jax.nn.softmax(u, axis=-1), axis=-1)[..., :n]


def coordinates_of(depths, lo, hi, spacing, floor=1e-3) -> np.ndarray:
    """Inverse of :func:`depth_coordinates` (each slot at least ``floor`` of the free length, so a depth on a
    bound or two depths at the least spacing start just inside)."""
    n = depths.size
    L = hi - lo - (n - 1) * spacing
    gaps = np.diff(np.concatenate([[lo], depths, [hi]])) - np.r_[0.0, np.full(n - 1, spacing), 0.0]
    w = np.maximum(gaps / L, floor) if L > 0 else np.ones(n + 1)
    return np.log(w / w.sum())


def table_grid(lo, hi, n) -> tuple[np.ndarray, np.ndarray]:
    """(grid, naive): depths of the exchange table from lo to hi and the indices on it of n evenly spaced depths."""
    if n == 1:  # an odd table: the midpoint (the one "evenly spaced" depth) is on it
        return np.linspace(lo, hi, TABLE_SIZE + 1), np.array([TABLE_SIZE // 2])
    q = -(-(TABLE_SIZE - 1) // (n - 1))
    return np.linspace(lo, hi, q * (n - 1) + 1), np.arange(n) * q


@functools.partial(jax.jit, static_argnames="own")
def information_table(models, p0, X, Y, noise, own=()):
    """F_j at every depth of Y (candidates, depths) for every candidate of a group (models stacked), a depth's own
    nuisance (a baseline) in slot ``own[0]`` (:func:`slotted`)."""
    Jw = jax.vmap(lambda m, x, y: weighted_jacobian(m, p0, x, y, noise, own))(models, X, Y)
    return jnp.einsum("cjmk,cjml->cjkl", Jw, Jw)


def slotted(table, own) -> list[np.ndarray] | None:
    """Per place i of a design, the table (G, k, k) with each depth's own nuisance moved from slot own[0] to own[i]:
    ``own`` lists, per place, the parameter index of that place's own nuisance (the baselines; empty: none, and
    every place sees the table as it is). A design's information is F0 + sum_i slotted(table)[i][idx_i]."""
    if not own:
        return None
    out = []
    for i in range(len(own)):
        perm = np.arange(table.shape[-1])
        perm[own[0]], perm[own[i]] = own[i], own[0]
        out.append(table[:, perm][:, :, perm])
    return out


def information_of(table, idx, F0, own=()) -> np.ndarray:
    """F0 + the information of the table's depths ``idx`` (in design order: place i's own nuisance in slot i)."""
    tables = slotted(table, own)
    return F0 + (table[list(idx)].sum(0) if tables is None else sum(tables[i][j] for i, j in enumerate(idx)))


def exchange(table, grid, n, spacing, sel, F0, starts, own=()) -> tuple[np.ndarray, float]:
    """Coordinate exchange on the table (G, k, k): from each start (indices), replace one depth at a time by
    the best grid depth at least ``spacing`` from the others, until no replacement raises the criterion.
    ``own``: per place, its own nuisance's index (:func:`slotted`). Returns the best indices (sorted) and their
    criterion."""
    tables = slotted(table, own) or [table] * n
    ordered = any(i in own for i in sel)  # a chosen baseline belongs to a place in depth order: score sorted designs

    def moves(idx, j):  # the criterion of every grid depth in place j, the others kept
        if ordered:
            others = idx[:j] + idx[j + 1 :]
            designs = [sorted(others + [c]) for c in range(table.shape[0])]  # the tables slotted once, above
            return np.array([log_det_numpy(F0 + sum(tables[i][c] for i, c in enumerate(d)), sel) for d in designs])
        rest = F0 + sum(tables[i][c] for i, c in enumerate(idx) if i != j)
        return log_det_numpy(rest + tables[j], sel)

    best, best_v = None, -np.inf
    for idx in starts:
        idx = sorted(idx) if ordered else list(idx)
        value = float(log_det_numpy(information_of(table, idx, F0, own), sel))
        for _ in range(50):
            moved = False
            for j in range(n):
                others = idx[:j] + idx[j + 1 :]
                ok = np.all(np.abs(grid[:, None] - grid[others][None, :]) >= spacing - 1e-9, axis=1)
                vals = np.where(ok, moves(idx, j), -np.inf)
                c = int(np.argmax(vals))
                if vals[c] > value + 1e-10:
                    idx[j], value, moved = c, float(vals[c]), True
                    idx = sorted(idx) if ordered else idx
            if not moved:
                break
        if value > best_v:  # sorted: the places (their own nuisances) in depth order; an unchosen baseline's place
            best, best_v = sorted(idx), value  # does not change the criterion, a chosen one's was scored sorted
    return np.asarray(best if best is not None else starts[0]), best_v


def exchange_starts(grid, naive, spacing, count, rng) -> list:
    """The evenly spaced design's indices, then ``count - 1`` random ones that keep the spacing."""
    out = [list(naive)]
    for _ in range(50 * count):
        if len(out) >= count:
            break
        idx = sorted(rng.choice(grid.size, naive.size, replace=False).tolist())
        if naive.size < 2 or np.min(np.diff(grid[idx])) >= spacing - 1e-9:
            out.append(idx)
    return out


@functools.partial(jax.jit, static_argnames=("sel", "learning_rate"))
def ascend(models, p0, X, lo, hi, spacing, noise, F0, u0, steps, *, sel, learning_rate):
    """Adam ascent of the criterion over the depth coordinates, ``steps`` (traced: not a compile key) from u0
    (candidates, n + 1), the step size decaying from ``learning_rate`` to 0, every candidate of a group at
    once. Returns the depths of the best coordinates seen, their criterion and their information F."""
    decay = lambda t: learning_rate * 0.5 * (1.0 + jnp.cos(jnp.pi * jnp.minimum(t / steps, 1.0)))  # noqa: E731
    import optax  # here: optax costs 0.2 s of `import fabricfit`

    opt = optax.adam(decay)  # cosine decay to 0 over the steps: the last ones settle on the optimum

    def one(model, x, a, b, u):
        def value_and_slope(v):  # by the chain rule: d logdet / dF (k x k), dF_j / dy_j, dy / dv
            y, back = jax.vjp(lambda w: depth_coordinates(w, a, b, spacing), v)
            Fj, dFj = depth_information(model, p0, x, y, noise)
            F = jnp.sum(Fj, axis=0) + F0
            val, gF = jax.value_and_grad(log_det_information)(F, sel)
            return val, back(jnp.einsum("kl,jkl->j", gF, dFj))[0], F

        def step(_, carry):
            v, state, best_v, best, best_F = carry
            val, g, F = value_and_slope(v)
            better = jnp.isfinite(val) & (val > best)
            best_v, best, best_F = (jnp.where(better, new, old) for new, old in ((v, best_v), (val, best), (F, best_F)))
            upd, state = opt.update(-jnp.where(jnp.isfinite(g), g, 0.0), state)
            return optax.apply_updates(v, upd), state, best_v, best, best_F

        k = p0.shape[0]
        init = (u, opt.init(u), u, -jnp.inf, jnp.zeros((k, k)))
        _, _, best_v, best, best_F = jax.lax.fori_loop(0, steps + 1, step, init)  # the model appears once
        return depth_coordinates(best_v, a, b, spacing), best, best_F

    return jax.vmap(one)(models, X, lo, hi, u0)


def given_information(given, model, k) -> np.ndarray:
    """The family-parameter information of a fit already made, as a (k, k) block in this model's vector (zero
    for the nuisances, which belong to the new experiment): the inverse of the given fit's family covariance
    (its own nuisances marginalised), restricted to this design's free parameters (those it fixes are known)."""
    F0 = np.zeros((k, k))
    if given is None:
        return F0
    if not isinstance(given, FitResult):
        raise ValueError(f"given must be a FitResult, got {type(given).__name__}")
    if given.family != model.family.name:
        raise ValueError(f"given: a fit of the {given.family} family; the design is of {model.family.name}")
    fam_idx = [i for i, n in enumerate(given.names) if n in model.family.params]
    fam_names = [given.names[i] for i in fam_idx]
    missing = [n for n in model.free if n not in fam_names]
    if missing:
        raise ValueError(f"given: that fit held {', '.join(missing)} fixed; the design needs its information")
    C = np.asarray(given.covariance, dtype=float)[np.ix_(fam_idx, fam_idx)]
    if not np.all(np.isfinite(C)):
        raise ValueError("given: that fit's covariance is not finite (an undetermined direction); fix a parameter")
    info = np.linalg.pinv(C, rcond=1e-12, hermitian=True)
    idx = [fam_names.index(n) for n in model.free]
    nf = len(model.free)
    F0[:nf, :nf] = info[np.ix_(idx, idx)]
    return F0
