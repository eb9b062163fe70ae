"""The tabular Q-learning update for one transition (rlax style).

Watkins' one-step Q-learning, eq. (2) of seed 000 and Algorithm 1 of seed 001:

    Q(s, a) <- Q(s, a) + alpha * [r + discount * max_a' Q(s', a') - Q(s, a)],

with ``discount = gamma * (1 - terminated)``: reaching a terminal state stops
the bootstrap, a time-limit truncation does not.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .contract import Transition

__all__ = ["QLearning", "q_learning_td_error", "q_learning_update"]


def q_learning_td_error(q_tm1_a: jax.Array, r_t: jax.Array, discount_t: jax.Array, q_t: jax.Array) -> jax.Array:
    """TD error ``r_t + discount_t * max(q_t) - q_tm1_a``.

    Args:
      q_tm1_a: float scalar, ``Q(s_{t-1}, a_{t-1})``.
      r_t: float scalar reward.
      discount_t: float scalar, ``gamma * (1 - terminated_t)``.
      q_t: float ``[A]``, ``Q(s_t, .)``.

    Returns:
      float scalar.
    """
    return r_t + discount_t * jnp.max(q_t) - q_tm1_a


def q_learning_update(q, s_tm1, a_tm1, r_t, discount_t, s_t, alpha, apply=True):
    """One Q-learning update of a table.

    Args:
      q: float ``[S, A]`` table.
      s_tm1, a_tm1: int32 scalars, the state and the action taken.
      r_t: float reward; discount_t: ``gamma * (1 - terminated)``.
      s_t: int32 next state.
      alpha: step size in (0, 1].
      apply: bool (may be traced); when False the table is returned unchanged
        bit for bit (used to freeze finished agents in a batch).

    Returns:
      ``(q_new, delta)`` where ``delta`` is the change made to ``q[s_tm1, a_tm1]``
      (0 when not applied).
    """
    q_sa = q[s_tm1, a_tm1]
    td = q_learning_td_error(q_sa, r_t, discount_t, q[s_t])
    new = q_sa + alpha * td
    new = jnp.where(apply, new, q_sa)
    return q.at[s_tm1, a_tm1].set(new), new - q_sa


class QLearning:
    """Watkins' one-step Q-learning as an :class:`~jaxqnav.learning.contract.UpdateRule`.

    Off-policy: the target bootstraps from the greedy value ``max_a Q(s_t, a)``
    whatever the behaviour policy does next. With ``HParams.lam > 0`` its TD
    error moves along Watkins' eligibility traces (Q(lambda),
    :mod:`jaxqnav.learning.q_lambda`).
    """

    name = "q_learning"
    reads = frozenset()
    traces = True
    citation = "Watkins (1989); Sutton & Barto (2018) eq. (6.8); eq. (2) of seed 000"

    def td_error(self, t: Transition) -> jax.Array:
        return q_learning_td_error(t.q_tm1_a, t.r_t, t.discount_t, t.q_t)
