"""A robot on a street graph of irregular intersections (seed 004).

Seed 004 (a Lego robot in a world of streets whose intersections have a
varying number of streets) learns with Q-learning on 8 states: the quadrant of
the goal seen from the robot (4) x whether the last move brought it nearer to
the goal (2); its actions are headings 0, 10, ..., 350 degrees, after which the
robot follows the street it faces to the next intersection. Its value-iteration
agent instead takes the intersection itself as the state.

The graph is traced data: node coordinates ``xy [N, 2]``, a neighbour table
``neighbours [N, D]`` and its mask ``mask [N, D]`` (``D`` = the padding, the
largest degree allowed) live in :class:`StreetGraphParams`, so a batch of
different graphs with the same ``N`` and ``D`` is one ``vmap``.

Also here: a generator of irregular street graphs (:func:`random_street_graph`),
graph validation (:func:`validate_graph`) and the per-street rewards the
planners and seed 004's value-iteration robot need (:func:`street_rewards`).
The robot itself is a learner: :mod:`jaxqnav.learning.value_iteration_agent`.
The exact planners on the node graph (value iteration, BFS hops, Euclidean
Dijkstra) are in :mod:`jaxqnav.planning`.
"""

from __future__ import annotations

import dataclasses
import math
from collections import deque
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from .._pytree import pytree_dataclass
from .. import rng
from .contract import AutoResetOutput, ResetOutput, StepInfo, StepOutput
from .grid import _finite_float

__all__ = [
    "IRREGULAR_MAP",
    "VIEWS",
    "StreetGraph",
    "StreetGraphParams",
    "StreetGraphSpec",
    "StreetGraphState",
    "goal_of_episode",
    "graph_from_edges",
    "random_street_graph",
    "closest_street",
    "heading_noise",
    "street_directions",
    "street_rewards",
    "validate_graph",
]

VIEWS = ("heading", "node")
# How a chosen heading becomes a street (seed 004 does not say): "nearest_street", every heading
# is choosable and takes the street closest to it in direction; "existing_streets", only the
# headings of the intersection's streets are (each street's direction rounded to the nearest
# heading): the policy chooses among the streets there, as a robot that looks before it turns.
HEADING_RULES = ("nearest_street", "existing_streets")
# Angular distances are compared after rounding to this many degrees, so that
# two streets symmetric about the heading tie exactly (float noise otherwise
# picks one arbitrarily); ties go to the lowest neighbour slot.
_TIE_DEGREES = 1e-3


@dataclasses.dataclass(frozen=True)
class StreetGraphSpec:
    """Static configuration of a street graph (changing it recompiles).

    Attributes:
      num_nodes: N, the number of intersections (>= 2).
      max_degree: D, the padding of the neighbour table (>= 1); every node
        has 1..D streets.
      view: ``"heading"`` (seed 004's 8 states) or ``"node"`` (the state is
        the intersection, as for seed 004's value iteration).
      n_headings: number of heading actions, evenly spaced from 0 degrees
        (36 = seed 004's 10-degree steps).
      heading_rule: ``"nearest_street"`` (every heading may be chosen and
        takes the street closest to it) or ``"existing_streets"`` (the policy
        chooses only among the headings of the intersection's streets, each
        street's direction rounded to the nearest heading:
        :meth:`StreetGraph.allowed_actions`); see :data:`HEADING_RULES`.
    """

    num_nodes: int = 50
    max_degree: int = 8
    view: str = "heading"
    n_headings: int = 36
    heading_rule: str = "nearest_street"

    def __post_init__(self):
        for name, low in (("num_nodes", 2), ("max_degree", 1), ("n_headings", 1)):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
                raise ValueError(f"{name}: must be an integer >= {low}, got {value!r}")
        if self.view not in VIEWS:
            raise ValueError(f"view: must be one of {VIEWS}, got {self.view!r}")
        if self.heading_rule not in HEADING_RULES:
            raise ValueError(f"heading_rule: must be one of {HEADING_RULES}, got {self.heading_rule!r}")


@pytree_dataclass
class StreetGraphParams:
    """Traced parameters of a street graph; every field may carry leading batch axes.

    Attributes:
      xy: float32 ``[N, 2]`` intersection coordinates (x to the right, y up;
        any length unit).
      neighbours: int32 ``[N, D]``; ``neighbours[n, d]`` is the node at the
        other end of street ``d`` of node ``n`` (padding slots hold ``n``).
      mask: bool ``[N, D]``, True for the real streets.
      start: int32 start node.
      goal: int32 goal node of the first goal segment; reaching it ends the
        episode.
      next_goals: int32 ``[K]`` (K >= 0, default 0): the goals after each move
        of the goal (seed 004's Tests 3-6). Episode ``e`` (0-based, counted by
        the environment across automatic resets) has goal ``goal`` while
        ``e < goal_period``, then ``next_goals[0]`` for the next
        ``goal_period`` episodes, and so on; the last one stays.
      goal_period: int32 episodes per goal (0 = the goal never moves).
      reward_nearer: reward of a move that brings the robot nearer to the
        goal in Euclidean distance (seed 004: +1).
      reward_farther: reward of a move that takes it farther (seed 004: -1).
      reward_equal: reward of a move that keeps the distance (seed 004's
        reward "can take +1, -1 or 0": 0).
      reward_goal: bonus added on the move that reaches the goal (not in
        seed 004: 0 by default).
      heading_error: degrees in [0, 180): the robot turns to the commanded
        heading plus an error drawn uniformly in ``[-heading_error,
        heading_error)`` at every move (seed 004's rotation sensor "could
        obtain an error of +-10 degrees"; uniform: chosen here [004.10]); 0, the
        default, is the paper's ideal simulated world.
    """

    xy: Any
    neighbours: Any
    mask: Any
    start: Any
    goal: Any
    next_goals: Any = None
    goal_period: Any = 0
    reward_nearer: Any = 1.0
    reward_farther: Any = -1.0
    reward_equal: Any = 0.0
    reward_goal: Any = 0.0
    heading_error: Any = 0.0


@pytree_dataclass
class StreetGraphState:
    """What changes during an episode.

    Attributes:
      node: int32 the robot's intersection.
      nearer: bool, the last move brought the robot strictly nearer to the
        goal (False at the start of an episode: chosen here [004.11]).
      goal: int32 this episode's goal node.
      episode: int32 episodes started before this one (drives the goal
        schedule; carried across :meth:`StreetGraph.step_autoreset`).
    """

    node: Any
    nearer: Any
    goal: Any
    episode: Any


def goal_of_episode(params: StreetGraphParams, episode) -> jax.Array:
    """The goal node of episode ``episode`` under the schedule of ``params``.

    Args:
      params: :class:`StreetGraphParams` (unbatched; may be traced).
      episode: int32 scalar, 0-based.

    Returns:
      int32 goal node.
    """
    if params.next_goals is None:  # no schedule given
        return jnp.asarray(params.goal, jnp.int32)
    goals = jnp.concatenate([jnp.reshape(params.goal, (1,)).astype(jnp.int32),
                             jnp.asarray(params.next_goals, jnp.int32).reshape(-1)])
    if goals.shape[0] == 1:  # static: no schedule
        return goals[0]
    period = jnp.asarray(params.goal_period, jnp.int32)
    segment = jnp.where(period > 0, episode // jnp.maximum(period, 1), 0)
    return goals[jnp.minimum(segment, goals.shape[0] - 1)]


def street_directions(xy, neighbours) -> jax.Array:
    """Direction of every street in degrees in ``[0, 360)``, counter-clockwise
    from the +x axis.

    Args:
      xy: float ``[N, 2]``; neighbours: int ``[N, D]`` (unbatched).

    Returns:
      float32 ``[N, D]`` (padding slots, which point at the node itself, give 0).
    """
    xy = jnp.asarray(xy, jnp.float32)
    d = xy[jnp.asarray(neighbours)] - xy[:, None, :]
    return jnp.mod(jnp.degrees(jnp.arctan2(d[..., 1], d[..., 0])), 360.0)


def street_rewards(params: StreetGraphParams, goal=None) -> jax.Array:
    """Reward of taking each street toward ``goal`` (default ``params.goal``).

    Args:
      params: unbatched :class:`StreetGraphParams` (may be traced).
      goal: int32 goal node (may be traced).

    Returns:
      float32 ``[N, D]``: ``reward_nearer`` / ``reward_farther`` /
      ``reward_equal`` by the change of Euclidean distance to the goal, plus
      ``reward_goal`` for streets into the goal; ``-inf`` on padding slots.
    """
    goal = params.goal if goal is None else goal
    xy = jnp.asarray(params.xy, jnp.float32)
    dist = jnp.linalg.norm(xy - xy[goal], axis=-1)
    d_new = dist[params.neighbours]
    d_old = dist[:, None]
    r = jnp.where(d_new < d_old, params.reward_nearer,
                  jnp.where(d_new > d_old, params.reward_farther, params.reward_equal))
    r = r + jnp.where(params.neighbours == goal, params.reward_goal, 0.0)
    return jnp.where(params.mask, r, -jnp.inf).astype(jnp.float32)


def closest_street(params: StreetGraphParams, node, heading) -> jax.Array:
    """int32 neighbour slot of the street from ``node`` closest in direction to
    ``heading`` (degrees, counter-clockwise from +x; may be traced).

    Angular distances are rounded to 1e-3 degrees and ties go to the lowest
    slot (see :class:`StreetGraph`).
    """
    xy = jnp.asarray(params.xy, jnp.float32)
    here = xy[node]
    best_slot = jnp.int32(0)
    best = jnp.float32(jnp.inf)
    # Select chains over the D slots (elementwise over a batch).
    for d in range(np.shape(params.neighbours)[-1]):
        other = xy[params.neighbours[node, d]]
        angle = jnp.degrees(jnp.arctan2(other[1] - here[1], other[0] - here[0]))
        diff = jnp.abs(jnp.mod(angle - heading + 180.0, 360.0) - 180.0)
        diff = jnp.round(diff / _TIE_DEGREES)
        diff = jnp.where(params.mask[node, d], diff, jnp.inf)
        better = diff < best
        best_slot = jnp.where(better, d, best_slot)
        best = jnp.where(better, diff, best)
    return best_slot


def heading_noise(key, heading_error) -> jax.Array:
    """float32 heading error in degrees, uniform in ``[-heading_error,
    heading_error)``, from word 0 of ``key``'s ``hash32`` stream (0 when
    ``heading_error`` is 0)."""
    (word,) = rng.stream_words(*rng.key_words(key), 1)
    return (heading_error * (2.0 * rng.uniform_unit(word) - 1.0)).astype(jnp.float32)


@dataclasses.dataclass(frozen=True)
class StreetGraph:
    """A robot moving between the intersections of a planar street graph (seed 004).

    Observation (``num_states``):
      ``view="heading"`` (8): ``2 * quadrant + nearer`` as seed 004's Table 1,
      with ``quadrant`` the quadrant of the goal seen from the robot,
      ``dx = goal_x - x``, ``dy = goal_y - y``: 0 = I (dx >= 0, dy >= 0),
      1 = II (dx < 0, dy >= 0), 2 = III (dx < 0, dy < 0), 3 = IV (dx >= 0,
      dy < 0) (axis cases: chosen here [004.11]); ``nearer`` = 1 when the last move
      brought the robot strictly nearer to the goal, 0 when farther, equal, or
      at the start of an episode (chosen here [004.11]). ``view="node"`` (N): the
      robot's intersection.

    Actions (``num_actions = n_headings``, 36): action ``a`` is the heading
      ``a * 360 / n_headings`` degrees, counter-clockwise from the +x axis
      (seed 004: 0, 10, ..., 350; its table's "360" column is the same heading
      as 0 and is dropped here). The node view uses the same headings (chosen
      here [004.13]), so both views have one action space and one dynamics.

    Dynamics of one step:
      The robot turns to the heading (plus a uniform error in
      ``[-heading_error, heading_error)`` degrees, 0 by default) and takes
      the street whose direction is closest to it in angular distance (each
      intersection has >= 1 street, so every action moves the robot).
      Distances are compared after rounding to 1e-3 degrees and ties (e.g.
      two streets symmetric about the heading) go to the lowest neighbour
      slot (chosen here [004.12]; :func:`random_street_graph` orders slots by
      direction, counter-clockwise from 0 degrees).

    Reward:
      ``reward_nearer`` (+1) if the move brought the robot strictly nearer to
      the goal (Euclidean distance between intersections), ``reward_farther``
      (-1) if farther, ``reward_equal`` (0) if equal, plus ``reward_goal`` (0)
      on the move into the goal.

    Termination vs truncation:
      ``terminated`` is True on reaching the goal; the environment has no
      time limit of its own (``HParams.max_steps``), so ``truncated`` is
      always False. There are no collisions: ``info.collision`` is False.

    Moving goal:
      the state counts episodes; :meth:`step_autoreset` (which the trainer
      calls) starts the next episode with the goal of
      :func:`goal_of_episode`, so one ``jq.train`` call runs seed 004's "goal
      moved every 10 iterations" with the Q-table carried over. :meth:`reset`
      always starts episode 0.

    Randomness: only the heading error (word 0 of the step key); with
    ``heading_error = 0`` the dynamics are deterministic.
    """

    spec: StreetGraphSpec = StreetGraphSpec()
    name: str = "StreetGraph"

    # ----------------------------------------------------------------- sizes
    @property
    def num_states(self) -> int:
        return 8 if self.spec.view == "heading" else self.spec.num_nodes

    @property
    def num_actions(self) -> int:
        return self.spec.n_headings

    @property
    def headings(self) -> np.ndarray:
        """float ``[n_headings]`` heading of each action in degrees."""
        return np.arange(self.spec.n_headings) * (360.0 / self.spec.n_headings)

    @property
    def action_names(self) -> tuple[str, ...]:
        return tuple(f"heading_{h:g}" for h in self.headings)

    # ---------------------------------------------------------------- params
    def make_params(self, **values) -> StreetGraphParams:
        """Build validated :class:`StreetGraphParams` from Python values.

        Required: ``xy``, ``neighbours``, ``mask``, ``start``, ``goal``. A graph
        with fewer columns than ``max_degree`` is padded.

        Raises:
          ValueError: naming the field, the value and the allowed range (see
            :func:`validate_graph` for the graph checks).
        """
        spec = self.spec
        fields = [f.name for f in dataclasses.fields(StreetGraphParams)]
        unknown = set(values) - set(fields)
        if unknown:
            raise ValueError(f"unknown street-graph parameter(s) {sorted(unknown)}; valid: {fields}")
        for name in ("xy", "neighbours", "mask", "start", "goal"):
            if values.get(name) is None:
                raise ValueError(f"{name}: required")
        xy, neighbours, mask = validate_graph(values["xy"], values["neighbours"], values["mask"],
                                              num_nodes=spec.num_nodes, max_degree=spec.max_degree)
        n = spec.num_nodes
        out = {"xy": xy, "neighbours": neighbours, "mask": mask}
        out["start"] = _node_index("start", values["start"], n)
        out["goal"] = _node_index("goal", values["goal"], n)
        if out["goal"] == out["start"]:
            raise ValueError(f"goal: must differ from start, both are node {int(out['start'])}")
        next_goals = values.get("next_goals")
        next_goals = np.zeros((0,), np.int64) if next_goals is None else np.asarray(next_goals)
        if next_goals.ndim != 1:
            raise ValueError(f"next_goals: must be a 1-D list of nodes, got shape {next_goals.shape}")
        out["next_goals"] = np.array([_node_index(f"next_goals[{i}]", g, n) for i, g in enumerate(next_goals)],
                                     np.int32).reshape(-1)
        for i, g in enumerate(out["next_goals"]):
            if g == out["start"]:
                raise ValueError(f"next_goals[{i}]: must differ from start, both are node {int(g)}")
        period = values.get("goal_period", 0)
        if (isinstance(period, bool) or not float(np.asarray(period)).is_integer()
                or int(np.asarray(period)) < 0):
            raise ValueError(f"goal_period: must be an integer >= 0 (episodes per goal), got {period!r}")
        period = int(np.asarray(period))
        if len(out["next_goals"]) and period < 1:
            raise ValueError(f"goal_period: must be >= 1 when next_goals is given, got {period}")
        out["goal_period"] = np.int32(period)
        defaults = StreetGraphParams(xy=None, neighbours=None, mask=None, start=None, goal=None)
        for name in ("reward_nearer", "reward_farther", "reward_equal", "reward_goal"):
            out[name] = _finite_float(name, values.get(name, getattr(defaults, name)))
        error = _finite_float("heading_error", values.get("heading_error", defaults.heading_error))
        if not 0.0 <= error < 180.0:
            raise ValueError(f"heading_error: must be in [0, 180) degrees, got {float(error)}")
        out["heading_error"] = error
        return StreetGraphParams(**{k: jnp.asarray(v) for k, v in out.items()})

    def validate_params(self, params: StreetGraphParams) -> None:
        """Re-check concrete, unbatched params (e.g. after ``params.replace``);
        batched or traced params are left alone."""
        leaves = jax.tree.leaves(params)
        if any(isinstance(x, jax.core.Tracer) for x in leaves) or np.ndim(params.start) != 0:
            return
        self.make_params(**{f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)})

    # ------------------------------------------------------------- dynamics
    def choose_street(self, params: StreetGraphParams, node, action, heading_offset=0.0) -> jax.Array:
        """int32 neighbour slot the robot takes from ``node`` with heading ``action``
        (turned by ``heading_offset`` degrees: the heading error of this move)."""
        heading = action.astype(jnp.float32) * (360.0 / self.spec.n_headings) + heading_offset
        return closest_street(params, node, heading)

    @property
    def masks_actions(self) -> bool:
        """Whether the policy chooses among :meth:`allowed_actions` only (``heading_rule``
        ``"existing_streets"``); the trainer and the greedy evaluations read it."""
        return self.spec.heading_rule == "existing_streets"

    def street_headings(self, params: StreetGraphParams, node) -> jax.Array:
        """int32 ``[D]``: the heading action nearest to each street's direction from ``node``
        (``round(angle / step) mod n_headings``, halves to even as ``jnp.round``; padding
        slots included, :meth:`allowed_actions` masks them). The closest street to such a
        heading is one whose direction rounds to it, so each allowed heading takes a street
        that owns it."""
        xy = jnp.asarray(params.xy, jnp.float32)
        other = xy[params.neighbours[node]]
        angle = jnp.degrees(jnp.arctan2(other[:, 1] - xy[node, 1], other[:, 0] - xy[node, 0]))
        step = 360.0 / self.spec.n_headings
        return jnp.mod(jnp.round(angle / step), self.spec.n_headings).astype(jnp.int32)

    def allowed_actions(self, state: StreetGraphState, params: StreetGraphParams) -> jax.Array:
        """bool ``[n_headings]``: the headings the policy may choose at ``state.node``:
        every one under ``"nearest_street"``; under ``"existing_streets"`` those nearest
        to a street's direction (at least one: every node has a street)."""
        if not self.masks_actions:
            return jnp.ones((self.spec.n_headings,), bool)
        headings = self.street_headings(params, state.node)
        real = params.mask[state.node]
        actions = jnp.arange(self.spec.n_headings)
        return jnp.any((headings[None, :] == actions[:, None]) & real[None, :], axis=1)

    def observation(self, params: StreetGraphParams, state: StreetGraphState) -> jax.Array:
        """int32 state index of ``state`` (see the class docstring)."""
        if self.spec.view == "node":
            return state.node.astype(jnp.int32)
        xy = jnp.asarray(params.xy, jnp.float32)
        dx = xy[state.goal, 0] - xy[state.node, 0]
        dy = xy[state.goal, 1] - xy[state.node, 1]
        quadrant = jnp.where(dy >= 0, jnp.where(dx >= 0, 0, 1), jnp.where(dx < 0, 2, 3))
        return (2 * quadrant + state.nearer.astype(jnp.int32)).astype(jnp.int32)

    def _fresh(self, params, episode) -> StreetGraphState:
        return StreetGraphState(node=jnp.asarray(params.start, jnp.int32), nearer=jnp.bool_(False),
                                goal=goal_of_episode(params, episode), episode=jnp.asarray(episode, jnp.int32))

    def _move(self, key, state: StreetGraphState, action, params):
        slot = self.choose_street(params, state.node, action, heading_noise(key, params.heading_error))
        node = params.neighbours[state.node, slot].astype(jnp.int32)
        xy = jnp.asarray(params.xy, jnp.float32)
        goal_xy = xy[state.goal]
        d_old = jnp.linalg.norm(xy[state.node] - goal_xy)
        d_new = jnp.linalg.norm(xy[node] - goal_xy)
        success = node == state.goal
        reward = jnp.where(d_new < d_old, params.reward_nearer,
                           jnp.where(d_new > d_old, params.reward_farther, params.reward_equal))
        reward = (reward + jnp.where(success, params.reward_goal, 0.0)).astype(jnp.float32)
        new_state = StreetGraphState(node=node, nearer=d_new < d_old, goal=state.goal, episode=state.episode)
        return new_state, reward, success

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array, params: StreetGraphParams):
        """Start episode 0 at ``params.start`` (``key`` unused).

        Returns:
          ``(obs, state)``: int32 observation and :class:`StreetGraphState`.
        """
        state = self._fresh(params, 0)
        return ResetOutput(self.observation(params, state), state)

    def step(self, key: jax.Array, state: StreetGraphState, action: jax.Array, params: StreetGraphParams):
        """Take heading ``action`` (int32 in ``[0, n_headings)``) to the next intersection
        (``key``: the heading error, when ``params.heading_error > 0``).

        Returns:
          ``(obs, state, reward, terminated, truncated, info)`` with int32 obs,
          float32 reward, bool flags and :class:`jaxqnav.envs.grid.StepInfo`.
        """
        new_state, reward, success = self._move(key, state, action, params)
        info = StepInfo(collision=jnp.bool_(False), success=success)
        return StepOutput(self.observation(params, new_state), new_state, reward, success, jnp.bool_(False), info)

    def step_autoreset(self, key, reset_key, state: StreetGraphState, action, params: StreetGraphParams,
                       truncate):
        """``step``, then the start of the next episode (next goal of the
        schedule) if the episode ended (``terminated | truncate``).

        Returns:
          ``(obs, next_obs, next_state, reward, terminated, info)`` as the trainer expects.
        """
        moved, reward, success = self._move(key, state, action, params)
        obs = self.observation(params, moved)
        done = success | truncate
        fresh = self._fresh(params, state.episode + 1)
        next_state = jax.tree.map(lambda a, b: jnp.where(done, a, b), fresh, moved)
        info = StepInfo(collision=jnp.bool_(False), success=success)
        return AutoResetOutput(obs, self.observation(params, next_state), next_state, reward, success, info)


# --------------------------------------------------------------------- graphs
def _node_index(name, value, n) -> np.int32:
    arr = np.asarray(value)
    if arr.ndim != 0 or not np.issubdtype(arr.dtype, np.integer) and not (
            np.issubdtype(arr.dtype, np.floating) and float(arr).is_integer()):
        raise ValueError(f"{name}: must be a node index (an integer in [0, {n - 1}]), got {value!r}")
    i = int(arr)
    if not 0 <= i < n:
        raise ValueError(f"{name}: {i} is not a node (allowed range [0, {n - 1}])")
    return np.int32(i)


def validate_graph(xy, neighbours, mask, *, num_nodes: int | None = None, max_degree: int | None = None):
    """Check a padded street graph; return it as NumPy arrays padded to ``max_degree``.

    Args:
      xy: ``[N, 2]`` finite coordinates.
      neighbours: int ``[N, D']`` neighbour table; mask: bool ``[N, D']``.
      num_nodes: expected N (default: from ``xy``).
      max_degree: the padding D (default ``D'``); ``D' > D`` columns are
        accepted only if the extra slots are all masked out.

    Returns:
      ``(xy float32 [N, 2], neighbours int32 [N, D], mask bool [N, D])``,
      padding slots pointing at the node itself.

    Raises:
      ValueError: naming the field and value for a bad shape, a neighbour
        index out of range, a self-loop or duplicate street, a node with no
        streets, a degree above the padding D, a one-way (non-symmetric)
        street, two ends of a street at the same point, or a disconnected graph.
    """
    xy = np.asarray(xy, np.float64)
    n = xy.shape[0] if num_nodes is None else num_nodes
    if xy.shape != (n, 2):
        raise ValueError(f"xy: expected shape ({n}, 2) (num_nodes={n}), got {xy.shape}")
    if not np.isfinite(xy).all():
        raise ValueError("xy: coordinates must be finite")
    nb = np.asarray(neighbours)
    mask = np.asarray(mask)
    if nb.ndim != 2 or nb.shape[0] != n:
        raise ValueError(f"neighbours: expected shape ({n}, D), got {nb.shape}")
    if mask.shape != nb.shape:
        raise ValueError(f"mask: shape {mask.shape} must equal the shape of neighbours {nb.shape}")
    if mask.dtype != bool:
        if not np.isin(mask, (0, 1)).all():
            raise ValueError("mask: entries must be booleans (or 0/1)")
        mask = mask.astype(bool)
    if not np.issubdtype(nb.dtype, np.integer):
        if not (np.isfinite(nb).all() and (nb == np.round(nb)).all()):
            raise ValueError("neighbours: entries must be integer node indices")
        nb = nb.astype(np.int64)
    d = nb.shape[1] if max_degree is None else max_degree
    degree = mask.sum(axis=1)
    if degree.max() > d:
        i = int(np.argmax(degree))
        raise ValueError(f"mask: node {i} has degree {int(degree[i])}, above the padding max_degree D={d}")
    empty = np.flatnonzero(degree == 0)
    if len(empty):
        raise ValueError(f"mask: node {int(empty[0])} has no streets (degree 0); every intersection needs >= 1")
    adj = [set() for _ in range(n)]
    for i in range(n):
        for j in nb[i][mask[i]].tolist():
            if not 0 <= j < n:
                raise ValueError(f"neighbours: node {i} lists {j}, not a node (allowed range [0, {n - 1}])")
            if j == i:
                raise ValueError(f"neighbours: node {i} lists itself (self-loop)")
            if j in adj[i]:
                raise ValueError(f"neighbours: node {i} lists node {j} twice")
            if np.allclose(xy[i], xy[j], rtol=0, atol=1e-9):
                raise ValueError(f"xy: nodes {i} and {j} of a street are at the same point {tuple(xy[i])}")
            adj[i].add(j)
    for i in range(n):
        for j in adj[i]:
            if i not in adj[j]:
                raise ValueError(f"neighbours: street {i}->{j} has no reverse {j}->{i} "
                                 "(streets are two-way: the graph must be symmetric)")
    seen = _reachable(adj, 0)
    if len(seen) < n:
        missing = min(set(range(n)) - seen)
        raise ValueError(f"neighbours: the graph is disconnected (node {missing} is unreachable from node 0; "
                         f"{n - len(seen)} of {n} nodes)")
    out_nb = np.repeat(np.arange(n, dtype=np.int32)[:, None], d, axis=1)
    out_mask = np.zeros((n, d), bool)
    for i in range(n):
        row = nb[i][mask[i]]
        out_nb[i, :len(row)] = row
        out_mask[i, :len(row)] = True
    return xy.astype(np.float32), out_nb, out_mask


def _reachable(adj, source) -> set:
    seen, queue = {source}, deque([source])
    while queue:
        u = queue.popleft()
        for v in adj[u]:
            if v not in seen:
                seen.add(v)
                queue.append(v)
    return seen


def graph_from_edges(xy, edges, max_degree: int):
    """Padded arrays of the undirected graph with ``edges`` (pairs of nodes).

    Each node's streets are ordered by direction, counter-clockwise from 0
    degrees (the tie-breaking order of :meth:`StreetGraph.choose_street`).

    Returns:
      ``(xy float32 [N, 2], neighbours int32 [N, D], mask bool [N, D])``.

    Raises:
      ValueError: ``max_degree`` if a node has more than ``max_degree`` streets,
        and the checks of :func:`validate_graph`.
    """
    xy = np.asarray(xy, np.float64)
    n = xy.shape[0]
    adj = [set() for _ in range(n)]
    for a, b in edges:
        adj[int(a)].add(int(b))
        adj[int(b)].add(int(a))
    worst = max(range(n), key=lambda i: len(adj[i]))
    if len(adj[worst]) > max_degree:
        raise ValueError(f"max_degree: node {worst} has degree {len(adj[worst])}, above the padding D={max_degree}")
    nb = np.repeat(np.arange(n)[:, None], max_degree, axis=1)
    mask = np.zeros((n, max_degree), bool)
    for i in range(n):
        order = sorted(adj[i], key=lambda j: math.atan2(xy[j, 1] - xy[i, 1], xy[j, 0] - xy[i, 0]) % (2 * math.pi))
        nb[i, :len(order)] = order
        mask[i, :len(order)] = True
    return validate_graph(xy, nb, mask, max_degree=max_degree)


def random_street_graph(seed, rows: int = 5, cols: int = 10, *, jitter: float = 0.2, diagonal: float = 0.3,
                        removal: float = 0.25, max_degree: int = 8):
    """An irregular street graph: a perturbed lattice with random diagonals and
    random street removals that keep it connected.

    Node ``r * cols + c`` sits at ``(c, r)`` plus a uniform offset in
    ``[-jitter, jitter]^2``. Streets: the lattice's horizontal and vertical
    streets, plus in each lattice cell with probability ``diagonal`` one of
    its two diagonals (at most one per cell, so streets never cross for
    ``jitter < 0.25``). Then streets are visited in random order and each is
    removed with probability ``removal`` unless that would disconnect the
    graph. The result is deterministic in ``seed``.

    Args:
      seed: an int (NumPy ``default_rng`` seed) or a JAX key.
      rows, cols: lattice size (N = rows * cols nodes).
      jitter, diagonal, removal: see above.
      max_degree: the padding D (a node has at most 8 streets here).

    Returns:
      ``(xy float32 [N, 2], neighbours int32 [N, D], mask bool [N, D])``,
      each node's streets ordered by direction.
    """
    if hasattr(seed, "dtype") and jnp.issubdtype(seed.dtype, jax.dtypes.prng_key):
        seed = int(np.asarray(jax.random.key_data(seed)).ravel().astype(np.uint64).sum())
    for name, value, low in (("rows", rows, 1), ("cols", cols, 1)):
        if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < low:
            raise ValueError(f"{name}: must be an integer >= {low}, got {value!r}")
    if rows * cols < 2:
        raise ValueError(f"rows*cols: need at least 2 nodes, got {rows * cols}")
    if not 0 <= jitter < 0.25:
        raise ValueError(f"jitter: must be in [0, 0.25) (keeps streets from crossing), got {jitter}")
    for name, value in (("diagonal", diagonal), ("removal", removal)):
        if not 0 <= value <= 1:
            raise ValueError(f"{name}: must be in [0, 1], got {value}")
    rng = np.random.default_rng(seed)
    r, c = np.divmod(np.arange(rows * cols), cols)
    xy = np.stack([c, r], axis=1).astype(np.float64) + rng.uniform(-jitter, jitter, (rows * cols, 2))
    node = lambda rr, cc: rr * cols + cc
    edges = [(node(i, j), node(i, j + 1)) for i in range(rows) for j in range(cols - 1)]
    edges += [(node(i, j), node(i + 1, j)) for i in range(rows - 1) for j in range(cols)]
    for i in range(rows - 1):
        for j in range(cols - 1):
            if rng.uniform() < diagonal:
                if rng.uniform() < 0.5:
                    edges.append((node(i, j), node(i + 1, j + 1)))
                else:
                    edges.append((node(i, j + 1), node(i + 1, j)))
    order = rng.permutation(len(edges))
    coins = rng.uniform(size=len(edges))
    kept = set(edges)
    n = rows * cols
    for k in order:
        if coins[k] >= removal:
            continue
        trial = kept - {edges[k]}
        adj = [set() for _ in range(n)]
        for a, b in trial:
            adj[a].add(b)
            adj[b].add(a)
        if len(_reachable(adj, 0)) == n:
            kept = trial
    return graph_from_edges(xy, sorted(kept), max_degree)


# The registered map `StreetGraph-Irregular`: 50 intersections (seed 004's
# Table 3 numbers its intersections 1..50) on a 5 x 10 perturbed lattice (the
# paper's map is shown only as a photograph: chosen here [004.1]).
IRREGULAR_MAP = {"seed": 4, "rows": 5, "cols": 10, "jitter": 0.2, "diagonal": 0.3, "removal": 0.25,
                 "max_degree": 8}
