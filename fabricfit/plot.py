"""Plotting (matplotlib) at the edge of the package: nothing in the physics imports this module."""

from __future__ import annotations

import numpy as np

from .fabric import FIELDS, Fabric, orthotropic_rho2_range
from .response import fullplane_polar
from .scenes import scene_from_dict

#: The fabrics of the paper's Fig. 1 (incompressible grains, k = 2 kb, kb0 = 1): label -> (kb1, kb3).
FIGURE1_FABRICS = {
    "kb1 = -1/5, kb3 = -1/5 (top bold)": (-0.2, -0.2),
    "kb1 = 0, kb3 = -1/5 (middle bold)": (0.0, -0.2),
    "kb1 = 1/5, kb3 = -1/5 (bottom bold)": (0.2, -0.2),
    "kb1 = -7/10, kb3 = 0 (dotted)": (-0.7, 0.0),
    "isotropic (thin)": (0.0, 0.0),
}
_STYLES = ["-", "--", "-.", ":", "-"]
_COLORS = ["C0", "C1", "C3", "k", "0.5"]
_WIDTHS = [2.4, 2.4, 2.4, 1.8, 0.9]

#: axis labels of the measured stress components (fabricfit.response.COMPONENTS)
LABELS = {"sigma_yy": r"$\sigma_{yy}$", "sigma_xx": r"$\sigma_{xx}$", "sigma_xy": r"$\sigma_{xy}$",
          "pressure": r"$(\sigma_{xx}+\sigma_{yy})/2$"}  # fmt: skip


def figure1(n_theta: int = 721):
    """The paper's Fig. 1 in the infinite plane: (a) r sigma_rr(theta) for the five fabrics,
    (b) r omega(theta) for kb1 = 1/5, kb3 = -1/5. Returns the matplotlib Figure."""
    import matplotlib.pyplot as plt

    theta = np.linspace(-np.pi / 2, np.pi / 2, n_theta)
    fig, (ax_a, ax_b) = plt.subplots(1, 2, figsize=(11, 4.2))
    for (label, (kb1, kb3)), ls, lw, col in zip(FIGURE1_FABRICS.items(), _STYLES, _WIDTHS, _COLORS):
        r = fullplane_polar(Fabric.incompressible(kb1=kb1, kb3=kb3), theta)
        ax_a.plot(np.degrees(theta), np.asarray(r.sigma_rr), ls=ls, lw=lw, color=col, label=label)
    ax_a.set_xlabel(r"$\theta$ from the force direction (deg)")
    ax_a.set_ylabel(r"$r\,\sigma_{rr}/P$ (compression > 0)")
    ax_a.set_title("(a) radial stress")
    ax_a.set_ylim(0, 0.5)
    ax_a.legend(fontsize=7, loc="upper right", frameon=False)
    theta_b = np.linspace(-np.pi, np.pi, 2 * n_theta - 1)
    rb = fullplane_polar(Fabric.incompressible(kb1=0.2, kb3=-0.2), theta_b)
    ax_b.plot(np.degrees(theta_b), np.asarray(rb.omega), "k", lw=1.8)
    ax_b.axhline(0.0, color="0.7", lw=0.6)
    ax_b.set_xlabel(r"$\theta$ from the force direction (deg)")
    ax_b.set_ylabel(r"$r\,\omega$ (P = 1)")
    ax_b.set_title(r"(b) reorientation, $\bar\kappa_1 = 1/5$, $\bar\kappa_3 = -1/5$")
    fig.suptitle(
        "Fig. 1 of da Silveira, Vidalenc & Gay, infinite plane (point force f = P e_y inside the packing)", fontsize=10
    )
    fig.tight_layout()
    return fig


def _scene_text(scene: dict) -> str:
    """A short description of a scene's JSON form (a joint fit's row titles)."""
    return scene_from_dict(scene).describe(short=True)


def unit_labels(units) -> tuple[str, str]:
    """The (length, stress) axis suffixes of a sidecar's ``units`` (``{"length": "mm", "force": "N per mm"}`` ->
    (" (mm)", " (N per mm / mm)")); each unit is cut at its first ";" or "(" (the bundled examples explain theirs),
    an empty suffix where a unit is not given."""
    short = {k: str(v).split(";")[0].split("(")[0].strip() for k, v in dict(units or {}).items() if v}
    length, force = short.get("length", ""), short.get("force", "")
    stress = short.get("stress") or (f"{force} / {length}" if force and length else "")
    return (f" ({length})" if length else ""), (f" ({stress})" if stress else "")


def _profile_row(ax_d, ax_r, data, model_curve, reduced_chi2, title=""):
    """One dataset's row of :func:`fit_figure`: data and model per depth, and the residuals."""
    depths = np.asarray(data.depths)
    xs = np.linspace(float(np.min(data.x)), float(np.max(data.x)), 400)
    xu = np.unique(data.x)
    both = np.asarray(model_curve(np.concatenate([xs, xu]), depths))  # one evaluation: one compiled program
    curves, pts = both[:, : xs.size], both[:, xs.size :]
    for j, d in enumerate(depths):
        m = data.depth == d
        col = f"C{j % 10}"
        err = None if data.sigma_err is None else data.sigma_err[m]
        ax_d.errorbar(data.x[m], data.sigma_yy[m], yerr=err, fmt="o", ms=2.5, color=col, lw=0.6, label=f"depth {d:g}")
        ax_d.plot(xs, curves[j], color=col, lw=1.2)
        model_at = pts[j][np.searchsorted(xu, data.x[m])]
        res = data.sigma_yy[m] - model_at
        ax_r.plot(data.x[m], res / (err if err is not None else 1.0), "o", ms=2.5, color=col)
    length, stress = unit_labels(getattr(data, "units", None))
    ax_d.set_xlabel("x" + length)
    ax_d.set_ylabel(LABELS.get(getattr(data, "component", "sigma_yy"), "stress") + stress + ", compression > 0")
    ax_d.set_title("data and fit" + (f" — {title}" if title else ""), fontsize=9 if title else None)
    ax_d.legend(fontsize=7, frameon=False)
    ax_r.axhline(0, color="0.5", lw=0.8)
    ax_r.set_xlabel("x" + length)
    ax_r.set_ylabel("residual / uncertainty" if data.sigma_err is not None else "residual" + stress)
    ax_r.set_title(f"residuals, reduced $\\chi^2$ = {reduced_chi2:.3g}")


def fit_figure(data, result, model_curve=None):
    """Data with error bars and the fitted model per depth, residuals, and the admissible domain.

    ``data`` is one :class:`~fabricfit.Profiles`, or the list a joint fit used: one panel row per
    dataset. ``model_curve(x, depth)`` (one dataset only) evaluates the fitted model (sigma_yy, shape
    depth x x); default :meth:`FitResult.predict <fabricfit.FitResult.predict>` (the fit's own
    resolution). The domain panel shows (kb1/kb0, 4 kb3/kb0) with its boundary 2 rho1^2 - 1 <= rho2 <= 1,
    the Fig. 1 fabrics, the fit and its 1 and 2 sigma ellipses (delta-method covariance of kb1, kb3).
    """
    import matplotlib.pyplot as plt

    datasets = list(data) if isinstance(data, (list, tuple)) else [data]
    if model_curve is not None and len(datasets) > 1:
        raise ValueError("model_curve= draws one dataset: leave it out for a joint fit")
    rows = len(datasets)
    fig = plt.figure(figsize=(13, 4.6 * rows if rows == 1 else 3.6 * rows + 1.0))
    per = result.datasets if len(result.datasets) == rows else [{}] * rows
    for i, d in enumerate(datasets):
        curve = (lambda x, depth, i=i: result.predict(x, depth, dataset=i)) if model_curve is None else model_curve
        chi = per[i].get("reduced_chi2", result.reduced_chi2)
        title = "" if rows == 1 else f"{per[i].get('label', i)}: {_scene_text(per[i].get('scene') or {})}"
        _profile_row(fig.add_subplot(rows, 3, 3 * i + 1), fig.add_subplot(rows, 3, 3 * i + 2), d, curve, chi, title)
    ax_k = fig.add_subplot(rows, 3, 3)
    data = datasets[0]
    r1 = np.linspace(-1, 1, 400)
    lower, upper = orthotropic_rho2_range(r1)
    ax_k.fill_between(r1, lower, upper, color="0.92", label="admissible")
    ax_k.plot(r1, lower, "k", lw=1)
    ax_k.plot(r1, upper, "k", lw=1)
    for label, (kb1, kb3) in FIGURE1_FABRICS.items():
        ax_k.plot(kb1, 4 * kb3, "s", ms=4, color="0.4")
    m = result.moments
    rho1, rho2 = m["kb1"] / m["kb0"], 4 * m["kb3"] / m["kb0"]
    pair = [FIELDS.index("kb1"), FIELDS.index("kb3")]
    cov = np.asarray(result.moment_covariance)[np.ix_(pair, pair)] * np.array([[1, 4], [4, 16]]) / m["kb0"] ** 2
    w, v = np.linalg.eigh(cov)
    t = np.linspace(0, 2 * np.pi, 200)
    for nsig, ls in ((1, "-"), (2, "--")):
        e = v @ (nsig * np.sqrt(np.clip(w, 0, None))[:, None] * np.stack([np.cos(t), np.sin(t)]))
        ex, ey = rho1 + e[0], rho2 + e[1]
        lo_e, hi_e = orthotropic_rho2_range(ex)
        inside = (ey >= lo_e) & (ey <= hi_e)  # the Gaussian ellipse cut at the admissible boundary
        ax_k.plot(
            np.where(inside, ex, np.nan), np.where(inside, ey, np.nan), "C3", ls=ls, lw=1, label=f"{nsig}$\\sigma$"
        )
    ax_k.plot(rho1, rho2, "C3o", ms=5, label="fit")
    if data.fabric is not None:
        f = data.fabric
        ax_k.plot(float(f.kb1) / float(f.kb0), 4 * float(f.kb3) / float(f.kb0), "b*", ms=9, label="from contacts")
    ax_k.set_xlabel(r"kb1 = $\bar\kappa_1/\bar\kappa_0$")  # the report's names (kb0 = 1 in every family)
    ax_k.set_ylabel(r"4 kb3 = $4\bar\kappa_3/\bar\kappa_0$")
    ax_k.set_title("admissible domain (grey squares: Fig. 1)")
    ax_k.legend(fontsize=7, frameon=False, loc="lower right")
    fig.tight_layout()
    return fig


def sensitivity_figure(maps, x, depth, names=None):
    """Maps of d sigma_yy / d(parameter) over (x, depth), one panel per parameter, from
    :func:`fabricfit.sensitivity` (``maps``: name -> array of shape depth x x). A diverging colour
    scale symmetric about 0 per panel; ``names`` picks and orders the panels (default: all)."""
    import matplotlib.pyplot as plt

    names = list(maps) if names is None else list(names)
    unknown = [n for n in names if n not in maps]
    if unknown:
        raise ValueError(f"no sensitivity map for {', '.join(unknown)}: choose from {', '.join(maps)}")
    x, depth = np.asarray(x, dtype=float), np.asarray(depth, dtype=float)
    ncol = min(4, len(names))
    nrow = -(-len(names) // ncol)
    fig, axes = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.6 * nrow), squeeze=False, sharex=True, sharey=True)
    for ax, n in zip(axes.flat, names):
        m = np.asarray(maps[n]).reshape(depth.size, x.size)
        lim = float(np.max(np.abs(m))) or 1.0
        im = ax.pcolormesh(x, depth, m, cmap="RdBu_r", vmin=-lim, vmax=lim, shading="nearest")
        ax.set_title(rf"$\partial\sigma_{{yy}}/\partial$ {n}", fontsize=9)
        fig.colorbar(im, ax=ax, shrink=0.85)
    for ax in axes.flat[len(names) :]:
        ax.set_visible(False)
    axes[0, 0].invert_yaxis()
    for ax in axes[-1]:
        ax.set_xlabel("x")
    for ax in axes[:, 0]:
        ax.set_ylabel("depth y")
    fig.tight_layout()
    return fig


def corner_figure(posterior, names=None, bins: int = 40):
    """Corner plot of posterior draws (:class:`~fabricfit.inverse.Posterior`): histograms on the diagonal with the
    95 % HDI and the fit's value, 2D histograms below it; the (kb1, kb3) panel draws the admissible boundary
    (2 kb1^2 - 1)/4 <= kb3 <= 1/4 (kb0 = 1). ``names``: the parameters to show (default every family parameter
    and the first force scale)."""
    import matplotlib.pyplot as plt

    if names is None:
        fam = [n for n in posterior.names if "[" not in n and n not in ("force_scale", "offset")]
        names = fam + [n for n in posterior.names if n.startswith("force_scale")][:1]
    k = len(names)
    fig, axes = plt.subplots(k, k, figsize=(2.4 * k + 0.6, 2.4 * k + 0.3), squeeze=False)
    draws = {n: posterior.draws(n) for n in names}
    for i, a in enumerate(names):
        for j, b in enumerate(names):
            ax = axes[i, j]
            if j > i:
                ax.axis("off")
                continue
            if i == j:
                ax.hist(draws[a], bins=bins, color="0.55", density=True)
                lo, hi = posterior.summary[a]["hdi95"]
                ax.axvspan(lo, hi, color="C0", alpha=0.12)
                ax.axvline(posterior.fit.values[a], color="C3", lw=1)
                ax.set_yticks([])
            else:
                ax.hist2d(draws[b], draws[a], bins=bins, cmap="Greys")
                ax.plot(posterior.fit.values[b], posterior.fit.values[a], "C3+", ms=8)
                if (
                    (b, a) == ("kb1", "kb3") and "kb2" not in names
                ):  # the orthotropic faces within the draws' window (widened to show the nearest)
                    (x0, x1), (y0, y1) = ax.get_xlim(), ax.get_ylim()
                    x = np.linspace(x0, x1, 200)
                    face, top = (v / 4 for v in orthotropic_rho2_range(x))  # rho2 = 4 kb3 (kb0 = 1)
                    pad = 0.08 * (y1 - y0)
                    ax.plot(x, face, "C0", lw=1.2, label="admissible boundary")
                    ax.axhline(top[0], color="C0", lw=1.2)
                    y0 = min(y0, float(face.min())) - pad if face.min() > y0 - 3 * pad else y0
                    y1 = 0.25 + pad if 0.25 < y1 + 3 * pad else y1
                    ax.set_xlim(x0, x1)
                    ax.set_ylim(y0, y1)
                    ax.legend(fontsize=6, frameon=False, loc="upper right")
            if i == k - 1:
                ax.set_xlabel(b)
            else:
                ax.set_xticklabels([])
            if j == 0 and i > 0:
                ax.set_ylabel(a)
    s = posterior.settings
    fig.suptitle(f"posterior ({posterior.family}; NUTS {s['chains']} x {s['draws']}); red: the fit", fontsize=9)
    fig.tight_layout()
    return fig


def predictive_figure(data, posterior, dataset: int = 0, n: int = 200):
    """The data of one dataset (``data``: its Profiles) with the posterior-predictive median and its 68 % and
    95 % bands per depth (:meth:`~fabricfit.inverse.Posterior.predictive`, ``n`` draws)."""
    import matplotlib.pyplot as plt

    depths = data.depths
    x = np.linspace(float(data.x.min()), float(data.x.max()), 200)
    q = posterior.predictive(x, depths, dataset=dataset, n=n)
    fig, axes = plt.subplots(1, len(depths), figsize=(3.2 * len(depths), 3.0), squeeze=False)
    for j, (ax, d) in enumerate(zip(axes[0], depths)):
        xd, sd, ed = data.at(d)
        ax.fill_between(x, q[0, j], q[4, j], color="C0", alpha=0.15, lw=0, label="95 %")
        ax.fill_between(x, q[1, j], q[3, j], color="C0", alpha=0.35, lw=0, label="68 %")
        ax.plot(x, q[2, j], "C0", lw=1.2, label="median")
        ax.errorbar(xd, sd, yerr=ed, fmt=".", color="k", ms=3, lw=0.6, label="data")
        ax.set_title(f"depth {d:g}", fontsize=9)
        ax.set_xlabel("x")
    axes[0, 0].set_ylabel(LABELS.get(getattr(data, "component", "sigma_yy"), "stress"))
    axes[0, 0].legend(fontsize=7, frameon=False)
    fig.suptitle("posterior predictive (the model; bands: the fabric's uncertainty)", fontsize=9)
    fig.tight_layout()
    return fig
