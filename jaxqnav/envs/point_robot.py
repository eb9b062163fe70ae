"""A continuous point robot among circle obstacles with discretised range sensing
(seeds 000 and 001).

The robot is a point with position ``(x, y)`` and heading ``theta`` (radians,
counter-clockwise from the +x axis) in a rectangular arena ``[0, width] x
[0, height]`` with walls, among K circles (centres ``[K, 2]``, radii ``[K]``,
traced params, so layouts can be vmapped). Range sensing casts rays and
intersects them exactly with every circle and wall. The discretised sensor
reading (and, for the goal task, the direction of the target) is an int32
state index for tabular learning.

Static choices (:class:`PointRobotSpec`):

* ``discretiser="sectors"`` (seed 000): the minimum obstacle distance in the
  left ``[30, 90]``, front ``[-30, 30]`` and right ``[-90, -30]`` degree
  sectors of the 180 degrees ahead (the paper names the three directions; the
  30-degree edges are chosen here [000.6], a constant of this module), each classed
  far (> ``d_safe``), middle or near (< ``d_min``), times 8 sectors of 45
  degrees for the angle from the heading to the target (NVB, NB, NS, NVS on
  the left, PVS, PS, PB, PVB on the right): ``27 * 8 = 216`` states, each of
  which some reading produces.
* ``discretiser="lidar"`` (seed 001): within ``[-75, 75]`` degrees and
  ``lidar_range`` (1 m), ``x1, x2`` = distance bin of the closest obstacle on
  the left / right (eq. (1): 0 up to ``d_min`` = 0.4 m, 1 up to ``d_safe`` =
  0.7 m, else 2, also when nothing is in reach), ``x3, x4`` = where obstacles
  are on that side: 0 if any within the first third (0-25 degrees from the
  heading), else 1 if within the second (25-50), else 2 if only in the outer
  third (50-75), else 3 (out of reach): the paper's priority order; its third
  label, "covers the entire front area", cannot occur under that order, so
  the outer third is our reading (chosen here [001.4]). The centre ray (0 degrees)
  belongs to both sides, so a mirrored scene swaps ``x1 <-> x2`` and ``x3 <->
  x4``. The index is ``((x1 * 3 + x2) * 4 + x3) * 4 + x4`` in ``[0, 144)``,
  but only 100 indices can occur: nothing in reach on a side (``x3 = 3``)
  forces its distance bin to 2, so a side has 3 * 3 + 1 = 10 readings.
* ``actions="rotate5"`` (seed 000): 0 rotate +45 deg, 1 rotate +15 deg, 2
  forward ``step_length``, 3 rotate -15 deg, 4 rotate -45 deg (rotations in
  place). ``actions="vw3"`` (seed 001): 0 forward (v=0.9 m/s, w=0), 1 left
  (v=0.6, w=+0.7 rad/s), 2 right (v=0.6, w=-0.7), integrated exactly over
  ``dt`` seconds (a circular arc; dt = 0.1 s chosen here [001.3]).
* ``task="goal"`` (seed 000): reach the target; a collision sends the robot
  back to the start (the episode goes on); reaching the target (within
  ``target_radius`` = 1.5, chosen here [000.6]) ends it. ``task="avoid"`` (seed 001):
  roam without collision; a collision ends the episode with
  ``reward_collision`` (-100).

Collisions: a move collides when the straight segment from the old to the
new position comes within ``collision_distance`` of a circle or a wall (for
``vw3`` arcs, the chord; arcs are short). Seed 000 says only "less than the
safe distance", which cannot be its ``d_safe`` (the far/middle threshold):
``collision_distance = 0.5`` is a third distance, chosen here [000.5]. For the avoid
task, also when the weighted minimum LIDAR distance after the move (eq. (8)),
``min_i w_i d_i`` with ``w_i = 1 + (lidar_collision_edge_weight - 1) *
|angle_i| / 75 deg`` (smallest ahead, growing linearly, as the paper says;
the edge weight 2 is chosen here [001.5]), is below ``lidar_collision`` (0.14 m). A
colliding robot does not move (goal task: it is then put back at the start),
so it never ends a step inside an obstacle or outside the arena.

Rewards (goal task, seed 000; its equations (8)-(9) are lost, so the
discrete values are chosen here [000.4]): ``r_distance[class]`` for the nearest
sector's class (far, middle, near = 0, -0.2, -1) plus ``r_angle[k]`` for the
target angle ``|a| in [45k, 45(k+1))`` degrees (0, -0.05, -0.1, -0.2), plus
the continuous ``R0 * Step * cos(a_t) / d_t`` (eq. 10: ``Step`` the distance
moved, ``a_t`` the angle between the move and the target, ``d_t`` the
distance to the target after the move; ``R0 = 5`` chosen), plus
``reward_step`` on every step and ``reward_rotate`` on a rotation in place
(both 0 by default: the paper has neither; see
``experiments/seed000_point_robot.py`` and the README for what they change);
a collision gives ``reward_collision`` (-5, chosen) instead, and reaching
the target adds ``reward_goal`` (+10, chosen). No discrete reward is
positive: a state the robot can hold by rotating in place is otherwise
farmed (with ``r_angle[0] = +0.2``, a development run before the current
random streams found 113 of 200 agents on random layouts spinning at the
start facing the target for +0.2 a step; not re-measured since).

Rewards (avoid task, seed 001): ``r1 + r2 + r3`` with ``r1 = +0.2`` for the
straight action, ``-0.2`` for a turn (eq. (5)); ``r2`` (eq. (6)) compares the
weighted sum of the LIDAR distances ``D = sum_i u_i min(d_i, lidar_range)``
(``u_i = 1 - (1 - r2_edge_weight) * |angle_i| / 75 deg``, highest ahead and
falling linearly, as the paper says; the edge weight 0.5 is chosen here [001.5])
before and after the step: with ``r2_sign = +1`` (the default) ``r2 = +0.2``
when D grew, i.e. the robot moved away from obstacles, else ``-0.2``; with
``r2_sign = -1`` it is eq. (6) as printed, ``+0.2`` when D shrank (``W Delta
d < 0``), else ``-0.2`` (the default departs from the printed sign: the
paper's text wants r2 to keep the agent away from obstacles; both are
measured in ``experiments/seed001_lidar_exploration.py``); ``r3 = -0.8``
for a left turn right after a right turn or vice versa, else 0 (eq. (7)); a
collision gives -100 and ends the episode.

Params and constants: every value above that is a field of
:class:`PointRobotParams` is traced (sweepable); the sector edges (30
degrees), the LIDAR segment edges (25, 50 degrees: the paper's thirds of
75), the ray fans and the paper's reward magnitudes of seed 001 (0.2, 0.8)
are constants of this module. :func:`jaxqnav.envs.contract.used_params` derives
the params a spec reads. The environment has no time limit; the horizon belongs
to the trainer.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

from .._select import pick
from .._pytree import pytree_dataclass
from .._fusion import materialize, materialize_nonnegative
from .contract import ResetOutput, StepInfo, StepOutput

__all__ = [
    "PointRobotSpec",
    "PointRobotParams",
    "PointRobotState",
    "PointRobot",
    "random_layout",
    "layout_is_feasible",
    "route_clearance",
    "feasible_layouts",
    "first_feasible_layout",
    "ray_distances",
]

DISCRETISERS = ("sectors", "lidar")
ACTION_SETS = ("rotate5", "vw3")
TASKS = ("goal", "avoid")
ROTATE5 = ("rotate_left_45", "rotate_left_15", "forward", "rotate_right_15", "rotate_right_45")
VW3 = ("forward", "turn_left", "turn_right")
ANGLE_SECTORS = ("NVB", "NB", "NS", "NVS", "PVS", "PS", "PB", "PVB")
SECTOR_EDGE = 30.0  # degrees: left [30, 90], front (-30, 30), right [-90, -30] (chosen here [000.6])
LIDAR_SEGMENT_EDGES = (25.0, 50.0)  # degrees: seed 001's thirds of 75
STEP_FORWARD = ROTATE5.index("forward")  # the one rotate5 action that moves
VW_FORWARD, VW_LEFT, VW_RIGHT = (VW3.index(a) for a in VW3)
_DEG = math.pi / 180.0


@dataclasses.dataclass(frozen=True)
class PointRobotSpec:
    """Static configuration (changing it recompiles).

    Attributes:
      n_obstacles: number of circles K (>= 0).
      discretiser: ``"sectors"`` or ``"lidar"``.
      actions: ``"rotate5"`` or ``"vw3"``.
      task: ``"goal"`` or ``"avoid"``.
      n_rays: rays of the range sensor, spread evenly over the 180 degrees
        ahead (``sectors``) or ``[-75, 75]`` degrees (``lidar``); odd, >= 3.
    """

    n_obstacles: int = 30
    discretiser: str = "sectors"
    actions: str = "rotate5"
    task: str = "goal"
    n_rays: int = 19

    def __post_init__(self):
        k = self.n_obstacles
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)) or k < 0:
            raise ValueError(f"n_obstacles: must be an integer >= 0, got {k!r}")
        if self.discretiser not in DISCRETISERS:
            raise ValueError(f"discretiser: must be one of {DISCRETISERS}, got {self.discretiser!r}")
        if self.actions not in ACTION_SETS:
            raise ValueError(f"actions: must be one of {ACTION_SETS}, got {self.actions!r}")
        if self.task not in TASKS:
            raise ValueError(f"task: must be one of {TASKS}, got {self.task!r}")
        r = self.n_rays
        if isinstance(r, bool) or not isinstance(r, (int, np.integer)) or r < 3 or r % 2 == 0:
            raise ValueError(f"n_rays: must be an odd integer >= 3, got {r!r}")


@pytree_dataclass
class PointRobotParams:
    """Traced parameters (any field may carry leading batch axes).

    Attributes:
      arena: float32 ``[2]`` (width, height).
      start: float32 ``[2]`` start position; start_heading: radians.
      target: float32 ``[2]`` target position (goal task, and the ``sectors``
        discretiser's target angle).
      centers: float32 ``[K, 2]``; radii: float32 ``[K]``.
      step_length: forward step of ``rotate5`` (seed 000: STEP = 1).
      turn_large, turn_small: rotations of ``rotate5`` (radians; 45, 15 deg).
      v_forward, v_turn, omega, dt: ``vw3`` velocities (m/s, rad/s; seed
        001's 0.9, 0.6, 0.7) and time step (s; dt = 0.1 chosen here [001.3]).
      sensor_range: maximum range of the rays.
      d_safe, d_min: the distance classes: ``sectors`` far above d_safe, near
        below d_min (seed 000; 5 and 2 chosen here [000.5]); ``lidar`` bin 0 up to
        d_min, 1 up to d_safe, else 2 (seed 001's 0.4 and 0.7 m, set by
        ``PointRobot-Lidar``).
      lidar_range: seed 001's state range (1 m); lidar_collision: 0.14 m.
      lidar_collision_edge_weight: the weight of the outermost rays in seed
        001's collision test (1 ahead; >= 1; 2 chosen here [001.5]).
      r2_edge_weight: the weight of the outermost rays in seed 001's r2 sum
        (1 ahead; in [0, 1]; 0.5 chosen here [001.5]).
      r2_sign: +1 (default, chosen here [001.1]) rewards a growing weighted obstacle
        distance, -1 a shrinking one (eq. (6) as printed).
      collision_distance: closest approach of the robot to a circle or wall
        (0.5, chosen here [000.5]: a third distance beside d_safe and d_min).
      target_radius: the target counts as reached within this distance.
      r_distance: float32 ``[3]`` seed 000 rewards for far, middle, near.
      r_angle: float32 ``[4]`` seed 000 rewards for |target angle| in 45 deg bins.
      r0: seed 000's continuous reward scale R0.
      reward_step: goal task: added on every step (a time cost when < 0; 0,
        the paper's, by default).
      reward_rotate: goal task: added on a rotation in place (0, the
        paper's, by default).
      reward_goal, reward_collision: as in the module docstring.
    """

    arena: Any
    start: Any
    start_heading: Any
    target: Any
    centers: Any
    radii: Any
    step_length: Any = 1.0
    turn_large: Any = 45.0 * _DEG
    turn_small: Any = 15.0 * _DEG
    v_forward: Any = 0.9
    v_turn: Any = 0.6
    omega: Any = 0.7
    dt: Any = 0.1
    sensor_range: Any = 10.0
    d_safe: Any = 5.0
    d_min: Any = 2.0
    lidar_range: Any = 1.0
    lidar_collision: Any = 0.14
    lidar_collision_edge_weight: Any = 2.0
    r2_edge_weight: Any = 0.5
    r2_sign: Any = 1.0
    collision_distance: Any = 0.5
    target_radius: Any = 1.5
    r_distance: Any = (0.0, -0.2, -1.0)
    r_angle: Any = (0.0, -0.05, -0.1, -0.2)
    r0: Any = 5.0
    reward_step: Any = 0.0
    reward_rotate: Any = 0.0
    reward_goal: Any = 10.0
    reward_collision: Any = -5.0


@pytree_dataclass
class PointRobotState:
    """``x, y, theta`` (float32 pose, theta in [-pi, pi)), ``cos_theta, sin_theta``
    (of the heading, kept so that a step evaluates them once), ``prev_action``
    (int32, -1 at the start), ``ranges`` (float32 ``[n_rays]``, the sensor
    reading at this pose, kept so that a colliding step, which does not move,
    need not sense again)."""

    x: Any
    y: Any
    theta: Any
    cos_theta: Any
    sin_theta: Any
    prev_action: Any
    ranges: Any


def _ray_degrees(spec: PointRobotSpec) -> np.ndarray:
    """Ray offsets from the heading in degrees (exact for the usual fans)."""
    half = 90.0 if spec.discretiser == "sectors" else 75.0
    return np.linspace(-half, half, spec.n_rays)


def _ray_angles(spec: PointRobotSpec) -> np.ndarray:
    return _ray_degrees(spec) * _DEG


def ray_distances(x, y, theta, angles, centers, radii, arena, max_range):
    """Exact distance along each ray to the nearest circle or wall, capped.

    Rays start at ``(x, y)`` in directions ``theta + angles``. A ray from inside
    a circle has distance 0.

    Args:
      x, y, theta: float32 scalars.
      angles: float ``[R]`` ray offsets (radians, static).
      centers: float ``[K, 2]``; radii: ``[K]``; arena: ``[2]``.
      max_range: float.

    Returns:
      float32 ``[R]``.
    """
    return _rays(x, y, jnp.cos(theta), jnp.sin(theta), angles, centers, radii, arena, max_range)


def _rays(x, y, cos_t, sin_t, angles, centers, radii, arena, max_range):
    """:func:`ray_distances` from the heading's cosine and sine.

    Speed notes (XLA:CPU): the ray directions are the heading rotated by the
    static offsets, so no transcendental function is evaluated per ray (XLA
    calls libm's ``sincosf`` for each, which dominated the step); and the loop
    over circles is unrolled in Python (K is static) so that each circle's
    test is elementwise over rays and agents and the nearest hit is a chain
    of minima, which XLA vectorises (a reduction over a short minor axis it
    would emit as a scalar loop).
    """
    ca = jnp.asarray(np.cos(angles), jnp.float32)
    sa = jnp.asarray(np.sin(angles), jnp.float32)
    ux = cos_t * ca - sin_t * sa
    uy = sin_t * ca + cos_t * sa
    best = jnp.full(ux.shape, max_range, jnp.float32)
    for k in range(centers.shape[0]):
        # |p + t u - c|^2 = r^2: t = b -+ sqrt(b^2 - c0), b = u.(c - p)
        dx = centers[k, 0] - x
        dy = centers[k, 1] - y
        c0 = dx * dx + dy * dy - radii[k] * radii[k]
        b = ux * dx + uy * dy
        disc = b * b - c0
        t_near = b - jnp.sqrt(jnp.maximum(disc, 0.0))
        hit = jnp.where(c0 <= 0.0, 0.0, jnp.where((disc >= 0.0) & (t_near >= 0.0), t_near, max_range))
        best = jnp.minimum(best, hit)
    # walls of [0, W] x [0, H]: the exit distance along u (a zero component
    # divides by zero only in the branch not taken)
    w, h = arena[0], arena[1]
    tx = jnp.where(ux > 0, (w - x) / ux, jnp.where(ux < 0, -x / ux, jnp.inf))
    ty = jnp.where(uy > 0, (h - y) / uy, jnp.where(uy < 0, -y / uy, jnp.inf))
    t_wall = jnp.maximum(jnp.minimum(tx, ty), 0.0)
    return jnp.minimum(best, t_wall).astype(jnp.float32)


def _segment_collides(x0, y0, x1, y1, centers, radii, arena, clearance):
    """Whether the segment (x0,y0)-(x1,y1) comes within ``clearance`` of a circle
    or a wall (its distance to a circle's boundary, or to a wall, below
    ``clearance``), tested on squared distances (no square roots; unrolled over
    circles)."""
    sx, sy = x1 - x0, y1 - y0
    length2 = jnp.maximum(sx * sx + sy * sy, 1e-12)
    hit = (jnp.minimum(x0, x1) < clearance) | (jnp.minimum(y0, y1) < clearance)
    hit |= (arena[0] - jnp.maximum(x0, x1) < clearance) | (arena[1] - jnp.maximum(y0, y1) < clearance)
    for k in range(centers.shape[0]):
        px = centers[k, 0] - x0
        py = centers[k, 1] - y0
        t = jnp.clip((px * sx + py * sy) / length2, 0.0, 1.0)
        qx, qy = t * sx - px, t * sy - py
        reach = radii[k] + clearance
        hit |= qx * qx + qy * qy < reach * reach
    return hit


@dataclasses.dataclass(frozen=True)
class PointRobot:
    """A point robot among circles; see the module docstring for the full spec.

    Observation: int32 state index in ``[0, num_states)`` (216 for
    ``sectors``, all reachable; 144 for ``lidar``, of which 100 can occur:
    see the module docstring and :meth:`state_components`). Actions:
    ``action_names``. ``step``
    returns ``(obs, state, reward, terminated, truncated, info)`` with
    ``truncated`` always False (the horizon is the trainer's) and
    :class:`jaxqnav.envs.grid.StepInfo` info (``success``: target reached).
    """

    spec: PointRobotSpec = PointRobotSpec()
    name: str = "PointRobot"

    # ----------------------------------------------------------------- sizes
    @property
    def num_states(self) -> int:
        return 216 if self.spec.discretiser == "sectors" else 144

    @property
    def num_actions(self) -> int:
        return 5 if self.spec.actions == "rotate5" else 3

    @property
    def action_names(self) -> tuple[str, ...]:
        return ROTATE5 if self.spec.actions == "rotate5" else VW3

    @property
    def ray_angles(self) -> np.ndarray:
        return _ray_angles(self.spec)

    def state_components(self, index: int) -> dict:
        """The named parts of a state index (host-side, for labels and tests).

        ``sectors``: ``{"left", "front", "right"}`` classes (0 far, 1 middle,
        2 near) and ``"target"`` (the sector name, ``NVB`` ... ``PVB``);
        ``lidar``: ``{"x1", "x2", "x3", "x4"}``.
        """
        index = int(index)
        if not 0 <= index < self.num_states:
            raise ValueError(f"index: must be in [0, {self.num_states}), got {index}")
        if self.spec.discretiser == "sectors":
            classes, sector = divmod(index, 8)
            left, rest = divmod(classes, 9)
            front, right = divmod(rest, 3)
            return {"left": left, "front": front, "right": right, "target": ANGLE_SECTORS[sector]}
        x12, x34 = divmod(index, 16)
        x1, x2 = divmod(x12, 3)
        x3, x4 = divmod(x34, 4)
        return {"x1": x1, "x2": x2, "x3": x3, "x4": x4}

    # ---------------------------------------------------------------- params
    def make_params(self, **values) -> PointRobotParams:
        """Validated params from Python values (the public boundary)."""
        spec = self.spec
        fields = {f.name for f in dataclasses.fields(PointRobotParams)}
        unknown = set(values) - fields
        if unknown:
            raise ValueError(f"unknown point-robot parameter(s) {sorted(unknown)}; valid: {sorted(fields)}")
        defaults = PointRobotParams(arena=None, start=None, start_heading=0.0, target=None, centers=None,
                                    radii=None)
        v = {f: values.get(f, getattr(defaults, f)) for f in fields}
        for name, size in (("arena", 2), ("start", 2), ("target", 2)):
            if v[name] is None:
                raise ValueError(f"{name}: required ({size} numbers)")
            arr = np.asarray(v[name], np.float64)
            if arr.shape != (size,) or not np.isfinite(arr).all():
                raise ValueError(f"{name}: must be {size} finite numbers, got {v[name]!r}")
            v[name] = arr
        w, h = v["arena"]
        if w <= 0 or h <= 0:
            raise ValueError(f"arena: width and height must be > 0, got {tuple(v['arena'])}")
        centers = np.zeros((0, 2)) if v["centers"] is None else np.asarray(v["centers"], np.float64).reshape(-1, 2)
        radii = np.zeros((0,)) if v["radii"] is None else np.asarray(v["radii"], np.float64).reshape(-1)
        if centers.shape[0] != spec.n_obstacles or radii.shape[0] != spec.n_obstacles:
            raise ValueError(f"centers/radii: expected {spec.n_obstacles} circles (spec.n_obstacles), got "
                             f"{centers.shape[0]} centres and {radii.shape[0]} radii")
        if np.any(radii < 0) or not np.isfinite(radii).all():
            raise ValueError(f"radii: must be finite and >= 0, got min {radii.min() if len(radii) else None}")
        v["centers"], v["radii"] = centers, radii
        for name in ("start", "target"):
            px, py = v[name]
            if not (0 <= px <= w and 0 <= py <= h):
                raise ValueError(f"{name}: {tuple(v[name])} is outside the arena [0, {w}] x [0, {h}]")
        scalars = ("start_heading", "step_length", "turn_large", "turn_small", "v_forward", "v_turn", "omega", "dt",
                   "sensor_range", "d_safe", "d_min", "lidar_range", "lidar_collision", "lidar_collision_edge_weight",
                   "r2_edge_weight", "r2_sign", "collision_distance", "target_radius", "r0", "reward_step",
                   "reward_rotate", "reward_goal", "reward_collision")
        for name in scalars:
            try:
                v[name] = float(v[name])
            except (TypeError, ValueError):
                raise ValueError(f"{name}: must be a number, got {v[name]!r}") from None
            if not math.isfinite(v[name]):
                raise ValueError(f"{name}: must be finite, got {v[name]!r}")
        for name in ("dt", "step_length", "sensor_range", "lidar_range", "target_radius"):
            if v[name] <= 0:
                raise ValueError(f"{name}: must be > 0, got {v[name]}")
        for name in ("d_min", "collision_distance", "lidar_collision"):
            if v[name] < 0:
                raise ValueError(f"{name}: must be >= 0, got {v[name]}")
        if v["r2_sign"] not in (1.0, -1.0):
            raise ValueError(f"r2_sign: must be +1 (reward moving away from obstacles) or -1 (eq. (6) as printed), "
                             f"got {v['r2_sign']}")
        if v["lidar_collision_edge_weight"] < 1:
            raise ValueError(f"lidar_collision_edge_weight: must be >= 1 (the weights grow from 1 ahead), got "
                             f"{v['lidar_collision_edge_weight']}")
        if not 0 <= v["r2_edge_weight"] <= 1:
            raise ValueError(f"r2_edge_weight: must be in [0, 1] (the weights fall from 1 ahead), got "
                             f"{v['r2_edge_weight']}")
        if v["d_min"] >= v["d_safe"]:
            raise ValueError(f"d_min: must be below d_safe, got d_min={v['d_min']}, d_safe={v['d_safe']}")
        for name, size in (("r_distance", 3), ("r_angle", 4)):
            arr = np.asarray(v[name], np.float64)
            if arr.shape != (size,) or not np.isfinite(arr).all():
                raise ValueError(f"{name}: must be {size} finite numbers, got {v[name]!r}")
            v[name] = arr
        clear = v["collision_distance"]
        for name in ("start", "target") if spec.task == "goal" else ("start",):
            p = v[name]
            if len(radii):
                gap = np.hypot(centers[:, 0] - p[0], centers[:, 1] - p[1]) - radii
                if gap.min() <= clear:
                    i = int(np.argmin(gap))
                    raise ValueError(f"centers: circle {i} (centre {tuple(centers[i])}, radius {radii[i]}) "
                                     f"overlaps the {name} {tuple(p)} (clearance {clear})")
        return PointRobotParams(**{k: jnp.asarray(val, jnp.float32) for k, val in v.items()})

    def validate_params(self, params: PointRobotParams) -> None:
        """Re-check concrete, unbatched params (see :meth:`make_params`)."""
        leaves = jax.tree.leaves(params)
        if any(isinstance(x, jax.core.Tracer) for x in leaves) or np.ndim(params.start) != 1:
            return
        self.make_params(**{f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)})

    # ----------------------------------------------------------------- sensing
    def _target_sector(self, x, y, cos_t, sin_t, params):
        """Sector of the target seen from the robot: 0..7 = NVB, NB, NS, NVS
        (left, from behind to ahead), PVS, PS, PB, PVB (right, from ahead to
        behind), 45 degrees each; computed from the target's coordinates in
        the robot frame by comparisons (no arctangent)."""
        dx, dy = params.target[0] - x, params.target[1] - y
        lx = dx * cos_t + dy * sin_t
        ly = -dx * sin_t + dy * cos_t
        left = jnp.where(lx < -ly, 0, jnp.where(lx < 0, 1, jnp.where(lx < ly, 2, 3)))
        right = jnp.where(lx >= -ly, 4, jnp.where(lx >= 0, 5, jnp.where(lx >= ly, 6, 7)))
        return jnp.where(ly > 0, left, right).astype(jnp.int32)

    def _observe(self, x, y, cos_t, sin_t, ranges, params) -> jax.Array:
        if self.spec.discretiser == "sectors":
            degrees = _ray_degrees(self.spec)
            left, right = degrees >= SECTOR_EDGE, degrees <= -SECTOR_EDGE
            front = ~left & ~right
            classes = []
            for mask in (left, front, right):
                d = _min_over(ranges, mask)
                classes.append(jnp.where(d > params.d_safe, 0, jnp.where(d < params.d_min, 2, 1)))
            sector = self._target_sector(x, y, cos_t, sin_t, params)
            return ((classes[0] * 3 + classes[1]) * 3 + classes[2]) * 8 + sector
        within = ranges <= params.lidar_range
        degrees = _ray_degrees(self.spec)
        # the centre ray belongs to both sides (a mirrored scene swaps them)
        left, right = degrees >= 0, degrees <= 0
        parts = []
        for side in (left, right):
            d = _min_over(jnp.where(within, ranges, jnp.inf), side)
            parts.append(jnp.where(d <= params.d_min, 0, jnp.where(d <= params.d_safe, 1, 2)))
        off = np.abs(degrees)
        first, second = LIDAR_SEGMENT_EDGES
        for side in (left, right):
            seg = [_any_over(within, side & (off >= lo) & (off < hi))
                   for lo, hi in ((0.0, first), (first, second), (second, np.inf))]
            parts.append(jnp.where(seg[0], 0, jnp.where(seg[1], 1, jnp.where(seg[2], 2, 3))))
        x1, x2, x3, x4 = parts
        return (((x1 * 3 + x2) * 4 + x3) * 4 + x4).astype(jnp.int32)

    def _spread(self, ranges, params):
        """Seed 001's weighted distance sum ``sum_i u_i min(d_i, lidar_range)``."""
        slope = (1.0 - params.r2_edge_weight) / (75 * _DEG)
        total = jnp.float32(0.0)
        for i, a in enumerate(np.abs(self.ray_angles)):
            total = total + (1.0 - slope * np.float32(a)) * jnp.minimum(ranges[i], params.lidar_range)
        return total

    def _weighted_min(self, ranges, params):
        """Seed 001's eq. (8): ``min_i w_i d_i``."""
        slope = (params.lidar_collision_edge_weight - 1.0) / (75 * _DEG)
        out = jnp.float32(jnp.inf)
        for i, a in enumerate(np.abs(self.ray_angles)):
            out = jnp.minimum(out, (1.0 + slope * np.float32(a)) * ranges[i])
        return out

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array, params: PointRobotParams):
        """The robot at the start pose (the layout is in params; ``key`` unused)."""
        del key
        x, y, theta = params.start[0], params.start[1], params.start_heading
        c, s = jnp.cos(theta), jnp.sin(theta)
        ranges = _rays(x, y, c, s, self.ray_angles, params.centers, params.radii, params.arena, params.sensor_range)
        state = PointRobotState(x=x, y=y, theta=theta, cos_theta=c, sin_theta=s, prev_action=jnp.int32(-1),
                                ranges=ranges)
        return ResetOutput(self._observe(x, y, c, s, ranges, params), state)

    def _motion(self, state, action, params):
        """New pose ``(x, y, theta, cos theta, sin theta)``.

        The heading's cosine and sine are the old ones rotated by the turn
        (whose cosine and sine depend on params only, so XLA computes them
        once, outside the loop) and renormalised: a step evaluates no
        trigonometric function (XLA:CPU calls libm's ``sincosf`` per element,
        which dominated the step).
        """
        if self.spec.actions == "rotate5":
            turns = jnp.stack([params.turn_large, params.turn_small, jnp.float32(0.0), -params.turn_small,
                               -params.turn_large])
            step = jnp.where(action == STEP_FORWARD, params.step_length, 0.0)
            turn = pick(turns, action)
            cos_turn, sin_turn = pick(jnp.cos(turns), action), pick(jnp.sin(turns), action)
            x, y = state.x + step * state.cos_theta, state.y + step * state.sin_theta
        else:
            omegas = jnp.stack([jnp.float32(0.0), params.omega, -params.omega])
            turn = pick(omegas, action) * params.dt
            cos_turn = pick(jnp.cos(omegas * params.dt), action)
            sin_turn = pick(jnp.sin(omegas * params.dt), action)
        c = state.cos_theta * cos_turn - state.sin_theta * sin_turn
        s = state.sin_theta * cos_turn + state.cos_theta * sin_turn
        norm = jnp.sqrt(c * c + s * s)
        c, s = c / norm, s / norm
        theta = _wrap(state.theta + turn)
        if self.spec.actions == "vw3":
            v = jnp.where(action == VW_FORWARD, params.v_forward, params.v_turn)
            w = pick(jnp.stack([jnp.float32(0.0), params.omega, -params.omega]), action)
            straight = action == VW_FORWARD
            radius = v / jnp.where(straight, 1.0, w)
            x = jnp.where(straight, state.x + v * params.dt * state.cos_theta, state.x + radius * (s - state.sin_theta))
            y = jnp.where(straight, state.y + v * params.dt * state.sin_theta, state.y - radius * (c - state.cos_theta))
        return x, y, theta, c, s

    def step(self, key: jax.Array, state: PointRobotState, action: jax.Array, params: PointRobotParams):
        """One action (see the module docstring). ``key`` is unused: the
        dynamics are deterministic given the layout."""
        del key
        spec = self.spec
        x, y, theta, c, s = self._motion(state, action, params)
        collision = _segment_collides(state.x, state.y, x, y, params.centers, params.radii, params.arena,
                                      params.collision_distance)
        # computed once (its many consumers would each recompute the rays; see _fusion)
        ranges_new = materialize_nonnegative(_rays(x, y, c, s, self.ray_angles, params.centers, params.radii,
                                                   params.arena, params.sensor_range))
        if spec.task == "avoid":
            collision = collision | (self._weighted_min(ranges_new, params) < params.lidar_collision)
        collision = materialize(collision.astype(jnp.int32)).astype(bool)
        # a colliding robot does not move (goal task: back to the start)
        if spec.task == "goal":
            _, start = self.reset(None, params)  # depends on params only: XLA hoists it out of the loop
        else:
            start = state
        pose = (x, y, theta, c, s, ranges_new)
        fallback = (start.x, start.y, start.theta, start.cos_theta, start.sin_theta, start.ranges)
        nx, ny, nth, nc, ns, ranges = (jnp.where(collision, a, b) for a, b in zip(fallback, pose))
        nx, ny = materialize_nonnegative(nx), materialize_nonnegative(ny)  # inside the arena
        obs = self._observe(nx, ny, nc, ns, ranges, params)

        if spec.task == "goal":
            tx, ty = params.target[0] - x, params.target[1] - y
            dist = jnp.sqrt(tx * tx + ty * ty)
            success = ~collision & (dist < params.target_radius)
            # discrete rewards of the new state, plus eq. (10): R0 Step cos(a_t) / d_t
            # with Step cos(a_t) = (move . direction to the target) / |direction|
            near = self._nearest_class(ranges, params)
            sector = self._target_sector(x, y, c, s, params)
            angle_bin = jnp.where(sector < 4, 3 - sector, sector - 4)
            gx, gy = params.target[0] - state.x, params.target[1] - state.y
            along = ((x - state.x) * gx + (y - state.y) * gy) / jnp.maximum(jnp.sqrt(gx * gx + gy * gy), 1e-6)
            continuous = params.r0 * along / jnp.maximum(dist, 1e-3)
            reward = pick(params.r_distance, near) + pick(params.r_angle, angle_bin) + continuous + params.reward_step
            if spec.actions == "rotate5":
                reward = jnp.where(action == STEP_FORWARD, reward, reward + params.reward_rotate)
            reward = jnp.where(success, reward + params.reward_goal, reward)
            reward = jnp.where(collision, params.reward_collision, reward)
            terminated = success
        else:
            r1 = jnp.where(action == VW_FORWARD, 0.2, -0.2)
            change = self._spread(ranges, params) - self._spread(state.ranges, params)
            r2 = jnp.where(params.r2_sign * change > 0, 0.2, -0.2)  # eq. (6), sign: module docstring
            flip = (((action == VW_LEFT) & (state.prev_action == VW_RIGHT))
                    | ((action == VW_RIGHT) & (state.prev_action == VW_LEFT)))
            r3 = jnp.where(flip, -0.8, 0.0)
            reward = jnp.where(collision, params.reward_collision, r1 + r2 + r3)
            success = jnp.bool_(False)
            terminated = collision
        new_state = PointRobotState(x=nx, y=ny, theta=nth, cos_theta=nc, sin_theta=ns,
                                    prev_action=jnp.asarray(action, jnp.int32), ranges=ranges)
        info = StepInfo(collision=collision, success=success)
        return StepOutput(obs, new_state, reward.astype(jnp.float32), terminated, jnp.bool_(False), info)

    def _nearest_class(self, ranges, params):
        """The class of the nearest reading (0 far, 1 middle, 2 near)."""
        d = _min_over(ranges, np.ones(ranges.shape[-1], bool))
        return jnp.where(d > params.d_safe, 0, jnp.where(d < params.d_min, 2, 1))


def _wrap(theta):
    return jnp.mod(theta + jnp.pi, 2 * jnp.pi) - jnp.pi


def _min_over(values, mask):
    """Minimum of ``values [R]`` over the static boolean ``mask`` (inf if empty),
    unrolled: elementwise over a batch (see :func:`_rays`)."""
    out = jnp.float32(jnp.inf)
    for i in np.flatnonzero(np.asarray(mask)):
        out = jnp.minimum(out, values[int(i)])
    return out


def _any_over(flags, mask):
    out = jnp.bool_(False)
    for i in np.flatnonzero(np.asarray(mask)):
        out = out | flags[int(i)]
    return out


# ------------------------------------------------------------------ layouts
def random_layout(key: jax.Array, n: int, arena, radius_range=(1.0, 2.5), keep_clear=(), clearance: float = 1.0,
                  candidates_per_circle: int = 16, block_segment=None, n_blocking: int = 0):
    """K random circles inside the arena that keep the given points clear.

    Centres are uniform in the arena (at least one radius from the walls),
    radii uniform in ``radius_range``; a candidate is kept when every point of
    ``keep_clear`` is more than ``radius + clearance`` from its centre. Draws
    ``candidates_per_circle * n`` candidates and keeps the first n valid ones
    (circles may overlap each other). Pure JAX, vmappable over keys.

    With ``block_segment = (p, q)`` and ``n_blocking = m > 0``, the first m
    circles are centred on the straight segment from p to q (uniformly along
    it, subject to the same tests), so that segment is blocked m times, as
    seed 000's figures put circles across the straight route from start to
    target; the other ``n - m`` circles are drawn as above. ``n_blocking = 0``
    draws exactly the layout it draws without these arguments.

    Returns:
      ``(centers [n, 2], radii [n])`` float32; if fewer than n candidates were
      valid, the missing circles get radius 0 at the arena's corner (0, 0).
    """
    if isinstance(n_blocking, bool) or not isinstance(n_blocking, (int, np.integer)) or not 0 <= n_blocking <= n:
        raise ValueError(f"n_blocking: must be an integer in [0, n = {n}], got {n_blocking!r}")
    if n_blocking and block_segment is None:
        raise ValueError("block_segment: required (two points) when n_blocking > 0")
    if n_blocking == 0:
        return _free_circles(key, n, arena, radius_range, keep_clear, clearance, candidates_per_circle)
    key_free, key_block = jax.random.split(key)
    p, q = (jnp.asarray(v, jnp.float32) for v in block_segment)
    m = max(1, candidates_per_circle * n_blocking)
    k_r, k_t = jax.random.split(key_block)
    lo, hi = radius_range
    radii = jax.random.uniform(k_r, (m,), minval=lo, maxval=hi)
    t = jax.random.uniform(k_t, (m,))
    cx, cy = p[0] + t * (q[0] - p[0]), p[1] + t * (q[1] - p[1])
    ok = (cx >= radii) & (cx <= arena[0] - radii) & (cy >= radii) & (cy <= arena[1] - radii)
    blocking = _keep_first(n_blocking, cx, cy, radii, ok, keep_clear, clearance)
    free = _free_circles(key_free, n - n_blocking, arena, radius_range, keep_clear, clearance,
                         candidates_per_circle)
    return jnp.concatenate([blocking[0], free[0]]), jnp.concatenate([blocking[1], free[1]])


def _free_circles(key, n, arena, radius_range, keep_clear, clearance, candidates_per_circle):
    m = max(1, candidates_per_circle * n)
    k_r, k_x, k_y = jax.random.split(key, 3)
    lo, hi = radius_range
    radii = jax.random.uniform(k_r, (m,), minval=lo, maxval=hi)
    cx = radii + jax.random.uniform(k_x, (m,)) * (arena[0] - 2 * radii)
    cy = radii + jax.random.uniform(k_y, (m,)) * (arena[1] - 2 * radii)
    return _keep_first(n, cx, cy, radii, jnp.ones((m,), bool), keep_clear, clearance)


def _keep_first(n, cx, cy, radii, ok, keep_clear, clearance):
    """The first n candidates that pass ``ok`` and keep ``keep_clear`` clear."""
    for p in keep_clear:
        ok &= jnp.hypot(cx - p[0], cy - p[1]) > radii + clearance
    rank = jnp.cumsum(ok) - 1
    slot = jnp.where(ok & (rank < n), rank, n)
    centers = jnp.zeros((n + 1, 2)).at[slot].set(jnp.stack([cx, cy], axis=1))[:n]
    out_r = jnp.zeros((n + 1,)).at[slot].set(radii)[:n]
    return centers.astype(jnp.float32), out_r.astype(jnp.float32)


def layout_is_feasible(params: PointRobotParams, resolution: float = 0.25) -> bool:
    """Whether a collision-free path joins start and target (host-side check on
    a grid of ``resolution``, cells free when ``collision_distance`` clear)."""
    from collections import deque

    w, h = (float(v) for v in np.asarray(params.arena))
    nx, ny = int(w / resolution) + 1, int(h / resolution) + 1
    xs = np.linspace(0, w, nx)
    ys = np.linspace(0, h, ny)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    clear = float(params.collision_distance)
    free = (gx > clear) & (gx < w - clear) & (gy > clear) & (gy < h - clear)
    for (cx, cy), r in zip(np.asarray(params.centers), np.asarray(params.radii)):
        free &= np.hypot(gx - cx, gy - cy) - r > clear
    s = (int(round(float(params.start[0]) / resolution)), int(round(float(params.start[1]) / resolution)))
    t = (int(round(float(params.target[0]) / resolution)), int(round(float(params.target[1]) / resolution)))
    if not (free[s] and free[t]):
        return False
    seen = np.zeros_like(free)
    seen[s] = True
    queue = deque([s])
    while queue:
        i, j = queue.popleft()
        if (i, j) == t:
            return True
        for di, dj in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            a, b = i + di, j + dj
            if 0 <= a < nx and 0 <= b < ny and free[a, b] and not seen[a, b]:
                seen[a, b] = True
                queue.append((a, b))
    return False


def route_clearance(params: PointRobotParams, resolution: float = 0.25) -> float:
    """The clearance of the widest start-target route: the largest ``c`` such that a 4-connected
    path on a grid of ``resolution`` joins start and target through points at least ``c`` from
    every circle's edge and every wall (host-side; a maximin path by a best-first search, the
    grid of :func:`layout_is_feasible`). A layout is feasible for the robot when this exceeds
    ``collision_distance``; seed 000's ``d_min`` (2) is the near class's edge. 0 when start or
    target is inside a circle.
    """
    import heapq

    w, h = (float(v) for v in np.asarray(params.arena))
    nx, ny = int(w / resolution) + 1, int(h / resolution) + 1
    gx, gy = np.meshgrid(np.linspace(0, w, nx), np.linspace(0, h, ny), indexing="ij")
    clear = np.minimum(np.minimum(gx, w - gx), np.minimum(gy, h - gy))
    for (cx, cy), r in zip(np.asarray(params.centers, np.float64), np.asarray(params.radii, np.float64)):
        clear = np.minimum(clear, np.hypot(gx - cx, gy - cy) - r)
    clear = np.maximum(clear, 0.0)
    s = (int(round(float(params.start[0]) / resolution)), int(round(float(params.start[1]) / resolution)))
    t = (int(round(float(params.target[0]) / resolution)), int(round(float(params.target[1]) / resolution)))
    best = np.full((nx, ny), -1.0)
    best[s] = clear[s]
    heap = [(-clear[s], s)]
    while heap:
        neg, (i, j) = heapq.heappop(heap)
        width = -neg
        if width < best[i, j]:
            continue
        if (i, j) == t:
            return float(width)
        for a, b in ((i + 1, j), (i - 1, j), (i, j + 1), (i, j - 1)):
            if 0 <= a < nx and 0 <= b < ny:
                cand = min(width, clear[a, b])
                if cand > best[a, b]:
                    best[a, b] = cand
                    heapq.heappush(heap, (-cand, (a, b)))
    return float(best[t])


def feasible_layouts(key: jax.Array, count: int, params: PointRobotParams, radius_range=(1.0, 2.5),
                     clearance: float = 1.5, max_tries: int = 100, n_blocking: int = 0):
    """``count`` random layouts of ``params``' arena, each with a collision-free path.

    Layout ``i`` is the first feasible draw of :func:`random_layout` (keeping
    start and target ``clearance`` clear, and with ``n_blocking`` circles
    centred on the straight segment from start to target) among the keys
    ``fold_in(fold_in(key, i), j)``, ``j = 0, 1, ...``: keyed by the layout's
    index, so the first ``n`` layouts do not depend on ``count``. The number
    of circles is that of ``params.centers``.

    Returns:
      ``(centers [count, K, 2], radii [count, K])`` float32 numpy arrays, to
      pass per agent as ``swept_params`` of :func:`jaxqnav.sweeping.run_batch`.

    Raises:
      ValueError: ``count < 1``, a bad ``n_blocking``, or no feasible layout
        in ``max_tries`` draws.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count: must be an integer >= 1, got {count!r}")
    n = int(np.shape(params.centers)[0])
    draw = _layout_drawer(params, n, radius_range, clearance, n_blocking)
    centers, radii = [], []
    for i in range(count):
        for j in range(max_tries):
            c, r = (np.asarray(v) for v in draw(jax.random.fold_in(jax.random.fold_in(key, i), j)))
            if layout_is_feasible(params.replace(centers=c, radii=r)):
                break
        else:
            raise ValueError(f"feasible_layouts: no feasible layout {i} in {max_tries} draws "
                             f"({n} circles of radius {radius_range})")
        centers.append(c)
        radii.append(r)
    return np.stack(centers), np.stack(radii)


def first_feasible_layout(params: PointRobotParams, radius_range=(1.0, 2.5), clearance: float = 1.5,
                          n_blocking: int = 0, max_seeds: int = 1000):
    """The layout of the first key ``jax.random.key(seed)``, ``seed = 0, 1, ...``,
    whose :func:`random_layout` (as in :func:`feasible_layouts`) is feasible:
    how the registered ``PointRobot-*`` layouts are chosen.

    Returns:
      ``(centers [K, 2], radii [K], seed)`` as numpy arrays and the int seed.

    Raises:
      ValueError: none of ``max_seeds`` keys gives a feasible layout.
    """
    n = int(np.shape(params.centers)[0])
    # unblocked layouts are drawn eagerly, as the registered ones always were
    # (jit contracts the arithmetic differently, moving centres by ~1e-6);
    # blocked ones are compiled (half the start-up time)
    draw = _layout_drawer(params, n, radius_range, clearance, n_blocking, jit=n_blocking > 0)
    for seed in range(max_seeds):
        c, r = (np.asarray(v) for v in draw(jax.random.key(seed)))
        if n == 0 or layout_is_feasible(params.replace(centers=c, radii=r)):
            return c, r, seed
    raise ValueError(f"first_feasible_layout: no feasible layout in {max_seeds} keys ({n} circles, "
                     f"n_blocking={n_blocking})")


def _layout_drawer(params, n, radius_range, clearance, n_blocking, jit=True):
    start, target = np.asarray(params.start, np.float32), np.asarray(params.target, np.float32)
    arena = np.asarray(params.arena, np.float32)
    if isinstance(n_blocking, bool) or not isinstance(n_blocking, (int, np.integer)) or not 0 <= n_blocking <= n:
        raise ValueError(f"n_blocking: must be an integer in [0, {n}] (the number of circles), got {n_blocking!r}")
    def draw(k):
        return random_layout(k, n, arena, radius_range, keep_clear=(start, target), clearance=clearance,
                             block_segment=(start, target), n_blocking=n_blocking)

    return jax.jit(draw) if jit else draw
