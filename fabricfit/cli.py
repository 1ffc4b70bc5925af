"""The ``fabricfit`` command line. Errors print one line to stderr and exit with status 2."""

from __future__ import annotations

import argparse
import contextlib
import os
import signal
import sys
import threading

from .inverse import SOLVERS
from .inverse.chains import CHAIN_METHODS
from .inverse.sampling import COORDINATES


def _headless() -> None:
    """The command line only writes figure files: the non-interactive backend (plot leaves the choice to notebooks)."""
    import matplotlib

    matplotlib.use("Agg")


def _figure1(args) -> int:
    from .io import atomic_path

    _headless()
    from .plot import figure1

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
    from .fabric import family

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
    from .scenes import HalfPlane, Layer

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


def _interruptible(work):
    """``work()`` in a worker thread while the main thread waits, so Ctrl-C stops the command at once,
    even inside a long XLA compilation (Python runs signal handlers in the main thread only, between
    bytecodes). Nothing has been written then (outputs are written after the work, atomically):
    the process ends with status 130 and one line. Exceptions of ``work`` are re-raised here."""
    out = {}

    def run():
        try:
            out["value"] = work()
        except BaseException as exc:  # handed to the main thread
            out["error"] = exc

    thread = threading.Thread(target=run, name="fabricfit-work", daemon=True)
    previous = signal.getsignal(signal.SIGINT)
    in_main = threading.current_thread() is threading.main_thread()

    def stop(signum, frame):
        print("fabricfit: interrupted (Ctrl-C): nothing written", file=sys.stderr, flush=True)
        os._exit(130)  # the worker may be inside XLA: no clean unwinding is possible, and none is needed

    if in_main:
        signal.signal(signal.SIGINT, stop)
    try:
        thread.start()
        while thread.is_alive():
            thread.join(0.1)
    finally:
        if in_main:
            signal.signal(signal.SIGINT, previous)
    if "error" in out:
        raise out["error"]
    return out["value"]


def _checked_outputs(args) -> list:
    """The --out and --plot paths, checked writable (and the figure's format) before any work."""
    from .io import check_destinations

    outputs = [p for p in (args.out, args.plot) if p]
    check_destinations(*outputs)
    if args.plot and not args.plot.lower().endswith((".png", ".pdf", ".svg")):
        raise ValueError(f"--plot must end in .png, .pdf or .svg, got {args.plot!r}")
    return outputs


def _write_outputs(args, outputs, text: str, fig) -> int:
    """Write the JSON ``text`` to --out and ``fig`` to --plot: both or neither (atomic writes)."""
    from .io import atomic_path

    with contextlib.ExitStack() as stack:
        tmps = {path: stack.enter_context(atomic_path(path)) for path in outputs}
        if args.out:
            with open(tmps[args.out], "w") as fh:
                fh.write(text)
        if fig is not None:
            fig.savefig(tmps[args.plot], dpi=130, format=args.plot.rsplit(".", 1)[-1].lower())
    for path in outputs:
        print(f"wrote {path}")
    return 0


def _datasets_from_args(args):
    """The datasets the command names (or the bundled example), with the flags' scene: (list, data), data being
    the one dataset or the list (a joint fit)."""
    from .io import Profiles, load_example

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


def _sample(args) -> int:
    from .inverse import sample

    outputs = _checked_outputs(args)
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or ["force_scale"]) if n != "none")

    def work():
        post = sample(data, args.family, draws=args.draws, chains=args.chains, warmup=args.warmup, seed=args.seed,
                      nuisances=nuisances, coordinates=args.coordinates, chain_method=args.chain_method)  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from .plot import corner_figure

            fig = corner_figure(post)
        return post, fig

    post, fig = _interruptible(work)
    for d in datasets:
        print(f"data: {d.source} ({d.n_points} points at {len(d.depths)} depths)")
    print(post.report())
    return _write_outputs(args, outputs, post.to_json(), fig)


def _fit(args) -> int:
    from .inverse import fit

    outputs = _checked_outputs(args)  # before the work: nothing is computed for an output that cannot be written
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or ["force_scale"]) if n != "none")
    fixed = _fixed_from_args(args)
    shared = tuple(args.share or (("force_scale",) if args.joint_example else ()))  # the pair's one load cell
    if shared and len(datasets) == 1:
        raise ValueError("--share needs several datasets (a joint fit)")

    def work():
        result = fit(
            data, args.family, fixed=fixed, nuisances=nuisances, shared=shared, solver=args.solver,
            n_starts=args.starts,
        )  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from .plot import fit_figure

            fig = fit_figure(data, result)  # the model at the fit's own resolution (FitResult.predict)
        return result, fig

    result, fig = _interruptible(work)
    for d in datasets:
        print(f"data: {d.source} ({d.n_points} points at {len(d.depths)} depths)")
    print(result.report())
    known = datasets[0].fabric
    if known is not None:
        print("[[Against the moments measured from the packing's contacts]]")
        for name, (known, fitted, err) in result.compare(known).items():
            print(
                f"    {name:14s} = {known: .6g}   (fit {fitted: .6g} +/- {err:.2g}, "
                f"{(fitted - known) / err if err > 0 else float('nan'):+.2g} sigma)"
            )
    return _write_outputs(args, outputs, result.to_json(), fig)


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fabricfit",
        description="Stress response of 2D granular packings from their contact fabric (da Silveira, Vidalenc & Gay).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    f1 = sub.add_parser(
        "figure1",
        help="draw the paper's Fig. 1 (infinite plane)",
        description="Draw Fig. 1 of the paper: r sigma_rr(theta) for its five fabrics and r omega(theta), "
        "in the infinite plane.",
    )
    f1.add_argument("--out", default="figure1.png", help="output image (.png, .pdf or .svg; default figure1.png)")
    f1.add_argument("--dpi", type=int, default=150, help="resolution for .png output (default 150)")
    f1.set_defaults(func=_figure1)
    ft = sub.add_parser(
        "fit",
        help="fit fabric moments to measured sigma_yy depth profiles",
        description="Fit a fabric family to sigma_yy profiles (CSV depth,x,sigma_yy[,sigma_err] with a JSON sidecar); "
        "several files are fitted jointly, one fabric for all, each file with its own scene and nuisances. "
        f"Without DATA the bundled virtual experiment {DEFAULT_EXAMPLE!r} is fitted.",
    )
    ft.add_argument(
        "data",
        nargs="*",
        default=None,
        help="CSV file(s), each with its JSON sidecar; several are fitted jointly (one fabric; default: the bundled "
        "example)",
    )
    ft.add_argument(
        "--joint-example",
        action="store_true",
        help=f"fit the bundled pair {' + '.join(JOINT_EXAMPLE)} jointly (one packing on a frictionless base and as a "
        "deep layer on a no-slip base; one force scale, the same load cell, unless --share says otherwise)",
    )
    ft.add_argument(
        "--share",
        action="append",
        choices=["force_scale", "offset"],
        help="in a joint fit, one parameter for every dataset instead of one each (repeatable)",
    )
    ft.add_argument("--family", default="orthotropic", help=FAMILY_HELP)
    ft.add_argument(
        "--free",
        default=None,
        metavar="NAMES",
        help="comma-separated free family parameters (e.g. kb1,kb3); every other one needs --fix",
    )
    ft.add_argument(
        "--fix",
        action="append",
        metavar="NAME=VALUE",
        help="hold a family parameter fixed (repeatable), e.g. --fix r=0.1",
    )
    ft.add_argument(
        "--nuisance",
        action="append",
        choices=["force_scale", "offset", "baseline", "none"],
        help="nuisance parameters to fit (repeatable; default force_scale; 'none' for none)",
    )
    ft.add_argument(
        "--solver",
        default="lm",
        choices=list(SOLVERS),
        help="optimiser (default lm: Levenberg-Marquardt, measured fastest: see README)",
    )
    ft.add_argument("--starts", type=int, default=4, help="deterministic multi-starts (default 4)")
    ft.add_argument(
        "--scene",
        choices=["halfplane", "layer"],
        default=None,
        help="describe the scene with the flags below, replacing the sidecar's (needed for a CSV without sidecar)",
    )
    ft.add_argument("--thickness", type=float, default=None, help="layer thickness (with --scene layer)")
    ft.add_argument("--base", choices=["no-slip", "frictionless"], default=None, help="layer base (with --scene layer)")
    ft.add_argument("--force", type=float, default=None, help="nominal force P")
    ft.add_argument("--angle", type=float, default=None, help="force angle from the vertical (radians)")
    ft.add_argument("--load-width", dest="load_width", type=float, default=None, help="load footprint width")
    ft.add_argument("--sensor-width", dest="sensor_width", type=float, default=None, help="sensor (grain) width")
    ft.add_argument("--out", default=None, help="write the result as JSON here")
    ft.add_argument(
        "--plot", default=None, help="write a figure (data and fit per depth, residuals, admissible domain)"
    )
    ft.set_defaults(func=_fit)
    sp = sub.add_parser(
        "sample",
        help="sample the posterior of the fabric moments (NUTS) given sigma_yy profiles",
        description="Draw from the posterior of a fabric family given sigma_yy profiles (NUTS, blackjax; prior uniform "
        "on the admissible set, flat for the nuisances); several files are sampled jointly. Without DATA the bundled "
        f"example {DEFAULT_EXAMPLE!r}.",
    )
    sp.add_argument("data", nargs="*", default=None, help="CSV file(s) with their JSON sidecars (default: the example)")
    sp.add_argument("--family", default="orthotropic", help=FAMILY_HELP)
    sp.add_argument(
        "--nuisance",
        action="append",
        choices=["force_scale", "offset", "baseline", "none"],
        help="nuisance parameters (repeatable; default force_scale; 'none' for none)",
    )
    sp.add_argument("--draws", type=int, default=1000, help="draws per chain after warmup (default 1000)")
    sp.add_argument("--chains", type=int, default=4, help="chains (default 4)")
    sp.add_argument("--warmup", type=int, default=500, help="window-adaptation steps per chain (default 500)")
    sp.add_argument("--seed", type=int, default=0, help="random seed (default 0): the same seed, the same draws")
    sp.add_argument(
        "--coordinates",
        choices=COORDINATES,
        default="auto",
        help="sampling coordinates: ridge aligns kb3 and r with their ridge, box maps each parameter alone, auto "
        "(default) takes ridge where the fit correlates kb3 and r beyond 0.9",
    )
    sp.add_argument("--chain-method", choices=CHAIN_METHODS, default="auto",
                    help="chains vmapped or one after another; auto (default): one after another on a CPU")  # fmt: skip
    for flag in ("thickness", "force", "angle", "load_width", "sensor_width"):
        sp.set_defaults(**{flag: None})
    sp.set_defaults(scene=None, base=None)
    sp.add_argument("--out", default=None, help="write the posterior (summaries and draws) as JSON here")
    sp.add_argument("--plot", default=None, help="write a corner plot here (.png, .pdf or .svg)")
    sp.set_defaults(func=_sample)
    return p


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help()
        return 0
    try:
        return args.func(args)
    except (ValueError, OSError) as exc:
        print(f"fabricfit {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C outside the long work (e.g. while writing: the atomic writes cleaned up)
        print(f"fabricfit {args.command}: interrupted (Ctrl-C): nothing written", file=sys.stderr)
        return 130


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
