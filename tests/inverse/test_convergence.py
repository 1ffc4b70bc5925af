"""R-hat and the effective sample sizes in NumPy against blackjax.diagnostics (an independent, JAX implementation
of the same definitions) on chains that mix, stick, drift apart, tie and hold a NaN, at the fewest draws."""

import numpy as np
import pytest

from fabricfit.inverse import convergence


def blackjax_diagnostics(X):
    import jax
    import jax.numpy as jnp
    from blackjax.diagnostics import ess_bulk, ess_tail, rhat

    return np.asarray(jax.vmap(lambda x: jnp.stack([rhat(x), ess_bulk(x), ess_tail(x)]))(jnp.asarray(X)))


def chains(C, N, seed=0):
    rng = np.random.default_rng(seed)
    X = rng.standard_normal((5, C, N))
    X[1] = 0.1 * np.cumsum(X[1], axis=1) + X[1]  # strongly autocorrelated
    X[2, 0] += 2.0  # one chain apart from the others
    X[3] = np.round(X[3])  # ties
    X[4] = np.exp(X[4])  # skewed
    return X


@pytest.mark.parametrize("C, N", [(2, 5), (1, 50), (4, 333)])  # the fewest draws, one chain, a usual run
def test_equal_to_blackjax(C, N):
    X = chains(C, N, seed=C * N)
    np.testing.assert_allclose(convergence.diagnostics(X), blackjax_diagnostics(X), rtol=1e-10, atol=1e-10)


def test_extremes():
    """A quantity that never moves: ESS 0, R-hat NaN (undefined: no spread within or between chains); a NaN draw:
    NaN for that quantity alone; chains that disagree: R-hat far above 1; independent draws: ESS near C x N."""
    X = chains(4, 200, seed=1)
    X[0] = 3.0
    X[3, 1, 7] = np.nan
    d = convergence.diagnostics(X)
    assert np.isnan(d[0, 0]) and d[0, 1] == 0 and d[0, 2] == 0
    assert np.all(np.isnan(d[3])) and np.all(np.isfinite(d[[1, 2, 4]]))
    assert d[2, 0] > 1.2 and d[1, 1] < 100
    rng = np.random.default_rng(2)
    iid = convergence.diagnostics(rng.standard_normal((20, 4, 500)))
    assert np.all(np.abs(iid[:, 0] - 1) < 0.01) and 1500 < np.median(iid[:, 1]) < 2500
    np.testing.assert_allclose(convergence.diagnostics(X)[1:3], blackjax_diagnostics(X)[1:3], rtol=1e-10)


def test_too_few_draws_is_a_one_line_error():
    with pytest.raises(ValueError, match=">= 4 draws a chain"):
        convergence.rhat(np.zeros((1, 2, 3)))
    with pytest.raises(ValueError, match=">= 2 draws a chain"):
        convergence.ess(np.zeros((1, 2, 1)))
