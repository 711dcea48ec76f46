"""Training: loss decreases, seeds vmap, determinism, one compilation per chunk length."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.training import fit, make_train, make_trainer, seed_keys


def test_training_reduces_the_loss(tiny_config, two_goal_data):
    result = fit(tiny_config.replace(iterations=150, chunk=50), two_goal_data.dataset, seed_keys(0, 1),
                 progress=False)
    loss = result.logs["loss"][0]
    assert loss.shape == (150,)
    assert loss[-20:].mean() < 0.5 * loss[:20].mean()


@pytest.mark.slow
def test_vmapped_seeds_equal_separate_runs(tiny_config, two_goal_data):
    train = make_train(tiny_config, two_goal_data.dataset)
    keys = seed_keys(3, 2)
    params_v, logs_v = jax.jit(jax.vmap(train))(keys)
    for i in range(2):
        params_i, logs_i = jax.jit(train)(keys[i])
        np.testing.assert_allclose(logs_v["loss"][i], logs_i["loss"], rtol=2e-3, atol=1e-6)
        for a, b in zip(jax.tree.leaves(params_v.net), jax.tree.leaves(params_i.net)):
            np.testing.assert_allclose(np.asarray(a[i]), np.asarray(b), rtol=1e-3, atol=1e-4)
    # Different seeds give different models.
    assert not np.allclose(logs_v["loss"][0], logs_v["loss"][1])


def test_same_seed_same_result_bit_exact(tiny_config, two_goal_data):
    a = fit(tiny_config, two_goal_data.dataset, seed_keys(7, 1), progress=False)
    b = fit(tiny_config, two_goal_data.dataset, seed_keys(7, 1), progress=False)
    for x, y in zip(jax.tree.leaves(a.params), jax.tree.leaves(b.params)):
        np.testing.assert_array_equal(np.asarray(x), np.asarray(y))


@pytest.mark.slow
def test_chunked_fit_equals_one_scan(tiny_config, two_goal_data):
    """The host loop over jitted chunks computes exactly the pure train(key)."""
    config = tiny_config.replace(iterations=60, chunk=25)  # chunks 25, 25, 10
    chunked = fit(config, two_goal_data.dataset, seed_keys(0, 1), progress=False)
    params, logs = jax.jit(make_train(config, two_goal_data.dataset))(seed_keys(0, 1)[0])
    np.testing.assert_allclose(chunked.logs["loss"][0], logs["loss"], rtol=1e-4, atol=1e-7)


def test_run_compiles_once_per_chunk_length(tiny_config, two_goal_data):
    trainer = make_trainer(tiny_config, 2)
    traces = []

    def run(state, data):
        traces.append(1)  # Python side effect: happens only while tracing
        return trainer.run(state, data, 10)

    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    run = jax.jit(run)
    state = jax.jit(trainer.init)(jax.random.key(0), data)
    for _ in range(3):
        state, _ = run(state, data)
    assert len(traces) == 1
    assert int(state.step) == 30


def test_seed_keys_are_stable_across_sweep_sizes():
    a = jax.random.key_data(seed_keys(0, 4))
    b = jax.random.key_data(seed_keys(2, 2))
    np.testing.assert_array_equal(np.asarray(a[2:]), np.asarray(b))


def test_selection_keeps_the_best_scoring_checkpoint(tiny_config, two_goal_data):
    from mamp_jax.selection import TIE_TOLERANCE, Score, better, score

    config = tiny_config.replace(iterations=90, select_every=30, select_grid=4, select_steps=30, select_points=10)
    trainer = make_trainer(config, 2)
    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    state = trainer.init(jax.random.key(1), data)
    scores, nets = [], []
    run = jax.jit(lambda s, d: trainer.run(s, d, 30))  # compiled once for the three checkpoints
    for _ in range(3):
        state, _ = run(state, data)
        nets.append(state.net)
        scores.append(score(trainer.method.model, trainer.params(state, data)._replace(net=state.net), data, config))
    # The kept model: fewest failures, ties to the later checkpoint unless its error is over 2 % above the
    # lowest error of the tie so far.
    best, reference = 0, float(scores[0].error)
    for i in (1, 2):
        f, e, fb = float(scores[i].failures), float(scores[i].error), float(scores[best].failures)
        if f < fb:
            best, reference = i, e
        elif f == fb and e <= reference * (1 + TIE_TOLERANCE):
            best, reference = i, min(e, reference)
    assert int(state.best_step) == 30 * (best + 1)
    for a, b in zip(jax.tree.leaves(state.best_net), jax.tree.leaves(nets[best])):
        np.testing.assert_array_equal(np.asarray(a), np.asarray(b))
    assert bool(better(Score(jnp.float32(1), jnp.float32(9)), Score(jnp.float32(2), jnp.float32(0))))
    assert not bool(better(Score(jnp.float32(2), jnp.float32(0)), Score(jnp.float32(1), jnp.float32(9))))
    assert bool(better(Score(jnp.float32(1), jnp.float32(1)), Score(jnp.float32(1), jnp.float32(2))))
    # Ties: a later checkpoint 1 % worse is kept, one 5 % worse is not; an all-failing early one never wins.
    assert bool(better(Score(jnp.float32(4), jnp.float32(1.01)), Score(jnp.float32(4), jnp.float32(1.0))))
    assert not bool(better(Score(jnp.float32(4), jnp.float32(1.05)), Score(jnp.float32(4), jnp.float32(1.0))))


def test_cosine_learning_rate_decays_to_the_final_fraction(tiny_config):
    from mamp_jax.training import make_optimizer

    params = {"w": jnp.ones(3)}
    grads = {"w": jnp.ones(3)}
    sizes = {}
    for fraction in (1.0, 0.1):
        opt = make_optimizer(tiny_config.replace(iterations=100, lr_final_fraction=fraction, weight_decay=0.0))
        state = opt.init(params)
        steps = []
        for _ in range(101):
            update, state = opt.update(grads, state, params)
            steps.append(float(jnp.abs(update["w"][0])))
        sizes[fraction] = steps
    lr = tiny_config.learning_rate
    np.testing.assert_allclose(sizes[1.0][0], lr, rtol=1e-3)  # Adam's first step is the learning rate
    np.testing.assert_allclose(sizes[1.0][-1], lr, rtol=1e-3)
    np.testing.assert_allclose(sizes[0.1][0], lr, rtol=1e-3)
    np.testing.assert_allclose(sizes[0.1][50], lr * (0.1 + 0.9 * 0.5), rtol=1e-2)  # half-way down the cosine
    np.testing.assert_allclose(sizes[0.1][100], 0.1 * lr, rtol=1e-2)


def _dot_algorithms(config, data):
    trainer = make_trainer(config, data.demos.shape[-1])
    data = jax.tree.map(jnp.asarray, data)
    state = trainer.init(jax.random.key(0), data)
    text = str(jax.make_jaxpr(lambda s: trainer.run(s, data, 2))(state))
    return text.count("dot_general["), text.count("precision=BF16_BF16_F32")


def test_matmul_precision_reaches_every_training_matmul(tiny_config, two_goal_data):
    """bfloat16 applies to the forward, backward and deferred weight-gradient matmuls alike; default to none."""
    for defer in ("off", "on"):
        config = tiny_config.replace(defer_weight_grads=defer)
        n_dots, n_bf16 = _dot_algorithms(config, two_goal_data.dataset)
        assert n_dots > 20 and n_bf16 == 0
        n_dots, n_bf16 = _dot_algorithms(config.replace(matmul_precision="bfloat16"), two_goal_data.dataset)
        assert n_bf16 == n_dots
    bf16 = fit(tiny_config.replace(matmul_precision="bfloat16", iterations=150, chunk=50), two_goal_data.dataset,
               seed_keys(0, 1), progress=False)
    loss = bf16.logs["loss"][0]
    assert np.isfinite(loss).all() and loss[-20:].mean() < 0.5 * loss[:20].mean()


def test_unknown_matmul_precision_is_rejected(tiny_config):
    import pytest

    with pytest.raises(ValueError, match="matmul_precision='fp8'"):
        tiny_config.replace(matmul_precision="fp8")


def test_a_chain_of_ties_cannot_drift_from_the_lowest_error(tiny_config, two_goal_data, monkeypatch):
    """Checkpoint errors 1.00, 1.015, 1.03 with equal failures: the second is kept (within 2 %), the third not
    (3 % above the lowest), although it is within 2 % of the second."""
    import mamp_jax.trainer as trainer_module
    from mamp_jax.selection import Score

    trainer = make_trainer(tiny_config.replace(select_every=30), 2)
    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    state = trainer.init(jax.random.key(0), data)
    errors = iter([1.0, 1.015, 1.03])
    monkeypatch.setattr(trainer_module, "score", lambda *a: Score(jnp.float32(2.0), jnp.float32(next(errors))))
    for step in (30, 60, 90):
        state = trainer.select(state._replace(step=jnp.int32(step)), data)
    assert int(state.best_step) == 60 and float(state.best_score.error) == pytest.approx(1.0)
