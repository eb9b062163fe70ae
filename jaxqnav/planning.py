"""Exact planners for grid worlds: value iteration, finite-horizon DP, shortest paths.

The robot's cell is a Markov state of a grid world whenever the obstacles are
either fixed (``motion="static"``) or re-drawn independently after every step
(``motion="teleport"`` with ``move_probability = 1``): then a move from cell
``s`` with action ``a`` to a target cell ``t``

* fails (the robot stays, ``reward_collision``) with probability ``q(s, a)``:
  1 off the grid or into a static obstacle, ``p`` into any non-goal cell of a
  teleport grid (``K / (H*W-2)`` for K distinct obstacle cells,
  ``1 - (1 - 1/(H*W-2))**K`` for K independent draws: see
  :func:`jaxqnav.envs.blocked_probability`), 0 into the goal (a diagonal
  under ``diagonal_rule="no_corner_cutting"`` also needs its two orthogonal
  cells free: the probability that any of its ``m`` non-goal cells is
  blocked);
* otherwise reaches ``t`` with the move's step reward, plus ``reward_goal``
  if ``t`` is the goal (terminal).

:func:`cell_model` builds these arrays; the planners below are pure JAX
functions of them, vmappable over ``gamma``, the goal (through ``params``)
and policies. ``wander`` obstacles persist between steps, so the cell alone
is not Markov there: no exact planner, and :func:`cell_model` says so.

Success probabilities within a horizon T (finite-horizon DP): the optimum
P*_T, any stationary policy's, and the best over epsilon-greedy policies
(:func:`success_probability_best_epsilon`, the bound for exploring learners).

Any other environment plugs in by having an ``exact_model(params)`` method:
:func:`cell_model` (also called :func:`exact_model`) returns it, and every
planner here takes either model. A tabular MDP
(:func:`jaxqnav.envs.tabular_mdp`) gives a
:class:`jaxqnav.envs.tabular.TabularModel` (dense ``[S, A, S]``
transitions, expected rewards ``[S, A]``, terminal and goal masks), so value
iteration, finite-horizon success and policy evaluation run on a user's MDP
through the same calls as on a grid world, vmappable over a batch of MDPs.
On a grid the terminal state and the success state are the goal cell.

Shortest paths on static maps (Dijkstra with unit orthogonal and ``sqrt(2)``
diagonal steps) are computed on the host with NumPy.
"""

from __future__ import annotations

import functools
import heapq
import math
from typing import Any, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from ._pytree import pytree_dataclass
from .envs.contract import HasExactModel
from .envs.grid import blocked_probability, diagonal_step_reward
from .envs.tabular import TabularModel

__all__ = [
    "CellModel",
    "cell_model",
    "exact_model",
    "value_iteration",
    "policy_evaluation",
    "VIResult",
    "goal_reachable",
    "q_from_v",
    "greedy_policy_matrix",
    "success_probability_optimal",
    "success_probability_policy",
    "expected_steps_policy",
    "epsilon_greedy_policy_matrix",
    "success_probability_best_epsilon",
    "epsilon_greedy_on_q_star",
    "best_epsilon_greedy_success",
    "epsilon_greedy_bound_holds",
    "NO_BOUND_WITH_TRACK_MEMORY",
    "epsilon_greedy_optimum",
    "has_exact_model",
    "random_walk_policy",
    "start_distribution",
    "shortest_path",
    "ShortestPath",
    "cost_to_goal",
    "move_lengths",
    "greedy_path_check",
    "GreedyPathCheck",
    "graph_value_iteration",
    "graph_bfs_hops",
    "graph_dijkstra",
]


@pytree_dataclass
class CellModel:
    """Transition model of a grid world on cells (all arrays traced).

    Attributes:
      target: int32 ``[C, A]`` target cell of each move (clipped on the grid).
      fail: float32 ``[C, A]`` probability that the move fails (robot stays).
      reward_move: float32 ``[C, A]`` reward when the move succeeds.
      reward_fail: float32 scalar, reward when it fails.
      goal: int32 goal cell (terminal).
      valid_move: bool ``[C, A]``: the target is on the grid.
      free: bool ``[C]``: the cell can hold the robot (not a static obstacle).
    """

    target: Any
    fail: Any
    reward_move: Any
    reward_fail: Any
    goal: Any
    valid_move: Any
    free: Any


def cell_model(env, params) -> CellModel:
    """The exact model of ``env`` (``env.exact_model(params)``, after checking
    the params): a grid world's :class:`CellModel` (see the module
    docstring), a tabular MDP's :class:`~jaxqnav.envs.tabular.TabularModel`.

    Args:
      env: an env that declares :class:`jaxqnav.envs.contract.HasExactModel`
        (a :class:`jaxqnav.GridWorld` with ``motion`` ``"static"`` or
        ``"teleport"`` with ``move_probability`` 1, a
        :class:`jaxqnav.envs.TabularMDP`).
      params: its params (may be traced, e.g. a vmapped goal or a batch of MDPs).

    Raises:
      TypeError: the env declares no exact model.
      ValueError: for ``wander`` obstacles or a teleport grid whose layout may
        persist (``move_probability < 1``), where the cell is not Markov.
    """
    if not isinstance(env, HasExactModel):
        raise TypeError(f"env: {getattr(env, 'name', type(env).__name__)} declares no exact model "
                        f"(jaxqnav.envs.contract.HasExactModel); use jaxqnav.evaluate")
    env.validate_params(params)
    return env.exact_model(params)


def grid_cell_model(env, params) -> CellModel:
    """A grid world's :class:`CellModel` (``GridWorld.exact_model``; params checked by the caller)."""
    spec = env.spec
    if spec.motion == "wander":
        raise ValueError("motion: 'wander' obstacles persist between steps, so the robot's cell is "
                         "not a Markov state and there is no exact cell planner; use jaxqnav.evaluate")
    if spec.motion == "teleport" and not isinstance(params.move_probability, jax.core.Tracer):
        p = float(np.min(np.asarray(params.move_probability)))
        if p != 1.0:
            raise ValueError(f"move_probability: the exact planner needs layouts re-drawn every step "
                             f"(move_probability=1), got {p}")
    h, w = spec.height, spec.width
    cells = jnp.arange(h * w)
    row, col = cells // w, cells % w
    deltas = env.action_deltas
    goal = (params.goal[0] * w + params.goal[1]).astype(jnp.int32)
    targets, off = [], []
    for dr, dc in deltas.tolist():
        r, c = row + dr, col + dc
        off.append((r < 0) | (r >= h) | (c < 0) | (c >= w))
        targets.append(jnp.clip(r, 0, h - 1) * w + jnp.clip(c, 0, w - 1))
    target = jnp.stack(targets, axis=1).astype(jnp.int32)
    off_grid = jnp.stack(off, axis=1)
    obstacle = params.obstacle_map.reshape(-1)
    # The cells a move needs free: its target and, for a diagonal without
    # corner cutting, the targets of its two orthogonal components.
    needed = [[a] for a in range(len(deltas))]
    if getattr(spec, "diagonal_rule", "corner_cutting") == "no_corner_cutting":
        orthogonal = {tuple(d): a for a, d in enumerate(deltas.tolist()) if abs(d[0]) + abs(d[1]) == 1}
        needed = [[a] + ([orthogonal[(dr, 0)], orthogonal[(0, dc)]] if dr and dc else [])
                  for a, (dr, dc) in enumerate(deltas.tolist())]
    # A move fails for sure when a fixed obstacle (a static map's, or the
    # walls kept with moving obstacles; all False otherwise) is on a cell it needs.
    wall = jnp.stack([jnp.any(jnp.stack([obstacle[target[:, b]] for b in cells]), axis=0) for cells in needed],
                     axis=1)
    if spec.motion == "teleport":
        # m needed cells other than the goal (never occupied), all distinct
        # and other than the robot's: blocked_probability(..., cells=m).
        m = jnp.stack([sum((target[:, b] != goal).astype(jnp.int32) for b in cells) for cells in needed], axis=1)
        p_block = jnp.asarray([blocked_probability(h, w, spec.n_obstacles, spec.obstacle_overlap, k)
                               for k in range(4)], jnp.float32)
        fail = jnp.where(wall, 1.0, p_block[m])
    else:
        fail = wall.astype(jnp.float32)
    fail = jnp.where(off_grid, 1.0, fail).astype(jnp.float32)
    diagonal = jnp.asarray(np.abs(deltas).sum(axis=1) == 2)
    step = jnp.where(diagonal[None, :], diagonal_step_reward(params), params.reward_step)
    reward_move = (step + jnp.where(target == goal, params.reward_goal, 0.0)).astype(jnp.float32)
    return CellModel(target=target, fail=fail, reward_move=reward_move,
                     reward_fail=jnp.asarray(params.reward_collision, jnp.float32), goal=goal,
                     valid_move=~off_grid, free=~obstacle)


def exact_model(env, params):
    """The generic name of :func:`cell_model`: the exact model of any env that
    has one (a grid world's :class:`CellModel`, a tabular MDP's
    :class:`~jaxqnav.envs.tabular.TabularModel`)."""
    return cell_model(env, params)


def _terminal_mask(model) -> jax.Array:
    """bool ``[S]``: states where an episode ends (``V = 0``)."""
    if isinstance(model, TabularModel):
        return model.terminal
    return jnp.arange(model.target.shape[0]) == model.goal


def _success_mask(model) -> jax.Array:
    """bool ``[S]``: states that count as reaching the goal."""
    if isinstance(model, TabularModel):
        return model.goal
    return jnp.arange(model.target.shape[0]) == model.goal


def _num_states(model) -> int:
    return model.transitions.shape[0] if isinstance(model, TabularModel) else model.target.shape[0]


def _expectation(model, x: jax.Array) -> jax.Array:
    """``[S, A]``: ``E[x(s') | s, a]`` for ``x`` ``[S]``."""
    if isinstance(model, TabularModel):
        return jnp.einsum("sat,t->sa", model.transitions, x)
    return model.fail * x[:, None] + (1.0 - model.fail) * x[model.target]


def q_from_v(model, v: jax.Array, gamma) -> jax.Array:
    """``Q(s, a) = E[r + gamma V(s') | s, a]`` with ``V = 0`` on terminal states.

    Grid (:class:`CellModel`): ``fail * (r_fail + gamma V(s)) + (1 - fail) *
    (r_move + gamma V(t))``, ``V(goal) = 0``. Tabular: ``r(s, a) + gamma
    sum_s' P(s'|s, a) V(s')``. An outcome of probability 0 adds 0 even where
    ``V`` is ``-inf`` (a masked state). float32 ``[S, A]``.
    """
    if isinstance(model, TabularModel):
        v = jnp.where(model.terminal, 0.0, v)
        p = model.transitions
        future = jnp.sum(jnp.where(p > 0, p * v[None, None, :], 0.0), axis=-1)
        return model.reward + gamma * future
    v = jnp.where(jnp.arange(v.shape[0]) == model.goal, 0.0, v)
    stay = jnp.where(model.fail > 0, model.fail * (model.reward_fail + gamma * v[:, None]), 0.0)
    move = jnp.where(model.fail < 1, (1.0 - model.fail) * (model.reward_move + gamma * v[model.target]), 0.0)
    return stay + move


def goal_reachable(model) -> jax.Array:
    """bool ``[S]``: the states from which some policy reaches a terminal
    state (a grid's goal) with positive probability, the terminal states
    included; the least fixed point of ``R = terminal | {s : some action from
    s enters R with probability > 0}``."""
    terminal = _terminal_mask(model)
    if isinstance(model, TabularModel):
        def enters(reach):
            return jnp.any((model.transitions > 0) & reach[None, None, :], axis=(1, 2))
    else:
        can_move = model.fail < 1.0

        def enters(reach):
            return jnp.any(can_move & reach[model.target], axis=1)

    def body(carry):
        reach, _ = carry
        new = terminal | enters(reach)
        return new, jnp.any(new != reach)

    reach, _ = jax.lax.while_loop(lambda c: c[1], body, (terminal, jnp.bool_(True)))
    return reach


class VIResult(NamedTuple):
    """Value iteration output: ``v`` ``[C]``, ``q`` ``[C, A]``, ``policy`` ``[C, A]``
    (greedy, uniform over tied actions), ``iterations``, ``residual`` (the
    last sweep's largest change over the cells iterated), ``converged``
    (``residual < tol``) and ``masked`` (bool ``[C]``: cells left out, with
    ``v = q = -inf`` and a uniform policy row; see :func:`value_iteration`)."""

    v: jax.Array
    q: jax.Array
    policy: jax.Array
    iterations: jax.Array
    residual: jax.Array
    converged: jax.Array
    masked: jax.Array


def value_iteration(model: CellModel, gamma, *, tol: float = 1e-6, max_iterations: int = 10_000) -> VIResult:
    """Bellman optimality iteration ``V <- max_a Q(V)`` to a fixed point.

    With ``gamma = 1`` the cells from which the goal cannot be reached
    (:func:`goal_reachable` False: pockets walled off on a static map, cells
    inside thick walls) have no finite value when their rewards are
    negative: their return falls without bound and the iteration never
    settles. They are *masked*: ``v`` and ``q`` are ``-inf`` there, their
    policy rows uniform, and convergence is judged on the other cells. With
    ``gamma < 1`` every cell is iterated (the backup is a contraction).

    Args:
      model: :func:`cell_model` output (may be vmapped).
      gamma: discount in [0, 1] (may be traced); with ``gamma = 1`` every
        loop among the unmasked cells must cost (negative step and collision
        rewards, as in the registered grids), or there is no fixed point.
      tol: stop when ``max |V_{k+1} - V_k| < tol`` over the unmasked cells.
      max_iterations: hard cap.

    Returns:
      :class:`VIResult`.

    Raises:
      ValueError: called outside ``jit``/``vmap`` and no fixed point was
        reached within ``max_iterations`` (under a transformation nothing can
        be raised: read ``converged``).
    """
    n = _num_states(model)
    terminal = _terminal_mask(model)
    masked = ~goal_reachable(model) & (jnp.asarray(gamma) >= 1.0)
    v0 = jnp.where(masked, -jnp.inf, 0.0).astype(jnp.float32)

    def backup(v):
        new = jnp.max(q_from_v(model, v, gamma), axis=1)
        return jnp.where(masked, -jnp.inf, jnp.where(terminal, 0.0, new))

    def body(carry):
        v, _, k = carry
        new = backup(v)
        return new, jnp.max(jnp.where(masked, 0.0, jnp.abs(new - v))), k + 1

    def cond(carry):
        _, residual, k = carry
        return (residual >= tol) & (k < max_iterations)

    v, residual, k = jax.lax.while_loop(cond, body, (v0, jnp.float32(jnp.inf), jnp.int32(0)))
    q = jnp.where(masked[:, None], -jnp.inf, q_from_v(model, v, gamma))
    uniform = jnp.full(q.shape, 1.0 / q.shape[-1], jnp.float32)
    policy = jnp.where(masked[:, None], uniform, greedy_policy_matrix(jnp.where(masked[:, None], 0.0, q)))
    converged = residual < tol
    if not isinstance(converged, jax.core.Tracer) and not bool(converged):
        raise ValueError(f"value_iteration: no fixed point after {int(k)} iterations (largest change "
                         f"{float(residual):.3g} >= tol {tol}); with gamma = 1 a loop that does not cost lets "
                         "values grow without bound")
    return VIResult(v=v, q=q, policy=policy, iterations=k, residual=residual, converged=converged, masked=masked)


class PolicyValues(NamedTuple):
    """Policy evaluation output: ``v`` ``[S]``, ``q`` ``[S, A]``, ``iterations``, ``residual``."""

    v: jax.Array
    q: jax.Array
    iterations: jax.Array
    residual: jax.Array


def policy_evaluation(model, policy: jax.Array, gamma, *, tol: float = 1e-6,
                      max_iterations: int = 10_000) -> PolicyValues:
    """``V^pi`` of a stationary policy: iterate ``V <- sum_a pi(a|s) Q(V)(s, a)``
    (the Bellman expectation equation, Sutton & Barto eq. 4.5) to a fixed point.

    Args:
      model: :func:`cell_model` output (grid or tabular; may be vmapped).
      policy: float ``[S, A]``, rows summing to 1 (e.g.
        :func:`greedy_policy_matrix` of a learned table).
      gamma: discount in [0, 1] (may be traced); with ``gamma = 1`` the
        policy must reach a terminal state with probability 1.
      tol, max_iterations: stop when ``max |V_{k+1} - V_k| < tol`` or after
        ``max_iterations`` sweeps (then ``residual >= tol``).
    """
    n = _num_states(model)
    terminal = _terminal_mask(model)

    def body(carry):
        v, _, k = carry
        new = jnp.where(terminal, 0.0, jnp.sum(policy * q_from_v(model, v, gamma), axis=1))
        return new, jnp.max(jnp.abs(new - v)), k + 1

    def cond(carry):
        _, residual, k = carry
        return (residual >= tol) & (k < max_iterations)

    v, residual, k = jax.lax.while_loop(cond, body, (jnp.zeros((n,), jnp.float32), jnp.float32(jnp.inf),
                                                     jnp.int32(0)))
    return PolicyValues(v=v, q=q_from_v(model, v, gamma), iterations=k, residual=residual)


def greedy_policy_matrix(q: jax.Array, rtol: float = 0.0) -> jax.Array:
    """float32 ``[S, A]``: uniform over the actions within ``rtol`` of the row
    maximum (``rtol = 0``: exact ties, as jaxqnav's greedy sampler breaks them)."""
    best = jnp.max(q, axis=-1, keepdims=True)
    # rtol = 0 compares with the maximum itself: under jit, XLA's algebraic
    # simplifier rewrote ``q >= best - 0 * |best|`` so that no action of a row
    # tied (all-zero rows; tests/test_planning.py)
    ties = q >= (best if rtol == 0 else best - rtol * jnp.abs(best))
    return ties.astype(jnp.float32) / jnp.sum(ties, axis=-1, keepdims=True)


def random_walk_policy(model: CellModel) -> jax.Array:
    """Seed 003's Algorithm 2 walker: a uniformly random move to an in-grid
    neighbour (obstacles then bounce it back). float32 ``[C, A]``. On a
    tabular MDP every action is valid: the uniform random policy."""
    valid = model.valid_move.astype(jnp.float32)
    return valid / jnp.sum(valid, axis=1, keepdims=True)


def _step_probabilities(model: CellModel, p: jax.Array) -> jax.Array:
    """``[C, A]``: probability of reaching the goal within k+1 steps after
    action ``a`` in cell ``s``, given ``p[s]`` = within k steps (for any
    model: ``E[p(s') | s, a]``)."""
    return _expectation(model, p)


def _horizons(max_steps):
    max_steps = jnp.atleast_1d(jnp.asarray(max_steps, jnp.int32))
    return max_steps, jnp.max(max_steps)


def success_probability_optimal(model: CellModel, max_steps) -> jax.Array:
    """P*_T(s): the highest probability of reaching the goal within T steps.

    Finite-horizon DP ``P_{k+1}(s) = max_a [fail P_k(s) + (1 - fail) P_k(t)]``,
    ``P_0 = [s = goal]``, the goal absorbing. The maximiser may depend on the
    steps left (a non-stationary policy).

    Args:
      model: :func:`cell_model` output.
      max_steps: horizon T, or a 1-D array of horizons.

    Returns:
      float32 ``[C]`` (scalar T) or ``[len(T), C]``.
    """
    return _finite_horizon(model, max_steps, lambda probs: jnp.max(probs, axis=1))


def success_probability_policy(model: CellModel, policy: jax.Array, max_steps) -> jax.Array:
    """P^pi_T(s): the probability that the stationary ``policy`` ``[C, A]`` (rows
    sum to 1) reaches the goal within T steps. Exact; e.g. for a learned greedy
    policy pass ``greedy_policy_matrix(q)``. Same shapes as
    :func:`success_probability_optimal`."""
    return _finite_horizon(model, max_steps, lambda probs: jnp.sum(policy * probs, axis=1))


def expected_steps_policy(model: CellModel, policy: jax.Array, max_steps) -> jax.Array:
    """``E[min(tau, T)]``: the expected length of an episode of ``policy`` cut at
    T steps (``tau`` = steps to the goal). DP ``E_{k+1}(s) = 1 + sum_a pi(a|s)
    [fail E_k(s) + (1 - fail) E_k(t)]``, ``E_k(goal) = 0``. Same shapes as
    :func:`success_probability_optimal`."""
    scalar = np.ndim(max_steps) == 0  # (a list of horizons too: np, not jnp)
    horizons, longest = _horizons(max_steps)
    n = _num_states(model)
    terminal = _terminal_mask(model)

    def body(k, carry):
        e, out = carry
        e = jnp.where(terminal, 0.0, 1.0 + jnp.sum(policy * _step_probabilities(model, e), axis=1))
        out = jnp.where((horizons == k + 1)[:, None], e[None, :], out)
        return e, out

    _, out = jax.lax.fori_loop(0, longest, body, (jnp.zeros((n,), jnp.float32),
                                                  jnp.zeros((horizons.shape[0], n), jnp.float32)))
    return out[0] if scalar else out


def epsilon_greedy_policy_matrix(q: jax.Array, epsilon) -> jax.Array:
    """float32 ``[S, A]``: the epsilon-greedy policy jaxqnav's sampler draws from."""
    num_actions = q.shape[-1]
    return epsilon / num_actions + (1.0 - epsilon) * greedy_policy_matrix(q)


def _finite_horizon(model: CellModel, max_steps, backup) -> jax.Array:
    scalar = np.ndim(max_steps) == 0
    horizons, longest = _horizons(max_steps)
    n = _num_states(model)
    is_goal = _success_mask(model)
    # A terminal state that is not a goal (a hole) ends the episode unsuccessfully.
    stopped = _terminal_mask(model) & ~is_goal
    p0 = is_goal.astype(jnp.float32)
    out0 = jnp.zeros((horizons.shape[0], n), jnp.float32)

    def body(k, carry):
        p, out = carry
        p = jnp.where(is_goal, 1.0, jnp.where(stopped, 0.0, backup(_step_probabilities(model, p))))
        out = jnp.where((horizons == k + 1)[:, None], p[None, :], out)
        return p, out

    _, out = jax.lax.fori_loop(0, longest, body, (p0, out0))
    return out[0] if scalar else out


class ShortestPath(NamedTuple):
    """``length``: float (inf if unreachable); ``path``: list of (row, col) from
    start to goal (empty if unreachable); ``distance``: float ``[H, W]`` from
    the start to every cell."""

    length: float
    path: list
    distance: np.ndarray


# What a diagonal move costs in a path's length: its Euclidean length (seed 002's "29.4" is 11
# diagonals at sqrt(2) ~ 1.4 plus 14 straight moves), or one move (the hop count: the reading of
# seed 002's "the reward value of oblique motion [is] 1" under which a diagonal counts as one
# move, the env's reward_diagonal_step = reward_step).
DIAGONAL_COSTS = {"sqrt2": math.sqrt(2.0), "one": 1.0}


def _diagonal_cost(diagonal_cost) -> float:
    if not isinstance(diagonal_cost, str) or diagonal_cost not in DIAGONAL_COSTS:
        raise ValueError(f"diagonal_cost: one of {sorted(DIAGONAL_COSTS)}, got {diagonal_cost!r}")
    return DIAGONAL_COSTS[diagonal_cost]


def shortest_path(obstacle_map, start, goal, connectivity: int = 8, *, corner_cutting: bool = True,
                  diagonal_cost: str = "sqrt2") -> ShortestPath:
    """Exact shortest path on a static map (Dijkstra): orthogonal steps cost 1,
    diagonal steps sqrt(2) (``diagonal_cost="sqrt2"``, the Euclidean length) or 1
    (``"one"``: the number of moves). The ground truth for seed 002's "29.4".

    Args:
      obstacle_map: bool ``[H, W]``; start, goal: (row, col).
      connectivity: 4 or 8.
      corner_cutting: True: a diagonal step needs only its target free
        (:class:`jaxqnav.GridWorld`'s default ``diagonal_rule``); False: also
        both orthogonal cells it passes (``"no_corner_cutting"``).
      diagonal_cost: ``"sqrt2"`` or ``"one"`` (:data:`DIAGONAL_COSTS`).
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity: must be 4 or 8, got {connectivity!r}")
    diagonal = _diagonal_cost(diagonal_cost)
    grid = np.asarray(obstacle_map, dtype=bool)
    h, w = grid.shape
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)]
    if connectivity == 8:
        moves += [(dr, dc, diagonal) for dr in (-1, 1) for dc in (-1, 1)]
    dist = np.full((h, w), np.inf)
    prev = {}
    s = tuple(int(v) for v in start)
    g = tuple(int(v) for v in goal)
    dist[s] = 0.0
    queue = [(0.0, s)]
    while queue:
        d, (r, c) = heapq.heappop(queue)
        if d > dist[r, c]:
            continue
        for dr, dc, cost in moves:
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or grid[rr, cc]:
                continue
            if dr and dc and not corner_cutting and (grid[r + dr, c] or grid[r, c + dc]):
                continue
            if d + cost < dist[rr, cc] - 1e-12:
                dist[rr, cc] = d + cost
                prev[(rr, cc)] = (r, c)
                heapq.heappush(queue, (d + cost, (rr, cc)))
    if not np.isfinite(dist[g]):
        return ShortestPath(length=math.inf, path=[], distance=dist)
    path = [g]
    while path[-1] != s:
        path.append(prev[path[-1]])
    return ShortestPath(length=float(dist[g]), path=path[::-1], distance=dist)


def move_lengths(env, diagonal_cost: str = "sqrt2") -> np.ndarray:
    """float32 ``[num_actions]``: the length of each move of a grid world (1
    orthogonal; a diagonal sqrt(2), or 1 with ``diagonal_cost="one"``)."""
    deltas = np.asarray(env.action_deltas, np.float64)
    diagonal = np.all(deltas != 0, axis=1)
    return np.where(diagonal, _diagonal_cost(diagonal_cost), np.hypot(*deltas.T)).astype(np.float32)


def cost_to_goal(env, params, diagonal_cost: str = "sqrt2") -> np.ndarray:
    """float64 ``[H*W]``: the exact shortest-path length from every cell to the
    goal of a static grid world (Dijkstra from the goal: moves are symmetric
    under both diagonal rules; a diagonal costs ``diagonal_cost``, see
    :func:`shortest_path`), inf where the goal is unreachable."""
    if env.spec.motion != "static":
        raise ValueError(f"motion: cost_to_goal needs a static map, got {env.spec.motion!r}")
    goal = tuple(int(v) for v in np.asarray(params.goal))
    sp = shortest_path(np.asarray(params.obstacle_map), goal, goal, env.spec.connectivity,
                       corner_cutting=env.spec.diagonal_rule == "corner_cutting", diagonal_cost=diagonal_cost)
    return sp.distance.reshape(-1)


class GreedyPathCheck(NamedTuple):
    """Output of :func:`greedy_path_check` (leading batch axes as the tables).

    Attributes:
      optimal: bool: every greedy move (every action tied for the row
        maximum) from every cell the greedy policy can reach from the start
        succeeds and lies on a shortest path, so however ties are broken the
        greedy policy walks a shortest path to the goal.
      length: float32 length of the greedy path with ties broken toward the
        lowest action index (inf if it does not reach the goal within
        ``max_steps`` moves).
    """

    optimal: jax.Array
    length: jax.Array


def greedy_path_check(model: CellModel, q: jax.Array, start, costs: jax.Array, lengths: jax.Array, *,
                      max_steps: int, atol: float = 1e-3) -> GreedyPathCheck:
    """Whether the greedy policy of a Q-table walks a shortest path, exactly.

    For a static map (moves succeed or fail with certainty). Seed 002
    measures the path its learner follows after every iteration; this is
    that measure without sampling: a move ``a`` from cell ``s`` lies on a
    shortest path when it succeeds and ``costs[s] = lengths[a] +
    costs[target]`` (within ``atol``, far below the 0.012 by which two path
    lengths ``m + n sqrt(2) <= 60`` can differ). The cells reachable along
    greedy moves are found by propagation; a greedy move off every shortest
    path from any of them makes the answer False.

    Args:
      model: :func:`cell_model` of a static map.
      q: float ``[C, A]`` a Q-table over cells (may be traced; vmap for a batch).
      start: int32 start cell.
      costs: float ``[C]`` shortest-path length to the goal (:func:`cost_to_goal`).
      lengths: float ``[A]`` move lengths (:func:`move_lengths`).
      max_steps: static bound on the moves of the tie-broken greedy path.
      atol: tolerance of the cost comparison.

    Returns:
      :class:`GreedyPathCheck`.

    Raises:
      ValueError: a concrete ``model`` whose moves fail with a probability
        other than 0 or 1 (not a static map).
    """
    if not isinstance(model.fail, jax.core.Tracer):
        fail = np.asarray(model.fail)
        if not np.isin(fail, (0.0, 1.0)).all():
            raise ValueError("model: greedy_path_check needs a static map (moves that succeed or fail for "
                             "certain); this model's moves fail with probabilities strictly between 0 and 1")
    q = jnp.asarray(q, jnp.float32)
    costs = jnp.asarray(costs, jnp.float32)
    lengths = jnp.asarray(lengths, jnp.float32)
    n = model.target.shape[0]
    is_goal = jnp.arange(n) == model.goal
    ties = q == jnp.max(q, axis=1, keepdims=True)
    on_path = (model.fail == 0.0) & (jnp.abs(costs[:, None] - lengths[None, :] - costs[model.target]) <= atol)
    wrong = jnp.any(ties & ~on_path, axis=1) & ~is_goal
    follow = ties & on_path & ~is_goal[:, None]

    def spread(carry):
        reach, _ = carry
        moved = jnp.zeros((n,), bool).at[model.target].max(reach[:, None] & follow)
        new = reach | moved
        return new, jnp.any(new != reach)

    reach0 = jnp.zeros((n,), bool).at[start].set(True)
    reach, _ = jax.lax.while_loop(lambda c: c[1], spread, (reach0, jnp.bool_(True)))
    optimal = ~jnp.any(reach & wrong)

    def walk(_, carry):
        cell, length, done = carry
        a = jnp.argmax(q[cell])
        ok = model.fail[cell, a] == 0.0
        moving = ~done & ok
        length = length + jnp.where(moving, lengths[a], 0.0)
        cell = jnp.where(moving, model.target[cell, a], cell)
        return cell, length, done | (cell == model.goal)

    cell, length, done = jax.lax.fori_loop(0, max_steps, walk,
                                           (jnp.asarray(start, jnp.int32), jnp.float32(0.0),
                                            jnp.asarray(start) == model.goal))
    return GreedyPathCheck(optimal=optimal, length=jnp.where(done, length, jnp.inf))


def has_exact_model(env, params) -> bool:
    """Whether :func:`cell_model` applies and a table over the env's states is
    a policy of its model (``env.has_exact_model(params)`` of an env that
    declares :class:`~jaxqnav.envs.contract.HasExactModel`: static or
    every-step teleport obstacles with a cell-only observation; a tabular MDP)."""
    return isinstance(env, HasExactModel) and bool(env.has_exact_model(params))


def _check_epsilon(epsilon) -> None:
    if isinstance(epsilon, jax.core.Tracer):
        return
    values = np.asarray(epsilon, dtype=np.float64)
    if not np.all(np.isfinite(values) & (values >= 0.0) & (values <= 1.0)):
        bad = values.ravel()[np.flatnonzero(~(np.isfinite(values) & (values >= 0) & (values <= 1)).ravel())[0]]
        raise ValueError(f"epsilon: {float(bad)} is outside the allowed range [0, 1]")


def success_probability_best_epsilon(model: CellModel, epsilon, max_steps) -> jax.Array:
    """The highest probability of reaching the goal within T steps over all
    epsilon-greedy policies: a bound on what an epsilon-greedy learner shows.

    An epsilon-greedy policy takes, at every step, the action it chose (any
    rule, which may depend on the time, the whole history and its own
    learning) with probability ``1 - epsilon`` and a uniformly random action
    (of all ``A``, as jaxqnav's sampler draws) with probability ``epsilon``.
    Such a policy is an ordinary policy of the MDP whose "actions" are the
    mixtures ``(1 - epsilon) [a] + epsilon * uniform``, so its best success
    probability is the finite-horizon DP

        ``P_{k+1}(s) = (1 - epsilon) max_a R_k(s, a) + epsilon mean_a R_k(s, a)``,

    with ``R_k(s, a) = fail P_k(s) + (1 - fail) P_k(t)`` (the one-step
    backup of :func:`success_probability_optimal`), ``P_0 = [s = goal]``, the
    goal absorbing; the maximiser may depend on the steps left. Every
    epsilon-greedy Q-learner (whatever its table, step size or discount) has
    a training success at most this in every episode that starts in ``s``;
    epsilon-greedy on Q* (:func:`epsilon_greedy_on_q_star`, the limit of
    epsilon-greedy Q-learning) is one such policy and can lie below it, since
    Q* is optimal for the greedy policy, not for the exploring one. With
    ``epsilon = 0`` this is :func:`success_probability_optimal`; with
    ``epsilon = 1`` the uniformly random policy over all actions (tested,
    with a brute-force enumeration of policies on a tiny grid).

    Args:
      model: :func:`cell_model` output (may be vmapped, e.g. over goals).
      epsilon: exploration probability in [0, 1] (may be traced and vmapped).
      max_steps: horizon T, or a 1-D array of horizons.

    Returns:
      float32 ``[C]`` (scalar T) or ``[len(T), C]``, as
      :func:`success_probability_optimal`.

    Raises:
      ValueError: a concrete ``epsilon`` outside [0, 1].
    """
    _check_epsilon(epsilon)
    eps = jnp.asarray(epsilon, jnp.float32)

    def backup(probs):
        return (1.0 - eps) * jnp.max(probs, axis=1) + eps * jnp.mean(probs, axis=1)

    return _finite_horizon(model, max_steps, backup)


def epsilon_greedy_on_q_star(env, params, gamma, epsilon, max_steps):
    """Epsilon-greedy on Q*: the limit of epsilon-greedy Q-learning.

    A Q-learner with a constant epsilon whose table converges to Q* (value
    iteration with the same ``gamma``) acts, in the limit, epsilon-greedily
    on Q*; the learning curves of a sweep are measured while exploring, so
    this is the line they approach. It is not a bound: another epsilon-greedy
    policy can do better (:func:`best_epsilon_greedy_success`, the bound
    :func:`success_probability_best_epsilon` from the start), and a learner
    whose table is not Q* can lie above it.

    Returns:
      ``(success, length)``: the probability that an episode from the start
      reaches the goal within ``max_steps``, and its expected length
      ``E[min(tau, T)]`` (floats; exact DP on :func:`cell_model`).
    """
    cell_model(env, params)  # validates (concrete params) before the compiled call
    success, length = _epsilon_greedy_optimum(env, params, jnp.float32(gamma), jnp.float32(epsilon),
                                              jnp.int32(max_steps))
    return float(success), float(length)


@functools.partial(jax.jit, static_argnums=0)
def _epsilon_greedy_optimum(env, params, gamma, epsilon, max_steps):
    # one compile per env: gamma, epsilon and T are traced (a sweep asks for many)
    model = cell_model(env, params)
    vi = value_iteration(model, gamma)
    policy = epsilon_greedy_policy_matrix(vi.q, epsilon)
    weights = start_distribution(env, params)
    return (jnp.dot(weights, success_probability_policy(model, policy, max_steps)),
            jnp.dot(weights, expected_steps_policy(model, policy, max_steps)))


def start_distribution(env, params) -> jax.Array:
    """float32 ``[S]``: where an episode starts (a grid: one-hot on the start
    cell; a tabular MDP: its start distribution), to weight per-state values
    (``env.start_distribution``, :class:`~jaxqnav.envs.contract.HasExactModel`)."""
    if not isinstance(env, HasExactModel):
        raise TypeError(f"env: {getattr(env, 'name', type(env).__name__)} declares no exact model")
    return env.start_distribution(params)


def best_epsilon_greedy_success(env, params, epsilon, max_steps) -> float:
    """:func:`success_probability_best_epsilon` from the start of ``params``
    (a float): the most an epsilon-greedy learner's training success per
    episode can be, whatever its step size, discount or table (not a
    learner with track memory: :func:`epsilon_greedy_bound_holds`)."""
    model = cell_model(env, params)
    return float(jnp.dot(start_distribution(env, params),
                         success_probability_best_epsilon(model, epsilon, int(max_steps))))


# Why a configuration with track memory gets no bound (printed and drawn in its place).
NO_BOUND_WITH_TRACK_MEMORY = ("no epsilon-greedy bound with track memory (the agent explores only among the moves "
                              "off its track, so it is not an epsilon-greedy policy over the env's state)")


def epsilon_greedy_bound_holds(track_memory) -> bool:
    """Whether :func:`best_epsilon_greedy_success` bounds the training success
    of a learner with this ``HParams.track_memory`` (a name, its code, or an
    array of either, e.g. a sweep's values; True only if it holds for all).

    The bound is over policies that, with probability ``epsilon``, draw
    uniformly from all actions. With ``track_memory="avoid_revisits"`` the
    agent's exploratory (and greedy) choice is restricted to the moves off
    its episode's track, a rule that conditions on the track and is not such
    a mixture: such a learner can lie above the bound.
    """
    return all(v == "off" or (not isinstance(v, str) and v == 0) for v in np.asarray(track_memory).reshape(-1).tolist())


def epsilon_greedy_optimum(env, params, gamma, epsilon, max_steps):
    """Deprecated name of :func:`epsilon_greedy_on_q_star` (it is not an
    optimum: see :func:`best_epsilon_greedy_success` for the bound)."""
    import warnings

    warnings.warn("planning.epsilon_greedy_optimum is deprecated (it is not an optimum); use "
                  "planning.epsilon_greedy_on_q_star, and planning.best_epsilon_greedy_success for the bound",
                  DeprecationWarning, stacklevel=2)
    return epsilon_greedy_on_q_star(env, params, gamma, epsilon, max_steps)


# ------------------------------------------------------------ street graphs
def graph_value_iteration(neighbours, mask, rewards, goal, gamma, *, tol: float = 1e-6,
                          max_iterations: int = 10_000):
    """Value iteration on a graph whose moves are deterministic (seed 004, eq. (3)).

    ``V(n) = max_d [rewards[n, d] + gamma * V(neighbours[n, d])]`` over the
    real streets ``mask[n, d]``, with ``V(goal) = 0`` (terminal), iterated
    from ``V = 0`` until the largest change is ``<= tol`` (synchronous
    sweeps; at most ``max_iterations``). With ``rewards = -1`` and
    ``gamma = 1`` the fixed point is minus the number of streets of a
    shortest path (:func:`graph_bfs_hops`); with ``rewards = -length`` it is
    minus the Euclidean shortest-path length (:func:`graph_dijkstra`).

    Args:
      neighbours: int32 ``[N, D]``; mask: bool ``[N, D]``.
      rewards: float32 ``[N, D]`` reward of each street (e.g.
        :func:`jaxqnav.envs.street_graph.street_rewards`).
      goal: int32 goal node; gamma: discount in [0, 1] (all may be traced
        and vmapped). With gamma = 1 the iteration converges only if every
        node reaches the goal and no cycle has a return >= 0 (true for
        ``rewards = -1``; not for seed 004's +-1 rewards).

    Returns:
      ``(v, slot, iterations)``: float32 ``[N]`` values, int32 ``[N]`` a greedy
      street slot per node (the lowest of the best), int32 sweeps done;
      ``iterations == max_iterations`` means it did not converge and ``v``
      is not the fixed point.

    Raises:
      ValueError: a concrete ``gamma`` outside [0, 1] or ``goal`` outside
        ``[0, N)``.
    """
    n_nodes = np.shape(neighbours)[0]
    for name, value, ok in (("gamma", gamma, lambda x: 0.0 <= float(x) <= 1.0),
                            ("goal", goal, lambda x: 0 <= int(x) < n_nodes)):
        if not isinstance(value, jax.core.Tracer) and np.ndim(value) == 0 and not ok(value):
            raise ValueError(f"{name}: {value!r} is outside the allowed range "
                             f"{'[0, 1]' if name == 'gamma' else f'[0, {n_nodes})'}")
    neighbours = jnp.asarray(neighbours, jnp.int32)
    mask = jnp.asarray(mask, bool)
    rewards = jnp.asarray(rewards, jnp.float32)
    n = neighbours.shape[0]
    is_goal = jnp.arange(n) == goal

    def backup(v):
        q = jnp.where(mask, rewards + gamma * v[neighbours], -jnp.inf)
        return jnp.where(is_goal, 0.0, jnp.max(q, axis=1)), q

    def cond(c):
        _, delta, i = c
        return (delta > tol) & (i < max_iterations)

    def body(c):
        v, _, i = c
        new, _ = backup(v)
        return new, jnp.max(jnp.abs(new - v)), i + 1

    v, _, iterations = jax.lax.while_loop(cond, body, (jnp.zeros((n,), jnp.float32), jnp.float32(jnp.inf),
                                                       jnp.int32(0)))
    _, q = backup(v)
    return v, jnp.argmax(q, axis=1).astype(jnp.int32), iterations


def graph_bfs_hops(neighbours, mask, goal) -> np.ndarray:
    """Fewest streets from every node to ``goal`` (breadth-first search, NumPy).

    Args:
      neighbours: int ``[N, D]``; mask: bool ``[N, D]``; goal: int node.

    Returns:
      int64 ``[N]``, -1 where the goal is unreachable.
    """
    neighbours, mask = np.asarray(neighbours), np.asarray(mask, bool)
    n = neighbours.shape[0]
    hops = np.full(n, -1, np.int64)
    goal = int(goal)
    hops[goal] = 0
    frontier = [goal]
    while frontier:
        nxt = []
        for u in frontier:
            for w in neighbours[u][mask[u]].tolist():
                if hops[w] < 0:
                    hops[w] = hops[u] + 1
                    nxt.append(w)
        frontier = nxt
    return hops


def graph_dijkstra(xy, neighbours, mask, goal) -> np.ndarray:
    """Euclidean shortest-path length from every node to ``goal`` (Dijkstra, NumPy;
    a street costs the distance between its ends).

    Args:
      xy: float ``[N, 2]``; neighbours: int ``[N, D]``; mask: bool ``[N, D]``; goal: int.

    Returns:
      float64 ``[N]``, inf where unreachable.
    """
    xy = np.asarray(xy, np.float64)
    neighbours, mask = np.asarray(neighbours), np.asarray(mask, bool)
    dist = np.full(neighbours.shape[0], np.inf)
    goal = int(goal)
    dist[goal] = 0.0
    queue = [(0.0, goal)]
    while queue:
        d, u = heapq.heappop(queue)
        if d > dist[u]:
            continue
        for w in neighbours[u][mask[u]].tolist():
            nd = d + float(np.hypot(*(xy[w] - xy[u])))
            if nd < dist[w] - 1e-12:
                dist[w] = nd
                heapq.heappush(queue, (nd, w))
    return dist
