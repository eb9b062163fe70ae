"""The test phase of a sweep: the fast greedy DP equals the planner's, the method
is chosen right, bad input."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav import planning
from jaxqnav.greedy_success import greedy_success_method, greedy_success_of, greedy_success_probability


def _tables(n, cells, actions, seed):
    """Random tables with exact ties: some rows all zero (unvisited), some with
    two equal maxima."""
    rng = np.random.default_rng(seed)
    q = rng.normal(size=(n, cells, actions)).astype(np.float32)
    q[:, ::3] = 0.0
    q[:, 1::5, 1] = q[:, 1::5, 0] = 2.0
    return q


@pytest.mark.parametrize("name", ["TeleportGrid-10x10", "StaticGrid-20x20"])
def test_fast_greedy_dp_equals_the_planner(name):
    env, params = jq.make(name)
    model = planning.cell_model(env, params)
    start = int(params.start[0]) * env.spec.width + int(params.start[1])
    q = jnp.asarray(_tables(24, env.num_states, env.num_actions, 0))
    for horizon in (1, 7, 60, 400):
        fast = np.asarray(jax.jit(greedy_success_probability, static_argnums=2)(model, q, horizon, start))
        slow = np.asarray(jax.vmap(lambda qq: planning.success_probability_policy(
            model, planning.greedy_policy_matrix(qq), horizon)[start])(q))
        np.testing.assert_allclose(fast, slow, atol=1e-6)
    # a policy that walks straight to the goal: success 1 once T covers the path and no block can stop it
    if name == "StaticGrid-20x20":
        vi = planning.value_iteration(model, 1.0)
        length = len(planning.shortest_path(params.obstacle_map, (0, 1), (18, 19), 8).path) - 1
        ok = np.asarray(greedy_success_probability(model, vi.q[None], length, start))
        short = np.asarray(greedy_success_probability(model, vi.q[None], length - 1, start))
        assert ok[0] == pytest.approx(1.0) and short[0] == 0.0


def test_method_follows_the_cell_model():
    env, params = jq.make("TeleportGrid-10x10")
    assert greedy_success_method(env, params) == "exact"
    assert greedy_success_method(env, params, {"reward_step": [-0.01, -0.1]}) == "exact"
    assert greedy_success_method(env, params, {"move_probability": [0.5, 1.0]}) == "monte_carlo"
    assert greedy_success_method(*jq.make("TeleportGrid-10x10", observation="cell+neighbours")) == "monte_carlo"
    assert greedy_success_method(*jq.make("WanderGrid-10x10")) == "monte_carlo"
    assert greedy_success_method(*jq.make("PointRobot-Lidar")) == "monte_carlo"


def test_groups_by_horizon_and_swept_values():
    """Agents of different horizons in one block each get their own T."""
    env, params = jq.make("TeleportGrid-10x10")
    model = planning.cell_model(env, params)
    q = _tables(6, 100, 4, 1)
    max_steps = np.array([5, 40, 5, 300, 40, 300])
    a, b = greedy_success_of({"q": q, "q_mean": q[::-1]}, env, params, max_steps=max_steps,
                             swept={"reward_step": np.full(6, -0.02, np.float32)},
                             key_words=np.zeros((6, 2), np.uint32), method="exact")
    for i, t in enumerate(max_steps):
        for got, table in ((a[i], q[i]), (b[i], q[::-1][i])):
            expected = planning.success_probability_policy(model, planning.greedy_policy_matrix(jnp.asarray(table)),
                                                           int(t))[0]
            assert float(got) == pytest.approx(float(expected), abs=1e-6)
    with pytest.raises(ValueError, match="method: must be one of"):
        greedy_success_of({"q": q, "q_mean": q}, env, params, max_steps=max_steps, swept=None,
                          key_words=np.zeros((6, 2), np.uint32), method="dp")


def test_tabular_mdp_test_phase_exact_agrees_with_monte_carlo():
    """A tabular MDP (FrozenLake 4x4, slippery): the exact test phase (its start
    distribution, terminal holes) agrees with the Monte Carlo one (greedy
    episodes of jaxqnav.evaluate) within 4.5 binomial standard errors."""
    from jaxqnav.envs import frozen_lake

    env, params = frozen_lake()
    assert greedy_success_method(env, params) == "exact"
    model = planning.cell_model(env, params)
    vi = planning.value_iteration(model, 0.99)
    q = np.stack([np.asarray(vi.q), _tables(1, 16, 4, 3)[0]]).astype(np.float32)
    trials = 4000
    args = dict(max_steps=np.array([60, 60]), swept=None, key_words=np.array([[1, 2], [3, 4]], np.uint32))
    exact, _ = greedy_success_of({"q": q, "q_mean": q}, env, params, method="exact", **args)
    mc, _ = greedy_success_of({"q": q, "q_mean": q}, env, params, method="monte_carlo", num_trials=trials, **args)
    assert 0.5 < exact[0] < 0.95  # the optimal slippery policy reaches G often but not always
    for p, m in zip(exact, mc):
        assert abs(m - p) <= 4.5 * np.sqrt(max(p * (1 - p), 1e-4) / trials), (p, m)


def test_groups_compare_whole_rows_of_array_params():
    """Per-agent goals that share their first coordinate ((9, 9) and (9, 0)) and
    per-agent maps that differ only past their first cell are different
    groups: each agent is tested on its own params (by the planner)."""
    env, params = jq.make("TeleportGrid-10x10")
    goals = np.array([[9, 9], [9, 0], [9, 9], [9, 0]], np.int32)
    # each agent's table: Q* of its own goal (success near 1 there, not at the other goal)
    q = np.stack([np.asarray(planning.value_iteration(planning.cell_model(env, params.replace(
        goal=jnp.asarray(g))), 0.95).q) for g in goals])
    a, _ = greedy_success_of({"q": q, "q_mean": q}, env, params, max_steps=np.full(4, 60),
                             swept={"goal": goals}, key_words=np.zeros((4, 2), np.uint32), method="exact")
    for i in range(4):
        model = planning.cell_model(env, params.replace(goal=jnp.asarray(goals[i])))
        expected = planning.success_probability_policy(model, planning.greedy_policy_matrix(jnp.asarray(q[i])), 60)[0]
        assert float(a[i]) == pytest.approx(float(expected), abs=1e-6) and float(a[i]) > 0.9, i
    static, sparams = jq.make("StaticGrid-20x20")
    maps = np.repeat(np.asarray(sparams.obstacle_map)[None], 2, axis=0)
    maps[1, 0, 1:] = False  # the second map opens the top row
    vi = [planning.value_iteration(planning.cell_model(static, sparams.replace(obstacle_map=jnp.asarray(m))), 0.95).q
          for m in maps]
    tables = np.stack([np.asarray(v) for v in vi])
    a, _ = greedy_success_of({"q": tables, "q_mean": tables}, static, sparams, max_steps=np.full(2, 40),
                             swept={"obstacle_map": maps}, key_words=np.zeros((2, 2), np.uint32), method="exact")
    for i in range(2):
        model = planning.cell_model(static, sparams.replace(obstacle_map=jnp.asarray(maps[i])))
        expected = planning.success_probability_policy(model, planning.greedy_policy_matrix(jnp.asarray(tables[i])),
                                                       40)[1]
        assert float(a[i]) == pytest.approx(float(expected), abs=1e-6), i


@pytest.mark.parametrize("world", ["grid", "tabular"])
def test_an_agents_test_success_does_not_depend_on_the_call_size(world):
    """The same tables, evaluated in calls of 1, 2, 3 or 5 agents (the last call padded), give the same
    bits: an agent's result does not depend on the agents beside it (a batched product would round
    differently with the batch size on a tabular MDP)."""
    from jaxqnav.envs import frozen_lake

    env, params = jq.make("TeleportGrid-10x10") if world == "grid" else frozen_lake()
    model = planning.cell_model(env, params)
    q = np.asarray(planning.value_iteration(model, 0.95).q)[None] + 0.003 * _tables(5, env.num_states,
                                                                                     env.num_actions, 4)
    args = dict(max_steps=np.array([20, 20, 7, 20, 7]), swept=None, key_words=np.zeros((5, 2), np.uint32),
                method="exact")
    results = [greedy_success_of({"q": q, "q_mean": q[::-1]}, env, params, tile=tile, **args) for tile in (1, 2, 3, 5)]
    assert 0.0 < float(np.mean(results[0][0])) < 1.0 or world == "grid"
    for other in results[1:]:
        np.testing.assert_array_equal(other[0], results[0][0])
        np.testing.assert_array_equal(other[1], results[0][1])
    for bad in (0, 2.0, True):
        with pytest.raises(ValueError, match="tile: must be an integer >= 1"):
            greedy_success_of({"q": q, "q_mean": q}, env, params, tile=bad, **args)
