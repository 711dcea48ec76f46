"""Config.activation_dtype: bfloat16 layers in training, float32 everywhere else, and its float32 tail."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax import nn
from mamp_jax.config import Config
from mamp_jax.training import chunk_lengths, fit, low_precision_chunks, make_train, seed_keys, uses_deferred_grads


def test_bad_combinations_are_named():
    with pytest.raises(ValueError, match="activation_dtype='float64'"):
        Config(activation_dtype="float64")
    with pytest.raises(ValueError, match="defer_weight_grads='on'"):
        Config(activation_dtype="bfloat16", defer_weight_grads="on")
    with pytest.raises(ValueError, match="matmul_precision='tensorfloat32'"):
        Config(activation_dtype="bfloat16", matmul_precision="tensorfloat32")
    with pytest.raises(ValueError, match="matmul_precision='float32'"):
        Config(activation_dtype="bfloat16_hidden", matmul_precision="float32")
    with pytest.raises(ValueError, match="activation_dtype_until=1.5"):
        Config(activation_dtype_until=1.5)
    Config(activation_dtype="bfloat16", matmul_precision="bfloat16", defer_weight_grads="off")  # allowed


def _forward(layers=nn.FLOAT32):
    """``(init, forward)`` of the three networks at ``layers``."""
    init, encode, decode, gains, _ = nn.build(hidden=32, n_layers=3, latent_dim=16, dim=2, adaptive_gains=True,
                                              layers=layers)

    def forward(net, x):
        y = encode(net, x)
        return y, decode(net, y), gains(net, y)

    return init, forward


def test_layers_compute_in_bfloat16_and_return_float32():
    init, forward = _forward()
    _, low = _forward(nn.Layers(jnp.bfloat16))
    net = init(jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (64, 2))

    full, mixed = forward(net, x), low(net, x)
    for a, b in zip(full, mixed):
        assert b.dtype == jnp.float32 and a.shape == b.shape
        # bfloat16 keeps 8 significant bits: close, not equal.
        assert 0 < float(jnp.max(jnp.abs(a - b))) < 0.05 * float(jnp.max(jnp.abs(a))) + 1e-3
    assert "bf16" in jax.jit(low).lower(net, x).as_text()
    assert "bf16" not in jax.jit(forward).lower(net, x).as_text()


def test_hidden_bfloat16_keeps_the_last_layers_float32():
    """``Layers(bf16, float32)``: every network's last layer (and so its output) unrounded: the decoder's
    output equals float32 arithmetic on its bf16 last hidden layer, and the last matmuls are f32."""
    init, float32 = _forward()
    net = init(jax.random.key(0))
    x = jax.random.normal(jax.random.key(1), (64, 2))

    def forward(net, x, last=None):
        return _forward(nn.Layers(jnp.bfloat16, last))[1](net, x)

    full, low, hidden = float32(net, x), forward(net, x, None), forward(net, x, jnp.float32)
    y_low, y_hidden = low[0], hidden[0]
    assert y_hidden.dtype == jnp.float32
    # The bf16 encoder's output is on bfloat16's grid; the hidden-only one's is not.
    assert np.array_equal(np.asarray(y_low), np.asarray(y_low.astype(jnp.bfloat16).astype(jnp.float32)))
    assert not np.array_equal(np.asarray(y_hidden), np.asarray(y_hidden.astype(jnp.bfloat16).astype(jnp.float32)))
    # Closer to float32 than the all-bf16 network, and the last layers' dot products are float32.
    assert float(jnp.max(jnp.abs(y_hidden - full[0]))) < float(jnp.max(jnp.abs(y_low - full[0])))
    text = jax.jit(lambda n, x: forward(n, x, jnp.float32)).lower(net, x).as_text()
    dots = [line for line in text.splitlines() if "dot_general" in line]
    assert any("bf16" in d for d in dots) and any("bf16" not in d.split("->")[-1] for d in dots)


def test_the_tape_is_off_with_bfloat16_layers(monkeypatch):
    monkeypatch.setattr(jax, "default_backend", lambda: "gpu")
    assert uses_deferred_grads(Config(), runs=1)  # one model on a GPU: the tape is on...
    assert not uses_deferred_grads(Config(activation_dtype="bfloat16"), runs=1)  # ...not with bf16 layers


def test_float32_tail_counts_whole_chunks():
    config = Config(iterations=4000, select_every=1000, activation_dtype="bfloat16")
    assert [low_precision_chunks(config.replace(activation_dtype_until=u)) for u in (0.0, 0.5, 0.74, 0.75, 1.0)] \
        == [0, 2, 2, 3, 4]
    assert low_precision_chunks(config.replace(activation_dtype="float32")) == 0
    remainder = config.replace(iterations=4500)  # chunks 1000 x 4 and 500
    assert chunk_lengths(remainder) == [1000] * 4 + [500]
    assert low_precision_chunks(remainder) == 5
    assert low_precision_chunks(remainder.replace(activation_dtype_until=0.9)) == 4


@pytest.mark.slow
def test_fit_trains_the_tail_at_float32(tiny_config, two_goal_data):
    """The first chunk of a 1/3-bf16 fit is the all-bf16 fit's; the later chunks are float32 steps."""
    config = tiny_config.replace(iterations=60, chunk=20, select_every=0, activation_dtype="bfloat16")
    keys, data = seed_keys(0, 2), two_goal_data.dataset
    all_low = fit(config, data, keys, progress=False)
    tail = fit(config.replace(activation_dtype_until=1 / 3), data, keys, progress=False)
    full = fit(config.replace(activation_dtype="float32"), data, keys, progress=False)
    np.testing.assert_array_equal(tail.logs["loss"][:, :20], all_low.logs["loss"][:, :20])
    assert not np.array_equal(tail.logs["loss"][:, 20:], all_low.logs["loss"][:, 20:])
    # The bf16 stretch differs from float32 training, slightly.
    first = np.abs(all_low.logs["loss"][:, :20] - full.logs["loss"][:, :20])
    assert 0 < first.max() < 0.05 * np.abs(full.logs["loss"][:, :20]).max()
    # The pure train(key) follows the same schedule.
    _, logs = jax.jit(jax.vmap(make_train(config.replace(activation_dtype_until=1 / 3), data)))(keys)
    np.testing.assert_allclose(np.asarray(logs["loss"]), tail.logs["loss"], rtol=2e-2, atol=1e-5)
    assert tail.logs["loss"][:, -10:].mean() < tail.logs["loss"][:, :10].mean()
