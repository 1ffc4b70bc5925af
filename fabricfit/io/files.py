"""File output helpers: every destination is checked before work starts, and every file is written
atomically (temporary file in the target's folder, then rename) with the permissions the umask gives.

Every temporary file is registered (:func:`remove_pending`) *before* it is created, so a signal handler
(the command line's, for SIGINT, SIGTERM and SIGHUP) can remove every one of them whenever the signal lands;
the renames of several outputs written together run as one commit (:func:`atomic_paths`) during which a
signal is held until the last rename (both files or neither).
"""

from __future__ import annotations

import contextlib
import os
import secrets
import signal
import tempfile

_PENDING: set[str] = set()  # temporary files that exist or are about to
_COMMIT = {"depth": 0, "held": None}  # inside a commit: the signal that arrived (re-raised after it)
_PLACED: list[str] = []  # the targets this process has written


def check_destinations(*paths) -> None:
    """Check that every path can be written, before the work that fills them.

    Parameters
    ----------
    *paths : str or os.PathLike or None
        The outputs (None entries are skipped): distinct files, not folders, links, devices or pipes, in folders
        that exist and are writable.

    Raises
    ------
    ValueError
        One line, naming the user's path, for the first that cannot be written.
    """
    seen = {}
    for path in paths:
        if path is None:
            continue
        path = os.fspath(path)
        real = os.path.realpath(path)
        if real in seen:
            raise ValueError(f"{path}: the same file is named twice (also as {seen[real]}): give distinct outputs")
        seen[real] = path
        if os.path.isdir(path):
            raise ValueError(f"{path}: is a folder, not a file")
        if os.path.islink(path) or (os.path.exists(path) and not os.path.isfile(path)):
            # an atomic write replaces the name: a link, a device (/dev/null) or a pipe would be destroyed
            raise ValueError(f"{path}: exists and is not a regular file (a link, a device or a pipe): give a file")
        folder = os.path.dirname(os.path.abspath(path))
        if not os.path.isdir(folder):
            raise ValueError(f"{path}: output folder does not exist: {folder}")
        if os.path.exists(path) and not os.access(path, os.W_OK):
            raise ValueError(f"{path}: not writable")
        try:  # the one sure test of a folder (root passes os.access on folders it cannot write)
            with tempfile.TemporaryFile(prefix=".fabricfit-", dir=folder):
                pass
        except OSError as exc:
            raise ValueError(f"{path}: cannot write in {folder} ({exc.strerror})") from None


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def remove_pending() -> None:
    """Remove every temporary file an unfinished write has made (a signal handler calls it before exiting)."""
    for tmp in list(_PENDING):
        with contextlib.suppress(OSError):
            os.remove(tmp)
        _PENDING.discard(tmp)


def placed() -> list[str]:
    """The files this process has written (renamed into place) so far, as the caller named them.

    Returns
    -------
    list of str
        The targets, in the order they were placed (a copy).
    """
    return list(_PLACED)


def hold_signal(signum: int) -> bool:
    """For a signal handler: whether to hold ``signum`` until the outputs being renamed into place are all placed.

    Parameters
    ----------
    signum : int
        The signal the handler received.

    Returns
    -------
    bool
        True while several outputs are being renamed into place (the signal is kept, to be raised again when the
        commit ends); False otherwise (the handler may clean up and exit at once).
    """
    if _COMMIT["depth"]:
        _COMMIT["held"] = signum
        return True
    return False


def _temporary(path: str) -> str:
    """A new, empty, registered temporary file next to ``path`` (mode 0600): the name is registered before the
    file exists, so no signal can leave it behind unregistered."""
    folder = os.path.dirname(os.path.abspath(path))
    suffix = os.path.splitext(path)[1]
    for _ in range(100):
        tmp = os.path.join(folder, f".fabricfit-{secrets.token_hex(6)}{suffix}")
        _PENDING.add(tmp)
        try:
            os.close(os.open(tmp, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o600))
            return tmp
        except FileExistsError:
            _PENDING.discard(tmp)
        except OSError as exc:
            _PENDING.discard(tmp)
            raise ValueError(f"{path}: cannot write there ({exc.strerror})") from None
    raise ValueError(f"{path}: cannot make a temporary file in {folder}")  # pragma: no cover


@contextlib.contextmanager
def atomic_paths(*paths):
    """Write several files atomically: temporary paths to write, renamed onto their targets together on success.

    On success each temporary is renamed onto its target (mode 0666 less the umask, as for a plain ``open``), all
    of them or none: the renames run with signals held, and a failed rename removes the targets already placed. On
    failure the temporaries are removed and no target is touched. The destinations are checked first
    (:func:`check_destinations`).

    Parameters
    ----------
    *paths : str or os.PathLike
        The targets.

    Yields
    ------
    dict
        Target path (str) -> its temporary path, in the target's folder.
    """
    paths = [os.fspath(p) for p in paths]
    check_destinations(*paths)
    tmps = {}
    try:
        for path in paths:
            tmps[path] = _temporary(path)
        yield dict(tmps)
        mode = 0o666 & ~_umask()
        placed = []
        _COMMIT["depth"] += 1
        try:
            for path, tmp in tmps.items():
                os.chmod(tmp, mode)
                os.replace(tmp, path)
                _PENDING.discard(tmp)
                placed.append(path)
        except BaseException:
            for path in placed:
                with contextlib.suppress(OSError):
                    os.remove(path)
            raise
        finally:
            _COMMIT["depth"] -= 1
            held, _COMMIT["held"] = _COMMIT["held"], None
        _PLACED.extend(placed)
        if held is not None and not _COMMIT["depth"]:
            signal.raise_signal(held)  # the signal that arrived during the renames, now that they are done
    finally:
        for tmp in tmps.values():
            with contextlib.suppress(OSError):
                if os.path.exists(tmp):
                    os.remove(tmp)
            _PENDING.discard(tmp)


@contextlib.contextmanager
def atomic_path(path: str):
    """Write one file atomically: a temporary path to write, renamed onto ``path`` only on success.

    Parameters
    ----------
    path : str or os.PathLike
        The target (mode 0666 less the umask once placed, as for a plain ``open``).

    Yields
    ------
    str
        The temporary path, in the target's folder.
    """
    with atomic_paths(path) as tmps:
        yield tmps[os.fspath(path)]
