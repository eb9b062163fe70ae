"""Random grid worlds generated in JAX: obstacle fields with a path, perfect mazes.

Every generator is a pure function of a key (sizes static, everything else
may be traced), so a batch of maps is one ``jax.vmap`` over keys::

    keys = jax.random.split(jax.random.key(0), 100)
    maps = jax.vmap(lambda k: obstacle_field(k, 10, 10, 0.3).obstacle_map)(keys)   # bool [100, 10, 10]
    mazes = jax.vmap(lambda k: perfect_maze(k, 11, 11))(keys)                      # bool [100, 11, 11]

and a sweep with one map per seed is
``jq.sweep(env, params, grid, num_seeds=100, ..., per_seed_params={"obstacle_map": maps})``.

Maps are bool ``[height, width]`` wall arrays (True = wall), the
``obstacle_map`` of a static :class:`jaxqnav.GridWorld`; ``maps.to_text``
writes one as text.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

__all__ = ["RandomMap", "obstacle_field", "perfect_maze", "maze_corners", "reachable_mask", "MAZE_METHODS"]

MAZE_METHODS = ("kruskal", "prim")


def _check_size(name: str, value, low: int) -> int:
    if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < low:
        raise ValueError(f"{name}: must be an integer >= {low}, got {value!r}")
    return int(value)


def _shift(x: jax.Array, dr: int, dc: int) -> jax.Array:
    """``x`` moved by ``(dr, dc)`` cells, filling with False (no wrap-around)."""
    h, w = x.shape
    padded = jnp.pad(x, 1)
    return padded[1 - dr:1 - dr + h, 1 - dc:1 - dc + w]


def reachable_mask(obstacle_map: jax.Array, start, connectivity: int = 4) -> jax.Array:
    """bool ``[H, W]``: the free cells reachable from ``start`` (flood fill in JAX).

    Grows the reached set by one step of ``connectivity``-neighbours at a
    time until it stops changing (at most ``H * W`` rounds; jittable and
    vmappable; the same moves as :func:`jaxqnav.envs.maps.reachable_cells`).

    Args:
      obstacle_map: bool ``[H, W]`` walls (may be traced).
      start: int ``(row, col)`` (may be traced).
      connectivity: 4 or 8 (static).
    """
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity: must be 4 or 8, got {connectivity!r}")
    free = ~jnp.asarray(obstacle_map, bool)
    h, w = free.shape
    start = jnp.asarray(start, jnp.int32)
    moves = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        moves += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    reach0 = jnp.zeros((h, w), bool).at[start[0], start[1]].set(True) & free

    def grow(carry):
        reach, _ = carry
        grown = reach
        for dr, dc in moves:
            grown = grown | _shift(reach, dr, dc)
        grown = grown & free
        return grown, jnp.any(grown != reach)

    reach, _ = jax.lax.while_loop(lambda c: c[1], grow, (reach0, jnp.bool_(True)))
    return reach


class RandomMap(NamedTuple):
    """An obstacle field: ``obstacle_map`` bool ``[H, W]``; ``attempts`` int32,
    the number of fields drawn (``max_tries + 1`` when none had a path and
    one was carved, see :func:`obstacle_field`)."""

    obstacle_map: jax.Array
    attempts: jax.Array


def obstacle_field(key: jax.Array, height: int, width: int, density, start=(0, 0), goal=None,
                   connectivity: int = 4, max_tries: int = 64) -> RandomMap:
    """A random obstacle field of the given density with a path from start to goal.

    Each cell is a wall independently with probability ``density``, except
    the start and the goal. Fields are drawn with keys ``fold_in(key, i)``,
    ``i = 0, 1, ...``, and the first one whose goal is reachable from the
    start (:func:`reachable_mask`) is returned, so whenever ``attempts <=
    max_tries`` the map is an exact draw from the Bernoulli field conditioned
    on a start-goal path. If none of ``max_tries`` fields has a path (dense
    fields), the last one is returned with a random monotone staircase path
    from the start to the goal cleared (``attempts = max_tries + 1``): always
    a path, but no longer that conditional distribution.

    Args:
      key: a JAX key (may be traced; vmap over keys for a batch).
      height, width: static grid size (each >= 2).
      density: wall probability in [0, 1) (may be traced).
      start, goal: ``(row, col)``; the goal defaults to the bottom-right corner.
      connectivity: 4 or 8, the moves the path may use (static).
      max_tries: fields drawn before carving (static, >= 1).

    Raises:
      ValueError: a concrete density outside [0, 1), sizes below 2, start
        or goal off the grid or equal.
    """
    height, width = _check_size("height", height, 2), _check_size("width", width, 2)
    max_tries = _check_size("max_tries", max_tries, 1)
    if connectivity not in (4, 8):
        raise ValueError(f"connectivity: must be 4 or 8, got {connectivity!r}")
    if not isinstance(density, jax.core.Tracer):
        d = np.asarray(density, np.float64)
        if d.ndim != 0 or not (0.0 <= float(d) < 1.0):
            raise ValueError(f"density: must be a number in [0, 1), got {density!r}")
    goal = (height - 1, width - 1) if goal is None else goal
    for name, cell in (("start", start), ("goal", goal)):
        if not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(cell)):
            r, c = (int(v) for v in np.asarray(cell).reshape(-1))
            if not (0 <= r < height and 0 <= c < width):
                raise ValueError(f"{name}: row {r}, col {c} is off the {height} x {width} grid")
    if not any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves((start, goal))):
        if tuple(int(x) for x in np.ravel(start)) == tuple(int(x) for x in np.ravel(goal)):
            raise ValueError(f"goal: must differ from start, both are {tuple(int(x) for x in np.ravel(start))}")
    start, goal = jnp.asarray(start, jnp.int32), jnp.asarray(goal, jnp.int32)

    def draw(i):
        field = jax.random.bernoulli(jax.random.fold_in(key, i), density, (height, width))
        field = field.at[start[0], start[1]].set(False).at[goal[0], goal[1]].set(False)
        ok = reachable_mask(field, start, connectivity)[goal[0], goal[1]]
        return field, ok

    def cond(carry):
        _, ok, i = carry
        return ~ok & (i < max_tries)

    def body(carry):
        _, _, i = carry
        field, ok = draw(i)
        return field, ok, i + 1

    first, ok0 = draw(0)
    field, ok, attempts = jax.lax.while_loop(cond, body, (first, ok0, jnp.int32(1)))
    carved = _carve_staircase(jax.random.fold_in(key, max_tries), field, start, goal)
    return RandomMap(obstacle_map=jnp.where(ok, field, carved),
                     attempts=jnp.where(ok, attempts, max_tries + 1).astype(jnp.int32))


def _carve_staircase(key, field, start, goal):
    """``field`` with a random monotone path (unit row or column steps toward
    the goal, each chosen with probability 1/2 while both remain) cleared."""
    h, w = field.shape
    steps = h + w  # at most |dr| + |dc| <= h + w - 2 moves
    coins = jax.random.bernoulli(key, 0.5, (steps,))

    def body(t, carry):
        cell, grid = carry
        dr, dc = goal[0] - cell[0], goal[1] - cell[1]
        move_row = (dr != 0) & ((dc == 0) | coins[t])
        step = jnp.where(move_row, jnp.array([jnp.sign(dr), 0]), jnp.array([0, jnp.sign(dc)]))
        cell = cell + step.astype(jnp.int32)
        return cell, grid.at[cell[0], cell[1]].set(False)

    _, grid = jax.lax.fori_loop(0, steps, body, (start, field.at[start[0], start[1]].set(False)))
    return grid


def _lattice(height: int, width: int):
    """Maze lattice: cells at even ``(2i, 2j)``; edges between neighbours and the
    wall cell between them. Returns ``(rows, cols, u, v, wall_rc)`` as NumPy."""
    rows, cols = (height + 1) // 2, (width + 1) // 2
    u, v, wall = [], [], []
    for i in range(rows):
        for j in range(cols):
            if j + 1 < cols:
                u.append(i * cols + j), v.append(i * cols + j + 1), wall.append((2 * i, 2 * j + 1))
            if i + 1 < rows:
                u.append(i * cols + j), v.append((i + 1) * cols + j), wall.append((2 * i + 1, 2 * j))
    return rows, cols, np.array(u, np.int32), np.array(v, np.int32), np.array(wall, np.int32)


def maze_corners(height: int, width: int) -> tuple[tuple[int, int], tuple[int, int]]:
    """The start (top-left lattice cell) and goal (bottom-right lattice cell) of
    a :func:`perfect_maze` of this size."""
    rows, cols = (height + 1) // 2, (width + 1) // 2
    return (0, 0), (2 * (rows - 1), 2 * (cols - 1))


def perfect_maze(key: jax.Array, height: int, width: int, method: str = "kruskal") -> jax.Array:
    """A perfect maze (exactly one path between any two of its cells) as a wall map.

    The maze's cells are the grid cells with both coordinates even, ``(2i,
    2j)``; the cell between two neighbouring maze cells is a passage when
    the spanning tree uses that edge and a wall otherwise; cells with both
    coordinates odd are walls. With an even height (width) the last row
    (column) is wall. The tree is a random spanning tree of the lattice:

    * ``"kruskal"`` (randomised Kruskal): visit the lattice edges in a random
      order (``jax.random.permutation``) and open each one that joins two
      different components;
    * ``"prim"`` (randomised Prim): grow a tree from a random cell, each
      step opening a uniformly chosen edge between the tree and the rest.

    Args:
      key: a JAX key (may be traced; vmap over keys for a batch).
      height, width: static grid size, each >= 3 (at least 2 x 2 maze cells).
      method: ``"kruskal"`` or ``"prim"`` (static).

    Returns:
      bool ``[height, width]``, True on walls. :func:`maze_corners` gives a
      start and goal.

    Raises:
      ValueError: a grid smaller than 3 x 3 or an unknown method.
    """
    for name, value in (("height", height), ("width", width)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 3:
            raise ValueError(f"{name}: a maze needs a grid of at least 3 x 3 cells (2 x 2 maze cells), "
                             f"got {name}={value!r}")
    if method not in MAZE_METHODS:
        raise ValueError(f"method: must be one of {MAZE_METHODS}, got {method!r}")
    rows, cols, u, v, wall = _lattice(int(height), int(width))
    n, e = rows * cols, len(u)
    u, v = jnp.asarray(u), jnp.asarray(v)
    if method == "kruskal":
        order = jax.random.permutation(key, e)

        def body(k, carry):
            labels, is_open = carry
            edge = order[k]
            a, b = labels[u[edge]], labels[v[edge]]
            join = a != b
            labels = jnp.where(join & (labels == b), a, labels)
            return labels, is_open.at[edge].set(join)

        _, is_open = jax.lax.fori_loop(0, e, body, (jnp.arange(n), jnp.zeros((e,), bool)))
    else:
        k_root, k_steps = jax.random.split(key)
        root = jax.random.randint(k_root, (), 0, n)

        def body(k, carry):
            in_tree, is_open = carry
            frontier = in_tree[u] != in_tree[v]
            weight = jax.random.uniform(jax.random.fold_in(k_steps, k), (e,))
            edge = jnp.argmax(jnp.where(frontier, weight, -1.0))
            in_tree = in_tree.at[u[edge]].set(True).at[v[edge]].set(True)
            return in_tree, is_open.at[edge].set(True)

        in_tree0 = jnp.zeros((n,), bool).at[root].set(True)
        _, is_open = jax.lax.fori_loop(0, n - 1, body, (in_tree0, jnp.zeros((e,), bool)))
    walls = jnp.ones((height, width), bool)
    cells = np.array([(2 * i, 2 * j) for i in range(rows) for j in range(cols)], np.int32)
    walls = walls.at[cells[:, 0], cells[:, 1]].set(False)
    return walls.at[wall[:, 0], wall[:, 1]].set(~is_open)
