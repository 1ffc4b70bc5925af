"""The fabric of contacts: the eight moments per unit area of a region, each contact once, with their errors.

The normalisation of :meth:`fabricfit.Fabric.from_contacts` (PHYSICS.md): mu_Q = (1/A) sum_c k_perp |D_c|^2
delta(a - a_c), mu_P = (1/A) sum_c (k_par - k_perp) |D_c|^2 delta(a - a_c), A the region's area and a contact
counted when its branch's midpoint lies in the region.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from .grains import Contacts, Region


def _moment_terms(contacts: Contacts, region: Region, ratio):
    """Per contact counted in ``region`` (its branch's midpoint inside), its eight moments (C, 8) as
    :meth:`~fabricfit.Fabric.from_contacts` weighs it, per unit area of the region (the fabric is their sum),
    and each contact's k_perp/k_par."""
    from ..fabric import FIELDS, Fabric

    mid = contacts.contact_point() + 0.5 * contacts.branch
    keep = region.holds(mid[:, 0], mid[:, 1])
    d = contacts.branch[keep]
    if contacts.has_stiffness:
        kp, kt = contacts.kn[keep], contacts.kt[keep]
    else:
        kp, kt = np.ones(d.shape[0]), np.full(d.shape[0], float(ratio))
    one = lambda v: np.asarray(v, float)[:, None]  # noqa: E731  (a trailing axis of one contact: no sum)
    each = Fabric.from_contacts(one(np.arctan2(d[:, 1], d[:, 0])), one(kp), one(kt), one(np.hypot(d[:, 0], d[:, 1])),
                                region.area, check=False)  # fmt: skip
    return np.stack([np.asarray(getattr(each, k)) for k in FIELDS], 1), kt / kp


@dataclasses.dataclass(frozen=True)
class ContactFabric:
    """The fabric measured from contacts: ``fabric`` (the eight moments per unit area), their covariance
    ``cov`` (8, 8) and ``errors`` (dict), the uniform ratio ``r`` = k_perp/k_par when every contact has the same
    (else None), ``n_contacts`` counted, the ``region`` and ``assumes`` (what the moments rest on, in words)."""

    fabric: object
    cov: np.ndarray
    errors: dict
    r: float | None
    n_contacts: int
    region: Region
    assumes: str
    uncertainty: str

    def to_dict(self) -> dict:
        """The sidecar's ``fabric`` block (the eight moments) and its ``fabric_measurement`` companion."""
        return {"fabric": self.fabric.to_dict(),
                "fabric_measurement": {"errors": self.errors, "r": self.r, "n_contacts": self.n_contacts,
                                       "region": dataclasses.asdict(self.region), "assumes": self.assumes,
                                       "uncertainty": self.uncertainty}}  # fmt: skip


def check_alike(realisations, ratio) -> None:
    """One-line ValueError unless every realisation has the stiffness columns or none has, and ``ratio`` (the
    geometric fabric's k_perp/k_par) is given only for contacts without them, in [0, 1)."""
    first = realisations[0]
    for c in realisations[1:]:
        if c.has_stiffness != first.has_stiffness:
            a, b = ("has", "lacks") if c.has_stiffness else ("lacks", "has")
            raise ValueError(f"{c.source} {a} the stiffness columns kn, kt and {first.source} {b} them: give "
                             "realisations alike")  # fmt: skip
    if first.has_stiffness and ratio is not None:
        raise ValueError("the contacts carry their stiffnesses (kn, kt): give no ratio (--ratio is for contacts "
                         "without them)")  # fmt: skip
    if ratio is not None and not (0 <= float(ratio) < 1):
        raise ValueError(f"ratio k_perp/k_par must lie in [0, 1), got {ratio}")


def contact_fabric(realisations, region: Region | None = None, ratio=None) -> ContactFabric:
    """The fabric of the contacts (:meth:`~fabricfit.Fabric.from_contacts`'s normalisation: each contact once, per
    unit area of ``region``, default :meth:`Region.interior`), pooled over ``realisations`` (a list of
    :class:`~fabricfit.io.grains.Contacts` of the same grains). With stiffnesses kn, kt: mu_Q ~ kt |D|^2,
    mu_P ~ (kn - kt)|D|^2. Without them the geometric fabric: every contact k_par = 1 (the stiffness unit) and
    k_perp = ``ratio`` (needed). Errors: the covariance over realisations (>= 2) or, for one snapshot, the Poisson
    bootstrap's over contacts in closed form (sum of t t^T: contacts independent, an underestimate where
    neighbouring contacts are correlated)."""
    from ..fabric import FIELDS, Fabric

    realisations = list(realisations)
    check_alike(realisations, ratio)
    first = realisations[0]
    if not first.has_stiffness:
        if ratio is None:
            raise ValueError("the contacts carry no stiffnesses (kn, kt): give the ratio k_perp/k_par (--ratio) for "
                             "the geometric fabric")  # fmt: skip
    region = region or Region.interior(first.grains)
    per, all_terms, all_ratios = [], [], []
    for c in realisations:
        t, r = _moment_terms(c, region, ratio)
        if t.shape[0] == 0:
            box = ", ".join(f"{float(v):.6g}" for v in dataclasses.astuple(region))
            raise ValueError(f"{c.source}: no contact's midpoint lies in the region x0,x1,y0,y1 = {box}")
        per.append(t.sum(0))
        all_terms.append(t)
        all_ratios.append(r)
    R = len(realisations)
    mean = np.mean(per, axis=0)
    if R >= 2:
        cov = np.cov(np.stack(per), rowvar=False, ddof=1) / R
        uncertainty = f"the spread of {R} realisations (standard error of their mean)"
    else:
        t = all_terms[0]
        cov = t.T @ t
        uncertainty = "Poisson bootstrap over contacts, in closed form (contacts taken as independent)"
    ratios = np.concatenate(all_ratios)
    r = float(ratios[0]) if np.ptp(ratios) <= 1e-12 * max(1.0, abs(ratios[0])) else None
    names = FIELDS
    fab = Fabric(**{k: float(v) for k, v in zip(names, mean)})
    if first.has_stiffness:
        assumes = "contact stiffnesses kn, kt from the file"
    else:
        assumes = f"the geometric fabric: every contact k_par = 1, k_perp = {float(ratio)} (no stiffnesses given)"
    errors = {k: float(math.sqrt(max(cov[n, n], 0.0))) for n, k in enumerate(names)}
    n_counted = int(sum(t.shape[0] for t in all_terms))
    return ContactFabric(fab, cov, errors, r, n_counted, region, assumes, uncertainty)
