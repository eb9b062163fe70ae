"""Seed 004's online value-iteration robot: hand-traced values and learning
end, the frozen-route failure of Test 4 and its cures (Tests 5 and 6),
convergence to BFS shortest paths, the +-1 reward's positive cycles, the
heading error."""

from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import jaxqnav as jq
from jaxqnav.envs.street_graph import StreetGraph, StreetGraphSpec, graph_from_edges, random_street_graph
from jaxqnav.learning.value_iteration_agent import run_value_iteration_agent

STEP = dict(reward_nearer=-1.0, reward_farther=-1.0, reward_equal=-1.0)  # -1 per street


def _graph(xy, edges, max_degree, start, goal, **params):
    g = graph_from_edges(xy, edges, max_degree=max_degree)
    env = StreetGraph(StreetGraphSpec(num_nodes=len(xy), max_degree=max_degree, view="node"))
    return env.make_params(xy=g[0], neighbours=g[1], mask=g[2], start=start, goal=goal, **params)


def _bfs(nb, mask, goal):
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        u = queue.popleft()
        for w, m in zip(nb[u], mask[u]):
            if m and int(w) not in dist:
                dist[int(w)] = dist[u] + 1
                queue.append(int(w))
    return np.array([dist.get(i, -1) for i in range(len(nb))])


def _run(params, episodes, max_steps=50, **kw):
    fn = jax.jit(run_value_iteration_agent, static_argnums=(2, 3), static_argnames=())
    return fn(jax.random.key(0), params, episodes, max_steps, **kw)


def test_learning_end_by_hand_on_a_line():
    """Line 0 - 1 - 2, goal 2, -1 per street, gamma 1. Episode 1: V(0) 0 -> -1,
    V(1) 0 -> -1. Episode 2: V(0) -1 -> -2; at 1 the backup gives -1 again:
    node 1 is learned. Episode 3: V(0) stays -2: learned."""
    params = _graph([(0.0, 0.0), (1.0, 0.0), (2.0, 0.0)], [(0, 1), (1, 2)], 2, 0, 2, **STEP)
    for episodes, v, learned in ((1, [-1, -1, 0], [0, 0, 0]), (2, [-2, -1, 0], [0, 1, 0]),
                                 (3, [-2, -1, 0], [1, 1, 0])):
        out = _run(params, episodes, learning_end=True)
        assert np.array_equal(np.asarray(out.v), v) and np.array_equal(np.asarray(out.learned), learned)
        assert np.asarray(out.steps).tolist() == [2] * episodes and np.asarray(out.success).all()
    out = _run(params, 3, learning_end=False)
    assert not np.asarray(out.learned).any()


def _star_with_moving_goal(learning_end, reinit):
    """Start 0 in the middle, leaves 1 (east) and 2 (west); goal 1 for 5
    episodes, then 2; -1 per street and +1 into the goal (no ties at 0)."""
    params = _graph([(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0)], [(0, 1), (0, 2)], 2, 0, 1,
                    next_goals=[2], goal_period=5, reward_goal=1.0, **STEP)
    return _run(params, 10, max_steps=40, learning_end=learning_end, reinit_on_goal_move=reinit)


def test_learning_end_freezes_the_old_route_test4():
    """By hand: at node 0 the street into goal 1 is worth -1 + 1 = 0, the
    same as V(0) = 0, so node 0 is learned on its first visit, frozen toward
    1. When the goal moves to 2 the frozen node keeps sending the robot to 1,
    a leaf whose only street leads back: V(1) becomes -1, then repeats and 1
    is frozen too, and the robot shuttles 0 - 1 until the episode is cut, in
    every episode after the move (the paper's Test 4: "affected critically
    ... it takes the same road every time")."""
    out = _star_with_moving_goal(learning_end=True, reinit=False)
    steps, success = np.asarray(out.steps), np.asarray(out.success)
    assert steps[:5].tolist() == [1] * 5 and success[:5].all()
    assert (steps[5:] == 40).all() and not success[5:].any()
    assert np.asarray(out.learned).tolist() == [True, True, False]
    # without learning end (Test 5) and with re-initialisation (Test 6) the new goal is found at once
    for learning_end, reinit in ((False, False), (True, True)):
        out = _star_with_moving_goal(learning_end, reinit)
        assert np.asarray(out.steps).tolist() == [1] * 10, (learning_end, reinit)


def test_converges_to_bfs_shortest_path():
    xy, nb, mask = random_street_graph(11, 3, 4)
    env = StreetGraph(StreetGraphSpec(num_nodes=12, max_degree=8, view="node"))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=11, **STEP)
    out = _run(params, 30, max_steps=200)
    hops = _bfs(nb, mask, 11)
    assert np.asarray(out.success).all()
    assert int(out.steps[-1]) == hops[0] and int(out.steps[0]) >= hops[0]
    # LRTA*'s values never overestimate the distance, and are exact at the start
    assert (-np.asarray(out.v) <= hops).all() and -float(out.v[0]) == hops[0]
    # moving goal with re-initialisation: each segment starts from scratch
    moving = params.replace(next_goals=jnp.array([5], jnp.int32), goal_period=jnp.int32(15))
    out = _run(moving, 30, max_steps=200, reinit_on_goal_move=True)
    assert np.asarray(out.success).all() and int(out.steps[-1]) == _bfs(nb, mask, 5)[0]


def test_plus_minus_one_reward_has_a_positive_cycle():
    """Seed 004's +1 nearer / -1 farther reward: A -> B -> C are two approaches
    to the goal G and C -> A one retreat, a cycle of return +1. With gamma 1
    the robot's values grow every lap and it stops going to the goal; with -1
    per street it always arrives."""
    xy = [(0.0, 0.0), (1.0, 1.0), (2.0, 0.0), (10.0, 0.0)]  # A, B, C, G
    edges = [(0, 1), (1, 2), (2, 0), (2, 3)]
    pm1 = _graph(xy, edges, 3, 0, 3)
    out = _run(pm1, 20, max_steps=60)
    assert not np.asarray(out.success)[-5:].any() and float(out.v[0]) > 20
    step = _graph(xy, edges, 3, 0, 3, **STEP)
    out = _run(step, 20, max_steps=60)
    assert np.asarray(out.success).all() and np.asarray(out.steps)[-1] == 2


def test_heading_error_turns_the_robot_onto_a_neighbouring_street():
    """From the origin, streets at 0 (node 1) and 45 degrees (node 2, the goal,
    +5 bonus so the robot chooses it). Facing 45 plus an error uniform in
    [-30, 30), it takes the 0-degree street when it faces below 22.5:
    probability 7.5 / 60 = 0.125."""
    xy = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 1.0), (0.0, -1.0)]
    edges = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)]
    params = _graph(xy, edges, 4, 0, 2, reward_goal=5.0, heading_error=30.0)
    fn = jax.jit(jax.vmap(lambda k: run_value_iteration_agent(k, params, 1, 20).steps[0]))
    n = 4000
    steps = np.asarray(fn(jax.vmap(lambda i: jax.random.fold_in(jax.random.key(3), i))(jnp.arange(n))))
    p = 0.125
    assert abs((steps > 1).mean() - p) < 4 * np.sqrt(p * (1 - p) / n)
    exact = params.replace(heading_error=jnp.float32(0.0))
    assert (np.asarray(jax.vmap(lambda k: run_value_iteration_agent(k, exact, 1, 20).steps[0])(
        jax.vmap(lambda i: jax.random.fold_in(jax.random.key(3), i))(jnp.arange(50)))) == 1).all()


def test_registered_map_runs_under_vmap():
    _, params = jq.make("StreetGraph-Irregular", **STEP)
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(5), s))(jnp.arange(4))
    out = jax.jit(jax.vmap(lambda k: run_value_iteration_agent(k, params, 5, 300)))(keys)
    assert out.steps.shape == (4, 5) and np.asarray(out.success).all()
    hops = _bfs(np.asarray(params.neighbours), np.asarray(params.mask), 49)[0]
    assert (np.asarray(out.steps) >= hops).all()


@pytest.mark.parametrize("kwargs, message", [
    (dict(gamma=1.5), r"gamma: 1.5 is outside the allowed range \[0, 1\]"),
    (dict(num_episodes=0), "num_episodes: must be an integer >= 1"),
    (dict(max_steps=0), "max_steps: must be an integer >= 1"),
])
def test_bad_input(kwargs, message):
    _, params = jq.make("StreetGraph-Irregular")
    args = dict(num_episodes=2, max_steps=10)
    args.update(kwargs)
    with pytest.raises(ValueError, match=message):
        run_value_iteration_agent(jax.random.key(0), params, **args)
