"""The result of a fit: values, errors, covariance, diagnostics, a report, and its JSON form."""

from __future__ import annotations

import dataclasses
import functools
import json

import jax
import numpy as np

from ..fabric import FAMILIES, FIELDS, Fabric, family
from ..scenes import scene_from_dict
from .curves import predicted
from .discreteness import report_lines, total_errors


@dataclasses.dataclass(frozen=True)
class FitResult:
    """Values, standard errors, covariance and diagnostics of a fit, built once (frozen).

    :meth:`to_json` is a view and :meth:`from_json` reads it back.

    Attributes
    ----------
    family, names
        The family fitted and the free parameters in vector order (family first, then nuisances).
    values, errors, intervals
        Name -> best value, standard error (inf along a direction the data do not
        determine, NaN when the fit found no answer) and the 1-sigma interval cut at the admissible boundary.
    covariance, correlation
        Of the free parameters (lists of rows, in ``names`` order).
    moments, moment_errors, moment_covariance
        The eight moments k0 .. kb4 by the delta method.
    stiffness, stiffness_errors
        M (3 x 3, Voigt) and its errors.
    chi2, dof, reduced_chi2
        The weighted chi^2 at the optimum (without uncertainties the errors are scaled by
        chi^2/dof: chi^2 then tests nothing).
    status, converged, steps, starts, starts_agree
        ``"converged"``, ``"max_steps"``, ``"nonfinite"`` or
        ``"failed"``; model evaluations of the best start; the number of starts and whether they agreed.
    singular_values, undetermined
        Relative singular values of the column-normalised Jacobian and, in words, the
        directions they leave undetermined.
    at_boundary, admissibility_margin
        Whether the fabric lies on the admissible boundary, and its signed margin.
    scene, solver, seconds, versions, resolution, depths
        The first dataset's scene (dict), the solver's name, the
        time spent, the versions of the libraries, the resolution used and the fitted depths.
    warnings
        What the report warns about, most important first.
    datasets
        Per dataset (a joint fit's several): label, scene, depths, resolution, its own chi^2 and dof, and
        ``parameters`` (its own nuisance names -> this result's names).
    consistency
        The leave-one-out check (:mod:`fabricfit.inverse.consistency`), or {}.
    units
        The datasets' units (their sidecars' ``units``; {} when unknown or when they differ).
    errors_given
        Whether the data carried uncertainties (sigma_err); without them the errors come from the
        residuals' scatter and chi^2 tests nothing.
    systematics
        The continuum's own error on grain networks (:mod:`fabricfit.inverse.discreteness`): ``parameters``
        (name -> systematic s), ``regime``, ``regimes`` (per dataset: base, h_over_d, grain_diameter), ``notes``,
        ``source``; or ``{"none": reason}`` where the network study
        does not apply (a half-plane, an unknown grain diameter). :meth:`total_errors` combines it.
    """

    family: str
    names: list
    values: dict
    errors: dict
    covariance: list
    correlation: list
    moments: dict
    moment_errors: dict
    moment_covariance: list
    stiffness: list
    stiffness_errors: list
    chi2: float
    dof: int
    reduced_chi2: float
    status: str
    converged: bool
    steps: int
    starts: int
    starts_agree: bool
    singular_values: list
    undetermined: list
    at_boundary: bool
    admissibility_margin: float
    intervals: dict
    scene: dict
    solver: str
    seconds: dict
    versions: dict
    warnings: list = dataclasses.field(default_factory=list)
    depths: list = dataclasses.field(default_factory=list)
    resolution: dict = dataclasses.field(default_factory=dict)
    datasets: list = dataclasses.field(default_factory=list)  # per dataset: label, scene, depths, chi2, ...
    consistency: dict = dataclasses.field(default_factory=dict)  # leave-one-out check (inverse.consistency)
    units: dict = dataclasses.field(default_factory=dict)  # the sidecars' units, when known and shared
    errors_given: bool = True  # False: no sigma_err, the errors come from the residuals' scatter
    systematics: dict = dataclasses.field(default_factory=dict)  # discreteness systematic (inverse.discreteness)

    @property
    def fabric(self) -> Fabric:
        return Fabric(**{k: jax.device_put(v) for k, v in self.moments.items()})  # (jnp.asarray compiles a copy)

    def predict(self, x, depths=None, dataset: int = 0):
        """The fitted model of one dataset's measured component (sigma_yy, ...; a joint fit's ``dataset``-th), shape
        (len(depths), len(x)), at the resolution the fit used: s sigma_yy(fabric, scene, x - x0, depth)
        + b_depth, x0 moving the load as the fit did (:meth:`~fabricfit.scenes.Scene.offset`). ``depths`` defaults to
        that dataset's fitted depths; with per-depth baselines only those depths have a baseline, so no others are
        allowed. Drawn by the fit's own compiled program (:mod:`fabricfit.inverse.curves`): after a fit in this
        process, a grid of any size compiles nothing."""
        return predicted(self, x, depths, dataset)

    def total_errors(self) -> dict:
        """Name -> sqrt(error^2 + s^2): the statistical error and the discreteness systematic s of
        :attr:`systematics` combined (the error alone where there is none)."""
        return total_errors(self.errors, self.systematics)

    def compare(self, fabric: Fabric) -> dict:
        """The fit against a known fabric (e.g. the moments measured from a packing's contacts):
        name -> (known, fitted, standard error) for kb1/kb0, kb3/kb0 and r = k0/(k0 + kb0) (the
        uniform k_perp/k_par ratio of :meth:`Fabric.with_ratio`; 2/3 for incompressible grains).
        :meth:`agreement` tests them jointly."""
        f = _known(fabric)
        m, e, C = self.moments, self.moment_errors, np.asarray(self.moment_covariance)
        out = {"kb1": (float(f.kb1), m["kb1"], e["kb1"]), "kb3": (float(f.kb3), m["kb3"], e["kb3"])}
        # r = k0 / (k0 + kb0) with kb0 = 1: dr/dk0 = 1/(1 + k0)^2 (kb0 is fixed at 1)
        r_fit = m["k0"] / (m["k0"] + m["kb0"])
        k0 = FIELDS.index("k0")
        r_err = self.errors["r"] if "r" in self.errors else float(np.sqrt(max(C[k0, k0], 0.0))) / (1 + m["k0"]) ** 2
        out["r"] = (float(f.k0) / (float(f.k0) + 1.0), r_fit, r_err)
        return out

    def agreement(self, fabric: Fabric) -> dict:
        """The joint test of a known fabric under the fit's covariance: chi^2 = d^T C^-1 d over the quantities of
        :meth:`compare` (kb1/kb0, kb3/kb0, r) that the fit determines (a finite, non-zero error: fixed and
        undetermined ones are left out), d = fitted - known, C their covariance by the delta method from
        ``moment_covariance``, summed over the principal directions of their correlation whose eigenvalue exceeds
        :data:`AGREEMENT_CUT` of the largest: along a poorly determined combination the fit's valley is curved and
        the linear covariance does not describe it (test it with :func:`fabricfit.profile` or
        :func:`fabricfit.sample`). Returns {"chi2", "dof", "p_value", "parameters", "left_out" (directions),
        "chi2_all" (every direction)}; a p-value below ~0.01 says the fit and the known fabric disagree beyond the
        errors, which per-parameter differences can hide."""
        from .analysis import chi2_tail

        m, C8 = self.moments, np.asarray(self.moment_covariance, dtype=float)
        i = {n: FIELDS.index(n) for n in ("k0", "kb0", "kb1", "kb3")}
        k0, kb0 = m["k0"], m["kb0"]
        J = np.zeros((3, 8))  # d(kb1, kb3, r)/d(moments): kb0 is the normalisation (1 in a fit's moments)
        J[0, i["kb1"]], J[1, i["kb3"]] = 1.0, 1.0
        J[2, i["k0"]], J[2, i["kb0"]] = kb0 / (k0 + kb0) ** 2, -k0 / (k0 + kb0) ** 2
        cmp = self.compare(fabric)
        names = ["kb1", "kb3", "r"]
        d = np.array([cmp[n][1] - cmp[n][0] for n in names])
        errs = np.array([cmp[n][2] for n in names])
        keep = np.isfinite(errs) & (errs > 0)
        if not keep.any():
            raise ValueError("agreement: the fit determines none of kb1, kb3, r (each is fixed or undetermined)")
        with np.errstate(invalid="ignore"):
            C = J @ np.where(np.isfinite(C8), C8, 0.0) @ J.T
        Ck, dk = C[np.ix_(keep, keep)], d[keep]
        s = np.sqrt(np.diag(Ck))
        w, V = np.linalg.eigh(Ck / np.outer(s, s))  # the correlation's principal directions
        well = w > AGREEMENT_CUT * w.max()
        z = V.T @ (dk / s)
        chi2 = float(np.sum(z[well] ** 2 / w[well]))
        dof = int(well.sum())
        return {"chi2": chi2, "dof": dof, "p_value": chi2_tail(chi2, dof),
                "parameters": [n for n, k in zip(names, keep) if k], "left_out": int((~well).sum()),
                "chi2_all": float(np.sum(z**2 / np.maximum(w, 1e-300)))}  # fmt: skip

    def report(self) -> str:
        """A text report in the spirit of lmfit's fit_report."""
        imposed = getattr(family(self.family), "imposed", "") if self.family in FAMILIES else ""  # k = 2 kb
        if self.errors_given:
            chi = [f"    chi-square         = {self.chi2:.6g}", f"    degrees of freedom = {self.dof}",
                   f"    reduced chi-square = {self.reduced_chi2:.6g}"]  # fmt: skip
        else:
            chi = [
                f"    degrees of freedom = {self.dof}",
                f"    errors             = from the residuals' scatter (no sigma_err; scaled by chi^2/dof = "
                f"{self.reduced_chi2:.3g}): chi^2 tests nothing here",
            ]
        lines = [
            "[[Fit]]",
            f"    family             = {self.family}"
            + (f"  ({imposed}: imposed by the family, not fitted)" if imposed else ""),
            f"    scene              = {self.scene}",
            *(
                [f"    units              = {'; '.join(f'{k}: {v}' for k, v in self.units.items())}"]
                if self.units
                else []
            ),
            f"    solver             = {self.solver}  (status: {self.status}, {self.steps} steps, {self.starts} "
            f"starts, agree: {self.starts_agree})",
            *chi,
            *(
                (
                    f"      dataset {d['label']:10s} chi-square {d['chi2']:.6g} over {d['n_points']} points, "
                    f"reduced {d['reduced_chi2']:.4g}  ({_scene_words(d['scene'])})"
                )
                if self.errors_given
                else (
                    f"      dataset {d['label']:10s} residual sum of squares {d['chi2']:.6g} over {d['n_points']} "
                    f"points  ({_scene_words(d['scene'])})"
                )
                for d in (self.datasets if len(self.datasets) > 1 else [])
            ),
            f"    admissibility margin = {self.admissibility_margin:.3g}  (the fabric's scale-free distance to the "
            "admissible boundary, where a contact density >= 0 with these moments ceases to exist; < 0 outside)"
            + ("  (AT THE BOUNDARY: errors are one-sided)" if self.at_boundary else ""),
            "[[Variables]]",
        ]
        for n in self.names:
            lo, hi = self.intervals[n]
            if np.isfinite(self.errors[n]):
                lines.append(
                    f"    {n:14s} = {self.values[n]: .8g} +/- {self.errors[n]:.3g}   (1-sigma interval [{lo:.6g}, "
                    f"{hi:.6g}])"
                )
            elif np.isnan(self.errors[n]):
                lines.append(f"    {n:14s} = {self.values[n]: .8g} +/- nan   (no uncertainty: the fit found no answer)")
            else:
                lines.append(
                    f"    {n:14s} = {self.values[n]: .8g} +/- inf   (not determined, see below: "
                    f"fabricfit.profile(data, {n!r}, ...) "
                    "gives the values the data allow)"
                )
        lines.append("[[Moments]] (delta method; inf: changes along a direction the data do not determine)")
        for n in FIELDS:
            lines.append(f"    {n:14s} = {self.moments[n]: .8g} +/- {self.moment_errors[n]:.3g}")
        lines.append("[[Correlations]] (|C| > 0.1)")
        c = np.asarray(self.correlation)
        for i in range(len(self.names)):
            for j in range(i + 1, len(self.names)):
                if abs(c[i, j]) > 0.1:
                    lines.append(f"    C({self.names[i]}, {self.names[j]}) = {c[i, j]: .4f}")
        c = self.consistency
        if c:
            lines.append(
                f"[[Consistency]] (leave one {c['groups']} out; T ~ chi^2(dof) under the model; Bonferroni p = "
                f"{c['p_bonferroni']:.3g}: {'consistent' if c['consistent'] else 'INCONSISTENT'} at {c['alpha']:g})"
            )
            for lab, T, k, pv in zip(c["labels"], c["statistic"], c["dof"], c["p_values"]):
                lines.append(f"    {c['groups']} {lab:>10s}: T = {T:8.3g}  dof {k}  p = {pv:.3g}")
        from .continuum import best_words  # the study's ranking of second experiments (no compile)

        lines += report_lines(self, best_words)  # [[Model error: discreteness]] (shared with Posterior.report)
        if self.undetermined:
            lines.append("[[Not determined by these data]]")
            lines += [f"    {u}" for u in self.undetermined]
        for w in self.warnings:
            lines.append(f"[[Warning]] {w}")
        return "\n".join(lines)

    def to_json(self) -> str:
        """Standard JSON (no ``Infinity``/``NaN`` tokens): a non-finite number is written as the string
        ``"inf"``, ``"-inf"`` or ``"nan"`` (an infinite error: a direction the data do not determine);
        :meth:`from_json` reads them back as floats."""
        return json.dumps(finite_json(dataclasses.asdict(self)), indent=1, allow_nan=False)

    @classmethod
    def from_json(cls, text) -> "FitResult":
        """A result from :meth:`to_json`'s text, or from the path of a file holding it (``fabricfit fit --out``).

        Parameters
        ----------
        text : str or os.PathLike
            The JSON text, or a path (a ``pathlib.Path``, or a string that is not JSON: no leading ``{``).

        Returns
        -------
        FitResult
        """
        import pathlib

        if isinstance(text, pathlib.PurePath) or (isinstance(text, str) and not text.lstrip().startswith("{")):
            path = pathlib.Path(text)
            if not path.is_file():
                raise ValueError(f"FitResult.from_json: {str(text)[:80]!r} is neither JSON text nor a file")
            text = path.read_text()
        return cls(**_from_finite_json(json.loads(text)))


_NONFINITE = {"inf": float("inf"), "-inf": float("-inf"), "nan": float("nan")}


def finite_json(v):
    """``v`` with every non-finite float replaced by its string (see :meth:`FitResult.to_json`)."""
    if isinstance(v, float) and not np.isfinite(v):
        return "nan" if np.isnan(v) else ("inf" if v > 0 else "-inf")
    if isinstance(v, dict):
        return {k: finite_json(u) for k, u in v.items()}
    if isinstance(v, (list, tuple)):
        return [finite_json(u) for u in v]
    return v


#: the fields whose strings are text (names, labels, messages), never an encoded non-finite number: a dataset
#: named "nan" or "inf" keeps its name through :meth:`FitResult.to_json` and back
TEXT_FIELDS = frozenset(
    ("family", "solver", "status", "names", "warnings", "undetermined", "label", "labels", "worst", "groups",
     "parameters", "type", "base", "versions", "message", "regime", "notes", "source", "none")
)  # fmt: skip


def _from_finite_json(v, text=False):
    """Inverse of :func:`finite_json`: the strings "inf", "-inf", "nan" back to floats, except inside the
    :data:`TEXT_FIELDS` (at any depth), whose strings stay strings."""
    if isinstance(v, str) and not text and v in _NONFINITE:
        return _NONFINITE[v]
    if isinstance(v, dict):
        return {k: _from_finite_json(u, text or k in TEXT_FIELDS) for k, u in v.items()}
    if isinstance(v, list):
        return [_from_finite_json(u, text) for u in v]
    return v


@functools.lru_cache(maxsize=1)
def versions():
    from importlib.metadata import PackageNotFoundError, version

    out = {"jax": jax.__version__, "numpy": np.__version__}
    for pkg in ("fabricfit", "optax", "optimistix"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover - not installed
            pass
    return out


def _scene_words(d) -> str:
    """A dataset's scene in a few words (its kind, size, angle and sensor), or its type if it cannot be read."""
    try:
        return scene_from_dict(d).describe()
    except (ValueError, TypeError):
        return str((d or {}).get("type"))


#: the correlation eigenvalue, relative to the largest, below which :meth:`FitResult.agreement` leaves a direction
#: out (relative singular value ~0.03: the poorly determined combinations the report warns about)
AGREEMENT_CUT = 1e-3


def _known(fabric) -> Fabric:
    """The known fabric of :meth:`FitResult.compare`, normalised to kb0 = 1; one-line ValueError for none."""
    if fabric is None:
        raise ValueError(
            'compare: no known fabric (a sidecar\'s "fabric": null gives None): pass a Fabric, e.g. '
            "ff.Fabric.with_ratio(r, kb1=..., kb3=...) or the contacts' moments (fabricfit fabric)"
        )
    if not isinstance(fabric, Fabric):
        raise ValueError(f"compare: expected a fabricfit Fabric, got {type(fabric).__name__}")
    return fabric.scale(1.0 / float(fabric.kb0))
