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
  sectors of the 180 degrees ahead, each classed far (> ``d_safe``), middle or
  near (< ``d_min``), times 8 sectors of 45 degrees for the angle from the
  heading to the target (NVB, NB, NS, NVS on the left, PVS, PS, PB, PVB on
  the right): ``27 * 8 = 216`` states.
* ``discretiser="lidar"`` (seed 001): within ``[-75, 75]`` degrees and
  ``lidar_range`` (1 m), ``x1, x2`` = distance bin (up to 0.4, 0.7, beyond) of
  the closest obstacle on the left / right, ``x3, x4`` = where it is on that
  side: 0 if within the first third (0-25 degrees from the heading), else 1
  if within the second (25-50), else 2 if only in the outer third (50-75),
  else 3 (out of reach): the paper's priority order; its third label, "covers
  the entire front area", cannot occur under that order, so the outer third
  is our reading (chosen here). ``3 * 3 * 4 * 4 = 144`` states.
* ``actions="rotate5"`` (seed 000): 0 rotate +45 deg, 1 rotate +15 deg, 2
  forward ``step_length``, 3 rotate -15 deg, 4 rotate -45 deg (rotations in
  place). ``actions="vw3"`` (seed 001): 0 forward (v=0.9 m/s, w=0), 1 left
  (v=0.6, w=+0.7 rad/s), 2 right (v=0.6, w=-0.7), integrated exactly over
  ``dt`` seconds (a circular arc).
* ``task="goal"`` (seed 000): reach the target; a collision sends the robot
  back to the start (the episode goes on); reaching the target ends it.
  ``task="avoid"`` (seed 001): roam without collision; a collision ends the
  episode with ``reward_collision`` (-100).

Collisions: a move collides when the straight segment from the old to the
new position comes within ``collision_distance`` of a circle or a wall (for
``vw3`` arcs, the chord; arcs are short). For the avoid task, also when the
weighted minimum LIDAR distance after the move, ``min_i w_i d_i`` with
``w_i = 1 + |angle_i| / 75 deg`` (chosen here: 1 ahead, 2 at the edges), is
below ``lidar_collision`` (0.14 m). A colliding robot does not move (goal
task: it is then put back at the start), so it never ends a step inside an
obstacle or outside the arena.

Rewards (goal task, seed 000; its equations (8)-(9) are lost, so the
discrete values are chosen here and are traced params): ``r_distance[class]``
for the nearest sector's class (far, middle, near = 0, -0.2, -1) plus
``r_angle[k]`` for the target angle ``|a| in [45k, 45(k+1))`` degrees (0,
-0.05, -0.1, -0.2), plus the continuous ``R0 * Step * cos(a_t) / d_t`` (eq. 10:
``Step`` the distance moved, ``a_t`` the angle between the move and the
target, ``d_t`` the distance to the target after the move; ``R0 = 5``
chosen); a collision gives ``reward_collision`` (-5, chosen) instead, and
reaching the target adds ``reward_goal`` (+10, chosen). No discrete reward
is positive: a state the robot can hold by rotating in place is otherwise
farmed (with ``r_angle[0] = +0.2``, 113 of 200 agents on random layouts
learned to spin at the start facing the target for +0.2 a step). Even so the
discrete penalties near obstacles, under discounting and the aliasing of 216
states, can make standing still (reward 0) look better than a detour: see
``experiments/seed000_point_robot.py``.

Rewards (avoid task, seed 001): ``r1 + r2 + r3`` with ``r1 = +0.2`` for the
straight action, ``-0.2`` for a turn; ``r2 = +0.2`` when the weighted sum of
the LIDAR distances ``sum_i u_i d_i`` (``u_i = 1 - 0.5 |angle_i| / 75 deg``,
highest ahead: chosen here) grew, i.e. the robot moved away from obstacles,
else ``-0.2``; ``r3 = -0.8`` for a left turn right after a right turn or vice
versa, else 0; a collision gives -100 and ends the episode.

Everything marked "chosen here" is a traced param of :class:`PointRobotParams`.
The environment has no time limit; the horizon belongs to the trainer.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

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
    "feasible_layouts",
    "ray_distances",
]

DISCRETISERS = ("sectors", "lidar")
ACTION_SETS = ("rotate5", "vw3")
TASKS = ("goal", "avoid")
ROTATE5 = ("rotate_left_45", "rotate_left_15", "forward", "rotate_right_15", "rotate_right_45")
VW3 = ("forward", "turn_left", "turn_right")
ANGLE_SECTORS = ("NVB", "NB", "NS", "NVS", "PVS", "PS", "PB", "PVB")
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
      target: float32 ``[2]`` target position (goal task).
      centers: float32 ``[K, 2]``; radii: float32 ``[K]``.
      step_length: forward step of ``rotate5`` (seed 000: STEP = 1).
      turn_large, turn_small: rotations of ``rotate5`` (radians; 45, 15 deg).
      v_forward, v_turn, omega, dt: ``vw3`` velocities (m/s, rad/s) and time
        step (s; dt = 0.25 chosen here).
      sensor_range: maximum range of the rays.
      d_safe, d_min: seed 000's distance classes (far above d_safe, near below
        d_min; chosen here).
      lidar_range: seed 001's state range (1 m); lidar_collision: 0.14 m.
      collision_distance: closest approach of the robot to a circle or wall.
      target_radius: the target counts as reached within this distance.
      r_distance: float32 ``[3]`` seed 000 rewards for far, middle, near.
      r_angle: float32 ``[4]`` seed 000 rewards for |target angle| in 45 deg bins.
      r0: seed 000's continuous reward scale R0.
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
    dt: Any = 0.25
    sensor_range: Any = 10.0
    d_safe: Any = 5.0
    d_min: Any = 2.0
    lidar_range: Any = 1.0
    lidar_collision: Any = 0.14
    collision_distance: Any = 0.5
    target_radius: Any = 1.5
    r_distance: Any = (0.0, -0.2, -1.0)
    r_angle: Any = (0.0, -0.05, -0.1, -0.2)
    r0: Any = 5.0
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


def _ray_angles(spec: PointRobotSpec) -> np.ndarray:
    half = 90.0 if spec.discretiser == "sectors" else 75.0
    return np.linspace(-half, half, spec.n_rays) * _DEG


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
    or a wall: :func:`_segment_clearance` ``< clearance``, tested on squared
    distances (no square roots)."""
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


def _segment_clearance(x0, y0, x1, y1, centers, radii, arena):
    """Smallest distance from the segment (x0,y0)-(x1,y1) to any circle's boundary
    (negative when it enters one) and to the walls (unrolled over circles)."""
    sx, sy = x1 - x0, y1 - y0
    length2 = jnp.maximum(sx * sx + sy * sy, 1e-12)
    wall = jnp.minimum(jnp.minimum(jnp.minimum(x0, x1), jnp.minimum(y0, y1)),
                       jnp.minimum(arena[0] - jnp.maximum(x0, x1), arena[1] - jnp.maximum(y0, y1)))
    best = wall
    for k in range(centers.shape[0]):
        px = centers[k, 0] - x0
        py = centers[k, 1] - y0
        t = jnp.clip((px * sx + py * sy) / length2, 0.0, 1.0)
        qx, qy = t * sx - px, t * sy - py
        best = jnp.minimum(best, jnp.sqrt(qx * qx + qy * qy) - radii[k])
    return best


@dataclasses.dataclass(frozen=True)
class PointRobot:
    """A point robot among circles; see the module docstring for the full spec.

    Observation: int32 state index in ``[0, num_states)`` (216 for
    ``sectors``, 144 for ``lidar``). Actions: ``action_names``. ``step``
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
                   "sensor_range", "d_safe", "d_min", "lidar_range", "lidar_collision", "collision_distance",
                   "target_radius", "r0", "reward_goal", "reward_collision")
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
    def ranges(self, state: PointRobotState, params: PointRobotParams) -> jax.Array:
        """float32 ``[n_rays]`` sensor distances from the current pose."""
        return state.ranges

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
        angles = self.ray_angles
        if self.spec.discretiser == "sectors":
            left = angles >= 30 * _DEG - 1e-6
            right = angles <= -30 * _DEG + 1e-6
            front = ~left & ~right
            classes = []
            for mask in (left, front, right):
                d = _min_over(ranges, mask)
                classes.append(jnp.where(d > params.d_safe, 0, jnp.where(d < params.d_min, 2, 1)))
            sector = self._target_sector(x, y, cos_t, sin_t, params)
            return ((classes[0] * 3 + classes[1]) * 3 + classes[2]) * 8 + sector
        within = ranges <= params.lidar_range
        left = angles >= 0
        parts = []
        for side in (left, ~left):
            d = _min_over(jnp.where(within, ranges, jnp.inf), side)
            parts.append(jnp.where(d <= 0.4, 0, jnp.where(d <= 0.7, 1, 2)))
        off = np.abs(angles) / _DEG
        for side in (left, ~left):
            seg = [_any_over(within, side & (off >= lo) & (off < hi))
                   for lo, hi in ((0.0, 25.0), (25.0, 50.0), (50.0, 75.0 + 1e-6))]
            parts.append(jnp.where(seg[0], 0, jnp.where(seg[1], 1, jnp.where(seg[2], 2, 3))))
        x1, x2, x3, x4 = parts
        return (((x1 * 3 + x2) * 4 + x3) * 4 + x4).astype(jnp.int32)

    def _spread(self, ranges, params):
        weights = 1.0 - 0.5 * np.abs(self.ray_angles) / (75 * _DEG)
        total = jnp.float32(0.0)
        for i, w in enumerate(weights):
            total = total + jnp.float32(w) * jnp.minimum(ranges[i], params.lidar_range)
        return total

    def _weighted_min(self, ranges):
        weights = 1.0 + np.abs(self.ray_angles) / (75 * _DEG)
        return _min_over(ranges * jnp.asarray(weights, jnp.float32), np.ones(len(weights), bool))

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
            step = jnp.where(action == 2, params.step_length, 0.0)
            turn = _pick(turns, action)
            cos_turn, sin_turn = _pick(jnp.cos(turns), action), _pick(jnp.sin(turns), action)
            x, y = state.x + step * state.cos_theta, state.y + step * state.sin_theta
        else:
            omegas = jnp.stack([jnp.float32(0.0), params.omega, -params.omega])
            turn = _pick(omegas, action) * params.dt
            cos_turn = _pick(jnp.cos(omegas * params.dt), action)
            sin_turn = _pick(jnp.sin(omegas * params.dt), action)
        c = state.cos_theta * cos_turn - state.sin_theta * sin_turn
        s = state.sin_theta * cos_turn + state.cos_theta * sin_turn
        norm = jnp.sqrt(c * c + s * s)
        c, s = c / norm, s / norm
        theta = _wrap(state.theta + turn)
        if self.spec.actions == "vw3":
            v = jnp.where(action == 0, params.v_forward, params.v_turn)
            w = _pick(jnp.stack([jnp.float32(0.0), params.omega, -params.omega]), action)
            straight = action == 0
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
            collision = collision | (self._weighted_min(ranges_new) < params.lidar_collision)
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
            reward = _pick(params.r_distance, near) + _pick(params.r_angle, angle_bin) + continuous
            reward = jnp.where(success, reward + params.reward_goal, reward)
            reward = jnp.where(collision, params.reward_collision, reward)
            terminated = success
        else:
            r1 = jnp.where(action == 0, 0.2, -0.2)
            r2 = jnp.where(self._spread(ranges, params) > self._spread(state.ranges, params), 0.2, -0.2)
            flip = ((action == 1) & (state.prev_action == 2)) | ((action == 2) & (state.prev_action == 1))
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


def _pick(values, index):
    """``values[index]`` as a chain of selects (elementwise over a batch)."""
    out = values[0]
    for i in range(1, values.shape[0]):
        out = jnp.where(index == i, values[i], out)
    return out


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
                  candidates_per_circle: int = 16):
    """K random circles inside the arena that keep the given points clear.

    Centres are uniform in the arena (at least one radius from the walls),
    radii uniform in ``radius_range``; a candidate is kept when every point of
    ``keep_clear`` is more than ``radius + clearance`` from its centre. Draws
    ``candidates_per_circle * n`` candidates and keeps the first n valid ones
    (circles may overlap each other). Pure JAX, vmappable over keys.

    Returns:
      ``(centers [n, 2], radii [n])`` float32; if fewer than n candidates were
      valid, the missing circles get radius 0 at the arena's corner (0, 0).
    """
    m = max(1, candidates_per_circle * n)
    k_r, k_x, k_y = jax.random.split(key, 3)
    lo, hi = radius_range
    radii = jax.random.uniform(k_r, (m,), minval=lo, maxval=hi)
    cx = radii + jax.random.uniform(k_x, (m,)) * (arena[0] - 2 * radii)
    cy = radii + jax.random.uniform(k_y, (m,)) * (arena[1] - 2 * radii)
    ok = jnp.ones((m,), bool)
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


def feasible_layouts(key: jax.Array, count: int, params: PointRobotParams, radius_range=(1.0, 2.5),
                     clearance: float = 1.5, max_tries: int = 100):
    """``count`` random layouts of ``params``' arena, each with a collision-free path.

    Layout ``i`` is the first feasible draw of :func:`random_layout` (keeping
    start and target ``clearance`` clear) among the keys
    ``fold_in(fold_in(key, i), j)``, ``j = 0, 1, ...``: keyed by the layout's
    index, so the first ``n`` layouts do not depend on ``count``. The number
    of circles is that of ``params.centers``.

    Returns:
      ``(centers [count, K, 2], radii [count, K])`` float32 numpy arrays, to
      pass per agent as ``swept_params`` of :func:`jaxqnav.sweeping.run_batch`.

    Raises:
      ValueError: ``count < 1``, or no feasible layout in ``max_tries`` draws.
    """
    if isinstance(count, bool) or not isinstance(count, (int, np.integer)) or count < 1:
        raise ValueError(f"count: must be an integer >= 1, got {count!r}")
    n = int(np.shape(params.centers)[0])
    points = (np.asarray(params.start, np.float32), np.asarray(params.target, np.float32))
    draw = jax.jit(lambda k: random_layout(k, n, np.asarray(params.arena, np.float32), radius_range,
                                           keep_clear=points, clearance=clearance))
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
