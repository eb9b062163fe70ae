"""Seed 004's online value-iteration robot on a street graph (its section 3.3).

The robot keeps one value ``V(n)`` per intersection (the paper's "knowledge
base", Table 3), all 0 at first. At each intersection ``n`` it evaluates
every street ``d`` to ``m = neighbours[n, d]`` as ``r(n, d) + gamma V(m)``
(seed 004 eq. (3); ``V(goal) = 0``, the goal is terminal), replaces ``V(n)``
by the largest and takes that street (ties broken uniformly at random:
chosen here [004.8]). The
reward ``r`` is the environment's own (:func:`jaxqnav.envs.street_graph.street_rewards`:
``reward_nearer`` / ``reward_farther`` / ``reward_equal`` by the change of
Euclidean distance to the goal, plus ``reward_goal``), so the robot and the
Q-learner are compared on the same reward by giving both the same params.

Seed 004's variants, all here:

* learning end (``learning_end=True``; Tests 1 and 4): "the robot considers
  that he has learned in that state when the value previous V doesn't differ
  of the value current V": the first time a backup leaves ``V(n)`` unchanged,
  node ``n`` is frozen with the street it chose then, and later visits take
  that street without a backup ("each intersection has assigned an action
  ... to take the same road every time that arrives to that state"). The
  comparison is exact (float32 equality, "the error among them is zero")
  and counts from the first visit, when the previous ``V(n)`` is the
  initial 0 (the literal reading: chosen here [004.7]);
* no learning end (``learning_end=False``; Test 5): a backup at every visit;
* re-initialised at each goal move (``reinit_on_goal_move=True``; Test 6):
  ``V`` and the frozen nodes are cleared when the goal changes.

With ``reward_nearer = reward_farther = reward_equal = -1`` (-1 per street)
and ``gamma = 1`` the fixed point is ``V(n) = -(BFS hops from n to the
goal)`` and the robot without learning end is LRTA* with a zero heuristic
(Korf 1990): on a finite connected graph it reaches the goal in every
episode and its route converges to a shortest one (tested). With seed
004's +1/-1/0 an irregular graph has cycles of positive return (two short
approaches and one long retreat), so a value-maximising robot need not go to
the goal at all: with ``gamma = 1`` ``V`` grows without bound along such a
cycle; with ``gamma < 1`` it converges, to values whose greedy walk may
still circle.

The real robot's heading error (``params.heading_error``) applies as to the
Q-learner: the robot turns to the chosen street's direction plus a uniform
error and takes the street closest to where it faces.
"""

from __future__ import annotations

from typing import NamedTuple

import jax
import jax.numpy as jnp
import numpy as np

from ..envs.street_graph import StreetGraphParams, closest_street, goal_of_episode, street_directions, street_rewards

__all__ = ["VIAgentOutput", "run_value_iteration_agent"]


class VIAgentOutput(NamedTuple):
    """Result of :func:`run_value_iteration_agent`.

    Attributes:
      steps: int32 ``[num_episodes]`` streets taken per episode ("iteration").
      success: bool ``[num_episodes]``, the goal was reached (else the episode
        was cut at ``max_steps``).
      v: float32 ``[N]`` the final values.
      learned: bool ``[N]`` the nodes frozen by the learning-end condition at
        the end (all False without it).
    """

    steps: jax.Array
    success: jax.Array
    v: jax.Array
    learned: jax.Array


def run_value_iteration_agent(key: jax.Array, params: StreetGraphParams, num_episodes: int, max_steps: int, *,
                              gamma=1.0, learning_end=False, reinit_on_goal_move=False) -> VIAgentOutput:
    """One run of seed 004's online value-iteration robot (module docstring).

    An episode ("iteration") starts at ``params.start`` and ends at the goal
    or after ``max_steps`` streets; goals follow
    :func:`jaxqnav.envs.street_graph.goal_of_episode` (the goal schedule
    ``next_goals`` / ``goal_period``), with ``V`` kept across episodes.

    Args:
      key: a JAX key (tie-breaking and the heading error).
      params: unbatched :class:`StreetGraphParams` (may be traced); its
        reward fields are the robot's reward.
      num_episodes, max_steps: static.
      gamma: discount in [0, 1] (may be traced).
      learning_end: bool (may be traced): freeze a node when its backup no
        longer changes ``V`` (seed 004's Tests 1 and 4-6; False: Test 5).
      reinit_on_goal_move: bool (may be traced): clear ``V`` and the frozen
        nodes when the goal moves (Test 6).

    Returns:
      :class:`VIAgentOutput`.

    Raises:
      ValueError: ``num_episodes`` or ``max_steps`` not an integer >= 1, or a
        concrete ``gamma`` outside [0, 1].
    """
    for name, value in (("num_episodes", num_episodes), ("max_steps", max_steps)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
    if not isinstance(gamma, jax.core.Tracer) and np.ndim(gamma) == 0 and not 0.0 <= float(gamma) <= 1.0:
        raise ValueError(f"gamma: {gamma!r} is outside the allowed range [0, 1]")
    n, d = params.neighbours.shape
    neighbours = jnp.asarray(params.neighbours, jnp.int32)
    mask = jnp.asarray(params.mask, bool)
    directions = street_directions(params.xy, neighbours)

    def episode_fn(carry, e):
        v, learned, policy, prev_goal = carry
        goal = goal_of_episode(params, e)
        reset = reinit_on_goal_move & (goal != prev_goal)
        v = jnp.where(reset, jnp.zeros_like(v), v)
        learned = learned & ~reset
        rewards = street_rewards(params, goal)
        ep_key = jax.random.fold_in(key, e)

        def cond(c):
            node, t, *_ = c
            return (node != goal) & (t < max_steps)

        def body(c):
            node, t, v, learned, policy = c
            nb = neighbours[node]
            v_next = jnp.where(nb == goal, 0.0, v[nb])
            values = jnp.where(mask[node], rewards[node] + gamma * v_next, -jnp.inf)
            best = jnp.max(values)
            tie_key, error_key = jax.random.split(jax.random.fold_in(ep_key, t))
            noise = jax.random.uniform(tie_key, (d,))
            slot = jnp.argmax(jnp.where(values == best, noise, -1.0)).astype(jnp.int32)
            frozen = learning_end & learned[node]
            slot = jnp.where(frozen, policy[node], slot)
            now_learned = learning_end & ~learned[node] & (best == v[node])
            v = v.at[node].set(jnp.where(frozen, v[node], best))
            learned = learned.at[node].set(learned[node] | now_learned)
            policy = policy.at[node].set(jnp.where(now_learned, slot, policy[node]))
            error = params.heading_error * jax.random.uniform(error_key, (), minval=-1.0, maxval=1.0)
            taken = jnp.where(params.heading_error > 0, closest_street(params, node, directions[node, slot] + error),
                              slot)
            return nb[taken], t + 1, v, learned, policy

        start = jnp.asarray(params.start, jnp.int32)
        node, t, v, learned, policy = jax.lax.while_loop(cond, body, (start, jnp.int32(0), v, learned, policy))
        return (v, learned, policy, goal), (t, node == goal)

    init = (jnp.zeros((n,), jnp.float32), jnp.zeros((n,), bool), jnp.zeros((n,), jnp.int32),
            goal_of_episode(params, 0))
    (v, learned, _, _), (steps, success) = jax.lax.scan(episode_fn, init,
                                                         jnp.arange(num_episodes, dtype=jnp.int32))
    return VIAgentOutput(steps=steps, success=success, v=v, learned=learned)
