"""Any tabular MDP: FrozenLake against an independent solver, sampling, batches, bad input."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav import planning
from jaxqnav.envs import tabular_mdp

# Gymnasium's FrozenLake-v1 (gymnasium/envs/toy_text/frozen_lake.py, Farama-Foundation/Gymnasium):
# actions LEFT 0, DOWN 1, RIGHT 2, UP 3; with is_slippery the agent moves in each of the directions
# (a - 1) % 4, a, (a + 1) % 4 with probability 1/3, clipped at the border ("inc"); reward 1.0 on
# entering G; entering G or H terminates; G and H are absorbing (a self-loop, probability 1,
# reward 0); the start distribution is uniform over the S cells.
FROZEN_LAKE_4X4 = ["SFFF", "FHFH", "FFFH", "HFFG"]
LEFT, DOWN, RIGHT, UP = 0, 1, 2, 3


def frozen_lake_p(desc):
    """gymnasium's ``P[s][a] = [(prob, next_state, reward, terminated), ...]``, written out as there."""
    nrow, ncol = len(desc), len(desc[0])

    def inc(row, col, a):
        if a == LEFT:
            col = max(col - 1, 0)
        elif a == DOWN:
            row = min(row + 1, nrow - 1)
        elif a == RIGHT:
            col = min(col + 1, ncol - 1)
        elif a == UP:
            row = max(row - 1, 0)
        return row, col

    table = {}
    for row in range(nrow):
        for col in range(ncol):
            s = row * ncol + col
            table[s] = {}
            for a in range(4):
                if desc[row][col] in "GH":
                    table[s][a] = [(1.0, s, 0.0, True)]
                    continue
                entries = []
                for b in [(a - 1) % 4, a, (a + 1) % 4]:
                    r, c = inc(row, col, b)
                    entries.append((1.0 / 3.0, r * ncol + c, float(desc[r][c] == "G"), desc[r][c] in "GH"))
                table[s][a] = entries
    return table


def as_arrays(table, desc):
    n = len(table)
    transitions, rewards = np.zeros((n, 4, n)), np.zeros((n, 4, n))
    for s, by_action in table.items():
        for a, entries in by_action.items():
            for p, t, r, _ in entries:
                transitions[s, a, t] += p
                rewards[s, a, t] = r
    flat = "".join(desc)
    start = np.array([ch == "S" for ch in flat], float)
    return transitions, rewards, start / start.sum(), np.array([ch in "GH" for ch in flat]), \
        np.array([ch == "G" for ch in flat])


def policy_iteration_reference(table, gamma):
    """Howard's policy iteration on the gymnasium-style table, with exact linear solves (float64):
    an algorithm independent of value iteration. Terminated transitions do not bootstrap."""
    n = len(table)
    policy = np.zeros(n, int)
    while True:
        a_mat, b = np.eye(n), np.zeros(n)
        for s in range(n):
            for p, t, r, done in table[s][policy[s]]:
                b[s] += p * r
                if not done:
                    a_mat[s, t] -= gamma * p
        v = np.linalg.solve(a_mat, b)
        q = np.array([[sum(p * (r + (0.0 if done else gamma * v[t])) for p, t, r, done in table[s][a])
                       for a in range(4)] for s in range(n)])
        better = q.max(axis=1) > q[np.arange(n), policy] + 1e-12
        if not better.any():
            return v, q
        policy = np.where(better, q.argmax(axis=1), policy)


@pytest.fixture(scope="module")
def frozen_lake():
    table = frozen_lake_p(FROZEN_LAKE_4X4)
    return table, tabular_mdp(*as_arrays(table, FROZEN_LAKE_4X4), action_names=("left", "down", "right", "up"))


def test_library_frozen_lake_equals_the_published_rule(frozen_lake):
    from jaxqnav.envs.tabular import frozen_lake as library_frozen_lake

    _, (_, params) = frozen_lake
    env, mine = library_frozen_lake()
    for field in ("transitions", "rewards", "start", "terminal", "goal"):
        np.testing.assert_allclose(np.asarray(getattr(mine, field), float), np.asarray(getattr(params, field), float),
                                   atol=1e-7, err_msg=field)
    _, plain = library_frozen_lake(slippery=False)
    assert float(plain.transitions[0, RIGHT, 1]) == 1.0 and env.name == "FrozenLake"


@pytest.mark.parametrize("gamma", [0.9, 0.99])
def test_frozen_lake_value_iteration_matches_policy_iteration(frozen_lake, gamma):
    table, (env, params) = frozen_lake
    v_ref, q_ref = policy_iteration_reference(table, gamma)
    vi = planning.value_iteration(planning.cell_model(env, params), gamma, tol=1e-7)
    np.testing.assert_allclose(np.asarray(vi.v), v_ref, atol=2e-5)
    np.testing.assert_allclose(np.asarray(vi.q), q_ref, atol=2e-5)
    if gamma == 0.99:  # the well-known value of FrozenLake's start state
        assert abs(v_ref[0] - 0.542) < 1e-3


def test_policy_evaluation_matches_linear_solve(frozen_lake):
    table, (env, params) = frozen_lake
    model = planning.exact_model(env, params)
    policy = np.full((16, 4), 0.25)
    policy[:, LEFT] = 0.4
    policy[:, UP] = 0.1
    gamma = 0.95
    transitions, rewards, *_ = as_arrays(table, FROZEN_LAKE_4X4)
    terminal = np.array([ch in "GH" for ch in "".join(FROZEN_LAKE_4X4)])
    p_pi = np.einsum("sa,sat->st", policy, transitions) * ~terminal[None, :]
    r_pi = np.einsum("sa,sat,sat->s", policy, transitions, rewards)
    v_ref = np.linalg.solve(np.eye(16) - gamma * p_pi, r_pi)
    v_ref[terminal] = 0.0
    out = planning.policy_evaluation(model, jnp.asarray(policy, jnp.float32), gamma, tol=1e-8)
    np.testing.assert_allclose(np.asarray(out.v), v_ref, atol=1e-5)


def test_finite_horizon_success_counts_the_goal_not_the_holes(frozen_lake):
    _, (env, params) = frozen_lake
    model = planning.cell_model(env, params)
    # brute force over horizons 1..3 by dynamic programming written out in NumPy
    transitions, _, _, terminal, goal = as_arrays(frozen_lake_p(FROZEN_LAKE_4X4), FROZEN_LAKE_4X4)
    got = np.asarray(planning.success_probability_optimal(model, np.arange(1, 7)))
    p = goal.astype(float)
    for t in range(1, 7):
        p = np.where(goal, 1.0, np.where(terminal, 0.0, (transitions @ p).max(axis=1)))
        np.testing.assert_allclose(got[t - 1], p, atol=1e-6)
    # the uniform random policy never beats the optimum; a hole is 0 at any horizon
    rand = np.asarray(planning.success_probability_policy(model, planning.random_walk_policy(model), 50))
    best = np.asarray(planning.success_probability_optimal(model, 50))
    assert (rand <= best + 1e-6).all() and rand[5] == 0.0 and best[5] == 0.0


def test_sampling_follows_the_transition_row():
    p = np.zeros((3, 1, 3))
    p[0, 0] = [0.2, 0.0, 0.8]
    p[1:, 0, 1] = 1.0
    env, params = tabular_mdp(p, np.zeros((3, 1)), [1.0, 0.0, 0.0], [False, False, True])
    keys = jax.random.split(jax.random.key(3), 20000)
    state = env.reset(keys[0], params)[1]
    nxt = jax.jit(jax.vmap(lambda k: env.step(k, state, 0, params)[0]))(keys)
    counts = np.bincount(np.asarray(nxt), minlength=3) / len(keys)
    assert counts[1] == 0.0  # probability 0 is never drawn
    assert abs(counts[2] - 0.8) < 4 * np.sqrt(0.16 / len(keys))


def test_rewards_per_transition_and_terminal_flags():
    p = np.zeros((2, 2, 2))
    p[0, 0] = [0.0, 1.0]
    p[0, 1] = [1.0, 0.0]
    p[1, :, 1] = 1.0
    r = np.zeros((2, 2, 2))
    r[0, 0, 1] = 5.0
    r[0, 1, 0] = -1.0
    env, params = tabular_mdp(p, r, [1.0, 0.0], [False, True])
    _, state = env.reset(jax.random.key(0), params)
    obs, _, reward, terminated, truncated, info = env.step(jax.random.key(1), state, 0, params)
    got = (int(obs), float(reward), bool(terminated), bool(truncated), bool(info.success))
    assert got == (1, 5.0, True, False, True)
    obs, _, reward, terminated, _, info = env.step(jax.random.key(1), state, 1, params)
    assert (int(obs), float(reward), bool(terminated), bool(info.success)) == (0, -1.0, False, False)


@pytest.mark.slow
def test_sweep_and_evaluate_learn_the_frozen_lake(frozen_lake):
    _, (env, params) = frozen_lake
    model = planning.cell_model(env, params)
    hp = jq.HParams(alpha=0.2, gamma=0.99, epsilon=0.2, max_steps=100)
    ds = jq.sweep(env, params, {"alpha": [0.2]}, num_seeds=2, num_episodes=800, hp=hp, keep_q=True)
    assert ds.attrs["env"] == "TabularMDP" and list(ds["action"].values) == ["left", "down", "right", "up"]
    q = ds["q"].sel(alpha=0.2, seed=0).values
    learned = float(planning.success_probability_policy(model, planning.greedy_policy_matrix(q), 100)[0])
    best = float(planning.success_probability_optimal(model, 100)[0])
    assert 0.3 < learned <= best + 1e-6
    res = jq.evaluate(env, params, q, jax.random.key(1), num_trials=2000, max_steps=100)
    assert abs(float(res.success) - learned) < 4 * np.sqrt(learned * (1 - learned) / 2000) + 1e-3
    alone = jq.train(env, params, hp, jq.seed_key(jax.random.key(0), 0), num_episodes=800)  # the same run alone
    np.testing.assert_array_equal(np.asarray(alone.q), q)


def test_terminal_states_do_not_bootstrap():
    # state 1 is terminal, but its (never used) row leads back to 0 with reward 10: no planner may count it
    p = np.zeros((2, 1, 2))
    p[0, 0, 1] = 1.0
    p[1, 0, 0] = 1.0
    r = np.zeros((2, 1, 2))
    r[0, 0, 1] = 1.0
    r[1, 0, 0] = 10.0
    env, params = tabular_mdp(p, r, [1.0, 0.0], [False, True], goal=[False, False])
    model = planning.cell_model(env, params)
    np.testing.assert_allclose(np.asarray(planning.value_iteration(model, 0.9).v), [1.0, 0.0])
    np.testing.assert_allclose(np.asarray(planning.policy_evaluation(model, jnp.ones((2, 1)), 0.9).v), [1.0, 0.0])
    np.testing.assert_allclose(np.asarray(planning.q_from_v(model, jnp.array([0.0, 5.0]), 0.9)), [[1.0], [10.0]])
    # terminal but not a goal: reaching it is not success, at any horizon
    assert float(planning.success_probability_optimal(model, 5)[0]) == 0.0
    assert float(planning.expected_steps_policy(model, jnp.ones((2, 1)), 5)[0]) == 1.0


def test_a_batch_of_mdps_is_one_vmap():
    # chain MDPs that differ only in their slip probability: s0 -a0-> s1 (terminal, reward 1) w.p. 1 - slip
    slips = np.array([0.0, 0.5, 0.9])
    p = np.zeros((3, 2, 1, 2))
    p[:, 0, 0, 1] = 1.0 - slips
    p[:, 0, 0, 0] = slips
    p[:, 1, 0, 1] = 1.0
    r = np.zeros((3, 2, 1, 2))
    r[:, 0, 0, 1] = 1.0
    env, params = tabular_mdp(p, r, np.tile([1.0, 0.0], (3, 1)), np.tile([False, True], (3, 1)))
    gamma = 0.9
    v = jax.vmap(lambda prm: planning.value_iteration(planning.cell_model(env, prm), gamma, tol=1e-8).v[0])(params)
    # V = (1 - slip) + slip * gamma * V  =>  V = (1 - slip) / (1 - gamma * slip)
    np.testing.assert_allclose(np.asarray(v), (1 - slips) / (1 - gamma * slips), atol=1e-5)


@pytest.mark.parametrize("change, message", [
    (dict(transitions=np.full((2, 1, 2), 0.4)), "the row of state 0, action 0 sums to 0.8, not 1"),
    (dict(transitions=np.array([[[1.2, -0.2]], [[0.0, 1.0]]])), "negative probability -0.2 at state 0, action 0"),
    (dict(transitions=np.ones((2, 1, 3))), "transitions: expected shape"),
    (dict(rewards=np.zeros((3, 1))), "rewards: expected shape"),
    (dict(start=[0.5, 0.0]), "start: the distribution sums to 0.5"),
    (dict(start=[1.0]), "start: expected a distribution over the 2 states"),
    (dict(terminal=[False, True, False]), "terminal: expected a mask over the 2 states"),
    (dict(terminal=[True, False]), "start: probability 1 on terminal state 0"),
    (dict(goal=[0, 2]), "goal: entries must be booleans"),
    (dict(rewards=np.array([[np.nan], [0.0]])), "rewards: non-finite value at state 0, action 0"),
])
def test_bad_mdps_name_the_field(change, message):
    base = dict(transitions=np.array([[[0.0, 1.0]], [[0.0, 1.0]]]), rewards=np.zeros((2, 1)), start=[1.0, 0.0],
                terminal=[False, True], goal=None)
    base.update(change)
    with pytest.raises(ValueError, match=message.replace("(", r"\(").replace(")", r"\)")):
        tabular_mdp(**base)


def test_a_hole_that_leads_to_the_goal_counts_zero():
    # s0 -a0-> hole (s1) surely; s0 -a1-> goal (s2) w.p. 1/2, else stays in s0. The hole is terminal and
    # not a goal, but its (never used) row leads to the goal: reaching the hole must still count 0.
    p = np.zeros((3, 2, 3))
    p[0, 0, 1] = 1.0
    p[0, 1, [0, 2]] = 0.5
    p[1, :, 2] = 1.0
    p[2, :, 2] = 1.0
    env, params = tabular_mdp(p, np.zeros((3, 2)), [1.0, 0.0, 0.0], [False, True, True],
                              goal=[False, False, True])
    model = planning.cell_model(env, params)
    # by hand: the best is a1 forever, P*_T(s0) = 1 - 2^-T; the hole 0 and the goal 1 at every T
    got = np.asarray(planning.success_probability_optimal(model, np.array([1, 2, 3])))
    np.testing.assert_allclose(got, [[0.5, 0.0, 1.0], [0.75, 0.0, 1.0], [0.875, 0.0, 1.0]], atol=1e-6)
    # the policy that always takes a0 walks into the hole: 0 from s0
    always_a0 = jnp.array([[1.0, 0.0]] * 3)
    np.testing.assert_allclose(np.asarray(planning.success_probability_policy(model, always_a0, 3)),
                               [0.0, 0.0, 1.0], atol=1e-6)
    # epsilon = 1/2: P_{k+1}(s0) = 1/2 max(0, R) + 1/2 mean(0, R) with R = 1/2 + P_k(s0) / 2,
    # so 3/8 + 3/8 P_k(s0): 0.375, 0.515625, 0.568359375
    eps = np.asarray(planning.success_probability_best_epsilon(model, 0.5, np.array([1, 2, 3])))
    np.testing.assert_allclose(eps[:, 0], [0.375, 0.515625, 0.568359375], atol=1e-6)
    np.testing.assert_allclose(eps[:, 1], 0.0)
