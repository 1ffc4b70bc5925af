"""MCMC convergence diagnostics in NumPy: rank-normalised split R-hat, bulk and tail effective sample sizes.

The definitions of Vehtari et al. (2021), as blackjax.diagnostics and ArviZ compute them (tested against both):

    R-hat   = max(R(z(split x)), R(z(|split x - median|))),   R = sqrt((B/W + N - 1) / N),
    ESS     = C N / tau,  tau = -1 + 2 sum_t P_t  (Geyer's initial monotone sequence of autocorrelation pairs),
    bulk    = ESS(z(split x)),   tail = min(ESS(I[x <= q_05]), ESS(I[x >= q_95])) on the split chains,

with z the rank normalisation Phi^-1((rank - 3/8) / (n + 1/4)) over all draws (average ranks for ties), B and W
the between- and within-chain variances. NumPy, not JAX: a compiled diagnostic costs a compilation (~5-13 s) per
number of draws, these cost milliseconds.
"""

from __future__ import annotations

import numpy as np

TAIL_PROB = 0.9


def _split(x: np.ndarray) -> np.ndarray:
    """(Q, C, N) -> (Q, 2C, N // 2): each chain's halves as two chains (an odd last draw dropped); N >= 4."""
    if x.ndim != 3 or x.shape[2] < 4:
        raise ValueError(
            f"the diagnostics need draws (quantities, chains, draws) with >= 4 draws a chain, got {x.shape}"
        )
    half = x.shape[2] // 2
    return np.concatenate([x[:, :, :half], x[:, :, half : 2 * half]], axis=1)


def _rank_normalised(x: np.ndarray) -> np.ndarray:
    """z-scores of the average ranks over every chain's draws, per quantity; NaN for a quantity with a NaN."""
    from scipy.special import ndtri  # here: scipy.stats and scipy.fft cost ~1 s of `import fabricfit`
    from scipy.stats import rankdata

    Q, C, N = x.shape
    flat = x.reshape(Q, C * N)
    ranks = rankdata(flat, method="average", axis=1, nan_policy="propagate")
    z = ndtri((ranks - 3.0 / 8.0) / (C * N + 0.25))
    z[np.any(np.isnan(flat), axis=1)] = np.nan
    return z.reshape(Q, C, N)


def _psrf(x: np.ndarray) -> np.ndarray:
    """Gelman-Rubin R = sqrt((B/W + N - 1) / N) of (Q, C, N) draws."""
    N = x.shape[2]
    between = N * x.mean(axis=2).var(axis=1, ddof=1)
    within = x.var(axis=2, ddof=1).mean(axis=1)
    with np.errstate(divide="ignore", invalid="ignore"):
        return np.sqrt((between / within + N - 1) / N)


def rhat(x: np.ndarray) -> np.ndarray:
    """Rank-normalised split R-hat (the larger of the bulk and the folded one) of (Q, C, N) draws: (Q,)."""
    s = _split(np.asarray(x, float))
    folded = np.abs(s - np.median(s.reshape(s.shape[0], -1), axis=1)[:, None, None])
    return np.maximum(_psrf(_rank_normalised(s)), _psrf(_rank_normalised(folded)))


def ess(x: np.ndarray) -> np.ndarray:
    """Effective sample size of (Q, C, N) draws (Geyer's initial monotone sequence, as Stan): (Q,). 0 for a
    quantity that never moves, NaN for one with a NaN."""
    x = np.asarray(x, float)
    if x.ndim != 3 or x.shape[2] < 2:
        raise ValueError(f"ess needs draws (quantities, chains, draws) with >= 2 draws a chain, got {x.shape}")
    from scipy.fft import next_fast_len

    Q, C, N = x.shape
    varies = np.any(x != x[:, :, :1], axis=(1, 2))
    mean = x.mean(axis=2, keepdims=True)
    m = next_fast_len(2 * N)
    f = np.fft.rfft(x - mean, n=m, axis=2)
    acov = np.fft.irfft(f * np.conjugate(f), n=m, axis=2)[:, :, :N] / N
    mean_acov = acov.mean(axis=1)  # (Q, N)
    var0 = mean_acov[:, 0] * N / (N - 1.0)
    degenerate = np.isfinite(var0) & (~varies | (var0 <= 0.0))
    wvar = var0 * (N - 1.0) / N + (mean[:, :, 0].var(axis=1, ddof=1) if C > 1 else 0.0)
    wvar = np.where(degenerate, 1.0, wvar)
    n_even = N - N % 2
    with np.errstate(divide="ignore", invalid="ignore"):
        rho = np.concatenate([np.ones((Q, 1)), 1.0 - (var0[:, None] - mean_acov[:, 1:n_even]) / wvar[:, None]], 1)
    even, odd = rho[:, 0::2], rho[:, 1::2]
    T = even.shape[1]
    positive = np.cumprod(even + odd > 0.0, axis=1).astype(bool)  # the initial positive sequence
    last = np.where(positive.any(axis=1), positive.sum(axis=1) - 1, 0)
    rows = np.arange(Q)
    nxt = np.minimum(last + 1, T - 1)  # the pair after the sequence (clamped, as JAX's gather)
    odd = np.where(positive, odd, 0.0)
    keep_even = positive.copy()
    inside = last + 1 < T
    keep_even[rows[inside], last[inside] + 1] = even[rows[inside], last[inside] + 1] > 0
    even = np.where(keep_even, even, 0.0)
    pair = even + odd
    running = np.minimum.accumulate(pair, axis=1)  # the monotone sequence
    prev = np.concatenate([pair[:, :1], running[:, :-1]], axis=1)
    lowered = pair > prev
    even = np.where(lowered, running / 2.0, even)
    odd = np.where(lowered, running / 2.0, odd)
    tau = -1.0 + 2.0 * np.sum(even + odd, axis=1) - even[rows, nxt]
    tau = np.maximum(tau, 1.0 / np.log10(C * N))
    out = np.where(degenerate, 0.0, C * N / tau)
    return np.where(np.any(np.isnan(x), axis=(1, 2)), np.nan, out)


def ess_bulk(x: np.ndarray) -> np.ndarray:
    """ESS of the rank-normalised split chains of (Q, C, N) draws: (Q,)."""
    return ess(_rank_normalised(_split(np.asarray(x, float))))


def ess_tail(x: np.ndarray, prob: float = TAIL_PROB) -> np.ndarray:
    """The smaller ESS of the indicators of the (1 - prob)/2 and (1 + prob)/2 quantiles' tails of the split chains of
    (Q, C, N) draws: (Q,). (With an infinite draw beside a quantile NumPy's interpolation gives NaN where
    blackjax's gives inf: a quantity with infinite draws has no meaningful tail ESS either way.)"""
    s = _split(np.asarray(x, float))
    flat = s.reshape(s.shape[0], -1)
    lo, hi = (np.quantile(flat, q, axis=1)[:, None, None] for q in ((1 - prob) / 2, (1 + prob) / 2))
    out = np.minimum(ess((s <= lo).astype(float)), ess((s >= hi).astype(float)))
    return np.where(np.any(np.isnan(s), axis=(1, 2)), np.nan, out)


def diagnostics(X: np.ndarray) -> np.ndarray:
    """(R-hat, bulk ESS, tail ESS) of every quantity of X (quantities, chains, draws): (Q, 3)."""
    return np.stack([rhat(X), ess_bulk(X), ess_tail(X)], axis=1)
