"""Watkins' Q(lambda) trace rules against hand-computed values."""

import jax.numpy as jnp
import numpy as np
import pytest

from jaxqnav.learning.q_lambda import mark_trace, trace_update


@pytest.mark.parametrize("replacing, expected_sa", [(True, 1.0), (False, 1.0 + 0.5 * 0.8)])
def test_mark_trace_decays_then_marks(replacing, expected_sa):
    e = jnp.zeros((3, 2)).at[1, 0].set(1.0).at[2, 1].set(0.5)
    out = np.asarray(mark_trace(e, 1, 0, True, 0.5, replacing))
    assert out[2, 1] == pytest.approx(0.25)
    # the visited pair: decayed 1.0 -> 0.5, then set to 1 or incremented by 1
    assert out[1, 0] == pytest.approx(1.0 if replacing else 1.5)
    out = np.asarray(mark_trace(e.at[1, 0].set(0.8), 1, 0, True, 0.5, replacing))
    assert out[1, 0] == pytest.approx(expected_sa)


def test_mark_trace_cut_keeps_only_the_visited_pair():
    e = jnp.full((3, 2), 0.7)
    out = np.asarray(mark_trace(e, 2, 1, False, 0.9, False))
    expected = np.zeros((3, 2), np.float32)
    expected[2, 1] = 1.0
    assert np.array_equal(out, expected)


def test_trace_update_moves_along_traces_and_can_be_frozen():
    q = jnp.arange(6.0).reshape(3, 2)
    e = jnp.zeros((3, 2)).at[0, 1].set(1.0).at[2, 0].set(0.5)
    out = np.asarray(trace_update(q, e, 2.0, 0.1))
    expected = np.arange(6.0).reshape(3, 2)
    expected[0, 1] += 0.2
    expected[2, 0] += 0.1
    np.testing.assert_allclose(out, expected, rtol=1e-6)
    assert np.array_equal(np.asarray(trace_update(q, e, 2.0, 0.1, False)), np.asarray(q))
