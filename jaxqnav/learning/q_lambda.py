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
``trace_decay="lambda"`` with ``lam = 1``). Traces start from zero at each
episode (the trainer's ``trace_reset="never"``: once, as seed 000's Step 1).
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
    e_sa = e[s_t, a_t]
    return e.at[s_t, a_t].set(jnp.where(replacing, 1.0, e_sa + 1.0))


def trace_update(q: jax.Array, e: jax.Array, td, alpha, apply=True) -> jax.Array:
    """``Q + alpha * td * e`` (the whole table; unchanged when ``apply`` is False).

    Args:
      q, e: float32 ``[S, A]`` table and traces.
      td: float scalar TD error of this step.
      alpha: step size.
      apply: bool (may be traced); False returns ``q`` bit for bit.
    """
    return jnp.where(apply, q + alpha * (td * e), q)
