"""The fusion barrier leaves every value in range unchanged."""

import numpy as np
import jax
import jax.numpy as jnp

from jaxqnav._fusion import MATERIALIZE_LIMIT, materialize


def test_materialize_is_identity_on_its_whole_range():
    x = jnp.arange(MATERIALIZE_LIMIT, dtype=jnp.int32)
    y = jax.jit(materialize)(x)
    assert np.array_equal(np.asarray(y), np.asarray(x))


def test_materialize_keeps_the_value_computed_once():
    def heavy(x):
        for _ in range(10):
            x = (x ^ (x >> 3)) * 3 + 1
        return x & 7

    def f(x, barrier):
        a = barrier(heavy(x))
        return a * 2, a + 5, a ^ 7

    x = jnp.arange(256, dtype=jnp.int32)
    plain = jax.jit(lambda v: f(v, lambda a: a)).lower(x).compile().as_text()
    fenced = jax.jit(lambda v: f(v, materialize)).lower(x).compile().as_text()
    # without the barrier XLA recomputes the chain in each of the 3 consumers
    assert fenced.count("multiply(") < plain.count("multiply(")


def test_materialize_nonnegative_is_bit_exact():
    from jaxqnav._fusion import materialize_nonnegative

    rng = np.random.default_rng(0)
    x = np.concatenate([rng.uniform(0, 1e3, 1_000_000), 10 ** rng.uniform(-18, 18, 1_000_000),
                        [0.0, 1e-18, 1.0, 1e18]]).astype(np.float32)
    y = np.asarray(jax.jit(materialize_nonnegative)(jnp.asarray(x)))
    assert np.array_equal(y.view(np.uint32), x.view(np.uint32))
