"""Which second experiment would test the continuum here: candidate layers ranked by their power against the
discreteness bias a one-layer fit shares with every depth.

A layer fit of a grain packing can be biased by several statistical errors with chi^2/dof ~ 1 and a passing
leave-one-depth-out check (docs/discreteness.md): the bias is common to every depth. A second layer fitted jointly
is checked by the joint fit's leave-one-dataset-out test (:mod:`fabricfit.inverse.consistency`); with two datasets A
and B both of its statistics equal (linear model, Gaussian errors)

    T = d^T (C_A + C_B)^-1 d,   d = theta_A - theta_B,

a chi^2 with k = the number of family parameters, flagged when 2 P(T) < alpha (Bonferroni over the two). Noise
free, d is the difference of the two regimes' biases, b_A - b_B: a bias both share cancels, one that differs is
seen. The network study measured it directly: the same packings at several thicknesses and on both bases
(:func:`fabricfit.inverse.discreteness.build_differences`, the table ``discreteness_differences.json``). For each
compared parameter p of a candidate B,

    z_p = D_p / sqrt(sigma_A^2 + sigma_B^2),

D_p the table's quantile (68 %, as the systematic's) of |b_A - b_B| for the two regimes, sigma_A the fit's error,
sigma_B = sigma_A times the study's median error ratio of the two regimes (the same sensor design scaled with the
layer: no model is evaluated, nothing compiles). The **power** is the probability the joint check flags the pair,
P(chi^2_k(lambda) > its critical value) with lambda = (|b_A - b_B| / sqrt(sigma_A^2 + sigma_B^2))^2, averaged
over the study's distribution of |b_A - b_B| (its deciles): the share of the study's packings such a pair would
flag. A difference in p alone gives lambda >= z_p^2 ((M^-1)_pp >= 1 / M_pp), so this power is a lower estimate
where one parameter dominates.
"""

from __future__ import annotations

import dataclasses

import numpy as np

from ..response.layer import Layer
from ..scenes import Scene, scene_from_dict
from .consistency import DEFAULT_ALPHA
from .discreteness import COMPARED, dataset_systematic, differences, h_band, regime_key
from .discreteness import table as systematic_table

#: the datasets of the joint fit whose check is modelled (its Bonferroni factor)
GROUPS = 2
#: the smallest power for which the report names a second experiment (else it keeps the generic advice)
REPORT_POWER = 0.2
#: default candidates lie within the study's thickness range widened by this factor
TOLERANCE = 1.25


@dataclasses.dataclass(frozen=True)
class ContinuumTest:
    """One candidate second experiment and its expected power against the shared discreteness bias.

    Attributes
    ----------
    scene : Scene
        The second experiment's scene (a Layer).
    regime : str
        Its regime in words (h in grain diameters, the base).
    z : dict
        Parameter -> the expected |bias difference| over sqrt(sigma_A^2 + sigma_B^2).
    power : float
        The probability that the joint fit's consistency check flags the pair (its best parameter), over the
        study's packings; 0 where not measured.
    parameter : str or None
        The parameter whose bias difference gives that power.
    difference, errors : dict
        Parameter -> the study's quantile of |bias_A - bias_B|; the predicted statistical error sigma_B.
    pairs : int
        The study's matched packings behind the estimate (the fewest over the parameters).
    reason : str
        Why the study cannot rank this candidate ('' when it can).
    """

    scene: Scene
    regime: str
    z: dict
    power: float
    parameter: str | None
    difference: dict
    errors: dict
    pairs: int
    reason: str = ""

    def words(self) -> str:
        """The candidate in one phrase, e.g. "a 2nd layer of h = 79.2 d on a no-slip base, fitted jointly, would see
        kb1's bias difference at ~30 sigma (...)"."""
        what = f"a 2nd layer of {self.regime}"
        if self.parameter is None:
            return f"{what}: not ranked ({self.reason or 'no measured bias difference'})"
        return (
            f"{what}, fitted jointly, would see {self.parameter}'s bias difference at ~{self.z[self.parameter]:.2g} "
            f"sigma (the joint consistency check flags {self.power:.0%} of the study's packings of these regimes; "
            "indicative: the study's lattices differ)"
        )


def continuum_tests(result, candidates=None, *, alpha: float = DEFAULT_ALPHA, table: dict | None = None) -> list:
    """Second experiments ranked by their power to expose the continuum's discreteness bias in a joint fit.

    A joint fit of ``result``'s data with each candidate is checked by its consistency test; the bias difference the
    network study measured between the two regimes gives that test's expected power (the module docstring has the
    model).

    Parameters
    ----------
    result : FitResult
        A fit of one layer dataset of sigma_yy with its grain diameter (its ``systematics`` carry the regime).
    candidates : Scene or list of Scene, optional
        The second experiments, in the data's length unit. Default: on the same base, for each other h/d band of
        the study, the thickness times the nearest factor of two (1/2, 2, 1/4, 4, ...) in that band and within the
        study's thickness range; and the other base at the same thickness (each with the fit's force, angle and
        sensor).
    alpha : float
        The joint consistency check's level (its default, :data:`fabricfit.inverse.consistency.DEFAULT_ALPHA`).
    table : dict, optional
        A bias-difference table (:func:`fabricfit.inverse.discreteness.build_differences`); default the bundled
        one.

    Returns
    -------
    list of ContinuumTest
        Best first (by power, then by z); candidates the study cannot rank (another base, a half-plane, a regime
        pair without matched packings) last, with their reason. A candidate in the fit's own regime has zero
        expected difference: only the check's false-alarm rate alpha / 2.
    """
    from scipy.special import chdtri, chndtr

    if not (isinstance(alpha, (int, float)) and 0 < alpha < 1):
        raise ValueError(f"continuum_tests: alpha must be a level in (0, 1), got {alpha!r}")
    sysm = getattr(result, "systematics", None) or {}
    regimes = sysm.get("regimes") or []
    if len(getattr(result, "datasets", []) or []) > 1:
        raise ValueError("continuum_tests: a joint fit; its own consistency check over its datasets is the test")
    if not regimes:
        why = sysm.get("none") or "the result carries no regime (fitted before the regime was recorded)"
        raise ValueError(f"continuum_tests: the network study does not apply to this fit: {why}")
    own = regimes[0]
    t = differences() if table is None else table
    compared = [p for p in COMPARED if 0 < result.errors.get(p, np.inf) < np.inf]
    if not compared:
        raise ValueError(
            f"continuum_tests: this fit determines none of {', '.join(COMPARED)} (a frictionless layer alone does "
            "not): a joint fit with a no-slip layer is needed first"
        )
    k = len((result.consistency or {}).get("parameters") or [p for p in COMPARED if p in result.errors])
    crit = chdtri(max(k, 1), alpha / GROUPS)
    key_a = regime_key(own["base"], h_band(own["h_over_d"]))
    scene_a = scene_from_dict(result.datasets[0]["scene"] if result.datasets else result.scene)
    out = []
    for scene in _candidates(scene_a, own, candidates):
        sd = scene.to_dict()
        applies, why, _ = dataset_systematic(sd, own["grain_diameter"])  # a layer on one of the study's bases
        if applies is None:
            out.append(_unranked(scene, "this layer" if sd.get("type") == "layer" else f"a {sd.get('type')}", why))
            continue
        h = float(sd["thickness"]) / own["grain_diameter"]
        regime = f"h = {h:.3g} d on a {sd['base']} base"
        lo, hi = systematic_table()["thickness_range"]
        if not lo / TOLERANCE <= h <= hi * TOLERANCE:  # the study measured no bias there: no difference to rank
            side = f"thinner than the study's thinnest layer ({lo:.3g} d)" if h < lo else (
                f"thicker than the study's thickest layer ({hi:.3g} d)")  # fmt: skip
            out.append(_unranked(scene, regime, f"{side}: the network study measured no bias there"))
            continue
        key_b = regime_key(sd["base"], h_band(h))
        if key_b == key_a:
            z = {p: 0.0 for p in compared}
            same = "the fit's own regime: the study's bias is the same, no expected difference"
            out.append(ContinuumTest(scene, regime, z, alpha / GROUPS, None, z, {p: result.errors[p] for p in compared},
                                     0, same))  # fmt: skip
            continue
        cells = {p: c for p, c in t["pairs"].get(key_a, {}).get(key_b, {}).items() if p in compared}
        if not cells:
            alone = set(COMPARED) & set(systematic_table()["systematic"].get(sd["base"], {}))  # its fits alone: these
            why = (
                f"the network study has no {sd['base']} base" if sd["base"] not in t["bases"]
                else f"the study measured no bias difference here: a {sd['base']} layer alone does not determine "
                f"{', '.join(COMPARED)}" if not alone
                else "the study has no matched packings in these two regimes"
            )  # fmt: skip
            out.append(_unranked(scene, regime, why))
            continue
        sig = {p: result.errors[p] * c["error_ratio"] for p, c in cells.items()}
        tot = {p: float(np.hypot(result.errors[p], sig[p])) for p in cells}
        z = {p: c["difference"] / tot[p] for p, c in cells.items()}
        power = {p: float(np.mean([1 - chndtr(crit, max(k, 1), (d / tot[p]) ** 2) for d in c["levels"]]))
                 for p, c in cells.items()}  # fmt: skip
        best = max(power, key=lambda p: (power[p], z[p]))
        out.append(ContinuumTest(scene, regime, z, power[best], best, {p: c["difference"] for p, c in cells.items()},
                                 sig, min(c["count"] for c in cells.values())))  # fmt: skip
    return sorted(out, key=lambda c: (c.parameter is None, -c.power, -max(c.z.values(), default=0.0)))


def best_words(result) -> str:
    """The report's phrase for the best second experiment (:func:`continuum_tests`' default candidates), or ''
    when the study does not support one with power >= :data:`REPORT_POWER`."""
    try:
        ranked = continuum_tests(result)
    except ValueError:
        return ""
    if not ranked or ranked[0].parameter is None or ranked[0].power < REPORT_POWER:
        return ""
    return ranked[0].words()


def _candidates(scene_a, own, candidates) -> list:
    """The scenes to rank: the given ones, or the defaults (see :func:`continuum_tests`)."""
    if candidates is not None:
        scenes = [candidates] if isinstance(candidates, Scene) else list(candidates)
        if not all(isinstance(s, Scene) for s in scenes):
            raise ValueError(
                "continuum_tests: candidates must be scenes (e.g. fabricfit.Layer(thickness=..., base=...))"
            )
        return scenes
    sd = scene_a.to_dict()
    keep = {k: sd[k] for k in ("force", "angle", "load_width", "sensor_width", "sensor_kernel", "surface") if k in sd}
    h, d = float(sd["thickness"]), own["grain_diameter"]
    lo, hi = systematic_table()["thickness_range"]
    bands = {h_band(h / d): None}
    for f in (0.5, 2.0, 0.25, 4.0, 0.125, 8.0):  # the nearest factor of two into each other band the study holds
        if lo / TOLERANCE <= h * f / d <= hi * TOLERANCE:
            bands.setdefault(h_band(h * f / d), f)
    same = [Layer(thickness=h * f, base=own["base"], **keep) for f in sorted(f for f in bands.values() if f)]
    return same + [Layer(thickness=h, base=b, **keep) for b in differences()["bases"] if b != own["base"]]


def _unranked(scene, regime, reason) -> ContinuumTest:
    return ContinuumTest(scene, regime, {}, 0.0, None, {}, {}, 0, reason)
