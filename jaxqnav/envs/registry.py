"""Registered environments: ``make(id, **overrides)`` and ``registered()``.

Every id carries a version (``TeleportGrid-10x10-v0``): a change of an env's semantics (what a
step does, its rewards, its default params) registers it again under the next version, so an id
stored in a results file names one behaviour. The id without its version is an alias of the
newest version (``jq.make("TeleportGrid-10x10")`` is ``TeleportGrid-10x10-v0``);
:func:`resolve` turns either into the versioned id.
"""

from __future__ import annotations

import dataclasses
import re
from typing import Callable

import functools

import numpy as np

from .grid import GridParams, GridSpec, GridWorld
from .maps import STATIC_20X20
from .point_robot import PointRobot, PointRobotParams, PointRobotSpec, first_feasible_layout
from .street_graph import IRREGULAR_MAP, StreetGraph, StreetGraphParams, StreetGraphSpec, random_street_graph

__all__ = ["make", "make_grid", "registered", "register", "resolve", "aliases", "GRID_ID", "DEFAULT_GRID_MAP"]

_REGISTRY: dict[str, tuple[Callable[..., object], dict, Callable[[object], dict], str]] = {}
_VERSIONED = re.compile(r"(?P<base>.+)-v(?P<version>\d+)")


def register(env_id: str, env_class, spec: dict, params: Callable[[object], dict], doc: str) -> None:
    """Register ``env_id``: ``env_class(env_class.spec_class(**spec))`` with default params
    ``params(spec)`` (a dict of Python values).

    Args:
      env_id: a name ending in ``-v<N>`` (``MyGrid-v0``); the name without its version
        becomes an alias of the newest version registered.
      env_class: a class satisfying :class:`jaxqnav.envs.Environment`, built as
        ``env_class(spec, name=env_id)``, with class attributes ``spec_class`` and
        ``params_class`` (the dataclasses of its static settings and of its params).
      spec: the ``spec_class`` fields of this id.
      params: ``spec -> dict`` of ``params_class`` values (passed to ``env.make_params``).
      doc: a one-line description (``jaxqnav envs`` prints it).

    Raises:
      ValueError: an id without a version, or a class without ``spec_class``/``params_class``.
    """
    if not isinstance(env_id, str) or not _VERSIONED.fullmatch(env_id):
        raise ValueError(f"env_id: {env_id!r} has no version; register it as '{env_id}-v0' (a change of "
                         "semantics registers the next version)")
    for attr in ("spec_class", "params_class"):
        if not isinstance(getattr(env_class, attr, None), type):
            raise ValueError(f"env_class: {getattr(env_class, '__name__', env_class)!r} has no class attribute "
                             f"{attr!r} (the dataclass jq.make builds from the id's spec / params)")
    _REGISTRY[env_id] = (env_class, spec, params, doc)


def aliases() -> dict[str, str]:
    """Each unversioned name and the newest versioned id it stands for."""
    newest: dict[str, tuple[int, str]] = {}
    for env_id in list(_REGISTRY) + [GRID_ID]:
        m = _VERSIONED.fullmatch(env_id)
        base, version = m["base"], int(m["version"])
        if base not in newest or version > newest[base][0]:
            newest[base] = (version, env_id)
    return {base: env_id for base, (_, env_id) in sorted(newest.items())}


def resolve(env_id: str) -> str:
    """The versioned id of ``env_id`` (itself, or the id an unversioned alias stands for).

    Raises:
      ValueError: an id that is neither registered nor an alias (listing the registered ones).
    """
    if env_id in _REGISTRY or env_id == GRID_ID:
        return env_id
    target = aliases().get(env_id)
    if target is None:
        raise ValueError(f"unknown env id {env_id!r}; registered: {sorted(registered())} (each also without its "
                         "version, for the newest one)")
    return target


GRID_ID = "Grid-v0"
_GRID_DOC = ("your own grid world from a text map: jq.make('Grid', map=TEXT_OR_PATH, motion='static'|'teleport'|"
             "'wander', connectivity=4|8); '#' wall, '.' free, 'S' start, 'G' goal, 'o' a wandering obstacle's start")


def registered() -> dict[str, str]:
    """Registered env ids, each with a one-line description."""
    entries = {env_id: entry[3] for env_id, entry in _REGISTRY.items()}
    entries[GRID_ID] = _GRID_DOC
    return dict(sorted(entries.items()))


# The map of jq.make("Grid") when none is given: an open 10 x 10 room.
DEFAULT_GRID_MAP = "S" + "." * 9 + "\n" + ("." * 10 + "\n") * 8 + "." * 9 + "G\n"


def make_grid(map=None, **overrides):  # noqa: A002 - the user-facing keyword is ``map``
    """A :class:`GridWorld` from a text map (``jq.make("Grid", map=...)``).

    Args:
      map: map text, a path to a text file, or a
        :class:`jaxqnav.envs.maps.TextMap` (see :mod:`jaxqnav.envs.maps`);
        default :data:`DEFAULT_GRID_MAP`, an open 10 x 10 room with the start
        at the top left and the goal at the bottom right.
      **overrides: spec fields (``motion``, default ``"static"``, or
        ``"wander"`` when the map has ``o`` cells; ``connectivity``;
        ``n_obstacles``, default the number of ``o`` cells, required for
        ``teleport``; ``observation``; ``obstacle_sampling``) and params
        fields (``start`` / ``goal`` override the map's ``S`` / ``G``;
        rewards; ``move_probability``). ``height``/``width`` come from the map
        (given anyway, they must agree with it). Instead of ``map``, the
        walls may be given as ``obstacle_map`` (a bool array) with ``start``
        and ``goal``, as a sweep's stored params hold them.

    Returns:
      ``(env, params)``; the env's name is ``"Grid-v0"`` and its spec has
      ``walls=True`` when the map has walls and obstacles move.

    Raises:
      ValueError: a bad map (naming the row and column), an override that
        contradicts it, or a goal unreachable through the map's free cells.
    """
    from .maps import TextMap, read_map

    spec_fields = {f.name for f in dataclasses.fields(GridSpec)}
    param_fields = {f.name for f in dataclasses.fields(GridParams)}
    overrides = dict(overrides)
    stated = {name: overrides.pop(name) for name in ("height", "width", "walls") if name in overrides}
    if "obstacle_map" in overrides:
        if map is not None:
            raise ValueError("obstacle_map: give the walls either as map=TEXT_OR_PATH or as obstacle_map, not both")
        walls_array = np.asarray(overrides.pop("obstacle_map"))
        if walls_array.ndim != 2 or not (walls_array.dtype == bool or np.isin(walls_array, (0, 1)).all()):
            raise ValueError(f"obstacle_map: expected a 2-D boolean array, got shape {walls_array.shape}")
        map = TextMap(obstacle_map=walls_array.astype(bool), start=None, goal=None)  # noqa: A001
    unknown = set(overrides) - spec_fields - param_fields
    if unknown:
        raise ValueError(f"unknown override(s) {sorted(unknown)} for Grid; spec fields: "
                         f"{sorted(spec_fields - {'height', 'width', 'walls'})}; params fields: "
                         f"{sorted(param_fields - {'obstacle_map', 'obstacle_start'})}")
    text_map = read_map(DEFAULT_GRID_MAP if map is None else map, require_start_goal=False)
    for name in ("start", "goal"):
        if getattr(text_map, name) is None and name not in overrides:
            letter = "S" if name == "start" else "G"
            raise ValueError(f"map: no {name} cell {letter!r}; mark exactly one (or give {name}=(row, col))")
    height, width = text_map.shape
    for name, value in (("height", height), ("width", width)):
        if name in stated and stated[name] != value:
            raise ValueError(f"{name}: the map has {value} {'rows' if name == 'height' else 'columns'}, "
                             f"got {name}={stated[name]!r}; it comes from the map")
    o_cells = text_map.obstacles
    if "obstacle_start" in overrides:
        starts = np.asarray(overrides.pop("obstacle_start")).reshape(-1, 2)
        if not o_cells and len(starts) and (starts >= 0).all():
            o_cells = tuple(tuple(int(v) for v in rc) for rc in starts)
    motion = overrides.get("motion", "wander" if o_cells else "static")
    if o_cells and motion != "wander":
        r, c = o_cells[0]
        raise ValueError(f"map: 'o' at row {r}, col {c} marks a wandering obstacle's start, which needs "
                         f"motion='wander' (got {motion!r}); teleport obstacles are re-drawn every step: "
                         "remove the 'o' cells and give n_obstacles=K")
    if motion == "static":
        default_k = 0
    elif o_cells:
        default_k = len(o_cells)
    elif "n_obstacles" in overrides:
        default_k = overrides["n_obstacles"]
    else:
        raise ValueError(f"n_obstacles: required for motion={motion!r} on a map without 'o' cells (give "
                         "n_obstacles=K, --n-obstacles K on the command line, or mark the obstacles' starts 'o')")
    k = overrides.get("n_obstacles", default_k)
    if o_cells and k != len(o_cells):
        raise ValueError(f"n_obstacles: the map marks {len(o_cells)} 'o' cells, got n_obstacles={k!r}")
    spec_values = {name: overrides[name] for name in spec_fields & set(overrides)}
    walls = bool(motion != "static" and text_map.obstacle_map.any())
    if "walls" in stated and bool(stated["walls"]) != walls and (walls or motion != "static"):
        raise ValueError(f"walls: comes from the map (moving obstacles with walls: {walls}), got {stated['walls']!r}")
    spec_values.update(height=height, width=width, motion=motion, n_obstacles=k, walls=walls)
    spec = GridSpec(**spec_values)
    env = GridWorld(spec, name=GRID_ID)
    values = {name: overrides[name] for name in param_fields & set(overrides)}
    values.setdefault("start", text_map.start)
    values.setdefault("goal", text_map.goal)
    values["obstacle_map"] = text_map.obstacle_map
    if o_cells:
        values["obstacle_start"] = np.array(o_cells, np.int32)
    return env, env.make_params(**values)


def make(env_id: str, **overrides):
    """Build a registered environment and its default params.

    Args:
      env_id: one of :func:`registered`, or its name without the version (the newest
        version); ``"Grid"`` builds your own grid
        world from ``map=TEXT_OR_PATH`` (see :func:`make_grid`).
      **overrides: spec fields (e.g. ``n_obstacles=30``, ``connectivity=8``)
        and/or params fields (e.g. ``goal=(4, 7)``, ``reward_step=-0.05``).

    Returns:
      ``(env, params)``.

    Raises:
      ValueError: unknown id (listing the valid ones), unknown override, or a
        value out of range (naming the field).
    """
    env_id = resolve(env_id)
    if env_id == GRID_ID:
        return make_grid(**overrides)
    env_class, spec_values, params_fn, _ = _REGISTRY[env_id]
    spec_class = env_class.spec_class
    spec_fields = {f.name for f in dataclasses.fields(spec_class)}
    param_fields = {f.name for f in dataclasses.fields(env_class.params_class)}
    unknown = set(overrides) - spec_fields - param_fields
    if unknown:
        raise ValueError(
            f"unknown override(s) {sorted(unknown)} for {env_id}; spec fields: "
            f"{sorted(spec_fields)}; params fields: {sorted(param_fields)}"
        )
    spec = spec_class(**{**spec_values, **{k: v for k, v in overrides.items() if k in spec_fields}})
    env = env_class(spec, name=env_id)
    values = params_fn(spec)
    values.update({k: v for k, v in overrides.items() if k in param_fields})
    return env, env.make_params(**values)


GridWorld.spec_class = GridSpec
GridWorld.params_class = GridParams


def _corners(spec):
    return {"start": (0, 0), "goal": (spec.height - 1, spec.width - 1)}


register(
    "TeleportGrid-10x10-v0",
    GridWorld,
    dict(height=10, width=10, n_obstacles=20, connectivity=4, motion="teleport", obstacle_overlap=False),
    _corners,
    "seed 003: 10x10, 20 obstacles re-drawn after every step (20 distinct uniform cells), 4 actions, "
    "start (0,0), goal (9,9)",
)
register(
    "StaticGrid-20x20-v0",
    GridWorld,
    dict(height=20, width=20, n_obstacles=0, connectivity=8, motion="static"),
    lambda spec: {"start": (0, 1), "goal": (18, 19), "obstacle_map": STATIC_20X20},
    "seed 002: 20x20 fixed walls (jaxqnav.envs.maps.STATIC_20X20), 8 actions with "
    "diagonals, start (0,1), goal (18,19)",
)
register(
    "WanderGrid-10x10-v0",
    GridWorld,
    dict(height=10, width=10, n_obstacles=6, connectivity=4, motion="wander",
         observation="cell+neighbours", wander_rule="minigrid"),
    _corners,
    "10x10, 6 obstacles moving as in MiniGrid's DynamicObstaclesEnv.step (each to a random free cell "
    "of its 3x3 box before the robot moves; a collision ends the episode), the robot sees its "
    "4 neighbours, start (0,0), goal (9,9)",
)


PointRobot.spec_class = PointRobotSpec
PointRobot.params_class = PointRobotParams

# Seed 000: arena 50 x 40 (chosen here [000.8]), start (10, 15) heading 0, target (42, 30). The
# circles are not given in the paper: a fixed random layout (radii 1-2.5),
# the first of keys 0, 1, ... whose layout leaves a collision-free path.
_GOAL = dict(arena=(50.0, 40.0), start=(10.0, 15.0), start_heading=0.0, target=(42.0, 30.0))
# Seed 001: the Gazebo world is not given; chosen here [001.3]: a 10 m x 10 m walled
# arena with 12 circles of radius 0.2-0.5 m, the robot starting at the centre,
# dt = 0.1 s. (With the paper's velocities the turning radius is 0.86 m
# against a 1 m sensing range; in a 4 m arena even a hand-written reactive
# policy collided within ~20 steps, here it survives most 300-step episodes.)
# Beside eq. (8)'s LIDAR test, a move also collides when its segment comes within
# collision_distance = 0.05 m of a circle or a wall (chosen here [001.7]).
_LIDAR = dict(arena=(10.0, 10.0), start=(5.0, 5.0), start_heading=0.0, target=(5.0, 5.0), sensor_range=3.5,
              lidar_range=1.0, lidar_collision=0.14, collision_distance=0.05, reward_collision=-100.0,
              dt=0.1, d_safe=0.7, d_min=0.4)


# The paper's figures put circles across the straight route from start to
# target (the first cycle wanders and fails): the registered goal layouts
# centre GOAL_BLOCKING of their circles on that segment (chosen here [000.7]).
GOAL_BLOCKING = 3


@functools.lru_cache(maxsize=None)
def _feasible_layout(n, arena, start, target, radius_range, clearance, collision_distance, n_blocking=0):
    params = PointRobotParams(arena=np.array(arena), start=np.array(start), start_heading=0.0,
                              target=np.array(target), centers=np.zeros((n, 2)), radii=np.zeros(n),
                              collision_distance=collision_distance)
    centers, radii, seed = first_feasible_layout(params, radius_range, clearance, n_blocking)
    return centers.tolist(), radii.tolist(), seed


def _goal_params(spec):
    centers, radii, _ = _feasible_layout(spec.n_obstacles, _GOAL["arena"], _GOAL["start"], _GOAL["target"],
                                         (1.0, 2.5), 1.5, 0.5, min(GOAL_BLOCKING, spec.n_obstacles))
    return dict(_GOAL, centers=centers, radii=radii)


def _lidar_params(spec):
    centers, radii, _ = _feasible_layout(spec.n_obstacles, _LIDAR["arena"], _LIDAR["start"], _LIDAR["start"],
                                         (0.2, 0.5), 1.0, 0.05)
    return dict(_LIDAR, centers=centers, radii=radii)


for _k in (30, 40):
    register(
        f"PointRobot-Goal-{_k}-v0",
        PointRobot,
        dict(n_obstacles=_k, discretiser="sectors", actions="rotate5", task="goal", n_rays=19),
        _goal_params,
        f"seed 000: point robot in a 50x40 arena with {_k} random circles, start (10,15) heading 0, "
        "target (42,30); 216 sector states, 5 rotate/step actions; a collision returns it to the start",
    )
register(
    "PointRobot-Lidar-v0",
    PointRobot,
    dict(n_obstacles=12, discretiser="lidar", actions="vw3", task="avoid", n_rays=31),
    _lidar_params,
    "seed 001: obstacle avoidance in a 10x10 m arena with 12 circles, 144 LIDAR state indices of which 100 can occur (+-75 deg, 1 m), "
    "3 (v, w) actions, -100 and the end of the episode on a collision (use max_steps=300)",
)


StreetGraph.spec_class = StreetGraphSpec
StreetGraph.params_class = StreetGraphParams


@functools.cache
def _irregular_map():
    xy, neighbours, mask = random_street_graph(**IRREGULAR_MAP)
    return xy.tolist(), neighbours.tolist(), mask.tolist()


def _street_params(spec):
    xy, neighbours, mask = _irregular_map()
    if spec.num_nodes != len(xy):
        raise ValueError(f"num_nodes: StreetGraph-Irregular has {len(xy)} nodes, got {spec.num_nodes}")
    degree = int(np.asarray(mask).sum(axis=1).max())
    if spec.max_degree < degree:
        raise ValueError(f"max_degree: StreetGraph-Irregular has intersections with {degree} streets, "
                         f"got max_degree={spec.max_degree}")
    nb, mk = np.asarray(neighbours), np.asarray(mask)
    width = min(spec.max_degree, nb.shape[1])
    pad = spec.max_degree - width
    nb = np.concatenate([nb[:, :width], np.repeat(np.arange(len(xy))[:, None], pad, axis=1)], axis=1)
    mk = np.concatenate([mk[:, :width], np.zeros((len(xy), pad), bool)], axis=1)
    return {"xy": xy, "neighbours": nb, "mask": mk, "start": 0, "goal": len(xy) - 1}


register(
    "StreetGraph-Irregular-v0",
    StreetGraph,
    {"num_nodes": 50, "max_degree": 8, "view": "heading", "n_headings": 36},
    _street_params,
    "seed 004: 50 irregular intersections (5x10 perturbed lattice with random diagonals and removals, "
    "random_street_graph(seed=4)), 8 quadrant x nearer states (view='node': 50), 36 headings, "
    "+1 nearer / -1 farther; start node 0 (bottom left), goal node 49 (top right)",
)
