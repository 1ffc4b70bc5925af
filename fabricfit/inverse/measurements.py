"""What a fit consumes: measured values at points of a scene (:class:`Measurements`), below the fitter.

A reader (a CSV and its sidecar, a grain network's coarse-grained rows, an experiment design's template) is a
plain function that returns Measurements; :class:`fabricfit.Profiles` is the validated kind with its file
format (:mod:`fabricfit.io`). The fitter, the sampler and the experiment design ask only what this class holds.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from ..response import Points, points_of


@dataclasses.dataclass(frozen=True, eq=False)
class Measurements:
    """Measured stress (sigma_yy, or another ``component``) at N points of a scene.

    Attributes:
      depth, x: (N,) the points (depth y down from the loaded surface, x from the load's reference position).
      sigma_yy: (N,) the measured values of ``component`` (named for the usual one), compression-positive.
      sigma_err: (N,) one standard deviation each, or None (unweighted: the errors then come from the scatter).
      scene: the scene of the experiment (:class:`fabricfit.scenes.Scene`).
      grain_diameter, units, name, source: metadata (the length unit's grain size, unit names, a label, where the
        data came from).
      component: which stress the values are (:data:`fabricfit.response.COMPONENTS`: sigma_yy, sigma_xx, sigma_xy,
        pressure = (sigma_xx + sigma_yy)/2); the model computes that one.
    """

    depth: np.ndarray
    x: np.ndarray
    sigma_yy: np.ndarray
    sigma_err: np.ndarray | None
    scene: Any
    grain_diameter: float | None = None
    units: dict = dataclasses.field(default_factory=dict)
    name: str = "arrays"
    source: str = "<arrays>"
    component: str = "sigma_yy"

    @property
    def n_points(self) -> int:
        """Number of measured points N."""
        return int(np.size(self.depth))

    @property
    def depths(self) -> np.ndarray:
        """The distinct depths, sorted."""
        return np.unique(self.depth)

    def points(self) -> Points:
        """The points as a fit evaluates its model at them (:class:`fabricfit.response.Points`): the sorted
        distinct depths, x and the index of its depth per point, in the stored order."""
        return points_of(self.depth, self.x)

    def weights(self) -> np.ndarray:
        """Least-squares weights 1/sigma_err per point (ones when there are no uncertainties)."""
        if self.sigma_err is None:
            return np.ones(self.n_points)
        return 1.0 / np.asarray(self.sigma_err, dtype=float)
