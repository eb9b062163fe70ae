"""Committed obstacle maps and NumPy map utilities (text maps, reachability).

Maps are text, one line per grid row, row 0 at the top, the usual grid-world
convention: ``#`` a wall (a fixed obstacle), ``.`` a free cell, ``S`` the
start, ``G`` the goal and ``o`` the initial cell of a moving (wandering)
obstacle, e.g.::

    S..#....
    .#.#.o..
    .#...#.G

:func:`from_text` reads such a map (a string or a file) into a
:class:`TextMap`, :func:`to_text` writes one back; ``jq.make("Grid",
map=TEXT_OR_PATH, motion=..., connectivity=...)`` builds a
:class:`jaxqnav.GridWorld` from it. Every error names the row and column
(0-based, as the library's ``(row, col)`` cells).
"""

from __future__ import annotations

import os
from collections import deque
from typing import NamedTuple

import numpy as np

__all__ = ["STATIC_20X20", "MAP_CHARACTERS", "TextMap", "from_text", "read_map", "to_text", "parse_ascii_map",
           "reachable", "reachable_cells"]

# The characters of a text map and what they mean.
MAP_CHARACTERS = {"#": "wall", ".": "free", "S": "start", "G": "goal", "o": "moving obstacle (initial cell)"}

# Seed 002's 20 x 20 world. The paper shows its map only as a picture, so this
# one is ours (chosen here [002.1]): walls that force detours between start (0, 1) and goal (18, 19)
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


class TextMap(NamedTuple):
    """A grid map read from text.

    Attributes:
      obstacle_map: bool ``[height, width]``, True on walls (``#``).
      start: ``(row, col)`` of ``S``, or None when the map has none.
      goal: ``(row, col)`` of ``G``, or None when the map has none.
      obstacles: tuple of ``(row, col)``, the ``o`` cells in reading order
        (initial cells of wandering obstacles; empty when none).
    """

    obstacle_map: np.ndarray
    start: tuple | None
    goal: tuple | None
    obstacles: tuple = ()

    @property
    def shape(self) -> tuple[int, int]:
        return self.obstacle_map.shape


def _rows(text: str) -> list[tuple[int, str]]:
    """The map's non-blank lines, stripped, each with its 0-based row index."""
    lines = [line.strip() for line in text.splitlines()]
    rows = [line for line in lines if line]
    if not rows:
        raise ValueError("map: the text map is empty (expected rows of '#', '.', 'S', 'G', 'o')")
    first = next(i for i, line in enumerate(lines) if line)
    last = max(i for i, line in enumerate(lines) if line)
    inner = lines[first:last + 1]
    if any(not line for line in inner):
        gap = first + next(i for i, line in enumerate(inner) if not line)
        raise ValueError(f"map: blank line inside the map (line {gap + 1} of the text); rows must be contiguous")
    return list(enumerate(rows))


def from_text(text: str, require_start_goal: bool = True) -> TextMap:
    """Read a text map (see the module docstring).

    Surrounding blank lines and the whitespace around each line are ignored,
    so an indented triple-quoted string works.

    Args:
      text: the map itself.
      require_start_goal: demand exactly one ``S`` and one ``G`` (False: at
        most one of each; a missing one is None, e.g. when the caller gives
        the start or goal itself).

    Returns:
      :class:`TextMap`.

    Raises:
      ValueError: one line naming the row and column: rows of different
        lengths, an unknown character, no or several ``S`` / ``G``.
    """
    if not isinstance(text, str):
        raise ValueError(f"map: expected the map as text, got {type(text).__name__}")
    rows = _rows(text)
    width = len(rows[0][1])
    cells = {ch: [] for ch in MAP_CHARACTERS}
    for r, line in rows:
        if len(line) != width:
            raise ValueError(f"map: row {r} has {len(line)} columns but row 0 has {width} "
                             f"(ragged rows; the first difference is at row {r}, col {min(len(line), width)})")
        for c, ch in enumerate(line):
            if ch not in MAP_CHARACTERS:
                allowed = ", ".join(repr(k) for k in MAP_CHARACTERS)
                raise ValueError(f"map: unknown character {ch!r} at row {r}, col {c} (allowed: {allowed})")
            cells[ch].append((r, c))
    if len(rows) < 2 or width < 2:
        raise ValueError(f"map: a grid needs at least 2 rows and 2 columns, got {len(rows)} x {width}")
    found = {}
    for ch, name in (("S", "start"), ("G", "goal")):
        where = cells[ch]
        if len(where) > 1:
            listed = ", ".join(f"row {r}, col {c}" for r, c in where[:4]) + (" ..." if len(where) > 4 else "")
            raise ValueError(f"map: {len(where)} {name} cells {ch!r} ({listed}); exactly one is allowed")
        if not where and require_start_goal:
            raise ValueError(f"map: no {name} cell {ch!r}; mark exactly one (or give {name}=(row, col))")
        found[name] = where[0] if where else None
    omap = np.zeros((len(rows), width), bool)
    for r, c in cells["#"]:
        omap[r, c] = True
    return TextMap(obstacle_map=omap, start=found["start"], goal=found["goal"], obstacles=tuple(cells["o"]))


def read_map(source, require_start_goal: bool = True) -> TextMap:
    """A :class:`TextMap` from map text, a path to a text file, or a TextMap.

    A string is taken as a path when a file of that name exists, and as map
    text otherwise (a one-line map such as ``"S..G"`` is text).

    Raises:
      ValueError: as :func:`from_text`, naming the file; or the string is
        neither a file nor a map.
    """
    if isinstance(source, TextMap):
        return source
    if isinstance(source, os.PathLike) or (isinstance(source, str) and "\n" not in source
                                           and os.path.isfile(source)):
        path = os.fspath(source)
        try:
            with open(path, encoding="utf-8") as f:
                text = f.read()
        except (OSError, UnicodeDecodeError) as err:
            raise ValueError(f"map: cannot read {path!r}: {getattr(err, 'strerror', None) or err}") from None
        try:
            return from_text(text, require_start_goal)
        except ValueError as err:
            raise ValueError(f"{path}: {err}") from None
    if isinstance(source, str):
        stripped = source.strip()
        if "\n" not in stripped and os.path.isdir(stripped):
            raise ValueError(f"map: {source!r} is a folder; give a map file in it (a text file of "
                             f"{', '.join(repr(k) for k in MAP_CHARACTERS)})")
        if "\n" not in stripped and not set(stripped) <= set(MAP_CHARACTERS):
            raise ValueError(f"map: no such file {source!r}, and it is not a map either (map characters: "
                             f"{', '.join(repr(k) for k in MAP_CHARACTERS)})")
        return from_text(source, require_start_goal)
    raise ValueError(f"map: expected map text, a file path or a TextMap, got {type(source).__name__}")


def to_text(grid_map, start=None, goal=None, obstacles=()) -> str:
    """The text of a map: the inverse of :func:`from_text`.

    Args:
      grid_map: a :class:`TextMap`, or a bool ``[height, width]`` wall array
        (e.g. from :mod:`jaxqnav.envs.generators`).
      start, goal: ``(row, col)`` cells to mark ``S`` / ``G`` (override the
        TextMap's; None leaves them out of a plain array).
      obstacles: ``(row, col)`` cells to mark ``o``.

    Returns:
      The rows joined by newlines, with a final newline.

    Raises:
      ValueError: a marked cell off the map, on a wall, or marked twice.
    """
    if isinstance(grid_map, TextMap):
        start = grid_map.start if start is None else start
        goal = grid_map.goal if goal is None else goal
        obstacles = obstacles or grid_map.obstacles
        walls = np.asarray(grid_map.obstacle_map, bool)
    else:
        walls = np.asarray(grid_map)
        if walls.ndim != 2 or not (walls.dtype == bool or np.isin(walls, (0, 1)).all()):
            raise ValueError(f"map: expected a 2-D boolean wall array, got shape {walls.shape}, dtype {walls.dtype}")
        walls = walls.astype(bool)
    chars = np.where(walls, "#", ".").astype("<U1")
    h, w = walls.shape
    marks = [("S", start)] if start is not None else []
    marks += [("G", goal)] if goal is not None else []
    marks += [("o", cell) for cell in obstacles]
    for ch, cell in marks:
        r, c = (int(v) for v in np.asarray(cell).reshape(-1)[:2])
        if not (0 <= r < h and 0 <= c < w):
            raise ValueError(f"map: {MAP_CHARACTERS[ch]} {ch!r} at row {r}, col {c} is off the {h} x {w} map")
        if chars[r, c] != ".":
            raise ValueError(f"map: {MAP_CHARACTERS[ch]} {ch!r} at row {r}, col {c} falls on {str(chars[r, c])!r}")
        chars[r, c] = ch
    return "\n".join("".join(row) for row in chars) + "\n"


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
