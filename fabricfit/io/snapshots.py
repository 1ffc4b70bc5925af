"""One snapshot of a file that holds several (a LAMMPS dump's timestep, a MercuryDPM time, a PeGS frame), and the
other numeric arguments of the grain readers: checked alike by every reader (:func:`real_argument`), and a snapshot
the file lacks refused in the same words (:func:`missing_snapshot`)."""

from __future__ import annotations

import math
import numbers

#: how many of a file's snapshots a refusal lists
SHOWN = 8


def real_argument(value, name: str, *, integer: bool = False):
    """``value`` as a real, finite number: an int where ``integer`` (a timestep, a frame), else a float. None
    passes (the readers' default: the last snapshot). One-line TypeError naming ``name`` for what is not a
    number (a string, a bool), ValueError for a number that is not finite or, with ``integer``, not integral."""
    if value is None:
        return None
    what = "an integer" if integer else "a real number"
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(f"{name} must be {what}, got {value!r} ({type(value).__name__})")
    if integer and isinstance(value, numbers.Integral):
        return int(value)
    try:
        v = float(value)
    except OverflowError:
        raise ValueError(f"{name} must be finite, got a number of {len(str(value))} digits") from None
    if not math.isfinite(v):
        raise ValueError(f"{name} must be finite, got {value!r}")
    if integer:
        if not v.is_integer():
            raise ValueError(f"{name} must be an integer, got {value!r}")
        return int(v)
    return v


def listing(values, fmt=str) -> str:
    """A file's snapshots for a message: all of them up to :data:`SHOWN`, else the first ones, the last and the
    count."""
    values = list(values)
    if len(values) <= SHOWN:
        return ", ".join(fmt(v) for v in values)
    return f"{', '.join(fmt(v) for v in values[:SHOWN])}, ..., {fmt(values[-1])} ({len(values)} in all)"


def missing_snapshot(label: str, asked: str, values, fmt=str) -> ValueError:
    """The refusal of a snapshot ``label`` lacks: "<label>: no <asked> (the file has a, b, ...)"."""
    return ValueError(f"{label}: no {asked} (the file has {listing(values, fmt)})")
