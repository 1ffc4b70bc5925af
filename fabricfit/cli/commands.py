"""The commands: ``fit``, ``sample`` and ``figure1`` (each a function of the parsed arguments)."""

from __future__ import annotations

import os

from ..inverse.analysis import FAILED
from .process import checked_outputs, interruptible, write_outputs


def _headless() -> None:
    """The command line only writes figure files: the non-interactive backend (plot leaves the choice to notebooks)."""
    import matplotlib

    matplotlib.use("Agg")


def figure1(args) -> int:
    from ..io import atomic_path

    _headless()
    from ..plot import figure1

    fmt = args.out.rsplit(".", 1)[-1].lower() if "." in args.out else ""
    if fmt not in ("png", "pdf", "svg"):
        raise ValueError(f"--out must end in .png, .pdf or .svg, got {args.out!r}")
    fig = figure1()
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=args.dpi, format=fmt)
    print(f"wrote {args.out} (Fig. 1, infinite plane)")
    return 0


DEFAULT_EXAMPLE = "square45_r0.1"
# one packing, two scenes, one load cell (fabricfit fit --joint-example)
JOINT_EXAMPLE = ("square45_r0.1_frictionless", "square45_r0.1_h70")
FAMILY_HELP = "incompressible-orthotropic, orthotropic (default), rotated or general"


def _parse_fixed(items):
    fixed = {}
    for item in items or []:
        name, sep, value = item.partition("=")
        if not sep:
            raise ValueError(f"--fix takes NAME=VALUE, got {item!r}")
        try:
            fixed[name.strip()] = float(value)
        except ValueError:
            raise ValueError(f"--fix {name}: not a number: {value!r}") from None
    return fixed


def _fixed_from_args(args):
    """--fix values, and with --free every family parameter not listed held at its --fix value."""
    from ..fabric import family

    fixed = _parse_fixed(args.fix)
    if args.free is None:
        return fixed
    fam = family(args.family)
    free = [n.strip() for n in args.free.split(",") if n.strip()]
    for n in free:
        if n not in fam.params:
            raise ValueError(f"--free {n}: family {fam.name!r} has parameters {', '.join(fam.params)}")
        if n in fixed:
            raise ValueError(f"{n} is both --free and --fix")
    for n in fam.params:
        if n not in free and n not in fixed:
            raise ValueError(f"{n} is neither --free nor fixed: give --fix {n}=VALUE or list it in --free")
    return fixed


def _scene_from_args(args):
    """The scene the flags describe (None without --scene: the data's sidecar scene is used)."""
    from ..scenes import HalfPlane, Layer

    if args.scene is None:
        for flag in ("thickness", "base", "force", "angle", "load_width", "sensor_width"):
            if getattr(args, flag) is not None:
                raise ValueError(
                    f"--{flag.replace('_', '-')} needs --scene halfplane|layer (which then replaces the sidecar's "
                    "scene)"
                )
        return None
    common = dict(
        force=args.force if args.force is not None else 1.0,
        angle=args.angle or 0.0,
        load_width=args.load_width,
        sensor_width=args.sensor_width,
    )
    if args.scene == "halfplane":
        if args.thickness is not None or args.base is not None:
            raise ValueError("--thickness and --base describe a layer: use --scene layer")
        return HalfPlane(**common)
    if args.thickness is None:
        raise ValueError("--scene layer needs --thickness")
    return Layer(thickness=args.thickness, base=args.base or "no-slip", **common)


def _datasets_from_args(args):
    """The datasets the command names (or the bundled example), with the flags' scene: (list, data), data being
    the one dataset or the list (a joint fit)."""
    from ..io import Profiles, load_example

    scene = _scene_from_args(args)
    if getattr(args, "joint_example", False) and args.data:
        raise ValueError("--joint-example fits the bundled pair: give no data files with it")
    if getattr(args, "joint_example", False):
        datasets = [load_example(name) for name in JOINT_EXAMPLE]
    elif not args.data:
        datasets = [load_example(DEFAULT_EXAMPLE)]
    else:
        seen = {}
        for path in args.data:
            key = os.path.realpath(path)
            if key in seen:
                raise ValueError(f"{path}: given twice (as {seen[key]!r}): a joint fit counts each dataset once")
            seen[key] = path
        datasets = [Profiles.from_csv(path, scene=scene) for path in args.data]
        for path, d in zip(args.data, datasets):
            if d.scene is None:
                raise ValueError(f"{path}: no scene (no JSON sidecar): give its sidecar, or --scene and its flags")
    if scene is not None:  # the flags describe every dataset's scene
        datasets = [d.replace(scene=scene) for d in datasets]
    data = datasets[0] if len(datasets) == 1 else datasets
    return datasets, data


def sample(args) -> int:
    from ..inverse import sample

    outputs = checked_outputs(args)
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or ["force_scale"]) if n != "none")

    def work():
        post = sample(data, args.family, draws=args.draws, chains=args.chains, warmup=args.warmup, seed=args.seed,
                      nuisances=nuisances, coordinates=args.coordinates, chain_method=args.chain_method)  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from ..plot import corner_figure

            fig = corner_figure(post)
        return post, fig

    post, fig = interruptible(work)
    for d in datasets:
        print(f"data: {d.source} ({d.n_points} points at {len(d.depths)} depths)")
    print(post.report())
    return write_outputs(args, outputs, post.to_json(), fig)


def fit(args) -> int:
    from ..inverse import fit

    outputs = checked_outputs(args)  # before the work: nothing is computed for an output that cannot be written
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or ["force_scale"]) if n != "none")
    fixed = _fixed_from_args(args)
    shared = tuple(args.share or (("force_scale",) if args.joint_example else ()))  # the pair's one load cell
    if shared and len(datasets) == 1:
        raise ValueError("--share needs several datasets (a joint fit)")

    def work():
        result = fit(
            data, args.family, fixed=fixed, nuisances=nuisances, shared=shared, solver=args.solver,
            n_starts=args.starts, consistency=args.consistency,
        )  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from ..plot import fit_figure

            fig = fit_figure(data, result)  # the model at the fit's own resolution (FitResult.predict)
        return result, fig

    result, fig = interruptible(work)
    for d in datasets:
        print(f"data: {d.source} ({d.n_points} points at {len(d.depths)} depths)")
    print(result.report())
    if result.status in FAILED:  # no answer: nothing is written that a pipeline could take for one
        raise ValueError(f"{result.warnings[0]} (status {result.status}): nothing written")
    known = datasets[0].fabric
    if known is not None:
        print("[[Against the moments measured from the packing's contacts]]")
        for name, (known, fitted, err) in result.compare(known).items():
            print(
                f"    {name:14s} = {known: .6g}   (fit {fitted: .6g} +/- {err:.2g}, "
                f"{(fitted - known) / err if err > 0 else float('nan'):+.2g} sigma)"
            )
    return write_outputs(args, outputs, result.to_json(), fig)
