"""Monte Carlo evaluation of a fixed policy (greedy by default).

``evaluate`` runs ``num_trials`` independent episodes of at most ``max_steps``
steps from the start, with fresh obstacles in every trial, and no learning.
Trial ``i`` uses key ``fold_in(key, i)`` with the trainer's layout of keys
(the reset key, then ``fold_in(., 2t)`` for the environment and
``fold_in(., 2t + 1)`` for the policy at step ``t``), so results are a pure
function of ``key`` and do not depend on how trials are batched: trials
``[a, b)`` alone (``first_trial=a, num_trials=b - a``) are exactly those
trials of a bigger run (tested).

A policy is ``policy(words, q_values) -> action``. One whose parameters are
pytree leaves (:func:`epsilon_greedy_policy` gives one) passes them to the
compiled program as arguments, so evaluating another epsilon reuses it; any
other callable is a compile-time constant (one compile per callable).
"""

from __future__ import annotations

import functools
from typing import Any, Callable

import numpy as np
import jax
import jax.numpy as jnp

from ._devices import compiler_options
from ._pytree import pytree_dataclass
from . import rng
from .envs.contract import DrawsRollouts, check_environment, env_allowed_actions
from .learning import exploration as explore

__all__ = ["EvalResult", "Rollout", "evaluate", "rollout", "greedy_policy", "epsilon_greedy_policy",
           "EpsilonGreedyPolicy"]


@pytree_dataclass
class EvalResult:
    """Monte Carlo estimates over trials (each a float32 scalar, or batched).

    Attributes:
      success: fraction of trials that reached the goal within ``max_steps``.
      steps: mean number of steps of the successful trials (NaN if none).
      collisions: mean number of collisions per trial.
      collision_rate: collisions per step taken, over all trials.
      num_trials: number of trials (int32).
    """

    success: Any
    steps: Any
    collisions: Any
    collision_rate: Any
    num_trials: Any

    @property
    def success_stderr(self):
        """Binomial standard error of ``success``."""
        p = self.success
        return jnp.sqrt(p * (1 - p) / self.num_trials)


def greedy_policy(words, q_values):
    """argmax with uniform random tie-breaking (``words``: two uint32 words)."""
    return explore.greedy_action(words[1], q_values)


@pytree_dataclass
class EpsilonGreedyPolicy:
    """Explore with probability ``epsilon`` (as in training), else greedy.

    A pytree: ``epsilon`` (float32, may be traced or batched) is an argument
    of the compiled evaluation, not a constant in it.
    """

    epsilon: Any

    def __call__(self, words, q_values):
        return explore.epsilon_greedy_action(words, q_values, self.epsilon)


def epsilon_greedy_policy(epsilon) -> EpsilonGreedyPolicy:
    """The epsilon-greedy policy of training at a fixed ``epsilon`` in [0, 1].

    Raises:
      ValueError: a concrete ``epsilon`` outside [0, 1].
    """
    if not isinstance(epsilon, jax.core.Tracer):
        values = np.asarray(epsilon, np.float64)
        if not np.all(np.isfinite(values) & (values >= 0) & (values <= 1)):
            raise ValueError(f"epsilon: must be in [0, 1], got {epsilon!r}")
    return EpsilonGreedyPolicy(epsilon=jnp.asarray(epsilon, jnp.float32))


def _split_policy(policy):
    """``(static, leaves)``: a policy whose pytree leaves are all arrays or
    numbers travels as its tree structure (static) and its leaves (traced);
    any other callable is static itself."""
    leaves, treedef = jax.tree.flatten(policy)
    if leaves and not any(callable(leaf) for leaf in leaves):
        return treedef, leaves
    return policy, []


def _join_policy(static, leaves):
    return static.unflatten(leaves) if isinstance(static, jax.tree_util.PyTreeDef) else static


def _policy_step(env, params, q, policy, reset_key, t, obs, state, done):
    """Step ``t`` of an evaluation episode keyed by ``reset_key``; a finished
    episode (``done``) stays frozen. Returns ``(obs, state, done, action,
    reward, live, info)`` with ``live = ~done`` before the step."""
    env_key = rng.words_key(*rng.fold_words(*reset_key, 2 * t))
    words = rng.stream_words(*rng.fold_words(*reset_key, 2 * t + 1), 2)
    row = q[obs]
    allowed = env_allowed_actions(env, state, params)
    if allowed is None:
        action = policy(words, row)
    elif isinstance(policy, EpsilonGreedyPolicy):  # explore among the allowed actions too
        action = explore.epsilon_greedy_action(words, row, policy.epsilon, allowed)
    else:  # the greedy choice among the allowed actions
        action = policy(words, jnp.where(allowed, row, -jnp.inf))
    new_obs, new_state, reward, terminated, _, info = env.step(env_key, state, action, params)
    live = ~done
    obs = jnp.where(live, new_obs, obs)
    state = jax.tree.map(lambda a, b: jnp.where(live, a, b), new_state, state)
    return obs, state, done | terminated, action, reward, live, info


def _trial(env, params, q, key_words, max_steps, policy):
    """One evaluation episode: ``(success, steps, collisions)``."""
    reset_key = rng.fold_words(*key_words, 0)
    obs, state = env.reset(rng.words_key(*reset_key), params)

    def body(carry):
        t, obs, state, done, success, steps, collisions = carry
        obs, state, done, _, _, live, info = _policy_step(env, params, q, policy, reset_key, t, obs, state, done)
        success = success | (live & info.success)
        steps = steps + live.astype(jnp.int32)
        collisions = collisions + (live & info.collision).astype(jnp.int32)
        return t + 1, obs, state, done, success, steps, collisions

    init = (jnp.int32(0), obs, state, jnp.bool_(False), jnp.bool_(False), jnp.int32(0), jnp.int32(0))
    carry = jax.lax.while_loop(lambda c: (c[0] < max_steps) & ~c[3], body, init)
    return carry[4], carry[5], carry[6]


def _evaluate_impl(env, params, q, key, max_steps, first_trial=0, *, num_trials, policy):
    trials = jnp.asarray(first_trial, jnp.int32) + jnp.arange(num_trials, dtype=jnp.int32)
    trial_keys = jax.vmap(lambda i: rng.key_words(jax.random.fold_in(key, i)))(trials)
    success, steps, collisions = jax.vmap(
        lambda k0, k1: _trial(env, params, q, (k0, k1), max_steps, policy))(*trial_keys)
    n = jnp.float32(num_trials)
    n_success = jnp.sum(success.astype(jnp.float32))
    mean_steps = jnp.where(n_success > 0,
                           jnp.sum(jnp.where(success, steps, 0)).astype(jnp.float32) / n_success, jnp.nan)
    total_steps = jnp.sum(steps).astype(jnp.float32)
    return EvalResult(
        success=n_success / n,
        steps=mean_steps,
        collisions=jnp.sum(collisions).astype(jnp.float32) / n,
        collision_rate=jnp.sum(collisions).astype(jnp.float32) / jnp.maximum(total_steps, 1.0),
        num_trials=jnp.int32(num_trials),
    )


@functools.lru_cache(maxsize=64)
def _compiled(env, num_trials, policy_static):
    def fn(params, q, key, max_steps, first_trial, policy_leaves):
        return _evaluate_impl(env, params, q, key, max_steps, first_trial, num_trials=num_trials,
                              policy=_join_policy(policy_static, policy_leaves))

    return jax.jit(fn, compiler_options=compiler_options())


def evaluate(env, params, q, key, num_trials: int, max_steps, *, policy: Callable = greedy_policy,
             first_trial: int = 0) -> EvalResult:
    """Estimate a fixed policy's success probability by Monte Carlo.

    Args:
      env, params: environment and params (``params.goal`` may be anything the
        env accepts; call under ``jax.vmap`` to evaluate many goals or tables).
      q: float ``[num_states, num_actions]`` Q-table the policy acts on.
      key: a JAX key; trial ``i`` uses ``fold_in(key, i)``.
      num_trials: number of independent episodes (static, >= 1).
      max_steps: horizon T (int >= 1, may be traced).
      policy: ``policy(words, q_values) -> action`` with two uint32 words of
        randomness; default greedy with random tie-breaking (module
        docstring: which policies recompile).
      first_trial: index of the first trial (an integer >= 0, may be
        traced): the trials are ``first_trial .. first_trial + num_trials - 1``.

    Returns:
      :class:`EvalResult`.
    """
    check_environment(env)
    if isinstance(num_trials, bool) or not isinstance(num_trials, int) or num_trials < 1:
        raise ValueError(f"num_trials: must be an integer >= 1, got {num_trials!r}")
    if not isinstance(first_trial, jax.core.Tracer) and (
            isinstance(first_trial, bool) or not isinstance(first_trial, (int, np.integer)) or first_trial < 0):
        raise ValueError(f"first_trial: must be an integer >= 0, got {first_trial!r}")
    env.validate_params(params)
    q_shape = tuple(jnp.shape(q))
    expected = (env.num_states, env.num_actions)
    if q_shape[-2:] != expected:
        raise ValueError(f"q: shape {q_shape} does not match the environment's "
                         f"(num_states, num_actions) = {expected}")
    if not isinstance(max_steps, jax.core.Tracer):
        try:
            t = float(max_steps)
        except TypeError:
            t = None
        if t is not None and (t < 1 or t != int(t)):
            raise ValueError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
    static, leaves = _split_policy(policy)
    args = (params, q, key, jnp.asarray(max_steps, jnp.int32), jnp.asarray(first_trial, jnp.int32))
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves((args, leaves))):
        # Inside the caller's jit/vmap: trace inline (a nested jit may not set
        # compiler options).
        return _evaluate_impl(env, *args, num_trials=num_trials, policy=policy)
    return _compiled(env, num_trials, static)(*args, leaves)


@pytree_dataclass
class Rollout:
    """One episode of a fixed policy, for plots (arrays over steps).

    Attributes:
      cells: int32 ``[T + 1]`` robot cell before each step and after the last.
      obstacles: int32 ``[T + 1, K]`` obstacle cells at the same times (``K = 0``
        for static maps; teleport layouts decoded).
      actions: int32 ``[T]``; rewards: float32 ``[T]``; collisions: bool ``[T]``.
      length: int32 steps taken before the episode ended (entries after it
        repeat the final state).
      success: bool, the goal was reached.
    """

    cells: Any
    obstacles: Any
    actions: Any
    rewards: Any
    collisions: Any
    length: Any
    success: Any


@functools.lru_cache(maxsize=32)
def _compiled_rollout(env, max_steps, policy_static):
    def fn(params, q, key, policy_leaves):
        return _rollout_impl(env, params, q, key, max_steps=max_steps,
                             policy=_join_policy(policy_static, policy_leaves))

    return jax.jit(fn)


def _rollout_impl(env, params, q, key, *, max_steps, policy):
    reset_key = rng.fold_words(*rng.key_words(key), 0)
    obs, state = env.reset(rng.words_key(*reset_key), params)

    def body(carry, t):
        obs, state, done = carry
        obs, state, done, action, reward, live, info = _policy_step(env, params, q, policy, reset_key, t, obs,
                                                                    state, done)
        out = (state.cell, env.obstacle_cells(state, params), action, jnp.where(live, reward, 0.0),
               live & info.collision, live, live & info.success)
        return (obs, state, done), out

    (_, _, _), (cells, obstacles, actions, rewards, collisions, live, success) = jax.lax.scan(
        body, (obs, state, jnp.bool_(False)), jnp.arange(max_steps))
    first_cells = jnp.concatenate([state.cell[None], cells])
    first_obstacles = jnp.concatenate([env.obstacle_cells(state, params)[None], obstacles])
    return Rollout(cells=first_cells, obstacles=first_obstacles, actions=actions, rewards=rewards,
                   collisions=collisions, length=jnp.sum(live.astype(jnp.int32)), success=jnp.any(success))


def rollout(env, params, q, key, max_steps: int, *, policy: Callable = greedy_policy) -> Rollout:
    """Run one episode of the policy on ``q`` and record its path.

    The episode is trial ``i`` of ``evaluate(env, params, q, root, ...)`` when
    ``key = jax.random.fold_in(root, i)`` (same keys, same obstacles).

    Args:
      env, params, q, policy: as for :func:`evaluate`; ``env`` must be a
        grid world (its state has a robot ``cell`` and the env decodes
        ``obstacle_cells``).
      key: a JAX key.
      max_steps: static horizon T (the arrays have T steps).

    Raises:
      TypeError: ``env`` is not a grid world (for other worlds record the
        states with :func:`jaxqnav.training.record_episode` or step
        ``env.step`` yourself).
    """
    check_environment(env)
    if not isinstance(env, DrawsRollouts):
        raise TypeError(f"env: rollout records grid-world paths (robot cells and obstacle cells), and "
                        f"{type(env).__name__} does not declare them (jaxqnav.envs.contract.DrawsRollouts); "
                        "record other worlds' states with jaxqnav.training.record_episode")
    if isinstance(max_steps, bool) or not isinstance(max_steps, int) or max_steps < 1:
        raise ValueError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
    env.validate_params(params)
    expected = (env.num_states, env.num_actions)
    if tuple(jnp.shape(q)) != expected:
        raise ValueError(f"q: shape {tuple(jnp.shape(q))} does not match the environment's "
                         f"(num_states, num_actions) = {expected}")
    static, leaves = _split_policy(policy)
    return _compiled_rollout(env, max_steps, static)(params, q, key, leaves)
