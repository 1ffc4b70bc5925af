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
    """The fabric measured from contacts (:func:`contact_fabric`): the eight moments, their errors, what they rest on.

    Attributes
    ----------
    fabric : Fabric
        The eight moments per unit area of ``region`` (the mean over the realisations).
    cov : numpy.ndarray
        (8, 8): their covariance, in the order ``k0 k1 k2 kb0 kb1 kb2 kb3 kb4``.
    errors : dict
        Moment name -> its standard error (the square root of ``cov``'s diagonal).
    r : float or None
        The ratio k_perp/k_par when every contact counted has the same, else None.
    n_contacts : int
        The contacts counted (their branch's midpoint in ``region``), over all realisations.
    region : Region
        The region the moments are per unit area of.
    assumes : str
        What the moments rest on, in words (the file's stiffnesses, or the geometric fabric's ratio).
    uncertainty : str
        How the errors were estimated, in words (the realisations' spread, or the Poisson bootstrap).
    """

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
    """The fabric of the contacts in ``region``, pooled over ``realisations``, with its covariance.

    :meth:`~fabricfit.Fabric.from_contacts`'s normalisation: each contact once (counted when its branch's midpoint
    lies in the region), per unit area of ``region``. With stiffnesses kn, kt: mu_Q ~ kt |D|^2,
    mu_P ~ (kn - kt) |D|^2. Without them the geometric fabric: every contact k_par = 1 (the stiffness unit) and
    k_perp = ``ratio``. Errors: the covariance over realisations (>= 2) or, for one snapshot, the Poisson bootstrap's
    over contacts in closed form (sum of t t^T: contacts independent, an underestimate where neighbouring contacts
    are correlated).

    Parameters
    ----------
    realisations : iterable of Contacts
        :class:`~fabricfit.io.grains.Contacts` of the same grains (snapshots, realisations), all with stiffnesses
        or none.
    region : Region, optional
        Default :meth:`Region.interior` of the first realisation's grains.
    ratio : float, optional
        k_perp/k_par in [0, 1) of the geometric fabric: needed for contacts without stiffnesses, refused with them.

    Returns
    -------
    ContactFabric
        The mean moments, their covariance and errors, and what they rest on.
    """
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
