"""The commands: ``fit``, ``sample`` and ``figure1`` (each a function of the parsed arguments)."""

from __future__ import annotations

import dataclasses
import os

from ..inverse.analysis import FAILED
from ..inverse.params import DEFAULT_NUISANCES
from ..scenes import POINT, SCENES, Base
from .process import checked_outputs, interruptible, write_outputs


def _headless() -> None:
    """The command line only writes figure files: the non-interactive backend (plot leaves the choice to notebooks)."""
    import matplotlib

    matplotlib.use("Agg")


def _plotting_ahead(args) -> None:
    """With ``--plot``, import matplotlib (Agg) and the plot module in a background thread while the data are read
    and fitted: the import (~0.6-1 s) overlaps the fit's XLA work, which releases the GIL. A failed import is left
    for the figure's own import to report."""
    if not getattr(args, "plot", None):
        return
    import threading

    def load():
        try:
            _headless()
            import matplotlib.pyplot  # noqa: F401

            from ..plot import fit_figure  # noqa: F401
        except Exception:  # noqa: BLE001 - reported where the figure is drawn
            pass

    threading.Thread(target=load, name="fabricfit-plot-import", daemon=True).start()


def figure1(args) -> int:
    from ..io import atomic_path

    _headless()
    from ..plot import figure1

    fmt = args.out.rsplit(".", 1)[-1].lower() if "." in args.out else ""
    if fmt not in ("png", "pdf", "svg"):
        raise ValueError(f"--out must end in .png, .pdf or .svg, got {args.out!r}")
    if not 10 <= args.dpi <= 2400:
        raise ValueError(f"--dpi must lie in [10, 2400], got {args.dpi}")
    fig = figure1()
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=args.dpi, format=fmt)
    print(f"wrote {args.out} (Fig. 1, infinite plane)")
    return 0


DEFAULT_EXAMPLE = "square45_r0.1"
# one packing, two scenes, one load cell (fabricfit fit --joint-example)
JOINT_EXAMPLE = ("square45_r0.1_frictionless", "square45_r0.1_h70")


def family_help() -> str:
    """--family's help, from the scene registry: each kind's default family (:func:`fabricfit.inverse.api.
    default_family`: the family its data can determine; a joint fit takes the richest)."""
    each = ", ".join(f"{cls.default_family} for a {kind}" for kind, cls in SCENES.items())
    return f"the fabric family (default: the one the data can determine, {each}; a joint fit the richest)"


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


def _fixed_from_args(args, family_name):
    """--fix values, and with --free every family parameter of ``family_name`` not listed held at its --fix
    value."""
    from ..fabric import family

    fixed = _parse_fixed(args.fix)
    if args.free is None:
        return fixed
    fam = family(family_name)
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
    return scene_from_flags(args.scene, {k: getattr(args, k, None) for k in scene_flags()})


def scene_flags() -> dict:
    """Every registered kind's command-line fields: field -> (help, the kinds that take it, its named values or
    None for a number), in the kinds' order (``fabricfit fit --scene KIND`` and the flags are built from this)."""
    out: dict = {}
    for kind, cls in SCENES.items():
        for field, help_text in cls.flags.items():
            named = list(cls.choices[field]) if field in cls.choices else None
            out.setdefault(field, (help_text, [], named))[1].append(kind)
    return out


def scene_from_flags(kind, values: dict):
    """The scene the command line's flags describe: ``kind`` (``--scene``; None: no scene, and then no scene
    flag may be given) and ``values`` (field -> value or None). One-line ValueError in the flags' own words
    for a flag the kind does not take or a required one missing; defaults for the rest."""
    given = {k: v for k, v in values.items() if v is not None}
    flag = lambda k: "--" + k.replace("_", "-")  # noqa: E731
    if kind is None:
        if given:
            k = next(iter(given))
            raise ValueError(f"{flag(k)} needs --scene {'|'.join(SCENES)} (which then replaces the sidecar's scene)")
        return None
    cls = SCENES[kind]
    for k in given:
        if k not in cls.flags:
            takes = [c for c, sc in SCENES.items() if k in sc.flags]
            raise ValueError(f"{flag(k)} describes a {' or a '.join(takes)}: use --scene {'|'.join(takes)}")
    defaults = {f.name: f.default for f in dataclasses.fields(cls)}
    for k in cls.required:
        if k not in given and k not in cls.choices:  # a named value defaults to the field's own
            raise ValueError(f"--scene {kind} needs {flag(k)}")
    d = {"type": kind, **{k: defaults[k] for k in cls.keys}, **given}
    d = {k: (v.name if isinstance(v, Base) else v) for k, v in d.items()}
    try:
        return cls.from_dict(d, f"--scene {kind}")
    except ValueError as exc:  # a dictionary's words for a point width (null, no key) in the flags' words
        raise ValueError(str(exc).replace(POINT["json"], "(leave the flag out for a point)")) from None


def _datasets_from_args(args):
    """The datasets the command names (or the bundled example), with the flags' scene: (list, data), data being
    the one dataset or the list (a joint fit)."""
    from ..io import load_example
    from ..io.profiles import read_profiles

    scene = _scene_from_args(args)
    sidecars = []  # each data file's sidecar as read (None without one)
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
        read = [read_profiles(path, scene=scene, as_given=True) for path in args.data]
        datasets, sidecars = [d for d, _ in read], [side for _, side in read]
        for path, d in zip(args.data, datasets):
            if d.scene is None:
                raise ValueError(f"{path}: no scene (no JSON sidecar): give its sidecar, or --scene and its flags")
    if scene is not None:  # the flags describe every dataset's scene
        datasets = [d.replace(scene=scene) for d in datasets]
        for path, side in zip(args.data or [], sidecars):
            note_replaced_scene(path, side, scene)
    data = datasets[0] if len(datasets) == 1 else datasets
    return datasets, data


def print_data(args, datasets) -> None:
    """One line per dataset: the file as given (a bundled example by its name, not its place on this machine)."""
    files = list(args.data or [])
    for i, d in enumerate(datasets):
        what = "" if d.component == "sigma_yy" else f" of {d.component}"
        where = files[i] if i < len(files) else f"bundled example {d.name}"
        print(f"data: {where} ({d.n_points} points{what} at {len(d.depths)} depths)")


def note_replaced_scene(path, side, scene) -> None:
    """A note when --scene drops what the sidecar's scene measured (the load's size and angle, the windows):
    ``side`` is the sidecar of ``path`` as read with it (None without one)."""
    import pathlib

    old = (side or {}).get("scene")
    if not isinstance(old, dict):
        return
    new = scene.to_dict()

    def differs(k):
        a, b = old.get(k), new.get(k)
        if not isinstance(a, (int, float)) or isinstance(a, bool):
            return False  # null (not measured), or not a number: the replaced scene is not read
        return b is None or abs(a - b) > 1e-9 * max(abs(a), abs(b), 1.0)

    lost = [f"{k} {old[k]:.6g}" for k in ("force", "angle", "load_width", "sensor_width", "surface") if differs(k)]
    kernel = old.get("sensor_kernel")
    if isinstance(kernel, str) and old.get("sensor_width") is not None and kernel != new.get("sensor_kernel"):
        lost.append(f"sensor_kernel {kernel}")
    if lost:
        name = pathlib.Path(path).with_suffix(".json").name
        print(f"note: --scene replaces {name}'s scene, whose {', '.join(lost)} this fit does not use (give the "
              "flags, e.g. --angle, --sensor-width, --sensor-kernel, --surface, to keep them)")  # fmt: skip


def sample(args) -> int:
    from ..inverse import sample

    outputs = checked_outputs(args)
    from ..inverse.api import default_family

    _plotting_ahead(args)
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or DEFAULT_NUISANCES) if n != "none")
    family_name = args.family if args.family is not None else default_family(data)  # fit's rule
    fixed = _fixed_from_args(args, family_name)
    shared = tuple(args.share or ())
    if shared and len(datasets) == 1:
        raise ValueError("--share needs several datasets (a joint posterior)")

    def work():
        post = sample(data, family_name, draws=args.draws, chains=args.chains, warmup=args.warmup, seed=args.seed,
                      fixed=fixed, nuisances=nuisances, shared=shared, coordinates=args.coordinates,
                      chain_method=args.chain_method)  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from ..plot import corner_figure

            fig = corner_figure(post)
        return post, fig

    post, fig = interruptible(work)
    print_data(args, datasets)
    print(post.report())
    return write_outputs(args, outputs, post.to_json(), fig)


def fit(args) -> int:
    from ..inverse import fit
    from ..inverse.api import default_family

    outputs = checked_outputs(args)  # before the work: nothing is computed for an output that cannot be written
    _plotting_ahead(args)
    datasets, data = _datasets_from_args(args)
    nuisances = tuple(n for n in (args.nuisance or DEFAULT_NUISANCES) if n != "none")
    family_name = args.family if args.family is not None else default_family(data)  # the one rule of fit()
    fixed = _fixed_from_args(args, family_name)
    shared = tuple(args.share or (("force_scale",) if args.joint_example else ()))  # the pair's one load cell
    if shared and len(datasets) == 1:
        raise ValueError("--share needs several datasets (a joint fit)")

    def work():
        result = fit(
            data, family_name, fixed=fixed, nuisances=nuisances, shared=shared, solver=args.solver,
            n_starts=args.starts, consistency=args.consistency,
        )  # fmt: skip
        fig = None
        if args.plot:
            _headless()
            from ..plot import fit_figure

            fig = fit_figure(data, result)  # the model at the fit's own resolution (FitResult.predict)
        return result, fig

    result, fig = interruptible(work)
    print_data(args, datasets)
    print(result.report())
    if result.status in FAILED:  # no answer: nothing is written that a pipeline could take for one
        raise ValueError(f"{result.warnings[0]} (status {result.status}): nothing written")
    known = datasets[0].fabric
    if known is not None:
        print("[[Against the known moments (the sidecar's fabric)]]")
        for name, (known, fitted, err) in result.compare(known).items():
            off = f"{(fitted - known) / err:+.2g} sigma" if err > 0 else "fixed by the family or held"
            print(f"    {name:14s} = {known: .6g}   (fit {fitted: .6g} +/- {err:.2g}, {off})")
    return write_outputs(args, outputs, result.to_json(), fig)
