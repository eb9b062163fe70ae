"""A fusion barrier for XLA:CPU (a speed trick; values are unchanged).

XLA:CPU fuses cheap elementwise producers into *every* consumer kernel, so a
value with many consumers (the chosen action: the environment's move, the
table's scatter index, the TD target) is recomputed inside each of them, and
inside gather/scatter kernels that recomputation is scalar code. XLA does not
duplicate instructions it classes as expensive (``sqrt`` among them), so it
computes those once, in a vectorised kernel, and stores the result.

``materialize`` routes a non-negative integer below ``2**22`` through such an
instruction without changing it: for every such ``x``,
``floor(sqrt(float32(x) * (float32(x) + 1)))`` is exactly ``x`` in IEEE
float32 (the square root lies in ``[x, x + 1/2)``; checked exhaustively in the
tests, and exact up to 8390655). The simpler ``sqrt(x * x)`` does not work:
XLA rewrites it to ``abs(x)``, which is cheap again.
Measured on the trainer: 19.6 -> 37.9 M agent-steps/s (B = 8192, 2 cores).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["materialize", "materialize_nonnegative", "MATERIALIZE_LIMIT"]

MATERIALIZE_LIMIT = 2**22


def materialize(x: jax.Array) -> jax.Array:
    """Return the integer ``x`` (``0 <= x < 2**22``) unchanged, computed once by XLA."""
    f = x.astype(jnp.float32)
    return jnp.floor(jnp.sqrt(f * (f + 1.0))).astype(x.dtype)


def materialize_nonnegative(x: jax.Array) -> jax.Array:
    """Return the float32 ``x`` (0, or in ``[1e-18, 1e18]``) unchanged, computed
    once by XLA: ``sqrt(4 x^2) / 2`` is exact there (scaling by powers of two
    is exact and ``sqrt(fl(y^2)) == y`` in IEEE arithmetic; checked in the
    tests), and XLA does not rewrite it away as it does ``sqrt(x * x)``."""
    x = x.astype(jnp.float32)
    return jnp.sqrt(x * x * 4.0) * 0.5
