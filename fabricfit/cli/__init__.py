"""The ``fabricfit`` command line. Errors print one line to stderr and exit with status 2."""

from __future__ import annotations

import argparse
import os
import sys
import warnings

from ..fabric import FAMILIES
from ..inverse import NUISANCES, SOLVERS
from ..inverse.chains import CHAIN_METHODS
from ..inverse.joint import SHAREABLE
from ..inverse.sampling import COORDINATES
from ..scenes import SCENES
from ..version import __version__
from . import grains as grain_commands
from .commands import DEFAULT_EXAMPLE, JOINT_EXAMPLE, family_help, figure1, fit, sample, scene_flags
from .process import SIGNALS, signals_handled

__all__ = ["JOINT_EXAMPLE", "SIGNALS", "build_parser", "main"]


class OneLineParser(argparse.ArgumentParser):
    """argparse with its errors on one line (the usage is one ``--help`` away), exit status 2."""

    def error(self, message):
        self.exit(2, f"{self.prog}: error: {' '.join(message.split())} (see {self.prog} --help)\n")


def build_parser() -> argparse.ArgumentParser:
    p = OneLineParser(
        prog="fabricfit",
        description="Stress response of 2D granular packings from their contact fabric (da Silveira, Vidalenc & Gay).",
    )
    p.add_argument("--debug", action="store_true", help="show the traceback of an unexpected error")
    p.add_argument("--version", action="version", version=f"fabricfit {__version__}")
    common = OneLineParser(add_help=False)
    common.add_argument(
        "--debug", action="store_true", default=argparse.SUPPRESS, help="show the traceback of an unexpected error"
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND", parser_class=OneLineParser)
    f1 = sub.add_parser(
        "figure1",
        parents=[common],
        help="draw the paper's Fig. 1 (infinite plane)",
        description="Draw Fig. 1 of the paper: r sigma_rr(theta) for its five fabrics and r omega(theta), "
        "in the infinite plane.",
    )
    f1.add_argument("--out", default="figure1.png", help="output image (.png, .pdf or .svg; default figure1.png)")
    f1.add_argument("--dpi", type=int, default=150, help="resolution for .png output (default 150)")
    f1.set_defaults(func=figure1)
    ft = sub.add_parser(
        "fit",
        parents=[common],
        help="fit fabric moments to measured sigma_yy depth profiles",
        description="Fit a fabric family to stress profiles (CSV depth,x,sigma_yy[,sigma_err] with a JSON sidecar; or "
        "sigma_xx, sigma_xy, pressure as the third column); "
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
        choices=list(SHAREABLE),
        help="in a joint fit, one parameter for every dataset instead of one each (repeatable)",
    )
    ft.add_argument("--family", default=None, choices=list(FAMILIES), help=family_help())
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
        choices=[*NUISANCES, "none"],
        help="nuisance parameters to fit (repeatable; default force_scale; 'none' for none)",
    )
    ft.add_argument(
        "--solver",
        default="lm",
        choices=list(SOLVERS),
        help="optimiser (default lm: Levenberg-Marquardt, measured fastest: docs/fitting.md)",
    )
    ft.add_argument("--starts", type=int, default=4, help="deterministic multi-starts (default 4)")
    add_scene_arguments(ft)
    ft.add_argument(
        "--consistency",
        action=argparse.BooleanOptionalAction,
        default=None,
        help="the leave-one-out check over the depths or datasets (default: on; --no-consistency skips it)",
    )
    ft.add_argument("--out", default=None, help="write the result as JSON here")
    ft.add_argument(
        "--plot", default=None, help="write a figure (data and fit per depth, residuals, admissible domain)"
    )
    ft.set_defaults(func=fit)
    sp = sub.add_parser(
        "sample",
        parents=[common],
        help="sample the posterior of the fabric moments (NUTS) given sigma_yy profiles",
        description="Draw from the posterior of a fabric family given sigma_yy profiles (NUTS, blackjax; prior uniform "
        "on the admissible set, flat for the nuisances); several files are sampled jointly. Without DATA the bundled "
        f"example {DEFAULT_EXAMPLE!r}.",
    )
    sp.add_argument("data", nargs="*", default=None, help="CSV file(s) with their JSON sidecars (default: the example)")
    sp.add_argument("--family", default=None, choices=list(FAMILIES), help=family_help())
    sp.add_argument(
        "--nuisance",
        action="append",
        choices=[*NUISANCES, "none"],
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
                    help="how the chains run: vectorized (vmapped together), sequential (one after another) or "
                         "parallel (groups of sequential chains, one per CPU core, at once); auto (default): parallel "
                         "on a CPU "
                         "with several cores, sequential on one, vectorized on an accelerator")  # fmt: skip
    sp.add_argument("--free", default=None, metavar="NAMES",
                    help="comma-separated free family parameters; every other one needs --fix")  # fmt: skip
    sp.add_argument("--fix", action="append", metavar="NAME=VALUE",
                    help="hold a family parameter fixed (repeatable), e.g. --fix r=0.1")  # fmt: skip
    sp.add_argument("--share", action="append", choices=list(SHAREABLE),
                    help="in a joint posterior, one parameter for every dataset (repeatable)")  # fmt: skip
    add_scene_arguments(sp)
    sp.add_argument("--out", default=None, help="write the posterior (summaries and draws) as JSON here")
    sp.add_argument("--plot", default=None, help="write a corner plot here (.png, .pdf or .svg)")
    sp.set_defaults(func=sample)
    grain_commands.add_arguments(sub, common)
    return p


def add_scene_arguments(parser) -> None:
    """``--scene KIND`` and every scene kind's flags, from the registry (:func:`.commands.scene_flags`)."""
    parser.add_argument(
        "--scene",
        choices=list(SCENES),
        default=None,
        help="describe the scene with the flags below, replacing the sidecar's (needed for a CSV without sidecar)",
    )
    for field, (text, kinds, named) in scene_flags().items():
        only = "" if len(kinds) == len(SCENES) else f" (with --scene {'|'.join(kinds)})"
        kw = dict(choices=named) if named else dict(type=float)
        parser.add_argument("--" + field.replace("_", "-"), dest=field, default=None, help=text + only, **kw)


def main(argv=None) -> int:
    """Run the command line: every failure is one line on stderr and exit status 2 (``--debug`` shows the
    traceback of an unexpected one); SIGINT, SIGTERM and SIGHUP leave no file behind (128 + signal)."""
    parser = build_parser()
    args = parser.parse_args(argv)  # --help: SystemExit(0); a bad flag: one line and SystemExit(2)
    if args.command is None:
        parser.print_help()
        return 0
    debug = args.debug or os.environ.get("FABRICFIT_DEBUG", "") not in ("", "0")
    try:
        with signals_handled(), warnings.catch_warnings():
            if not debug:  # the reports carry every warning (identifiability, failures, misfits, R-hat): one place
                warnings.simplefilter("ignore")
            return args.func(args)
    except (ValueError, OSError) as exc:
        if debug:
            raise
        print(f"fabricfit {args.command}: error: {in_flags(_one_line(exc))}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:  # Ctrl-C outside the main thread's handler (the atomic writes cleaned up)
        print(f"fabricfit {args.command}: interrupted (Ctrl-C): nothing written", file=sys.stderr)
        return 130
    except Exception as exc:  # a bug, or a failure no check foresaw: one line, the traceback on request
        if debug:
            raise
        print(
            f"fabricfit {args.command}: error: unexpected {type(exc).__name__}: {_one_line(exc)} (run again with "
            "--debug for the traceback, and please report it)",
            file=sys.stderr,
        )
        return 2


def in_flags(message: str) -> str:
    """A library error in the command line's words: its flags (``--scene halfplane``) where the message names a
    Python argument (``scene=``)."""
    scene = f"--scene {'|'.join(SCENES)} (and its flags)"
    words = (
        ("nuisances=('force_scale',); on the command line --nuisance force_scale", "--nuisance force_scale"),
        ("add it to nuisances=", "add it with --nuisance"),
        ("give scene= (", f"give {scene} ("),
        ("give scene= to fit them with one", f"give {scene} to fit them with one"),
        ("give scene= or", f"give {scene} or"),
        ("or give scene=", f"or give {scene}"),
        ("shared=", "--share "),
        ("coordinates='ridge'", "--coordinates ridge"),
        ("use solver='lm', 'lbfgs' or 'adam'", "use --solver lm, lbfgs or adam"),
    )
    for python, flags in words:
        message = message.replace(python, flags)
    return message


def _one_line(exc) -> str:
    """An exception's message on one line (XLA's are several)."""
    text = " ".join(str(exc).split())
    return text if len(text) <= 300 else text[:297] + "..."


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
