"""Expected SARSA for one transition (rlax style).

van Seijen et al. (2009); Sutton & Barto (2018), eq. (6.9):

    Q(s, a) <- Q(s, a) + alpha * [r + discount * sum_a' pi(a' | s') Q(s', a') - Q(s, a)],

with ``pi`` the behaviour policy in ``s'`` (epsilon-greedy with its ties
shared, or Boltzmann, at the episode's scheduled epsilon or temperature:
:func:`jaxqnav.learning.exploration.epsilon_greedy_probabilities`,
:func:`~jaxqnav.learning.exploration.boltzmann_probabilities`) and
``discount = gamma * (1 - terminated)``. Every action is chosen at its own
step from the current table, as in Q-learning.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .contract import POLICY_PROBABILITIES, Transition

__all__ = ["ExpectedSarsa", "expected_sarsa_td_error"]


def expected_sarsa_td_error(q_tm1_a: jax.Array, r_t: jax.Array, discount_t: jax.Array, q_t: jax.Array,
                            probs_t: jax.Array) -> jax.Array:
    """TD error ``r_t + discount_t * sum(probs_t * q_t) - q_tm1_a``.

    Args:
      q_tm1_a: float scalar, ``Q(s_{t-1}, a_{t-1})``.
      r_t: float scalar reward.
      discount_t: float scalar, ``gamma * (1 - terminated_t)``.
      q_t: float ``[A]``, ``Q(s_t, .)``.
      probs_t: float ``[A]``, the behaviour policy in ``s_t`` (sums to 1).

    Returns:
      float scalar.
    """
    return r_t + discount_t * jnp.sum(probs_t * q_t, axis=-1) - q_tm1_a


class ExpectedSarsa:
    """Expected SARSA as an :class:`~jaxqnav.learning.contract.UpdateRule`."""

    name = "expected_sarsa"
    reads = frozenset({POLICY_PROBABILITIES})
    traces = False
    citation = "van Seijen et al. (2009); Sutton & Barto (2018) eq. (6.9)"

    def td_error(self, t: Transition) -> jax.Array:
        return expected_sarsa_td_error(t.q_tm1_a, t.r_t, t.discount_t, t.q_t, t.probs_t)
