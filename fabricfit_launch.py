"""The ``fabricfit`` console script: signal handlers before the imports, then :func:`fabricfit.cli.main`.

Importing fabricfit imports JAX (about a second). A Ctrl-C, SIGTERM or SIGHUP in that second used to land in a
garbage-collection callback, which swallowed it, and the command went on to write its outputs. This module lies
outside the package so that nothing heavy is imported before its handlers are in place: a signal then ends the
process at once (nothing has been written yet), one line, exit 128 + the signal.
"""

import os
import signal
import sys

_WORDS = {"SIGINT": "interrupted (Ctrl-C)", "SIGTERM": "terminated (SIGTERM)", "SIGHUP": "hung up (SIGHUP)"}


def _early(signum, frame):
    print(f"fabricfit: {_WORDS[signal.Signals(signum).name]}: nothing written", file=sys.stderr, flush=True)
    os._exit(128 + signum)


def install() -> None:
    """SIGINT, SIGTERM and SIGHUP end the process at once (also ``python -m fabricfit``'s, from the package)."""
    for name in _WORDS:
        if hasattr(signal, name):
            signal.signal(getattr(signal, name), _early)


def main() -> None:
    install()
    from fabricfit.cli import main as run

    sys.exit(run())


if __name__ == "__main__":  # pragma: no cover
    main()
