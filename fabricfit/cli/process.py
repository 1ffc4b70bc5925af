"""The command line's process: the work in a thread that a signal can stop, outputs checked before the work and
written after it (both or neither), SIGINT, SIGTERM and SIGHUP handled alike."""

from __future__ import annotations

import contextlib
import os
import signal
import sys
import threading


def interruptible(work):
    """``work()`` in a worker thread while the main thread waits, so a signal (Ctrl-C, SIGTERM, SIGHUP) stops the
    command at once, even inside a long XLA compilation (Python runs signal handlers in the main thread only,
    between bytecodes; :func:`on_signal` ends the process). Nothing has been written then (outputs are written
    after the work, atomically). Exceptions of ``work`` are re-raised here."""
    out = {}

    def run():
        try:
            out["value"] = work()
        except BaseException as exc:  # handed to the main thread
            out["error"] = exc

    thread = threading.Thread(target=run, name="fabricfit-work", daemon=True)
    thread.start()
    while thread.is_alive():
        thread.join(0.1)
    if "error" in out:
        raise out["error"]
    return out["value"]


SIGNALS = {"SIGINT": "interrupted (Ctrl-C)", "SIGTERM": "terminated (SIGTERM)", "SIGHUP": "hung up (SIGHUP)"}


def on_signal(signum, frame):
    """SIGINT, SIGTERM and SIGHUP: held while outputs are renamed into place (both or neither), else every
    temporary file removed, one line, and exit status 128 + the signal's number (the work may be inside XLA:
    no clean unwinding is possible, and none is needed)."""
    from ..io import hold_signal, placed, remove_pending

    if hold_signal(signum):
        return
    remove_pending()
    done = placed()
    what = "nothing written" if not done else f"after writing {', '.join(done)}"
    print(f"fabricfit: {SIGNALS[signal.Signals(signum).name]}: {what}", file=sys.stderr, flush=True)
    os._exit(128 + signum)


@contextlib.contextmanager
def signals_handled():
    """:func:`on_signal` for SIGINT, SIGTERM and SIGHUP while a command runs (main thread only)."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    names = [n for n in SIGNALS if hasattr(signal, n)]
    previous = {n: signal.getsignal(getattr(signal, n)) for n in names}
    for n in names:
        signal.signal(getattr(signal, n), on_signal)
    try:
        yield
    finally:
        for n in names:
            signal.signal(getattr(signal, n), previous[n])


def checked_outputs(args) -> list:
    """The --out and --plot paths, checked writable (and the figure's format) before any work, and never one of
    the input files or their sidecars (a result written over its own data)."""
    import pathlib

    from ..io import check_destinations

    outputs = [p for p in (args.out, args.plot) if p]
    check_destinations(*outputs)
    inputs = {}
    for d in getattr(args, "data", None) or []:
        for q in (pathlib.Path(d), pathlib.Path(d).with_suffix(".json")):
            inputs.setdefault(os.path.realpath(q), f"{d}" if q.suffix != ".json" or str(q) == d else f"{q}, the "
                              f"sidecar of {d}")  # fmt: skip
    for p in outputs:
        if os.path.realpath(p) in inputs:
            raise ValueError(f"{p}: is an input ({inputs[os.path.realpath(p)]}): choose another output name")
    if args.plot and not args.plot.lower().endswith((".png", ".pdf", ".svg")):
        raise ValueError(f"--plot must end in .png, .pdf or .svg, got {args.plot!r}")
    return outputs


def write_outputs(args, outputs, text: str, fig) -> int:
    """Write the JSON ``text`` to --out and ``fig`` to --plot: both or neither (atomic writes)."""
    from ..io import atomic_paths

    with atomic_paths(*outputs) as tmps:
        for path in outputs:  # an error names the file (a full disk: "r.json: No space left on device")
            try:
                if path == args.out:
                    with open(tmps[path], "w") as fh:
                        fh.write(text)
                elif fig is not None:
                    fig.savefig(tmps[path], dpi=130, format=path.rsplit(".", 1)[-1].lower())
            except OSError as exc:
                raise ValueError(f"{path}: cannot write it ({exc.strerror or exc})") from None
    for path in outputs:
        print(f"wrote {path}")
    return 0
