"""Sensor kernels: the weight K(u) with which a measurement averages the stress along x at a depth.

Every kernel is even and normalised (the integral of K is 1), with a closed distribution function
C(u) = int_{-inf}^u K and a closed Fourier factor Khat(k) = int K(u) e^{-iku} du (real, even). ``width``
is each shape's natural scale:

========== ============================== ============================================= ==============================
shape      width                          K(u)                                          Khat(k)
========== ============================== ============================================= ==============================
box        full width W                   1/W on abs(u) < W/2                            sin(kW/2) / (kW/2)
tent       full base W                    (2/W)(1 - 2 abs(u)/W) on abs(u) < W/2         (sin(kW/4) / (kW/4))^2
gaussian   standard deviation s           exp(-u^2/(2 s^2)) / (s sqrt(2 pi))              exp(-k^2 s^2/2)
lucy       support radius c (Lucy 1977)   (5/(4c))(1 + 3t)(1 - t)^3, t = abs(u)/c < 1     60(q cos q + 2q - 3 sin q)/q^5
disk       radius R (a grain's disk)      2 sqrt(R^2 - u^2)/(pi R^2) (the x-marginal)    2 J1(kR)/(kR)
========== ============================== ============================================= ==============================

``disk`` is the average over a grain's area (a photoelastic measurement); as a one-dimensional weight it is
the disk's x-marginal (what averaging over the disk does to a field that does not vary with depth). Pure
NumPy on host arrays (the coarse-graining of contact data, :mod:`fabricfit.io.coarse`).

The model's sensors (a scene's ``sensor_kernel``): a box is one window and a tent two (the convolution of two
boxes W/2, exact in every route); the others are mixtures of boxes, :func:`box_mixture`. An even kernel that
falls off from its centre is K(u) = int_0^inf 2t (-K'(t)) B_2t(u) dt, B_2t the box of full width 2t, so its average
is a weighted average of exact box averages; an n-point Gauss rule in the mixing weight gives it (a Gauss-Jacobi
rule of weight tau^2 (1 - tau)^2 for the Lucy kernel, generalised Gauss-Laguerre of weight v^(1/2) e^-v for the
gaussian, v = t^2 / (2 s^2)). A grain's disk is the average over its area: the chords at depth offsets
R cos(theta_m), full width 2R sin(theta_m), mixed by the Gauss-Chebyshev rule of the second kind,
w_m = (2/(n + 1)) sin^2(theta_m), theta_m = m pi/(n + 1).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

SHAPES = ("box", "tent", "gaussian", "lucy", "disk")
MIXED = ("gaussian", "lucy", "disk")  # the shapes a model averages as a mixture of boxes (:func:`box_mixture`)
#: the gaussian's reach, in standard deviations: the mass beyond it (2 Phi(-9) ~ 2e-19) is below float64's rounding
GAUSSIAN_REACH = 9.0


@dataclasses.dataclass(frozen=True)
class Kernel:
    """A sensor kernel of one of :data:`SHAPES` and its ``width`` (> 0; the table in the module docstring)."""

    shape: str
    width: float

    def __post_init__(self):
        if self.shape not in SHAPES:
            raise ValueError(f"unknown kernel {self.shape!r}: choose one of {', '.join(SHAPES)}")
        w = self.width
        if isinstance(w, bool) or not isinstance(w, (int, float, np.floating, np.integer)):
            raise ValueError(f"kernel {self.shape}: width must be a number, got {type(w).__name__}")
        if not (math.isfinite(float(w)) and float(w) > 0):
            raise ValueError(f"kernel {self.shape}: width must be finite and > 0, got {w!r}")
        object.__setattr__(self, "width", float(w))

    @property
    def reach(self) -> float:
        """Half the support: K(u) = 0 for abs(u) > reach (the gaussian's: :data:`GAUSSIAN_REACH` deviations)."""
        w = self.width
        return {"box": w / 2, "tent": w / 2, "gaussian": GAUSSIAN_REACH * w, "lucy": w, "disk": w}[self.shape]

    @property
    def variance(self) -> float:
        """The second moment int u^2 K(u) du."""
        w = self.width
        return {"box": w * w / 12, "tent": w * w / 24, "gaussian": w * w, "lucy": 2 * w * w / 21, "disk": w * w / 4}[
            self.shape
        ]

    def density(self, u):
        """K(u)."""
        u = np.abs(np.asarray(u, float))
        w = self.width
        if self.shape == "box":
            return np.where(u < w / 2, 1.0 / w, np.where(u == w / 2, 0.5 / w, 0.0))
        if self.shape == "tent":
            return np.clip(1.0 - 2.0 * u / w, 0.0, None) * (2.0 / w)
        if self.shape == "gaussian":
            return np.exp(-0.5 * (u / w) ** 2) / (w * math.sqrt(2 * math.pi))
        if self.shape == "lucy":
            t = np.minimum(u / w, 1.0)
            return (5.0 / (4.0 * w)) * (1.0 + 3.0 * t) * (1.0 - t) ** 3
        return 2.0 * np.sqrt(np.clip(w * w - u * u, 0.0, None)) / (math.pi * w * w)

    def cdf(self, u):
        """C(u) = int_{-inf}^u K: 0 below the support, 1 above it, C(-u) = 1 - C(u)."""
        u = np.asarray(u, float)
        a, sgn, w = np.abs(u), np.sign(u), self.width
        if self.shape == "box":
            half = np.minimum(a / w, 0.5)
        elif self.shape == "tent":
            t = np.minimum(2.0 * a / w, 1.0)
            half = 0.5 * t * (2.0 - t)
        elif self.shape == "gaussian":
            from scipy.special import erfc  # scipy.special on first use, not at ``import fabricfit``

            return 0.5 * erfc(-u / (w * math.sqrt(2.0)))
        elif self.shape == "lucy":
            t = np.minimum(a / w, 1.0)
            half = 1.25 * t * (1.0 - t * t * (2.0 - t * (2.0 - 0.6 * t)))
        else:
            t = np.minimum(a / w, 1.0)
            half = (t * np.sqrt(1.0 - t * t) + np.arcsin(t)) / math.pi
        return 0.5 + sgn * np.where(a >= self.reach, 0.5, half)  # exactly 0 and 1 beyond the support

    def fourier(self, k):
        """Khat(k) = int K(u) e^{-iku} du (real, even; 1 at k = 0)."""
        return fourier_factor(self.shape, np.abs(np.asarray(k, float)) * self.width)

    def to_dict(self) -> dict:
        """{"shape": ..., "width": ...} (the sidecar's form)."""
        return {"shape": self.shape, "width": self.width}


def fourier_factor(shape: str, q, xp=np):
    """Khat of ``shape`` at q = k W (W its width; the module's table), in NumPy or (``xp=jax.numpy``) JAX: the
    Lucy kernel's by its Taylor series below abs(q) = 1, where the closed form cancels; the disk's 2 J1(q)/q in
    NumPy only (a model's disk is a mixture of boxes, :func:`box_mixture`)."""
    if shape == "box":
        return xp.sinc(q / (2 * math.pi))
    if shape == "tent":
        return xp.sinc(q / (4 * math.pi)) ** 2
    if shape == "gaussian":
        return xp.exp(-0.5 * q * q)
    if shape == "lucy":  # (5/2) sum_m (-q^2)^m/(2m)! int_0^1 t^{2m} (1 - 6t^2 + 8t^3 - 3t^4) dt below 1
        small = xp.abs(q) < 1.0
        qs = xp.where(small, 1.0, q)
        closed = 60.0 * (qs * xp.cos(qs) + 2.0 * qs - 3.0 * xp.sin(qs)) / qs**5
        series, term = xp.zeros_like(q), xp.ones_like(q)
        for m in range(12):  # abs(q) < 1: the 12th term is below 1e-20
            n = 2 * m
            series = series + 2.5 * term * (1 / (n + 1) - 6 / (n + 3) + 8 / (n + 4) - 3 / (n + 5))
            term = term * (-(q * q)) / ((n + 1) * (n + 2))
        return xp.where(small, series, closed)
    if shape == "disk" and xp is np:
        from scipy.special import j1  # on first use, as erfc in Kernel.cdf

        q = np.abs(np.asarray(q, float))
        qs = np.where(q < 1e-4, 1.0, q)
        return np.where(q < 1e-4, 1.0 - q * q / 8.0, 2.0 * j1(qs) / qs)
    raise ValueError(f"no Fourier factor for a {shape!r} kernel here (a model's disk is a mixture of boxes)")


def box_mixture(shape: str, n: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(weights, widths, depth offsets) of ``shape`` of unit width as an n-point mixture of boxes (module
    docstring): the kernel's average of a field f is sum_m weights_m (the box average of full width widths_m W of f
    at depth y + offsets_m W). Weights sum to 1; offsets are zero but for the disk."""
    from scipy.special import roots_genlaguerre, roots_jacobi

    n = int(n)
    if shape == "lucy":  # mixing weight 30 tau^2 (1 - tau)^2 on [0, 1], box half-width tau c
        t, w = roots_jacobi(n, 2.0, 2.0)
        return w / w.sum(), t + 1.0, np.zeros(n)
    if shape == "gaussian":  # mixing weight (2/sqrt(pi)) v^(1/2) e^-v, box half-width s sqrt(2 v)
        v, w = roots_genlaguerre(n, 0.5)
        return w / w.sum(), 2.0 * np.sqrt(2.0 * v), np.zeros(n)
    if shape == "disk":
        theta = np.arange(1, n + 1) * np.pi / (n + 1)
        return 2.0 / (n + 1) * np.sin(theta) ** 2, 2.0 * np.sin(theta), np.cos(theta)
    raise ValueError(f"kernel {shape!r} is not a mixture of boxes (those are {', '.join(MIXED)})")


def kernel(shape, width) -> Kernel:
    """The :class:`Kernel` ``shape`` of ``width`` (one-line ValueError for an unknown shape or a bad width)."""
    return Kernel(str(shape), width)
