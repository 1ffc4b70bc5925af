"""Profile likelihood of one family parameter: the other parameters refitted at each held value."""

from __future__ import annotations

import dataclasses
import warnings

import numpy as np

from ..fabric import family as family_of
from ..guards import real_array
from .analysis import IdentifiabilityWarning
from .api import default_family, fit
from .params import DEFAULT_NUISANCES


@dataclasses.dataclass
class LikelihoodProfile:
    """Profile likelihood of one family parameter: chi^2 minimised over all the others at each value.

    ``interval`` is {value : chi^2 - min chi^2 <= delta * s} with delta = 1 (68 %; 4 for 95 %) and s = 1
    with measured uncertainties, s = the best fit's reduced chi^2 without; an end that reaches the
    admissible boundary is one-sided there (``lo_bound`` / ``hi_bound``), an end beyond the scanned
    values is NaN.

    Attributes
    ----------
    name : str
        The profiled parameter.
    values, chi2 : list of float
        The held values and the chi^2 of the refit at each.
    best_value, best_chi2 : float
        The best fit's value and the least chi^2 (of the best fit and the refits).
    scale : float
        s above: 1 with measured uncertainties, else the best fit's reduced chi^2.
    admissible : tuple of float
        (lo, hi), the parameter's admissible range over the values the others may take.
    lo_bound, hi_bound : bool
        Whether the 68 % interval's end is the admissible boundary.
    """

    name: str
    values: list
    chi2: list
    best_value: float
    best_chi2: float
    scale: float
    admissible: tuple

    def interval(self, delta: float = 1.0) -> tuple[float, float]:
        v, c = np.asarray(self.values), np.asarray(self.chi2)
        inside = (c - self.best_chi2) <= delta * self.scale
        ends = []
        for side in (-1, 1):
            # walk from the best value outwards to the first scanned value outside the level
            order = np.argsort(v) if side == 1 else np.argsort(-v)
            vv, cc, ok = v[order], c[order], inside[order]
            beyond = side * (vv - self.best_value) > 0
            vv, cc, ok = vv[beyond], cc[beyond], ok[beyond]
            prev_v, prev_c = self.best_value, self.best_chi2
            end = np.nan
            for a, b, good in zip(vv, cc, ok):
                if not good:  # the crossing, interpolated linearly in sqrt(chi^2 - min): exact for a quadratic profile
                    root = lambda c: np.sqrt(max(c - self.best_chi2, 0.0) / self.scale)  # noqa: E731
                    t = (np.sqrt(delta) - root(prev_c)) / (root(b) - root(prev_c))
                    end = prev_v + t * (a - prev_v)
                    break
                prev_v, prev_c = a, b
            else:
                bound = self.admissible[0 if side == -1 else 1]
                if vv.size and abs(vv[-1] - bound) <= 1e-9 * max(1.0, abs(bound)):
                    end = bound
            ends.append(float(end))
        return ends[0], ends[1]

    @property
    def lo_bound(self) -> bool:
        return self.interval()[0] == self.admissible[0]

    @property
    def hi_bound(self) -> bool:
        return self.interval()[1] == self.admissible[1]


def profile(
    data,
    name: str,
    values=None,
    family: str | None = None,
    *,
    fixed: dict | None = None,
    nuisances=DEFAULT_NUISANCES,
    scene=None,
    n_values: int = 21,
    width: float = 4.0,
    **fit_options,
) -> LikelihoodProfile:
    """Profile likelihood of the family parameter ``name``: every other parameter refitted at each held value.

    Each refit starts from the neutral fabric and compiles once for all values (the held value is a leaf of
    the model).

    Parameters
    ----------
    data : Profiles
        The measurements, as for :func:`fit`.
    name : str
        A free parameter of an orthotropic family (the general family's moments have no closed range).
    values : array_like, optional
        At least two finite held values in the admissible range; default ``n_values`` points over best
        +/- ``width`` standard errors, cut to the admissible range and including its ends when reached.
    family, fixed, nuisances, scene
        As for :func:`fit`.
    n_values : int, optional
        The number of default values (>= 2).
    width : float, optional
        The default span, in standard errors each side of the best (> 0).
    **fit_options
        Further :func:`fit` keywords (every fit here uses ``n_starts=1``).

    Returns
    -------
    LikelihoodProfile

    Raises
    ------
    ValueError
        For a parameter that is not free, the general family, a bad ``width``, ``n_values`` or ``values``.
    """
    fixed = dict(fixed or {})
    family = default_family(data if scene is None else scene) if family is None else family  # a given scene decides
    fam = family_of(family)
    if name not in fam.params or name in fixed:
        raise ValueError(
            f"cannot profile {name!r}: it is not a free parameter of family {fam.name!r} "
            f"({', '.join(p for p in fam.params if p not in fixed)})"
        )
    if not fam.can_fix:
        raise ValueError(
            f"profiles are for the orthotropic families (the {fam.name} family's single moments have no closed "
            "admissible range)"
        )
    if values is None and not (np.isfinite(width) and width > 0):
        raise ValueError(f"width must be a finite number > 0 (standard errors each side of the best), got {width!r}")
    if values is None and (isinstance(n_values, bool) or not isinstance(n_values, (int, np.integer)) or n_values < 2):
        raise ValueError(f"n_values must be an integer >= 2 (a profile needs two values to bound an interval), "
                         f"got {n_values!r}")  # fmt: skip
    if values is not None:
        values = real_array("values", values).reshape(-1)
        if values.size < 2 or not np.all(np.isfinite(values)):
            raise ValueError(f"values must hold at least 2 finite values of {name}, got {values.tolist()}")
    opts = dict(n_starts=1, **fit_options)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        best = fit(data, family, fixed=fixed, nuisances=nuisances, scene=scene, **opts)
    # the range over every value the other parameters may take (kb3: every kb1 the profile may visit)
    lo, hi, _ = fam.admissible_range(name, {}, fixed)
    lo, hi = float(lo), float(hi)
    if name == "kb1" and "kb3" not in fixed:
        lo, hi = -1.0 + 1e-6, 1.0 - 1e-6  # |kb1| -> 1 is a columnar, unstable packing
    v0, e0 = best.values[name], best.errors[name]
    if values is None:
        span = width * e0 if np.isfinite(e0) and e0 > 0 else 0.1
        values = np.linspace(max(v0 - span, lo), min(v0 + span, hi), n_values)
    values = np.asarray(values, dtype=float).reshape(-1)
    if np.any(values < lo) or np.any(values > hi):
        raise ValueError(f"profile values of {name} must lie in its admissible range [{lo:g}, {hi:g}]")
    chi2 = []
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", IdentifiabilityWarning)
        for v in values:
            r = fit(data, family, fixed={**fixed, name: float(v)}, nuisances=nuisances, scene=scene, **opts)
            chi2.append(r.chi2)
    scale = 1.0 if data.sigma_err is not None else best.reduced_chi2
    c_min = min(best.chi2, min(chi2))
    return LikelihoodProfile(
        name=name, values=values.tolist(), chi2=chi2, best_value=v0, best_chi2=c_min, scale=scale, admissible=(lo, hi)
    )
