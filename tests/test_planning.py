"""Exact planners: hand-checked grids, exhaustive policy enumeration, Monte
Carlo agreement, shortest paths and bad input."""

import itertools
import math

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav import planning
from jaxqnav.envs import GridSpec, GridWorld, blocked_probability
from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map
from jaxqnav.evaluation import evaluate

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def _corridor():
    env = GridWorld(GridSpec(height=2, width=3, n_obstacles=0, connectivity=4, motion="static"))
    params = env.make_params(start=(0, 0), goal=(0, 2), obstacle_map="...\n.#.",
                             reward_goal=10.0, reward_collision=-1.0, reward_step=-1.0)
    return env, params


@pytest.mark.slow
def test_static_corridor_by_hand():
    env, params = _corridor()
    model = planning.cell_model(env, params)
    res = planning.value_iteration(model, 0.5)
    v = np.asarray(res.v)
    # cell 1 (0,1): one step right to the goal: -1 + 10 = 9. cell 0: -1 + 0.5 * 9 = 3.5.
    # cell 5 (1,2): up to the goal: 9. cell 3 (1,0): up to 0: -1 + 0.5 * 3.5 = 0.75.
    assert v[2] == 0.0
    np.testing.assert_allclose(v[[0, 1, 3, 5]], [3.5, 9.0, 0.75, 9.0], rtol=1e-6)
    q = np.asarray(res.q)
    assert q[0, RIGHT] == pytest.approx(3.5) and q[0, UP] == pytest.approx(-1 + 0.5 * 3.5)
    assert q[3, RIGHT] == pytest.approx(-1 + 0.5 * 0.75)  # into the wall: stays
    np.testing.assert_allclose(res.policy[0], [0, 0, 0, 1])
    # finite horizon: from cell 0 the goal needs 2 steps
    p = np.asarray(planning.success_probability_optimal(model, jnp.array([1, 2, 3])))
    assert p[:, 0].tolist() == [0.0, 1.0, 1.0] and p[:, 3].tolist() == [0.0, 0.0, 1.0]


def _tiny_teleport():
    env = GridWorld(GridSpec(height=2, width=3, n_obstacles=1, connectivity=4, motion="teleport"))
    params = env.make_params(start=(0, 0), goal=(1, 2), reward_goal=1.0, reward_collision=-0.3,
                             reward_step=-0.05)
    return env, params


def test_value_iteration_equals_exhaustive_enumeration():
    """On a 2x3 teleport grid (p = 1/4), the best of all 4**5 deterministic
    stationary policies, each evaluated by solving its linear system, equals V*."""
    env, params = _tiny_teleport()
    model = planning.cell_model(env, params)
    gamma = 0.9
    target, fail = np.asarray(model.target), np.asarray(model.fail, np.float64)
    r_move, r_fail = np.asarray(model.reward_move, np.float64), float(model.reward_fail)
    goal, n = int(model.goal), 6
    others = [s for s in range(n) if s != goal]
    best = np.full(n, -np.inf)
    for actions in itertools.product(range(4), repeat=len(others)):
        p = np.zeros((n, n))
        r = np.zeros(n)
        for s, a in zip(others, actions):
            p[s, s] += fail[s, a]
            if target[s, a] != goal:
                p[s, target[s, a]] += 1 - fail[s, a]
            r[s] = fail[s, a] * r_fail + (1 - fail[s, a]) * r_move[s, a]
        v = np.linalg.solve(np.eye(n) - gamma * p, r)
        best = np.maximum(best, v)
    res = planning.value_iteration(model, gamma, tol=1e-8)
    np.testing.assert_allclose(np.asarray(res.v)[others], best[others], rtol=1e-5, atol=1e-6)


def test_finite_horizon_equals_enumeration_of_histories():
    """P^pi_T by DP equals brute-force summation over all outcome sequences."""
    env, params = _tiny_teleport()
    model = planning.cell_model(env, params)
    policy = planning.random_walk_policy(model)
    target, fail, pol = (np.asarray(x, np.float64) for x in (model.target, model.fail, policy))
    goal = int(model.goal)

    def reach(s, steps):
        if s == goal:
            return 1.0
        if steps == 0:
            return 0.0
        total = 0.0
        for a in range(4):
            if pol[s, a] == 0:
                continue
            t = int(target[s, a])
            total += pol[s, a] * (fail[s, a] * reach(s, steps - 1) + (1 - fail[s, a]) * reach(t, steps - 1))
        return total

    dp = np.asarray(planning.success_probability_policy(model, policy, jnp.array([1, 3, 6])))
    for i, horizon in enumerate([1, 3, 6]):
        assert dp[i, 0] == pytest.approx(reach(0, horizon), rel=1e-5)


@pytest.mark.slow
def test_monte_carlo_within_four_standard_errors(teleport):
    env, params = teleport
    model = planning.cell_model(env, params)
    vi = planning.value_iteration(model, 0.95)
    horizons = jnp.array([18, 22, 30])
    exact = np.asarray(planning.success_probability_policy(model, vi.policy, horizons))[:, 0]
    start = 0
    for i, horizon in enumerate([18, 22, 30]):
        res = evaluate(env, params, vi.q, jax.random.key(i), 4000, horizon)
        se = math.sqrt(exact[i] * (1 - exact[i]) / 4000) + 1e-9
        assert abs(float(res.success) - exact[i]) < 4 * se + 1e-6, (horizon, float(res.success), exact[i])
    # the random walker (Algorithm 2): greedy on a table that ties every in-grid
    # move and ranks off-grid moves last is a uniform choice of in-grid moves
    walker = planning.random_walk_policy(model)
    q_walk = jnp.where(model.valid_move, 0.0, -1.0)
    for horizon in (50, 200):
        exact_rw = float(planning.success_probability_policy(model, walker, horizon)[start])
        res = evaluate(env, params, q_walk, jax.random.key(horizon), 4000, horizon)
        se = math.sqrt(exact_rw * (1 - exact_rw) / 4000) + 1e-9
        assert abs(float(res.success) - exact_rw) < 4 * se + 1e-6, (horizon, float(res.success), exact_rw)


def test_optimal_dominates_and_is_monotone(teleport):
    env, params = teleport
    model = planning.cell_model(env, params)
    horizons = jnp.array([18, 50, 100, 200])
    best = np.asarray(planning.success_probability_optimal(model, horizons))
    walk = np.asarray(planning.success_probability_policy(model, planning.random_walk_policy(model), horizons))
    assert np.all(best >= walk - 1e-6)
    assert np.all(np.diff(best, axis=0) >= -1e-6) and np.all(np.diff(walk, axis=0) >= -1e-6)
    # from the start, 18 moves are needed; 17 of them can be blocked
    p = blocked_probability(10, 10, 20)
    assert best[0, 0] == pytest.approx((1 - p) ** 17, rel=1e-4)


@pytest.mark.slow
def test_vmappable_over_goals_and_gamma(teleport):
    env, params = teleport
    goals = jnp.array([[9, 9], [0, 1], [5, 5]])

    def v_start(goal, gamma):
        model = planning.cell_model(env, params.replace(goal=goal))
        return planning.value_iteration(model, gamma).v[0]

    out = jax.vmap(jax.vmap(v_start, in_axes=(None, 0)), in_axes=(0, None))(goals, jnp.array([0.5, 0.9, 0.99]))
    assert out.shape == (3, 3)
    # the goal next to the start is reached at once (never blocked): one step and the bonus
    np.testing.assert_allclose(out[1], float(params.reward_step + params.reward_goal), rtol=1e-6)
    single = v_start(goals[2], 0.9)
    assert float(single) == pytest.approx(float(out[2, 1]), rel=1e-6)


def test_shortest_path_seed002():
    omap = parse_ascii_map(STATIC_20X20)
    sp = planning.shortest_path(omap, (0, 1), (18, 19), 8)
    assert sp.length == pytest.approx(11 * math.sqrt(2) + 14)
    assert sp.path[0] == (0, 1) and sp.path[-1] == (18, 19)
    assert all(not omap[r, c] for r, c in sp.path)
    steps = np.diff(np.array(sp.path), axis=0)
    assert np.all(np.abs(steps).max(axis=1) == 1)
    assert sum(math.sqrt(2) if abs(a) + abs(b) == 2 else 1.0 for a, b in steps) == pytest.approx(sp.length)
    sp4 = planning.shortest_path(omap, (0, 1), (18, 19), 4)
    assert sp4.length >= 36 and sp4.length == int(sp4.length)


def _bfs_moves(omap, start, corner_cutting=True):
    """The number of 8-connected moves from ``start`` to every cell (breadth-first search, every
    move one hop; inf where unreachable): the hop count written out independently of
    planning.shortest_path's Dijkstra."""
    from collections import deque

    h, w = omap.shape
    dist = np.full((h, w), np.inf)
    dist[start] = 0
    todo = deque([start])
    while todo:
        r, c = todo.popleft()
        for dr in (-1, 0, 1):
            for dc in (-1, 0, 1):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or omap[rr, cc]:
                    continue
                if dr and dc and not corner_cutting and (omap[r + dr, c] or omap[r, c + dc]):
                    continue
                if dist[rr, cc] == np.inf:
                    dist[rr, cc] = dist[r, c] + 1
                    todo.append((rr, cc))
    return dist


def test_shortest_path_by_hop_count():
    """diagonal_cost="one" (a diagonal counts as one move): on an open grid the distance is the
    Chebyshev distance max(|dr|, |dc|) (the Euclidean length: sqrt(2) min + (max - min)); on
    seed 002's map it equals a breadth-first search's move count from every cell, with and
    without corner cutting, and the Euclidean shortest path (11 diagonal + 14 straight) is one
    of the fewest-move paths there (25 moves)."""
    open_map = np.zeros((6, 7), bool)
    rows, cols = np.meshgrid(np.arange(6), np.arange(7), indexing="ij")
    dr, dc = np.abs(rows - 1), np.abs(cols - 2)
    hops = planning.shortest_path(open_map, (1, 2), (5, 6), 8, diagonal_cost="one")
    np.testing.assert_array_equal(hops.distance, np.maximum(dr, dc))
    assert hops.length == 4.0 and len(hops.path) == 5
    euclid = planning.shortest_path(open_map, (1, 2), (5, 6), 8)
    np.testing.assert_allclose(euclid.distance, math.sqrt(2) * np.minimum(dr, dc) + np.abs(dr - dc), atol=1e-12)
    omap = parse_ascii_map(STATIC_20X20)
    for cut in (True, False):
        sp = planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=cut, diagonal_cost="one")
        np.testing.assert_array_equal(sp.distance, _bfs_moves(omap, (0, 1), cut))
    assert planning.shortest_path(omap, (0, 1), (18, 19), 8, diagonal_cost="one").length == 25.0
    assert len(planning.shortest_path(omap, (0, 1), (18, 19), 8).path) - 1 == 25
    env, params = jq.make("StaticGrid-20x20")
    np.testing.assert_array_equal(planning.move_lengths(env, "one"), np.ones(8, np.float32))
    np.testing.assert_allclose(planning.move_lengths(env), [1, 1, 1, 1] + [math.sqrt(2)] * 4, rtol=1e-7)
    to_goal = planning.cost_to_goal(env, params, diagonal_cost="one").reshape(20, 20)
    np.testing.assert_array_equal(to_goal, _bfs_moves(omap, (18, 19)))
    with pytest.raises(ValueError, match="diagonal_cost: one of \\['one', 'sqrt2'\\], got 'hops'"):
        planning.shortest_path(omap, (0, 1), (18, 19), 8, diagonal_cost="hops")
    with pytest.raises(ValueError, match="diagonal_cost"):
        planning.move_lengths(env, 1.0)


@pytest.mark.slow
def test_value_iteration_recovers_shortest_path_length(static20):
    """With gamma = 1, step costs 1 / sqrt(2) and no goal reward, -V*(start) is
    the shortest path length."""
    env, _ = static20
    _, params = jq.make("StaticGrid-20x20", reward_goal=0.0, reward_step=-1.0,
                        reward_diagonal_step=-math.sqrt(2), reward_collision=-5.0)
    res = planning.value_iteration(planning.cell_model(env, params), 1.0, tol=1e-7)
    assert -float(res.v[1]) == pytest.approx(11 * math.sqrt(2) + 14, rel=1e-5)


def test_unreachable_goal_gives_infinite_path():
    omap = parse_ascii_map("..#.\n..#.\n..#.")
    assert planning.shortest_path(omap, (0, 0), (0, 3), 8).length == math.inf


def test_bad_input():
    env, params = jq.make("WanderGrid-10x10")
    with pytest.raises(ValueError, match="motion: 'wander'"):
        planning.cell_model(env, params)
    env, params = jq.make("TeleportGrid-10x10", move_probability=0.5)
    with pytest.raises(ValueError, match="move_probability"):
        planning.cell_model(env, params)


@pytest.mark.slow
def test_expected_steps_and_epsilon_greedy_policy(teleport):
    env, params = teleport
    model = planning.cell_model(env, params)
    vi = planning.value_iteration(model, 0.95)
    p = blocked_probability(10, 10, 20)
    # greedy on Q*: 17 moves that may be blocked, then the goal: 17 / (1 - p) + 1 (T large)
    e = float(planning.expected_steps_policy(model, vi.policy, 2000)[0])
    assert e == pytest.approx(17 / (1 - p) + 1, rel=1e-4)
    # truncated: E[min(tau, 18)] = 18 whenever tau >= 18, which is always
    assert float(planning.expected_steps_policy(model, vi.policy, 18)[0]) == pytest.approx(18.0)
    pol = planning.epsilon_greedy_policy_matrix(vi.q, 0.2)
    np.testing.assert_allclose(np.asarray(pol).sum(axis=1), 1.0, rtol=1e-6)
    # Monte Carlo of epsilon-greedy on Q* within 4 standard errors
    from jaxqnav.evaluation import epsilon_greedy_policy

    exact = float(planning.success_probability_policy(model, pol, 40)[0])
    res = evaluate(env, params, vi.q, jax.random.key(7), 4000, 40, policy=epsilon_greedy_policy(0.2))
    assert abs(float(res.success) - exact) < 4 * math.sqrt(exact * (1 - exact) / 4000) + 1e-6


def test_greedy_policy_of_value_iteration_inside_one_jit(teleport):
    # value iteration, its greedy policy and the finite-horizon DP compiled together give the same
    # numbers as step by step (XLA once rewrote the exact-tie test so that whole rows lost every action)
    env, params = teleport

    def chain(p):
        model = planning.cell_model(env, p)
        policy = planning.greedy_policy_matrix(planning.value_iteration(model, 0.95).q)
        return planning.success_probability_policy(model, policy, 100)[0], policy

    eager_success, eager_policy = chain(params)
    jit_success, jit_policy = jax.jit(chain)(params)
    np.testing.assert_allclose(np.asarray(jit_policy).sum(axis=1), 1.0, atol=1e-6)
    assert abs(float(jit_success) - float(eager_success)) < 1e-5 and float(eager_success) > 0.99
    success, length = planning.epsilon_greedy_on_q_star(env, params, 0.95, 0.1, 100)
    assert success > 0.99 and 18.0 < length < 40.0
POCKET = """
.....
.###.
.#.#.
.###.
.....
"""


def test_value_iteration_masks_pockets_the_goal_cannot_be_reached_from():
    """At gamma = 1 a walled-off cell has no finite value (its return falls
    without bound): it is masked, the rest converges to minus the shortest
    path cost (an independent Dijkstra)."""
    env = GridWorld(GridSpec(height=5, width=5, n_obstacles=0, connectivity=8, motion="static"))
    params = env.make_params(start=(0, 0), goal=(4, 4), obstacle_map=POCKET, reward_goal=0.0, reward_step=-1.0,
                             reward_collision=-1.0)
    model = planning.cell_model(env, params)
    res = planning.value_iteration(model, 1.0, tol=1e-6)
    masked = np.asarray(res.masked).reshape(5, 5)
    assert bool(res.converged) and int(res.iterations) < 50
    expected = np.zeros((5, 5), bool)
    expected[2, 2] = True  # the pocket; wall cells can step out, so they are not masked
    assert np.array_equal(masked, expected)
    assert np.isneginf(np.asarray(res.v)[12]) and np.isneginf(np.asarray(res.q)[12]).all()
    np.testing.assert_allclose(np.asarray(res.policy).sum(axis=1), 1.0, rtol=1e-6)
    omap = parse_ascii_map(POCKET)
    to_goal = planning.shortest_path(omap, (4, 4), (0, 0), 8).distance  # moves are symmetric
    free = ~omap & ~expected
    np.testing.assert_allclose(np.asarray(res.v).reshape(5, 5)[free], -to_goal[free], rtol=1e-5)
    # gamma < 1: a contraction, nothing masked, the pocket's value is finite
    res = planning.value_iteration(model, 0.9)
    assert not np.asarray(res.masked).any() and np.isfinite(np.asarray(res.v)).all()
    assert float(res.v[12]) == pytest.approx(-1.0 / (1 - 0.9), rel=1e-4)  # it collides forever


@pytest.mark.slow
def test_value_iteration_without_a_fixed_point_raises_or_reports():
    """Positive step rewards at gamma = 1: loops pay, values grow without
    bound. Called directly it raises; under jit it reports converged False."""
    env, params = jq.make("TeleportGrid-10x10", height=3, width=3, n_obstacles=1, reward_step=0.1)
    model = planning.cell_model(env, params)
    with pytest.raises(ValueError, match="value_iteration: no fixed point after 200 iterations"):
        planning.value_iteration(model, 1.0, max_iterations=200)
    res = jax.jit(lambda m: planning.value_iteration(m, 1.0, max_iterations=200))(model)
    assert not bool(res.converged) and int(res.iterations) == 200


# ----------------------------------------------------- best epsilon-greedy bound
def _hand_2x2(p_block):
    """A 2x2 teleport grid (start 0, goal 3) written out by hand: ``target[s, a]``
    and ``fail[s, a]`` for up, down, left, right."""
    target = np.zeros((4, 4), int)
    fail = np.zeros((4, 4))
    for s in range(4):
        r, c = divmod(s, 2)
        for a, (dr, dc) in enumerate([(-1, 0), (1, 0), (0, -1), (0, 1)]):
            rr, cc = r + dr, c + dc
            if not (0 <= rr < 2 and 0 <= cc < 2):
                target[s, a], fail[s, a] = s, 1.0
            else:
                target[s, a] = 2 * rr + cc
                fail[s, a] = 0.0 if target[s, a] == 3 else p_block
    return target, fail


def _brute_force_best(target, fail, epsilon, horizon, start=0, goal=3):
    """The best success probability over every non-stationary deterministic
    choice rule (one chosen action per step and non-goal cell, 4**(3T) rules),
    each evaluated forward from the start with the epsilon mixture."""
    others = [s for s in range(4) if s != goal]
    rules = np.array(list(itertools.product(range(4), repeat=len(others) * horizon)), np.int8)
    rules = rules.reshape(len(rules), horizon, len(others))
    dist = np.zeros((len(rules), 4))
    dist[:, start] = 1.0
    for t in range(horizon):
        new = np.zeros_like(dist)
        new[:, goal] = dist[:, goal]
        for i, s in enumerate(others):
            chosen = rules[:, t, i]
            for a in range(4):
                prob_a = (1 - epsilon) * (chosen == a) + epsilon / 4
                mass = dist[:, s] * prob_a
                new[:, s] += mass * fail[s, a]
                new[:, target[s, a]] += mass * (1 - fail[s, a])
        dist = new
    return dist[:, goal].max()


@pytest.mark.slow
def test_best_epsilon_equals_brute_force_enumeration_of_policies():
    env = GridWorld(GridSpec(height=2, width=2, n_obstacles=1, connectivity=4, motion="teleport",
                             obstacle_overlap=True))
    params = env.make_params(start=(0, 0), goal=(1, 1))
    model = planning.cell_model(env, params)
    target, fail = _hand_2x2(0.5)  # one obstacle among the 2 cells other than robot and goal
    np.testing.assert_array_equal(np.asarray(model.target), target)
    np.testing.assert_allclose(np.asarray(model.fail), fail)
    for epsilon in (0.0, 0.3, 0.7, 1.0):
        dp = np.asarray(planning.success_probability_best_epsilon(model, epsilon, jnp.array([1, 2, 3])))
        for i, horizon in enumerate((1, 2, 3)):
            assert dp[i, 0] == pytest.approx(_brute_force_best(target, fail, epsilon, horizon), abs=1e-6), \
                (epsilon, horizon)


@pytest.mark.slow
def test_best_epsilon_limits_and_dominance(teleport):
    env, params = teleport
    model = planning.cell_model(env, params)
    horizons = jnp.array([20, 100])
    np.testing.assert_allclose(planning.success_probability_best_epsilon(model, 0.0, horizons),
                               planning.success_probability_optimal(model, horizons), atol=1e-6)
    uniform = jnp.full(model.target.shape, 0.25)
    np.testing.assert_allclose(planning.success_probability_best_epsilon(model, 1.0, horizons),
                               planning.success_probability_policy(model, uniform, horizons), atol=1e-6)
    # every epsilon-greedy policy lies below it, epsilon-greedy on Q* included
    q_star = planning.value_iteration(model, 0.95).q
    for epsilon in (0.1, 0.5, 0.9):
        bound = np.asarray(planning.success_probability_best_epsilon(model, epsilon, horizons))
        on_q_star = np.asarray(planning.success_probability_policy(
            model, planning.epsilon_greedy_policy_matrix(q_star, epsilon), horizons))
        assert np.all(bound >= on_q_star - 1e-6)
    # ... and at epsilon 0.9 strictly: Q* is greedy-optimal, not optimal for the exploring policy
    bound = planning.best_epsilon_greedy_success(env, params, 0.9, 100)
    limit, _ = planning.epsilon_greedy_on_q_star(env, params, 0.95, 0.9, 100)
    assert bound > limit + 0.01, (bound, limit)


def test_best_epsilon_vmaps_over_epsilon_goals_and_horizons(teleport):
    env, params = teleport
    goals = jnp.array([[9, 9], [0, 1], [5, 5]])
    epsilons = jnp.array([0.0, 0.4, 1.0])

    def one(goal, epsilon):
        model = planning.cell_model(env, params.replace(goal=goal))
        return planning.success_probability_best_epsilon(model, epsilon, jnp.array([1, 10, 40]))[:, 0]

    out = np.asarray(jax.vmap(jax.vmap(one, in_axes=(None, 0)), in_axes=(0, None))(goals, epsilons))
    assert out.shape == (3, 3, 3)
    for i, goal in enumerate(goals):
        model = planning.cell_model(env, params.replace(goal=goal))
        for j, epsilon in enumerate([0.0, 0.4, 1.0]):
            single = np.asarray(planning.success_probability_best_epsilon(model, epsilon, jnp.array([1, 10, 40])))
            np.testing.assert_allclose(out[i, j], single[:, 0], rtol=1e-6)
    # the goal right of the start, T = 1: the chosen move (right, never blocked into the
    # goal) with probability 0.6, or exploring into it: 0.4 / 4
    assert out[1, 1, 0] == pytest.approx(0.6 + 0.1, rel=1e-6)


def test_best_epsilon_bad_input(teleport):
    env, params = teleport
    model = planning.cell_model(env, params)
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match=r"epsilon: .* outside the allowed range \[0, 1\]"):
            planning.success_probability_best_epsilon(model, bad, 100)
    with pytest.warns(DeprecationWarning, match="epsilon_greedy_on_q_star"):
        planning.epsilon_greedy_optimum(env, params, 0.95, 0.1, 50)
# ------------------------------------------------------- diagonal rule (seed 002)
def _relaxation_distances(omap, source, corner_cutting):
    """Brute-force shortest-path lengths from ``source``: relax every move of
    every cell until nothing changes (Bellman-Ford; no priority queue)."""
    h, w = omap.shape
    dist = np.full((h, w), np.inf)
    dist[source] = 0.0
    changed = True
    while changed:
        changed = False
        for r, c in itertools.product(range(h), range(w)):
            if omap[r, c] or not np.isfinite(dist[r, c]):
                continue
            for dr, dc in itertools.product((-1, 0, 1), repeat=2):
                rr, cc = r + dr, c + dc
                if (dr, dc) == (0, 0) or not (0 <= rr < h and 0 <= cc < w) or omap[rr, cc]:
                    continue
                if dr and dc and not corner_cutting and (omap[r + dr, c] or omap[r, c + dc]):
                    continue
                d = dist[r, c] + (math.sqrt(2) if dr and dc else 1.0)
                if d < dist[rr, cc] - 1e-12:
                    dist[rr, cc] = d
                    changed = True
    return dist


def test_shortest_path_both_diagonal_rules_seed002():
    omap = parse_ascii_map(STATIC_20X20)
    for corner_cutting, (diag, straight) in ((True, (11, 14)), (False, (7, 22))):
        sp = planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=corner_cutting)
        ref = _relaxation_distances(omap, (0, 1), corner_cutting)
        np.testing.assert_allclose(sp.distance, ref, rtol=0, atol=1e-9)
        assert sp.length == pytest.approx(diag * math.sqrt(2) + straight)
        steps = np.diff(np.array(sp.path), axis=0)
        n_diag = int((np.abs(steps).sum(axis=1) == 2).sum())
        assert (n_diag, len(steps) - n_diag) == (diag, straight)
        cuts = sum(1 for (r, c), (dr, dc) in zip(sp.path[:-1], steps)
                   if dr and dc and (omap[r + dr, c] or omap[r, c + dc]))
        # the README: 4 of the 11 diagonals of the corner-cutting path cut a wall corner
        assert cuts == (4 if corner_cutting else 0)


def test_cell_model_and_value_iteration_without_corner_cutting():
    omap = parse_ascii_map(STATIC_20X20)
    env, params = jq.make("StaticGrid-20x20", diagonal_rule="no_corner_cutting", reward_goal=0.0,
                          reward_step=-1.0, reward_diagonal_step=-math.sqrt(2), reward_collision=-5.0)
    model = planning.cell_model(env, params)
    fail = np.asarray(model.fail).reshape(20, 20, 8)
    for (r, c), (a, (dr, dc)) in itertools.product(itertools.product(range(20), range(20)),
                                                   enumerate(env.action_deltas.tolist())):
        rr, cc = r + dr, c + dc
        blocked = not (0 <= rr < 20 and 0 <= cc < 20) or omap[rr, cc] or \
            (dr != 0 and dc != 0 and (omap[r + dr, c] or omap[r, c + dc]))
        assert fail[r, c, a] == float(blocked), (r, c, a)
    res = planning.value_iteration(model, 1.0, tol=1e-7)
    assert -float(res.v[1]) == pytest.approx(7 * math.sqrt(2) + 22, rel=1e-5)
    np.testing.assert_allclose(planning.cost_to_goal(env, params),
                               _relaxation_distances(omap, (18, 19), False).ravel(), atol=1e-9)


@pytest.mark.parametrize("overlap", [False, True])
def test_cell_model_teleport_without_corner_cutting(overlap):
    """m needed cells (by hand): all missed by 20 distinct obstacle cells with
    probability C(98-m, 20) / C(98, 20), by 20 independent draws (1 - m/98)^20."""
    env = GridWorld(GridSpec(height=10, width=10, n_obstacles=20, connectivity=8, motion="teleport",
                             diagonal_rule="no_corner_cutting", obstacle_overlap=overlap))
    model = planning.cell_model(env, env.default_params())
    fail = np.asarray(model.fail)
    if overlap:
        p = [1 - (1 - m / 98) ** 20 for m in range(4)]
    else:
        p = [1 - math.comb(98 - m, 20) / math.comb(98, 20) for m in range(4)]
    assert fail[44, 7] == pytest.approx(p[3]) and fail[44, 3] == pytest.approx(p[1])
    assert fail[88, 7] == pytest.approx(p[2])  # into the goal (9, 9): its two orthogonal cells only
    assert fail[89, 1] == 0.0 and fail[0, 4] == 1.0  # (8, 9) down into the goal; off the grid


# ------------------------------------------------------------ greedy path check
def _greedy_check_reference(omap, q, start, goal, costs):
    """Every tied greedy move from every greedily reachable cell lies on a
    shortest path (depth-first search over the tie graph, NumPy)."""
    h, w = omap.shape
    deltas = [(-1, 0), (1, 0), (0, -1), (0, 1), (-1, -1), (-1, 1), (1, -1), (1, 1)]
    seen, stack = {start}, [start]
    while stack:
        r, c = stack.pop()
        if (r, c) == goal:
            continue
        row = q[r * w + c]
        for a in np.flatnonzero(row == row.max()):
            dr, dc = deltas[a]
            rr, cc = r + dr, c + dc
            if not (0 <= rr < h and 0 <= cc < w) or omap[rr, cc]:
                return False
            if abs(costs[r, c] - (math.sqrt(2) if dr and dc else 1.0) - costs[rr, cc]) > 1e-6:
                return False
            if (rr, cc) not in seen:
                seen.add((rr, cc))
                stack.append((rr, cc))
    return True


def test_greedy_path_check_on_optimal_and_perturbed_tables():
    omap = parse_ascii_map(STATIC_20X20)
    env, params = jq.make("StaticGrid-20x20", reward_goal=0.0, reward_step=-1.0,
                          reward_diagonal_step=-math.sqrt(2), reward_collision=-5.0)
    model = planning.cell_model(env, params)
    costs = planning.cost_to_goal(env, params)
    lengths = planning.move_lengths(env)
    check = jax.jit(lambda q: planning.greedy_path_check(model, q, 1, costs, lengths, max_steps=100))
    # Q* from the exact costs (rounded so that equal values tie exactly): optimal
    target, fail = np.asarray(model.target), np.asarray(model.fail)
    q_opt = np.where(fail == 0, -(lengths[None, :].astype(np.float64) + costs[target]), -1000.0)
    q_opt = np.round(np.where(np.isfinite(q_opt), q_opt, -1000.0), 6).astype(np.float32)
    out = check(q_opt)
    assert bool(out.optimal) and float(out.length) == pytest.approx(11 * math.sqrt(2) + 14, rel=1e-6)
    rng_ = np.random.default_rng(0)
    ref_costs = costs.reshape(20, 20)
    outcomes = set()
    for trial in range(40):
        q = q_opt.copy()
        # raise random moves of random cells to the row maximum (new ties), sometimes above it
        for cell in rng_.choice(400, size=rng_.integers(1, 6), replace=False):
            a = rng_.integers(8)
            q[cell, a] = q[cell].max() + (0.0 if trial % 2 else 1.0)
        got = bool(check(q).optimal)
        assert got == _greedy_check_reference(omap, q, (0, 1), (18, 19), ref_costs), trial
        outcomes.add(got)
    assert outcomes == {True, False}
    # a greedy loop (0, 1) -> (1, 1) -> (0, 1): not optimal, and the path never arrives
    q = q_opt.copy()
    q[1, DOWN] = 100.0
    q[21, UP] = 100.0
    out = check(q)
    assert not bool(out.optimal) and float(out.length) == math.inf


def test_bad_input_of_the_seed002_tools():
    omap = parse_ascii_map(STATIC_20X20)
    with pytest.raises(ValueError, match="connectivity: must be 4 or 8, got 6"):
        planning.shortest_path(omap, (0, 1), (18, 19), 6)
    env, params = jq.make("TeleportGrid-10x10")
    with pytest.raises(ValueError, match="motion: cost_to_goal needs a static map, got 'teleport'"):
        planning.cost_to_goal(env, params)
    model = planning.cell_model(env, params)
    with pytest.raises(ValueError, match="model: greedy_path_check needs a static map"):
        planning.greedy_path_check(model, jnp.zeros((100, 4)), 0, np.zeros(100), np.ones(4), max_steps=10)


def test_the_epsilon_greedy_bound_holds_only_without_track_memory():
    assert planning.epsilon_greedy_bound_holds("off") and planning.epsilon_greedy_bound_holds(0)
    assert planning.epsilon_greedy_bound_holds(np.array(["off", "off"]))
    for memory in ("avoid_revisits", 1, np.array(["off", "avoid_revisits"]), np.array([0, 1], np.int32)):
        assert not planning.epsilon_greedy_bound_holds(memory), memory
