"""What the data determine: covariance, delta-method moments and M, identifiability, boundary intervals.

At the optimum p* (physical parameters): J = d r / d p, Cov = (J^T J)^-1, times chi^2/dof when the
data carry no uncertainties; derived quantities (every moment, the entries of M) by the delta
method, Cov_g = G Cov G^T, G = d g / d p. Identifiability from the singular values of J with
unit-norm columns: a direction whose singular value is below ``identify_tol`` times the largest is
reported by name as not determined by the data; one below 1e-8 gets infinite errors.
"""

from __future__ import annotations

import math

import jax
import numpy as np

from ..fabric import FIELDS, admissibility_margin, stiffness
from .joint import parts_of

UNDETERMINED_TOL = 1e-8  # relative singular value below which a direction is not determined at all


class IdentifiabilityWarning(UserWarning):
    """The data do not determine some combination of the free parameters."""


class FitFailedWarning(UserWarning):
    """A fit found no answer (status ``"nonfinite"`` or ``"failed"``): its values are not estimates."""


FAILED = ("nonfinite", "failed")  # the statuses of a fit without an answer (fit_status)


def fabric_derivatives(model, p):
    """What the analysis needs of the fabric at physical vector p (no model evaluation): the moments and
    M with their Jacobians G = d moments / dp and GM = d M / dp, and the admissibility margin."""
    fab = lambda u: model.fabric(u).to_array()  # noqa: E731
    Mf = lambda u: stiffness(model.fabric(u)).reshape(-1)  # noqa: E731
    return dict(
        moments=fab(p),
        G=jax.jacfwd(fab)(p),
        M=Mf(p),
        GM=jax.jacfwd(Mf)(p),
        margin=admissibility_margin(model.fabric(p)),
    )


def undetermined(names, rel, vt, norms, identify_tol, scenes):
    """The directions of parameter space whose relative singular value is below ``identify_tol``, in words,
    with what would determine them (notebook 03: a half-plane's sigma_yy depends on M only through the
    directional compliance, whatever the force angle; a no-slip base separates kb3 from r, a frictionless
    one does not)."""
    scenes = scenes if isinstance(scenes, (list, tuple)) else (scenes,)
    advice = max(sc.undetermined_advice() for sc in scenes)[1]  # each scene's own words, the strongest
    out = []
    for s, v in zip(rel, vt):
        if s < identify_tol:
            kind = "not determined" if s < UNDETERMINED_TOL else "poorly determined"
            comb = v / norms
            comb = comb / np.max(np.abs(comb))
            terms = " ".join(f"{c:+.3g}·{names[i]}" for i, c in enumerate(comb) if abs(c) > 0.01)
            out.append(
                "these data fix only combinations of "
                f"{', '.join(names[i] for i, c in enumerate(comb) if abs(c) > 0.01)}: "
                f"the direction {terms} is {kind} (relative singular value {s:.1e}); {advice}"
            )
    return out


def analyse(model, d, has_err, P, identify_tol):
    """Covariance, correlations, delta-method moments and M, identifiability, boundary, for a batch:
    ``d`` holds the residual Jacobian ``J`` and ``chi2`` at the optima ``P`` (batch, k) with the
    :func:`fabric_derivatives` there, each with a leading dataset axis. The linear
    algebra runs once on the stacked arrays (numpy); one dict of FitResult fields per dataset."""
    J, chi2 = d["J"], np.asarray(d["chi2"], dtype=float)
    B, n, k = J.shape
    dof = n - k
    red = chi2 / dof if dof > 0 else np.full(B, np.nan)
    norms = np.linalg.norm(J, axis=1)
    norms = np.where(norms > 0, norms, 1.0)
    _, sv, vt = np.linalg.svd(J / norms[:, None, :], full_matrices=False)
    top = sv[:, :1]
    rel = np.divide(sv, top, out=sv.copy(), where=top > 0)
    cov = np.linalg.pinv(np.swapaxes(J, 1, 2) @ J, rcond=1e-15, hermitian=True)
    if not has_err:
        cov = cov * red[:, None, None]
    err = np.sqrt(np.clip(np.diagonal(cov, axis1=1, axis2=2), 0, None))
    with np.errstate(invalid="ignore", divide="ignore"):
        corr = np.nan_to_num(cov / (err[:, :, None] * err[:, None, :]))
    G, GM = d["G"], d["GM"]
    cov_k = G @ cov @ np.swapaxes(G, 1, 2)
    moment_err = np.sqrt(np.clip(np.diagonal(cov_k, axis1=1, axis2=2), 0, None))
    M_err = np.sqrt(np.clip(np.diagonal(GM @ cov @ np.swapaxes(GM, 1, 2), axis1=1, axis2=2), 0, None))
    # a quantity that changes along a direction the data do not determine at all (relative singular
    # value < 1e-8) has no finite error: the pseudo-inverse would silently drop that direction
    moment_err, M_err = moment_err.copy(), M_err.copy()
    for b in np.flatnonzero(np.any(rel < UNDETERMINED_TOL, axis=1)):
        for v in vt[b][rel[b] < UNDETERMINED_TOL]:
            comb = v / norms[b]
            comb = comb / np.max(np.abs(comb))
            err[b, np.abs(comb) > 1e-6] = np.inf
            for out_err, D in ((moment_err, G[b]), (M_err, GM[b])):
                out_err[b, np.abs(D @ comb) > 1e-6] = np.inf
    margin = np.asarray(d["margin"], dtype=float)
    names = model.names
    scenes = tuple(m.scene for m in parts_of(model))
    columns = {nm: P[:, i] for i, nm in enumerate(names)}
    lo_hi = [model.family.admissible_range(nm, columns, _fixed_values(model))[:2] for nm in names]
    lo = np.stack([np.broadcast_to(np.asarray(a, dtype=float), (B,)) for a, _ in lo_hi], axis=1)
    hi = np.stack([np.broadcast_to(np.asarray(b, dtype=float), (B,)) for _, b in lo_hi], axis=1)
    finite = np.isfinite(err)
    below, above = finite & (P - err < lo), finite & (P + err > hi)
    iv_lo, iv_hi = np.maximum(P - err, lo), np.minimum(P + err, hi)  # an undetermined one: the whole range
    poor = np.any(rel < identify_tol, axis=1)
    (
        P_l,
        err_l,
        cov_l,
        corr_l,
        mom_l,
        merr_l,
        covk_l,
        M_l,
        Merr_l,
        chi2_l,
        red_l,
        rel_l,
        margin_l,
        lo_l,
        hi_l,
        ivlo_l,
        ivhi_l,
    ) = (
        a.tolist()
        for a in (
            P,
            err,
            cov,
            corr,
            d["moments"],
            moment_err,
            cov_k,
            d["M"].reshape(B, 3, 3),
            M_err.reshape(B, 3, 3),
            chi2,
            red,
            rel,
            margin,
            lo,
            hi,
            iv_lo,
            iv_hi,
        )
    )
    out = []
    for b in range(B):
        values = dict(zip(names, P_l[b]))
        one_sided = []
        for i in np.flatnonzero(below[b] | above[b]):
            nm, v, e = names[i], P_l[b][i], err_l[b][i]
            one_sided.append(
                f"{nm}: the 1-sigma interval {v:.4g} +/- {e:.2g} reaches the admissible boundary "
                f"({lo_l[b][i] if below[b, i] else hi_l[b][i]:.4g}); the interval is cut there (one-sided); "
                f"fabricfit.profile(data, {nm!r}, ...) gives its profile-likelihood interval"
            )
        out.append(
            dict(
                values=values,
                errors=dict(zip(names, err_l[b])),
                covariance=cov_l[b],
                correlation=corr_l[b],
                moments=dict(zip(FIELDS, mom_l[b])),
                moment_errors=dict(zip(FIELDS, merr_l[b])),
                moment_covariance=covk_l[b],
                stiffness=M_l[b],
                stiffness_errors=Merr_l[b],
                chi2=chi2_l[b],
                dof=int(dof),
                reduced_chi2=red_l[b],
                singular_values=rel_l[b],
                undetermined=undetermined(names, rel[b], vt[b], norms[b], identify_tol, scenes) if poor[b] else [],
                at_boundary=margin_l[b] < 1e-6,
                admissibility_margin=margin_l[b],
                intervals={nm: [ivlo_l[b][i], ivhi_l[b][i]] for i, nm in enumerate(names)},
                warnings=one_sided,
            )
        )
    return out


def _fixed_values(model):
    return {k: np.asarray(v, dtype=float) for k, v in model.fixed.items()}


MISFIT_P = 1e-6  # a chi^2 whose upper-tail probability is below this (with measured errors) is a misfit


def chi2_tail(chi2: float, dof: int) -> float:
    """P(X >= chi2) for X ~ chi^2 with ``dof`` degrees of freedom (scipy's regularised upper incomplete gamma
    function Q(dof/2, chi2/2)); NaN without degrees of freedom, 0 for an infinite chi2."""
    if dof <= 0 or np.isnan(chi2):
        return float("nan")
    if not np.isfinite(chi2):
        return 0.0
    from scipy.special import gammaincc  # 0.25 s to import: only for a chi^2 that may be a misfit

    return float(gammaincc(0.5 * dof, 0.5 * chi2))


def may_be_misfit(chi2: float, dof: int) -> bool:
    """False when chi^2 is surely not a misfit (upper-tail p > 1e-4 by the Wilson-Hilferty approximation, accurate
    to a factor of a few there): the exact :func:`chi2_tail` (and its scipy import) is not needed."""
    if dof <= 0 or not np.isfinite(chi2):
        return True
    a = 2.0 / (9.0 * dof)
    z = ((chi2 / dof) ** (1.0 / 3.0) - (1.0 - a)) / math.sqrt(a)
    return 0.5 * math.erfc(z / math.sqrt(2.0)) < 1e-4


#: a scene field -> its words in a misfit's advice (:func:`scene_settings`), in the advice's order
SETTINGS = {
    "thickness": "thickness", "base": "base", "width": "width", "load_x": "load position", "angle": "force angle",
    "load_width": "load and sensor widths", "sensor_width": "load and sensor widths",
    "surface": "surface [the free surface's height above the depth origin: ~0.3 grain diameters for a top row "
               "bonded along it]",
}  # fmt: skip


def scene_settings(scenes=()) -> str:
    """The settings of ``scenes`` (a fit's scenes) a misfit's advice asks to check, in words: the :data:`SETTINGS`
    among their fields (a half-plane has no thickness or base; every kind has a ``surface``); all of them for
    none."""
    keys = {k for sc in scenes for k in sc.keys} if scenes else set(SETTINGS)
    return ", ".join(dict.fromkeys(w for k, w in SETTINGS.items() if k in keys))


def fit_status(result: str, chi2: float, dof: int, has_err: bool, starts_agree: bool,
               scenes=()) -> tuple[str, list[str]]:  # fmt: skip
    """(status, warnings) of a fit from its best start's solver result (a :class:`~fabricfit.inverse.solvers.
    RESULTS` name) and its diagnostics: ``"nonfinite"`` when no start reached finite residuals (the values are the
    start: no answer), ``"failed"`` when the starts disagree and chi^2 is far beyond the measured errors (no start
    found the data's minimum: the model, the scene or the data are wrong), else the solver's ``"converged"``,
    ``"max_steps"`` or ``"stalled"``; a chi^2 far beyond the measured errors (upper-tail p < MISFIT_P) is a
    warning in itself, naming the settings of the fit's ``scenes`` to check (:func:`scene_settings`)."""
    if not np.isfinite(chi2) or result == "nonfinite":
        return "nonfinite", [
            "the fit failed: no start gave finite residuals (chi^2 = inf): the values are the start point, not an "
            "answer; check the uncertainties (sigma_err far smaller than the data overflow chi^2) and the scene"
        ]
    out = []
    p = chi2_tail(chi2, dof) if has_err and may_be_misfit(chi2, dof) else float("nan")
    misfit = has_err and p < MISFIT_P
    if misfit:
        out.append(
            f"chi^2/dof = {chi2 / dof:.4g} over {dof} degrees of freedom (p ~ {p:.1g}): the model does not describe "
            f"these data within their errors; check the scene ({scene_settings(scenes)}), the sign "
            "convention (compression positive) and the uncertainties; the errors reported assume the model holds"
        )
    if misfit and not starts_agree:
        out.insert(
            0,
            "the fit failed: the starts found different minima and the best of them is far from the data (see the "
            "chi^2 below): no fabric of this family describes these data in this scene",
        )
        return "failed", out
    if result == "stalled":
        out.append("the solver stalled: no step lowered chi^2 further (a flat or non-smooth chi^2 near this point)")
    return result, out


def sign_warnings(layout, values: dict) -> list[str]:
    """Warnings for fitted force scales below zero (``values``: name -> value): the model is compression-positive,
    so data in a tension-positive convention fit a negative force."""
    out = []
    for e in layout.entries:
        n, v = e.name, values[e.name]
        if e.kind == "force_scale" and v < 0:
            out.append(
                f"{n} = {v:.6g} < 0: the data have the opposite sign to the model, whose stresses are "
                "compression-positive (a force pushing into the packing gives sigma_yy > 0); if your data are "
                "tension-positive, multiply them by -1"
            )
    return out


def scene_warnings(model, layout, values: dict) -> list[str]:
    """Each dataset's scene's own words on its fitted offset (:meth:`Scene.offset_note
    <fabricfit.scenes.Scene.offset_note>`: e.g. a load moved beyond a box's wall, which the box cannot tell from
    its mirror image); ``values``: name -> value."""
    from .joint import is_joint, parts_of

    out = []
    for i, part in enumerate(parts_of(model)):
        name = layout.dataset_names(model.labels[i] if is_joint(model) else None).get("offset")
        note = part.scene.offset_note(float(values[name])) if name in values else ""
        out += [f"{name}: {note}"] if note else []
    return out


def no_uncertainties(result: dict) -> dict:
    """The FitResult fields of :func:`analyse` with every uncertainty NaN: a fit that found no answer
    (:data:`FAILED`) has values but no error bars (its Jacobian describes a point that fits nothing; row 10 of
    issue 30: a window 1e6 wide gave kb1 +/- 1e-8 at chi^2/dof 576)."""
    nan = float("nan")
    out = dict(result)
    out["errors"] = {k: nan for k in result["errors"]}
    out["moment_errors"] = {k: nan for k in result["moment_errors"]}
    out["intervals"] = {k: [nan, nan] for k in result["intervals"]}
    for key in ("covariance", "correlation", "moment_covariance", "stiffness_errors"):
        out[key] = np.full(np.shape(result[key]), nan).tolist()
    out["warnings"] = [w for w in result["warnings"] if "1-sigma interval" not in w]
    return out
