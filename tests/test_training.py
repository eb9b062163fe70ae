"""train(): the documented loop replayed step by step, the average table,
agreement with the NumPy reference, learning, options and bad input."""

import functools

import numpy as np
import jax
import jax.numpy as jnp
import pytest
from scipy import stats

import jaxqnav as jq
from jaxqnav import rng
from jaxqnav.envs.maps import parse_ascii_map
from jaxqnav.evaluation import evaluate
from jaxqnav.learning import exploration as ex
from jaxqnav.learning.q_learning import q_learning_update

from reference import RefGrid, ref_train_batch, watkins_q_lambda


@functools.lru_cache(maxsize=None)
def _jitted(env):
    return jax.jit(env.reset), jax.jit(env.step)


def replay(env, params, alpha, gamma, epsilon, max_steps, key, num_episodes):
    """The trainer's algorithm as written in its docstring, one Python step at a
    time. Built from the library's own pieces (env.step, its sampler, its
    update rule and key functions), it checks the loop around them (keys,
    resets, metrics, the average table), not the pieces: the independent
    check is ``test_trainer_equals_the_numpy_watkins_box``."""
    reset, step = _jitted(env)
    agent = rng.key_words(key)
    q = jnp.zeros((env.num_states, env.num_actions))
    after, metrics = [], {k: [] for k in ("return", "length", "success", "collisions")}
    for e in range(num_episodes):
        ep = rng.fold_words(*agent, e)
        obs, state = reset(rng.words_key(*ep), params)
        t, ret, cols = 0, 0.0, 0
        while True:
            words = jnp.stack(rng.stream_words(*rng.fold_words(*ep, 2 * t + 1), 2))
            a = ex.epsilon_greedy_action(words, q[obs], epsilon)
            obs2, state, r, term, _, info = step(rng.words_key(*rng.fold_words(*ep, 2 * t)), state, a, params)
            t += 1
            q, _ = q_learning_update(q, obs, a, r, gamma * (1.0 - term.astype(jnp.float32)), obs2, alpha)
            ret += float(r)
            cols += int(info.collision)
            obs = obs2
            if bool(term) or t >= max_steps:
                break
        after.append(np.asarray(q))
        for k, v in (("return", ret), ("length", t), ("success", bool(info.success)), ("collisions", cols)):
            metrics[k].append(v)
    return np.asarray(q), np.mean(after, axis=0), {k: np.array(v) for k, v in metrics.items()}


@pytest.mark.slow
@pytest.mark.parametrize("backend", ["jax", "native"])
def test_train_equals_step_by_step_replay(teleport, backend):
    from jaxqnav.backends import native_status

    if backend == "native" and not native_status()[0]:
        pytest.skip(f"native kernel unavailable: {native_status()[1]}")
    env, params = teleport
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=0.3, max_steps=25)
    key = jax.random.key(3)
    out = jq.train(env, params, hp, key, num_episodes=6, backend=backend)
    q, q_mean, metrics = replay(env, params, 0.5, 0.9, 0.3, 25, key, 6)
    for k in ("length", "success", "collisions"):
        assert np.array_equal(np.asarray(out.metrics[k]), metrics[k]), k
    np.testing.assert_allclose(out.metrics["return"], metrics["return"], rtol=1e-5)
    np.testing.assert_allclose(out.q, q, rtol=1e-5, atol=1e-7)
    # seed 003's average of the tables saved after each episode
    np.testing.assert_allclose(out.q_mean, q_mean, rtol=1e-4, atol=1e-6)
    assert int(out.steps) == metrics["length"].sum()


def test_output_shapes_and_consistency(teleport):
    env, params = teleport
    out = jq.train(env, params, jq.HParams(max_steps=50), jax.random.key(0), num_episodes=30)
    assert out.q.shape == out.q_mean.shape == (100, 4)
    m = {k: np.asarray(v) for k, v in out.metrics.items()}
    assert all(v.shape == (30,) for v in m.values())
    assert m["success"].dtype == bool and m["length"].dtype == np.int32
    assert np.all((m["length"] >= 1) & (m["length"] <= 50))
    assert np.all(m["collisions"] <= m["length"])
    assert np.all(m["length"][~m["success"]] == 50)  # failures are truncations at T


def test_block_steps_do_not_change_results(teleport):
    env, params = teleport
    hp = jq.HParams()
    a = jq.train(env, params, hp, jax.random.key(1), 40, block_steps=1)
    b = jq.train(env, params, hp, jax.random.key(1), 40, block_steps=8)
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        assert np.array_equal(np.asarray(x), np.asarray(y))


def test_seeds_differ(teleport):
    env, params = teleport
    a = jq.train(env, params, jq.HParams(), jax.random.key(1), 20)
    b = jq.train(env, params, jq.HParams(), jax.random.key(2), 20)
    assert not np.array_equal(np.asarray(a.metrics["length"]), np.asarray(b.metrics["length"]))


@pytest.mark.slow
def test_agrees_with_numpy_reference():
    """256 seeds of jaxqnav and of the NumPy reference: same mean episode length
    and success rate per window of episodes (Welch tests, |t| < 4)."""
    env, params = jq.make("TeleportGrid-10x10")
    hp = dict(alpha=0.2, gamma=0.95, epsilon=0.1, max_steps=100)
    episodes, seeds = 150, 256
    ds = jq.sweep(env, params, grid={"alpha": [hp["alpha"]]}, num_seeds=seeds, num_episodes=episodes,
                  hp=jq.HParams(**hp))
    ours_len = ds["length"].isel(alpha=0).values
    ours_suc = ds["success"].isel(alpha=0).values
    ref = ref_train_batch(seeds, 10, 10, 20, episodes, hp["alpha"], hp["gamma"], hp["epsilon"],
                          hp["max_steps"], np.random.default_rng(0))
    for window in (slice(0, 10), slice(40, 60), slice(120, 150)):
        a = ours_len[:, window].mean(axis=1)
        b = ref["length"][:, window].mean(axis=1)
        assert abs(stats.ttest_ind(a, b, equal_var=False).statistic) < 4, (window, a.mean(), b.mean())
        a = ours_suc[:, window].mean(axis=1)
        b = ref["success"][:, window].mean(axis=1)
        if a.std() + b.std() == 0:  # no test statistic: both constant, so they must be the same constant
            assert a.mean() == b.mean(), (window, a.mean(), b.mean())
        else:
            assert abs(stats.ttest_ind(a, b, equal_var=False).statistic) < 4, (window, a.mean(), b.mean())


@pytest.mark.slow
def test_default_preset_learns():
    """After 2,000 episodes >= 90 % of 256 seeds have a greedy policy that reaches
    the goal within 100 steps with probability >= 0.9 (fresh obstacles)."""
    env, params = jq.make("TeleportGrid-10x10")
    ds = jq.sweep(env, params, grid={"max_steps": [100]}, num_seeds=256, num_episodes=2000, keep_q=True)
    q = jnp.asarray(ds["q"].isel(max_steps=0).values)
    keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.key(99), s))(jnp.arange(256))
    res = jax.vmap(lambda qq, k: evaluate(env, params, qq, k, 400, 100))(q, keys)
    good = np.asarray(res.success) >= 0.9
    assert good.mean() >= 0.9, good.mean()


def test_boltzmann_with_seed001_schedule_runs_and_decays(teleport):
    env, params = teleport
    hp = jq.HParams(exploration="boltzmann", temperature=25.0, temperature_schedule="exponential",
                    temperature_decay=0.95, max_steps=100)
    out = jq.train(env, params, hp, jax.random.key(0), 300)
    lengths = np.asarray(out.metrics["length"])
    assert not np.isnan(np.asarray(out.q)).any()
    assert lengths[-50:].mean() < lengths[:20].mean()  # temperature 25 * 0.95^e -> greedy


def test_random_and_optimistic_q_init(teleport):
    env, params = teleport
    out = jq.train(env, params, jq.HParams(q_init_low=-1.0, q_init_high=1.0, max_steps=5),
                   jax.random.key(0), 1)
    q = np.asarray(out.q)
    assert q.min() >= -1.0 and q.max() <= 1.0 and q.std() > 0.3  # mostly untouched, uniform
    out = jq.train(env, params, jq.HParams(q_init_low=2.0, q_init_high=2.0, max_steps=5),
                   jax.random.key(0), 1)
    assert (np.asarray(out.q) == 2.0).sum() >= 400 - 5


def test_bad_input(teleport):
    env, params = teleport
    with pytest.raises(ValueError, match="num_episodes: must be an integer >= 1, got 0"):
        jq.train(env, params, jq.HParams(), jax.random.key(0), 0)
    with pytest.raises(ValueError, match="num_episodes"):
        jq.train(env, params, jq.HParams(), jax.random.key(0), 2.5)
    with pytest.raises(ValueError, match="alpha: 0.0 is outside"):
        jq.train(env, params, jq.HParams(alpha=0.0), jax.random.key(0), 10)
    with pytest.raises(ValueError, match="every HParams field must be a scalar"):
        jq.train(env, params, jq.HParams(alpha=np.array([0.1, 0.2])), jax.random.key(0), 10)
    with pytest.raises(TypeError, match="env: expected an environment"):
        jq.train("TeleportGrid-10x10", params, jq.HParams(), jax.random.key(0), 10)


@pytest.mark.slow
def test_train_is_pure_and_transformable(teleport):
    """train() under jit and vmap (traced hyperparameters and keys) gives the
    same results as the plain calls."""
    env, params = teleport
    keys = jax.vmap(lambda s: jax.random.fold_in(jax.random.key(0), s))(jnp.arange(3))

    def run(alpha, key):
        return jq.train(env, params, jq.HParams(alpha=alpha, max_steps=30), key, 8).metrics["length"]

    batched = jax.jit(jax.vmap(run))(jnp.array([0.1, 0.2, 0.3]), keys)
    for i, alpha in enumerate([0.1, 0.2, 0.3]):
        assert np.array_equal(np.asarray(batched[i]), np.asarray(run(alpha, keys[i])))


def test_marginal_mode_learns_like_the_full_simulation():
    """256 seeds trained with obstacle_sampling='marginal' and 'full': the same
    mean episode length and success per window of episodes (Welch, |t| < 4)."""
    out = {}
    for mode in ("full", "marginal"):
        env, params = jq.make("TeleportGrid-10x10", obstacle_sampling=mode)
        ds = jq.sweep(env, params, grid={"alpha": [0.2]}, num_seeds=256, num_episodes=150,
                      key=jax.random.key(0 if mode == "full" else 1))
        out[mode] = ds.isel(alpha=0)
    for window in (slice(0, 10), slice(40, 60), slice(120, 150)):
        a = out["full"]["length"].isel(episode=window).mean("episode").values
        b = out["marginal"]["length"].isel(episode=window).mean("episode").values
        assert abs(stats.ttest_ind(a, b, equal_var=False).statistic) < 4, (window, a.mean(), b.mean())


def replay_q_lambda(env, params, hp, key, num_episodes):
    """Watkins' Q(lambda) as documented in jaxqnav.learning.q_lambda, step by
    step. Its sampler and keys are the library's own; the independent check
    (a NumPy transcription of Sutton & Barto's box, its own hash32 and
    samplers) is ``test_trainer_equals_the_numpy_watkins_box``."""
    reset, step = _jitted(env)
    agent = rng.key_words(key)
    q = np.zeros((env.num_states, env.num_actions), np.float32)
    e = np.zeros_like(q)
    lengths = []
    for ep_index in range(num_episodes):
        ep = rng.fold_words(*agent, ep_index)
        obs, state = reset(rng.words_key(*ep), params)
        t = 0
        while True:
            words = jnp.stack(rng.stream_words(*rng.fold_words(*ep, 2 * t + 1), 2))
            a = int(ex.epsilon_greedy_action(words, jnp.asarray(q[int(obs)]), hp.epsilon))
            greedy = q[int(obs), a] == q[int(obs)].max()
            in_run = t > 0 or hp.trace_reset == 1  # "never": traces carry over from the last episode
            if not in_run or not (greedy or hp.trace_cut == 1):
                e[:] = 0.0
            else:
                e *= np.float32(hp.lam if hp.trace_decay == 1 else hp.gamma * hp.lam)
            e[int(obs), a] = 1.0 if hp.traces == 0 else e[int(obs), a] + 1.0
            obs2, state, r, term, _, info = step(rng.words_key(*rng.fold_words(*ep, 2 * t)), state, a, params)
            t += 1
            target = float(r) + (0.0 if bool(term) else hp.gamma * q[int(obs2)].max())
            q = q + np.float32(hp.alpha) * (np.float32(target - q[int(obs), a]) * e)
            obs = obs2
            if bool(term) or t >= hp.max_steps:
                break
        lengths.append(t)
    return q, np.array(lengths)


@pytest.mark.parametrize("traces, cut, decay, reset, lam", [
    ("replacing", "watkins", "gamma_lambda", "episode", 0.8), ("accumulating", "watkins", "gamma_lambda", "episode", 0.8),
    ("replacing", "none", "gamma_lambda", "episode", 0.8),
    # seed 000's Steps 5-6 as written: e(s, a) <- 1, no decay, no cut, e = 0 only once
    ("replacing", "none", "lambda", "never", 1.0), ("accumulating", "watkins", "lambda", "never", 0.6)])
def test_q_lambda_equals_step_by_step_replay(traces, cut, decay, reset, lam):
    env, params = jq.make("TeleportGrid-10x10", height=4, width=4, n_obstacles=2)
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=0.3, max_steps=30, lam=lam, traces=traces, trace_cut=cut,
                    trace_decay=decay, trace_reset=reset)
    key = jax.random.key(5)
    out = jq.train(env, params, hp, key, num_episodes=5)
    q, lengths = replay_q_lambda(env, params, hp, key, 5)
    assert np.array_equal(np.asarray(out.metrics["length"]), lengths)
    np.testing.assert_allclose(np.asarray(out.q), q, rtol=1e-4, atol=1e-6)


@pytest.mark.slow
def test_q_lambda_zero_equals_q_learning_exactly():
    for name, hp in (("TeleportGrid-10x10", jq.HParams(max_steps=60)),
                     ("PointRobot-Goal-30", jq.HParams.preset("seed000", max_steps=150))):
        env, params = jq.make(name)
        kwargs = dict(num_seeds=4, num_episodes=8, keep_q=True, hp=hp, greedy_success=False)  # training only
        mixed = jq.sweep(env, params, grid={"lam": [0.0, 0.8]}, **kwargs)
        plain = jq.sweep(env, params, grid={"lam": [0.0]}, **kwargs)
        for k in ("return", "length", "q", "q_mean"):
            assert np.array_equal(mixed[k].sel(lam=0.0).values, plain[k].sel(lam=0.0).values), (name, k)
        assert not np.array_equal(mixed["q"].sel(lam=0.8).values, plain["q"].sel(lam=0.0).values)


def test_presets():
    hp = jq.HParams.preset("seed001_softmax")
    assert (hp.exploration, float(hp.temperature), float(hp.temperature_decay)) == (1, 25.0, 0.95)
    assert jq.HParams.preset("seed001_softmax", alpha=0.3).alpha == 0.3
    with pytest.raises(ValueError, match="preset: unknown name"):
        jq.HParams.preset("seed999")


WALLS = """
.....
.##..
...#.
.#...
"""


@pytest.mark.parametrize("case", [
    dict(lam=0.0, exploration="epsilon_greedy", epsilon=0.4, schedule=("exponential", 0.05, 0.8, None)),
    dict(lam=0.8, exploration="epsilon_greedy", epsilon=0.3, schedule=("linear", 0.0, None, 6)),
    dict(lam=0.8, exploration="epsilon_greedy", epsilon=0.3, traces="accumulating"),
    dict(lam=0.7, exploration="epsilon_greedy", epsilon=0.3, cut=False),
    dict(lam=0.6, exploration="boltzmann", temperature=2.0, schedule=("exponential", 0.05, 0.7, None)),
    dict(lam=0.0, exploration="boltzmann", temperature=0.02),
], ids=["q-eps-exp", "watkins-eps-linear", "accumulating", "no-cut", "watkins-boltzmann-exp", "q-boltzmann"])
def test_trainer_equals_the_numpy_watkins_box(case):
    """jq.train against Sutton & Barto's Watkins Q(lambda) box written out in
    NumPy (tests/reference.py: its own grid world, hash32, samplers and
    schedules; nothing imported from jaxqnav), step for step on a static map
    where the environment draws no random numbers: the same episode lengths,
    returns and final table. lam = 0 is one-step Q-learning."""
    env = jq.GridWorld(jq.GridSpec(height=4, width=5, n_obstacles=0, connectivity=4, motion="static"))
    params = env.make_params(start=(0, 0), goal=(3, 4), obstacle_map=WALLS)
    kind, end, decay, decay_episodes = case.get("schedule", ("constant", None, None, None))
    traces, cut = case.get("traces", "replacing"), case.get("cut", True)
    hp_values = dict(alpha=0.5, gamma=0.9, lam=case["lam"], max_steps=30, exploration=case["exploration"],
                     traces=traces, trace_cut="watkins" if cut else "none")
    prefix = "epsilon" if case["exploration"] == "epsilon_greedy" else "temperature"
    hp_values[prefix] = case.get(prefix)
    hp_values[prefix + "_schedule"] = kind
    for name, value in (("_end", end), ("_decay", decay), ("_decay_episodes", decay_episodes)):
        if value is not None:
            hp_values[prefix + name] = value
    words = (np.uint32(0x2545F491), np.uint32(0x9E3779B9))
    key = rng.words_key(jnp.uint32(words[0]), jnp.uint32(words[1]))
    out = jq.train(env, params, jq.HParams(**hp_values), key, num_episodes=12)
    ref_env = RefGrid(4, 5, 0, "static", start=(0, 0), goal=(3, 4), obstacle_map=parse_ascii_map(WALLS))
    q, lengths, returns = watkins_q_lambda(
        ref_env, words, 12, alpha=0.5, gamma=0.9, lam=case["lam"], max_steps=30, exploration=case["exploration"],
        epsilon=case.get("epsilon", 0.1), temperature=case.get("temperature", 1.0), schedule=(kind, end, decay,
                                                                                               decay_episodes),
        traces=traces, cut=cut)
    assert np.array_equal(np.asarray(out.metrics["length"]), lengths)
    assert len(set(lengths.tolist())) > 2  # the runs learn: lengths change
    np.testing.assert_allclose(np.asarray(out.metrics["return"]), returns, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(out.q), q, rtol=1e-5, atol=1e-6)


def test_the_box_as_printed_chooses_the_next_action_before_the_update():
    """The box chooses a' from Q before the step's update; jaxqnav chooses each
    action at its own step from the current Q (seed 000's Steps 2-6, and what
    makes lam = 0 one-step Q-learning). The two orders part as soon as an
    update touches Q(s', .) (here: a collision, s' = s, in the first episode);
    this shows the reference's option is not idle."""
    ref_env = RefGrid(4, 5, 0, "static", start=(0, 0), goal=(3, 4), obstacle_map=parse_ascii_map(WALLS))
    words = (np.uint32(0x2545F491), np.uint32(0x9E3779B9))
    kw = dict(alpha=0.5, gamma=0.9, lam=0.8, max_steps=30, exploration="epsilon_greedy", epsilon=0.3)
    _, after, _ = watkins_q_lambda(ref_env, words, 12, **kw)
    _, before, _ = watkins_q_lambda(ref_env, words, 12, choose_before_update=True, **kw)
    assert not np.array_equal(after, before)


def test_record_episode_replays_training_and_reuses_its_program(teleport, monkeypatch):
    """Recording episodes 0, 3 and 5 is one compile (the episode is traced),
    and each recorded episode is that episode of train(): its length, and
    its last state on the goal exactly when it succeeded."""
    import chex
    from jaxqnav import training

    env, params = teleport
    chex.clear_trace_counter()
    monkeypatch.setattr(training, "_record_impl", chex.assert_max_traces(training._record_impl, n=1))
    training._compiled_record.cache_clear()
    hp = jq.HParams(alpha=0.5, epsilon=0.2, max_steps=40)
    key = jax.random.key(8)
    out = jq.train(env, params, hp, key, 6)
    for episode in (0, 3, 5):
        states, live = training.record_episode(env, params, hp, key, episode, 40)
        length = int(out.metrics["length"][episode])
        assert int(np.sum(np.asarray(live))) == length
        assert (int(states.cell[length - 1]) == 99) == bool(out.metrics["success"][episode])
    training._compiled_record.cache_clear()
    with pytest.raises(ValueError, match="episode: must be an integer >= 0"):
        training.record_episode(env, params, hp, key, -1, 40)
# ------------------------------------------------------------ track memory (seed 002)
def _static(rows, start, goal, connectivity=4):
    omap = parse_ascii_map("\n".join(rows))
    env = jq.GridWorld(jq.GridSpec(height=omap.shape[0], width=omap.shape[1], n_obstacles=0,
                                   connectivity=connectivity, motion="static"))
    return env, env.make_params(start=start, goal=goal, obstacle_map=omap)


@pytest.mark.parametrize("exploration", ["epsilon_greedy", "boltzmann"])
def test_track_memory_walks_a_corridor_without_turning_back(exploration):
    """A corridor of 6 cells above a wall: from every cell the moves are left
    (the track), up (off the grid: the robot's own, visited cell), right
    (fresh) and down (the wall: fresh until bumped once). A random walker
    that avoids revisits therefore never moves left: every episode is the 5
    moves right plus its bumps (without the memory it also walks back)."""
    env, params = _static(["......", "######"], (0, 0), (0, 5))
    for memory, exact in (("avoid_revisits", True), ("off", False)):
        hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=1.0, exploration=exploration, temperature=100.0,
                        max_steps=200, track_memory=memory)
        out = jq.train(env, params, hp, jax.random.key(0), 30)
        moves = np.asarray(out.metrics["length"]) - np.asarray(out.metrics["collisions"])
        if exact:
            assert (moves == 5).all() and np.asarray(out.metrics["collisions"]).max() <= 5
        else:
            assert (moves > 5).any()


def test_track_memory_remembers_a_bumped_wall():
    """2 x 2 with a wall at (0, 1): from the start the fresh moves are right (the
    wall) and down. A bump marks the wall, so each episode is [down, right]
    (2 steps) or [right: bump, down, right] (3 steps, 1 collision), never more."""
    env, params = _static(["s#", ".."], (0, 0), (1, 1))
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=1.0, max_steps=50, track_memory="avoid_revisits")
    out = jq.train(env, params, hp, jax.random.key(1), 200)
    length, cols = np.asarray(out.metrics["length"]), np.asarray(out.metrics["collisions"])
    assert set(length.tolist()) == {2, 3} and np.array_equal(cols, length - 2)
    assert 0.35 < (length == 3).mean() < 0.65  # the first move is a fair coin


@pytest.mark.slow
def test_track_memory_is_sweepable_and_a_cell_equals_its_run_alone():
    env, params = _static(["......", ".####.", "......"], (0, 0), (2, 5), connectivity=8)
    grid = {"track_memory": ["off", "avoid_revisits"]}
    base = jq.HParams(alpha=0.5, gamma=0.95, epsilon=0.5, max_steps=60)
    ds = jq.sweep(env, params, grid, 3, 8, hp=base, workers=0)
    for memory in grid["track_memory"]:
        for seed in range(3):
            alone = jq.train(env, params, base.replace(track_memory=memory), jq.seed_key(jax.random.key(0), seed), 8)
            cell = ds.sel(track_memory=memory, seed=seed)
            assert np.array_equal(cell["length"].values, np.asarray(alone.metrics["length"]))
    assert not np.array_equal(ds.sel(track_memory="off")["length"].values,
                              ds.sel(track_memory="avoid_revisits")["length"].values)


def test_track_memory_needs_cells():
    env, params = jq.make("StreetGraph-Irregular")
    hp = jq.HParams(track_memory="avoid_revisits")
    with pytest.raises(ValueError, match="track_memory: 'avoid_revisits' needs an env with cells"):
        jq.train(env, params, hp, jax.random.key(0), 2)
    with pytest.raises(ValueError, match="track_memory: 'avoid_revisits' needs an env with cells"):
        jq.sweep(env, params, {"alpha": [0.1, 0.2]}, 1, 2, hp=hp)


# ------------------------------------------------------------------ train_with_probe
@pytest.mark.slow
@pytest.mark.parametrize("extra", [{}, {"lam": 0.7}, {"track_memory": "avoid_revisits"}],
                         ids=["q_learning", "q_lambda", "track_memory"])
def test_train_with_probe_equals_train_after_every_episode(extra):
    """The probe after episode e sees the table of train(..., num_episodes=e),
    re-run from scratch for every e (independent of the probe loop)."""
    from jaxqnav.training import train_with_probe

    env, params = _static(["......", ".####.", "......"], (0, 0), (2, 5), connectivity=8)
    hp = jq.HParams(alpha=0.5, gamma=0.95, epsilon=0.3, max_steps=40, **extra)
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(2), s))(jnp.arange(2))
    out, probes = train_with_probe(env, params, hp, keys, 4, lambda q: (q, jnp.max(q)))
    tables, maxima = probes
    assert tables.shape == (2, 4, env.num_states, env.num_actions) and maxima.shape == (2, 4)
    for i in range(2):
        full = jq.train(env, params, hp, keys[i], 4)
        assert np.array_equal(np.asarray(out.q[i]), np.asarray(full.q))
        assert np.array_equal(np.asarray(out.q_mean[i]), np.asarray(full.q_mean))
        for k in out.metrics:
            assert np.array_equal(np.asarray(out.metrics[k][i]), np.asarray(full.metrics[k])), k
        for e in range(1, 5):
            assert np.array_equal(np.asarray(tables[i, e - 1]), np.asarray(jq.train(env, params, hp, keys[i], e).q))


def test_train_with_probe_bad_input():
    from jaxqnav.training import train_with_probe

    env, params = _static(["...", "..."], (0, 0), (1, 2))
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(0), s))(jnp.arange(3))
    with pytest.raises(ValueError, match=r"keys: expected one key per agent; got \(3,\) keys and HParams.alpha"):
        train_with_probe(env, params, jq.HParams(alpha=np.array([0.1, 0.2])), keys, 2, jnp.max)
    with pytest.raises(ValueError, match="num_episodes: must be an integer >= 1"):
        train_with_probe(env, params, jq.HParams(), keys, 0, jnp.max)
    with pytest.raises(ValueError, match="alpha: 0.0 is outside"):
        train_with_probe(env, params, jq.HParams(alpha=0.0), keys, 2, jnp.max)


@pytest.mark.parametrize("states, actions", [(20, 3), (300, 3), (100, 4), (20, 5), (9, 1)])
def test_average_table_rounds_the_product_on_its_own(states, actions):
    """training.average_table (the averaged table at the end of training) is q + lag * (1 /
    count) with the product rounded before the sum, on every table shape, inside jit and vmap
    as the trainer calls it: equal, bit for bit, to NumPy's float32 q + (lag * r). (XLA:CPU
    contracts a bare q + lag / count into a fused multiply-add on some shapes and not on
    others: with 3 actions two columns of three were fused.)"""
    from jaxqnav.training import average_table

    rs = np.random.default_rng(states * 10 + actions)
    q = rs.normal(size=(40, states, actions)).astype(np.float32)
    lag = rs.normal(size=(40, states, actions)).astype(np.float32)
    lag[:, ::3] = 0.0  # entries never changed after their first episode: q itself
    count = rs.integers(1, 31, 40).astype(np.float32)
    got = np.asarray(jax.jit(jax.vmap(average_table))(q, lag, count))
    recip = (np.float32(1.0) / count).astype(np.float32)[:, None, None]
    want = q + np.where(lag == 0, np.float32(0.0), (lag * recip).astype(np.float32))
    assert want.dtype == np.float32
    np.testing.assert_array_equal(got.view(np.uint32), want.view(np.uint32))
