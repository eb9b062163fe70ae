"""evaluate(): exact checks on hand-made policies, batching, bad input."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy import stats

import jaxqnav as jq
from jaxqnav.envs import blocked_probability
from jaxqnav.evaluation import epsilon_greedy_policy, evaluate, rollout

UP, DOWN, LEFT, RIGHT = 0, 1, 2, 3


def _edge_path_q():
    """Greedy policy: right along row 0, then down column 9 (18 moves to (9, 9))."""
    q = np.zeros((100, 4), np.float32)
    q[0:9, RIGHT] = 1.0
    q[[r * 10 + 9 for r in range(9)], DOWN] = 1.0
    return jnp.asarray(q)


@pytest.mark.parametrize("horizon", [18, 25, 40])
def test_teleport_straight_path_matches_negative_binomial(teleport, horizon):
    """Each of the first 17 moves is blocked independently w.p. p; the move onto
    the goal never is. P(success within T) = P(Bin(T-1, 1-p) >= 17)."""
    env, params = teleport
    p = blocked_probability(10, 10, 20)
    exact = stats.binom.sf(16, horizon - 1, 1 - p)
    res = evaluate(env, params, _edge_path_q(), jax.random.key(0), 20_000, horizon)
    se = np.sqrt(exact * (1 - exact) / 20_000) + 1e-9
    assert abs(float(res.success) - exact) < 4 * se + 1e-6, (float(res.success), exact)
    if horizon == 40:
        # mean steps of successes: 1 + E[trials to 17 successes | within 39]
        k = np.arange(17, 40)
        pmf = stats.nbinom.pmf(k - 17, 17, 1 - p)
        mean = 1 + (k * pmf).sum() / pmf.sum()
        assert float(res.steps) == pytest.approx(mean, rel=0.01)
        # almost every trial succeeds, so collisions ~= steps - 18 moves
        assert float(res.collisions) == pytest.approx(mean - 18, rel=0.05)


def _shortest_path_q(env, params):
    """A table whose greedy policy follows a shortest path to the goal, from an
    independent Dijkstra (planning.shortest_path run from the goal: moves are
    symmetric): Q(s, a) = -(cost of a + distance from its target to the goal),
    -inf off the grid and into walls."""
    from jaxqnav.planning import shortest_path

    omap = np.asarray(params.obstacle_map, bool)
    h, w = omap.shape
    to_goal = shortest_path(omap, np.asarray(params.goal), np.asarray(params.start), 8).distance
    q = np.full((h * w, 8), -np.inf)
    for r in range(h):
        for c in range(w):
            for a, (dr, dc) in enumerate(env.action_deltas.tolist()):
                rr, cc = r + dr, c + dc
                if 0 <= rr < h and 0 <= cc < w and not omap[rr, cc]:
                    q[r * w + c, a] = -(np.hypot(dr, dc) + to_goal[rr, cc])
    return jnp.asarray(np.maximum(q, -1e6), jnp.float32)


def test_static_shortest_path_policy_is_deterministic(static20):
    """On the static map a shortest-path policy succeeds in every trial, in
    exactly the moves of the Dijkstra path (25: 11 diagonal + 14 straight),
    without a collision, whatever the key; its path is 29.56 long."""
    from jaxqnav.planning import shortest_path

    env, params = static20
    best = shortest_path(params.obstacle_map, params.start, params.goal, 8)
    moves = len(best.path) - 1
    assert moves == 25 and best.length == pytest.approx(11 * np.sqrt(2) + 14)
    q = _shortest_path_q(env, params)
    for k in range(3):
        res = evaluate(env, params, q, jax.random.key(k), 40, 100)
        assert (float(res.success), float(res.steps), float(res.collisions)) == (1.0, moves, 0.0), k
        path = rollout(env, params, q, jax.random.key(k), 40)
        cells = np.asarray(path.cells)[: int(path.length) + 1]
        rows, cols = np.divmod(cells, 20)
        assert int(path.length) == moves and bool(path.success)
        assert np.hypot(np.diff(rows), np.diff(cols)).sum() == pytest.approx(best.length, rel=1e-6)
    # 24 moves cannot reach the goal
    assert float(evaluate(env, params, q, jax.random.key(0), 20, moves - 1).success) == 0.0


@pytest.mark.slow
def test_vmap_over_goals_and_tables(teleport):
    env, params = teleport
    goals = jnp.array([[0, 1], [0, 9]])
    q = _edge_path_q()
    res = jax.vmap(lambda g: evaluate(env, params.replace(goal=g), q, jax.random.key(1), 500, 30))(goals)
    assert float(res.success[0]) == 1.0  # the goal next to the start is never blocked
    assert 0.5 < float(res.success[1]) <= 1.0
    res = jax.vmap(lambda qq: evaluate(env, params, qq, jax.random.key(1), 200, 30))(jnp.stack([q, q]))
    assert res.success.shape == (2,) and float(res.success[0]) == float(res.success[1])


def test_results_do_not_depend_on_batching(teleport):
    """64 trials in one batch equal the same trials run as two batches of 32
    (first_trial 0 and 32), with an exploring policy (the environment and the
    policy both draw random numbers)."""
    env, params = teleport
    q, policy = _edge_path_q(), epsilon_greedy_policy(0.2)
    key = jax.random.key(5)
    whole = evaluate(env, params, q, key, 64, 30, policy=policy)
    halves = [evaluate(env, params, q, key, 32, 30, policy=policy, first_trial=first) for first in (0, 32)]
    successes = [round(float(h.success) * 32) for h in halves]
    assert round(float(whole.success) * 64) == sum(successes)
    assert 0 < sum(successes) < 64  # not two constant results
    success_steps = sum(float(h.steps) * n for h, n in zip(halves, successes) if n)
    assert float(whole.steps) * sum(successes) == pytest.approx(success_steps, rel=1e-6)
    assert float(whole.collisions) * 64 == pytest.approx(sum(float(h.collisions) * 32 for h in halves), rel=1e-6)
    # and the second half is not a copy of the first
    assert (float(halves[0].success), float(halves[0].collisions)) != (float(halves[1].success),
                                                                       float(halves[1].collisions))


def test_evaluate_and_rollout_do_not_recompile(teleport, monkeypatch):
    """Other epsilons, keys, horizons and first trials reuse one program."""
    import chex
    from jaxqnav import evaluation

    env, params = teleport
    chex.clear_trace_counter()
    monkeypatch.setattr(evaluation, "_evaluate_impl", chex.assert_max_traces(evaluation._evaluate_impl, n=1))
    monkeypatch.setattr(evaluation, "_rollout_impl", chex.assert_max_traces(evaluation._rollout_impl, n=1))
    evaluation._compiled.cache_clear()
    evaluation._compiled_rollout.cache_clear()
    q = _edge_path_q()
    rates = [float(evaluate(env, params, q, jax.random.key(i), 400, 25 + i, policy=epsilon_greedy_policy(eps),
                            first_trial=7 * i).success) for i, eps in enumerate((0.0, 0.5, 1.0))]
    assert rates[0] > rates[1] > rates[2]  # epsilon reached the program: more exploring, fewer successes
    for i, eps in enumerate((0.0, 0.3)):
        rollout(env, params, q, jax.random.key(i), 30, policy=epsilon_greedy_policy(eps))
    evaluation._compiled.cache_clear()
    evaluation._compiled_rollout.cache_clear()


def test_epsilon_greedy_policy_bad_epsilon():
    for bad in (-0.1, 1.5, float("nan")):
        with pytest.raises(ValueError, match="epsilon: must be in"):
            epsilon_greedy_policy(bad)


def test_bad_input(teleport):
    env, params = teleport
    q = _edge_path_q()
    with pytest.raises(ValueError, match=r"q: shape \(100, 8\) does not match"):
        evaluate(env, params, jnp.zeros((100, 8)), jax.random.key(0), 10, 10)
    with pytest.raises(ValueError, match="num_trials: must be an integer >= 1"):
        evaluate(env, params, q, jax.random.key(0), 0, 10)
    with pytest.raises(ValueError, match="max_steps: must be an integer >= 1"):
        evaluate(env, params, q, jax.random.key(0), 10, 0)


def test_rollout_records_the_path_and_matches_evaluate(teleport):
    from jaxqnav.evaluation import rollout

    env, params = teleport
    q = _edge_path_q()
    root = jax.random.key(3)
    path = rollout(env, params, q, jax.random.fold_in(root, 0), 40)
    cells = np.asarray(path.cells)
    length = int(path.length)
    assert cells.shape == (41,) and np.asarray(path.obstacles).shape == (41, 20)
    assert cells[0] == 0 and bool(path.success) and cells[length] == 99
    # the path follows the top row then the right column
    visited = [int(c) for c in dict.fromkeys(cells[: length + 1].tolist())]
    assert visited == list(range(10)) + [r * 10 + 9 for r in range(1, 10)]
    # the robot is never on an obstacle
    for t in range(length + 1):
        assert cells[t] not in np.asarray(path.obstacles)[t]
    assert int(np.sum(np.asarray(path.collisions))) == length - 18
    # the same episode as trial 0 of evaluate
    res = evaluate(env, params, q, root, 1, 40)
    assert float(res.steps) == length


def test_rollout_bad_input(teleport):
    from jaxqnav.evaluation import rollout

    for env_id in ("PointRobot-Lidar", "StreetGraph-Irregular"):
        env, params = jq.make(env_id)
        with pytest.raises(TypeError, match=r"env: rollout records grid-world paths .* does not declare them"):
            rollout(env, params, jnp.zeros((env.num_states, env.num_actions)), jax.random.key(0), 5)
    env, params = teleport
    with pytest.raises(ValueError, match="max_steps"):
        rollout(env, params, _edge_path_q(), jax.random.key(0), 0)
    with pytest.raises(ValueError, match="q: shape"):
        rollout(env, params, jnp.zeros((5, 4)), jax.random.key(0), 10)
