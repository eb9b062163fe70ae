"""PointRobot: exact sensing vs a ray march, invariants (hypothesis), the two
discretisers, motion, rewards, layouts and bad input."""

import dataclasses
import functools
import math

import numpy as np
import jax
import jax.extend
import jax.numpy as jnp
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import jaxqnav as jq
from jaxqnav.envs import PointRobot, PointRobotParams, PointRobotSpec, random_layout
from jaxqnav.envs.contract import used_params
from jaxqnav.envs.point_robot import layout_is_feasible, ray_distances

DEG = math.pi / 180


def _march(x, y, phi, centers, radii, arena, max_range, step=1e-3):
    """Brute-force ray march: the first point inside a circle or outside the arena."""
    for k in range(int(max_range / step) + 1):
        t = k * step
        px, py = x + t * math.cos(phi), y + t * math.sin(phi)
        if not (0 <= px <= arena[0] and 0 <= py <= arena[1]):
            return t
        if any(math.hypot(px - cx, py - cy) <= r for (cx, cy), r in zip(centers, radii)):
            return t
    return max_range


@pytest.mark.slow
@settings(max_examples=30, deadline=None)
@given(x=st.floats(0.5, 9.5), y=st.floats(0.5, 7.5), theta=st.floats(-math.pi, math.pi), seed=st.integers(0, 10**6))
def test_ray_distances_equal_a_ray_march(x, y, theta, seed):
    centers, radii = random_layout(jax.random.key(seed), 6, np.array([10.0, 8.0]), (0.3, 1.2))
    angles = np.linspace(-90, 90, 7) * DEG
    got = np.asarray(ray_distances(jnp.float32(x), jnp.float32(y), jnp.float32(theta), angles, centers, radii,
                                   jnp.array([10.0, 8.0]), 6.0))
    for a, d in zip(angles, got):
        expected = _march(x, y, theta + a, np.asarray(centers), np.asarray(radii), (10.0, 8.0), 6.0)
        assert abs(d - expected) < 2e-3, (a, d, expected)


def test_ray_from_inside_a_circle_and_walls():
    centers = jnp.array([[5.0, 5.0]])
    radii = jnp.array([1.0])
    d = ray_distances(jnp.float32(5.2), jnp.float32(5.0), jnp.float32(0.0), np.array([0.0]), centers, radii,
                      jnp.array([10.0, 10.0]), 20.0)
    assert float(d[0]) == 0.0
    d = ray_distances(jnp.float32(1.0), jnp.float32(9.0), jnp.float32(math.pi / 2), np.array([0.0, -math.pi / 2]),
                      centers, radii, jnp.array([10.0, 10.0]), 20.0)
    np.testing.assert_allclose(np.asarray(d), [1.0, 9.0], atol=1e-5)


_ENVS = {name: jq.make(name) for name in ("PointRobot-Goal-30", "PointRobot-Lidar")}


@functools.lru_cache(maxsize=None)
def _rollout(name, length=60):
    env, params = _ENVS[name]

    @jax.jit
    def run(actions):
        obs, state = env.reset(jax.random.key(0), params)

        def body(s, a):
            obs, s2, r, term, _, info = env.step(jax.random.key(0), s, a, params)
            return s2, (s2.x, s2.y, obs, info.collision, term)

        _, out = jax.lax.scan(body, state, actions)
        return out

    return env, params, run


@pytest.mark.slow
@settings(max_examples=20, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(_ENVS)), actions=st.lists(st.integers(0, 4), min_size=60, max_size=60))
def test_never_inside_an_obstacle_or_outside_the_arena(name, actions):
    env, params, run = _rollout(name)
    acts = jnp.asarray(actions, jnp.int32) % env.num_actions
    xs, ys, obs, collisions, term = (np.asarray(v) for v in run(acts))
    w, h = np.asarray(params.arena)
    assert np.all((xs >= 0) & (xs <= w) & (ys >= 0) & (ys <= h))
    centers, radii = np.asarray(params.centers), np.asarray(params.radii)
    gaps = np.hypot(xs[:, None] - centers[None, :, 0], ys[:, None] - centers[None, :, 1]) - radii[None, :]
    assert np.all(gaps > 0), gaps.min()
    assert np.all((obs >= 0) & (obs < env.num_states))


def _state_at(env, params, x, y, theta):
    _, state = env.reset(jax.random.key(0), params)
    c, s = math.cos(theta), math.sin(theta)
    ranges = ray_distances(jnp.float32(x), jnp.float32(y), jnp.float32(theta), env.ray_angles, params.centers,
                           params.radii, params.arena, params.sensor_range)
    return state.replace(x=jnp.float32(x), y=jnp.float32(y), theta=jnp.float32(theta), cos_theta=jnp.float32(c),
                         sin_theta=jnp.float32(s), ranges=ranges)


def test_sectors_discretiser_is_a_bijection_onto_216_states():
    env = PointRobot(PointRobotSpec(n_obstacles=0, discretiser="sectors", n_rays=19))
    params = env.make_params(arena=(100.0, 100.0), start=(50.0, 50.0), target=(90.0, 50.0), d_safe=5.0, d_min=2.0)
    angles = env.ray_angles
    left, right = angles >= 30 * DEG - 1e-6, angles <= -30 * DEG + 1e-6
    front = ~left & ~right
    seen = {}
    dist_of_class = {0: 8.0, 1: 3.0, 2: 1.0}
    for cl in range(3):
        for cf in range(3):
            for cr in range(3):
                ranges = np.where(left, dist_of_class[cl], np.where(front, dist_of_class[cf], dist_of_class[cr]))
                for k in range(8):
                    # target direction in the middle of sector k (NVB = +157.5 deg ... PVB = -157.5 deg)
                    a = (157.5 - 45 * k) * DEG
                    tx, ty = 50 + 10 * math.cos(a), 50 + 10 * math.sin(a)
                    p = params.replace(target=jnp.array([tx, ty], jnp.float32))
                    obs = int(env._observe(jnp.float32(50.0), jnp.float32(50.0), jnp.float32(1.0), jnp.float32(0.0),
                                           jnp.asarray(ranges, jnp.float32), p))
                    assert obs == ((cl * 3 + cf) * 3 + cr) * 8 + k
                    seen[obs] = True
    assert sorted(seen) == list(range(216))


def _lidar_state_reference(degrees, ranges, lidar_range=1.0, near=0.4, middle=0.7):
    """Seed 001's eqs. (1)-(2) read from the paper, ray by ray in NumPy
    (float32 comparisons, as the sensor's): per side (left: angle >= 0, right:
    angle <= 0, the centre ray on both), the distance bin of the closest
    obstacle within reach (0 up to 40 cm, 1 up to 70 cm, else 2) and the first
    segment, in priority order, holding any obstacle within reach (0: 0-25
    degrees from the heading, 1: 25-50, 2: 50-75, 3: none)."""
    ranges = np.asarray(ranges, np.float32)
    parts = {}
    for name_d, name_p, sign in (("x1", "x3", 1), ("x2", "x4", -1)):
        seen = [i for i, a in enumerate(degrees) if sign * a >= 0 and ranges[i] <= np.float32(lidar_range)]
        d = min((ranges[i] for i in seen), default=np.float32(np.inf))
        parts[name_d] = 0 if d <= np.float32(near) else 1 if d <= np.float32(middle) else 2
        offsets = [abs(degrees[i]) for i in seen]
        parts[name_p] = (0 if any(o < 25 for o in offsets) else 1 if any(o < 50 for o in offsets)
                         else 2 if offsets else 3)
    return parts


def _lidar_index(p):
    return ((p["x1"] * 3 + p["x2"]) * 4 + p["x3"]) * 4 + p["x4"]


@functools.lru_cache(maxsize=None)
def _lidar_observe():
    env, params = _ENVS["PointRobot-Lidar"]
    one = jnp.float32(1.0), jnp.float32(0.0)
    return jax.jit(jax.vmap(lambda r: env._observe(jnp.float32(5.0), jnp.float32(5.0), *one, r, params)))


def _random_readings(n, rays=31, seed=0):
    """Sparse LIDAR readings: each ray hits with a probability drawn per
    reading (some sides see nothing), at distances that include the bin edges."""
    rng = np.random.default_rng(seed)
    values = np.array([0.13, 0.3, 0.4, 0.41, 0.55, 0.7, 0.71, 0.85, 1.0, 1.01, 2.5], np.float32)
    p_hit = rng.choice([0.03, 0.1, 0.3, 0.8], size=(n, 1))
    hit = rng.random((n, rays)) < p_hit
    return np.where(hit, rng.choice(values, size=(n, rays)), np.float32(3.5)).astype(np.float32)


def test_lidar_discretiser_equals_the_papers_rule():
    env, params = _ENVS["PointRobot-Lidar"]
    degrees = np.linspace(-75, 75, env.spec.n_rays)
    readings = _random_readings(3000)
    got = np.asarray(_lidar_observe()(jnp.asarray(readings)))
    expected = [_lidar_index(_lidar_state_reference(degrees, r)) for r in readings]
    assert np.array_equal(got, expected)
    for index in np.unique(got):
        assert _lidar_index(env.state_components(int(index))) == index


def test_lidar_state_is_mirror_symmetric():
    """A scene mirrored about the heading swaps x1 <-> x2 and x3 <-> x4 (the
    centre ray counts for both sides); readings hitting only near the centre
    are included."""
    env, _ = _ENVS["PointRobot-Lidar"]
    readings = _random_readings(2000, seed=1)
    centre = len(readings[0]) // 2
    only_centre = np.full((3, len(readings[0])), 3.5, np.float32)
    only_centre[:, centre] = [0.3, 0.6, 0.9]
    readings = np.concatenate([readings, only_centre])
    observe = _lidar_observe()
    a = np.asarray(observe(jnp.asarray(readings)))
    b = np.asarray(observe(jnp.asarray(readings[:, ::-1])))
    for i, j in zip(a, b):
        pa, pb = env.state_components(int(i)), env.state_components(int(j))
        assert (pa["x1"], pa["x2"], pa["x3"], pa["x4"]) == (pb["x2"], pb["x1"], pb["x4"], pb["x3"])
    # the centre ray alone is seen in the first segment of both sides
    for i, d in zip(a[-3:], (0, 1, 2)):
        assert env.state_components(int(i)) == {"x1": d, "x2": d, "x3": 0, "x4": 0}


def test_lidar_reaches_exactly_100_of_144_states():
    """Every side reading (a hit in segment 0, 1 or 2 at distance bin 0, 1 or 2,
    or nothing in reach) on each side gives the 100 indices with
    (x3 = 3 => x1 = 2) and (x4 = 3 => x2 = 2), counted by hand as 10 x 10; no
    random reading ever gives one of the other 44."""
    env, _ = _ENVS["PointRobot-Lidar"]
    degrees = np.linspace(-75, 75, env.spec.n_rays)
    ray_in_segment = {0: 10.0, 1: 35.0, 2: 60.0}
    distance_of_bin = {0: 0.3, 1: 0.55, 2: 0.85}
    side_readings = [None] + [(s, b) for s in range(3) for b in range(3)]
    readings = []
    for left in side_readings:
        for right in side_readings:
            r = np.full(len(degrees), 3.5, np.float32)
            for side, reading in ((1, left), (-1, right)):
                if reading is not None:
                    r[int(np.argmin(np.abs(degrees - side * ray_in_segment[reading[0]])))] = \
                        distance_of_bin[reading[1]]
            readings.append(r)
    got = set(np.asarray(_lidar_observe()(jnp.asarray(np.array(readings)))).tolist())
    by_hand = {((x1 * 3 + x2) * 4 + x3) * 4 + x4 for x1 in range(3) for x2 in range(3) for x3 in range(4)
               for x4 in range(4) if (x3 < 3 or x1 == 2) and (x4 < 3 or x2 == 2)}
    assert len(by_hand) == 100 and got == by_hand
    random = set(np.asarray(_lidar_observe()(jnp.asarray(_random_readings(3000, seed=2)))).tolist())
    assert random <= by_hand


def test_target_sector_matches_arctangent():
    env, params = _ENVS["PointRobot-Goal-30"]
    rng = np.random.default_rng(0)
    for _ in range(300):
        x, y = rng.uniform(1, 49), rng.uniform(1, 39)
        theta = rng.uniform(-math.pi, math.pi)
        a = math.atan2(30 - y, 42 - x) - theta
        a = (a + math.pi) % (2 * math.pi) - math.pi
        if min(abs(a - b * 45 * DEG) for b in range(-4, 5)) < 1e-4:
            continue  # on a boundary
        expected = min(7, int((math.pi - a) // (math.pi / 4)))
        got = int(env._target_sector(jnp.float32(x), jnp.float32(y), jnp.float32(math.cos(theta)),
                                     jnp.float32(math.sin(theta)), params))
        assert got == expected, (a / DEG, got, expected)


def test_rotate5_motion_collision_and_goal():
    env = PointRobot(PointRobotSpec(n_obstacles=1, discretiser="sectors", actions="rotate5", task="goal", n_rays=19))
    params = env.make_params(arena=(20.0, 10.0), start=(2.0, 5.0), target=(6.0, 5.0), centers=[[10.0, 5.0]],
                             radii=[1.0], step_length=1.0, target_radius=0.6, collision_distance=0.3)
    obs, s = env.reset(jax.random.key(0), params)
    step = jax.jit(env.step)
    _, s1, r, term, _, info = step(jax.random.key(0), s, 0, params)  # rotate +45
    assert float(s1.x) == 2.0 and float(s1.theta) == pytest.approx(45 * DEG)
    _, s2, *_ = step(jax.random.key(0), s1, 4, params)  # rotate -45: back to 0
    assert float(s2.theta) == pytest.approx(0.0, abs=1e-6)
    x = 2.0
    for i in range(3):
        _, s2, r, term, _, info = step(jax.random.key(0), s2, 2, params)  # forward
        x += 1.0
        assert float(s2.x) == pytest.approx(x) and not bool(info.collision)
        assert float(r) > 0  # facing the target, moving towards it, far from the circle
    _, s2, r, term, _, info = step(jax.random.key(0), s2, 2, params)  # reaches (6, 5)
    assert bool(term) and bool(info.success) and float(r) > float(params.reward_goal)
    # drive into the circle: collision, back to the start
    s3 = _state_at(env, params, 8.5, 5.0, 0.0)
    _, s4, r, term, _, info = step(jax.random.key(0), s3, 2, params)
    assert bool(info.collision) and not bool(term) and float(r) == float(params.reward_collision)
    assert (float(s4.x), float(s4.y)) == (2.0, 5.0)


def test_vw3_arc_integration_and_avoid_rewards():
    env, params = _ENVS["PointRobot-Lidar"]
    s = _state_at(env, params, 5.0, 5.0, 0.3)
    _, s1, r, term, _, info = env.step(jax.random.key(0), s, 1, params)  # left turn
    v, w, dt = 0.6, 0.7, float(params.dt)
    ex = 5.0 + v / w * (math.sin(0.3 + w * dt) - math.sin(0.3))
    ey = 5.0 - v / w * (math.cos(0.3 + w * dt) - math.cos(0.3))
    assert float(s1.x) == pytest.approx(ex, abs=1e-5) and float(s1.y) == pytest.approx(ey, abs=1e-5)
    assert float(s1.theta) == pytest.approx(0.3 + w * dt, abs=1e-6)
    # r3: a right turn right after a left one costs 0.8 more than one after a straight move
    _, _, r_flip, *_ = env.step(jax.random.key(0), s1, 2, params)
    _, _, r_plain, *_ = env.step(jax.random.key(0), s1.replace(prev_action=jnp.int32(0)), 2, params)
    assert float(r_plain) - float(r_flip) == pytest.approx(0.8)
    # head-on into a wall: collision, -100, episode ends, the robot stays
    s_wall = _state_at(env, params, 9.9, 5.0, 0.0)
    _, s2, r, term, _, info = env.step(jax.random.key(0), s_wall, 0, params)
    assert bool(info.collision) and bool(term) and float(r) == -100.0 and float(s2.x) == pytest.approx(9.9)


def _lidar_env(centers, radii, **values):
    env = PointRobot(PointRobotSpec(n_obstacles=len(radii), discretiser="lidar", actions="vw3", task="avoid",
                                    n_rays=31))
    return env, env.make_params(arena=(10.0, 10.0), start=(5.0, 5.0), target=(5.0, 5.0), centers=centers,
                                radii=radii, sensor_range=3.5, d_safe=0.7, d_min=0.4, collision_distance=0.05,
                                reward_collision=-100.0, **values)


@pytest.mark.parametrize("sign, toward, free", [(1.0, 0.2 - 0.2, 0.2 - 0.2), (-1.0, 0.2 + 0.2, 0.2 - 0.2)])
def test_r2_sign_rewards_moving_away_or_as_printed(sign, toward, free):
    """r1 + r2 of a forward step, by hand: straight at a circle 0.6 m ahead every
    reading that hits it shrinks and the rest stay capped at 1 m, so the
    weighted sum falls (r2 = -0.2 by default, +0.2 with eq. (6)'s printed
    sign); in free space no reading changes and r2 = -0.2 either way
    (W Delta d = 0 >= 0)."""
    env, params = _lidar_env([[5.8, 5.0]], [0.2], r2_sign=sign)
    _, s = env.reset(jax.random.key(0), params)
    _, _, r, term, *_ = env.step(jax.random.key(0), s, 0, params)
    assert not bool(term) and float(r) == pytest.approx(toward, abs=1e-6)
    env, params = _lidar_env([[1.0, 1.0]], [0.2], r2_sign=sign)
    _, s = env.reset(jax.random.key(0), params)
    _, _, r, *_ = env.step(jax.random.key(0), s, 0, params)
    assert float(r) == pytest.approx(free, abs=1e-6)
    _, _, r, *_ = env.step(jax.random.key(0), s, 1, params)  # a turn in free space: -0.2 - 0.2
    assert float(r) == pytest.approx(-0.4, abs=1e-6)


def test_goal_rewards_of_a_time_cost_and_of_rotating_in_place():
    """By hand, facing the target 4 units away, far from the only circle:
    forward earns R0 * 1 * cos(0) / 3 + reward_step; a 15-degree rotation
    (still within 45 degrees of the target, class far) earns reward_step +
    reward_rotate."""
    env = PointRobot(PointRobotSpec(n_obstacles=1, discretiser="sectors", actions="rotate5", task="goal", n_rays=19))
    params = env.make_params(arena=(40.0, 20.0), start=(2.0, 10.0), target=(6.0, 10.0), centers=[[30.0, 10.0]],
                             radii=[1.0], target_radius=0.6, reward_step=-0.05, reward_rotate=-0.3)
    _, s = env.reset(jax.random.key(0), params)
    _, _, r, *_ = env.step(jax.random.key(0), s, 2, params)
    assert float(r) == pytest.approx(5.0 / 3.0 - 0.05, abs=1e-5)
    _, _, r, *_ = env.step(jax.random.key(0), s, 1, params)
    assert float(r) == pytest.approx(-0.35, abs=1e-6)


# The params each spec reads, by hand from the env's docstring and code:
# always the arena, obstacles, sensing and collision; the sectors need the
# target, the LIDAR its range; rotate5 moves by step_length and two turns,
# vw3 by velocities over dt; the goal task adds its reward terms (and
# reward_rotate under rotate5), the avoid task the LIDAR reward weights.
_ALWAYS = {"arena", "start", "start_heading", "centers", "radii", "sensor_range", "collision_distance",
           "reward_collision", "d_safe", "d_min"}
_GOAL = {"target", "target_radius", "r_distance", "r_angle", "r0", "reward_step", "reward_goal"}
_AVOID = {"lidar_range", "lidar_collision", "lidar_collision_edge_weight", "r2_edge_weight", "r2_sign"}


@pytest.mark.parametrize("spec, expected", [
    (PointRobotSpec(n_obstacles=2, discretiser="sectors", actions="rotate5", task="goal", n_rays=5),
     _ALWAYS | {"target"} | {"step_length", "turn_large", "turn_small"} | _GOAL | {"reward_rotate"}),
    (PointRobotSpec(n_obstacles=2, discretiser="lidar", actions="vw3", task="avoid", n_rays=5),
     _ALWAYS | {"lidar_range"} | {"v_forward", "v_turn", "omega", "dt"} | _AVOID),
    (PointRobotSpec(n_obstacles=2, discretiser="lidar", actions="rotate5", task="goal", n_rays=5),
     _ALWAYS | {"lidar_range"} | {"step_length", "turn_large", "turn_small"} | _GOAL | {"reward_rotate"}),
    (PointRobotSpec(n_obstacles=2, discretiser="sectors", actions="vw3", task="avoid", n_rays=5),
     _ALWAYS | {"target"} | {"v_forward", "v_turn", "omega", "dt"} | _AVOID),
])
def test_used_params_are_exactly_the_fields_reset_and_step_read(spec, expected):
    env = PointRobot(spec)
    params = env.make_params(arena=(20.0, 20.0), start=(5.0, 5.0), target=(15.0, 15.0),
                             centers=[[10.0, 10.0], [3.0, 15.0]], radii=[1.0, 1.5])
    assert used_params(env, params) == expected


def registered_names():
    return [n for n in jq.registered() if n.startswith("PointRobot")]


def test_random_layout_keeps_points_clear_and_vmaps():
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(jnp.arange(8))
    arena = jnp.array([50.0, 40.0])
    pts = (jnp.array([10.0, 15.0]), jnp.array([42.0, 30.0]))

    def layouts(k):
        return (random_layout(k, 30, arena, (1.0, 2.5), pts, clearance=1.5),
                random_layout(k, 30, arena, (1.0, 2.5), pts, clearance=1.5, block_segment=pts, n_blocking=0),
                random_layout(k, 30, arena, (1.0, 2.5), pts, clearance=1.5, block_segment=pts, n_blocking=3))

    (centers, radii), same, (blocked, blocked_r) = jax.jit(jax.vmap(layouts))(keys)
    assert centers.shape == (8, 30, 2) and radii.shape == (8, 30)
    for p in pts:
        gap = np.hypot(np.asarray(centers[..., 0]) - float(p[0]), np.asarray(centers[..., 1]) - float(p[1]))
        assert np.all(gap - np.asarray(radii) > 1.5)
    assert np.all(np.asarray(radii) >= 1.0)
    # n_blocking = 0 draws the same layout; n_blocking = 3 centres 3 circles on the segment
    assert np.array_equal(np.asarray(same[0]), np.asarray(centers))
    s0, s1 = np.array([10.0, 15.0]), np.array([42.0, 30.0])
    dist = np.asarray([[_point_segment_distance(c, s0, s1) for c in layout] for layout in np.asarray(blocked)])
    assert np.all(dist[:, :3] < 1e-4) and np.all(np.asarray(blocked_r)[:, :3] >= 1.0)
    for p in pts:
        gap = np.hypot(np.asarray(blocked[..., 0]) - float(p[0]), np.asarray(blocked[..., 1]) - float(p[1]))
        assert np.all(gap - np.asarray(blocked_r) > 1.5)
    with pytest.raises(ValueError, match="n_blocking: must be an integer in"):
        random_layout(keys[0], 3, arena, n_blocking=4, block_segment=pts)
    with pytest.raises(ValueError, match="block_segment: required"):
        random_layout(keys[0], 3, arena, n_blocking=1)


def _point_segment_distance(c, p, q):
    """Exact distance from point c to the segment p-q (NumPy, float64)."""
    c, p, q = (np.asarray(v, np.float64) for v in (c, p, q))
    d = q - p
    t = np.clip(np.dot(c - p, d) / np.dot(d, d), 0.0, 1.0) if np.dot(d, d) > 0 else 0.0
    return float(np.hypot(*(p + t * d - c)))


def _segment_is_clear(p, q, params):
    """The segment p-q keeps more than collision_distance from every circle's
    boundary and from every wall (exact, NumPy)."""
    clear = float(params.collision_distance)
    w, h = (float(v) for v in np.asarray(params.arena))
    if min(p[0], q[0], p[1], q[1], w - max(p[0], q[0]), h - max(p[1], q[1])) <= clear:
        return False
    return all(_point_segment_distance(c, p, q) - r > clear
               for c, r in zip(np.asarray(params.centers), np.asarray(params.radii)))


def _witness_path(params, resolution=0.25):
    """A collision-free polyline from start to target, or None: an 8-connected
    breadth-first search over grid points at least collision_distance +
    resolution clear of everything (written here, independent of
    layout_is_feasible), with every segment of the path, and the links from the
    start and to the target, then checked exactly by _segment_is_clear."""
    from collections import deque

    w, h = (float(v) for v in np.asarray(params.arena))
    xs, ys = np.arange(0.0, w + 1e-9, resolution), np.arange(0.0, h + 1e-9, resolution)
    gx, gy = np.meshgrid(xs, ys, indexing="ij")
    margin = float(params.collision_distance) + resolution
    free = (gx > margin) & (gx < w - margin) & (gy > margin) & (gy < h - margin)
    for (cx, cy), r in zip(np.asarray(params.centers), np.asarray(params.radii)):
        free &= np.hypot(gx - cx, gy - cy) - r > margin
    start, target = np.asarray(params.start, np.float64), np.asarray(params.target, np.float64)

    def nearest_free(p):
        d = np.where(free, np.hypot(gx - p[0], gy - p[1]), np.inf)
        i = np.unravel_index(np.argmin(d), d.shape)
        return i if np.isfinite(d[i]) else None

    s, t = nearest_free(start), nearest_free(target)
    if s is None or t is None:
        return None
    parent = {s: None}
    queue = deque([s])
    while queue and t not in parent:
        i, j = queue.popleft()
        for di in (-1, 0, 1):
            for dj in (-1, 0, 1):
                a, b = i + di, j + dj
                if (di or dj) and 0 <= a < len(xs) and 0 <= b < len(ys) and free[a, b] and (a, b) not in parent:
                    parent[(a, b)] = (i, j)
                    queue.append((a, b))
    if t not in parent:
        return None
    cells = [t]
    while parent[cells[-1]] is not None:
        cells.append(parent[cells[-1]])
    path = [start] + [np.array([xs[i], ys[j]]) for i, j in reversed(cells)] + [target]
    if not all(_segment_is_clear(p, q, params) for p, q in zip(path[:-1], path[1:])):
        return None
    return np.array(path)


def _arena(centers, radii, target=(42.0, 30.0)):
    env = PointRobot(PointRobotSpec(n_obstacles=len(radii)))
    return env.make_params(arena=(50.0, 40.0), start=(10.0, 15.0), target=target, centers=centers, radii=radii)


def _wall(x, gap=None):
    """Circles of radius 1.2 every 2 units along x = const, overlapping each
    other and within collision_distance of the floor and the ceiling; with a
    gap, those centred in ``gap`` (y range) are left out."""
    ys = np.arange(0.5, 40.0, 2.0)
    if gap is not None:
        ys = ys[(ys < gap[0]) | (ys > gap[1])]
    return [[x, y] for y in ys], [1.2] * len(ys)


def _ring(center, radius, gap_angle=None):
    """Circles of radius 1.0 every 20 degrees on a ring (neighbours overlap:
    their centres are 2 * radius * sin(10 deg) apart < 2); optionally without
    those within 30 degrees of ``gap_angle``."""
    angles = np.arange(0, 360, 20.0)
    if gap_angle is not None:
        angles = angles[np.abs((angles - gap_angle + 180) % 360 - 180) > 30]
    return [[center[0] + radius * np.cos(a * DEG), center[1] + radius * np.sin(a * DEG)] for a in angles], \
        [1.0] * len(angles)


def test_feasibility_rejects_blocked_arenas_and_accepts_open_ones():
    """Arenas built by hand: a wall of circles across the arena and a target
    enclosed by a ring must be rejected; the same with a gap, and an empty
    arena, must be accepted, with a collision-free path found independently."""
    wall, wall_gap = _wall(25.0), _wall(25.0, gap=(19.0, 23.0))
    ys = [c[1] for c in wall[0]]
    assert 2.0 < 2 * 1.2 and ys[0] - 1.2 < 0.5 and 40.0 - (ys[-1] + 1.2) < 0.5  # a closed wall
    ring = _ring((42.0, 30.0), 5.0)
    assert 2 * 5.0 * np.sin(10 * DEG) < 2 * 1.0  # neighbours overlap: a closed ring
    rejected = [_arena(*wall), _arena(*ring)]
    accepted = [_arena(*wall_gap), _arena(*_ring((42.0, 30.0), 5.0, gap_angle=180.0)), _arena([], [])]
    for params in rejected:
        assert not layout_is_feasible(params)
        assert _witness_path(params) is None
    for params in accepted:
        assert layout_is_feasible(params)
        assert _witness_path(params) is not None


def test_registered_layouts_are_feasible_and_block_the_straight_route():
    for name in ("PointRobot-Goal-30", "PointRobot-Goal-40"):
        env, params = jq.make(name)
        assert env.spec.n_obstacles == int(name.split("-")[-1])
        assert env.num_states == 216 and env.num_actions == 5
        assert _witness_path(params) is not None
        # as seed 000's figures: circles across the straight route from start to target
        assert not _segment_is_clear(np.asarray(params.start), np.asarray(params.target), params)
    env, params = jq.make("PointRobot-Lidar")
    assert env.num_states == 144 and env.num_actions == 3


@pytest.mark.slow
def test_feasible_layouts_are_feasible_keyed_by_index_and_train_per_agent():
    from jaxqnav.envs import feasible_layouts
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.sweeping import run_batch, seed_words

    env, params = jq.make("PointRobot-Goal-30")
    centers, radii = feasible_layouts(jax.random.key(3), 3, params)
    assert centers.shape == (3, 30, 2) and radii.shape == (3, 30)
    for c, r in zip(centers, radii):
        p = params.replace(centers=c, radii=r)
        assert _witness_path(p) is not None
        env.validate_params(p)  # start and target clear
    first, _ = feasible_layouts(jax.random.key(3), 1, params)
    assert np.array_equal(first[0], centers[0])
    assert not np.array_equal(centers[0], centers[1])
    blocked, blocked_r = feasible_layouts(jax.random.key(3), 2, params, n_blocking=2)
    for c, r in zip(blocked, blocked_r):
        p = params.replace(centers=c, radii=r)
        assert _witness_path(p) is not None
        assert not _segment_is_clear(np.asarray(params.start), np.asarray(params.target), p)
    # agent i of a batch with per-agent layouts equals train() on layout i alone
    hp = jq.HParams.preset("seed000", max_steps=50)
    batch = jq.HParams(**{f: np.full(3, np.asarray(getattr(hp, f))) for f in HPARAM_FIELDS})
    out = run_batch(env, params, batch, seed_words(jax.random.key(0), 3), 3,
                    swept_params={"centers": centers, "radii": radii}, keep_q=False, workers=0)
    alone = jq.train(env, params.replace(centers=jnp.asarray(centers[2]), radii=jnp.asarray(radii[2])), hp,
                     jq.seed_key(jax.random.key(0), 2), num_episodes=3)
    assert np.array_equal(out["return"][2], np.asarray(alone.metrics["return"]))
    with pytest.raises(ValueError, match="count: must be an integer >= 1"):
        feasible_layouts(jax.random.key(3), 0, params)
    with pytest.raises(ValueError, match="n_blocking: must be an integer in"):
        feasible_layouts(jax.random.key(3), 1, params, n_blocking=31)


@pytest.mark.slow
def test_record_episode_replays_the_training_episode():
    from jaxqnav.training import record_episode

    env, params = jq.make("PointRobot-Goal-30")
    hp = jq.HParams.preset("seed000", max_steps=60)
    key = jax.random.key(4)
    out = jq.train(env, params, hp, key, num_episodes=3)
    for episode in (0, 2):
        states, live = record_episode(env, params, hp, key, episode, 60)
        live = np.asarray(live)
        assert live.sum() == int(out.metrics["length"][episode])
        assert np.all(live[:live.sum()])  # a prefix
        x = np.asarray(states.x)[live]
        assert np.all((x >= 0) & (x <= 50))
        if bool(out.metrics["success"][episode]):
            end = np.array([x[-1], np.asarray(states.y)[live][-1]])
            assert np.hypot(*(end - np.asarray(params.target))) < float(params.target_radius)


@pytest.mark.parametrize("override, message", [
    (dict(centers=[[10.0, 15.0]] + [[25.0, 20.0]] * 29, radii=[1.0] * 30), "overlaps the start"),
    (dict(centers=[[42.0, 30.5]] + [[25.0, 20.0]] * 29, radii=[1.0] * 30), "overlaps the target"),
    (dict(target=(60.0, 30.0)), "target: .* outside the arena"),
    (dict(radii=[-1.0] * 30), "radii: must be finite and >= 0"),
    (dict(dt=0.0), "dt: must be > 0"),
    (dict(d_min=6.0), "d_min: must be below d_safe"),
    (dict(centers=[[1.0, 1.0]] * 3, radii=[0.5] * 3), "expected 30 circles"),
    (dict(r2_sign=0.5), r"r2_sign: must be \+1 .* or -1"),
    (dict(r2_sign=0.0), "r2_sign: must be"),
    (dict(lidar_collision_edge_weight=0.5), "lidar_collision_edge_weight: must be >= 1"),
    (dict(r2_edge_weight=1.5), r"r2_edge_weight: must be in \[0, 1\]"),
    (dict(r2_edge_weight=-0.1), r"r2_edge_weight: must be in \[0, 1\]"),
    (dict(reward_step=float("nan")), "reward_step: must be finite"),
    (dict(reward_rotate="slow"), "reward_rotate: must be a number"),
])
def test_bad_params(override, message):
    with pytest.raises(ValueError, match=message):
        jq.make("PointRobot-Goal-30", **override)


@pytest.mark.parametrize("field, value", [("discretiser", "grid"), ("actions", "fly"), ("task", "race"),
                                          ("n_rays", 4), ("n_obstacles", -2)])
def test_bad_spec(field, value):
    with pytest.raises(ValueError, match=field):
        PointRobotSpec(**{field: value})


def test_lambda_out_of_range():
    env, params = _ENVS["PointRobot-Lidar"]
    with pytest.raises(ValueError, match=r"lam: 1.5 is outside the allowed range \[0, 1\]"):
        jq.train(env, params, jq.HParams(lam=1.5), jax.random.key(0), 2)


def test_route_clearance_of_hand_built_layouts():
    """The widest start-target route, by hand: in an empty 20 x 10 arena from (5, 5) to (15, 5)
    the route along y = 5 keeps 5 from every wall; a circle of radius 1 at (10, 5) forces it
    around, and the best detour passes (10, 8) (or (10, 2)), 2 from the circle's edge and 2
    from the wall; a circle of radius 4 at (10, 5) leaves a gap of 1 on each side: 0.5; a wall
    of circles across the arena closes it (no route clears anything: the widest gap between
    touching circles is 0)."""
    from jaxqnav.envs import route_clearance

    env, params = jq.make("PointRobot-Goal-30")
    base = params.replace(arena=jnp.array([20.0, 10.0]), start=jnp.array([5.0, 5.0]),
                          target=jnp.array([15.0, 5.0]))
    one = lambda c, r: base.replace(centers=jnp.asarray(c, jnp.float32), radii=jnp.asarray(r, jnp.float32))
    assert route_clearance(one(np.zeros((0, 2)), np.zeros(0))) == pytest.approx(5.0)
    assert route_clearance(one([[10.0, 5.0]], [1.0])) == pytest.approx(2.0, abs=1e-6)
    assert route_clearance(one([[10.0, 5.0]], [4.0])) == pytest.approx(0.5, abs=1e-6)
    wall = [[10.0, y] for y in (1.0, 3.0, 5.0, 7.0, 9.0)]
    assert route_clearance(one(wall, [1.0] * 5)) == pytest.approx(0.0, abs=1e-6)
    # the registered layouts are feasible: their widest route clears the collision distance
    assert route_clearance(params) > float(params.collision_distance)
