"""Watkins' Q(lambda) eligibility traces for one agent (seed 000, Steps 5-6).

Sutton & Barto (1998), section 7.6. After the action ``a_t`` in ``s_t`` is
chosen, the traces of the previous step decay and the visited pair is marked:

    e(s, a) <- gamma * lambda * e(s, a)                  for every (s, a),
    e(s_t, a_t) <- 1            (replacing traces)   or  e(s_t, a_t) + 1 (accumulating),

and every entry of the table moves along the trace by the step's TD error
``delta_t = r + gamma * max_a' Q(s', a') - Q(s_t, a_t)``:

    Q(s, a) <- Q(s, a) + alpha * delta_t * e(s, a).

In Watkins' form the traces are cut to zero whenever ``a_t`` is exploratory
(not greedy for ``Q(s_t, .)``), because the return that follows no longer
belongs to the greedy policy; seed 000 writes the update without that cut
(``keep`` True here), and without any decay: ``e(s_t, a_t) <- 1``, then the
whole table moves by ``alpha * delta * e`` (``decay = 1``; the trainer's
``trace_decay="lambda"`` with ``lam = 1``). The trainer starts the traces
from zero at each episode by default; seed 000's Step 1 sets ``e = 0`` once,
before the first cycle (the trainer's ``trace_reset="never"``).

When the next action is chosen: Sutton & Barto's box (Figure 7.14) chooses
``a'`` from Q *before* the step's update; the trainer chooses every action
at its own step from the current Q, as seed 000's Steps 2-6 and the
one-step Q-learning box (Figure 6.12) do, so that ``lambda = 0`` is exactly
one-step Q-learning. The two orders differ only when an update touches
``Q(s', .)``. ``tests/reference.py`` writes the box out in NumPy with both
orders, and ``tests/test_training.py`` checks the trainer against it step
for step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

__all__ = ["mark_trace", "trace_update"]


def mark_trace(e: jax.Array, s_t, a_t, keep, decay, replacing) -> jax.Array:
    """Decay (or cut) the traces and mark the pair visited now.

    Args:
      e: float32 ``[S, A]`` traces after the previous step.
      s_t, a_t: int32 scalars, the state and the action taken now.
      keep: bool scalar; False cuts every trace to zero first (an exploratory
        action in Watkins' form, or the first step of an episode).
      decay: float scalar in [0, 1], ``gamma * lambda`` (Watkins) or ``lambda``.
      replacing: bool scalar; True sets ``e(s_t, a_t) = 1``, False adds 1.

    Returns:
      float32 ``[S, A]`` traces for this step's update.
    """
    e = jnp.where(keep, e * decay, 0.0)
    # the mark as an elementwise select, not a scatter: one pass over the table,
    # which XLA fuses with the decay and with the update that reads it
    here = (jnp.arange(e.shape[0])[:, None] == s_t) & (jnp.arange(e.shape[1])[None, :] == a_t)
    return jnp.where(here, jnp.where(replacing, 1.0, e + 1.0), e)


def trace_update(q: jax.Array, e: jax.Array, td, alpha, apply=True) -> jax.Array:
    """``Q + alpha * td * e`` (the whole table; unchanged when ``apply`` is False).

    Args:
      q, e: float32 ``[S, A]`` table and traces.
      td: float scalar TD error of this step.
      alpha: step size.
      apply: bool (may be traced); False returns ``q`` bit for bit.
    """
    return jnp.where(apply, q + alpha * (td * e), q)
