"""mamp_jax.emulate: bfloat16-rounded matmul operands, float32 accumulation, on any backend."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from mamp_jax.emulate import round_dot_operands


def _r(a):
    return a.astype(jnp.bfloat16).astype(jnp.float32)


def _hp(a, b):
    return jnp.matmul(a, b, precision=jax.lax.Precision.HIGHEST)


@pytest.fixture
def arrays():
    k1, k2 = jax.random.split(jax.random.key(3))
    return jax.random.normal(k1, (16, 32)), jax.random.normal(k2, (32, 8))


def test_forward_and_backward_matmuls_see_rounded_operands(arrays):
    x, w = arrays
    loss = lambda w, x: jnp.sum((x @ w) ** 2)
    grad = jax.jit(round_dot_operands(jax.grad(loss)))(w, x)
    # By hand: forward x @ w with both rounded; backward x.T @ (2 x w) with x and the cotangent rounded.
    expected = _hp(_r(x).T, _r(2.0 * _hp(_r(x), _r(w))))
    np.testing.assert_allclose(grad, expected, rtol=2e-5, atol=1e-4)
    exact = jax.grad(loss)(w, x)
    assert np.max(np.abs(grad - exact)) > 10 * np.max(np.abs(grad - expected))  # the rounding shows


def test_matmuls_inside_scan_while_cond_and_jit_are_rounded(arrays):
    x, w = arrays
    w2 = w[:8]

    @jax.jit
    def inner(h):
        return jnp.tanh(h @ w2)

    def f(x, w):
        h = jnp.tanh(x @ w)
        h, _ = jax.lax.scan(lambda c, _: (inner(c), None), h, None, length=2)
        h = jax.lax.while_loop(lambda s: s[0] < 2, lambda s: (s[0] + 1, jnp.tanh(s[1] @ w2)), (0, h))[1]
        return jax.lax.cond(jnp.sum(h) > -1e9, lambda h: h @ w2, lambda h: h, h)

    def by_hand(x, w):
        h = jnp.tanh(_hp(_r(x), _r(w)))
        for _ in range(4):
            h = jnp.tanh(_hp(_r(h), _r(w2)))
        return _hp(_r(h), _r(w2))

    got = round_dot_operands(f)(x, w)
    np.testing.assert_allclose(got, by_hand(x, w), rtol=1e-5, atol=1e-5)
    assert np.max(np.abs(f(x, w) - got)) > 1e-4


def test_integer_matmuls_and_pytrees_pass_through():
    a = {"m": jnp.arange(6, dtype=jnp.int32).reshape(2, 3)}
    out = round_dot_operands(lambda t: {"y": t["m"] @ t["m"].T})(a)
    np.testing.assert_array_equal(out["y"], a["m"] @ a["m"].T)


@pytest.mark.slow
def test_training_rounds_every_matmul_operand(tiny_config, two_goal_data):
    """With and without the deferred weight gradients: as many matmuls as in float32, each of its two
    operands rounded; and training still learns."""
    from mamp_jax.training import fit, make_trainer, seed_keys

    data = jax.tree.map(jnp.asarray, two_goal_data.dataset)
    for defer in ("off", "on"):
        counts = {}
        for precision in ("default", "bfloat16_emulated"):
            trainer = make_trainer(tiny_config.replace(defer_weight_grads=defer, matmul_precision=precision),
                                   data.demos.shape[-1])
            state = trainer.init(jax.random.key(0), data)
            text = str(jax.make_jaxpr(lambda s, t=trainer: t.run(s, data, 2))(state))
            counts[precision] = (text.count("dot_general["), text.count("new_dtype=bfloat16"))
        assert counts["default"][0] > 20 and counts["default"][1] == 0
        assert counts["bfloat16_emulated"] == (counts["default"][0], 2 * counts["default"][0])
    runs = {p: fit(tiny_config.replace(matmul_precision=p, iterations=150, chunk=50), two_goal_data.dataset,
                   seed_keys(0, 1), progress=False).logs["loss"][0] for p in ("default", "bfloat16_emulated")}
    emulated = runs["bfloat16_emulated"]
    assert np.isfinite(emulated).all() and emulated[-20:].mean() < 0.5 * emulated[:20].mean()
    assert not np.allclose(emulated, runs["default"])  # it is not float32 training under another name


def test_tf32_rounding_keeps_ten_mantissa_bits_to_nearest_even():
    from mamp_jax.emulate import round_to_tf32

    ulp = 2.0**-10
    x = jnp.array([1.0 + ulp / 2, 1.0 + 3 * ulp / 2, 1.0 + ulp / 2 + 2.0**-20, -3.14159265, jnp.inf, -jnp.inf])
    got = np.asarray(round_to_tf32(x))
    # Ties go to the even mantissa (1 and 1 + 2 ulp), anything above a tie up; the sign and infinities kept.
    np.testing.assert_array_equal(got[:3], [1.0, 1.0 + 2 * ulp, 1.0 + ulp])
    assert got[3] == -3.140625 and got[4] == np.inf and got[5] == -np.inf
    assert np.isnan(np.asarray(round_to_tf32(jnp.array([jnp.nan])))[0])
    y = jax.random.normal(jax.random.key(0), (10_000,)) * 1e3
    r = np.asarray(round_to_tf32(y))
    assert np.all(r.view(np.uint32) & 0x1FFF == 0)  # the 13 dropped bits are zero
    rel = np.abs(r - np.asarray(y)) / np.abs(np.asarray(y))
    assert rel.max() <= 2.0**-11 and rel.max() > 2.0**-12  # half an ulp at most, and it does round


def test_tf32_operands_in_a_matmul(arrays):
    from mamp_jax.emulate import round_to_tf32

    x, w = arrays
    got = round_dot_operands(lambda a, b: a @ b, "tensorfloat32")(x, w)
    np.testing.assert_allclose(got, _hp(round_to_tf32(x), round_to_tf32(w)), rtol=1e-5, atol=1e-5)
    assert not np.allclose(got, _hp(x, w), rtol=1e-6, atol=1e-6)
