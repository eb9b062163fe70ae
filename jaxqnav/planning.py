"""Exact planners for grid worlds: value iteration, finite-horizon DP, shortest paths.

The robot's cell is a Markov state of a grid world whenever the obstacles are
either fixed (``motion="static"``) or re-drawn independently after every step
(``motion="teleport"`` with ``move_probability = 1``): then a move from cell
``s`` with action ``a`` to a target cell ``t``

* fails (the robot stays, ``reward_collision``) with probability ``q(s, a)``:
  1 off the grid or into a static obstacle, ``p = 1 - (1 - 1/(H*W-2))**K``
  into any non-goal cell of a teleport grid, 0 into the goal (a diagonal
  under ``diagonal_rule="no_corner_cutting"`` also needs its two orthogonal
  cells free: ``1 - (1 - m/(H*W-2))**K`` with ``m`` the non-goal cells of
  the three);
* otherwise reaches ``t`` with the move's step reward, plus ``reward_goal``
  if ``t`` is the goal (terminal).

:func:`cell_model` builds these arrays; the planners below are pure JAX
functions of them, vmappable over ``gamma``, the goal (through ``params``)
and policies. ``wander`` obstacles persist between steps, so the cell alone
is not Markov there: no exact planner, and :func:`cell_model` says so.

Shortest paths on static maps (Dijkstra with unit orthogonal and ``sqrt(2)``
diagonal steps) are computed on the host with NumPy.
"""

from __future__ import annotations

import heapq
import math
from typing import Any, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from ._pytree import pytree_dataclass
from .envs.grid import blocked_probability

__all__ = [
    "CellModel",
    "cell_model",
    "value_iteration",
    "q_from_v",
    "greedy_policy_matrix",
    "success_probability_optimal",
    "success_probability_policy",
    "expected_steps_policy",
    "epsilon_greedy_policy_matrix",
    "epsilon_greedy_optimum",
    "has_exact_model",
    "random_walk_policy",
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
    """The exact cell-level model of a grid world (see the module docstring).

    Args:
      env: a :class:`jaxqnav.GridWorld` with ``motion`` ``"static"`` or
        ``"teleport"`` (``move_probability`` must be 1 for teleport).
      params: its params (may be traced, e.g. a vmapped goal).

    Raises:
      ValueError: for ``wander`` obstacles or a teleport grid whose layout may
        persist (``move_probability < 1``), where the cell is not Markov.
    """
    spec = env.spec
    env.validate_params(params)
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
    if spec.motion == "teleport":
        # m needed cells other than the goal (never occupied), all distinct
        # and other than the robot's: blocked with probability 1 - (1 - m/n)^K.
        m = jnp.stack([sum((target[:, b] != goal).astype(jnp.int32) for b in cells) for cells in needed], axis=1)
        p_block = jnp.asarray([blocked_probability(h, w, spec.n_obstacles, k) for k in range(4)], jnp.float32)
        fail = p_block[m]
    else:
        fail = jnp.stack([jnp.any(jnp.stack([obstacle[target[:, b]] for b in cells]), axis=0)
                          for cells in needed], axis=1).astype(jnp.float32)
    fail = jnp.where(off_grid, 1.0, fail).astype(jnp.float32)
    diagonal = jnp.asarray(np.abs(deltas).sum(axis=1) == 2)
    step = jnp.where(diagonal[None, :], params.reward_diagonal_step, params.reward_step)
    reward_move = (step + jnp.where(target == goal, params.reward_goal, 0.0)).astype(jnp.float32)
    return CellModel(target=target, fail=fail, reward_move=reward_move,
                     reward_fail=jnp.asarray(params.reward_collision, jnp.float32), goal=goal,
                     valid_move=~off_grid, free=~obstacle)


def q_from_v(model: CellModel, v: jax.Array, gamma) -> jax.Array:
    """``Q(s, a) = fail * (r_fail + gamma V(s)) + (1 - fail) * (r_move + gamma V(t))``,
    with ``V(goal) = 0`` (terminal). float32 ``[C, A]``."""
    v = jnp.where(jnp.arange(v.shape[0]) == model.goal, 0.0, v)
    stay = model.reward_fail + gamma * v[:, None]
    move = model.reward_move + gamma * v[model.target]
    return model.fail * stay + (1.0 - model.fail) * move


class VIResult(NamedTuple):
    """Value iteration output: ``v`` ``[C]``, ``q`` ``[C, A]``, ``policy`` ``[C, A]``
    (greedy, uniform over tied actions), ``iterations``, ``residual``."""

    v: jax.Array
    q: jax.Array
    policy: jax.Array
    iterations: jax.Array
    residual: jax.Array


def value_iteration(model: CellModel, gamma, *, tol: float = 1e-6, max_iterations: int = 10_000) -> VIResult:
    """Bellman optimality iteration ``V <- max_a Q(V)`` to a fixed point.

    Args:
      model: :func:`cell_model` output (may be vmapped).
      gamma: discount in [0, 1] (may be traced); with ``gamma = 1`` the
        rewards must make every non-goal loop costly (negative step and
        collision rewards), as in the registered grids.
      tol: stop when ``max |V_{k+1} - V_k| < tol``.
      max_iterations: hard cap.
    """
    n = model.target.shape[0]
    v0 = jnp.zeros((n,), jnp.float32)

    def body(carry):
        v, _, k = carry
        new = jnp.max(q_from_v(model, v, gamma), axis=1)
        new = jnp.where(jnp.arange(n) == model.goal, 0.0, new)
        return new, jnp.max(jnp.abs(new - v)), k + 1

    def cond(carry):
        _, residual, k = carry
        return (residual >= tol) & (k < max_iterations)

    v, residual, k = jax.lax.while_loop(cond, body, (v0, jnp.float32(jnp.inf), jnp.int32(0)))
    q = q_from_v(model, v, gamma)
    return VIResult(v=v, q=q, policy=greedy_policy_matrix(q), iterations=k, residual=residual)


def greedy_policy_matrix(q: jax.Array, rtol: float = 0.0) -> jax.Array:
    """float32 ``[S, A]``: uniform over the actions within ``rtol`` of the row
    maximum (``rtol = 0``: exact ties, as jaxqnav's greedy sampler breaks them)."""
    best = jnp.max(q, axis=-1, keepdims=True)
    ties = q >= best - rtol * jnp.abs(best)
    return ties.astype(jnp.float32) / jnp.sum(ties, axis=-1, keepdims=True)


def random_walk_policy(model: CellModel) -> jax.Array:
    """Seed 003's Algorithm 2 walker: a uniformly random move to an in-grid
    neighbour (obstacles then bounce it back). float32 ``[C, A]``."""
    valid = model.valid_move.astype(jnp.float32)
    return valid / jnp.sum(valid, axis=1, keepdims=True)


def _step_probabilities(model: CellModel, p: jax.Array) -> jax.Array:
    """``[C, A]``: probability of reaching the goal within k+1 steps after
    action ``a`` in cell ``s``, given ``p[s]`` = within k steps."""
    return model.fail * p[:, None] + (1.0 - model.fail) * p[model.target]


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
    scalar = jnp.ndim(max_steps) == 0
    horizons, longest = _horizons(max_steps)
    n = model.target.shape[0]
    is_goal = jnp.arange(n) == model.goal

    def body(k, carry):
        e, out = carry
        e = jnp.where(is_goal, 0.0, 1.0 + jnp.sum(policy * _step_probabilities(model, e), axis=1))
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
    scalar = jnp.ndim(max_steps) == 0
    horizons, longest = _horizons(max_steps)
    n = model.target.shape[0]
    is_goal = jnp.arange(n) == model.goal
    p0 = is_goal.astype(jnp.float32)
    out0 = jnp.zeros((horizons.shape[0], n), jnp.float32)

    def body(k, carry):
        p, out = carry
        p = jnp.where(is_goal, 1.0, backup(_step_probabilities(model, p)))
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


def shortest_path(obstacle_map, start, goal, connectivity: int = 8, *, corner_cutting: bool = True) -> ShortestPath:
    """Exact shortest path on a static map (Dijkstra): orthogonal steps cost 1,
    diagonal steps sqrt(2). The ground truth for seed 002's "29.4".

    Args:
      obstacle_map: bool ``[H, W]``; start, goal: (row, col).
      connectivity: 4 or 8.
      corner_cutting: True: a diagonal step needs only its target free
        (:class:`jaxqnav.GridWorld`'s default ``diagonal_rule``); False: also
        both orthogonal cells it passes (``"no_corner_cutting"``).
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity: must be 4 or 8, got {connectivity!r}")
    grid = np.asarray(obstacle_map, dtype=bool)
    h, w = grid.shape
    moves = [(-1, 0, 1.0), (1, 0, 1.0), (0, -1, 1.0), (0, 1, 1.0)]
    if connectivity == 8:
        moves += [(dr, dc, math.sqrt(2.0)) for dr in (-1, 1) for dc in (-1, 1)]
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


def move_lengths(env) -> np.ndarray:
    """float32 ``[num_actions]``: the length of each move of a grid world (1
    orthogonal, sqrt(2) diagonal)."""
    return np.hypot(*np.asarray(env.action_deltas, np.float64).T).astype(np.float32)


def cost_to_goal(env, params) -> np.ndarray:
    """float64 ``[H*W]``: the exact shortest-path length from every cell to the
    goal of a static grid world (Dijkstra from the goal: moves are symmetric
    under both diagonal rules), inf where the goal is unreachable."""
    if env.spec.motion != "static":
        raise ValueError(f"motion: cost_to_goal needs a static map, got {env.spec.motion!r}")
    goal = tuple(int(v) for v in np.asarray(params.goal))
    sp = shortest_path(np.asarray(params.obstacle_map), goal, goal, env.spec.connectivity,
                       corner_cutting=env.spec.diagonal_rule == "corner_cutting")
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
    """Whether :func:`cell_model` applies (static or every-step teleport obstacles,
    and a cell-only observation, so that a table over cells is a policy)."""
    spec = getattr(env, "spec", None)
    if spec is None or not hasattr(spec, "motion") or spec.observation != "cell":
        return False
    if spec.motion == "static":
        return True
    return spec.motion == "teleport" and float(np.min(np.asarray(params.move_probability))) == 1.0


def epsilon_greedy_optimum(env, params, gamma, epsilon, max_steps):
    """The best an epsilon-greedy learner can show: epsilon-greedy on Q*.

    The learning curves of a sweep are measured while exploring, so their
    exact optimum is the behaviour of the epsilon-greedy policy built on the
    optimal table Q* (value iteration with the same ``gamma``), not the greedy
    optimum.

    Returns:
      ``(success, length)``: the probability that an episode from the start
      reaches the goal within ``max_steps``, and its expected length
      ``E[min(tau, T)]`` (floats).
    """
    model = cell_model(env, params)
    vi = value_iteration(model, gamma)
    policy = epsilon_greedy_policy_matrix(vi.q, epsilon)
    start = int(params.start[0]) * env.spec.width + int(params.start[1])
    success = float(success_probability_policy(model, policy, int(max_steps))[start])
    length = float(expected_steps_policy(model, policy, int(max_steps))[start])
    return success, length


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
