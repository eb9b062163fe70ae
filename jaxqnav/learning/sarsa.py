"""SARSA: the on-policy TD update for one transition (rlax style).

Rummery & Niranjan (1994); Sutton & Barto (2018), eq. (6.7) and the box of
section 6.4:

    Q(s, a) <- Q(s, a) + alpha * [r + discount * Q(s', a') - Q(s, a)],

where ``a'`` is the action the behaviour policy chooses in ``s'`` *before*
the update and then takes: the trainer draws ``a'`` from ``Q(s', .)`` with
the next step's random words and carries it, so the next step acts with
exactly the action the target used (Q(s', .) may change in between when
``s' = s``, as after a collision). ``discount = gamma * (1 - terminated)``.
"""

from __future__ import annotations

import jax

from .contract import NEXT_ACTION, Transition, pick

__all__ = ["Sarsa", "sarsa_td_error"]


def sarsa_td_error(q_tm1_a: jax.Array, r_t: jax.Array, discount_t: jax.Array, q_t: jax.Array,
                   a_t: jax.Array) -> jax.Array:
    """TD error ``r_t + discount_t * q_t[a_t] - q_tm1_a``.

    Args:
      q_tm1_a: float scalar, ``Q(s_{t-1}, a_{t-1})``.
      r_t: float scalar reward.
      discount_t: float scalar, ``gamma * (1 - terminated_t)``.
      q_t: float ``[A]``, ``Q(s_t, .)``.
      a_t: int32 scalar, the next action of the behaviour policy in ``s_t``.

    Returns:
      float scalar.
    """
    return r_t + discount_t * pick(q_t, a_t) - q_tm1_a


class Sarsa:
    """SARSA as an :class:`~jaxqnav.learning.contract.UpdateRule` (on-policy)."""

    name = "sarsa"
    reads = frozenset({NEXT_ACTION})
    traces = False
    citation = "Rummery & Niranjan (1994); Sutton & Barto (2018) eq. (6.7)"

    def td_error(self, t: Transition) -> jax.Array:
        return sarsa_td_error(t.q_tm1_a, t.r_t, t.discount_t, t.q_t, t.a_t)
