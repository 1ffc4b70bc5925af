"""The sampler's blocks against blackjax: fabricfit's chain_block (window adaptation from blackjax's public parts,
run as blocks of one program with the plan as data) takes, step for step, the positions blackjax's own staged
window adaptation (dense Welford metric, Stan's schedule) and NUTS take from the same keys and start."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import fabricfit  # noqa: F401  (float64)
from fabricfit.inverse import chains


def test_chain_blocks_take_blackjaxs_window_adaptation_steps():
    import blackjax
    from blackjax.adaptation.metric_recipes import lookup_recipe
    from blackjax.adaptation.staged_adaptation import _make_engine, build_schedule

    S = jnp.array([[1.0, 0.8], [0.8, 2.0]])
    P = jnp.linalg.inv(S)
    logdensity = lambda x: -0.5 * x @ P @ x  # noqa: E731
    inv = jnp.array([[2.0, 0.3], [0.3, 0.5]])  # a seeded, non-identity inverse mass matrix
    w0, key, warmup, draws = jnp.array([1.5, -0.7]), jax.random.key(3), 200, 20  # two slow windows, 7 blocks

    block = jax.jit(lambda st, first, p: chains.chain_block(logdensity, 10, st, first, w0, inv, key, p))
    init, _, _ = chains.window_adaptation()
    shapes = jax.eval_shape(lambda u: chains.ChainState(blackjax.nuts.init(u, logdensity), *init(u, None)), w0)
    st = jax.tree.map(lambda s: np.zeros(s.shape, s.dtype), shapes)
    outs = []
    for b, p in enumerate(chains.plan_of(warmup, draws)):
        st, out = block(st, np.bool_(b == 0), p)
        outs.append(np.asarray(out[0]))
    ours = np.concatenate(outs)[: warmup + draws]

    core = lookup_recipe("welford_dense").build_core(initial_inverse_mass_matrix=inv)
    a_init, a_step, a_final = _make_engine(core, target_acceptance_rate=chains.TARGET_ACCEPTANCE)
    kernel = blackjax.nuts.build_kernel()

    def warm(carry, xs):
        i, stage = xs
        s, a = carry
        s, info = kernel(jax.random.fold_in(key, i), s, logdensity, a.step_size, a.inverse_mass_matrix,
                         max_num_doublings=10)  # fmt: skip
        return (s, a_step(a, stage, s.position, s.logdensity_grad, info.acceptance_rate, i)), s.position

    start = (blackjax.nuts.init(w0, logdensity), a_init(w0, chains.INITIAL_STEP_SIZE))
    (s, a), theirs_warm = jax.jit(lambda c, xs: jax.lax.scan(warm, c, xs))(
        start, (jnp.arange(warmup), build_schedule(warmup))
    )
    eps, imm = a_final(a)
    step = blackjax.nuts(logdensity, step_size=eps, inverse_mass_matrix=imm, max_num_doublings=10).step

    def draw(s, i):
        s, _ = step(jax.random.fold_in(key, i), s)
        return s, s.position

    _, theirs_draws = jax.jit(lambda s: jax.lax.scan(draw, s, jnp.arange(warmup, warmup + draws)))(s)
    theirs = np.concatenate([np.asarray(theirs_warm), np.asarray(theirs_draws)])
    np.testing.assert_allclose(ours, theirs, rtol=0, atol=1e-12)
    assert float(np.exp(st.step_size_state.log_step_size_avg)) == pytest.approx(float(eps), rel=1e-12)
    np.testing.assert_allclose(np.asarray(st.mass_state.inverse_mass_matrix), np.asarray(imm), rtol=1e-12)


def test_an_inverse_mass_matrix_of_the_wrong_shape_is_refused():
    with pytest.raises(ValueError, match=r"inv_mass must be a \(3, 3\) matrix"):
        chains.run_chains(None, None, None, None, 1.0, None, np.zeros((2, 3)), np.ones(3), None, None, warmup=10,
                          draws=10, log_prior=None, max_tree_depth=5)  # fmt: skip


def test_the_plan_pads_the_last_block_and_marks_the_warmup():
    plan = chains.plan_of(45, 19)
    assert plan.shape == (2, chains.BLOCK, 5)
    flat = plan.reshape(-1, 5)
    assert list(flat[:, 0]) == list(range(2 * chains.BLOCK))
    assert flat[:, 3].sum() == 45 and flat[:45, 3].all() and flat[:, 4].sum() == 64 and not flat[64:, 4].any()
    np.testing.assert_array_equal(flat[:45, 1:3], chains.stan_schedule(45))
