"""Plotting (matplotlib) at the edge of the package: nothing in the physics imports this module."""

from __future__ import annotations

import numpy as np

from ._fabric import Fabric
from ._response import fullplane_polar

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


def figure1(n_theta: int = 721):
    """The paper's Fig. 1 in the infinite plane: (a) r sigma_rr(theta) for the five fabrics,
    (b) r omega(theta) for kb1 = 1/5, kb3 = -1/5. Returns the matplotlib Figure."""
    import matplotlib

    matplotlib.use("Agg")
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
    fig.suptitle("Fig. 1 of da Silveira, Vidalenc & Gay, infinite plane (point force f = P e_y inside the packing)", fontsize=10)
    fig.tight_layout()
    return fig
