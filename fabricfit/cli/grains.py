"""The commands on grain-level data: ``profiles`` (coarse-grained stress profiles) and ``fabric`` (the contacts'
moments), from a grains table and one or more contact tables (:mod:`fabricfit.io.grains`), LAMMPS dumps
(:mod:`fabricfit.io.lammps`), MercuryDPM output (:mod:`fabricfit.io.mercury`) or PeGS2's (:mod:`fabricfit.io.pegs`)."""

from __future__ import annotations

import argparse
import json
import math
import os

import numpy as np

from ..io.coarse import COMPONENTS, profiles_from_contacts
from ..io.contact_fabric import contact_fabric
from ..io.csv import read_once
from ..io.grains import Region, incremental, read_contacts, read_grains
from ..io.pegs import SENSES
from ..kernels import SHAPES, Kernel

#: the relative gap between the force a depth passes and the load's F_y that is flagged: a network solved exactly
#: passes the load to ~1e-12, a relaxed DEM packing's incremental response to ~1e-4; gravity without --reference or
#: a band leaving the packing are off by O(1)
BALANCE_TOL = 1e-3
FORMATS = ("table", "lammps", "mercury", "pegs")


def add_arguments(sub, common) -> None:
    """The ``profiles`` and ``fabric`` subcommands."""
    pr = sub.add_parser(
        "profiles",
        parents=[common],
        help="coarse-grained stress profiles from grains and contact forces",
        description="Coarse-grain the contact forces (Goldhirsch 2010) into stress profiles at depths below the "
        "loaded grain: the contact part of the stress along each branch vector, the sensor kernel along x and the "
        "line y = depth (or a band). Several CONTACTS files (snapshots, realisations) are averaged and give the "
        "uncertainties. Writes a fabricfit CSV and sidecar (the kernel, the load, the fabric of the same contacts).",
    )
    _inputs(pr)
    pr.add_argument("--load-grain", required=True, type=int, metavar="ID", help="id of the grain the force acts on")
    pr.add_argument("--depths", required=True, metavar="D1,D2,...", help="depths below the loaded grain's centre")
    pr.add_argument("--kernel", choices=SHAPES, default="box", help="sensor kernel along x (default box)")
    pr.add_argument("--width", type=float, default=None,
                    help="the kernel's width: box, tent full width; gaussian standard deviation; lucy support radius; "
                    "disk radius (default: one mean grain diameter; the disk: one mean radius)")  # fmt: skip
    pr.add_argument("--band", type=float, default=None,
                    help="height of the depth band (default 0, the line, for sigma_yy and sigma_xy; one mean grain "
                    "diameter for sigma_xx and pressure)")  # fmt: skip
    pr.add_argument("--component", choices=COMPONENTS, default="sigma_yy", help="stress component (default sigma_yy)")
    pr.add_argument("--x", default=None, metavar="X1,X2,...|START:STOP:STEP",
                    help="positions from the origin, e.g. --x=-2,0,2 (default: every mean diameter)")  # fmt: skip
    pr.add_argument("--origin", default=None, metavar="X,Y",
                    help="the origin in the files' frame (default: the loaded grain's centre)")  # fmt: skip
    pr.add_argument("--out", default=None, help="write the profiles CSV here (and its sidecar beside it, .json)")
    pr.set_defaults(func=profiles)
    fa = sub.add_parser(
        "fabric",
        parents=[common],
        help="the fabric moments of contacts (with errors)",
        description="The eight fabric moments k0..k2, kb0..kb4 per unit area of a region, each contact once: with "
        "stiffnesses kn, kt the paper's weights (mu_Q ~ kt |D|^2, mu_P ~ (kn - kt) |D|^2), without them the geometric "
        "fabric for a given --ratio; errors over realisations or by the contacts' Poisson bootstrap.",
    )
    _inputs(fa)
    fa.add_argument("--out", default=None, help="write the moments and their errors as JSON here")
    fa.set_defaults(func=fabric)


def _inputs(p) -> None:
    p.add_argument("grains", help="grains table id,x,y,radius (CSV); with --format lammps a dump custom of atoms, "
                   "mercury a MercuryDPM .data file, pegs PeGS2's particle_positions.txt")  # fmt: skip
    p.add_argument("contacts", nargs="+", help="contact table(s) i,j,fx,fy[,bx,by][,kn,kt] (CSV); with --format "
                   "lammps dump local file(s) of pairs, mercury .fstat file(s), pegs Adjacency_list.txt file(s); "
                   "several are averaged (realisations)")  # fmt: skip
    p.add_argument("--format", choices=FORMATS, default="table",
                   help="table (default): the generic CSV tables; lammps: text dumps; mercury: MercuryDPM .data and "
                   ".fstat; pegs: PeGS2's text output (docs/measurements.md)")  # fmt: skip
    p.add_argument("--lammps-columns", default=None, metavar="NAME=LABEL[+LABEL],...",
                   help="the pairs dump's labels for i, j, fx, fy, bx, by, kn, kt (docs/measurements.md)")  # fmt: skip
    p.add_argument("--timestep", "--time", "--frame", dest="timestep", default=None, metavar="SNAPSHOT", action=_Typed,
                   help="the snapshot to read: the LAMMPS timestep, the MercuryDPM time, the PeGS frame "
                   "(default: the last; with mercury and pegs the grains file's last, which each contacts file "
                   "must have)")  # fmt: skip
    p.add_argument("--reference", nargs="+", default=None, metavar="UNLOADED",
                   help="the unloaded state's contacts (one file, or one per CONTACTS file): the incremental response "
                   "(loaded minus unloaded) is coarse-grained, so gravity and the preparation drop out; with "
                   "mercury the grains file must hold the reference's snapshot too (its positions)")  # fmt: skip
    p.add_argument("--reference-timestep", "--reference-time", "--reference-frame", dest="reference_timestep",
                   default=None, metavar="SNAPSHOT", action=_Typed,
                   help="the reference's snapshot, as --timestep (default: the last of its file)")  # fmt: skip
    p.add_argument("--tangential", choices=SENSES, default=None,
                   help="with --format pegs: the tangential forces' rotational sense (default: found from the grains' "
                   "force balance; fabricfit.io.pegs)")  # fmt: skip
    p.add_argument("--pair-tolerance", type=float, default=None, metavar="REL",
                   help="with --format mercury or pegs: how far a contact's two listed sides may disagree, "
                   "relative to the largest force (default 1e-6 for mercury; 0.5 for pegs, which fits each grain "
                   "apart); they are averaged")  # fmt: skip
    p.add_argument("--y-up", action="store_true", help="y points up in the files (image or lab coordinates)")
    p.add_argument("--ratio", type=float, default=None,
                   help="k_perp/k_par for the geometric fabric (contacts without kn, kt)")  # fmt: skip
    p.add_argument("--region", default=None, metavar="X0,X1,Y0,Y1",
                   help="the fabric's region, the files' frame (default: centres' box less 2 diameters)")  # fmt: skip


class _Typed(argparse.Action):
    """Stores the value and, as ``<dest>_flag``, the flag the user typed (--time, --frame or --timestep): the
    messages name it."""

    def __call__(self, parser, namespace, values, option_string=None):
        setattr(namespace, self.dest, values)
        setattr(namespace, f"{self.dest}_flag", option_string)


def _flag(args, dest):
    return getattr(args, f"{dest}_flag", None) or "--" + dest.replace("_", "-")


def _numbers(text, flag, n=None):
    fields = text.split(",")
    if len(fields) > 1 and not all(v.strip() for v in fields):
        raise ValueError(f"{flag}: an empty field in {text!r} (expected comma-separated numbers)")
    try:
        vals = [float(v) for v in fields if v.strip()]
    except ValueError:
        raise ValueError(f"{flag}: expected comma-separated numbers, got {text!r}") from None
    if not vals or (n is not None and len(vals) != n) or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"{flag}: expected {n or 'one or more'} finite numbers, got {text!r}")
    return vals


def _positions(text):
    if text is None:
        return None
    if ":" in text:
        parts = text.split(":")
        if len(parts) != 3:
            raise ValueError(f"--x: expected START:STOP:STEP, got {text!r}")
        a, b, s = _numbers(",".join(parts), "--x", 3)
        if s <= 0 or b <= a or (b - a) / s > 1e6:
            raise ValueError(f"--x: need STOP > START, STEP > 0 and at most 1e6 positions, got {text!r}")
        return a + s * np.arange(int(math.floor((b - a) / s + 1e-9)) + 1)
    return np.asarray(_numbers(text, "--x"))


def _snapshot(text, fmt, flag):
    """--timestep's text as the format's snapshot: an integer (LAMMPS timestep, PeGS frame) or a time (MercuryDPM)."""
    if text is None:
        return None
    try:
        v = float(text) if fmt == "mercury" else int(text)
        if math.isfinite(v):
            return v
    except ValueError:
        pass
    what = {"lammps": "an integer timestep", "pegs": "an integer frame", "mercury": "a finite time"}[fmt]
    raise ValueError(f"{flag}: expected {what} with --format {fmt}, got {text!r}")


def _read_sided(args, refs):
    """--format mercury or pegs: the grains at --timestep (default: the grains file's last), every contacts file
    at the same snapshot, a note per file of what the reading dropped and decided."""
    from ..io import mercury, pegs

    tol = {} if args.pair_tolerance is None else {"tolerance": args.pair_tolerance}
    step = _snapshot(args.timestep, args.format, _flag(args, "timestep"))
    ref_step = _snapshot(args.reference_timestep, args.format, _flag(args, "reference_timestep"))
    if args.format == "mercury":
        if step is None:
            step = mercury.data_snapshots(args.grains)[-1][0]
        grains = mercury.read_data(args.grains, time=step, y_up=args.y_up)
        loaded = [mercury.read_fstat(c, grains, time=step, y_up=args.y_up, **tol) for c in args.contacts]
        unloaded = [_mercury_reference(args, c, ref_step, tol) for c in refs]
    else:
        if args.y_up:
            raise ValueError("--y-up: PeGS's files are in the image frame, y down already (fabricfit's depth)")
        if step is None:
            step = pegs.frames(args.grains)[-1]
        grains = pegs.read_positions(args.grains, frame=step)
        read = lambda path, s: pegs.read_adjacency(path, grains, frame=s, tangential=args.tangential, **tol)  # noqa: E731
        loaded = [read(c, step) for c in args.contacts]
        unloaded = [read(c, ref_step) for c in refs]
    for c in loaded + unloaded:
        print(f"note: {c.source}: {c.note()}")
    senses = {c.source: c.tangential for c in loaded + unloaded if getattr(c, "tangential", None) is not None}
    if len(set(senses.values())) > 1:
        raise ValueError(f"the files' tangential senses differ ({', '.join(f'{k}: {v}' for k, v in senses.items())}): "
                         "pass --tangential")  # fmt: skip
    return grains, loaded, unloaded


def _mercury_reference(args, path, time, tol):
    """A reference .fstat on the grains file's snapshot at its own time (default: the .fstat's last): the loaded
    snapshot's centres are not the reference's (its overlaps differ by the load's increment)."""
    from ..io import mercury

    if time is None:
        time = mercury.fstat_snapshots(path)[-1][0]
    try:
        grains = mercury.read_data(args.grains, time=time, y_up=args.y_up)
    except ValueError as exc:
        raise ValueError(f"{exc} (the grains file's snapshot at the reference {path}'s time {time:g}: the "
                         "grains file must hold it too)") from None  # fmt: skip
    return mercury.read_fstat(path, grains, time=time, y_up=args.y_up, **tol)


def _read(args):
    refs = args.reference or []
    if refs and len(refs) not in (1, len(args.contacts)):
        raise ValueError(f"--reference: give one file or one per contacts file ({len(args.contacts)}), got {len(refs)}")
    if args.lammps_columns is not None and args.format != "lammps":
        raise ValueError("--lammps-columns goes with --format lammps")
    if args.tangential is not None and args.format != "pegs":
        raise ValueError("--tangential goes with --format pegs")
    if args.pair_tolerance is not None and args.format not in ("mercury", "pegs"):
        raise ValueError("--pair-tolerance goes with --format mercury or pegs")
    if args.pair_tolerance is not None and not (math.isfinite(args.pair_tolerance) and args.pair_tolerance >= 0):
        raise ValueError(f"--pair-tolerance: expected a finite number >= 0, got {args.pair_tolerance:g}")
    with read_once():  # the snapshot readers scan and read each file: once per command
        return _read_files(args, refs)


def _read_files(args, refs):
    if args.format == "lammps":
        from ..io import lammps

        columns = None if args.lammps_columns is None else lammps.parse_columns(args.lammps_columns)
        step = _snapshot(args.timestep, "lammps", _flag(args, "timestep"))
        ref_step = _snapshot(args.reference_timestep, "lammps", _flag(args, "reference_timestep"))
        grains = lammps.read_atoms(args.grains, timestep=step, y_up=args.y_up)
        read = lambda path, step: lammps.read_pairs(path, grains, columns=columns, timestep=step, y_up=args.y_up)  # noqa: E731
        loaded = [read(c, step) for c in args.contacts]
        unloaded = [read(c, ref_step) for c in refs]
    elif args.format in ("mercury", "pegs"):
        grains, loaded, unloaded = _read_sided(args, refs)
    else:
        for dest in ("timestep", "reference_timestep"):
            if getattr(args, dest) is not None:
                raise ValueError(f"{_flag(args, dest)} goes with --format lammps, mercury or pegs")
        grains = read_grains(args.grains, y_up=args.y_up)
        loaded = [read_contacts(c, grains, y_up=args.y_up) for c in args.contacts]
        unloaded = [read_contacts(c, grains, y_up=args.y_up) for c in refs]
    if unloaded:  # the response to the load; the fabric is the unloaded packing's
        return grains, [incremental(c, unloaded[k % len(unloaded)]) for k, c in enumerate(loaded)], unloaded
    return grains, loaded, None


def _region(args):
    """--region in the files' frame (with --y-up, y points up there: flipped into depth here)."""
    if args.region is None:
        return None
    x0, x1, y0, y1 = _numbers(args.region, "--region", 4)
    return Region(x0, x1, -y1, -y0) if args.y_up else Region(x0, x1, y0, y1)


def _check_inputs_and_out(args, sidecar: bool):
    """Each input once; --out (and with ``sidecar`` its .json) writable and none of the inputs."""
    import pathlib

    from ..io import check_destinations

    seen = {}
    for p in [args.grains, *args.contacts, *(args.reference or [])]:
        key = os.path.realpath(p)
        if key in seen:
            raise ValueError(f"{p}: given twice (as {seen[key]!r}): each file once (a realisation counts once)")
        seen[key] = p
    if args.out:
        outs = [args.out] + ([str(pathlib.Path(args.out).with_suffix(".json"))] if sidecar else [])
        check_destinations(*outs)
        for o in outs:
            if os.path.realpath(o) in seen:
                raise ValueError(f"{o} (an output) is the input {seen[os.path.realpath(o)]}")


def profiles(args) -> int:
    _check_inputs_and_out(args, sidecar=True)
    if args.out and args.out.lower().endswith(".json"):
        raise ValueError("--out: the profiles are a CSV (the sidecar .json is written beside it)")
    grains, realisations, reference = _read(args)
    width = args.width
    if width is None:
        width = grains.diameter / 2 if args.kernel == "disk" else grains.diameter
    kernel = Kernel(args.kernel, width)
    origin = None if args.origin is None else _numbers(args.origin, "--origin", 2)  # the files' frame
    if origin is not None and args.y_up:
        origin = [origin[0], -origin[1]]
    out = profiles_from_contacts(realisations, args.load_grain, _numbers(args.depths, "--depths"), kernel=kernel,
                                 band=args.band, component=args.component, x=_positions(args.x), origin=origin,
                                 ratio=args.ratio, region=_region(args), fabric_contacts=reference)  # fmt: skip
    F = float(np.hypot(*out.load))
    print(f"{args.component} from {sum(c.n for c in realisations)} contacts of {grains.n} grains "
          f"({len(realisations)} realisation{'s' * (len(realisations) > 1)}); {kernel.shape} kernel, width "
          f"{kernel.width:g}, band {out.band:g}; load on grain {args.load_grain}: |F| = {F:.6g}, angle "
          f"{math.atan2(out.load[0], out.load[1]):.4g} rad")  # fmt: skip
    for k, d in enumerate(out.depths):
        off = out.balance_error[k]
        flag = "" if off <= BALANCE_TOL else "  <- not the load: body forces (give --reference) or the packing's edge"
        print(f"  depth {d:g}: {out.x.size} positions, force passed {out.force_passed[:, k].mean():.6g} "
              f"({off:.1e} of |F| from F_y){flag}")  # fmt: skip
    if out.fabric is None:
        print(f"fabric: {out.fabric_note}")
    else:
        print("fabric: " + ", ".join(f"{k} {v:.4g}" for k, v in out.fabric.fabric.to_dict().items()))
    if out.band and kernel.shape != "disk":
        print(f"note: the sidecar's scene has the {kernel.shape} kernel as its sensor; the band's average in depth "
              f"(height {out.band:g}) is not modelled")  # fmt: skip
    if args.out:
        csv_path, json_path = out.write(args.out)
        print(f"wrote {csv_path} and {json_path}")
    return 0


def fabric(args) -> int:
    _check_inputs_and_out(args, sidecar=False)
    _, realisations, reference = _read(args)
    cf = contact_fabric(realisations if reference is None else reference, _region(args), args.ratio)
    print(f"fabric of {cf.n_contacts} contacts in the region x {cf.region.x0:g}..{cf.region.x1:g}, y "
          f"{cf.region.y0:g}..{cf.region.y1:g} (area {cf.region.area:g}); {cf.assumes}")  # fmt: skip
    for k, v in cf.fabric.to_dict().items():
        print(f"  {k:4s} {v: .6g} +- {cf.errors[k]:.2g}")
    print(f"  r = k_perp/k_par: {'not uniform' if cf.r is None else f'{cf.r:g}'}; errors: {cf.uncertainty}")
    if args.out:
        from ..io import atomic_path

        with atomic_path(args.out) as tmp, open(tmp, "w") as fh:
            json.dump(cf.to_dict(), fh, indent=2, allow_nan=False)
            fh.write("\n")
        print(f"wrote {args.out}")
    return 0
