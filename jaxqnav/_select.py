"""Selects that stay elementwise over a batch of agents.

On XLA:CPU a gather inside a vmapped step is a scalar loop; a chain of
``where`` over a small static axis is one vectorised pass. Every module
that picks one of a few values by a traced index uses :func:`pick`.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["pick", "tree_where"]


def pick(values, index):
    """``values[index]`` as a chain of selects.

    Args:
      values: an array with a small static leading axis (``[A]`` or ``[A, ...]``)
        or a Python sequence of arrays of one shape.
      index: int32 (may be traced), in ``[0, len(values))``.
    """
    out = values[0]
    for i in range(1, len(values)):
        out = jnp.where(index == i, values[i], out)
    return out


def tree_where(pred, on_true, on_false):
    """``jnp.where(pred, a, b)`` leaf by leaf over two pytrees of one structure
    (typed PRNG keys included, through their key data)."""

    def one(a, b):
        if jnp.issubdtype(a.dtype, jax.dtypes.prng_key):
            data = jnp.where(pred, jax.random.key_data(a), jax.random.key_data(b))
            return jax.random.wrap_key_data(data, impl=jax.random.key_impl(a))
        return jnp.where(pred, a, b)

    return jax.tree.map(one, on_true, on_false)
