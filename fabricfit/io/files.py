"""File output helpers: every destination is checked before work starts, and every file is written
atomically (temporary file in the target's folder, then rename) with the permissions the umask gives."""

from __future__ import annotations

import contextlib
import os
import tempfile


def check_destinations(*paths) -> None:
    """One-line ValueError, naming the user's path, unless every path can be written: distinct files,
    not folders, in folders that exist and are writable. Call it before the work that fills them."""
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


@contextlib.contextmanager
def atomic_path(path: str):
    """Yield a temporary path in the target's folder; rename it onto ``path`` only on success (mode
    0666 less the umask, as for a plain ``open``)."""
    path = os.fspath(path)
    check_destinations(path)
    folder = os.path.dirname(os.path.abspath(path))
    suffix = os.path.splitext(path)[1]
    try:
        fd, tmp = tempfile.mkstemp(prefix=".fabricfit-", suffix=suffix, dir=folder)
    except OSError as exc:
        raise ValueError(f"{path}: cannot write there ({exc.strerror})") from None
    os.close(fd)
    try:
        yield tmp
        os.chmod(tmp, 0o666 & ~_umask())
        os.replace(tmp, path)
    finally:
        if os.path.exists(tmp):
            os.remove(tmp)
