"""The ``fabricfit`` command line. Errors print one line to stderr and exit with status 2."""

from __future__ import annotations

import argparse
import sys


def _figure1(args) -> int:
    from ._io import atomic_path
    from .plot import figure1

    fmt = args.out.rsplit(".", 1)[-1].lower() if "." in args.out else ""
    if fmt not in ("png", "pdf", "svg"):
        raise ValueError(f"--out must end in .png, .pdf or .svg, got {args.out!r}")
    fig = figure1()
    with atomic_path(args.out) as tmp:
        fig.savefig(tmp, dpi=args.dpi, format=fmt)
    print(f"wrote {args.out} (Fig. 1, infinite plane)")
    return 0


def build_parser() -> argparse.ArgumentParser:
    p = argparse.ArgumentParser(
        prog="fabricfit",
        description="Stress response of 2D granular packings from their contact fabric (da Silveira, Vidalenc & Gay).",
    )
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    f1 = sub.add_parser("figure1", help="draw the paper's Fig. 1 (infinite plane)",
                        description="Draw Fig. 1 of the paper: r sigma_rr(theta) for its five fabrics and r omega(theta), in the infinite plane.")
    f1.add_argument("--out", default="figure1.png", help="output image (.png, .pdf or .svg; default figure1.png)")
    f1.add_argument("--dpi", type=int, default=150, help="resolution for .png output (default 150)")
    f1.set_defaults(func=_figure1)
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


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
