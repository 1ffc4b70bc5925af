"""The result of posterior sampling: draws of every parameter, moment and entry of M, summaries, diagnostics.

Summaries per quantity: mean, standard deviation, median, central intervals (68 %, 95 %), highest-density
intervals (the shortest interval holding that fraction of the draws), R-hat (rank-normalised split R-hat)
and bulk and tail effective sample sizes (:mod:`fabricfit.inverse.convergence`). The report flags R-hat > 1.01, an
ESS below 400 and divergent transitions. A layer fit's discreteness systematic (:mod:`fabricfit.inverse.discreteness`,
carried by the fit the chains started from) is set against the posterior's standard deviations as the fit's
report sets it against its errors, by the same code: :meth:`Posterior.total_errors` and the report's section.
"""

from __future__ import annotations

import dataclasses
import json

import numpy as np

from ..fabric import FIELDS
from .convergence import diagnostics
from .curves import predicted
from .discreteness import report_lines, systematic_warning, total_errors
from .result import FitResult, finite_json

RHAT_MAX = 1.01
ESS_MIN = 400
M_NAMES = tuple(f"M[{i}][{j}]" for i in range(3) for j in range(3))


def hdi(x: np.ndarray, mass: float) -> list[float]:
    """The shortest interval holding ``mass`` of the draws x (flat)."""
    s = np.sort(np.asarray(x, dtype=float).reshape(-1))
    k = max(1, int(np.ceil(mass * s.size)))
    if k >= s.size:
        return [float(s[0]), float(s[-1])]
    widths = s[k - 1 :] - s[: s.size - k + 1]
    i = int(np.argmin(widths))
    return [float(s[i]), float(s[i + k - 1])]


def moment_names(names, values, moments) -> list[str]:
    """The summary's name of each of the eight moments: its own, or "kb1 (moment)" where a free parameter of that
    name has other draws (the rotated family's kb1 and kb3 are those of the fabric before its rotation)."""
    out = []
    for i, n in enumerate(FIELDS):
        clash = n in names and not np.allclose(values[..., list(names).index(n)], moments[..., i], rtol=0, atol=1e-12)
        out.append(f"{n} (moment)" if clash else n)
    return out


def summarise(X: np.ndarray, held=None) -> list[dict]:
    """Summaries of every quantity's draws X (quantities, chains, draws). ``held`` marks quantities the family
    holds fixed (a moment that never varies): R-hat 1 and the number of draws as ESS. For the others a
    diagnostic that cannot be computed (fewer than 4 draws a chain, a chain that never moved) is NaN."""
    Q, C, D = X.shape
    flat = X.reshape(Q, -1)
    held = np.zeros(Q, bool) if held is None else np.asarray(held, bool)
    diag = diagnostics(X) if D >= 4 else np.full((Q, 3), np.nan)
    diag = np.where(held[:, None], [1.0, C * D, C * D], np.where(np.isfinite(diag), diag, np.nan))
    q = np.quantile(flat, [0.025, 0.16, 0.5, 0.84, 0.975], axis=1)
    sd = flat.std(axis=1, ddof=1) if C * D > 1 else np.zeros(Q)
    return [
        dict(
            mean=float(flat[i].mean()),
            sd=float(sd[i]),
            median=float(q[2, i]),
            central68=[float(q[1, i]), float(q[3, i])],
            central95=[float(q[0, i]), float(q[4, i])],
            hdi68=hdi(flat[i], 0.6827),
            hdi95=hdi(flat[i], 0.9545),
            rhat=float(diag[i, 0]),
            ess_bulk=float(diag[i, 1]),
            ess_tail=float(diag[i, 2]),
        )
        for i in range(Q)
    ]


@dataclasses.dataclass
class Posterior:
    """NUTS draws of a family's free parameters, with the moments and M they give, a summary and diagnostics.

    Draws (chains, draws, ...) of the free parameters (``names``), the eight moments and M (row-major), with
    ``summary`` (quantity name -> :func:`summarise`), diagnostics, the fit the chains started from, the
    sampler's settings and ``warnings``. Built by :meth:`from_draws`, which writes the summary and the warnings.

    Attributes
    ----------
    family : str
        The family sampled.
    names : list of str
        The free parameters (family first, then nuisances), the last axis of ``values``.
    values : numpy.ndarray
        (chains, draws, len(names)).
    moments : numpy.ndarray
        (chains, draws, 8): k0 .. kb4 of each draw.
    stiffness : numpy.ndarray
        (chains, draws, 9): M of each draw, row-major.
    log_density : numpy.ndarray
        (chains, draws): the log posterior density of each draw.
    divergent : numpy.ndarray
        (chains, draws), bool: divergent transitions.
    integration_steps : numpy.ndarray
        (chains, draws): leapfrog steps of each transition.
    step_size : numpy.ndarray
        The adapted step size of each chain.
    fit : FitResult
        The fit the chains started from.
    settings : dict
        The sampler's settings.
    summary : dict
        Quantity name (parameters, moments, M entries) -> :func:`summarise` (mean, sd, R-hat, ESS, ...).
    warnings : list of str
        R-hat above its bound, a low effective sample size, divergent transitions, and the discreteness warning
        where a systematic of the fit exceeds its parameter's posterior sd.
    """

    family: str
    names: list
    values: np.ndarray
    moments: np.ndarray
    stiffness: np.ndarray
    log_density: np.ndarray
    divergent: np.ndarray
    integration_steps: np.ndarray
    step_size: np.ndarray
    fit: FitResult
    settings: dict
    summary: dict
    warnings: list

    @classmethod
    def from_draws(cls, **kw) -> "Posterior":
        qs = {n: kw["values"][..., i] for i, n in enumerate(kw["names"])}
        keys = moment_names(kw["names"], kw["values"], kw["moments"])
        qs |= {n: kw["moments"][..., i] for i, n in enumerate(keys) if n not in qs}
        qs |= {n: kw["stiffness"][..., i] for i, n in enumerate(M_NAMES)}
        X = np.stack([np.asarray(x, dtype=float) for x in qs.values()])
        held = [n not in kw["names"] and np.ptp(x) == 0 for n, x in zip(qs, X)]  # moments the family fixes
        summary = dict(zip(qs, summarise(X, held)))
        warnings = []
        bad = [n for n in kw["names"] if not summary[n]["rhat"] <= RHAT_MAX]  # NaN: not computable
        if bad:
            warnings.append(
                f"R-hat > {RHAT_MAX} (or not computable) for {', '.join(bad)}: the chains disagree or are too short; "
                "run more warmup and draws"
            )
        low = [n for n in kw["names"] if not min(summary[n]["ess_bulk"], summary[n]["ess_tail"]) >= ESS_MIN]
        if low:
            warnings.append(f"effective sample size < {ESS_MIN} for {', '.join(low)}: run more draws")
        n_div = int(np.sum(kw["divergent"]))
        if n_div:
            warnings.append(f"{n_div} divergent transitions: the posterior has regions NUTS cannot integrate")
        post = cls(**kw, summary=summary, warnings=warnings)
        view = post.discreteness_view()
        if systematic_warning(view, kind="posterior"):  # a systematic beyond its sd: name the test of the continuum
            from .continuum import best_words  # the study's ranking of second experiments at the sds (no compile)

            best = best_words(view) if len(view.datasets or []) <= 1 else ""
            post.warnings.append(systematic_warning(view, best, kind="posterior"))
        return post

    def discreteness_view(self) -> FitResult:
        """The fit the chains started from with each free parameter's posterior sd as its error: what the
        discreteness section, warning and ranking of second experiments read (:mod:`fabricfit.inverse.discreteness`)."""
        return dataclasses.replace(self.fit, errors={n: self.summary[n]["sd"] for n in self.names})

    def total_errors(self) -> dict:
        """Name -> sqrt(sd^2 + s^2) of every free parameter: the posterior sd and the discreteness systematic s of
        the fit's ``systematics`` combined (the sd alone where there is none), as :meth:`FitResult.total_errors`."""
        return total_errors({n: self.summary[n]["sd"] for n in self.names}, self.fit.systematics)

    def draws(self, name: str) -> np.ndarray:
        """Every draw of a parameter, a moment or an entry ``M[i][j]``, flat (chains x draws)."""
        if name not in self.summary:
            raise ValueError(f"no quantity {name!r}: choose from {', '.join(self.summary)}")
        if name in self.names:
            return self.values[..., self.names.index(name)].reshape(-1)
        keys = moment_names(self.names, self.values, self.moments)
        if name in keys:
            return self.moments[..., keys.index(name)].reshape(-1)
        return self.stiffness[..., M_NAMES.index(name)].reshape(-1)

    def predictive(self, x, depths=None, dataset: int = 0, n: int = 200, quantiles=(0.025, 0.16, 0.5, 0.84, 0.975)):
        """Posterior-predictive quantiles of the model sigma_yy of one dataset, shape (len(quantiles),
        len(depths), len(x)): :meth:`FitResult.predict` at ``n`` draws evenly spaced through the chains (the
        model without the data noise)."""
        flat = self.values.reshape(-1, len(self.names))
        mom = self.moments.reshape(-1, len(FIELDS))
        pick = np.linspace(0, flat.shape[0] - 1, min(n, flat.shape[0])).astype(int)
        curves = [  # by the grid program: compiled once, then cheaper per draw than the fit's point program
            predicted(
                dataclasses.replace(self.fit, values=dict(zip(self.names, flat[i].tolist())),
                                    moments=dict(zip(FIELDS, mom[i].tolist()))),
                x, depths, dataset, grid=True,
            )
            for i in pick
        ]  # fmt: skip
        return np.quantile(np.stack(curves), quantiles, axis=0)

    def report(self) -> str:
        """A text report in the style of :meth:`FitResult.report`."""
        s = self.settings
        ridge = s.get("ridge")
        along = f" (slope {ridge['lam']:.3g}, valley drift {ridge['valley_drift']:.2g} in logit s)" if ridge else ""
        chains = f", {s['chain_method']} chains" if "chain_method" in s else ""
        lines = [
            "[[Posterior]]",
            f"    family             = {self.family}",
            f"    sampler            = NUTS (blackjax), {s['chains']} chains x {s['draws']} draws after "
            f"{s['warmup']} warmup, seed {s['seed']}{chains}",
            f"    prior              = {s['prior']}{' + user log_prior' if s['user_log_prior'] else ''}",
            f"    coordinates        = {s.get('coordinates', 'box')}{along}",
        ]
        if s.get("phi_window"):
            lo, hi = s["phi_window"]
            lines.append(
                f"    phi                = in [{lo:.4g}, {hi:.4g}] (each draw's fabric as the values nearest the fit: "
                "phi + pi/2 with -kb1 is the same fabric)"
            )
        lines += [
            f"    divergences        = {int(np.sum(self.divergent))}",
            f"    step size          = {', '.join(f'{v:.3g}' for v in np.ravel(self.step_size))}",
            "[[Parameters]]  mean +/- sd   [68 % HDI]   [95 % HDI]   R-hat   ESS bulk/tail   (fit: value +/- error)",
        ]
        for n in self.names:
            q = self.summary[n]
            lines.append(
                f"    {n:<18} = {q['mean']:.5g} +/- {q['sd']:.2g}   [{q['hdi68'][0]:.4g}, {q['hdi68'][1]:.4g}]   "
                f"[{q['hdi95'][0]:.4g}, {q['hdi95'][1]:.4g}]   {q['rhat']:.3f}   "
                f"{q['ess_bulk']:.0f}/{q['ess_tail']:.0f}"
                f"   (fit: {self.fit.values[n]:.5g} +/- {self.fit.errors[n]:.2g})"
            )
        lines.append("[[Moments]]  mean +/- sd")
        keys = moment_names(self.names, self.values, self.moments)
        lines += [f"    {n:<18} = {self.summary[n]['mean']:.5g} +/- {self.summary[n]['sd']:.2g}" for n in keys]
        from .continuum import best_words  # the study's ranking of second experiments (no compile)

        lines += report_lines(self.discreteness_view(), best_words, kind="posterior")  # FitResult.report's, at the sds
        if self.warnings:
            lines.append("[[Warnings]]")
            lines += [f"    {w}" for w in self.warnings]
        return "\n".join(lines)

    def to_json(self) -> str:
        """Standard JSON: settings, summaries, warnings, the fit (:meth:`FitResult.to_json`'s, which
        :meth:`FitResult.from_json` reads), the parameter draws (chains x draws), and the fit's discreteness
        ``systematics`` with the ``total_errors`` (:meth:`total_errors`: sqrt(sd^2 + s^2))."""
        out = dict(
            family=self.family,
            names=self.names,
            settings=self.settings,
            summary=self.summary,
            warnings=self.warnings,
            divergences=int(np.sum(self.divergent)),
            draws={n: self.values[..., i].tolist() for i, n in enumerate(self.names)},
            fit=json.loads(self.fit.to_json()),
            systematics=self.fit.systematics,
            total_errors=self.total_errors(),
        )
        return json.dumps(finite_json(out), indent=1)

    def to_arviz(self):
        """An ArviZ ``InferenceData`` of the parameter and moment draws (``pip install arviz``)."""
        try:
            import arviz
        except ImportError:
            raise ImportError("Posterior.to_arviz needs arviz: pip install arviz") from None
        post = {n: self.values[..., i] for i, n in enumerate(self.names)}
        keys = moment_names(self.names, self.values, self.moments)
        post |= {n: self.moments[..., i] for i, n in enumerate(keys) if n not in post}
        stats = dict(diverging=self.divergent, lp=self.log_density, n_steps=self.integration_steps)
        return arviz.from_dict(posterior=post, sample_stats=stats)
