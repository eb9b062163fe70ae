"""PointRobot: exact sensing vs a ray march, invariants (hypothesis), the two
discretisers, motion, rewards, layouts and bad input."""

import functools
import math

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

import jaxqnav as jq
from jaxqnav.envs import PointRobot, PointRobotSpec, random_layout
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


def test_lidar_discretiser_is_a_bijection_onto_144_states():
    env, params = _ENVS["PointRobot-Lidar"]
    angles = env.ray_angles / DEG
    seen = set()
    dist_of_bin = {0: 0.3, 1: 0.55, 2: 0.85}
    segment_of = {0: 10.0, 1: 35.0, 2: 60.0}
    for x1 in range(3):
        for x2 in range(3):
            for x3 in range(4):
                for x4 in range(4):
                    ranges = np.full(len(angles), 3.0)
                    for side, xd, xp in ((1, x1, x3), (-1, x2, x4)):
                        if xp == 3:
                            continue  # nothing within reach on that side
                        target = side * segment_of[xp]
                        i = int(np.argmin(np.abs(angles - target)))
                        ranges[i] = dist_of_bin[xd]
                    obs = int(env._observe(jnp.float32(5.0), jnp.float32(5.0), jnp.float32(1.0), jnp.float32(0.0),
                                           jnp.asarray(ranges, jnp.float32), params))
                    expected = (((x1 if x3 < 3 else 2) * 3 + (x2 if x4 < 3 else 2)) * 4 + x3) * 4 + x4
                    assert obs == expected
                    seen.add(obs)
    # with nothing in reach the distance bin is the last one: 3*3*4*4 indices, all in range
    assert max(seen) < 144 and len(seen) == len({o for o in seen})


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


def test_random_layout_keeps_points_clear_and_vmaps():
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(0), i))(jnp.arange(8))
    arena = jnp.array([50.0, 40.0])
    pts = (jnp.array([10.0, 15.0]), jnp.array([42.0, 30.0]))
    centers, radii = jax.vmap(lambda k: random_layout(k, 30, arena, (1.0, 2.5), pts, clearance=1.5))(keys)
    assert centers.shape == (8, 30, 2) and radii.shape == (8, 30)
    for p in pts:
        gap = np.hypot(np.asarray(centers[..., 0]) - float(p[0]), np.asarray(centers[..., 1]) - float(p[1]))
        assert np.all(gap - np.asarray(radii) > 1.5)
    assert np.all(np.asarray(radii) >= 1.0)


def test_registered_layouts_are_feasible():
    for name in ("PointRobot-Goal-30", "PointRobot-Goal-40"):
        env, params = jq.make(name)
        assert env.spec.n_obstacles == int(name.split("-")[-1]) and layout_is_feasible(params)
        assert env.num_states == 216 and env.num_actions == 5
    env, params = jq.make("PointRobot-Lidar")
    assert env.num_states == 144 and env.num_actions == 3


def test_feasible_layouts_are_feasible_keyed_by_index_and_train_per_agent():
    from jaxqnav.envs import feasible_layouts
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.sweeping import run_batch, seed_words

    env, params = jq.make("PointRobot-Goal-30")
    centers, radii = feasible_layouts(jax.random.key(3), 3, params)
    assert centers.shape == (3, 30, 2) and radii.shape == (3, 30)
    for c, r in zip(centers, radii):
        p = params.replace(centers=c, radii=r)
        assert layout_is_feasible(p)
        env.validate_params(p)  # start and target clear
    first, _ = feasible_layouts(jax.random.key(3), 1, params)
    assert np.array_equal(first[0], centers[0])
    assert not np.array_equal(centers[0], centers[1])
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
