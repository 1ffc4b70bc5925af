"""Does one fabric describe every part of the data? Leave-one-out refits, the model-error signal.

A fit with G >= 2 groups of points — the depths of one dataset, or the datasets of a joint fit — is
refitted G times, group g left out (its weights set to zero: the same compiled solve, batched over g,
started at the full optimum). Under the model (Gaussian errors, a locally linear model) the shift of
the family parameters Delta_g = p_(-g) - p has covariance C_(-g) - C (nested least squares), so

    T_g = Delta_g^T (C_(-g) - C)^+ Delta_g  ~  chi^2 with k_g = rank(C_(-g) - C) degrees of freedom,

with upper-tail probability P_g. The data are flagged inconsistent when G min_g P_g < alpha
(Bonferroni; DEFAULT_ALPHA = 0.01, whose measured false-alarm rate is in the README), and the group
whose removal lowers chi^2 most beyond its share, (chi^2 - chi^2_(-g) - n_g)/sqrt(2 n_g), is named:
e.g. shallow depths where a packing of grains is not yet a continuum. Only the family parameters are
compared (a left-out group takes its own nuisances along).
"""

from __future__ import annotations

import jax
import numpy as np

from .joint import grids_of, is_joint, parts_of

DEFAULT_ALPHA = 0.01  # measured false-alarm rate at 0.05 was 7 % (the tests are not independent and slightly liberal)
RANK_TOL = 1e-9  # eigenvalues of C_(-g) - C below this fraction of the largest of C_(-g) are dropped


def wants_consistency(setting, model) -> bool:
    """Whether to run the leave-one-out check: ``setting`` True/False, or None (auto: when every scene is a
    half-plane, where the refits cost milliseconds; a layer's cost a batched layer solve: ask for them)."""
    if setting is None:
        return not any(m.scene.has_base for m in parts_of(model))
    return bool(setting)


def point_groups(model, grid) -> tuple[str, list[str], list[np.ndarray]]:
    """(kind, labels, point indices) of the groups a fit is checked over: the datasets of a joint fit,
    else the depths of its one dataset."""
    if is_joint(model):
        sizes = [int(np.asarray(g[2]).size) for g in grids_of(model, grid)]
        ends = np.cumsum(sizes)
        return "dataset", list(model.labels), [np.arange(e - n, e) for n, e in zip(sizes, ends)]
    depths, i_d = np.asarray(grid[0]), np.asarray(grid[2])
    return "depth", [f"{d:g}" for d in depths], [np.flatnonzero(i_d == k) for k in range(depths.size)]


def _covariance(J, chi2, has_err):
    JtJ = np.swapaxes(J, -1, -2) @ J
    cov = np.linalg.pinv(JtJ, rcond=1e-15, hermitian=True)
    if not has_err:
        n_used = np.sum(np.any(J != 0, axis=-1), axis=-1)
        dof = np.maximum(n_used - np.linalg.matrix_rank(JtJ, hermitian=True), 1)
        cov = cov * (chi2 / dof)[..., None, None]
    return cov


def leave_one_out(model, grid, target, weights, z, p, J, chi2, has_err, solver, solve, alpha=DEFAULT_ALPHA) -> dict:
    """The consistency of one fit (host arrays: target and weights (m,), its optimum z and p (n,), J (m, n),
    chi2): the G refits by ``solve`` (:func:`~fabricfit.inverse.batching.solve_in_passes`), T_g, P_g and
    the verdict, as the ``consistency`` field of a FitResult."""
    from scipy.stats import chi2 as chi2_dist  # scipy.stats takes 0.5 s to import: only when a check runs

    kind, labels, groups = point_groups(model, grid)
    G, nf = len(groups), len(model.free)
    w = np.repeat(np.asarray(weights)[None], G, axis=0)
    for g, idx in enumerate(groups):
        w[g, idx] = 0.0
    t = np.repeat(np.asarray(target)[None], G, axis=0)
    z0 = np.repeat(np.asarray(z)[None, None], G, axis=0)
    out = solve(model, jax.device_put(z0), grid, jax.device_put(t), jax.device_put(w), solver)
    C = _covariance(np.asarray(J), float(chi2), has_err)[:nf, :nf]
    C_loo = _covariance(out["J"][:, 0], out["chi2"][:, 0], has_err)[:, :nf, :nf]
    shift = out["p"][:, 0, :nf] - np.asarray(p)[None, :nf]
    stats, dofs, pvals, z_shift = [], [], [], []
    for g in range(G):
        D = C_loo[g] - C
        lam, V = np.linalg.eigh(0.5 * (D + D.T))
        top = max(float(np.max(np.diag(C_loo[g]))), np.finfo(float).tiny)
        keep = lam > RANK_TOL * top
        proj = V[:, keep].T @ shift[g]
        T = float(np.sum(proj**2 / lam[keep])) if np.any(keep) else 0.0
        k = int(np.sum(keep))
        stats.append(T)
        dofs.append(k)
        pvals.append(float(chi2_dist.sf(T, k)) if k else 1.0)
        sd = np.sqrt(np.clip(np.diag(D), 0, None))
        z_shift.append([float(s / e) if e > 0 else 0.0 for s, e in zip(shift[g], sd)])
    p_family = min(1.0, G * min(pvals))
    # which group disagrees: the one whose removal lowers chi^2 most beyond its own points' share
    # (a shift T_g is large for every group when one contaminates the full fit; the chi^2 drop is not)
    sizes = np.array([idx.size for idx in groups], dtype=float)
    unit = 1.0 if has_err else float(chi2) / max(sizes.sum() - np.asarray(J).shape[-1], 1.0)  # sigma^2 estimate
    excess = ((float(chi2) - out["chi2"][:, 0]) / unit - sizes) / np.sqrt(2 * sizes)
    worst = int(np.argmax(excess))
    return dict(
        groups=kind,
        labels=labels,
        statistic=stats,
        dof=dofs,
        p_values=pvals,
        p_bonferroni=p_family,
        alpha=alpha,
        consistent=bool(p_family >= alpha),
        worst=labels[worst],
        chi2_drop_excess=[float(v) for v in excess],
        shift_over_sigma=z_shift,
        converged=[bool(c) for c in out["converged"][:, 0]],
        parameters=list(model.free),
    )


def verdict(c: dict) -> str | None:
    """The warning a fit's report gives when its data are inconsistent (None when they are not)."""
    if not c or c["consistent"]:
        return None
    g = c["labels"].index(c["worst"])
    return (
        f"the data are not consistent with one fabric: leaving out {c['groups']} {c['worst']} moves the fabric "
        f"parameters by T = {c['statistic'][g]:.3g} (chi^2 with {c['dof'][g]} dof; Bonferroni p = "
        f"{c['p_bonferroni']:.2g} < {c['alpha']:g}); that {c['groups']} disagrees with the rest beyond its errors "
        "(e.g. depths where the packing is not yet a continuum, or a scene the model does not describe)"
    )
