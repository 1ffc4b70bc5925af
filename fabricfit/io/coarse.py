"""Coarse-grained stress of contact forces: profiles at depths, and the fabric of the same contacts.

The contact part of the coarse-grained stress (Goldhirsch 2010; Weinhart et al. 2012), compression positive,

    sigma_ab(r) = - sum_c f_a^c D_b^c int_0^1 phi(r - r_i - s D^c) ds,

with f^c the force on grain i by grain j, D^c the branch vector from i to j and phi a normalised weight in the
plane. Here phi(x, y) = K(x) w(y): K the sensor kernel along x (:class:`~fabricfit.kernels.Kernel`) and w the
band in depth: the line y = depth (``band=0``: the traction across a horizontal cut, as a row of sensors
measures it; for sigma_yy and sigma_xy) or a uniform band of height H (``band=H``); the ``disk`` kernel is the
disk of a grain (phi = 1/(pi R^2) inside radius R: the photoelastic average), not a product. Each contact's
line integral is exact: through K's distribution function for a band, at the crossing for a line, by the
segment's chord for a disk. Because K integrates to 1, int sigma_yy dx at a depth is exactly the vertical force
the contacts pass across the band's lines, which is the load where the band lies inside the packing, below the
loaded grain's centre (reported per depth as ``force_passed``). sigma_xy is the shear traction on horizontal
lines, -sum f_x D_y (...); ``pressure`` = (sigma_xx + sigma_yy)/2 (needs a band).

Vectorised NumPy over contacts and positions (no Python loop over contacts): per depth only the contacts
whose segment reaches the band take part, in chunks of at most :data:`CHUNK` contact-position pairs.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from ..kernels import Kernel
from ..response import COMPONENTS, component_of
from .contact_fabric import ContactFabric, check_alike, contact_fabric
from .grains import Contacts, Region

LINE_COMPONENTS = ("sigma_yy", "sigma_xy")  # tractions across a horizontal line: defined with band = 0
CHUNK = 1 << 22  # contact-position pairs evaluated at once


def check_component(component: str, band: float, kernel: Kernel) -> None:
    """One-line ValueError for an unknown component, or one a line (band 0) cannot measure."""
    if component not in COMPONENTS:
        raise ValueError(f"unknown component {component!r}: choose one of {', '.join(COMPONENTS)}")
    if not (math.isfinite(band) and band >= 0):
        raise ValueError(f"band must be finite and >= 0, got {band!r}")
    if kernel.shape == "disk" and band:
        raise ValueError("the disk kernel is an area average already: give no band with it")
    if component not in LINE_COMPONENTS and band == 0 and kernel.shape != "disk":
        raise ValueError(f"{component} is not a traction across a horizontal line: give a band > 0 (e.g. one grain "
                         "diameter) or the disk kernel")  # fmt: skip


def _band_fraction(y0, dy, y, band):
    """(s0, s1): the part of s in [0, 1] where y0 + s dy lies within band/2 of y (empty: s1 <= s0)."""
    h = band / 2
    flat = np.abs(dy) < 1e-300
    d = np.where(flat, 1.0, dy)
    sa, sb = (y - h - y0) / d, (y + h - y0) / d
    s0 = np.where(flat, np.where(np.abs(y0 - y) < h, 0.0, 1.0), np.clip(np.minimum(sa, sb), 0.0, 1.0))
    s1 = np.where(flat, np.where(np.abs(y0 - y) < h, 1.0, 0.0), np.clip(np.maximum(sa, sb), 0.0, 1.0))
    return s0, s1


def _line_weights(kernel, x, x0, y0, d, y, band):
    """int_0^1 K(x - x0 - s dx) w(y0 + s dy - y) ds for each (contact, position): (C, M)."""
    dx, dy = d[:, 0:1], d[:, 1:2]
    x0, y0 = x0[:, None], y0[:, None]
    X = x[None, :]
    if kernel.shape == "disk":
        R = kernel.width
        cx, cy = x0 - X, y0 - y  # the segment's start relative to the disk's centre (x, y)
        a = dx * dx + dy * dy
        b = cx * dx + cy * dy
        c = cx * cx + cy * cy - R * R
        disc = b * b - a * c
        root = np.sqrt(np.clip(disc, 0.0, None))
        s0 = np.clip((-b - root) / a, 0.0, 1.0)
        s1 = np.clip((-b + root) / a, 0.0, 1.0)
        return np.where(disc > 0, s1 - s0, 0.0) / (math.pi * R * R)
    if band == 0:  # the line y: the crossing s = (y - y0)/dy, counted on [lo, hi) (the cut just below y)
        lo, hi = np.minimum(y0, y0 + dy), np.maximum(y0, y0 + dy)
        cross = (lo <= y) & (y < hi) & (np.abs(dy) > 0)
        ds = np.where(cross, dy, 1.0)
        xc = x0 + (y - y0) / ds * dx
        return np.where(cross, kernel.density(X - xc) / np.abs(ds), 0.0)
    s0, s1 = _band_fraction(y0, dy, y, band)
    length = np.clip(s1 - s0, 0.0, None)
    if kernel.shape == "box":  # the part of [s0, s1] whose point lies in the box: exact, also for near-vertical D
        b0, b1 = _band_fraction(x0, dx, X, kernel.width)
        inside = np.clip(np.minimum(s1, b1) - np.maximum(s0, b0), 0.0, None)
        return inside / (kernel.width * band)
    u0, u1 = X - x0 - s0 * dx, X - x0 - s1 * dx
    short = np.abs(dx) * length < 1e-4 * kernel.width  # the CDF difference cancels: the midpoint rule (error ~1e-9)
    ddx = np.where(short, 1.0, dx)
    exact = (kernel.cdf(u0) - kernel.cdf(u1)) / ddx
    mid = length * kernel.density(0.5 * (u0 + u1))
    return np.where(length > 0, np.where(short, mid, exact), 0.0) / band


def _reaches(kernel, y0, dy, y, band):
    """Which contacts' segments reach the weight of depth y (a superset of those with a non-zero weight)."""
    lo, hi = np.minimum(y0, y0 + dy), np.maximum(y0, y0 + dy)
    if kernel.shape == "disk":
        h = kernel.width
    elif band == 0:
        return (lo <= y) & (y < hi)
    else:
        h = band / 2
    return (hi >= y - h) & (lo <= y + h)


def contact_stress(contacts: Contacts, depths, x, kernel: Kernel, band: float = 0.0, origin=(0.0, 0.0)) -> dict:
    """The coarse-grained stress (compression positive) at every (depth, x) of one snapshot.

    Parameters
    ----------
    contacts : Contacts
        One snapshot's contacts.
    depths, x, origin : array_like, array_like, (float, float)
        The depths (D,) and positions (M,), measured from ``origin``, a point (x, y) in the grains' frame.
    kernel, band : Kernel, float
        The weight: the sensor kernel along x, and the depth band's height (0: the line y = depth).

    Returns
    -------
    dict
        (D, M) arrays ``xx``, ``yy``, ``xy`` (xy: -sum f_x D_y ..., the shear traction on horizontal lines) and
        ``force_passed`` (D,): the vertical force the contacts pass across the weight's lines at each depth.
    """
    depths, x = np.asarray(depths, float).reshape(-1), np.asarray(x, float).reshape(-1)
    start = contacts.contact_point() - np.asarray(origin, float)[None, :]
    f, d = contacts.force, contacts.branch
    out = {c: np.zeros((depths.size, x.size)) for c in ("xx", "yy", "xy")}
    passed = np.zeros(depths.size)
    xr = np.sort(x)
    for k, y in enumerate(depths):
        sel = np.flatnonzero(_reaches(kernel, start[:, 1], d[:, 1], y, band))
        if sel.size == 0:
            continue
        passed[k] = float(np.sum(-f[sel, 1] * d[sel, 1] * _depth_mass(kernel, start[sel, 1], d[sel, 1], y, band)))
        per = max(1, CHUNK // max(x.size, 1))
        for a in range(0, sel.size, per):
            c = sel[a : a + per]
            lo = np.minimum(start[c, 0], start[c, 0] + d[c, 0]).min() - kernel.reach
            hi = np.maximum(start[c, 0], start[c, 0] + d[c, 0]).max() + kernel.reach
            if xr.size == 0 or xr[-1] < lo or xr[0] > hi:
                continue
            w = _line_weights(kernel, x, start[c, 0], start[c, 1], d[c], y, band)
            out["xx"][k] -= (f[c, 0] * d[c, 0]) @ w
            out["yy"][k] -= (f[c, 1] * d[c, 1]) @ w
            out["xy"][k] -= (f[c, 0] * d[c, 1]) @ w
    out["force_passed"] = passed
    return out


def _depth_mass(kernel, y0, dy, y, band):
    """int_0^1 w(y0 + s dy - y) ds: each contact's share of the depth weight (the x integral of its line weight)."""
    if kernel.shape == "disk":
        marginal = Kernel("disk", kernel.width)  # the disk's y-marginal has the x-marginal's form
        flat = np.abs(dy) < 1e-12 * kernel.width
        ddy = np.where(flat, 1.0, dy)
        exact = (marginal.cdf(y0 + dy - y) - marginal.cdf(y0 - y)) / ddy
        return np.where(flat, marginal.density(y0 + 0.5 * dy - y), exact)
    if band == 0:
        return np.where(np.abs(dy) > 0, 1.0 / np.where(np.abs(dy) > 0, np.abs(dy), 1.0), 0.0)
    s0, s1 = _band_fraction(y0, dy, y, band)
    return np.clip(s1 - s0, 0.0, None) / band


def applied_force(contacts: Contacts, grain_row: int):
    """The external force (F_x, F_y) on grain ``grain_row`` that its contacts balance (y down: F_y > 0 pushes in)."""
    on_i = contacts.i == grain_row
    on_j = contacts.j == grain_row
    if not (np.any(on_i) or np.any(on_j)):
        raise ValueError(f"the load grain {contacts.grains.id[grain_row]} has no contacts")
    total = contacts.force[on_i].sum(0) - contacts.force[on_j].sum(0)
    return -total


# ----------------------------------------------------------------------------- profiles from contacts
@dataclasses.dataclass(frozen=True)
class ContactProfiles:
    """Profiles of ``component`` made from contacts (:func:`profiles_from_contacts`), and the contacts' fabric.

    Attributes
    ----------
    component, kernel, band : str, Kernel, float
        The stress measured; the weight: the sensor kernel along x and the depth band's height (0: the line).
    depths, x, origin : numpy.ndarray, numpy.ndarray, tuple
        The depths (D,) and positions (M,), measured from ``origin`` (x, y) in the grains' frame.
    values, errors : numpy.ndarray, numpy.ndarray or None
        (D, M): the mean over the R realisations and its standard error (floored at a tenth of the depth's
        median; None for one snapshot).
    force_passed : numpy.ndarray
        (R, D): the vertical force the contacts pass across the weight's lines, per realisation and depth.
    load, loads, load_grain : numpy.ndarray, numpy.ndarray, int
        The force on the loaded grain (F_x, F_y), y down: the mean, and per realisation (R, 2); that grain's id.
    fabric, fabric_note : ContactFabric or None, str
        The :class:`ContactFabric` of the same contacts, or None when it cannot be measured (the note says why).
    grain_diameter, sources : float, tuple of str
        The mean grain diameter; the realisations' sources (file names).
    """

    component: str
    depths: np.ndarray
    x: np.ndarray
    values: np.ndarray
    errors: np.ndarray | None
    force_passed: np.ndarray
    load: np.ndarray
    loads: np.ndarray
    origin: tuple
    load_grain: int
    kernel: Kernel
    band: float
    fabric: ContactFabric | None
    fabric_note: str
    grain_diameter: float
    sources: tuple

    @property
    def balance_error(self) -> np.ndarray:
        """max over realisations of ``|force passed - F_y| / |F|`` per depth: ~1e-12 inside, with no body force."""
        F = np.hypot(self.loads[:, 0], self.loads[:, 1])[:, None]
        return np.max(np.abs(self.force_passed - self.loads[:, 1:2]) / F, axis=0)

    def scene(self):
        """The half-plane scene of this measurement: the measured load and its angle, its kernel as the sensor
        (``sensor_kernel``, ``sensor_width``; a band's average in depth is not modelled: :meth:`profiles` warns)."""
        from ..scenes import SCENES

        P, angle = float(np.hypot(*self.load)), float(math.atan2(self.load[0], self.load[1]))
        k = self.kernel
        return SCENES["halfplane"](force=P, angle=angle, sensor_width=k.width, sensor_kernel=k.shape)

    def measurement(self) -> dict:
        """The sidecar's ``measurement`` block: how these profiles were made."""
        return {
            "from": "contacts",
            "component": self.component,
            "kernel": self.kernel.to_dict(),
            "band": self.band,
            "origin": [float(v) for v in self.origin],
            "load_grain": int(self.load_grain),
            "load": [float(v) for v in self.load],
            "realisations": int(self.force_passed.shape[0]),
            "uncertainty": ("standard error of the mean over realisations (floored at a tenth of the depth's median)"
                            if self.errors is not None
                            else "none: one snapshot (give several contact files for errors)"),
            "force_passed": [float(v) for v in self.force_passed.mean(0)],
            "sources": list(self.sources),
            "fabric": self.fabric_note if self.fabric is None else self.fabric.to_dict()["fabric_measurement"],
        }  # fmt: skip

    def sidecar(self, name: str) -> dict:
        return {
            "name": name,
            "units": {"length": "the grains file's length unit", "force": "the contacts file's force unit"},
            "scene": self.scene().to_dict(),
            "grain_diameter": self.grain_diameter,
            "fabric": None if self.fabric is None else self.fabric.fabric.to_dict(),
            "measurement": self.measurement(),
        }

    def profiles(self, name: str = "contacts"):
        """The :class:`~fabricfit.io.Profiles` of this component (fit them with the scene of the experiment)."""
        from .profiles import Profiles

        if self.band and self.kernel.shape != "disk":
            import warnings

            warnings.warn(f"the model's sensor averages along x only: the band of height {self.band:g} these "
                          "profiles average over in depth is not modelled (an error of order band^2 d2sigma/dy2 / 24)",
                          stacklevel=2)  # fmt: skip
        side = self.sidecar(name)
        D, M = self.values.shape
        return Profiles.from_arrays(np.repeat(self.depths, M), np.tile(self.x, D), self.values.ravel(),
                                    None if self.errors is None else self.errors.ravel(), scene=self.scene(),
                                    grain_diameter=self.grain_diameter, units=side["units"], name=name,
                                    fabric=side["fabric"], meta={"measurement": side["measurement"]},
                                    component=self.component)  # fmt: skip

    def write(self, path, name: str | None = None):
        """Write :meth:`profiles` atomically: the CSV ``depth,x,<component>[,sigma_err]`` and its JSON sidecar."""
        import pathlib
        import warnings

        path = pathlib.Path(path)
        comment = (f"{self.component} coarse-grained from contacts ({self.kernel.shape} kernel, width "
                   f"{self.kernel.width:g}, band {self.band:g}); sidecar {path.with_suffix('.json').name}")  # fmt: skip
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")  # the kernel note is the command's to print
            return self.profiles(name or path.stem).to_csv(path, comments=[comment])


def profiles_from_contacts(realisations, load_grain, depths, *, kernel: Kernel, band: float | None = None,
                           component: str = "sigma_yy", x=None, origin=None, ratio=None,
                           region: Region | None = None, fabric_contacts=None) -> ContactProfiles:  # fmt: skip
    """Coarse-grained profiles of ``component`` at ``depths`` below the loaded grain, with the contacts' fabric.

    Parameters
    ----------
    realisations : iterable of Contacts
        :class:`~fabricfit.io.grains.Contacts` of the same grains, over which :func:`contact_stress` is averaged.
    load_grain, origin : int, (float, float), optional
        The id of the grain the force acts on, and the origin (x, y) of the depths and positions (default its centre).
    depths, x : array_like, array_like (optional)
        Distinct depths (one whose weight reaches above the origin or below the deepest grain centre is refused), and
        the positions (default: every mean grain diameter across the packing, a kernel's reach from its sides).
    kernel, band : Kernel, float, optional
        The sensor kernel along x; the depth weight's height (default 0, the line, for sigma_yy and sigma_xy; one
        mean grain diameter for sigma_xx and pressure).
    component : str
        The stress, of :data:`fabricfit.response.COMPONENTS`.
    ratio, region : float, Region, optional
        As :func:`contact_fabric`'s (the geometric fabric's k_perp/k_par; the region its moments are per area of).
    fabric_contacts : iterable of Contacts, optional
        Whose fabric is measured instead (the unloaded state's, for an incremental response).

    Returns
    -------
    ContactProfiles
        The profiles, their errors (R >= 2), the forces passed and the load, and :func:`contact_fabric`'s fabric.
    """
    realisations = list(realisations)
    if not realisations:
        raise ValueError("no contacts given")
    g = realisations[0].grains
    for c in realisations[1:]:
        if c.grains is not g and not np.array_equal(c.grains.id, g.id):
            raise ValueError(f"{c.source}: the realisations must share one grains table")
    check_alike(realisations, ratio)
    if band is None:
        band = 0.0 if (component in LINE_COMPONENTS or kernel.shape == "disk") else g.diameter
    check_component(component, float(band), kernel)
    band = float(band)
    try:
        row = int(g.rows_of(np.asarray([load_grain], dtype=np.int64))[0])
    except ValueError:
        raise ValueError(f"the load grain {load_grain} is not in the grains table") from None
    origin = (float(g.x[row]), float(g.y[row])) if origin is None else tuple(float(v) for v in origin)
    if len(origin) != 2 or not all(math.isfinite(v) for v in origin):
        raise ValueError(f"origin must be two finite numbers x,y, got {origin}")
    depths = np.asarray(depths, float).reshape(-1)
    if depths.size == 0 or not np.all(np.isfinite(depths)):
        raise ValueError("depths must be finite numbers, at least one")
    if np.unique(depths).size != depths.size:
        raise ValueError("depths must be distinct")
    reach_y = kernel.width if kernel.shape == "disk" else band / 2
    bottom = float(g.y.max()) - origin[1]
    for d in depths:
        if d - reach_y <= 0:
            raise ValueError(f"depth {d:g}: the weight reaches above the loaded grain's centre (depth 0): a depth must "
                             f"exceed {reach_y:g}")  # fmt: skip
        if d + reach_y >= bottom:
            raise ValueError(f"depth {d:g}: the weight reaches below the deepest grain centre (depth {bottom:g}): "
                             "the packing ends there")  # fmt: skip
    if x is None:
        lo, hi = g.x.min() - origin[0] + kernel.reach, g.x.max() - origin[0] - kernel.reach
        step = g.diameter
        x = np.arange(math.ceil(lo / step), math.floor(hi / step) + 1) * step
        if x.size < 3:
            raise ValueError("the packing is narrower than three kernel positions: give x")
    x = np.asarray(x, float).reshape(-1)
    if x.size < 3 or not np.all(np.isfinite(x)) or np.unique(x).size != x.size:
        raise ValueError("x must hold at least 3 distinct finite positions")
    left, right = g.x.min() - origin[0], g.x.max() - origin[0]
    out = (x < left - kernel.reach) | (x > right + kernel.reach)
    if out.any():  # a kernel that sees no grain would report a zero stress
        raise ValueError(f"x = {x[np.argmax(out)]:g} lies outside the packing (its grain centres span x from "
                         f"{left:.6g} to {right:.6g} about the origin)")  # fmt: skip
    fields, passed, loads = [], [], []
    for c in realisations:
        s = contact_stress(c, depths, x, kernel, band, origin)
        fields.append(component_of((s["xx"], s["yy"], s["xy"]), component))
        passed.append(s["force_passed"])
        loads.append(applied_force(c, row))
    fields = np.stack(fields)
    F = np.mean(loads, 0)
    if not F[1] > 1e-12 * max(float(np.hypot(*F)), 1e-300) or not np.isfinite(F).all():
        raise ValueError(f"the load on grain {load_grain} does not push into the packing (F = ({F[0]:.4g}, "
                         f"{F[1]:.4g}), y down): forces must be on grain i by grain j, y down (--y-up for files "
                         "whose y points up), and a reference must be the unloaded state")  # fmt: skip
    R = fields.shape[0]
    values = fields.mean(0)
    errors = fields.std(0, ddof=1) / math.sqrt(R) if R >= 2 else None
    if errors is not None:  # where every realisation agrees (no contact in reach): a tenth of the depth's median
        for k in range(errors.shape[0]):
            pos = errors[k][errors[k] > 0]
            if pos.size == 0:
                raise ValueError(f"depth {depths[k]:g}: the realisations agree exactly (the same contacts twice?): "
                                 "no spread to estimate errors from")  # fmt: skip
            errors[k] = np.maximum(errors[k], 0.1 * np.median(pos))
    fabric, note = None, ""
    try:
        fabric = contact_fabric(realisations if fabric_contacts is None else fabric_contacts, region, ratio)
    except ValueError as exc:
        note = f"not measured: {exc}"
    return ContactProfiles(component, depths, x, values, errors, np.stack(passed), F, np.stack(loads), origin,
                           int(load_grain), kernel, band, fabric, note, g.diameter,
                           tuple(c.source for c in realisations))  # fmt: skip
