"""The test phase of a sweep: each agent's greedy success at the end of training.

Seed 003 tests what was learned: "no further learning occurred; the robot
utilizes the final Q-table", the final table being the average of the
per-episode tables (Alg. 1 lines 13-16). A sweep records, per agent, the
probability that the greedy policy of its last table (``greedy_success``) and
of its averaged table (``greedy_success_mean``) reaches the goal from the
start within the agent's own horizon T, with the agent's own env params:

* ``"exact"``: finite-horizon DP on the cell model
  (:func:`jaxqnav.planning.success_probability_policy` on
  :func:`jaxqnav.planning.greedy_policy_matrix`, ties uniform as the greedy
  sampler breaks them), wherever :func:`jaxqnav.planning.has_exact_model`
  holds for every configuration;
* ``"monte_carlo"`` otherwise: the fraction of ``num_trials`` greedy episodes
  (:func:`jaxqnav.evaluate`) that reach the goal. Agent ``i``'s trials use the
  key ``fold_in(hash32(agent key), 0xFFFFFFFE)`` (trial ``j``: its
  ``fold_in(., j)``), a function of the agent's seed key only, so an agent
  gets the same estimate inside a sweep and alone. (The trainer uses the
  agent key folded with episode indices ``0..E-1`` and with ``0xFFFFFFFF``.)

:func:`greedy_success_of` is called once per block of a sweep: the block's
results dict in, the two arrays out. Each path is one compiled program per
sweep: the horizon is a traced value and every call has the same number of
agents (:func:`sweep_tile`), so groups of any horizon and size reuse it.
"""

from __future__ import annotations

import functools
import itertools
from typing import Mapping, Sequence

import numpy as np
import jax
import jax.numpy as jnp

from ._devices import compiler_options
from . import planning, rng
from .envs.tabular import TabularModel
from .evaluation import _evaluate_impl, greedy_policy

__all__ = ["METHODS", "VARIABLES", "TEST_KEY_TAG", "greedy_success_method", "greedy_success_of",
           "method_description", "sweep_tile"]

METHODS = ("exact", "monte_carlo")
VARIABLES = ("greedy_success", "greedy_success_mean")
TEST_KEY_TAG = 0xFFFFFFFE
_TILE = 512  # the most agents evaluated together in one call (their arrays stay in cache)


def greedy_success_method(env, params, swept_values: Mapping[str, Sequence] | None = None) -> str:
    """``"exact"`` when the cell model applies to ``params`` with every
    combination of the swept env values (``{name: list of values}``, e.g.
    the grid's ``move_probability`` entries), else ``"monte_carlo"``."""
    names = list(swept_values or {})
    for combo in itertools.product(*(list(swept_values[n]) for n in names)):
        p = params.replace(**{n: jnp.asarray(v, np.asarray(getattr(params, n)).dtype) for n, v in zip(names, combo)})
        if not planning.has_exact_model(env, p):
            return "monte_carlo"
    return "exact"


def method_description(method: str, num_trials: int) -> str:
    """The ``method`` attribute written beside the two variables."""
    if method == "exact":
        return ("exact: finite-horizon DP on the cell model of the greedy policy (ties uniform), "
                "from the start within the agent's max_steps")
    return (f"monte carlo: the fraction of {num_trials} greedy episodes (jaxqnav.evaluate, fresh obstacles) "
            "that reach the goal within the agent's max_steps")


def _exact_tabular_tile(model, q, horizon, start):
    """``[tile]``: the greedy policy of each table ``q`` ``[tile, S, A]`` (ties
    uniform) on a tabular model, exactly, weighted by the ``start``
    distribution ``[S]``, within the traced ``horizon``. One table after
    another (``lax.map``, not ``vmap``): a batched product ``P @ p`` rounds
    differently with the batch size on CPU, and an agent's result must not
    depend on the agents beside it."""

    def one(table):
        policy = planning.greedy_policy_matrix(table)
        return jnp.dot(start, planning.success_probability_policy(model, policy, horizon))

    return jax.lax.map(one, q)


@functools.lru_cache(maxsize=None)
def _exact_tabular_fn():
    return jax.jit(_exact_tabular_tile)


def greedy_success_probability(model: planning.CellModel, q: jax.Array, horizon, start) -> jax.Array:
    """P(the greedy policy of each table reaches the goal from ``start`` within
    ``horizon`` steps), for a batch of tables ``q`` ``[B, C, A]``: float32 ``[B]``.
    ``horizon``: an int or a traced int32 scalar (the loop's bound).

    The same DP as :func:`jaxqnav.planning.success_probability_policy` on
    :func:`jaxqnav.planning.greedy_policy_matrix` (tested equal), laid out
    with the agents last so that the gathers ``P[target]`` move whole rows:
    ``P_{k+1}(s) = stay(s) P_k(s) + sum_a move(s, a) P_k(t(s, a))`` with
    ``stay = sum_a pi fail`` and ``move = pi (1 - fail)`` computed once. It
    stops early at a bitwise fixed point (``P_{k+1} == P_k``: every later
    step would repeat it), so the result is that of all ``horizon`` steps.
    """
    pi = jnp.moveaxis(planning.greedy_policy_matrix(q), 0, -1)  # [C, A, B]
    fail = model.fail[:, :, None]
    stay = jnp.sum(pi * fail, axis=1)
    move = pi * (1.0 - fail)
    n_cells, n_actions = model.target.shape
    is_goal = (jnp.arange(n_cells) == model.goal)[:, None]
    p0 = jnp.broadcast_to(is_goal.astype(jnp.float32), stay.shape)

    def body(carry):
        k, p, _ = carry
        new = stay * p
        for a in range(n_actions):
            new = new + move[:, a, :] * p[model.target[:, a], :]
        new = jnp.where(is_goal, 1.0, new)
        return k + 1, new, jnp.any(new != p)

    _, p, _ = jax.lax.while_loop(lambda c: (c[0] < horizon) & c[2], body, (jnp.int32(0), p0, jnp.bool_(True)))
    return p[start]


def _exact_tile(model, q, horizon, start):
    """``[tile]``: :func:`greedy_success_probability` of the tables ``q``
    ``[tile, C, A]`` within the traced ``horizon`` (one program for every T)."""
    return greedy_success_probability(model, q, horizon, start)


@functools.lru_cache(maxsize=None)
def _exact_fn():
    return jax.jit(_exact_tile, compiler_options=compiler_options())


@functools.lru_cache(maxsize=64)
def _monte_carlo_fn(env, num_trials: int):
    def one(params, q, k0, k1, horizon):
        key = rng.words_key(*rng.fold_words(k0, k1, TEST_KEY_TAG))
        return _evaluate_impl(env, params, q, key, horizon, num_trials=num_trials, policy=greedy_policy).success

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, None)), compiler_options=compiler_options())


def _groups(max_steps: np.ndarray, swept: Mapping[str, np.ndarray]):
    """Agents with the same horizon and the same swept env values (whole rows:
    a per-agent map, start or goal schedule compares in full), as
    ``(horizon, index array)`` pairs."""
    n = len(np.asarray(max_steps).reshape(-1))
    columns = [np.asarray(max_steps).reshape(n, 1).astype(np.float64)]
    columns += [np.asarray(v).reshape(n, -1).astype(np.float64) for v in swept.values()]
    keys = np.concatenate(columns, axis=1)
    unique, inverse = np.unique(keys, axis=0, return_inverse=True)
    return [(int(unique[g][0]), np.flatnonzero(inverse.reshape(-1) == g)) for g in range(len(unique))]


def sweep_tile(max_steps: np.ndarray, swept: Mapping[str, np.ndarray] | None, blocks) -> int:
    """The number of agents per test-phase call for a whole sweep: the largest
    group (:func:`_groups`: same horizon and swept env values) of any of its
    ``blocks`` (``(start, stop)`` agent ranges, each passed to
    :func:`greedy_success_of` on its own), at most 512. Every call of the
    sweep then has this many agents (groups are padded to it and longer ones
    cut into it), so the test phase is one compiled program per sweep.

    Args:
      max_steps: int ``[N]``, every agent's horizon.
      swept: the swept env-param values per agent (``{name: [N, ...]}``) or None.
      blocks: the ``(start, stop)`` ranges of the sweep's blocks.
    """
    swept = dict(swept or {})
    max_steps = np.asarray(max_steps).reshape(-1)
    largest = 1
    for start, stop in blocks:
        groups = _groups(max_steps[start:stop], {n: np.asarray(v)[start:stop] for n, v in swept.items()})
        largest = max([largest] + [len(idx) for _, idx in groups])
    return min(_TILE, largest)


def greedy_success_of(results: Mapping[str, np.ndarray], env, params, *, max_steps: np.ndarray,
                      swept: Mapping[str, np.ndarray] | None, key_words: np.ndarray, method: str,
                      num_trials: int = 100, tile: int | None = None) -> tuple[np.ndarray, np.ndarray]:
    """Each agent's greedy test success, of its last and of its averaged table.

    The agents are grouped by horizon and swept env values; each group is
    evaluated in calls of exactly ``tile`` agents (the last one padded with
    copies of its last agent), the horizon a traced value, so every call
    with the same ``tile`` runs one compiled program. An agent's result does
    not depend on ``tile`` or on the other agents of its call.

    Args:
      results: a block's results (needs ``q`` and ``q_mean``, ``[B, S, A]``).
      env, params: the sweep's environment and shared params.
      max_steps: int ``[B]``, each agent's horizon T.
      swept: the swept env-param values per agent (``{name: [B]}``) or None.
      key_words: uint32 ``[B, 2]``, the hash32 words of each agent's seed key
        (Monte Carlo only).
      method: ``"exact"`` or ``"monte_carlo"`` (:func:`greedy_success_method`).
      num_trials: Monte Carlo episodes per agent and table.
      tile: agents per call (a sweep passes :func:`sweep_tile`, the same for
        all its blocks); default ``min(512, B)``.

    Returns:
      ``(greedy_success, greedy_success_mean)``: float32 ``[B]`` each.

    Raises:
      ValueError: an unknown ``method``; a ``tile`` that is not an integer >= 1.
    """
    if method not in METHODS:
        raise ValueError(f"method: must be one of {METHODS}, got {method!r}")
    swept = dict(swept or {})
    tables = (np.asarray(results["q"]), np.asarray(results["q_mean"]))
    n = len(tables[0])
    if tile is None:
        tile = min(_TILE, max(n, 1))
    if isinstance(tile, bool) or not isinstance(tile, (int, np.integer)) or tile < 1:
        raise ValueError(f"tile: must be an integer >= 1, got {tile!r}")
    tile = int(tile)
    out = (np.full(n, np.nan, np.float32), np.full(n, np.nan, np.float32))
    for horizon, idx in _groups(max_steps, swept):
        first = int(idx[0])  # every agent of the group has this agent's values
        p = params.replace(**{name: jnp.asarray(np.asarray(v)[first], np.asarray(getattr(params, name)).dtype)
                              for name, v in swept.items()})
        t = jnp.int32(horizon)
        model = planning.cell_model(env, p) if method == "exact" else None
        if isinstance(model, TabularModel):  # a tabular MDP: from its start distribution
            fn = _exact_tabular_fn()
            weights = planning.start_distribution(env, p)

            def score(table, part):
                return fn(model, jnp.asarray(table[part]), t, weights)
        elif model is not None:  # a grid's cell model: from the start cell
            fn = _exact_fn()
            start = jnp.int32(int(p.start[0]) * env.spec.width + int(p.start[1]))

            def score(table, part):
                return fn(model, jnp.asarray(table[part]), t, start)
        else:
            fn = _monte_carlo_fn(env, int(num_trials))
            words = np.asarray(key_words, np.uint32)

            def score(table, part):
                return fn(p, jnp.asarray(table[part]), jnp.asarray(words[part, 0]), jnp.asarray(words[part, 1]), t)
        for table, dest in zip(tables, out):
            for lo in range(0, len(idx), tile):
                part = idx[lo:lo + tile]
                padded = np.concatenate([part, np.full(tile - len(part), part[-1])])
                dest[part] = np.asarray(score(table, padded))[:len(part)]
    return out
