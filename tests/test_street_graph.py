"""StreetGraph (seed 004): generator, heading choice and heading error,
rewards, 8-state view, planners vs a NumPy BFS, training, bad inputs."""

from collections import deque

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

import jaxqnav as jq
from jaxqnav.envs.street_graph import (
    StreetGraph,
    StreetGraphSpec,
    goal_of_episode,
    graph_from_edges,
    random_street_graph,
    street_directions,
    street_rewards,
    validate_graph,
)
from jaxqnav.planning import graph_bfs_hops, graph_dijkstra, graph_value_iteration

# A hand-built intersection: centre 0 at the origin with streets to the east
# (1), north-east (2), north-west (3) and south (4); the leaves link back
# through a ring 1-2-3-4 far out so that the graph is connected.
STAR_XY = [(0.0, 0.0), (1.0, 0.0), (1.0, 1.0), (-1.0, 1.0), (0.0, -1.0)]
STAR_EDGES = [(0, 1), (0, 2), (0, 3), (0, 4), (1, 2), (2, 3), (3, 4), (4, 1)]


def star_env(goal=2, view="heading", **overrides):
    xy, nb, mask = graph_from_edges(STAR_XY, STAR_EDGES, max_degree=4)
    env = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=4, view=view))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=goal, **overrides)
    return env, params


def line_graph(n):
    """Nodes 0..n-1 on the x axis, i -- i+1."""
    xy = [(float(i), 0.0) for i in range(n)]
    return graph_from_edges(xy, [(i, i + 1) for i in range(n - 1)], max_degree=2)


def bfs_reference(nb, mask, goal):
    """Plain BFS over an adjacency dict, independent of the library's."""
    adj = {i: [int(j) for j, m in zip(nb[i], mask[i]) if m] for i in range(len(nb))}
    dist = {goal: 0}
    queue = deque([goal])
    while queue:
        u = queue.popleft()
        for w in adj[u]:
            if w not in dist:
                dist[w] = dist[u] + 1
                queue.append(w)
    return np.array([dist.get(i, -1) for i in range(len(nb))])


# ------------------------------------------------------------------ generator
@settings(max_examples=25, deadline=None)
@given(seed=st.integers(0, 2**31 - 1), rows=st.integers(2, 6), cols=st.integers(2, 6),
       removal=st.floats(0.0, 1.0))
def test_generator_connected_symmetric_in_range(seed, rows, cols, removal):
    xy, nb, mask = random_street_graph(seed, rows, cols, removal=removal)
    n = rows * cols
    assert xy.shape == (n, 2) and nb.shape == (n, 8) and mask.shape == (n, 8)
    assert (mask.sum(1) >= 1).all()
    for i in range(n):
        for j in nb[i][mask[i]]:
            assert j != i and i in nb[j][mask[j]]  # two-way streets
    assert (bfs_reference(nb, mask, 0) >= 0).all()  # connected
    # padding slots point at the node itself
    assert (nb[~mask] == np.repeat(np.arange(n)[:, None], 8, 1)[~mask]).all()


def test_generator_deterministic_and_irregular():
    a = random_street_graph(4)
    b = random_street_graph(4)
    c = random_street_graph(5)
    assert all(np.array_equal(x, y) for x, y in zip(a, b))
    assert not np.array_equal(a[0], c[0])
    degrees = a[2].sum(1)
    assert len(np.unique(degrees)) >= 3  # irregular intersections
    key_graph = random_street_graph(jax.random.key(1), 3, 3)
    assert all(np.array_equal(x, y) for x, y in zip(key_graph, random_street_graph(jax.random.key(1), 3, 3)))


def test_registered_map():
    env, params = jq.make("StreetGraph-Irregular")
    assert "StreetGraph-Irregular-v0" in jq.registered()
    assert env.num_states == 8 and env.num_actions == 36
    assert env.action_names[0] == "heading_0" and env.action_names[-1] == "heading_350"
    assert int(params.start) == 0 and int(params.goal) == 49
    env_node, _ = jq.make("StreetGraph-Irregular", view="node")
    assert env_node.num_states == 50


# ---------------------------------------------------------- heading -> street
@pytest.mark.parametrize("heading_deg, expected_node", [
    (0, 1), (10, 1), (20, 1), (30, 2), (40, 2), (100, 3), (130, 3), (180, 3), (260, 4), (270, 4), (310, 4),
    (320, 1), (350, 1),
    # 90: the streets at 45 and 135 degrees tie; the lower slot wins (slots are
    # ordered by direction, so the one at 45)
    (90, 2),
])
def test_heading_picks_closest_street(heading_deg, expected_node):
    env, params = star_env()
    slot = env.choose_street(params, jnp.int32(0), jnp.int32(heading_deg // 10))
    assert int(params.neighbours[0, slot]) == expected_node
    slot_jit = jax.jit(env.choose_street)(params, jnp.int32(0), jnp.int32(heading_deg // 10))
    assert int(slot_jit) == int(slot)


@pytest.mark.slow
def test_heading_error_uniform_by_hand():
    """Heading 20 degrees with an error uniform in [-10, 10): the robot faces
    [10, 30) and takes the east street (0 deg) below 22.5, the north-east one
    (45 deg) above: P(east) = 12.5 / 20 = 0.625. Without the error the key
    does not matter."""
    env, params = star_env(goal=3, heading_error=10.0)
    _, state = env.reset(jax.random.key(0), params)
    step = jax.jit(jax.vmap(lambda k: env.step(k, state, jnp.int32(2), params)[1].node))
    n = 20_000
    nodes = np.asarray(step(jax.vmap(lambda i: jax.random.fold_in(jax.random.key(8), i))(jnp.arange(n))))
    assert set(nodes.tolist()) == {1, 2}
    p = 0.625
    assert abs((nodes == 1).mean() - p) < 4 * np.sqrt(p * (1 - p) / n)
    env0, params0 = star_env(goal=3)
    nodes0 = jax.vmap(lambda i: env0.step(jax.random.fold_in(jax.random.key(8), i), state, jnp.int32(2),
                                          params0)[1].node)(jnp.arange(100))
    assert set(np.asarray(nodes0).tolist()) == {1}


def test_single_street_node_always_moves():
    xy, nb, mask = line_graph(3)
    env = StreetGraph(StreetGraphSpec(num_nodes=3, max_degree=2, view="node"))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=2)
    for a in range(36):
        _, state = env.reset(jax.random.key(0), params)
        _, state, *_ = env.step(jax.random.key(0), state, jnp.int32(a), params)
        assert int(state.node) == 1


# -------------------------------------------------------- rewards and states
def test_reward_signs_and_termination():
    env, params = star_env(goal=2)
    _, state = env.reset(jax.random.key(0), params)
    # east to node 1 (1, 0): distance to goal (1, 1) drops from sqrt 2 to 1
    _, _, r, term, trunc, info = env.step(jax.random.key(0), state, jnp.int32(0), params)
    assert float(r) == 1.0 and not bool(term) and not bool(trunc) and not bool(info.collision)
    # south to node 4 (0, -1): sqrt(5) > sqrt(2)
    _, _, r, *_ = env.step(jax.random.key(0), state, jnp.int32(27), params)
    assert float(r) == -1.0
    # north-east into the goal
    _, _, r, term, _, info = env.step(jax.random.key(0), state, jnp.int32(4), params)
    assert float(r) == 1.0 and bool(term) and bool(info.success)
    # goal 3 (-1, 1), with an equal-distance reward and a goal bonus
    env, params = star_env(goal=3, reward_equal=0.25, reward_goal=5.0)
    _, state = env.reset(jax.random.key(0), params)
    # 0 (0,0) -> 2 (1,1): distance to (-1,1) from sqrt 2 to 2: farther
    _, _, r, *_ = env.step(jax.random.key(0), state, jnp.int32(4), params)
    assert float(r) == -1.0
    _, _, r, term, *_ = env.step(jax.random.key(0), state, jnp.int32(13), params)  # 130 deg -> node 3
    assert float(r) == 6.0 and bool(term)


def test_reward_equal_distance():
    # goal at (0, 2); the move from (-1, 1) to (1, 1) keeps the distance sqrt 2
    xy = [(-1.0, 1.0), (1.0, 1.0), (0.0, 2.0)]
    g = graph_from_edges(xy, [(0, 1), (1, 2), (2, 0)], max_degree=2)
    env = StreetGraph(StreetGraphSpec(num_nodes=3, max_degree=2))
    params = env.make_params(xy=g[0], neighbours=g[1], mask=g[2], start=0, goal=2, reward_equal=0.5)
    _, state = env.reset(jax.random.key(0), params)
    _, state, r, *_ = env.step(jax.random.key(0), state, jnp.int32(0), params)  # east to node 1
    assert int(state.node) == 1 and float(r) == 0.5 and not bool(state.nearer)
    assert np.asarray(street_rewards(params))[0, 0] == 0.5


@pytest.mark.parametrize("goal_xy, quadrant", [((2.0, 3.0), 0), ((-2.0, 3.0), 1), ((-2.0, -3.0), 2),
                                               ((2.0, -3.0), 3), ((0.0, 3.0), 0), ((-2.0, 0.0), 1),
                                               ((0.0, -3.0), 3)])
def test_eight_state_encoding(goal_xy, quadrant):
    xy = [(0.0, 0.0), goal_xy, (5.0, 5.0)]
    g = graph_from_edges(xy, [(0, 1), (1, 2), (0, 2)], max_degree=2)
    env = StreetGraph(StreetGraphSpec(num_nodes=3, max_degree=2))
    params = env.make_params(xy=g[0], neighbours=g[1], mask=g[2], start=0, goal=1)
    obs, state = env.reset(jax.random.key(0), params)
    assert int(obs) == 2 * quadrant  # nearer = 0 at the start
    assert int(env.observation(params, state.replace(nearer=jnp.bool_(True)))) == 2 * quadrant + 1


def test_nearer_bit_after_moves():
    env, params = star_env(goal=2)
    _, state = env.reset(jax.random.key(0), params)
    obs, state, *_ = env.step(jax.random.key(0), state, jnp.int32(27), params)  # south: farther
    # at (0,-1) the goal (1,1) is in quadrant I, last move farther -> state 0
    assert int(obs) == 0
    obs, state, *_ = env.step(jax.random.key(0), state, jnp.int32(0), params)  # east to (1,0): nearer
    assert int(state.node) == 1 and int(obs) == 1


def test_goal_schedule_through_autoreset():
    env, params = star_env(goal=2, next_goals=[3, 4], goal_period=2)
    assert [int(goal_of_episode(params, e)) for e in range(8)] == [2, 2, 3, 3, 4, 4, 4, 4]
    _, state = env.reset(jax.random.key(0), params)
    assert int(state.goal) == 2
    goals = []
    for _ in range(5):  # head north-east into node 2, then truncate elsewhere
        _, _, state, _, _, _ = env.step_autoreset(jax.random.key(0), jax.random.key(1), state, jnp.int32(4),
                                                     params, jnp.bool_(True))
        goals.append(int(state.goal))
        assert int(state.node) == 0
    assert goals == [2, 3, 3, 4, 4]


# ------------------------------------------------------------------ planners
def test_value_iteration_matches_bfs_on_tiny_graph():
    xy, nb, mask = random_street_graph(7, 3, 4)
    for goal in (0, 5, 11):
        ref = bfs_reference(nb, mask, goal)
        assert np.array_equal(graph_bfs_hops(nb, mask, goal), ref)
        v, slot, _ = graph_value_iteration(nb, mask, -np.ones(nb.shape, np.float32), goal, 1.0)
        assert np.array_equal(-np.asarray(v), ref)
        # the greedy slot steps one hop closer
        for i in range(len(nb)):
            if i != goal:
                assert ref[nb[i, int(slot[i])]] == ref[i] - 1
        lengths = np.where(mask, np.hypot(*(xy[nb] - xy[:, None]).transpose(2, 0, 1)), 0.0)
        v_len, _, _ = graph_value_iteration(nb, mask, -lengths.astype(np.float32), goal, 1.0)
        np.testing.assert_allclose(-np.asarray(v_len), graph_dijkstra(xy, nb, mask, goal), rtol=1e-5, atol=1e-5)


def test_value_iteration_vmaps_over_goals():
    _, nb, mask = random_street_graph(3, 3, 3)
    goals = jnp.arange(9)
    v, _, _ = jax.vmap(lambda g: graph_value_iteration(nb, mask, -jnp.ones(nb.shape), g, 1.0))(goals)
    for g in range(9):
        assert np.array_equal(-np.asarray(v[g]), bfs_reference(nb, mask, g))


def test_dijkstra_on_line():
    xy, nb, mask = line_graph(4)
    np.testing.assert_allclose(graph_dijkstra(xy, nb, mask, 3), [3, 2, 1, 0])


# ------------------------------------------------------------------ training
def test_train_learns_to_reach_goal_on_small_graph():
    xy, nb, mask = random_street_graph(2, 4, 4, removal=0.5)
    env = StreetGraph(StreetGraphSpec(num_nodes=16, max_degree=8, view="node"))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=15)
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=0.1, max_steps=100)
    out = jq.train(env, params, hp, jax.random.key(0), 60)
    length = np.asarray(out.metrics["length"])
    hops = bfs_reference(nb, mask, 15)
    assert np.asarray(out.metrics["success"])[-20:].all()
    assert length[-20:].mean() < 0.5 * length[:5].mean()
    assert length.min() >= hops[0]
    # the greedy policy of the learned table follows a shortest path
    q = np.asarray(out.q)
    _, state = env.reset(jax.random.key(0), params)
    for t in range(30):
        _, state, _, term, *_ = env.step(jax.random.key(0), state, jnp.int32(q[int(state.node)].argmax()), params)
        if bool(term):
            break
    assert bool(term) and t + 1 == hops[0]


def test_train_heading_view_reaches_goal():
    env, params = jq.make("StreetGraph-Irregular")
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=0.1, max_steps=200, q_init_low=0.0, q_init_high=1.0)
    out = jq.train(env, params, hp, jax.random.key(1), 20)
    assert np.asarray(out.metrics["success"]).mean() >= 0.8
    assert out.q.shape == (8, 36)


# ---------------------------------------------------------------- bad inputs
def _star_arrays():
    return graph_from_edges(STAR_XY, STAR_EDGES, max_degree=4)


def test_bad_graphs_raise():
    xy, nb, mask = _star_arrays()
    env = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=4))
    # disconnected: drop every street of node 4
    m = mask.copy()
    for i in range(5):
        m[i] &= nb[i] != 4
    m[4] = False
    m[4, 0] = True
    nb2 = nb.copy()
    nb2[4, 0] = 4  # now only a self-loop
    with pytest.raises(ValueError, match="neighbours: node 4 lists itself"):
        validate_graph(xy, nb2, m)
    two = [(0.0, 0.0), (1.0, 0.0), (5.0, 5.0), (6.0, 5.0)]
    with pytest.raises(ValueError, match="neighbours: the graph is disconnected .*node 2"):
        graph_from_edges(two, [(0, 1), (2, 3)], max_degree=2)
    # a node with no streets
    with pytest.raises(ValueError, match="mask: node 3 has no streets"):
        validate_graph(two, [[1, 0], [0, 1], [3, 2], [3, 3]], [[1, 0], [1, 0], [1, 0], [0, 0]])
    # degree above the padding D
    with pytest.raises(ValueError, match="mask: node 0 has degree 4, above the padding max_degree D=3"):
        env3 = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=3))
        env3.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=2)
    with pytest.raises(ValueError, match="max_degree: node 0 has degree 4, above the padding D=2"):
        graph_from_edges(STAR_XY, STAR_EDGES, max_degree=2)
    # non-symmetric: 0 -> 1 without 1 -> 0
    m = mask.copy()
    m[1] &= nb[1] != 0
    with pytest.raises(ValueError, match=r"neighbours: street 0->1 has no reverse 1->0"):
        env.make_params(xy=xy, neighbours=nb, mask=m, start=0, goal=2)
    # neighbour index out of range
    nb3 = nb.copy()
    nb3[0, 0] = 9
    with pytest.raises(ValueError, match=r"neighbours: node 0 lists 9, not a node \(allowed range \[0, 4\]\)"):
        env.make_params(xy=xy, neighbours=nb3, mask=mask, start=0, goal=2)
    with pytest.raises(ValueError, match=r"xy: expected shape \(5, 2\)"):
        env.make_params(xy=xy[:4], neighbours=nb, mask=mask, start=0, goal=2)
    with pytest.raises(ValueError, match="xy: nodes 0 and 1 of a street are at the same point"):
        validate_graph([(0, 0), (0, 0)], [[1], [0]], [[True], [True]])


@pytest.mark.parametrize("overrides, message", [
    ({"goal": 5}, r"goal: 5 is not a node \(allowed range \[0, 4\]\)"),
    ({"goal": -1}, r"goal: -1 is not a node"),
    ({"goal": 0}, "goal: must differ from start"),
    ({"start": 7}, r"start: 7 is not a node"),
    ({"goal": 2.5}, "goal: must be a node index"),
    ({"next_goals": [3, 9], "goal_period": 2}, r"next_goals\[1\]: 9 is not a node"),
    ({"next_goals": [0], "goal_period": 2}, r"next_goals\[0\]: must differ from start"),
    ({"next_goals": [3]}, "goal_period: must be >= 1 when next_goals is given"),
    ({"goal_period": -1}, "goal_period: must be an integer >= 0"),
    ({"reward_nearer": float("nan")}, "reward_nearer: must be finite"),
    ({"reward_farther": "x"}, "reward_farther: must be a number"),
    ({"heading_error": -1.0}, r"heading_error: must be in \[0, 180\) degrees, got -1.0"),
    ({"heading_error": 180.0}, r"heading_error: must be in \[0, 180\)"),
    ({"heading_error": float("nan")}, "heading_error: must be finite"),
    ({"bogus": 1}, "unknown street-graph parameter"),
])
def test_bad_params_raise(overrides, message):
    xy, nb, mask = _star_arrays()
    env = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=4))
    values = {"xy": xy, "neighbours": nb, "mask": mask, "start": 0, "goal": 2}
    values.update(overrides)
    with pytest.raises(ValueError, match=message):
        env.make_params(**values)


def test_validate_params_after_replace():
    env, params = star_env(goal=2)
    env.validate_params(params)
    with pytest.raises(ValueError, match="goal: 7 is not a node"):
        env.validate_params(params.replace(goal=jnp.int32(7)))


@pytest.mark.parametrize("field, value, message", [
    ("num_nodes", 1, "num_nodes: must be an integer >= 2"),
    ("max_degree", 0, "max_degree: must be an integer >= 1"),
    ("view", "cell", "view: must be one of"),
    ("n_headings", 0, "n_headings: must be an integer >= 1"),
])
def test_bad_spec_raises(field, value, message):
    with pytest.raises(ValueError, match=message):
        StreetGraphSpec(**{field: value})


def test_generator_bad_inputs():
    with pytest.raises(ValueError, match="jitter: must be in"):
        random_street_graph(0, 3, 3, jitter=0.3)
    with pytest.raises(ValueError, match="removal: must be in"):
        random_street_graph(0, 3, 3, removal=1.5)
    with pytest.raises(ValueError, match="rows: must be an integer"):
        random_street_graph(0, 0, 3)


def _numpy_step(xy, nb, mask, node, goal, action, n_headings=36):
    """Reference dynamics in plain NumPy/Python: closest street by angle
    (ties to the lowest slot), reward by the change of distance, 8-state obs."""
    heading = action * 360.0 / n_headings
    best, best_slot = None, None
    for d in range(nb.shape[1]):
        if not mask[node, d]:
            continue
        dx, dy = xy[nb[node, d]] - xy[node]
        diff = abs((np.degrees(np.arctan2(dy, dx)) - heading + 180.0) % 360.0 - 180.0)
        diff = round(diff / 1e-3)
        if best is None or diff < best:
            best, best_slot = diff, d
    new = int(nb[node, best_slot])
    d_old, d_new = np.hypot(*(xy[node] - xy[goal])), np.hypot(*(xy[new] - xy[goal]))
    reward = 1.0 if d_new < d_old else (-1.0 if d_new > d_old else 0.0)
    dx, dy = xy[goal] - xy[new]
    quadrant = (0 if dx >= 0 else 1) if dy >= 0 else (2 if dx < 0 else 3)
    return new, reward, 2 * quadrant + int(d_new < d_old), new == goal


@pytest.mark.slow
@settings(max_examples=10, deadline=None)
@given(seed=st.integers(0, 10_000), actions=st.lists(st.integers(0, 35), min_size=1, max_size=30))
def test_env_matches_numpy_reference(seed, actions):
    xy, nb, mask = random_street_graph(seed, 3, 4)
    env = StreetGraph(StreetGraphSpec(num_nodes=12, max_degree=8))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=11)
    step = jax.jit(env.step)
    _, state = env.reset(jax.random.key(0), params)
    node = 0
    xy64 = np.asarray(params.xy, np.float64)
    for a in actions:
        obs, state, reward, term, _, _ = step(jax.random.key(0), state, jnp.int32(a), params)
        node, ref_reward, ref_obs, ref_term = _numpy_step(xy64, nb, mask, node, 11, a)
        assert int(state.node) == node and float(reward) == ref_reward
        assert int(obs) == ref_obs and bool(term) == ref_term
        if ref_term:
            break


def test_street_directions_of_hand_intersection():
    xy, nb, _ = _star_arrays()
    np.testing.assert_allclose(np.asarray(street_directions(xy, nb))[0], [0.0, 45.0, 135.0, 270.0], atol=1e-4)


def test_batch_of_graphs_vmaps():
    env = StreetGraph(StreetGraphSpec(num_nodes=9, max_degree=8))
    singles = [env.make_params(xy=g[0], neighbours=g[1], mask=g[2], start=0, goal=goal)
               for g, goal in ((random_street_graph(s, 3, 3), goal) for s, goal in ((0, 8), (1, 6)))]
    batch = jax.tree.map(lambda *x: jnp.stack(x), *singles)

    def run(params, actions):
        _, state = env.reset(jax.random.key(0), params)
        rewards = []
        for a in actions:
            _, state, r, *_ = env.step(jax.random.key(0), state, a, params)
            rewards.append(r)
        return state.node, jnp.stack(rewards)

    actions = jnp.array([[0, 9, 18], [27, 4, 13]], jnp.int32)
    nodes, rewards = jax.vmap(run)(batch, actions)
    for i, params in enumerate(singles):
        node, reward = run(params, actions[i])
        assert int(nodes[i]) == int(node) and np.array_equal(np.asarray(rewards[i]), np.asarray(reward))


def test_review_fixes_schedule_default_degree_and_planner_ranges():
    env, params = jq.make("StreetGraph-Irregular")
    bare = params.replace(next_goals=None)
    obs, state = env.reset(jax.random.key(0), bare)  # no schedule: the goal never moves
    assert 0 <= int(obs) < env.num_states
    with pytest.raises(ValueError, match="max_degree: StreetGraph-Irregular has intersections with 6 streets"):
        jq.make("StreetGraph-Irregular", max_degree=5)
    rewards = -np.ones(params.mask.shape, np.float32)
    with pytest.raises(ValueError, match="gamma: 1.5 is outside"):
        graph_value_iteration(params.neighbours, params.mask, rewards, 49, 1.5)
    with pytest.raises(ValueError, match=r"goal: 50 is outside the allowed range \[0, 50\)"):
        graph_value_iteration(params.neighbours, params.mask, rewards, 50, 0.9)


# --------------------------------------------------------------- heading rule
def test_existing_street_headings_by_hand():
    """heading_rule="existing_streets": at the star's centre (streets at 0, 45, 135 and 270
    degrees) the choosable headings are each street's direction rounded to the nearest 10
    degrees, halves to even: 0, 40, 140, 270 (actions 0, 4, 14, 27), each of which takes the
    street it came from; "nearest_street" allows all 36."""
    xy, nb, mask = graph_from_edges(STAR_XY, STAR_EDGES, max_degree=4)
    env = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=4, heading_rule="existing_streets"))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=2)
    _, state = env.reset(jax.random.key(0), params)
    allowed = np.asarray(env.allowed_actions(state, params))
    assert np.flatnonzero(allowed).tolist() == [0, 4, 14, 27]
    assert env.masks_actions
    # node 1 at (1, 0): streets to the centre (180 degrees) and, on the ring, to node 2 (90) and
    # node 4 at (0, -1) (225 degrees: 22.5, to even: 22)
    at_one = np.asarray(env.allowed_actions(state.replace(node=jnp.int32(1)), params))
    assert np.flatnonzero(at_one).tolist() == [9, 18, 22]
    # each allowed heading takes the street it came from
    for a, node in ((0, 1), (4, 2), (14, 3), (27, 4)):
        assert int(params.neighbours[0, env.choose_street(params, jnp.int32(0), jnp.int32(a))]) == node
    plain, plain_params = star_env()
    assert not plain.masks_actions and np.asarray(plain.allowed_actions(state, plain_params)).all()
    with pytest.raises(ValueError, match="heading_rule: must be one of"):
        StreetGraphSpec(heading_rule="any")


def test_greedy_evaluation_chooses_among_existing_streets():
    """A Q-table whose best heading at the start (310 degrees) is not a street's: the nearest-
    street robot takes the street at 270 (node 4); the existing-streets robot takes its best
    street heading (40 degrees: node 2, the goal) and succeeds in one move."""
    xy, nb, mask = graph_from_edges(STAR_XY, STAR_EDGES, max_degree=4)
    results = {}
    for rule in ("nearest_street", "existing_streets"):
        env = StreetGraph(StreetGraphSpec(num_nodes=5, max_degree=4, heading_rule=rule))
        params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=2)
        obs, _ = env.reset(jax.random.key(0), params)
        q = np.zeros((8, 36), np.float32)
        q[int(obs), 31], q[int(obs), 4] = 1.0, 0.5
        results[rule] = float(jq.evaluate(env, params, jnp.asarray(q), jax.random.key(1), 8, 1).success)
    assert results == {"nearest_street": 0.0, "existing_streets": 1.0}


def _replay_existing_streets(xy, nb, mask, q, start, goal, max_steps, rule):
    """The greedy walk of a fixed table in NumPy: the argmax over the headings the rule allows
    (existing streets: each street's direction rounded to the nearest 10 degrees), then
    _numpy_step; returns (length, success, return)."""
    node, obs, total = start, None, 0.0
    dx, dy = xy[goal] - xy[start]
    obs = 2 * ((0 if dx >= 0 else 1) if dy >= 0 else (2 if dx < 0 else 3))
    for t in range(1, max_steps + 1):
        row = q[obs].astype(np.float64)
        if rule == "existing_streets":
            ok = np.zeros(36, bool)
            for d in range(nb.shape[1]):
                if mask[node, d]:
                    ex, ey = xy[nb[node, d]] - xy[node]
                    ok[int(np.round(np.degrees(np.arctan2(ey, ex)) / 10.0)) % 36] = True
            row = np.where(ok, row, -np.inf)
        node, reward, obs, done = _numpy_step(xy, nb, mask, node, goal, int(np.argmax(row)))
        total += reward
        if done:
            return t, True, total
    return max_steps, False, total


@pytest.mark.parametrize("seed", [3, 8])
def test_trainer_chooses_among_existing_streets(seed):
    """jq.train under heading_rule="existing_streets" with a random fixed table (alpha 1e-30,
    epsilon 0) walks the greedy path a NumPy replay of the rule walks: the same length,
    success and return in each episode; and the nearest-street rule's replay walks another."""
    xy, nb, mask = random_street_graph(seed, 3, 4)
    env = StreetGraph(StreetGraphSpec(num_nodes=12, max_degree=8, heading_rule="existing_streets"))
    params = env.make_params(xy=xy, neighbours=nb, mask=mask, start=0, goal=11)
    # alpha 1e-30: every update rounds back to the entry (the table stays its random init)
    hp = jq.HParams(alpha=1e-30, gamma=0.9, epsilon=0.0, max_steps=25, q_init_low=0.0, q_init_high=1.0)
    out = jq.train(env, params, hp, jax.random.key(seed), 3)
    q = np.asarray(out.q)
    xy64 = np.asarray(params.xy, np.float64)
    want = _replay_existing_streets(xy64, nb, mask, q, 0, 11, 25, "existing_streets")
    other = _replay_existing_streets(xy64, nb, mask, q, 0, 11, 25, "nearest_street")
    for e in range(3):  # the table does not change: every episode walks the same path
        got = (int(out.metrics["length"][e]), bool(out.metrics["success"][e]), float(out.metrics["return"][e]))
        assert got == want
    assert other != want, "the two rules should walk different paths here, or the test shows nothing"
