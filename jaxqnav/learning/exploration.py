"""Action selection: greedy with random tie-breaking, epsilon-greedy, Boltzmann.

Every policy here takes its randomness as uint32 words (from any JAX key via
``jax.random.bits``), one row of Q-values ``[A]`` and traced parameters, and
returns an int32 action. ``*_probabilities`` give the exact distribution each
sampler draws from (for tests and for exact policy evaluation).
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .. import rng

__all__ = [
    "EPSILON_GREEDY",
    "BOLTZMANN",
    "EXPLORATION_KINDS",
    "greedy_action",
    "epsilon_greedy_action",
    "boltzmann_action",
    "greedy_probabilities",
    "epsilon_greedy_probabilities",
    "boltzmann_probabilities",
]

EPSILON_GREEDY = 0
BOLTZMANN = 1
EXPLORATION_KINDS = {"epsilon_greedy": EPSILON_GREEDY, "boltzmann": BOLTZMANN}


# The samplers loop over actions in Python: A is small and static, and each
# action's test is then one elementwise expression over a batch of agents
# (XLA fuses them into one vectorised kernel instead of separate cumsum and
# argmax kernels).


def _kth_true(mask, k):
    """Index of the ``k``-th (0-based) True entry of a length-A sequence of bools."""
    action = jnp.int32(0)
    rank = jnp.int32(0)
    for a, m in enumerate(mask):
        action = jnp.where(m & (rank == k), a, action)
        rank = rank + m.astype(jnp.int32)
    return action


def _columns(q_values):
    return [q_values[..., a] for a in range(q_values.shape[-1])]


def _max(values):
    out = values[0]
    for v in values[1:]:
        out = jnp.maximum(out, v)
    return out


def greedy_action(word: jax.Array, q_values: jax.Array) -> jax.Array:
    """argmax of ``q_values [A]``, ties broken uniformly at random by ``word``."""
    q = _columns(q_values)
    best = _max(q)
    ties = [v == best for v in q]
    n_ties = sum(t.astype(jnp.int32) for t in ties)
    return _kth_true(ties, rng.uniform_index(word, n_ties))


def epsilon_greedy_action(words: jax.Array, q_values: jax.Array, epsilon: jax.Array,
                          allowed: jax.Array | None = None) -> jax.Array:
    """With probability ``epsilon`` a uniformly random action, else greedy.

    Args:
      words: uint32 ``[2]``: the exploration coin and the action choice.
      q_values: float ``[A]``.
      epsilon: float in [0, 1] (may be traced).
      allowed: optional bool ``[A]`` with at least one True: both the random
        and the greedy choice are made among these actions only (the track
        memory's mask); None allows all.
    """
    q = _columns(q_values)
    explore = rng.uniform_unit(words[0]) < epsilon
    if allowed is None:
        best = _max(q)
        ties = [v == best for v in q]
        candidates = [explore | t for t in ties]
        n = jnp.where(explore, len(q), sum(t.astype(jnp.int32) for t in ties))
        return _kth_true(candidates, rng.uniform_index(words[1], n))
    ok = _columns(allowed)
    best = _max([jnp.where(o, v, -jnp.inf) for v, o in zip(q, ok)])
    ties = [o & (v == best) for v, o in zip(q, ok)]
    candidates = [jnp.where(explore, o, t) for o, t in zip(ok, ties)]
    n = sum(c.astype(jnp.int32) for c in candidates)
    return _kth_true(candidates, rng.uniform_index(words[1], n))


def _boltzmann_weights(q_values: jax.Array, temperature: jax.Array):
    # exp((q - max q) / tau): the best action has weight exactly 1, so the sum is
    # >= 1 and nothing overflows; as tau -> 0 the other weights go to 0 and the
    # policy becomes greedy (ties uniform) instead of producing NaN.
    q = _columns(q_values)
    best = _max(q)
    return [jnp.exp(jnp.where(v == best, 0.0, (v - best) / temperature)) for v in q]


def boltzmann_action(word: jax.Array, q_values: jax.Array, temperature: jax.Array,
                     allowed: jax.Array | None = None) -> jax.Array:
    """Sample ``a`` with probability ``exp(Q(a)/tau) / sum_b exp(Q(b)/tau)`` (softmax).

    Args:
      word: uint32 scalar.
      q_values: float ``[A]``.
      temperature: float ``tau > 0`` (may be traced); tau -> 0 is greedy.
      allowed: optional bool ``[A]`` with at least one True: the softmax over
        these actions only (the others get weight 0); None allows all.
    """
    if allowed is not None:
        q_values = jnp.where(allowed, q_values, -jnp.inf)
    weights = _boltzmann_weights(q_values, temperature)
    total = weights[0]
    for w in weights[1:]:
        total = total + w
    u = rng.uniform_unit(word) * total
    action = jnp.int32(len(weights) - 1)
    cumulative = jnp.zeros_like(total)
    chosen = jnp.zeros(jnp.shape(total), bool)
    for a, w in enumerate(weights):
        cumulative = cumulative + w
        take = ~chosen & (u < cumulative)
        action = jnp.where(take, a, action)
        chosen = chosen | take
    return action


def greedy_probabilities(q_values: jax.Array) -> jax.Array:
    """float ``[A]``: uniform over the maximal actions."""
    ties = (q_values == jnp.max(q_values)).astype(jnp.float32)
    return ties / jnp.sum(ties)


def epsilon_greedy_probabilities(q_values: jax.Array, epsilon: jax.Array) -> jax.Array:
    """float ``[A]``: ``epsilon / A + (1 - epsilon) * greedy``."""
    num_actions = q_values.shape[-1]
    return epsilon / num_actions + (1.0 - epsilon) * greedy_probabilities(q_values)


def boltzmann_probabilities(q_values: jax.Array, temperature: jax.Array) -> jax.Array:
    """float ``[A]`` softmax probabilities at temperature ``tau`` (NaN-free as tau -> 0)."""
    weights = jnp.stack(_boltzmann_weights(q_values, temperature), axis=-1)
    return weights / jnp.sum(weights, axis=-1, keepdims=True)
