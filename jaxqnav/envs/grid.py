"""Grid worlds with static, teleporting or wandering obstacles (seeds 002 and 003).

One family, :class:`GridWorld`, in the gymnax shape: the environment object
holds the static :class:`GridSpec` (anything that sets a shape or a Python
branch), :class:`GridParams` holds everything a user may sweep (as arrays, so
``vmap`` over any field needs no code change) and :class:`GridState` is what
changes during an episode.

Cells are numbered row-major, ``cell = row * width + col``, with row 0 at the
top. All functions are pure and jittable; keys may be any JAX key (the
trainer passes cheap :data:`jaxqnav.rng.HASH32` keys).
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

from .._select import pick, tree_where
from .._pytree import pytree_dataclass
from .. import rng
from .._fusion import materialize
from . import maps
from .contract import AutoResetOutput, ResetOutput, StepInfo, StepOutput
from .maps import parse_ascii_map

__all__ = [
    "ACTIONS_4",
    "ACTIONS_8",
    "MOTIONS",
    "OBSERVATIONS",
    "OBSTACLE_SAMPLINGS",
    "WANDER_RULES",
    "DIAGONAL_RULES",
    "GridSpec",
    "GridParams",
    "GridState",
    "GridWorld",
    "blocked_probability",
    "diagonal_step_reward",
]

# Actions: name -> (d_row, d_col). Order is the action index.
ACTIONS_4 = (("up", (-1, 0)), ("down", (1, 0)), ("left", (0, -1)), ("right", (0, 1)))
ACTIONS_8 = ACTIONS_4 + (
    ("up_left", (-1, -1)),
    ("up_right", (-1, 1)),
    ("down_left", (1, -1)),
    ("down_right", (1, 1)),
)
MOTIONS = ("static", "teleport", "wander")
OBSERVATIONS = ("cell", "cell+neighbours")
OBSTACLE_SAMPLINGS = ("full", "marginal")
WANDER_RULES = ("minigrid", "von_neumann")

# What a diagonal move needs free: its target only ("corner_cutting", it may
# slip between two obstacles that touch at a corner or graze a wall's corner),
# or also both orthogonal cells it passes ("no_corner_cutting").
DIAGONAL_RULES = ("corner_cutting", "no_corner_cutting")

# Neighbour order of the "cell+neighbours" observation bits: up, down, left, right.
_NEIGHBOURS = tuple(delta for _, delta in ACTIONS_4)
# The cells of the 3x3 box around a cell, the cell itself excluded (MiniGrid's
# obstacle move), row-major.
# Wander moves of at most this many obstacles are unrolled in the program;
# more run in a loop over the obstacles (same words, same result).
WANDER_UNROLL_MAX = 12
# Likewise for the K distinct cells of a layout (Floyd's algorithm).
DISTINCT_UNROLL_MAX = 24
# Above this many independently drawn obstacles the layout test runs over the
# K words as an array axis instead of K unrolled expressions (same words, same
# result). Measured (B = 2,048, 2 cores): the unrolled test is faster up to a
# few hundred obstacles (K = 80: 15.3 vs 9.5 M agent-steps/s; K = 200: 7.4 vs
# 5.3) and far slower at K = 500 (0.5 vs 2.1 M/s, and 65 s to compile instead of 8).
LAYOUT_UNROLL_MAX = 256
_BOX_NEIGHBOURS = tuple((dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0))


def blocked_probability(height: int, width: int, n_obstacles: int, overlap: bool = False, cells: int = 1) -> float:
    """P(at least one of ``cells`` given distinct non-goal cells other than the
    robot's holds a teleport obstacle).

    A layout puts its K obstacles among the ``n = H*W - 2`` cells other than
    the robot's and the goal. ``overlap=False`` (``GridSpec.obstacle_overlap``,
    the default): K distinct cells, a uniformly random subset, so ``m``
    given cells are all missed with probability ``C(n-m, K) / C(n, K)`` (for
    ``m = 1``: blocked with probability ``K / n``). ``overlap=True``: each
    obstacle drawn independently and uniformly (two may share a cell), so
    they are all missed with probability ``(1 - m/n)**K``. ``m = cells`` is 1
    for a move's target, up to 3 for a diagonal move under
    ``diagonal_rule="no_corner_cutting"`` (its target and the two orthogonal
    cells it passes).
    """
    n = height * width - 2
    m = int(cells)
    if m <= 0:
        return 0.0
    if overlap:
        return 1.0 - (1.0 - m / n) ** n_obstacles
    missed = 1.0
    for i in range(m):  # C(n-m, K) / C(n, K) = prod_i (n-K-i) / (n-i)
        missed *= max(n - n_obstacles - i, 0) / (n - i)
    return 1.0 - missed


@dataclasses.dataclass(frozen=True)
class GridSpec:
    """Static, shape-setting configuration of a grid world (changing it recompiles).

    Attributes:
      height, width: grid size in cells (each >= 2).
      n_obstacles: number of moving obstacles K (``teleport``/``wander``); must
        be 0 for ``static`` (static obstacles come from ``GridParams.obstacle_map``).
      connectivity: 4 (up, down, left, right) or 8 (plus the diagonals, seed 002).
      motion: ``"static"`` (fixed map, seed 002), ``"teleport"`` (seed 003: all
        obstacles re-drawn after every step) or ``"wander"`` (each obstacle steps
        to a random free neighbour cell, see ``wander_rule``).
      observation: ``"cell"`` (the robot's cell index) or ``"cell+neighbours"``
        (cell x occupancy of the 4 neighbour cells, 16x the states).
      obstacle_sampling: ``"full"`` (every obstacle drawn) or ``"marginal"``
        (``teleport`` only: draw just "is the target cell blocked", which is
        Bernoulli with the exact probability :func:`blocked_probability`; see
        ``GridWorld`` for when the two are identical in distribution).
      walls: moving-obstacle modes only: also keep the fixed walls of
        ``GridParams.obstacle_map`` (a user's floor plan with moving
        obstacles; ``jq.make("Grid", map=...)`` sets it). ``static`` always
        uses its map. Off by default so that the moving-obstacle worlds
        without walls pay nothing for the test.
      obstacle_overlap: ``False`` (default): the K obstacles of a layout are K
        distinct cells, a uniformly random subset of the ``H*W - 2`` cells
        other than the robot's and the goal (seed 003's "20 obstacles" occupy
        20 cells). ``True``: each obstacle is drawn independently and
        uniformly among those cells, so two may share one (K = 20 on a 10x10
        grid covers 18.2 cells on average). Teleport layouts only; ``wander``
        obstacles never share a cell (it must be False there).
      wander_rule: how ``wander`` obstacles move (unused otherwise).
        ``"minigrid"`` (default): MiniGrid's ``DynamicObstaclesEnv.step``: the
        collision is judged on the obstacles before they move, then every
        obstacle moves (in index order) to a uniformly chosen free cell of the
        3x3 box around it, then the robot moves. ``"von_neumann"``: the robot
        moves first, then each obstacle steps to a free 4-neighbour. See
        ``GridWorld`` ("Dynamics") for both in full.
      diagonal_rule: ``"corner_cutting"`` (a diagonal move needs only its
        target free) or ``"no_corner_cutting"`` (also both orthogonal cells
        it passes, e.g. up-right needs the cells up and right free); needs
        ``connectivity=8`` and full obstacle sampling.
    """

    height: int = 10
    width: int = 10
    n_obstacles: int = 20
    connectivity: int = 4
    motion: str = "teleport"
    observation: str = "cell"
    obstacle_sampling: str = "full"
    walls: bool = False
    obstacle_overlap: bool = False
    wander_rule: str = "minigrid"
    diagonal_rule: str = "corner_cutting"

    def __post_init__(self):
        for name in ("height", "width"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 2:
                raise ValueError(f"{name}: must be an integer >= 2, got {value!r}")
        if self.height * self.width > 65535:
            raise ValueError(
                f"height*width: at most 65535 cells are supported, got {self.height * self.width}"
            )
        if self.connectivity not in (4, 8):
            raise ValueError(f"connectivity: must be 4 or 8, got {self.connectivity!r}")
        if self.motion not in MOTIONS:
            raise ValueError(f"motion: must be one of {MOTIONS}, got {self.motion!r}")
        if self.observation not in OBSERVATIONS:
            raise ValueError(f"observation: must be one of {OBSERVATIONS}, got {self.observation!r}")
        if self.obstacle_sampling not in OBSTACLE_SAMPLINGS:
            raise ValueError(
                f"obstacle_sampling: must be one of {OBSTACLE_SAMPLINGS}, got {self.obstacle_sampling!r}"
            )
        if not isinstance(self.walls, (bool, np.bool_)):
            raise ValueError(f"walls: must be True or False, got {self.walls!r}")
        if not isinstance(self.obstacle_overlap, (bool, np.bool_)):
            raise ValueError(f"obstacle_overlap: must be True or False, got {self.obstacle_overlap!r}")
        if self.wander_rule not in WANDER_RULES:
            raise ValueError(f"wander_rule: must be one of {WANDER_RULES}, got {self.wander_rule!r}")
        if self.motion == "wander" and self.obstacle_overlap:
            raise ValueError("obstacle_overlap: wander obstacles never share a cell; must be False for "
                             "motion='wander'")
        if self.diagonal_rule not in DIAGONAL_RULES:
            raise ValueError(f"diagonal_rule: must be one of {DIAGONAL_RULES}, got {self.diagonal_rule!r}")
        if self.diagonal_rule == "no_corner_cutting" and self.connectivity != 8:
            raise ValueError(f"diagonal_rule: 'no_corner_cutting' needs connectivity=8 (there are no "
                             f"diagonal moves), got connectivity={self.connectivity}")
        if self.diagonal_rule == "no_corner_cutting" and self.obstacle_sampling == "marginal":
            raise ValueError("diagonal_rule: 'no_corner_cutting' needs obstacle_sampling='full' (the "
                             "marginal sampler draws the target cell only)")
        k = self.n_obstacles
        if not isinstance(k, (int, np.integer)) or isinstance(k, bool) or k < 0:
            raise ValueError(f"n_obstacles: must be an integer >= 0, got {k!r}")
        free = self.height * self.width - 2
        if not self.obstacle_overlap and k > free:
            raise ValueError(
                f"obstacle_overlap: False places {k} obstacles on distinct cells, but only {free} cells "
                f"(height*width - 2) are neither the robot's nor the goal (n_obstacles={k})"
            )
        if self.motion == "static" and k != 0:
            raise ValueError(
                f"n_obstacles: must be 0 for motion='static' (the layout comes from "
                f"obstacle_map), got {k}"
            )
        if k >= free:
            raise ValueError(
                f"n_obstacles: must be below the {free} cells other than the robot's and "
                f"the goal, got {k}"
            )
        if self.obstacle_sampling == "marginal" and self.motion != "teleport":
            raise ValueError(
                f"obstacle_sampling: 'marginal' applies to motion='teleport' only, got "
                f"motion={self.motion!r}"
            )
        if self.obstacle_sampling == "marginal" and self.observation != "cell":
            raise ValueError(
                "obstacle_sampling: 'marginal' needs observation='cell' (an agent that "
                "sees its neighbours sees more than the target cell)"
            )

    @property
    def num_cells(self) -> int:
        return self.height * self.width


@pytree_dataclass
class GridParams:
    """Traced parameters of a grid world; every field may carry leading batch axes.

    The reward defaults (goal +1, collision -0.1, step -0.01) are chosen here [003.6]:
    seed 003 gives their signs ("a positive reward ... a negative reward each
    time the robot collides ... a smaller reward for each step"), not values.

    Attributes:
      start: int32 ``[2]`` start cell ``(row, col)``.
      goal: int32 ``[2]`` goal cell ``(row, col)``; reaching it ends the episode.
      obstacle_map: bool ``[height, width]``, the fixed obstacles (walls) of
        ``motion='static'``, and of the moving-obstacle modes when
        ``GridSpec.walls`` (all False otherwise). Teleport obstacles are drawn
        as without walls (among all cells but the robot's and the goal), so
        one may land on a wall, where it blocks nothing new; wandering
        obstacles start and move on free cells only.
      reward_goal: bonus added to the move's reward on the step that reaches
        the goal.
      reward_collision: reward for a move into an obstacle or off the grid
        (instead of the move's reward; the robot stays; in ``wander`` mode the
        episode ends, as in MiniGrid).
      reward_step: reward of an orthogonal move.
      reward_diagonal_step: reward of a diagonal move (8-connected). NaN
        (the default) means ``sqrt(2) * reward_step``, derived where it is
        used (:func:`diagonal_step_reward`), so it follows a changed or swept
        ``reward_step``; with ``gamma = 1`` it makes the return of a path
        ``reward_goal + reward_step * (its Euclidean length)``, so
        return-maximising paths are the shortest ones.
      move_probability: ``teleport``: probability that the whole layout is
        re-drawn after a step (1 = seed 003, 0 = one random layout per episode);
        ``wander``: probability that each obstacle tries to move on a step
        (1 = MiniGrid).
        Unused by ``static``.
      obstacle_start: int32 ``[K, 2]``, ``wander``: the ``(row, col)`` where
        each obstacle starts every episode (the ``o`` cells of a text map);
        all ``-1`` (the default) draws them at random on free cells. ``[0, 2]``
        for the other modes.
    """

    start: Any
    goal: Any
    obstacle_map: Any
    reward_goal: Any = 1.0
    reward_collision: Any = -0.1
    reward_step: Any = -0.01
    reward_diagonal_step: Any = math.nan
    move_probability: Any = 1.0
    obstacle_start: Any = None


@pytree_dataclass
class GridState:
    """What changes during an episode.

    Attributes:
      cell: int32 robot cell index.
      layout_key: ``teleport``: ``(k0, k1)``, the two uint32 words of the
        ``hash32`` key the current obstacle layout is drawn from (the layout is
        a pure function of this key, ``layout_anchor`` and the goal; it is
        decoded only where it is looked at, see :meth:`GridWorld.obstacle_cells`).
        Unused otherwise.
      layout_anchor: int32, the robot's cell when the layout was drawn (the
        layout avoids it).
      obstacles: int32 ``[K]`` obstacle cells of ``wander`` mode (``[0]`` otherwise).
      blocked: int32 bitmask, bit ``a`` set when action ``a`` would collide now
        (a function of the fields above, kept so that a step tests one bit).
    """

    cell: Any
    layout_key: Any
    layout_anchor: Any
    obstacles: Any
    blocked: Any


def diagonal_step_reward(params: GridParams) -> jax.Array:
    """The reward of a diagonal move: ``params.reward_diagonal_step``, or
    ``sqrt(2) * params.reward_step`` where it is NaN (the default, so the
    diagonal cost follows a changed or swept ``reward_step``)."""
    diagonal = jnp.asarray(params.reward_diagonal_step, jnp.float32)
    return jnp.where(jnp.isnan(diagonal), jnp.float32(math.sqrt(2.0)) * params.reward_step, diagonal)


@dataclasses.dataclass(frozen=True)
class GridWorld:
    """A robot on an ``height x width`` grid moving to a goal among obstacles.

    Observation:
      ``"cell"``: int32 robot cell in ``[0, H*W)``. ``"cell+neighbours"``:
      ``cell * 16 + bits`` where bit ``i`` (up, down, left, right = 1, 2, 4, 8)
      is set when that neighbour is off the grid or holds an obstacle
      (the goal is never occupied); ``num_states = 16 * H * W``.

    Actions (``num_actions`` = connectivity): 0 up, 1 down, 2 left, 3 right,
      and with 8-connectivity 4 up-left, 5 up-right, 6 down-left, 7 down-right.
      A diagonal move needs its target cell free, and with
      ``diagonal_rule="no_corner_cutting"`` also the two orthogonal cells it
      passes (up-right: the cells up and right).

    Dynamics of one step, in order (``static``, ``teleport``, and ``wander``
    with ``wander_rule="von_neumann"``):
      1. The target cell is the robot's cell moved by the action.
      2. A target off the grid or holding an obstacle (or, without corner
         cutting, a diagonal past an obstacle) is a *collision*: the robot
         stays and gets ``reward_collision``. Obstacles never sit on the goal.
      3. Otherwise the robot moves and gets ``reward_step`` (orthogonal) or
         ``reward_diagonal_step`` (diagonal), plus ``reward_goal`` if it
         reached the goal, which terminates the episode.
      4. The obstacles move for the next step:
         ``static``: never. ``teleport`` (seed 003): with probability
         ``move_probability`` the whole layout is re-drawn among the
         ``H*W - 2`` cells other than the robot's (new) cell and the goal: K
         distinct cells, a uniformly random subset (``obstacle_overlap=False``),
         or K independent uniform draws that may share a cell
         (``obstacle_overlap=True``); a given such cell is then blocked with
         probability :func:`blocked_probability`. (Seed 003 says only that the
         new locations are "completely randomized"; that a layout avoids the
         robot's cell and the goal is chosen here [003.7].)
         ``wander`` / ``"von_neumann"``: obstacles move one at a time in index
         order; with probability ``move_probability`` each steps to a uniformly
         chosen 4-neighbour that is on the grid and not the robot's (new) cell,
         the goal or another obstacle, and stays where no such neighbour exists.
         A ``wander`` collision also terminates the episode.

    ``wander`` with ``wander_rule="minigrid"`` (the default; ``WanderGrid-10x10``)
    follows the order of MiniGrid's ``DynamicObstaclesEnv.step``
    (``minigrid/envs/dynamicobstacles.py``, Farama-Foundation/Minigrid, with
    ``MiniGridEnv.place_obj`` and ``MiniGridEnv.step`` in
    ``minigrid/minigrid_env.py``):
      1. The target cell is the robot's cell moved by the action; the step is a
         *collision* when the target is off the grid (MiniGrid: a wall) or holds
         an obstacle *before the obstacles move* (MiniGrid's ``not_clear``, read
         from the cell in front of the agent before its obstacle loop).
      2. Every obstacle, in index order, moves with probability
         ``move_probability`` (1 = MiniGrid) to a uniformly chosen cell of the
         3x3 box around it (diagonals included) that is on the grid, not another
         obstacle (those already moved at their new cells), not the goal and not
         the robot's current cell; it stays where no such cell exists.
      3. The robot moves to the target if it is on the grid and holds no
         obstacle *now* (MiniGrid's ``forward``: it may step into a cell an
         obstacle just left, and is stopped, without a collision, by one that
         just arrived). It gets ``reward_collision`` on a collision, else the
         step reward plus ``reward_goal`` on reaching the goal; a collision or
         the goal terminates the episode.
      What differs from MiniGrid: the actions are absolute moves (up, down,
      left, right, with 8-connectivity the diagonals) instead of turn left /
      turn right / forward, so the "cell in front" is the action's target; the
      observation is the robot's cell (and its 4 neighbours' occupancy), not a
      7x7 egocentric view; the rewards are ``reward_step`` per step,
      ``reward_collision`` and ``reward_goal`` instead of 0, -1 and
      ``1 - 0.9 * step_count / max_steps``; the grid has no wall ring (its
      edge is the wall); MiniGrid finds the obstacle's new cell by rejection
      sampling and gives up after 101 tries, so an obstacle with f free cells
      in its box also stays with probability ``(1 - f/9)**101`` (at most
      6.8e-6), where jaxqnav's always moves; obstacles start on K distinct
      uniform cells other than the start and the goal (as MiniGrid's
      ``place_obj``), and the start and goal are parameters (MiniGrid: (1, 1)
      and the corner opposite).
    With ``GridSpec.walls`` the walls of ``obstacle_map`` stay where they
    are in the moving modes too: a move into one is a collision (the robot
    stays), and wandering obstacles neither start nor step onto them.

    Termination vs truncation:
      ``terminated`` is True on reaching the goal (and on a ``wander``
      collision). The environment has no time limit of its own: the horizon T
      belongs to the caller (``HParams.max_steps`` in training, ``max_steps`` in
      evaluation), so ``truncated`` returned here is always False.

    Marginal sampling (``obstacle_sampling="marginal"``, teleport only):
      with ``move_probability = 1`` and the cell-only observation the agent can
      feel the layout only through "is my target cell blocked", which is
      Bernoulli(:func:`blocked_probability`) independently of the past; the
      marginal mode draws exactly that with one random word per step instead
      of K. It therefore requires ``move_probability = 1`` (a persisting
      layout would correlate successive attempts); :meth:`make_params` checks.

    Randomness per step: ``teleport`` uses words ``0..K-1`` of the step key as
    the new layout and word ``K`` as the re-draw coin; ``marginal`` one word;
    ``wander`` ``2K`` words (a move coin and a direction per obstacle). A
    distinct layout (``obstacle_overlap=False``) turns its K words into K
    distinct cells by R. Floyd's algorithm (no rejection).
    """

    spec: GridSpec = GridSpec()
    name: str = "GridWorld"

    # ----------------------------------------------------------------- sizes
    @property
    def num_actions(self) -> int:
        return self.spec.connectivity

    @property
    def num_states(self) -> int:
        per_cell = 16 if self.spec.observation == "cell+neighbours" else 1
        return self.spec.num_cells * per_cell

    @property
    def action_names(self) -> tuple[str, ...]:
        table = ACTIONS_8 if self.spec.connectivity == 8 else ACTIONS_4
        return tuple(name for name, _ in table)

    @property
    def action_deltas(self) -> np.ndarray:
        """int ``[num_actions, 2]`` (d_row, d_col) of each action."""
        table = ACTIONS_8 if self.spec.connectivity == 8 else ACTIONS_4
        return np.array([delta for _, delta in table], dtype=np.int32)

    @property
    def track_cells(self) -> int:
        """Number of cells a track memory covers (``HParams.track_memory``)."""
        return self.spec.num_cells

    def track_targets(self, state: GridState):
        """``(cell, targets)``: the robot's cell and, int32 ``[num_actions]``, the
        cell each move would reach (its own cell for a move off the grid), for
        ``HParams.track_memory``. Obstacles are not consulted: the track memory
        knows the geometry and remembers the moves that collided."""
        targets, off_grid = self._targets(state.cell)
        return state.cell, jnp.stack([jnp.where(off, state.cell, t) for t, off in zip(targets, off_grid)])

    # ------------------------------------------------------- the exact model
    def has_exact_model(self, params: GridParams) -> bool:
        """Whether the robot's cell is a Markov state a cell table acts on:
        a static map, or obstacles re-drawn after every step
        (``move_probability`` 1), with ``observation="cell"``."""
        if self.spec.observation != "cell":
            return False
        if self.spec.motion == "static":
            return True
        return self.spec.motion == "teleport" and float(np.min(np.asarray(params.move_probability))) == 1.0

    def exact_model(self, params: GridParams):
        """The :class:`jaxqnav.planning.CellModel` of these params (may be traced);
        ``ValueError`` for wandering obstacles or layouts that may persist."""
        from ..planning import grid_cell_model

        return grid_cell_model(self, params)

    def start_distribution(self, params: GridParams) -> jax.Array:
        """float32 ``[num_cells]``: one-hot on the start cell."""
        start = params.start[0] * self.spec.width + params.start[1]
        return (jnp.arange(self.spec.num_cells) == start).astype(jnp.float32)

    # ---------------------------------------------------------------- params
    def default_params(self, **overrides) -> GridParams:
        """Parameters with the start at the top-left and the goal at the bottom-right."""
        spec = self.spec
        values = dict(
            start=(0, 0),
            goal=(spec.height - 1, spec.width - 1),
            obstacle_map=np.zeros((spec.height, spec.width), dtype=bool),
        )
        values.update(overrides)
        return self.make_params(**values)

    def make_params(self, **values) -> GridParams:
        """Build validated :class:`GridParams` from Python values (the public boundary).

        Accepts ``obstacle_map`` as a bool array or an ASCII string. Raises
        ``ValueError`` naming the field for any out-of-range value.
        """
        spec = self.spec
        unknown = set(values) - {f.name for f in dataclasses.fields(GridParams)}
        if unknown:
            raise ValueError(
                f"unknown grid parameter(s) {sorted(unknown)}; valid: "
                f"{[f.name for f in dataclasses.fields(GridParams)]}"
            )
        omap = values.get("obstacle_map")
        if omap is None:
            omap = np.zeros((spec.height, spec.width), dtype=bool)
        if isinstance(omap, str):
            omap = parse_ascii_map(omap)
        omap = np.asarray(omap)
        if omap.shape != (spec.height, spec.width):
            raise ValueError(
                f"obstacle_map: shape {omap.shape} does not match the grid "
                f"({spec.height}, {spec.width})"
            )
        if omap.dtype != bool:
            if not np.isin(omap, (0, 1)).all():
                raise ValueError("obstacle_map: entries must be booleans (or 0/1)")
            omap = omap.astype(bool)
        if spec.motion != "static" and omap.any() and not spec.walls:
            raise ValueError(
                f"obstacle_map: fixed obstacles (walls) with motion={spec.motion!r} need GridSpec(walls=True) "
                f"(jq.make('Grid', map=...) sets it)"
            )
        out = {"obstacle_map": omap}
        for name in ("start", "goal"):
            if name not in values:
                raise ValueError(f"{name}: required (a (row, col) pair)")
            cell = np.asarray(values[name])
            if cell.shape != (2,) or not np.issubdtype(cell.dtype, np.integer):
                raise ValueError(f"{name}: must be a (row, col) pair of integers, got {values[name]!r}")
            r, c = (int(v) for v in cell)
            if not (0 <= r < spec.height and 0 <= c < spec.width):
                raise ValueError(
                    f"{name}: {(r, c)} is off the grid; rows 0..{spec.height - 1}, "
                    f"cols 0..{spec.width - 1}"
                )
            if omap[r, c]:
                raise ValueError(f"{name}: {(r, c)} is on a static obstacle")
            out[name] = np.array([r, c], dtype=np.int32)
        if tuple(int(v) for v in out["start"]) == tuple(int(v) for v in out["goal"]):
            raise ValueError(f"goal: must differ from start, both are {tuple(int(v) for v in out['start'])}")
        defaults = GridParams(start=None, goal=None, obstacle_map=None)
        for name in ("reward_goal", "reward_collision", "reward_step"):
            value = values.get(name, getattr(defaults, name))
            out[name] = _finite_float(name, value)
        diagonal = values.get("reward_diagonal_step")
        is_nan = diagonal is not None and np.ndim(diagonal) == 0 and _is_nan(diagonal)
        out["reward_diagonal_step"] = (np.float32(np.nan) if diagonal is None or is_nan
                                       else _finite_float("reward_diagonal_step", diagonal))
        p = _finite_float("move_probability", values.get("move_probability", defaults.move_probability))
        if not 0.0 <= p <= 1.0:
            raise ValueError(f"move_probability: must be in [0, 1], got {p}")
        out["move_probability"] = np.float32(p)
        if spec.obstacle_sampling == "marginal" and p != 1.0:
            raise ValueError(
                f"move_probability: obstacle_sampling='marginal' is exact only when the "
                f"layout is re-drawn every step (move_probability=1), got {p}"
            )
        if spec.motion == "wander" and spec.walls:
            eligible = int((~omap).sum()) - 2
            if spec.n_obstacles > eligible:
                raise ValueError(f"n_obstacles: {spec.n_obstacles} wandering obstacles do not fit on the "
                                 f"{eligible} free cells other than the start and the goal")
        out["obstacle_start"] = self._obstacle_start(values.get("obstacle_start"), omap, out)
        if spec.motion == "static" or omap.any():
            corner_cutting = spec.diagonal_rule == "corner_cutting"
            if not maps.reachable(omap, out["start"], out["goal"], spec.connectivity,
                                  corner_cutting=corner_cutting):
                raise ValueError(
                    f"goal: row {int(out['goal'][0])}, col {int(out['goal'][1])} is unreachable from "
                    f"start row {int(out['start'][0])}, col {int(out['start'][1])} through the map's free "
                    f"cells with {spec.connectivity}-connectivity"
                    + ("" if corner_cutting else " and no corner cutting")
                )
        return GridParams(**{k: jnp.asarray(v) for k, v in out.items()})

    def _obstacle_start(self, value, omap, out) -> np.ndarray:
        """Validated ``obstacle_start`` (``[K, 2]``; all -1 = random)."""
        spec = self.spec
        k = spec.n_obstacles if spec.motion == "wander" else 0
        if value is None or (isinstance(value, np.ndarray) and value.dtype == object and value.ndim == 0
                             and value.item() is None):  # unset (e.g. re-validated GridParams(...))
            return np.full((k, 2), -1, np.int32)
        arr = np.asarray(value)
        if arr.size == 0 and k == 0:
            return np.zeros((0, 2), np.int32)
        if spec.motion != "wander":
            raise ValueError(f"obstacle_start: initial obstacle cells apply to motion='wander' only, "
                             f"got motion={spec.motion!r}")
        if arr.shape != (k, 2) or not np.issubdtype(arr.dtype, np.integer):
            raise ValueError(f"obstacle_start: expected {k} (row, col) pairs of integers (n_obstacles={k}), "
                             f"got shape {arr.shape}")
        if (arr == -1).all():
            return arr.astype(np.int32)
        start, goal = tuple(int(v) for v in out["start"]), tuple(int(v) for v in out["goal"])
        seen = set()
        for r, c in arr.tolist():
            if not (0 <= r < spec.height and 0 <= c < spec.width):
                raise ValueError(f"obstacle_start: row {r}, col {c} is off the grid (give all K cells, or all -1 "
                                 "for random starts)")
            if omap[r, c] or (r, c) in (start, goal) or (r, c) in seen:
                what = ("a wall" if omap[r, c] else "the start" if (r, c) == start else "the goal"
                        if (r, c) == goal else "another obstacle's cell")
                raise ValueError(f"obstacle_start: row {r}, col {c} is on {what}")
            seen.add((r, c))
        return arr.astype(np.int32)

    def validate_params(self, params: GridParams) -> None:
        """Re-check concrete params built or changed outside :meth:`make_params`
        (e.g. ``params.replace(goal=...)``); leaves batched or traced values alone.

        Raises:
          ValueError: as :meth:`make_params` would.
        """
        leaves = jax.tree.leaves(params)
        if any(isinstance(x, jax.core.Tracer) for x in leaves):
            return
        if np.ndim(params.start) > 1 or np.ndim(params.goal) > 1:
            return  # a batch of params: checked where it was built
        self.make_params(**{f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)})

    # --------------------------------------------------------------- helpers
    def _cell_index(self, rc: jax.Array) -> jax.Array:
        return (rc[..., 0] * self.spec.width + rc[..., 1]).astype(jnp.int32)

    def _targets(self, cell: jax.Array):
        """The target cell of every action from ``cell`` and whether it is off the grid.

        Returns:
          ``(targets, off_grid)``: int32 and bool tuples of length
          ``num_actions`` (a Python tuple of scalars, so each action's test is
          its own elementwise expression over the batch). Off-grid targets are
          clipped onto the grid.
        """
        h, w = self.spec.height, self.spec.width
        row, col = cell // w, cell % w
        targets, off_grid = [], []
        for dr, dc in self.action_deltas.tolist():
            r, c = row + dr, col + dc
            off = jnp.zeros((), bool)
            if dr < 0:
                off = off | (r < 0)
            if dr > 0:
                off = off | (r >= h)
            if dc < 0:
                off = off | (c < 0)
            if dc > 0:
                off = off | (c >= w)
            targets.append(jnp.clip(r, 0, h - 1) * w + jnp.clip(c, 0, w - 1))
            off_grid.append(off)
        return tuple(targets), tuple(off_grid)

    def _layout_words(self, layout_key) -> tuple:
        return rng.stream_words(*layout_key, self.spec.n_obstacles)

    def _layout_hits(self, layout_key, anchor, goal_cell, cells):
        """Whether each of ``cells`` holds an obstacle of a teleport layout.

        The layout is K words of ``layout_key``; word ``k`` puts obstacle ``k``
        on the ``rng.uniform_index(word, n)``-th of the ``n = H*W - 2`` cells
        other than ``anchor`` and ``goal_cell`` (in increasing order). Instead of
        decoding every obstacle, each queried cell's own index ``j`` is turned
        into the range of words that map to it, so an obstacle costs one hash
        and one range test per queried cell. Up to ``LAYOUT_UNROLL_MAX``
        obstacles the K-loop is unrolled so that the test is one elementwise
        expression over a batch (vectorised across agents); above it the K
        words are an array axis and each cell's test one reduction over it.

        Args:
          layout_key: the layout's key; anchor, goal_cell: int32 (distinct).
          cells: tuple of int32 cells on the grid.

        Returns:
          tuple of bool, one per queried cell.
        """
        n = self.spec.num_cells - 2
        lo = jnp.minimum(anchor, goal_cell)
        hi = jnp.maximum(anchor, goal_cell)
        ranges = []
        for cell in cells:
            j = cell - (cell > lo).astype(jnp.int32) - (cell > hi).astype(jnp.int32)
            lower = rng.index_thresholds(j, n)
            ranges.append((lower, rng.index_thresholds(j + 1, n) - lower))
        k = self.spec.n_obstacles
        if k > LAYOUT_UNROLL_MAX:
            # Many obstacles: the K words as a trailing axis, one reduction per cell.
            words = rng.stream_word(layout_key[0][..., None], layout_key[1][..., None], jnp.arange(k))
            hits = [jnp.any((words - lower[..., None]) < width[..., None], axis=-1) for lower, width in ranges]
        else:
            words = self._layout_words(layout_key)
            hits = [jnp.zeros((), bool) for _ in cells]
            for i in range(k):
                for c, (lower, width) in enumerate(ranges):
                    hits[c] = hits[c] | ((words[i] - lower) < width)
        return tuple(hit & (cell != anchor) & (cell != goal_cell) for hit, cell in zip(hits, cells))

    def _decode_layout(self, layout_key, anchor, goal_cell):
        """Obstacle cells of a teleport layout, int32 ``[K]``."""
        if not self.spec.obstacle_overlap:
            return self._distinct_layout(layout_key, anchor, goal_cell)
        n = self.spec.num_cells - 2
        lo = jnp.minimum(anchor, goal_cell)
        hi = jnp.maximum(anchor, goal_cell)
        j = rng.uniform_index(jnp.stack(self._layout_words(layout_key), axis=-1), n)
        cell = j + (j >= lo).astype(jnp.int32)
        return cell + (cell >= hi).astype(jnp.int32)

    def _blocked_moves(self, cell, layout_key, anchor, obstacles, params) -> jax.Array:
        """int32 bitmask: bit ``a`` is set when action ``a`` from ``cell`` would
        collide (target off the grid or holding an obstacle).

        Computed once when the robot or the obstacles move and carried in the
        state, so the next step's collision test is a bit lookup (and the
        ``cell+neighbours`` observation is its low four bits).
        """
        goal_cell = self._cell_index(params.goal)
        targets, off_grid = self._targets(cell)
        motion = self.spec.motion
        if motion == "static":
            flat = params.obstacle_map.reshape(-1)
            occupied = tuple(flat[t] for t in targets)
        elif motion == "wander":
            occupied = tuple(jnp.any(obstacles == t) for t in targets)
        elif self.spec.obstacle_sampling == "marginal":
            occupied = tuple(jnp.zeros((), bool) for _ in targets)  # drawn at the step
        elif not self.spec.obstacle_overlap:
            cells = self._distinct_cells(layout_key, anchor, goal_cell)
            if not isinstance(cells, list):  # an int32 [..., K] array (many obstacles)
                occupied = tuple(jnp.any(cells == t[..., None], axis=-1) for t in targets)
            else:
                occupied = []
                for t in targets:
                    hit = jnp.zeros((), bool)
                    for c in cells:
                        hit = hit | (c == t)
                    occupied.append(hit)
                occupied = tuple(occupied)
        else:
            occupied = self._layout_hits(layout_key, anchor, goal_cell, targets)
        if motion != "static" and self.spec.walls:
            flat = params.obstacle_map.reshape(-1)
            occupied = tuple(occ | flat[t] for occ, t in zip(occupied, targets))
        if self.spec.diagonal_rule == "no_corner_cutting":
            occupied = _no_corner_cutting(occupied, self.action_deltas)
        mask = jnp.int32(0)
        for a, (off, occ) in enumerate(zip(off_grid, occupied)):
            mask = mask | ((off | occ).astype(jnp.int32) << a)
        return mask

    def _observation(self, state: GridState) -> jax.Array:
        if self.spec.observation == "cell":
            return state.cell
        return state.cell * 16 + (state.blocked & 15)

    def _wander_initial(self, key, start_cell, goal_cell, params):
        """K distinct cells: ``params.obstacle_start`` when given, else a uniform
        random subset of the free cells other than start and goal (R. Floyd's
        algorithm: K draws, no rejection)."""
        random_cells = (self._floyd_free(key, start_cell, goal_cell, params.obstacle_map) if self.spec.walls
                        else self._distinct_layout(key, start_cell, goal_cell))
        if params.obstacle_start is None or np.shape(params.obstacle_start)[0] == 0:
            return random_cells
        fixed = self._cell_index(params.obstacle_start)
        return jnp.where(params.obstacle_start[..., 0, 0] >= 0, fixed, random_cells).astype(jnp.int32)

    def _floyd_free(self, key, start_cell, goal_cell, obstacle_map):
        """Floyd's K draws among the ``n`` free cells other than start and goal
        (``n`` traced: the walls are params); the ``j``-th such cell in
        row-major order is found by a running count."""
        k = self.spec.n_obstacles
        cells = jnp.arange(self.spec.num_cells)
        eligible = ~obstacle_map.reshape(-1) & (cells != start_cell) & (cells != goal_cell)
        n = jnp.sum(eligible.astype(jnp.int32))
        rank = jnp.cumsum(eligible.astype(jnp.int32))  # rank[c] = eligible cells <= c
        words = rng.stream_words(*key, k)
        chosen = jnp.full((k,), -1, jnp.int32)
        for i in range(k):
            j = n - k + i
            t = rng.uniform_index(words[i], j + 1)
            t = jnp.where(jnp.any(chosen == t), j, t)
            chosen = chosen.at[i].set(t)
        return jnp.searchsorted(rank, chosen + 1, side="left").astype(jnp.int32)

    def _distinct_layout(self, key, start_cell, goal_cell):
        """K distinct cells, int32 ``[K]``, a uniform random subset of the cells
        other than ``start_cell`` and ``goal_cell`` (:meth:`_distinct_cells`).
        The initial wander obstacles, and every distinct teleport layout
        (anchored at the robot)."""
        cells = self._distinct_cells(key, start_cell, goal_cell)
        if not isinstance(cells, list):
            return cells
        return jnp.stack(cells, axis=-1) if cells else jnp.zeros(jnp.shape(start_cell) + (0,), jnp.int32)

    def _distinct_cells(self, key, start_cell, goal_cell) -> list:
        """R. Floyd's algorithm on the first K words of ``key``'s stream (K
        draws, no rejection): draw ``i`` picks ``t`` uniformly in ``[0, n-K+i]``
        and takes ``n-K+i`` instead when ``t`` was taken before; the indices
        are then mapped onto the ``n = H*W - 2`` cells other than the two
        given. A Python list of K scalars, so that every test is one
        elementwise expression over a batch of agents (no scatter)."""
        k = self.spec.n_obstacles
        n = self.spec.num_cells - 2
        lo = jnp.minimum(start_cell, goal_cell)
        hi = jnp.maximum(start_cell, goal_cell)
        if k > DISTINCT_UNROLL_MAX:
            # Many obstacles: the same draws in a loop (the unrolled program's
            # compile time grows as K^2); an int32 [K] array, not a list.
            batch = jnp.broadcast_shapes(jnp.shape(key[0]), jnp.shape(key[1]), jnp.shape(start_cell))

            def body(i, chosen):
                j = n - k + i
                t = rng.uniform_index(rng.stream_word(*key, i), j + 1)
                taken = jnp.any(chosen == t[..., None], axis=-1)
                return chosen.at[..., i].set(jnp.where(taken, j, t))

            chosen = jax.lax.fori_loop(0, k, body, jnp.full(batch + (k,), -1, jnp.int32))
            cells = chosen + (chosen >= lo).astype(jnp.int32)
            return cells + (cells >= hi).astype(jnp.int32)
        words = rng.stream_words(*key, k)
        chosen = []
        for i in range(k):
            j = n - k + i
            t = rng.uniform_index(words[i], j + 1)
            taken = jnp.zeros(jnp.shape(t), bool)
            for c in chosen:
                taken = taken | (c == t)
            chosen.append(jnp.where(taken, j, t))
        cells = [c + (c >= lo).astype(jnp.int32) for c in chosen]
        return [c + (c >= hi).astype(jnp.int32) for c in cells]

    def _wander_move(self, key, obstacles, robot_cell, goal_cell, move_probability, walls=None):
        """Every obstacle in index order (each sees those before it at their new
        cells): with probability ``move_probability`` a uniformly chosen free
        neighbour (``wander_rule``: the 8 cells of the 3x3 box, or the 4
        von Neumann neighbours) that is on the grid and not ``robot_cell``, the
        goal, a wall (``walls``: bool ``[C]``, or None) or another obstacle; it
        stays where none is free."""
        k = self.spec.n_obstacles
        h, w = self.spec.height, self.spec.width
        neighbours = _BOX_NEIGHBOURS if self.spec.wander_rule == "minigrid" else _NEIGHBOURS

        def move(i, obstacles, coin, choice):
            cell = obstacles[i]
            row, col = cell // w, cell % w
            cands, ok = [], []
            for dr, dc in neighbours:
                r, c = row + dr, col + dc
                target = jnp.clip(r, 0, h - 1) * w + jnp.clip(c, 0, w - 1)
                free = (r >= 0) & (r < h) & (c >= 0) & (c < w)
                free &= (target != robot_cell) & (target != goal_cell)
                free &= ~jnp.any(obstacles == target)
                if walls is not None:
                    free &= ~walls[target]
                cands.append(target)
                ok.append(free)
            cands, ok = jnp.stack(cands), jnp.stack(ok)
            n_free = jnp.sum(ok.astype(jnp.int32))
            pick = rng.uniform_index(choice, jnp.maximum(n_free, 1))
            rank = jnp.cumsum(ok.astype(jnp.int32)) - 1
            new = jnp.sum(jnp.where(ok & (rank == pick), cands, 0))
            moves = (n_free > 0) & (rng.uniform_unit(coin) < move_probability)
            return obstacles.at[i].set(jnp.where(moves, new, cell))

        if k <= WANDER_UNROLL_MAX:
            # Unrolled: every obstacle's test is its own elementwise expression.
            words = rng.stream_words(*key, 2 * k)
            for i in range(k):
                obstacles = move(i, obstacles, words[i], words[k + i])
            return obstacles

        # Many obstacles: a loop over them (the unrolled program's compile time
        # grows as K^2), drawing the same words (word i is the coin of
        # obstacle i, word K + i its choice), so the result is identical.
        def body(i, obstacles):
            return move(i, obstacles, rng.stream_word(*key, i), rng.stream_word(*key, i + k))

        return jax.lax.fori_loop(0, k, body, obstacles)

    def _initial_layout(self, key, params):
        """``(cell, layout_key, anchor, obstacles)`` at the start of an episode."""
        key = rng.key_words(key)
        start_cell = self._cell_index(params.start)
        if self.spec.motion == "wander":
            obstacles = self._wander_initial(key, start_cell, self._cell_index(params.goal), params)
        else:
            obstacles = jnp.zeros((0,), jnp.int32)
        if not self._has_layout:
            # No layout to remember: constant fields cost the trainer nothing.
            return start_cell, (jnp.uint32(0), jnp.uint32(0)), jnp.int32(0), obstacles
        return start_cell, key, start_cell, obstacles

    @property
    def _has_layout(self) -> bool:
        """Whether the state's layout key and anchor are used (full teleport)."""
        return self.spec.motion == "teleport" and self.spec.obstacle_sampling == "full"

    def _move_robot(self, key, state: GridState, action, params):
        """One step of the class docstring, without the new blocked mask."""
        spec = self.spec
        key = rng.key_words(key)
        goal_cell = self._cell_index(params.goal)
        targets, off_grid = self._targets(state.cell)
        # stored once (a fusion barrier): otherwise XLA recomputes every action's
        # target inside each kernel that reads the move (marginal mode: 13 % of
        # the step's ops in the optimised HLO)
        target = materialize(pick(targets, action))
        collision = ((state.blocked >> action) & 1).astype(bool)
        if spec.motion == "teleport" and spec.obstacle_sampling == "marginal":
            p_blocked = blocked_probability(spec.height, spec.width, spec.n_obstacles, spec.obstacle_overlap)
            (word,) = rng.stream_words(*key, 1)
            hit = (word < jnp.uint32(round(p_blocked * 2**32))) & (target != goal_cell)
            collision = collision | hit
        minigrid = spec.motion == "wander" and spec.wander_rule == "minigrid"
        walls = params.obstacle_map.reshape(-1) if spec.motion == "wander" and spec.walls else None
        obstacles = state.obstacles
        if minigrid:
            # MiniGrid: the collision was judged above on the obstacles before
            # they move; they move now (avoiding the robot's current cell), and
            # the robot then enters its target if the target is free after that.
            obstacles = self._wander_move(key, state.obstacles, state.cell, goal_cell, params.move_probability,
                                          walls)
            enters = ~pick(off_grid, action) & ~jnp.any(obstacles == target)
            if walls is not None:  # a wall never moves: never entered
                enters = enters & ~walls[jnp.clip(target, 0, spec.num_cells - 1)]
            cell = materialize(jnp.where(enters, target, state.cell))
        else:
            cell = materialize(jnp.where(collision, state.cell, target))
        success = cell == goal_cell
        if spec.connectivity == 8:
            move_reward = jnp.where(action >= 4, diagonal_step_reward(params), params.reward_step)
        else:
            move_reward = params.reward_step
        reward = jnp.where(collision, params.reward_collision,
                           move_reward + jnp.where(success, params.reward_goal, 0.0)).astype(jnp.float32)
        terminated = success | collision if spec.motion == "wander" else success

        layout_key, anchor = state.layout_key, state.layout_anchor
        if spec.motion == "teleport" and spec.obstacle_sampling == "full":
            # Words 0..K-1 of the step key are the new layout, word K the re-draw coin.
            (coin,) = rng.stream_words(*key, 1, start=spec.n_obstacles)
            redraw = rng.uniform_unit(coin) < params.move_probability
            layout_key = tuple(jnp.where(redraw, new, old) for new, old in zip(key, state.layout_key))
            anchor = jnp.where(redraw, cell, state.layout_anchor)
        elif spec.motion == "wander" and not minigrid:
            obstacles = self._wander_move(key, state.obstacles, cell, goal_cell, params.move_probability, walls)
        info = StepInfo(collision=collision, success=success)
        return (cell, layout_key, anchor, obstacles), reward, terminated, info

    def _state(self, cell, layout_key, anchor, obstacles, params) -> GridState:
        blocked = self._blocked_moves(cell, layout_key, anchor, obstacles, params)
        return GridState(cell=cell, layout_key=layout_key, layout_anchor=anchor, obstacles=obstacles,
                         blocked=blocked)

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array, params: GridParams):
        """Start an episode: the robot at ``params.start``, fresh obstacles.

        Args:
          key: a JAX key (may be traced).
          params: :class:`GridParams`.

        Returns:
          :class:`~jaxqnav.envs.contract.ResetOutput` ``(obs, state)``: int32
          observation and :class:`GridState`.
        """
        state = self._state(*self._initial_layout(key, params), params)
        return ResetOutput(self._observation(state), state)

    def step(self, key: jax.Array, state: GridState, action: jax.Array, params: GridParams):
        """Take one action (see the class docstring for the order of events).

        Args:
          key: a JAX key for this step's randomness (may be traced).
          state: :class:`GridState`.
          action: int32 scalar in ``[0, num_actions)``.
          params: :class:`GridParams`.

        Returns:
          :class:`~jaxqnav.envs.contract.StepOutput` ``(obs, state, reward,
          terminated, truncated, info)`` with int32 obs, float32 reward, bool
          flags and :class:`StepInfo` info.
        """
        moved, reward, terminated, info = self._move_robot(key, state, action, params)
        new_state = self._state(*moved, params)
        return StepOutput(self._observation(new_state), new_state, reward, terminated, jnp.bool_(False), info)

    def step_autoreset(self, key, reset_key, state: GridState, action, params: GridParams, truncate):
        """``step``, then ``reset(reset_key)`` if the episode ended, in one pass.

        Equal to ``step`` followed by ``reset`` selected by ``terminated |
        truncate`` (tested), but the obstacle test for the next step is
        computed once, on the selected layout, instead of for both.

        Args:
          key, state, action, params: as for :meth:`step`.
          reset_key: the key of the next episode.
          truncate: bool, the caller's time limit was reached.

        Returns:
          :class:`~jaxqnav.envs.contract.AutoResetOutput` ``(obs, next_obs,
          next_state, reward, terminated, info)``: ``obs`` is
          the observation after the step (for learning); ``next_obs`` and
          ``next_state`` are where to continue (after the reset when done).
        """
        moved, reward, terminated, info = self._move_robot(key, state, action, params)
        done = terminated | truncate
        fresh = self._initial_layout(reset_key, params)
        cell, layout_key, anchor, obstacles = tree_where(done, fresh, moved)
        next_state = self._state(cell, layout_key, anchor, obstacles, params)
        if self.spec.observation == "cell":
            obs = moved[0]
        else:
            obs = self._observation(self._state(*moved, params))
        return AutoResetOutput(obs, self._observation(next_state), next_state, reward, terminated, info)

    # ----------------------------------------------------------- inspection
    def obstacle_cells(self, state: GridState, params: GridParams) -> jax.Array:
        """The current obstacles' cells, int32 ``[K]`` (moving modes; ``[0]`` for static).

        For ``teleport`` this decodes the layout the step function tests
        against (the same words, the same cells). ``marginal`` sampling has no
        layout: ``[0]``.
        """
        if self.spec.motion == "wander":
            return state.obstacles
        if self.spec.motion == "static" or self.spec.obstacle_sampling == "marginal":
            return jnp.zeros((0,), jnp.int32)
        return self._decode_layout(state.layout_key, state.layout_anchor, self._cell_index(params.goal))

    def occupancy(self, state: GridState, params: GridParams) -> jax.Array:
        """bool ``[height, width]``: True where an obstacle is now (static or moving)."""
        if self.spec.motion == "static":
            return params.obstacle_map
        cells = self.obstacle_cells(state, params)
        grid = jnp.zeros((self.spec.num_cells,), bool).at[cells].set(True)
        grid = grid.reshape(self.spec.height, self.spec.width)
        return grid | params.obstacle_map if self.spec.walls else grid


def _no_corner_cutting(occupied, deltas):
    """Per-action occupancy with each diagonal also blocked by an obstacle on
    either orthogonal cell it passes (the targets of its two orthogonal
    components; on the grid whenever the diagonal's target is)."""
    orthogonal = {delta: a for a, delta in enumerate(_NEIGHBOURS)}
    out = list(occupied)
    for a, (dr, dc) in enumerate(deltas.tolist()):
        if dr and dc:
            out[a] = occupied[a] | occupied[orthogonal[(dr, 0)]] | occupied[orthogonal[(0, dc)]]
    return tuple(out)


def _is_nan(value) -> bool:
    try:
        return math.isnan(float(value))
    except (TypeError, ValueError):
        return False


def _finite_float(name: str, value) -> np.float32:
    try:
        f = float(value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: must be a number, got {value!r}") from None
    if not math.isfinite(f):
        raise ValueError(f"{name}: must be finite, got {value!r}")
    return np.float32(f)
