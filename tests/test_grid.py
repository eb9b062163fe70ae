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
            assert cells.shape == (20,)
            assert int(state.cell) not in cells and goal not in cells
            assert cells.min() >= 0 and cells.max() < 100
            r, c = divmod(int(state.cell), 10)
            for a, (dr, dc) in enumerate(deltas):
                rr, cc = r + dr, c + dc
                expected = not (0 <= rr < 10 and 0 <= cc < 10) or (rr * 10 + cc) in cells
                assert ((int(state.blocked) >> a) & 1) == expected
            _, state, *_ = step(_key(1000 * i + t), state, t % 4, params)


def test_blocked_probability_formula():
    assert blocked_probability(10, 10, 20) == pytest.approx(1 - (97 / 98) ** 20)
    assert blocked_probability(10, 10, 0) == 0.0


def test_teleport_blocked_probability_chi_square(teleport):
    """From a fixed state, a move to a non-goal cell collides with probability
    1 - (1 - 1/98)^20 (independent draws), measured through env.step."""
    env, params = teleport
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
    p = blocked_probability(10, 10, 20)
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


def test_wander_obstacles_move_to_free_neighbours_and_collision_terminates():
    env, params = jq.make("WanderGrid-10x10", n_obstacles=30, observation="cell")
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
            assert np.all(np.abs(ra - rb) + np.abs(ca - cb) <= 1)
            assert len(set(after.tolist())) == len(after)
            if bool(info.collision):
                saw_collision = True
                assert bool(term) and float(r) == float(params.reward_collision)
                break
            if bool(term):
                break
    assert saw_collision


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
                  reward_diagonal_step=float(params.reward_diagonal_step))
    actions = np.random.default_rng(0).integers(0, 8, size=400)
    _, state = env.reset(_key(0), params)
    ref.reset()
    step = jax.jit(env.step)
    for t, a in enumerate(actions):
        obs, state, r, term, _, info = step(_key(t), state, int(a), params)
        cell, rr, rterm, rcol, rsuc = ref.step(int(a))
        assert int(obs) == cell[0] * 20 + cell[1]
        assert float(r) == pytest.approx(rr, abs=1e-6)
        assert (bool(term), bool(info.collision)) == (rterm, rcol)
        if rterm:
            _, state = env.reset(_key(t), params)
            ref.reset()


@pytest.mark.parametrize("name", ["teleport", "wander"])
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
                  rng=np.random.default_rng(3))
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


def test_marginal_sampling_identical_in_distribution_to_full():
    """Under a fixed policy, episode lengths, successes and collisions of the
    marginal mode match the full simulation (two-sample tests)."""
    from jaxqnav.evaluation import _evaluate_impl  # noqa: F401  (module import check)

    q = np.zeros((100, 4), np.float32)
    q[0:9, RIGHT] = 1.0
    q[[r * 10 + 9 for r in range(9)], DOWN] = 1.0
    q = jnp.asarray(q)
    results = {}
    for mode in ("full", "marginal"):
        env, params = jq.make("TeleportGrid-10x10", obstacle_sampling=mode)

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
    actions = np.random.default_rng(1).integers(0, 8, size=1500)
    _, state = env.reset(_key(0), params)
    ref.reset()
    step = jax.jit(env.step)
    grazes = 0
    for t, a in enumerate(actions):
        r0, c0 = ref.robot
        obs, state, r, term, _, info = step(_key(t), state, int(a), params)
        cell, rr, rterm, rcol, _ = ref.step(int(a))
        dr, dc = env.action_deltas[a]
        if dr and dc and 0 <= r0 + dr < 20 and 0 <= c0 + dc < 20 and not omap[r0 + dr, c0 + dc] and rcol:
            grazes += 1
        assert int(obs) == cell[0] * 20 + cell[1]
        assert float(r) == pytest.approx(rr, abs=1e-6)
        assert (bool(term), bool(info.collision)) == (rterm, rcol)
        if rterm:
            _, state = env.reset(_key(t), params)
            ref.reset()
    assert grazes > 5  # the rule was exercised


def test_no_corner_cutting_teleport_collision_probability():
    """A diagonal move of a teleport grid without corner cutting needs three
    cells free: it collides with probability 1 - (1 - 3/98)^20, one next to
    the goal with 1 - (1 - 2/98)^20 (the goal is never occupied)."""
    env = GridWorld(GridSpec(height=10, width=10, n_obstacles=20, connectivity=8, motion="teleport",
                             diagonal_rule="no_corner_cutting"))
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
        p = 1 - (1 - m / 98) ** 20
        assert abs(hits - p) < 4 * np.sqrt(p * (1 - p) / n), (cell, action, hits, p)
    assert blocked_probability(10, 10, 20, cells=3) == pytest.approx(1 - (95 / 98) ** 20)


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
