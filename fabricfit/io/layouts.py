"""The array layouts :meth:`fabricfit.io.Profiles.from_arrays` accepts, flattened to long format.

(a) flat: ``depth``, ``x``, ``sigma_yy`` [, ``sigma_err``] 1-D of one length N (``depth`` may be a
scalar); (b) a grid: ``depth`` (D), ``x`` (N), ``sigma_yy`` [and ``sigma_err``] (D, N); (c) blocks:
lists of D per-depth arrays. Mismatched lengths raise a one-line ValueError naming both.
"""

from __future__ import annotations

import numpy as np

from ..guards import real_array


def _is_ragged(v) -> bool:
    return isinstance(v, (list, tuple)) and len(v) > 0 and all(np.ndim(b) >= 1 for b in v)


def flatten(depth, x, s, e):
    if _is_ragged(x) or np.ndim(x) == 2:  # (c) blocks (a 2-D x is D rows of x)
        xs = list(x)
        nb = len(xs)
        ss = list(s) if (_is_ragged(s) or np.ndim(s) == 2) else None
        if ss is None:
            raise ValueError(f"x is a list of {nb} per-depth arrays, so sigma_yy must be one too")
        if len(ss) != nb:
            raise ValueError(f"x has {nb} depth blocks but sigma_yy has {len(ss)}")
        if e is not None and not _is_ragged(e) and np.ndim(real_array("sigma_err", e)) == 0:
            es = [np.full(np.shape(b), float(real_array("sigma_err", e))) for b in xs]
        elif e is not None:
            es = list(e)
            if len(es) != nb:
                raise ValueError(f"x has {nb} depth blocks but sigma_err has {len(es)}")
        else:
            es = None
        ds = list(depth) if isinstance(depth, (list, tuple)) or np.ndim(depth) >= 1 else None
        if ds is None or len(ds) != nb:
            got = "a scalar" if ds is None else f"{len(ds)} entries"
            raise ValueError(f"x has {nb} depth blocks but depth has {got} (give one depth per block)")
        D, X, S, E = [], [], [], []
        for i in range(nb):
            xb = real_array(f"block {i}: x", xs[i])
            sb = real_array(f"block {i}: sigma_yy", ss[i])
            if xb.ndim != 1 or sb.ndim != 1:
                raise ValueError(f"block {i}: x and sigma_yy must be 1-D, got shapes {xb.shape} and {sb.shape}")
            if sb.size != xb.size:
                raise ValueError(f"block {i}: x has {xb.size} points but sigma_yy has {sb.size}")
            if xb.size == 0:
                raise ValueError(f"block {i} is empty: drop it, or give its points")
            db = real_array(f"block {i}: depth", ds[i])
            if db.ndim == 0:
                db = np.full(xb.size, float(db))
            elif db.shape != xb.shape:
                raise ValueError(f"block {i}: x has {xb.size} points but depth has {db.size}")
            D.append(db), X.append(xb), S.append(sb)
            if es is not None:
                eb = real_array(f"block {i}: sigma_err", es[i])
                if eb.ndim == 0:
                    eb = np.full(xb.size, float(eb))
                if eb.shape != xb.shape:
                    raise ValueError(f"block {i}: x has {xb.size} points but sigma_err has {eb.size}")
                E.append(eb)
        cat = lambda L: np.concatenate(L) if L else np.zeros(0)
        return cat(D), cat(X), cat(S), (cat(E) if es is not None else None)

    xa, sa, da = (real_array(k, v) for k, v in (("x", x), ("sigma_yy", s), ("depth", depth)))
    if xa.ndim != 1:
        raise ValueError(f"x must be 1-D, a 2-D (depth, x) array, or a list of per-depth arrays, got shape {xa.shape}")
    if sa.ndim == 2:  # (b) grid
        if da.ndim != 1:
            raise ValueError(
                f"sigma_yy has shape {sa.shape}, so depth must be 1-D with one entry per row, got shape {da.shape}"
            )
        if sa.shape != (da.size, xa.size):
            raise ValueError(
                f"sigma_yy has shape {sa.shape} but depth has {da.size} and x has {xa.size} points "
                f"(expected ({da.size}, {xa.size}))"
            )
        ea = _err_like(e, sa.shape)
        if ea is not None and ea.shape != sa.shape:
            raise ValueError(f"sigma_yy has shape {sa.shape} but sigma_err has shape {ea.shape}")
        ea = None if ea is None else ea.reshape(-1)
        D, X = np.meshgrid(da, xa, indexing="ij")
        return D.reshape(-1), X.reshape(-1), sa.reshape(-1), ea
    if sa.ndim != 1:
        raise ValueError(f"sigma_yy must be 1-D or 2-D (depth, x), got shape {sa.shape}")
    if sa.size != xa.size:  # (a) flat
        raise ValueError(f"x has {xa.size} points but sigma_yy has {sa.size}")
    if da.ndim == 0:
        da = np.full(xa.size, float(da))
    elif da.ndim != 1 or da.size != xa.size:
        raise ValueError(
            f"x has {xa.size} points but depth has {da.size} (give one depth per point, a scalar depth, "
            f"or sigma_yy of shape (len(depth), len(x)))"
        )
    ea = _err_like(e, (xa.size,))
    if ea is not None and ea.shape != (xa.size,):
        raise ValueError(f"x has {xa.size} points but sigma_err has {ea.size}")
    return da, xa, sa, ea


def _err_like(e, shape):
    """sigma_err as an array (a scalar broadcast to ``shape``), or None."""
    if e is None:
        return None
    ea = real_array("sigma_err", e)
    return np.full(shape, float(ea)) if ea.ndim == 0 else ea
