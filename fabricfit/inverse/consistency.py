"""Does one fabric describe every part of the data? Leave-one-out refits, the model-error signal.

A fit with G >= 2 groups of points — the depths of one dataset, or the datasets of a joint fit — is
refitted G times, group g left out, each refit the Gauss-Newton least-squares problem linearised at the
full optimum (r + J delta, J = dr/dp there): host linear algebra on the fit's own r and J, no solve and
no compilation, so the check costs the same for a half-plane and a layer. With delta = -(J^T J)^+ J^T r
the linearised full fit and delta_(-g) the same without group g's rows, the shift of the family
parameters Delta_g = delta_(-g) - delta has, under the model (Gaussian errors, a locally linear model),
covariance C_(-g) - C (nested least squares), so

    T_g = Delta_g^T (C_(-g) - C)^+ Delta_g  ~  chi^2 with k_g = rank(C_(-g) - C) degrees of freedom,

with upper-tail probability P_g. The data are flagged inconsistent when G min_g P_g < alpha
(Bonferroni; DEFAULT_ALPHA = 0.01, whose measured false-alarm rate is in docs/joint-fits.md), and the group
whose removal lowers chi^2 most beyond its share, (chi^2 - chi^2_(-g) - n_g)/sqrt(2 n_g), is named:
e.g. shallow depths where a packing of grains is not yet a continuum. Only the family parameters are
compared (a left-out group takes its own nuisances along).
"""

from __future__ import annotations

import numpy as np

from .joint import is_joint, part_points

DEFAULT_ALPHA = 0.01  # measured false-alarm rate at 0.05 was 7 % (the tests are not independent and slightly liberal)
RANK_TOL = 1e-9  # eigenvalues of C_(-g) - C below this fraction of the largest of C_(-g) are dropped


def wants_consistency(setting, model) -> bool:
    """Whether to run the leave-one-out check: ``setting`` True/False, or None (the default: on, in every scene;
    its linearised refits cost host linear algebra on the fit's Jacobian)."""
    if setting is None:
        return True
    if not isinstance(setting, (bool, np.bool_)):
        raise ValueError(f"consistency must be True, False or None (each scene's default), got {setting!r}")
    return bool(setting)


def point_groups(model, points) -> tuple[str, list[str], list[np.ndarray]]:
    """(kind, labels, point indices) of the groups a fit is checked over: the datasets of a joint fit,
    else the depths of its one dataset."""
    if is_joint(model):
        sizes = [g.n_points for g in part_points(model, points)]
        ends = np.cumsum(sizes)
        return "dataset", list(model.labels), [np.arange(e - n, e) for n, e in zip(sizes, ends)]
    depths, i_d = np.asarray(points.depths), np.asarray(points.i_depth)
    return "depth", distinct_labels(depths), [np.flatnonzero(i_d == k) for k in range(depths.size)]


def distinct_labels(values) -> list[str]:
    """The values as short labels that tell them apart: ``%g`` (1, 2.5), with more digits only where two
    values would share a label (depths 1 and 1.0000001 are "1" and "1.0000001")."""
    values = [float(v) for v in values]
    for digits in range(6, 18):
        labels = [f"{v:.{digits}g}" for v in values]
        if len(set(labels)) == len(labels):
            return labels
    return [repr(v) for v in values]


def nested_covariances(J, groups, chi2, has_err):
    """(C, C_(-g) for every g): the covariance of the full fit and of the fit without group g, both linearised
    at the full optimum (J^T J and J^T J - J_g^T J_g), so C_(-g) - C is positive semi-definite as nested least
    squares make it. Refit Jacobians, taken where each refit stopped, mixed the model's curvature into the
    difference: with 40 depths a clean dataset's one-depth difference was 5x too small along one direction
    (T = 39, p = 4e-9). Without uncertainties both are scaled by the full fit's chi^2 / dof."""
    JtJ = J.T @ J
    scale = 1.0
    if not has_err:
        dof = max(J.shape[0] - np.linalg.matrix_rank(JtJ, hermitian=True), 1)
        scale = chi2 / dof
    pinv = lambda A: np.linalg.pinv(A, rcond=1e-15, hermitian=True) * scale  # noqa: E731
    return pinv(JtJ), np.stack([pinv(JtJ - J[idx].T @ J[idx]) for idx in groups])


def linearised_refits(J, r, groups) -> tuple[np.ndarray, np.ndarray]:
    """(Delta (G, n), chi2 drop (G,)): per group g, the linearised refit without g's rows minus the linearised
    full fit, delta_(-g) - delta with delta = -(J^T J)^+ J^T r (zero at an interior optimum, where J^T r = 0), and
    chi^2 - chi^2_(-g) between the two linearised fits, sum_i (r + J delta)_i^2 - sum_(i not in g) (r + J
    delta_(-g))_i^2 (the refits' drop; at an optimum on the admissible boundary the common outward step delta
    cancels from both). Host arrays: J (m, n), r (m,), groups a list of row indices."""
    pinv = lambda A: np.linalg.pinv(A, rcond=1e-15, hermitian=True)  # noqa: E731
    JtJ, Jtr = J.T @ J, J.T @ r
    delta = -pinv(JtJ) @ Jtr
    chi2_full = float(np.sum((r + J @ delta) ** 2))
    shifts, drops = [], []
    for idx in groups:
        keep = np.ones(r.size, dtype=bool)
        keep[idx] = False
        d_g = -pinv(JtJ - J[idx].T @ J[idx]) @ (Jtr - J[idx].T @ r[idx])
        shifts.append(d_g - delta)
        drops.append(chi2_full - float(np.sum((r[keep] + J[keep] @ d_g) ** 2)))
    return np.stack(shifts), np.asarray(drops)


def leave_one_out(model, points, J, r, chi2, has_err, alpha=DEFAULT_ALPHA) -> dict:
    """The consistency of one fit (host arrays: its weighted residuals r (m,) and their Jacobian J (m, n) in
    the physical parameters at the optimum, chi2): the G linearised refits (:func:`linearised_refits`), T_g,
    P_g and the verdict, as the ``consistency`` field of a FitResult."""
    from .analysis import chi2_tail  # scipy.special's Q(k/2, T/2), not scipy.stats (1 s to import)

    kind, labels, groups = point_groups(model, points)
    G, nf = len(groups), len(model.free)
    J, r = np.asarray(J, dtype=float), np.asarray(r, dtype=float)
    shift, drop = linearised_refits(J, r, groups)
    C, C_loo = nested_covariances(np.asarray(J), groups, float(chi2), has_err)
    C, C_loo = C[:nf, :nf], C_loo[:, :nf, :nf]
    shift = shift[:, :nf]
    stats, dofs, pvals, z_shift = [], [], [], []
    for g in range(G):
        D = C_loo[g] - C
        lam, V = np.linalg.eigh(0.5 * (D + D.T))
        top = max(float(np.max(np.diag(C_loo[g]), initial=0.0)), np.finfo(float).tiny)  # nf = 0: nothing to compare
        keep = lam > RANK_TOL * top
        proj = V[:, keep].T @ shift[g]
        T = float(np.sum(proj**2 / lam[keep])) if np.any(keep) else 0.0
        k = int(np.sum(keep))
        stats.append(T)
        dofs.append(k)
        pvals.append(chi2_tail(T, k) if k else 1.0)
        sd = np.sqrt(np.clip(np.diag(D), 0, None))
        z_shift.append([float(s / e) if e > 0 else 0.0 for s, e in zip(shift[g], sd)])
    p_family = min(1.0, G * min(pvals))
    # which group disagrees: the one whose removal lowers chi^2 most beyond its own points' share
    # (a shift T_g is large for every group when one contaminates the full fit; the chi^2 drop is not)
    sizes = np.array([idx.size for idx in groups], dtype=float)
    unit = 1.0 if has_err else float(chi2) / max(sizes.sum() - np.asarray(J).shape[-1], 1.0)  # sigma^2 estimate
    excess = (drop / unit - sizes) / np.sqrt(2 * sizes)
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
        refits="linearised",
        parameters=list(model.free),
    )


def verdict(c: dict) -> str | None:
    """The warning a fit's report gives when its data are inconsistent (None when they are not). It names the
    group whose shift decided the test (the smallest p) and, when another one, the group that disagrees most
    with the rest (the largest chi^2 drop beyond its share), each with its own numbers."""
    if not c or c["consistent"]:
        return None
    kind, labels = c["groups"], c["labels"]
    k = int(np.argmin(c["p_values"]))
    w = labels.index(c["worst"])
    out = (
        f"the data are not consistent with one fabric: leaving out {kind} {labels[k]} moves the fabric parameters "
        f"by T = {c['statistic'][k]:.3g} (chi^2 with {c['dof'][k]} dof, p = {c['p_values'][k]:.2g}; Bonferroni "
        f"p = {c['p_bonferroni']:.2g} < {c['alpha']:g})"
    )
    if w == k:
        return out + (
            f"; that {kind} disagrees with the rest beyond its errors (e.g. depths where the packing is not yet a "
            "continuum, or a scene the model does not describe)"
        )
    return out + (
        f"; the {kind} that disagrees most with the rest is {labels[w]} (leaving it out lowers chi^2 by "
        f"{c['chi2_drop_excess'][w]:.3g} sd beyond its share; its own shift T = {c['statistic'][w]:.3g}, "
        f"p = {c['p_values'][w]:.2g}): look there first (e.g. depths where the packing is not yet a continuum, or "
        "a scene the model does not describe)"
    )
