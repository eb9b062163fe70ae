"""Committed obstacle maps and NumPy map utilities (parsing, reachability).

Maps are ASCII: ``#`` is an obstacle, ``.`` a free cell, row 0 at the top.
"""

from __future__ import annotations

from collections import deque

import numpy as np

__all__ = ["STATIC_20X20", "parse_ascii_map", "reachable", "reachable_cells"]

# Seed 002's 20 x 20 world. The paper shows its map only as a picture, so this
# one is ours (chosen here): walls that force detours between start (0, 1) and goal (18, 19)
# (0-based (row, col); the paper's SP(1,2) and EP(19,20)). Its exact shortest
# 8-connected path is 11 diagonal + 14 orthogonal moves = 11*sqrt(2) + 14 =
# 29.56, which is the paper's 29.4 when sqrt(2) is rounded to 1.4. (29.4 itself
# is not reachable: the 36 cells of row+column displacement force an even
# number of orthogonal moves.) That path has diagonals that cut a wall's
# corner; without corner cutting (GridSpec(diagonal_rule="no_corner_cutting"))
# the shortest is 7 diagonal + 22 orthogonal = 31.90.
STATIC_20X20 = """
....................
....................
....................
....................
..###############...
.................#..
.................#..
.................#..
.................#..
..######.........#..
.......#.........#..
.......#.........#..
.......#..########..
.......#............
.......#............
.......#####........
....................
...........########.
...........#........
...........#........
"""


def parse_ascii_map(text: str) -> np.ndarray:
    """Parse an ASCII obstacle map: ``#`` is an obstacle, any other character free.

    Blank lines and surrounding whitespace are ignored.

    Returns:
      bool array ``[height, width]``, True where an obstacle is.

    Raises:
      ValueError: if the map is empty or its rows differ in length.
    """
    rows = [line.strip() for line in text.strip().splitlines() if line.strip()]
    if not rows:
        raise ValueError("obstacle_map: the ASCII map is empty")
    widths = sorted({len(r) for r in rows})
    if len(widths) != 1:
        raise ValueError(f"obstacle_map: rows have different lengths {widths}")
    return np.array([[ch == "#" for ch in r] for r in rows], dtype=bool)


def _moves(connectivity: int):
    moves = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    if connectivity == 8:
        moves += [(-1, -1), (-1, 1), (1, -1), (1, 1)]
    return moves


def reachable_cells(obstacle_map: np.ndarray, start, connectivity: int, *,
                    corner_cutting: bool = True) -> np.ndarray:
    """bool ``[H, W]``: the free cells reachable from ``start`` (breadth-first search).

    ``corner_cutting=False``: a diagonal move also needs both orthogonal cells
    it passes free (``GridSpec.diagonal_rule="no_corner_cutting"``).
    """
    obstacle_map = np.asarray(obstacle_map, dtype=bool)
    h, w = obstacle_map.shape
    seen = np.zeros_like(obstacle_map)
    r0, c0 = (int(v) for v in start)
    if obstacle_map[r0, c0]:
        return seen
    seen[r0, c0] = True
    queue = deque([(r0, c0)])
    moves = _moves(connectivity)
    while queue:
        r, c = queue.popleft()
        for dr, dc in moves:
            rr, cc = r + dr, c + dc
            if 0 <= rr < h and 0 <= cc < w and not seen[rr, cc] and not obstacle_map[rr, cc]:
                if dr and dc and not corner_cutting and (obstacle_map[r + dr, c] or obstacle_map[r, c + dc]):
                    continue
                seen[rr, cc] = True
                queue.append((rr, cc))
    return seen


def reachable(obstacle_map: np.ndarray, start, goal, connectivity: int, *, corner_cutting: bool = True) -> bool:
    """Whether ``goal`` can be reached from ``start`` through free cells."""
    r, c = (int(v) for v in goal)
    return bool(reachable_cells(obstacle_map, start, connectivity, corner_cutting=corner_cutting)[r, c])
