"""How much memory a batched solve takes, so that a fit too large is refused before it allocates.

A Levenberg-Marquardt solve of P (dataset, start) pairs over N points and n free parameters holds, per pair,
the residuals and two Jacobians (physical and unconstrained), the QR factors of the damped system and the
model's forward-mode tangents: bytes ~ P (N (n + 1) c_point + layer), with c_point measured from XLA's own
memory analysis of the compiled solve (``benchmarks/memory.py`` prints both) and, for a layer, the reflected
field's amplitudes at every depth and wavenumber node and one chunk of the point synthesis, per tangent.
"""

from __future__ import annotations

from ..guards import check_memory
from ..response.layer import POINT_CHUNK
from .joint import parts_of

BYTES_PER_POINT_COLUMN = 8 * 12  # c_point: float64 words per point and Jacobian column (measured: ~9, see above)
BASE_BYTES = 16 << 20  # the compiled program and its small buffers (beyond the process's own baseline)


def pair_bytes(model, points) -> float:
    """Estimated bytes one (dataset, start) pair of a batched solve of ``model`` at ``points`` needs."""
    parts = parts_of(model)
    per = tuple(points) if len(parts) > 1 else (points,)
    n = len(model.names) + 1
    total = 0.0
    for part, pts in zip(parts, per):
        total += pts.n_points * n * BYTES_PER_POINT_COLUMN
        n_k = part.resolution.n_k
        if n_k:  # a spectral part: amplitudes (n_k, 3, D) and a synthesis chunk (n_k, 3, chunk), complex, per tangent
            depths = len(pts.depths)
            total += n_k * 3 * (depths + min(pts.n_points, POINT_CHUNK)) * 16 * n * 4
    return total


def check_solve_memory(model, points, pairs: int, what: str, way_out: str) -> None:
    """One-line ValueError before a solve of ``pairs`` pairs that would not fit in the memory available."""
    check_memory(BASE_BYTES + pairs * pair_bytes(model, points), what, way_out)
