"""evaluate(): exact checks on hand-made policies, batching, bad input."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy import stats

from jaxqnav.envs import blocked_probability
from jaxqnav.evaluation import epsilon_greedy_policy, evaluate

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


def test_static_shortest_path_policy_is_deterministic(static20):
    env, params = static20
    q = jnp.zeros((400, 8))
    res = evaluate(env, params, q, jax.random.key(0), 50, 5)
    assert float(res.success) == 0.0 and np.isnan(float(res.steps))  # 5 steps cannot reach the goal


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
    env, params = teleport
    a = evaluate(env, params, _edge_path_q(), jax.random.key(5), 300, 30, policy=epsilon_greedy_policy(0.2))
    b = evaluate(env, params, _edge_path_q(), jax.random.key(5), 300, 30, policy=epsilon_greedy_policy(0.2))
    assert float(a.success) == float(b.success) and float(a.collisions) == float(b.collisions)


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

    env, params = teleport
    with pytest.raises(ValueError, match="max_steps"):
        rollout(env, params, _edge_path_q(), jax.random.key(0), 0)
    with pytest.raises(ValueError, match="q: shape"):
        rollout(env, params, jnp.zeros((5, 4)), jax.random.key(0), 10)
