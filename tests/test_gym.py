"""jaxqnav.gym: Gymnasium both ways, checked against Gymnasium itself (its env checker, its
SyncVectorEnv, its toy-text tables) and against a NumPy Q-learner and a NumPy value iteration
written here."""

import warnings

import jax
import numpy as np
import pytest

gymnasium = pytest.importorskip("gymnasium")

import jaxqnav as jq  # noqa: E402
import jaxqnav.gym as jg  # noqa: E402
from gymnasium.utils.env_checker import check_env  # noqa: E402
from gymnasium.vector import SyncVectorEnv  # noqa: E402
from jaxqnav import planning  # noqa: E402


@pytest.mark.parametrize("env_id", sorted(jq.registered()))
def test_every_registered_id_passes_gymnasiums_env_checker(env_id):
    env = gymnasium.make(f"jaxqnav/{env_id}")
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # the checker reports a problem as a warning
        check_env(env.unwrapped)
    assert env.unwrapped.observation_space.n == env.unwrapped.env.num_states
    assert env.unwrapped.action_names == env.unwrapped.env.action_names


def test_unversioned_and_module_prefixed_ids():
    assert jg.gymnasium_id("TeleportGrid-10x10") == "jaxqnav/TeleportGrid-10x10-v0"
    env = gymnasium.make("jaxqnav.gym:jaxqnav/StaticGrid-20x20-v0")
    assert env.unwrapped.max_steps == 100 and env.unwrapped.env.num_actions == 8
    assert gymnasium.make("jaxqnav/PointRobot-Lidar-v0").unwrapped.max_steps == 300
    assert gymnasium.make("jaxqnav/TeleportGrid-10x10-v0", max_steps=7).unwrapped.max_steps == 7


def _rollout(env, seed, actions):
    obs, _ = env.reset(seed=seed)
    out = [obs]
    for a in actions:
        obs, reward, term, trunc, info = env.step(int(a))
        out.append((obs, reward, term, trunc, info["collision"], info["success"]))
        if term or trunc:
            out.append(env.reset()[0])
    return out


def test_reset_seed_is_reproducible_and_the_horizon_truncates():
    env, params = jq.make("TeleportGrid-10x10")
    g = jg.to_gymnasium(env, params, max_steps=5)
    actions = np.random.default_rng(0).integers(0, 4, 40)
    a, b, c = _rollout(g, 3, actions), _rollout(g, 3, actions), _rollout(g, 4, actions)
    assert a == b and a != c
    steps = [x for x in a if isinstance(x, tuple)]
    assert [x[3] for x in steps[:5]] == [False] * 4 + [True]  # truncated at T = 5
    # the same seed gives the world's own reset and step with the keys of the module docstring
    key = jg._base_key(3)
    obs0, state = env.reset(jax.random.fold_in(jax.random.fold_in(key, 0), 0), params)
    first = env.step(jax.random.fold_in(jax.random.fold_in(key, 0), 1), state, int(actions[0]), params)
    assert a[0] == int(obs0) and a[1][0] == int(first.obs) and a[1][1] == float(first.reward)
    # seeds above 2**32 are distinct seeds
    assert _rollout(g, 2**32 + 3, actions) != a


def _same_info(x, y):
    assert x.keys() == y.keys(), (sorted(x), sorted(y))
    for k in x:
        if isinstance(x[k], dict):
            _same_info(x[k], y[k])
        else:
            assert np.array_equal(x[k], y[k]) and np.asarray(x[k]).dtype == np.asarray(y[k]).dtype, (k, x[k], y[k])


def _worlds():
    frozen = jq.envs.frozen_lake(slippery=True)
    streets = jq.make("StreetGraph-Irregular", heading_rule="existing_streets")
    return {"TeleportGrid-10x10": (jq.make("TeleportGrid-10x10"), 6),  # truncations
            "FrozenLake-4x4": (frozen, 100),  # terminations
            "StreetGraph existing_streets": (streets, 9)}  # action masks


@pytest.mark.parametrize("world", list(_worlds()))
@pytest.mark.parametrize("mode", ["NextStep", "SameStep"])
def test_vector_env_is_gymnasiums_sync_vector_env_to_the_bit(world, mode):
    (env, params), horizon = _worlds()[world]
    n = 5
    ours = jg.to_vector_env(env, params, n, max_steps=horizon, autoreset_mode=mode)
    theirs = SyncVectorEnv([lambda: jg.to_gymnasium(env, params, horizon) for _ in range(n)], autoreset_mode=mode)
    assert ours.metadata["autoreset_mode"].value == mode
    o1, i1 = ours.reset(seed=11)
    o2, i2 = theirs.reset(seed=11)
    assert np.array_equal(o1, o2) and o1.dtype == o2.dtype
    _same_info(i1, i2)
    rng = np.random.default_rng(1)
    ended = 0
    for _ in range(60):
        a = rng.integers(0, env.num_actions, n)
        r1, r2 = ours.step(a), theirs.step(a)
        for x, y in zip(r1[:4], r2[:4]):
            assert np.array_equal(x, y) and x.dtype == y.dtype
        _same_info(r1[4], r2[4])
        ended += int((r1[2] | r1[3]).sum())
    assert ended >= 5  # episodes ended and were reset inside the window
    # a partial reset and an unseeded reset agree too
    mask = np.array([True, False, True, False, False])
    o1, i1 = ours.reset(options={"reset_mask": mask})
    o2, i2 = theirs.reset(options={"reset_mask": mask})
    assert np.array_equal(o1, o2)
    r1, r2 = ours.step(np.zeros(n, np.int64)), theirs.step(np.zeros(n, np.int64))
    assert all(np.array_equal(x, y) for x, y in zip(r1[:4], r2[:4]))


def _numpy_value_iteration(table, n_s, n_a, gamma, iterations=5000):
    """Value iteration on a toy-text table P[s][a] = [(p, s', r, terminated), ...], written
    here from Gymnasium's semantics: V(s) = max_a sum p (r + gamma (1 - terminated) V(s'))."""
    v = np.zeros(n_s)
    for _ in range(iterations):
        q = np.array([[sum(p * (r + gamma * (0.0 if d else 1.0) * v[s2]) for p, s2, r, d in table[s][a])
                       for a in range(n_a)] for s in range(n_s)])
        new = q.max(axis=1)
        if np.max(np.abs(new - v)) < 1e-9:
            return new
        v = new
    return v


@pytest.mark.parametrize("gym_id, kwargs, names", [
    ("FrozenLake-v1", {}, ("left", "down", "right", "up")),
    ("FrozenLake-v1", {"map_name": "8x8"}, ("left", "down", "right", "up")),
    ("CliffWalking-v1", {}, ("up", "right", "down", "left")),
    ("Taxi-v4", {}, ("south", "north", "east", "west", "pickup", "dropoff")),
])
def test_from_gymnasium_matches_value_iteration_on_the_table(gym_id, kwargs, names):
    g = gymnasium.make(gym_id, **kwargs)
    env, params = jg.from_gymnasium(g)
    u = g.unwrapped
    n_s, n_a = u.observation_space.n, u.action_space.n
    assert (env.num_states, env.num_actions, env.action_names) == (n_s, n_a, names)
    gamma = 0.95
    expected = _numpy_value_iteration(u.P, n_s, n_a, gamma)
    vi = planning.value_iteration(planning.exact_model(env, params), gamma, tol=1e-7)
    terminal = np.asarray(params.terminal)
    # the states an episode can visit (from the start, along transitions that do not end it):
    # Taxi's table also holds states no episode reaches (the passenger at its destination,
    # the taxi elsewhere), from which Gymnasium's step would go on past the drop-off
    seen, todo = set(np.flatnonzero(u.initial_state_distrib > 0).tolist()), list(np.flatnonzero(u.initial_state_distrib > 0))
    while todo:
        s = todo.pop()
        for a in range(n_a):
            for p, s2, _, d in u.P[s][a]:
                if p > 0 and not d and s2 not in seen:
                    seen.add(s2)
                    todo.append(s2)
    visit = np.zeros(n_s, bool)
    visit[list(seen)] = True
    assert visit.sum() > n_s // 2  # most of the table is compared
    np.testing.assert_allclose(np.asarray(vi.v)[visit], expected[visit], rtol=1e-4, atol=1e-3)
    assert np.array_equal(np.asarray(params.start), u.initial_state_distrib.astype(np.float32))
    assert np.asarray(params.goal).any() and not (np.asarray(params.goal) & ~terminal).any()


def test_from_gymnasium_frozen_lake_is_jaxqnavs_frozen_lake():
    env, params = jg.from_gymnasium(gymnasium.make("FrozenLake-v1"))
    ref_env, ref = jq.envs.frozen_lake(slippery=True)
    for field in ("transitions", "start", "terminal", "goal"):
        np.testing.assert_array_equal(np.asarray(getattr(params, field)), np.asarray(getattr(ref, field)), field)
    np.testing.assert_array_equal(np.asarray(params.rewards), np.asarray(ref.rewards))


def test_a_numpy_q_learner_through_gymnasium_learns_as_jq_train_does():
    """A plain tabular Q-learner written here (NumPy, epsilon-greedy with random ties, Q = 0)
    trains through to_vector_env on TeleportGrid-10x10; its success and length per episode
    agree with jq's batch of the same settings within sampling noise."""
    env, params = jq.make("TeleportGrid-10x10")
    n, episodes, alpha, gamma, epsilon, horizon = 32, 60, 0.5, 0.95, 0.1, 100
    vec = jg.to_vector_env(env, params, n, max_steps=horizon)
    rng = np.random.default_rng(0)
    q = np.zeros((n, env.num_states, env.num_actions))
    obs, _ = vec.reset(seed=0)
    done_eps = np.zeros(n, int)
    success = np.zeros((n, episodes))
    length = np.zeros((n, episodes))
    steps = np.zeros(n, int)
    rows = np.arange(n)
    while done_eps.min() < episodes:
        greedy = q[rows, obs]
        ties = greedy == greedy.max(axis=1, keepdims=True)
        pick = np.argmax(ties * rng.random(ties.shape), axis=1)
        explore = rng.random(n) < epsilon
        action = np.where(explore, rng.integers(0, env.num_actions, n), pick)
        nxt, reward, term, trunc, info = vec.step(action)
        live = info["_success"]  # copies that stepped (the others reset this step)
        target = reward + gamma * np.where(term, 0.0, q[rows, nxt].max(axis=1))
        q[rows[live], obs[live], action[live]] += alpha * (target[live] - q[rows[live], obs[live], action[live]])
        steps += live
        for i in np.flatnonzero(live & (term | trunc)):
            if done_eps[i] < episodes:
                success[i, done_eps[i]], length[i, done_eps[i]] = info["success"][i], steps[i]
            done_eps[i] += 1
            steps[i] = 0
        obs = nxt
    from jaxqnav.sweeping import seed_words

    hp = jq.HParams(alpha=alpha, gamma=gamma, epsilon=epsilon, max_steps=horizon)
    batch = jq.HParams(**{f: np.repeat(np.asarray(getattr(hp, f))[None], n, axis=0) for f in jq.HParams.__dataclass_fields__})
    out = jq.run_batch(env, params, batch, seed_words(jax.random.key(0), n), episodes, keep_q=False)
    late = slice(episodes - 20, episodes)
    for name, ours, theirs in (("success", success, out["success"]), ("length", length, out["length"])):
        a, b = ours[:, late].mean(axis=1), np.asarray(theirs, float)[:, late].mean(axis=1)
        se = np.sqrt(a.var(ddof=1) / n + b.var(ddof=1) / n)
        assert abs(a.mean() - b.mean()) < 4 * se + 1e-9, (name, a.mean(), b.mean(), se)
    # and both learned: late success well above the first episodes'
    assert success[:, late].mean() > success[:, :10].mean() + 0.2


def test_bad_input():
    env, params = jq.make("TeleportGrid-10x10")
    with pytest.raises(ValueError, match="has no transition table"):
        jg.from_gymnasium(gymnasium.make("CartPole-v1"))
    with pytest.raises(ValueError, match=r"num_envs: 0 is not an integer >= 1"):
        jg.to_vector_env(env, params, 0)
    with pytest.raises(ValueError, match="max_steps: 0 is not an integer"):
        jg.to_gymnasium(env, params, max_steps=0)
    with pytest.raises(ValueError, match="env: object does not satisfy"):
        jg.to_gymnasium(object(), params)
    with pytest.raises(ValueError, match="autoreset_mode: 'Disabled' is not supported"):
        jg.to_vector_env(env, params, 2, autoreset_mode="Disabled")
    g = jg.to_gymnasium(env, params)
    with pytest.raises(RuntimeError, match="call reset"):
        g.step(0)
    g.reset(seed=0)
    with pytest.raises(ValueError, match=r"action: 4 is outside the action space Discrete\(4\)"):
        g.step(4)
    with pytest.raises(ValueError, match="seed: -1 is negative"):
        g.reset(seed=-1)
    v = jg.to_vector_env(env, params, 3)
    with pytest.raises(RuntimeError, match="call reset"):
        v.step(np.zeros(3, int))
    v.reset(seed=0)
    with pytest.raises(ValueError, match=r"actions: copy 1 has action 7, outside Discrete\(4\)"):
        v.step(np.array([0, 7, 1]))
    with pytest.raises(ValueError, match="actions: expected 3 integers"):
        v.step(np.zeros(2, int))
