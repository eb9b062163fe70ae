"""Registered environments: ``make(id, **overrides)`` and ``registered()``."""

from __future__ import annotations

import dataclasses
from typing import Callable

import functools

import numpy as np

from .grid import GridParams, GridSpec, GridWorld
from .maps import STATIC_20X20
from .point_robot import PointRobot, PointRobotParams, PointRobotSpec, layout_is_feasible, random_layout
from .street_graph import IRREGULAR_MAP, StreetGraph, StreetGraphParams, StreetGraphSpec, random_street_graph

__all__ = ["make", "registered", "register"]

_REGISTRY: dict[str, tuple[Callable[..., object], dict, Callable[[object], dict], str]] = {}


def register(env_id: str, env_class, spec: dict, params: Callable[[object], dict], doc: str) -> None:
    """Register ``env_id``: ``env_class(spec_class(**spec))`` with default params
    ``params(spec)`` (a dict of Python values)."""
    _REGISTRY[env_id] = (env_class, spec, params, doc)


def registered() -> dict[str, str]:
    """Registered env ids, each with a one-line description."""
    return {env_id: entry[3] for env_id, entry in sorted(_REGISTRY.items())}


def make(env_id: str, **overrides):
    """Build a registered environment and its default params.

    Args:
      env_id: one of :func:`registered`.
      **overrides: spec fields (e.g. ``n_obstacles=30``, ``connectivity=8``)
        and/or params fields (e.g. ``goal=(4, 7)``, ``reward_step=-0.05``).

    Returns:
      ``(env, params)``.

    Raises:
      ValueError: unknown id (listing the valid ones), unknown override, or a
        value out of range (naming the field).
    """
    if env_id not in _REGISTRY:
        raise ValueError(f"unknown env id {env_id!r}; registered: {sorted(_REGISTRY)}")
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
    "TeleportGrid-10x10",
    GridWorld,
    dict(height=10, width=10, n_obstacles=20, connectivity=4, motion="teleport", obstacle_overlap=False),
    _corners,
    "seed 003: 10x10, 20 obstacles re-drawn after every step (20 distinct uniform cells), 4 actions, "
    "start (0,0), goal (9,9)",
)
register(
    "StaticGrid-20x20",
    GridWorld,
    dict(height=20, width=20, n_obstacles=0, connectivity=8, motion="static"),
    lambda spec: {"start": (0, 1), "goal": (18, 19), "obstacle_map": STATIC_20X20},
    "seed 002: 20x20 fixed walls (jaxqnav.envs.maps.STATIC_20X20), 8 actions with "
    "diagonals, start (0,1), goal (18,19)",
)
register(
    "WanderGrid-10x10",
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

# Seed 000: arena 50 x 40, start (10, 15) heading 0, target (42, 30). The
# circles are not given in the paper: a fixed random layout (radii 1-2.5),
# the first of keys 0, 1, ... whose layout leaves a collision-free path.
_GOAL = dict(arena=(50.0, 40.0), start=(10.0, 15.0), start_heading=0.0, target=(42.0, 30.0))
# Seed 001: the Gazebo world is not given; chosen here: a 10 m x 10 m walled
# arena with 12 circles of radius 0.2-0.5 m, the robot starting at the centre,
# dt = 0.1 s. (With the paper's velocities the turning radius is 0.86 m
# against a 1 m sensing range; in a 4 m arena even a hand-written reactive
# policy collided within ~20 steps, here it survives most 300-step episodes.)
_LIDAR = dict(arena=(10.0, 10.0), start=(5.0, 5.0), start_heading=0.0, target=(5.0, 5.0), sensor_range=3.5,
              lidar_range=1.0, lidar_collision=0.14, collision_distance=0.05, reward_collision=-100.0,
              dt=0.1, d_safe=0.7, d_min=0.4)


@functools.lru_cache(maxsize=None)
def _feasible_layout(n, arena, start, target, radius_range, clearance, collision_distance):
    import jax

    for seed in range(1000):
        centers, radii = random_layout(jax.random.key(seed), n, np.array(arena), radius_range,
                                       keep_clear=(np.array(start), np.array(target)), clearance=clearance)
        params = PointRobotParams(arena=np.array(arena), start=np.array(start), start_heading=0.0,
                                  target=np.array(target), centers=np.asarray(centers), radii=np.asarray(radii),
                                  collision_distance=collision_distance)
        if n == 0 or layout_is_feasible(params):
            return np.asarray(centers).tolist(), np.asarray(radii).tolist(), seed
    raise RuntimeError("no feasible layout found")


def _goal_params(spec):
    centers, radii, _ = _feasible_layout(spec.n_obstacles, _GOAL["arena"], _GOAL["start"], _GOAL["target"],
                                         (1.0, 2.5), 1.5, 0.5)
    return dict(_GOAL, centers=centers, radii=radii)


def _lidar_params(spec):
    centers, radii, _ = _feasible_layout(spec.n_obstacles, _LIDAR["arena"], _LIDAR["start"], _LIDAR["start"],
                                         (0.2, 0.5), 1.0, 0.05)
    return dict(_LIDAR, centers=centers, radii=radii)


for _k in (30, 40):
    register(
        f"PointRobot-Goal-{_k}",
        PointRobot,
        dict(n_obstacles=_k, discretiser="sectors", actions="rotate5", task="goal", n_rays=19),
        _goal_params,
        f"seed 000: point robot in a 50x40 arena with {_k} random circles, start (10,15) heading 0, "
        "target (42,30); 216 sector states, 5 rotate/step actions; a collision returns it to the start",
    )
register(
    "PointRobot-Lidar",
    PointRobot,
    dict(n_obstacles=12, discretiser="lidar", actions="vw3", task="avoid", n_rays=31),
    _lidar_params,
    "seed 001: obstacle avoidance in a 10x10 m arena with 12 circles, 144 LIDAR states (+-75 deg, 1 m), "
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
    "StreetGraph-Irregular",
    StreetGraph,
    {"num_nodes": 50, "max_degree": 8, "view": "heading", "n_headings": 36},
    _street_params,
    "seed 004: 50 irregular intersections (5x10 perturbed lattice with random diagonals and removals, "
    "random_street_graph(seed=4)), 8 quadrant x nearer states (view='node': 50), 36 headings, "
    "+1 nearer / -1 farther; start node 0 (bottom left), goal node 49 (top right)",
)
