"""GridWorld: dynamics by hand, invariants (hypothesis), obstacle statistics,
the NumPy reference, auto-reset equivalence and bad input."""

import functools

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from hypothesis import given, settings, strategies as st, HealthCheck
from scipy import stats

import jaxqnav as jq
from jaxqnav import rng
from jaxqnav.envs import GridSpec, GridWorld, blocked_probability
from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map

from reference import RefGrid

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3
UP_LEFT, UP_RIGHT, DOWN_LEFT, DOWN_RIGHT = 4, 5, 6, 7


def _key(i):
    return jax.random.fold_in(jax.random.key(42), i)


# ----------------------------------------------------------------- by hand
SMALL_MAP = """
....
.#..
....
"""


@pytest.fixture(scope="module")
def small_static():
    env = GridWorld(GridSpec(height=3, width=4, n_obstacles=0, connectivity=8, motion="static"))
    params = env.make_params(start=(0, 0), goal=(2, 3), obstacle_map=SMALL_MAP,
                             reward_goal=10.0, reward_collision=-5.0, reward_step=-1.0,
                             reward_diagonal_step=-1.5)
    return env, params


def test_static_moves_collisions_and_rewards(small_static):
    env, params = small_static
    obs, state = env.reset(_key(0), params)
    assert int(obs) == 0
    step = jax.jit(env.step)
    # off the grid (up): collision, stays
    obs, state, r, term, trunc, info = step(_key(1), state, UP, params)
    assert (int(obs), float(r), bool(term), bool(info.collision)) == (0, -5.0, False, True)
    assert not bool(trunc)
    # into the wall at (1, 1) diagonally: collision
    obs, state, r, term, _, info = step(_key(2), state, DOWN_RIGHT, params)
    assert (int(obs), float(r), bool(info.collision)) == (0, -5.0, True)
    # right: plain move
    obs, state, r, term, _, info = step(_key(3), state, RIGHT, params)
    assert (int(obs), float(r), bool(info.collision)) == (1, -1.0, False)
    # diagonal down-right to (1, 2): diagonal cost
    obs, state, r, term, _, info = step(_key(4), state, DOWN_RIGHT, params)
    assert (int(obs), float(r)) == (6, -1.5)
    # diagonal to the goal (2, 3): the move's cost plus the goal bonus, terminated, success
    obs, state, r, term, _, info = step(_key(5), state, DOWN_RIGHT, params)
    assert (int(obs), float(r), bool(term), bool(info.success)) == (11, 8.5, True, True)


def test_diagonal_reward_follows_a_changed_reward_step():
    """reward_diagonal_step left unset is sqrt(2) * reward_step at use, so a
    replaced (or swept) reward_step moves it, in the dynamics and the planner."""
    from jaxqnav import planning

    env = GridWorld(GridSpec(height=3, width=4, n_obstacles=0, connectivity=8, motion="static"))
    params = env.make_params(start=(0, 0), goal=(2, 3), reward_step=-1.0)
    for step_reward in (-1.0, -2.0):
        p = params.replace(reward_step=jnp.float32(step_reward))
        _, state = env.reset(_key(0), p)
        r = env.step(_key(1), state, DOWN_RIGHT, p).reward
        assert float(r) == pytest.approx(step_reward * np.sqrt(2), rel=1e-6)
        model = planning.cell_model(env, p)
        assert float(model.reward_move[0, DOWN_RIGHT]) == pytest.approx(step_reward * np.sqrt(2), rel=1e-6)
        assert float(model.reward_move[0, RIGHT]) == pytest.approx(step_reward)
    fixed = params.replace(reward_diagonal_step=jnp.float32(-1.5), reward_step=jnp.float32(-2.0))
    _, state = env.reset(_key(0), fixed)
    assert float(env.step(_key(1), state, DOWN_RIGHT, fixed).reward) == -1.5


def test_blocked_mask_bits_static(small_static):
    env, params = small_static
    _, state = env.reset(_key(0), params)
    mask = int(state.blocked)
    bits = [(mask >> a) & 1 for a in range(8)]
    # from (0, 0): up, left, up-left, up-right, down-left off grid; down-right is the wall
    assert bits == [1, 0, 1, 0, 1, 1, 1, 1]


def test_teleport_layout_avoids_robot_and_goal_and_mask_agrees(teleport):
    env, params = teleport
    goal = 99
    reset = jax.jit(env.reset)
    step = jax.jit(env.step)
    cells_of = jax.jit(env.obstacle_cells)
    deltas = env.action_deltas
    for i in range(40):
        _, state = reset(_key(i), params)
        for t in range(5):
            cells = np.asarray(cells_of(state, params))
            assert cells.shape == (20,) and len(set(cells.tolist())) == 20  # distinct cells (obstacle_overlap=False)
            assert int(state.cell) not in cells and goal not in cells
            assert cells.min() >= 0 and cells.max() < 100
            r, c = divmod(int(state.cell), 10)
            for a, (dr, dc) in enumerate(deltas):
                rr, cc = r + dr, c + dc
                expected = not (0 <= rr < 10 and 0 <= cc < 10) or (rr * 10 + cc) in cells
                assert ((int(state.blocked) >> a) & 1) == expected
            _, state, *_ = step(_key(1000 * i + t), state, t % 4, params)


def test_blocked_probability_formula():
    assert blocked_probability(10, 10, 20, overlap=True) == pytest.approx(1 - (97 / 98) ** 20)
    assert blocked_probability(10, 10, 20, overlap=False) == pytest.approx(20 / 98)
    assert blocked_probability(10, 10, 20) == pytest.approx(20 / 98)  # the default: distinct cells
    assert blocked_probability(10, 10, 0) == 0.0


@pytest.mark.parametrize("overlap, p", [(True, 1 - (97 / 98) ** 20), (False, 20 / 98)])
def test_teleport_blocked_probability_chi_square(overlap, p):
    """From a fixed state, a move to a non-goal cell collides with probability
    1 - (1 - 1/98)^20 (independent draws) or 20/98 (20 distinct cells),
    measured through env.step."""
    env, params = jq.make("TeleportGrid-10x10", obstacle_overlap=overlap)
    _, state0 = env.reset(_key(0), params)
    state0 = state0.replace(cell=jnp.int32(44), layout_anchor=jnp.int32(44))

    @jax.jit
    def collide(i):
        # a fresh layout anchored at cell 44, then one move right (to 45)
        key = jax.random.fold_in(jax.random.key(5), i)
        k0, k1 = rng.key_words(key)
        st_ = state0.replace(layout_key=(k0, k1))
        st_ = st_.replace(blocked=env._blocked_moves(st_.cell, st_.layout_key, st_.layout_anchor,
                                                      st_.obstacles, params))
        _, _, _, _, _, info = env.step(key, st_, RIGHT, params)
        return info.collision

    n = 100_000
    hits = int(np.sum(np.asarray(jax.vmap(collide)(jnp.arange(n)))))
    expected = np.array([n * p, n * (1 - p)])
    pvalue = stats.chisquare([hits, n - hits], expected).pvalue
    assert pvalue > 1e-4, (hits / n, p)


def test_teleport_obstacles_uniform_over_allowed_cells(teleport):
    env, params = teleport
    _, state0 = env.reset(_key(0), params)

    @jax.jit
    def cells(i):
        k0, k1 = rng.key_words(jax.random.fold_in(jax.random.key(9), i))
        return env.obstacle_cells(state0.replace(layout_key=(k0, k1)), params)

    samples = np.asarray(jax.vmap(cells)(jnp.arange(20_000))).ravel()
    counts = np.bincount(samples, minlength=100)
    assert counts[0] == 0 and counts[99] == 0  # robot (start) and goal excluded
    assert stats.chisquare(counts[1:99]).pvalue > 1e-4


def test_distinct_layouts_are_uniform_subsets():
    """obstacle_overlap=False on a 2x3 grid with K = 2: every layout is 2
    distinct cells among the 4 other than robot and goal, and all 6 pairs
    are equally likely (chi-square); with overlap, a shared cell occurs with
    probability 1/4 (two independent draws among 4 cells)."""
    counts = {}
    for overlap in (False, True):
        env = GridWorld(GridSpec(height=2, width=3, n_obstacles=2, motion="teleport", obstacle_overlap=overlap))
        params = env.make_params(start=(0, 0), goal=(1, 2))
        _, state0 = env.reset(_key(0), params)

        @jax.jit
        def cells(i, env=env, params=params):
            k0, k1 = rng.key_words(jax.random.fold_in(jax.random.key(17), i))
            return env.obstacle_cells(state0.replace(layout_key=(k0, k1)), params)

        counts[overlap] = np.sort(np.asarray(jax.vmap(cells)(jnp.arange(12_000))), axis=1)
    distinct = counts[False]
    assert np.all(distinct[:, 0] != distinct[:, 1])
    assert not np.isin(distinct, [0, 5]).any()
    pairs = [tuple(p) for p in distinct.tolist()]
    table = np.array([pairs.count(p) for p in sorted(set(pairs))])
    assert len(table) == 6 and stats.chisquare(table).pvalue > 1e-4
    shared = np.mean(counts[True][:, 0] == counts[True][:, 1])
    assert abs(shared - 0.25) < 4 * np.sqrt(0.25 * 0.75 / 12_000)


def test_move_probability_zero_keeps_layout(teleport):
    env, _ = teleport
    _, params = jq.make("TeleportGrid-10x10", move_probability=0.0)
    _, state = env.reset(_key(1), params)
    before = np.asarray(env.obstacle_cells(state, params))
    for t in range(10):
        _, state, *_ = env.step(_key(100 + t), state, RIGHT if t % 2 else DOWN, params)
        assert np.array_equal(np.asarray(env.obstacle_cells(state, params)), before)


# ------------------------------------------------------------- invariants
_ENVS = {
    "teleport": jq.make("TeleportGrid-10x10"),
    "wander": jq.make("WanderGrid-10x10"),
    "static8": jq.make("StaticGrid-20x20"),
    "teleport8_nb": jq.make("TeleportGrid-10x10", connectivity=8, observation="cell+neighbours",
                            n_obstacles=30, move_probability=0.5),
    "wander_dense": jq.make("WanderGrid-10x10", n_obstacles=40, observation="cell"),
    "wander_vn": jq.make("WanderGrid-10x10", wander_rule="von_neumann"),
    "teleport_overlap": jq.make("TeleportGrid-10x10", obstacle_overlap=True),
}
_LEN = 40


@functools.lru_cache(maxsize=None)
def _rollout_fn(name):
    env, params = _ENVS[name]

    @jax.jit
    def rollout(seed, actions):
        key = jax.random.key(seed)
        obs, state = env.reset(jax.random.fold_in(key, 0), params)

        def body(carry, xs):
            obs, state = carry
            t, action = xs
            obs2, state2, reward, term, _, info = env.step(jax.random.fold_in(key, t + 1), state, action, params)
            out = (state2.cell, env.occupancy(state2, params), obs2, term, info.collision)
            return (obs2, state2), out

        _, traj = jax.lax.scan(body, (obs, state), (jnp.arange(_LEN), actions))
        return (state.cell, env.occupancy(state, params)), traj

    return env, params, rollout


@pytest.mark.slow
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(name=st.sampled_from(sorted(_ENVS)), seed=st.integers(0, 2**31 - 1),
       actions=st.lists(st.integers(0, 7), min_size=_LEN, max_size=_LEN))
def test_invariants_robot_in_bounds_never_on_obstacle(name, seed, actions):
    env, params, rollout = _rollout_fn(name)
    actions = jnp.asarray(actions, jnp.int32) % env.num_actions
    (cell0, occ0), (cells, occ, obs, term, collision) = rollout(seed, actions)
    goal = int(params.goal[0]) * env.spec.width + int(params.goal[1])
    cells = np.concatenate([[int(cell0)], np.asarray(cells)])
    occ = np.concatenate([np.asarray(occ0)[None], np.asarray(occ)]).reshape(len(cells), -1)
    assert np.all((cells >= 0) & (cells < env.spec.num_cells))
    assert not occ[np.arange(len(cells)), cells].any(), "robot on an obstacle"
    if env.spec.motion != "static":
        assert not occ[:, goal].any(), "obstacle on the goal"
    obs = np.asarray(obs)
    assert np.all((obs >= 0) & (obs < env.num_states))
    if env.spec.motion == "wander":
        # K distinct obstacles (checked through the occupancy count)
        assert np.all(occ.sum(axis=1) == env.spec.n_obstacles)


@pytest.mark.slow
def test_neighbour_observation_bits():
    env, params = _ENVS["teleport8_nb"]
    _, state = env.reset(_key(3), params)
    for t in range(30):
        obs, state, *_ = env.step(_key(50 + t), state, t % 8, params)
        cell = int(obs) // 16
        bits = int(obs) % 16
        assert cell == int(state.cell)
        occ = np.asarray(env.occupancy(state, params)).ravel()
        r, c = divmod(cell, 10)
        for i, (dr, dc) in enumerate([(-1, 0), (1, 0), (0, -1), (0, 1)]):
            rr, cc = r + dr, c + dc
            expected = not (0 <= rr < 10 and 0 <= cc < 10) or occ[rr * 10 + cc]
            assert ((bits >> i) & 1) == expected


@pytest.mark.parametrize("rule", ["minigrid", "von_neumann"])
def test_wander_obstacles_move_to_free_neighbours_and_collision_terminates(rule):
    env, params = jq.make("WanderGrid-10x10", n_obstacles=30, observation="cell", wander_rule=rule)
    step = jax.jit(env.step)
    saw_collision = False
    for i in range(20):
        _, state = env.reset(_key(i), params)
        for t in range(15):
            before = np.asarray(state.obstacles)
            obs, state, r, term, _, info = step(_key(100 * i + t), state, t % 4, params)
            after = np.asarray(state.obstacles)
            rb, cb = np.divmod(before, 10)
            ra, ca = np.divmod(after, 10)
            if rule == "von_neumann":
                assert np.all(np.abs(ra - rb) + np.abs(ca - cb) <= 1)
            else:
                assert np.all(np.maximum(np.abs(ra - rb), np.abs(ca - cb)) <= 1)
            assert len(set(after.tolist())) == len(after)
            if bool(info.collision):
                saw_collision = True
                assert bool(term) and float(r) == float(params.reward_collision)
                break
            if bool(term):
                break
    assert saw_collision


def _wander_state(env, params, robot, obstacles):
    """A hand-built wander state: the robot's cell and the obstacle cells."""
    _, state = env.reset(_key(0), params)
    state = state.replace(cell=jnp.int32(robot), obstacles=jnp.asarray(obstacles, jnp.int32))
    return state.replace(blocked=env._blocked_moves(state.cell, state.layout_key, state.layout_anchor,
                                                     state.obstacles, params))


def _box(cell, rule, h=10, w=10):
    r, c = divmod(cell, w)
    deltas = [(dr, dc) for dr in (-1, 0, 1) for dc in (-1, 0, 1) if (dr, dc) != (0, 0)]
    if rule == "von_neumann":
        deltas = [(-1, 0), (1, 0), (0, -1), (0, 1)]
    return [(r + dr) * w + c + dc for dr, dc in deltas if 0 <= r + dr < h and 0 <= c + dc < w]


@pytest.mark.parametrize("rule", ["minigrid", "von_neumann"])
@pytest.mark.parametrize("start_cell", [44, 98])
def test_lone_obstacle_moves_uniformly_over_its_free_neighbours(rule, start_cell):
    """One obstacle, the robot far away in the corner: minigrid moves it to one
    of the 8 cells of its 3x3 box (von_neumann: 4 neighbours) uniformly, never
    onto the goal (cell 98 is next to the goal 99): chi-square over the cells."""
    env, params = jq.make("WanderGrid-10x10", n_obstacles=1, observation="cell", wander_rule=rule)
    state = _wander_state(env, params, robot=0, obstacles=[start_cell])

    @jax.jit
    def moved(i):
        _, new, *_ = env.step(jax.random.fold_in(jax.random.key(23), i), state, UP, params)
        return new.obstacles[0]

    n = 16_000
    cells = np.asarray(jax.vmap(moved)(jnp.arange(n)))
    allowed = sorted(set(_box(start_cell, rule)) - {99})
    assert set(np.unique(cells).tolist()) == set(allowed)
    counts = np.array([np.sum(cells == c) for c in allowed])
    assert stats.chisquare(counts).pvalue > 1e-4, dict(zip(allowed, counts))
    assert len(allowed) == {("minigrid", 44): 8, ("von_neumann", 44): 4, ("minigrid", 98): 4,
                            ("von_neumann", 98): 2}[(rule, start_cell)]


def test_minigrid_collision_is_judged_before_the_obstacles_move():
    """The obstacle in front of the robot moves away in the same step: MiniGrid
    still counts the collision (its not_clear is read before the obstacle loop),
    ends the episode, and its forward move takes the robot into the freed cell."""
    env, params = jq.make("WanderGrid-10x10", n_obstacles=1, observation="cell")
    state = _wander_state(env, params, robot=44, obstacles=[45])
    _, new, r, term, _, info = jax.jit(jax.vmap(lambda i: env.step(_key(i), state, RIGHT, params)))(jnp.arange(64))
    assert np.all(np.asarray(info.collision)) and np.all(np.asarray(term))
    np.testing.assert_allclose(np.asarray(r), float(params.reward_collision))
    assert np.all(np.asarray(new.cell) == 45)
    assert set(np.asarray(new.obstacles)[:, 0].tolist()) <= set(_box(45, "minigrid")) - {44}
    # von_neumann: the robot moves first, so it collides and stays
    env_vn, params_vn = jq.make("WanderGrid-10x10", n_obstacles=1, observation="cell", wander_rule="von_neumann")
    _, new, _, term, _, info = env_vn.step(_key(0), _wander_state(env_vn, params_vn, 44, [45]), RIGHT, params_vn)
    assert bool(info.collision) and bool(term) and int(new.cell) == 44


@pytest.mark.slow
def test_minigrid_obstacles_move_in_index_order_before_the_robot():
    """Robot at 0 moving right to 1. Obstacle 0 at 11 has one free cell in its
    box, 1 (0 is the robot's, the rest are taken): it moves there and stops the
    robot without a collision (the target was free when the step began).
    Obstacle 1 at 2 sees obstacle 0 at its new cell 1 and the cell it left, 11,
    free: it must move to 11. (Seeing obstacle 0 still at 11 it would take 1.)"""
    others = [3, 10, 12, 13, 20, 21, 22]
    env, params = jq.make("WanderGrid-10x10", n_obstacles=2 + len(others), observation="cell")
    state = _wander_state(env, params, robot=0, obstacles=[11, 2] + others)
    assert (int(state.blocked) >> RIGHT) & 1 == 0
    _, new, r, term, _, info = jax.jit(jax.vmap(lambda i: env.step(_key(i), state, RIGHT, params)))(jnp.arange(64))
    obstacles = np.asarray(new.obstacles)
    assert np.all(obstacles[:, 0] == 1) and np.all(obstacles[:, 1] == 11), obstacles[:3]
    assert np.all(np.asarray(new.cell) == 0) and not np.any(np.asarray(info.collision)) and not np.any(term)
    np.testing.assert_allclose(np.asarray(r), float(params.reward_step))
    assert not np.any(obstacles == 0) and all(len(set(row)) == len(row) for row in obstacles.tolist())
    assert len({tuple(row) for row in obstacles[:, 2:].tolist()}) > 1  # the others moved at random
    # von_neumann: the robot moves to 1 first; obstacles then avoid its new cell
    env_vn, params_vn = jq.make("WanderGrid-10x10", n_obstacles=2 + len(others), observation="cell",
                                wander_rule="von_neumann")
    _, new, _, term, _, info = env_vn.step(_key(0), _wander_state(env_vn, params_vn, 0, [11, 2] + others), RIGHT,
                                           params_vn)
    assert int(new.cell) == 1 and not bool(info.collision) and 1 not in np.asarray(new.obstacles)


@pytest.mark.slow
def test_step_autoreset_equals_step_then_reset():
    for name in sorted(_ENVS):
        env, params = _ENVS[name]

        @jax.jit
        def both(i, action, truncate):
            key = jax.random.fold_in(jax.random.key(1), i)
            _, state = env.reset(jax.random.fold_in(key, 7), params)
            k_step, k_reset = jax.random.fold_in(key, 1), jax.random.fold_in(key, 2)
            fused = env.step_autoreset(k_step, k_reset, state, action, params, truncate)
            obs, stepped, reward, term, _, info = env.step(k_step, state, action, params)
            r_obs, r_state = env.reset(k_reset, params)
            done = term | truncate
            nxt = jax.tree.map(lambda a, b: jnp.where(done, a, b), (r_obs, r_state), (obs, stepped))
            return fused, (obs, nxt[0], nxt[1], reward, term, info)

        for i in range(20):
            fused, plain = both(i, i % env.num_actions, i % 3 == 0)
            for a, b in zip(jax.tree.leaves(fused), jax.tree.leaves(plain)):
                assert np.array_equal(np.asarray(a), np.asarray(b)), name


def test_goal_can_be_vmapped(teleport):
    env, params = teleport
    goals = jnp.array([[9, 9], [4, 7], [0, 5]])

    def first_obs(goal):
        p = params.replace(goal=goal)
        obs, state = env.reset(_key(0), p)
        return env.obstacle_cells(state, p)

    cells = np.asarray(jax.vmap(first_obs)(goals))
    for g, row in zip([99, 47, 5], cells):
        assert g not in row


# ------------------------------------------------------- NumPy reference
def test_static_map_matches_reference_step_by_step(static20):
    env, params = static20
    omap = parse_ascii_map(STATIC_20X20)
    ref = RefGrid(20, 20, 0, "static", connectivity=8, start=(0, 1), goal=(18, 19), obstacle_map=omap,
                  reward_goal=float(params.reward_goal), reward_collision=float(params.reward_collision),
                  reward_step=float(params.reward_step),
                  reward_diagonal_step=None)  # derived: sqrt(2) * reward_step
    _replay_against_reference(env, params, ref, np.random.default_rng(0).integers(0, 8, size=400))


def _replay_against_reference(env, params, ref, actions, on_step=None):
    """Step ``env`` (jitted) and the NumPy ``ref`` through the same actions on a
    static 20-wide map: the same cell, reward, termination and collision at
    every step (both reset when the episode ends); ``on_step(robot_before,
    action, ref_collision)`` sees each step."""
    _, state = env.reset(_key(0), params)
    ref.reset()
    step = jax.jit(env.step)
    for t, a in enumerate(actions):
        before = ref.robot
        obs, state, r, term, _, info = step(_key(t), state, int(a), params)
        cell, rr, rterm, rcol, _ = ref.step(int(a))
        if on_step is not None:
            on_step(before, int(a), rcol)
        assert int(obs) == cell[0] * 20 + cell[1]
        assert float(r) == pytest.approx(rr, abs=1e-6)
        assert (bool(term), bool(info.collision)) == (rterm, rcol)
        if rterm:
            _, state = env.reset(_key(t), params)
            ref.reset()


@pytest.mark.slow
@pytest.mark.parametrize("name", ["teleport", "teleport_overlap", "wander", "wander_vn"])
def test_random_walk_statistics_match_reference(name):
    """Under a uniformly random policy, the episode-length and collision
    distributions of jaxqnav and the NumPy reference agree."""
    env, params = _ENVS[name]
    horizon, n = 60, 3000
    wander = env.spec.motion == "wander"

    @jax.jit
    def episodes(keys):
        def one(key):
            obs, state = env.reset(jax.random.fold_in(key, 0), params)

            def body(c, t):
                state, done, length, cols = c
                a = jax.random.randint(jax.random.fold_in(key, 2 * t + 2), (), 0, 4)
                _, s2, _, term, _, info = env.step(jax.random.fold_in(key, 2 * t + 1), state, a, params)
                live = ~done
                state = jax.tree.map(lambda x, y: jnp.where(live, x, y), s2, state)
                return (state, done | term, length + live, cols + (live & info.collision)), None

            (state, done, length, cols), _ = jax.lax.scan(
                body, (state, jnp.bool_(False), jnp.int32(0), jnp.int32(0)), jnp.arange(horizon))
            return length, cols

        return jax.vmap(one)(keys)

    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(11), i))(jnp.arange(n))
    lengths, cols = (np.asarray(x) for x in episodes(keys))
    ref = RefGrid(10, 10, env.spec.n_obstacles, env.spec.motion, start=(0, 0), goal=(9, 9),
                  rng=np.random.default_rng(3), overlap=env.spec.obstacle_overlap,
                  wander_rule=env.spec.wander_rule)
    r_len, r_col = [], []
    gen = np.random.default_rng(4)
    for _ in range(n):
        ref.reset()
        length = cols_ = 0
        for _t in range(horizon):
            _, _, term, col, _ = ref.step(int(gen.integers(4)))
            length += 1
            cols_ += col
            if term:
                break
        r_len.append(length)
        r_col.append(cols_)
    if wander:
        assert stats.ks_2samp(lengths, r_len).pvalue > 1e-3
    # collisions per step are the sharpest check of the obstacle model
    rate, r_rate = cols.sum() / lengths.sum(), np.sum(r_col) / np.sum(r_len)
    se = np.sqrt(rate * (1 - rate) / lengths.sum() + r_rate * (1 - r_rate) / np.sum(r_len))
    assert abs(rate - r_rate) < 4 * se, (rate, r_rate)


# -------------------------------------------------------------- bad input
@pytest.mark.parametrize(
    "kwargs, field",
    [
        (dict(height=1), "height"),
        (dict(width=2.5), "width"),
        (dict(connectivity=6), "connectivity"),
        (dict(motion="jump"), "motion"),
        (dict(observation="pixels"), "observation"),
        (dict(obstacle_sampling="fast"), "obstacle_sampling"),
        (dict(n_obstacles=98), "n_obstacles"),
        (dict(n_obstacles=-1), "n_obstacles"),
        (dict(motion="static", n_obstacles=3), "n_obstacles"),
        (dict(motion="wander", obstacle_sampling="marginal"), "obstacle_sampling"),
        (dict(observation="cell+neighbours", obstacle_sampling="marginal"), "obstacle_sampling"),
        (dict(wander_rule="moore"), "wander_rule"),
        (dict(motion="wander", wander_rule="minigird"), "wander_rule"),
        (dict(obstacle_overlap="no"), "obstacle_overlap"),
        (dict(motion="wander", obstacle_overlap=True), "obstacle_overlap"),
        (dict(height=3, width=3, n_obstacles=8, obstacle_overlap=False), "obstacle_overlap"),
    ],
)
def test_bad_spec(kwargs, field):
    with pytest.raises(ValueError, match=field):
        GridSpec(**kwargs)


def test_bad_params(static20):
    env, _ = static20
    with pytest.raises(ValueError, match="goal: must differ from start"):
        jq.make("TeleportGrid-10x10", goal=(0, 0))
    with pytest.raises(ValueError, match=r"start: \(10, 0\) is off the grid"):
        jq.make("TeleportGrid-10x10", start=(10, 0))
    with pytest.raises(ValueError, match="goal: .* is on a static obstacle"):
        jq.make("StaticGrid-20x20", goal=(4, 5))
    with pytest.raises(ValueError, match="goal: .* unreachable"):
        walled = parse_ascii_map(STATIC_20X20)
        walled[17:, 17] = True
        walled[17, 17:] = True
        jq.make("StaticGrid-20x20", obstacle_map=walled)
    with pytest.raises(ValueError, match="obstacle_map: shape"):
        jq.make("StaticGrid-20x20", obstacle_map=np.zeros((5, 5), bool))
    with pytest.raises(ValueError, match="move_probability"):
        jq.make("TeleportGrid-10x10", move_probability=1.5)
    with pytest.raises(ValueError, match="move_probability: obstacle_sampling='marginal'"):
        jq.make("TeleportGrid-10x10", obstacle_sampling="marginal", move_probability=0.5)
    with pytest.raises(ValueError, match="reward_step: must be a number"):
        jq.make("TeleportGrid-10x10", reward_step="low")
    with pytest.raises(ValueError, match="reward_goal: must be finite"):
        jq.make("TeleportGrid-10x10", reward_goal=float("inf"))
    with pytest.raises(ValueError, match="obstacle_map: fixed obstacles"):
        jq.make("TeleportGrid-10x10", obstacle_map=np.eye(10, dtype=bool))
    with pytest.raises(ValueError, match="goal: must be a \\(row, col\\) pair"):
        jq.make("TeleportGrid-10x10", goal=7)
    with pytest.raises(ValueError, match="unknown grid parameter"):
        env.make_params(start=(0, 1), goal=(18, 19), speed=3)


@pytest.mark.slow
@pytest.mark.parametrize("overlap", [False, True])
def test_marginal_sampling_identical_in_distribution_to_full(overlap):
    """Under a fixed policy, episode lengths, successes and collisions of the
    marginal mode match the full simulation (two-sample tests), for distinct
    and for independently drawn obstacles."""
    from jaxqnav.evaluation import _evaluate_impl  # noqa: F401  (module import check)

    q = np.zeros((100, 4), np.float32)
    q[0:9, RIGHT] = 1.0
    q[[r * 10 + 9 for r in range(9)], DOWN] = 1.0
    q = jnp.asarray(q)
    results = {}
    for mode in ("full", "marginal"):
        env, params = jq.make("TeleportGrid-10x10", obstacle_sampling=mode, obstacle_overlap=overlap)

        @jax.jit
        def lengths(keys, env=env, params=params):
            from jaxqnav.evaluation import _trial, greedy_policy

            return jax.vmap(lambda k0, k1: _trial(env, params, q, (k0, k1), 60, greedy_policy))(*keys)

        keys = rng.fold_words(*rng.key_words(jax.random.key(3 if mode == "full" else 4)),
                              jnp.arange(20_000, dtype=jnp.uint32))
        success, steps, cols = (np.asarray(x) for x in lengths(keys))
        results[mode] = (success, steps, cols)
    (s_f, l_f, c_f), (s_m, l_m, c_m) = results["full"], results["marginal"]
    bins = np.arange(18, 62)
    table = np.stack([np.histogram(l_f, bins)[0], np.histogram(l_m, bins)[0]])
    table = table[:, table.sum(axis=0) >= 10]
    assert stats.chi2_contingency(table).pvalue > 1e-3
    assert stats.ks_2samp(c_f, c_m).pvalue > 1e-3
    assert abs(s_f.mean() - s_m.mean()) < 4 * np.sqrt(s_f.mean() * (1 - s_f.mean()) / 10_000) + 1e-9


# ------------------------------------------------- walls with moving obstacles
WALLED = """
S..#....
.#.#....
.#...#.G
"""


def _random_walk_states(env, params, steps=300, seed=0):
    """States of a random-action walk (auto-reset on termination), jitted."""

    def body(carry, t):
        state, key = carry
        k_act, k_env, k_reset, key = jax.random.split(key, 4)
        action = jax.random.randint(k_act, (), 0, env.num_actions)
        _, new, _, terminated, _, info = env.step(k_env, state, action, params)
        _, fresh = env.reset(k_reset, params)
        nxt = jax.tree.map(lambda a, b: jnp.where(terminated, a, b), fresh, new)
        return (nxt, key), (new, info.collision, state.cell, action)

    _, state = env.reset(jax.random.key(seed), params)
    return jax.jit(lambda s: jax.lax.scan(body, (s, jax.random.key(seed + 1)), jnp.arange(steps))[1])(state)


@pytest.mark.parametrize("motion", ["teleport", "wander"])
def test_walls_stay_with_moving_obstacles(motion):
    env, params = jq.make("Grid", map=WALLED, motion=motion, n_obstacles=2)
    states, collision, before, action = _random_walk_states(env, params)
    walls = np.asarray(params.obstacle_map).reshape(-1)
    cells = np.asarray(states.cell)
    assert not walls[cells].any()  # the robot never enters a wall
    # a move whose target is a wall always collides
    h, w = env.spec.height, env.spec.width
    deltas = env.action_deltas[np.asarray(action)]
    r, c = np.asarray(before) // w + deltas[:, 0], np.asarray(before) % w + deltas[:, 1]
    on_grid = (r >= 0) & (r < h) & (c >= 0) & (c < w)
    into_wall = on_grid & walls[np.clip(r, 0, h - 1) * w + np.clip(c, 0, w - 1)]
    assert into_wall.any() and np.asarray(collision)[into_wall].all()
    if motion == "wander":
        assert not walls[np.asarray(states.obstacles)].any()  # wandering obstacles never on walls


def test_wander_obstacles_start_on_the_o_cells():
    env, params = jq.make("Grid", map=WALLED.replace("S..#....", "S..#o..o"))
    assert env.spec.n_obstacles == 2
    reset = jax.jit(jax.vmap(lambda k: env.reset(k, params)[1].obstacles))
    assert [sorted(row) for row in np.asarray(reset(jax.random.split(jax.random.key(0), 3))).tolist()] == [[4, 7]] * 3
    # without 'o' cells, random starts land on free cells other than start and goal
    env, params = jq.make("Grid", map=WALLED, motion="wander", n_obstacles=9)
    walls = np.asarray(params.obstacle_map).reshape(-1)
    starts = jax.jit(jax.vmap(lambda k: env.reset(k, params)[1].obstacles))(jax.random.split(jax.random.key(0), 64))
    starts = np.asarray(starts)
    assert not walls[starts].any() and not np.isin(starts, [0, 23]).any()
    assert all(len(set(row)) == 9 for row in starts.tolist())
    assert len(np.unique(starts)) == int((~walls).sum()) - 2  # every eligible cell is used by some draw


@pytest.mark.slow
def test_teleport_with_walls_exact_model_matches_simulation():
    from jaxqnav import planning

    env, params = jq.make("Grid", map=WALLED, motion="teleport", n_obstacles=2)
    model = planning.cell_model(env, params)
    fail = np.asarray(model.fail)
    walls = np.asarray(params.obstacle_map).reshape(-1)
    target = np.asarray(model.target)
    assert (fail[walls[target] & np.asarray(model.valid_move)] == 1.0).all()
    q = np.asarray(planning.value_iteration(model, 0.9).q)
    exact = float(planning.success_probability_policy(model, planning.greedy_policy_matrix(q), 12)[0])
    mc = float(jq.evaluate(env, params, q, jax.random.key(0), num_trials=4000, max_steps=12).success)
    assert 0.05 < exact < 0.95
    assert abs(mc - exact) < 4 * np.sqrt(exact * (1 - exact) / 4000)
# ------------------------------------------------------- diagonal rule (seed 002)
def _corner_env(rule):
    env = GridWorld(GridSpec(height=3, width=4, n_obstacles=0, connectivity=8, motion="static",
                             diagonal_rule=rule))
    params = env.make_params(start=(0, 0), goal=(2, 3), obstacle_map=SMALL_MAP, reward_collision=-5.0,
                             reward_step=-1.0, reward_diagonal_step=-1.5)
    return env, params


def test_diagonal_rule_by_hand():
    """SMALL_MAP has one wall at (1, 1). From (1, 0) the move up-right to (0, 1)
    and down-right to (2, 1) graze it: allowed with corner cutting, collisions
    without; from (0, 0) down-right is into the wall under both rules."""
    for rule, grazes in (("corner_cutting", False), ("no_corner_cutting", True)):
        env, params = _corner_env(rule)
        step = jax.jit(env.step)
        _, state = env.reset(_key(0), params)
        _, state, r, _, _, info = step(_key(1), state, DOWN, params)  # to (1, 0)
        assert int(state.cell) == 4 and not bool(info.collision)
        for action, target in ((UP_RIGHT, 1), (DOWN_RIGHT, 9)):
            obs, moved, r, _, _, info = step(_key(2), state, action, params)
            assert bool(info.collision) == grazes, (rule, action)
            assert int(obs) == (4 if grazes else target)
            assert float(r) == (-5.0 if grazes else -1.5)
        bits = [(int(state.blocked) >> a) & 1 for a in range(8)]
        # from (1, 0): left, up-left, down-left off the grid, right the wall; up-right and
        # down-right graze it
        assert bits == [0, 0, 1, 1, 1, int(grazes), 1, int(grazes)]
        _, state0 = env.reset(_key(0), params)
        assert (int(state0.blocked) >> DOWN_RIGHT) & 1 == 1


def test_no_corner_cutting_matches_reference_step_by_step():
    omap = parse_ascii_map(STATIC_20X20)
    env, params = jq.make("StaticGrid-20x20", diagonal_rule="no_corner_cutting", reward_collision=-1.0,
                          reward_step=-1.0, reward_diagonal_step=-1.4, reward_goal=5.0)
    ref = RefGrid(20, 20, 0, "static", connectivity=8, start=(0, 1), goal=(18, 19), obstacle_map=omap,
                  reward_goal=5.0, reward_collision=-1.0, reward_step=-1.0, reward_diagonal_step=-1.4,
                  diagonal_rule="no_corner_cutting")
    grazes = []

    def count_grazes(robot, a, collided):  # a diagonal into a free cell stopped by a corner
        (r0, c0), (dr, dc) = robot, env.action_deltas[a]
        if dr and dc and 0 <= r0 + dr < 20 and 0 <= c0 + dc < 20 and not omap[r0 + dr, c0 + dc] and collided:
            grazes.append(a)

    _replay_against_reference(env, params, ref, np.random.default_rng(1).integers(0, 8, size=1500), count_grazes)
    assert len(grazes) > 5  # the rule was exercised


@pytest.mark.slow
@pytest.mark.parametrize("overlap", [False, True])
def test_no_corner_cutting_teleport_collision_probability(overlap):
    """A diagonal move of a teleport grid without corner cutting needs three
    cells free: it collides with probability 1 - C(78, 3) / C(98, 3)... i.e.
    1 - (78 * 77 * 76) / (98 * 97 * 96) for 20 distinct obstacle cells, or
    1 - (1 - 3/98)^20 for 20 independent draws; one next to the goal needs
    two (the goal is never occupied)."""
    env = GridWorld(GridSpec(height=10, width=10, n_obstacles=20, connectivity=8, motion="teleport",
                             diagonal_rule="no_corner_cutting", obstacle_overlap=overlap))
    params = env.default_params()
    _, state0 = env.reset(_key(0), params)

    def rate(cell, action, n=60_000):
        st0 = state0.replace(cell=jnp.int32(cell), layout_anchor=jnp.int32(cell))

        @jax.jit
        def collide(i):
            key = jax.random.fold_in(jax.random.key(11), i)
            st_ = st0.replace(layout_key=rng.key_words(key))
            st_ = st_.replace(blocked=env._blocked_moves(st_.cell, st_.layout_key, st_.layout_anchor,
                                                          st_.obstacles, params))
            return env.step(key, st_, action, params)[5].collision

        return float(np.mean(np.asarray(jax.vmap(collide)(jnp.arange(n))))), n

    for cell, action, m in ((44, DOWN_RIGHT, 3), (88, DOWN_RIGHT, 2), (44, RIGHT, 1)):
        hits, n = rate(cell, action)
        p = 1 - (1 - m / 98) ** 20 if overlap else 1 - np.prod([(78 - i) / (98 - i) for i in range(m)])
        assert abs(hits - p) < 4 * np.sqrt(p * (1 - p) / n), (cell, action, hits, p)
    assert blocked_probability(10, 10, 20, overlap=True, cells=3) == pytest.approx(1 - (95 / 98) ** 20)
    assert blocked_probability(10, 10, 20, cells=3) == pytest.approx(1 - (78 * 77 * 76) / (98 * 97 * 96))


def test_no_corner_cutting_can_make_a_goal_unreachable():
    gap = ".#.\n#..\n..."  # (0, 0) leaves only by the diagonal between two walls
    for rule, ok in (("corner_cutting", True), ("no_corner_cutting", False)):
        env = GridWorld(GridSpec(height=3, width=3, n_obstacles=0, connectivity=8, motion="static",
                                 diagonal_rule=rule))
        if ok:
            env.make_params(start=(0, 0), goal=(2, 2), obstacle_map=gap)
        else:
            with pytest.raises(ValueError, match="goal: .* unreachable .* no corner cutting"):
                env.make_params(start=(0, 0), goal=(2, 2), obstacle_map=gap)


@pytest.mark.parametrize("kwargs, message", [
    (dict(connectivity=8, diagonal_rule="strict"), "diagonal_rule: must be one of"),
    (dict(connectivity=4, diagonal_rule="no_corner_cutting"), "diagonal_rule: 'no_corner_cutting' needs connectivity=8"),
    (dict(connectivity=8, diagonal_rule="no_corner_cutting", obstacle_sampling="marginal"),
     "diagonal_rule: 'no_corner_cutting' needs obstacle_sampling='full'"),
])
def test_bad_diagonal_rule(kwargs, message):
    with pytest.raises(ValueError, match=message):
        GridSpec(**kwargs)


def test_track_targets():
    env, params = _corner_env("corner_cutting")
    _, state = env.reset(_key(0), params)
    cell, targets = env.track_targets(state)
    # from (0, 0): up, left and the three diagonals up/left are off the grid (the robot's own cell)
    assert int(cell) == 0 and np.asarray(targets).tolist() == [0, 4, 0, 1, 0, 0, 0, 5]
    assert env.track_cells == 12


@pytest.mark.slow
def test_many_wander_obstacles_loop_gives_the_unrolled_result(monkeypatch):
    """Above WANDER_UNROLL_MAX obstacles the wander move runs as a loop over the
    obstacles (compile time), drawing the same words: the states of a random
    walk equal those of the unrolled program, for both wander rules."""
    from jaxqnav.envs import grid as grid_module

    for rule in ("minigrid", "von_neumann"):
        env, params = jq.make("WanderGrid-10x10", n_obstacles=14, observation="cell", wander_rule=rule)
        assert env.spec.n_obstacles > grid_module.WANDER_UNROLL_MAX
        looped = _random_walk_states(env, params, steps=60, seed=3)
        monkeypatch.setattr(grid_module, "WANDER_UNROLL_MAX", 100)
        unrolled = _random_walk_states(env, params, steps=60, seed=3)
        monkeypatch.setattr(grid_module, "WANDER_UNROLL_MAX", 12)
        for a, b in zip(jax.tree.leaves(looped), jax.tree.leaves(unrolled)):
            assert np.array_equal(np.asarray(a), np.asarray(b)), rule


@pytest.mark.slow
def test_many_distinct_obstacles_loop_gives_the_unrolled_layouts(monkeypatch):
    """Above DISTINCT_UNROLL_MAX obstacles Floyd's draws run as a loop: the same
    layouts (a wander reset's obstacles, teleport layouts and their collisions
    along a walk) as the unrolled program."""
    from jaxqnav.envs import grid as grid_module

    wander, wparams = jq.make("WanderGrid-10x10", n_obstacles=26, observation="cell")
    teleport, tparams = jq.make("TeleportGrid-10x10", n_obstacles=26)
    assert teleport.spec.n_obstacles > grid_module.DISTINCT_UNROLL_MAX
    keys = jax.random.split(jax.random.key(4), 16)

    def layouts():
        starts = jax.jit(jax.vmap(lambda k: wander.reset(k, wparams).state.obstacles))(keys)
        return starts, _random_walk_states(teleport, tparams, steps=30, seed=5)

    looped = layouts()
    monkeypatch.setattr(grid_module, "DISTINCT_UNROLL_MAX", 100)
    unrolled = layouts()
    assert all(len(set(row)) == 26 for row in np.asarray(looped[0]).tolist())
    for a, b in zip(jax.tree.leaves(looped), jax.tree.leaves(unrolled)):
        assert np.array_equal(np.asarray(a), np.asarray(b))


@pytest.mark.slow
def test_many_independent_obstacles_array_test_gives_the_unrolled_result(monkeypatch):
    """Above LAYOUT_UNROLL_MAX independently drawn obstacles the layout test runs
    over the K words as an array axis: the same collisions and observations
    along a walk as the unrolled program (K = 70 of 98 cells, full sampling;
    the threshold lowered to 64 so that the test compiles fast)."""
    from jaxqnav.envs import grid as grid_module

    env, params = jq.make("TeleportGrid-10x10", n_obstacles=70, obstacle_overlap=True, obstacle_sampling="full")
    monkeypatch.setattr(grid_module, "LAYOUT_UNROLL_MAX", 64)
    array_axis = _random_walk_states(env, params, steps=40, seed=6)
    monkeypatch.setattr(grid_module, "LAYOUT_UNROLL_MAX", 100)
    unrolled = _random_walk_states(env, params, steps=40, seed=6)
    for a, b in zip(jax.tree.leaves(array_axis), jax.tree.leaves(unrolled)):
        assert np.array_equal(np.asarray(a), np.asarray(b))
