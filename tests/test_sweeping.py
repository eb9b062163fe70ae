"""sweep(): labeled results, a cell equals the run alone, compile once,
chunking and device count do not change results, bad input."""

import chex
import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq

from jaxqnav import runner


@pytest.fixture(scope="module")
def small(teleport):
    env, params = teleport
    grid = {"alpha": [0.1, 0.5], "gamma": [0.9, 0.99], "epsilon": [0.1, 0.3], "max_steps": [20, 40]}
    ds = jq.sweep(env, params, grid=grid, num_seeds=6, num_episodes=15, keep_q=True)
    return env, params, grid, ds


def test_dataset_layout(small):
    env, params, grid, ds = small
    assert tuple(ds["length"].dims) == ("alpha", "gamma", "epsilon", "max_steps", "seed", "episode")
    assert ds["length"].shape == (2, 2, 2, 2, 6, 15)
    assert set(ds.data_vars) == {"return", "length", "success", "collisions", "q", "q_mean", "greedy_success",
                                 "greedy_success_mean"}
    assert ds["greedy_success"].dims == ("alpha", "gamma", "epsilon", "max_steps", "seed")
    assert tuple(ds["q"].dims[-2:]) == ("state", "action")
    assert list(ds["action"].values) == ["up", "down", "left", "right"]
    for name, values in grid.items():
        np.testing.assert_allclose(ds[name].values, values)
    assert ds.attrs["env"] == "TeleportGrid-10x10-v0"
    assert ds.attrs["seed_key"] == "jax.random.fold_in(root_key, seed)"
    assert ds["length"].sel(max_steps=20).max() <= 20


def test_cell_equals_the_same_run_alone(small):
    env, params, _, ds = small
    cell = ds.sel(alpha=0.5, gamma=0.9, epsilon=0.3, max_steps=40, seed=4)
    hp = jq.HParams(alpha=0.5, gamma=0.9, epsilon=0.3, max_steps=40)
    out = jq.train(env, params, hp, jq.seed_key(jax.random.key(0), 4), num_episodes=15)
    for k in ("return", "length", "success", "collisions"):
        assert np.array_equal(np.asarray(out.metrics[k]), cell[k].values), k
    assert np.array_equal(np.asarray(out.q), cell["q"].values)
    assert np.array_equal(np.asarray(out.q_mean), cell["q_mean"].values)


def test_seeds_differ(small):
    _, _, _, ds = small
    returns = ds["return"].sel(alpha=0.1, gamma=0.9, epsilon=0.3, max_steps=40).values
    assert len({tuple(row) for row in returns}) == returns.shape[0]


@pytest.mark.slow
def test_compiles_once_across_chunks_and_horizons(teleport, monkeypatch):
    env, params = teleport
    _count_traces(monkeypatch)
    per_agent = runner.bytes_per_agent(env, 7)
    ds = jq.sweep(env, params, grid={"alpha": [0.1, 0.3, 0.5], "max_steps": [10, 30]}, num_seeds=9,
                  num_episodes=7, memory_budget=per_agent * 9, tile=4)  # 6 chunks of 9 agents
    assert ds["length"].shape == (3, 2, 9, 7)
    runner.compiled_runner.cache_clear()


def _count_traces(monkeypatch):
    """Count the traces of the per-device program; ``chex.assert_max_traces``
    raises on a second one."""
    chex.clear_trace_counter()
    monkeypatch.setattr(runner, "device_batch", chex.assert_max_traces(runner.device_batch, n=1))
    runner.compiled_runner.cache_clear()
    jax.clear_caches()


# The issue's sweep, measured to compile 3 times before BatchPlan: a grid that
# mixes exploration kinds and lambda, chunks that cut through configurations
# (so each chunk alone would select other code paths) and a ragged last chunk.
# Run in full by hand (1,250 seeds, chunk_agents=2048: one trace); here the
# same shape at 1/50 the size: 8 configurations x 25 seeds, chunks of 41
# (4 full, the last of 36) and 2 episodes.
ISSUE_GRID = {"alpha": [0.1, 0.5], "exploration": ["epsilon_greedy", "boltzmann"], "lam": [0.0, 0.5]}


@pytest.mark.slow
def test_a_mixed_ragged_sweep_and_its_resume_compile_once(teleport, monkeypatch, tmp_path):
    env, params = teleport
    _count_traces(monkeypatch)
    hp = jq.HParams(max_steps=5)
    kw = dict(num_seeds=25, num_episodes=2, hp=hp, chunk_agents=41, workers=0)
    whole = jq.sweep(env, params, ISSUE_GRID, out=tmp_path / "s", **kw)
    # interrupted before the last chunk: alone, its 36 agents (alpha 0.5,
    # Boltzmann only) would select other code paths and another call size,
    # but the resumed run reuses the program
    for suffix in ("", ".sha256"):
        (tmp_path / "s" / "chunks" / ("chunk-00004.nc" + suffix)).unlink()
    resumed = jq.sweep(env, params, ISSUE_GRID, out=tmp_path / "s", **kw)
    assert resumed.identical(whole)
    runner.compiled_runner.cache_clear()


def test_blocks_inside_chunks_share_one_plan(teleport, monkeypatch):
    from jaxqnav import sweeping

    env, params = teleport
    plans = []
    real = sweeping._run_planned

    def spy(*args):
        plans.append(args[8])
        return real(*args)

    monkeypatch.setattr(sweeping, "_run_planned", spy)
    monkeypatch.setattr(sweeping, "PROGRESS_MIN_AGENTS", 5)  # chunks 23, 23, 14 run as 4, 4, 2 blocks
    monkeypatch.setattr(sweeping, "NATIVE_PROGRESS_MIN_AGENTS", 5)  # (the native kernel's, under "auto")
    jq.sweep(env, params, {"alpha": [0.1, 0.2, 0.3]}, num_seeds=20, num_episodes=2, chunk_agents=23,
             hp=jq.HParams(max_steps=5), workers=0)
    assert len(plans) == 10 and len(set(plans)) == 1
    plan = plans[0]  # one call holds the largest block (6 agents), padded to a whole number of tiles
    assert plan.call_agents % (plan.n_devices * plan.tile) == 0 and plan.call_agents >= 6


GRID_2x2 = {"alpha": [0.2, 0.4], "max_steps": [15, 30]}


@pytest.fixture(scope="module")
def whole_2x2(teleport):
    env, params = teleport
    return jq.sweep(env, params, grid=GRID_2x2, num_seeds=10, num_episodes=12, workers=0)


def test_chunking_and_tiles_do_not_change_results(teleport, whole_2x2):
    env, params = teleport
    per_agent = runner.bytes_per_agent(env, 12)
    chunked = jq.sweep(env, params, grid=GRID_2x2, num_seeds=10, num_episodes=12, memory_budget=per_agent * 6,
                       tile=3, workers=0)
    for k in ("return", "length", "success", "collisions"):
        assert np.array_equal(whole_2x2[k].values, chunked[k].values), k


def test_device_count_does_not_change_results(teleport, whole_2x2):
    if len(jax.local_devices()) < 2:
        pytest.skip("one JAX device: the default run already uses devices=1, there is nothing to compare")
    env, params = teleport
    one_device = jq.sweep(env, params, grid=GRID_2x2, num_seeds=10, num_episodes=12, devices=1, tile=7, workers=0)
    for k in ("return", "length", "success", "collisions"):
        assert np.array_equal(whole_2x2[k].values, one_device[k].values), k


def test_sweep_exploration_kinds_and_env_params(teleport):
    env, params = teleport
    ds = jq.sweep(env, params, grid={"exploration": ["epsilon_greedy", "boltzmann"], "reward_step": [-0.01, -0.05]},
                  num_seeds=3, num_episodes=5, hp=jq.HParams(temperature=0.5))
    assert list(ds["exploration"].values) == ["epsilon_greedy", "boltzmann"]
    cell = ds.sel(exploration="boltzmann", reward_step=-0.05, seed=1)
    _, p2 = jq.make("TeleportGrid-10x10", reward_step=-0.05)
    out = jq.train(env, p2, jq.HParams(temperature=0.5, exploration="boltzmann"),
                   jq.seed_key(jax.random.key(0), 1), 5)
    assert np.array_equal(np.asarray(out.metrics["length"]), cell["length"].values)
    np.testing.assert_allclose(np.asarray(out.metrics["return"]), cell["return"].values, rtol=1e-6)


@pytest.mark.parametrize(
    "grid, message",
    [
        ({"lr": [0.1]}, "unknown key 'lr'"),
        ({"alpha": []}, "empty"),
        ({"alpha": ["fast"]}, "must be numbers"),
        ({"alpha": 0.1}, "must be a list"),
        ({"alpha": [0.1, 0.1]}, "repeat"),
        ({"alpha": [0.0, 0.5]}, r"grid\['alpha'\]: alpha: 0.0 is outside the allowed range \(0, 1\]"),
        ({"max_steps": [10, 2.5]}, "max_steps: 2.5 is outside"),
        ({"exploration": ["greedy"]}, "unknown kind 'greedy'"),
        ({"exploration": ["boltzmann", "epsilon_greedy", "boltzmann"]}, r"grid\['exploration'\]: values repeat"),
        ({"traces": [0, 1]}, "unknown kind 0"),
        ({"reward_diagonal_step": [-0.1, -0.2]}, r"grid\['reward_diagonal_step'\]: TeleportGrid-10x10-v0 never reads"),
        ({"move_probability": [1.5]}, "move_probability"),
    ],
)
def test_bad_grid(teleport, grid, message):
    env, params = teleport
    with pytest.raises(ValueError, match=message):
        jq.sweep(env, params, grid=grid, num_seeds=2, num_episodes=2)


def test_bad_sizes(teleport):
    env, params = teleport
    with pytest.raises(ValueError, match="num_seeds: must be an integer >= 1"):
        jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=0, num_episodes=2)
    with pytest.raises(ValueError, match="num_episodes: must be an integer >= 1"):
        jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=2, num_episodes=0)
    with pytest.raises(ValueError, match="memory_budget: .* less than one agent"):
        jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=2, num_episodes=2, memory_budget=10)


def test_episode_limits_give_prefixes_of_the_same_run(teleport):
    env, params = teleport
    hp = jq.HParams(max_steps=30)
    stacked = jq.HParams(**{f: np.full(4, getattr(hp, f)) for f in hp.__dataclass_fields__})
    key = jq.seed_key(jax.random.key(0), 3)
    keys = jax.numpy.stack([key] * 4)
    out = jq.run_batch(env, params, stacked, keys, 12, episode_limits=np.array([12, 5, 1, 0]))
    full = jq.train(env, params, hp, key, 12)
    assert np.array_equal(out["length"][0], np.asarray(full.metrics["length"]))
    assert np.array_equal(out["length"][1][:5], np.asarray(full.metrics["length"])[:5])
    assert np.all(out["length"][1][5:] == 0) and np.all(out["length"][3] == 0)
    five = jq.train(env, params, hp, key, 5)
    np.testing.assert_array_equal(out["q"][1], np.asarray(five.q))
    np.testing.assert_allclose(out["q_mean"][1], np.asarray(five.q_mean), rtol=1e-6)
    with pytest.raises(ValueError, match="episode_limits"):
        jq.run_batch(env, params, stacked, keys, 12, episode_limits=np.array([13, 1, 1, 1]))


def test_worker_processes_give_identical_results(teleport):
    env, params = teleport
    grid = {"alpha": [0.2, 0.4], "max_steps": [15, 30]}
    local = jq.sweep(env, params, grid=grid, num_seeds=10, num_episodes=12, workers=0, keep_q=True)
    pooled = jq.sweep(env, params, grid=grid, num_seeds=10, num_episodes=12, workers=2, keep_q=True)
    for k in ("return", "length", "success", "collisions", "q", "q_mean"):
        assert np.array_equal(local[k].values, pooled[k].values), k


def test_run_batch_validates_every_row_of_swept_params(static20):
    env, params = static20
    hp = jq.HParams(**{f: np.full(4, getattr(jq.HParams(max_steps=5), f)) for f in jq.HParams.__dataclass_fields__})
    keys = jax.random.split(jax.random.key(0), 4)
    goals = np.array([[18, 19], [0, 5], [4, 5], [18, 19]])  # (4, 5) is a wall of STATIC_20X20
    with pytest.raises(ValueError, match=r"swept_params: agent 2: goal: \(4, 5\) is on a static obstacle"):
        jq.run_batch(env, params, hp, keys, 2, swept_params={"goal": goals})
    with pytest.raises(ValueError, match=r"swept_params: agent 1: goal: must differ from start"):
        jq.run_batch(env, params, hp, keys, 2, swept_params={"goal": np.array([[18, 19], [0, 1]] * 2)})
    with pytest.raises(ValueError, match=r"swept_params: agent 0: reward_step: must be finite"):
        jq.run_batch(env, params, hp, keys, 2, swept_params={"reward_step": np.full(4, np.inf, np.float32)})
    with pytest.raises(ValueError, match=r"swept_params: agent 0: goal: must be a \(row, col\) pair"):
        jq.run_batch(env, params, hp, keys, 2, swept_params={"goal": np.zeros(4, np.int32)})
    with pytest.raises(ValueError, match="swept_params: unknown field 'speed'"):
        jq.run_batch(env, params, hp, keys, 2, swept_params={"speed": np.zeros(4)})
    teleport_env, teleport_params = jq.make("TeleportGrid-10x10")
    with pytest.raises(ValueError, match=r"swept_params\['obstacle_map'\]: TeleportGrid-10x10-v0 never reads"):
        jq.run_batch(teleport_env, teleport_params, hp, keys, 2,
                     swept_params={"obstacle_map": np.zeros((4, 10, 10), bool)})


def test_a_swept_field_the_env_never_reads_is_refused():
    """Each is accepted by make, but the spec never reads it: a sweep over it
    would label copies of one run as different results."""
    cases = [("TeleportGrid-10x10", {}, "reward_diagonal_step"),            # 4-connected
             ("StaticGrid-20x20", {}, "move_probability"),                  # nothing moves
             ("TeleportGrid-10x10", {"obstacle_sampling": "marginal"}, "move_probability")]  # must be 1, unread
    for env_id, spec, name in cases:
        env, params = jq.make(env_id, **spec)
        with pytest.raises(ValueError, match=rf"grid\['{name}'\]: {env_id}-v0 never reads '{name}'"):
            jq.sweep(env, params, {name: [0.5, 1.0] if name == "move_probability" else [-0.1, -0.2]},
                     num_seeds=2, num_episodes=2)
    env, params = jq.make("StaticGrid-20x20")  # 8-connected: the diagonal reward is read
    ds = jq.sweep(env, params, {"reward_diagonal_step": [-0.1, -0.2]}, num_seeds=1, num_episodes=1,
                  hp=jq.HParams(max_steps=3))
    assert ds.sizes["reward_diagonal_step"] == 2


def test_bad_workers(teleport):
    env, params = teleport
    for bad in (-1, "many", 1.5):
        with pytest.raises(ValueError, match="workers"):
            jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=2, num_episodes=2, workers=bad)


@pytest.mark.slow
def test_any_scalar_env_param_can_be_swept_and_is_validated():
    from jaxqnav.sweeping import sweepable_params

    env, params = jq.make("PointRobot-Goal-30")
    assert {"r0", "step_length", "d_safe", "reward_collision"} <= set(sweepable_params(params))
    assert "centers" not in sweepable_params(params)
    hp = jq.HParams.preset("seed000", max_steps=40)
    ds = jq.sweep(env, params, grid={"step_length": [0.5, 1.5]}, num_seeds=2, num_episodes=2, hp=hp)
    alone = jq.sweep(env, params.replace(step_length=jnp.float32(1.5)), grid={"lam": [float(hp.lam)]},
                     num_seeds=2, num_episodes=2, hp=hp)
    assert np.array_equal(ds["return"].sel(step_length=1.5).values, alone["return"].isel(lam=0).values)
    with pytest.raises(ValueError, match=r"grid\['step_length'\] = -1.0: .*step_length"):
        jq.sweep(env, params, grid={"step_length": [1.0, -1.0]}, num_seeds=2, num_episodes=2, hp=hp)
    with pytest.raises(ValueError, match=r"grid: unknown key 'centers'"):
        jq.sweep(env, params, grid={"centers": [0.0]}, num_seeds=2, num_episodes=2, hp=hp)


@pytest.mark.slow
@pytest.mark.parametrize("lam", [0.0, 0.7])
def test_snapshots_record_the_tables_at_each_budget_of_one_run(teleport, lam):
    """One run with snapshots (3, 7, 12) gives, at each budget e, the table
    after e episodes and the plain mean of the tables after episodes 1..e,
    both computed here from runs stopped after 1, 2, ..., 12 episodes."""
    env, params = teleport
    hp = jq.HParams(max_steps=30, alpha=0.3, lam=lam)
    key = jq.seed_key(jax.random.key(0), 5)
    episodes, budgets = 12, (3, 7, 12)

    def batch(n):
        return jq.HParams(**{f: np.full(n, getattr(hp, f)) for f in hp.__dataclass_fields__}), jnp.stack([key] * n)

    prefixes = jq.run_batch(env, params, *batch(episodes), episodes, episode_limits=np.arange(1, episodes + 1))
    snap = jq.run_batch(env, params, *batch(2), episodes, snapshots=budgets, episode_limits=np.array([12, 5]))
    assert snap["q_snapshots"].shape == (2, 3, env.num_states, env.num_actions)
    for j, e in enumerate(budgets):
        np.testing.assert_allclose(snap["q_snapshots"][0, j], prefixes["q"][e - 1], rtol=1e-5, atol=1e-7)
        direct_mean = prefixes["q"][:e].mean(axis=0)
        np.testing.assert_allclose(snap["q_mean_snapshots"][0, j], direct_mean, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(snap["q"][0], prefixes["q"][-1], rtol=1e-5, atol=1e-7)
    # an agent stopped after 5 episodes keeps its final tables at the budgets 7 and 12
    np.testing.assert_allclose(snap["q_snapshots"][1, 0], prefixes["q"][2], rtol=1e-5, atol=1e-7)
    for j in (1, 2):
        np.testing.assert_allclose(snap["q_snapshots"][1, j], prefixes["q"][4], rtol=1e-5, atol=1e-7)
        np.testing.assert_allclose(snap["q_mean_snapshots"][1, j], prefixes["q"][:5].mean(axis=0), rtol=1e-5,
                                   atol=1e-6)
    assert np.array_equal(snap["length"][0], prefixes["length"][-1])


def test_bad_snapshots(teleport):
    env, params = teleport
    stacked = jq.HParams(**{f: np.full(2, getattr(jq.HParams(), f)) for f in jq.HParams.__dataclass_fields__})
    keys = jnp.stack([jax.random.key(0)] * 2)
    for bad in ([], [5, 3], [3, 3], [0, 4], [4, 11], [2.5], "10"):
        with pytest.raises(ValueError, match="snapshots: expected"):
            jq.run_batch(env, params, stacked, keys, 10, snapshots=bad)


def test_test_phase_is_the_exact_greedy_success_of_each_table(small):
    """greedy_success[_mean] of every agent equals the DP of the greedy policy of
    its kept table (planning.success_probability_policy), within its own T."""
    from jaxqnav import planning

    env, params, grid, ds = small
    assert ds["greedy_success"].attrs["method"].startswith("exact")
    model = planning.cell_model(env, params)
    for t in grid["max_steps"]:
        for var, table in (("greedy_success", "q"), ("greedy_success_mean", "q_mean")):
            q = ds[table].sel(max_steps=t).values.reshape((-1,) + ds[table].shape[-2:])
            expected = jax.jit(jax.vmap(lambda qq: planning.success_probability_policy(
                model, planning.greedy_policy_matrix(qq), t)[0]))(jnp.asarray(q))
            np.testing.assert_allclose(ds[var].sel(max_steps=t).values.ravel(), np.asarray(expected), atol=1e-6)


def test_test_phase_without_q_and_off():
    from jaxqnav import planning

    env = jq.GridWorld(jq.GridSpec(height=4, width=4, n_obstacles=2, motion="teleport"), name="Tiny4")
    params = env.make_params(start=(0, 0), goal=(3, 3))
    grid = {"alpha": [0.3], "max_steps": [8]}
    kept = jq.sweep(env, params, grid=grid, num_seeds=8, num_episodes=20, keep_q=True)
    plain = jq.sweep(env, params, grid=grid, num_seeds=8, num_episodes=20)
    model = planning.cell_model(env, params)
    q = jnp.asarray(kept["q_mean"].values.reshape(8, 16, 4))
    expected = jax.vmap(lambda qq: planning.success_probability_policy(model, planning.greedy_policy_matrix(qq),
                                                                       8)[0])(q)
    np.testing.assert_allclose(kept["greedy_success_mean"].values.ravel(), np.asarray(expected), atol=1e-6)
    values = kept["greedy_success_mean"].values
    assert values.min() < 0.5 < values.max()  # learned and unlearned agents: the values differ
    assert "q" not in plain and "q_mean" not in plain
    for var in ("greedy_success", "greedy_success_mean"):
        np.testing.assert_array_equal(plain[var].values, kept[var].values)
    off = jq.sweep(env, params, grid=grid, num_seeds=8, num_episodes=20, greedy_success=False)
    assert "greedy_success" not in off and np.array_equal(off["length"].values, plain["length"].values)
    with pytest.raises(ValueError, match="greedy_trials: must be an integer >= 1"):
        jq.sweep(env, params, grid=grid, num_seeds=3, num_episodes=6, greedy_trials=0)


@pytest.mark.slow
def test_test_phase_by_monte_carlo_where_no_cell_model_applies():
    """WanderGrid (obstacles persist): greedy success by Monte Carlo, agent i's
    trials keyed by fold_in(hash32(seed key), 0xFFFFFFFE): equal to
    jq.evaluate with that key, and the same agent alone gives the same value."""
    from jaxqnav import rng
    from jaxqnav.greedy_success import TEST_KEY_TAG

    env, params = jq.make("WanderGrid-10x10", height=4, width=4, n_obstacles=1)
    ds = jq.sweep(env, params, grid={"max_steps": [15]}, num_seeds=3, num_episodes=30, keep_q=True, greedy_trials=40)
    assert ds["greedy_success"].attrs["method"].startswith("monte carlo: the fraction of 40 greedy episodes")
    for s in range(3):
        words = rng.key_words(jq.seed_key(jax.random.key(0), s))
        key = rng.words_key(*rng.fold_words(*words, TEST_KEY_TAG))
        for var, table in (("greedy_success", "q"), ("greedy_success_mean", "q_mean")):
            q = jnp.asarray(ds[table].isel(max_steps=0, seed=s).values)
            expected = float(jq.evaluate(env, params, q, key, 40, 15).success)
            assert float(ds[var].isel(max_steps=0, seed=s)) == pytest.approx(expected, abs=1e-6)
    alone = jq.sweep(env, params, grid={"max_steps": [15]}, num_seeds=1, num_episodes=30, greedy_trials=40)
    for var in ("greedy_success", "greedy_success_mean"):
        assert float(alone[var].isel(max_steps=0, seed=0)) == float(ds[var].isel(max_steps=0, seed=0))
    assert len(np.unique(ds["greedy_success"].values)) > 1


@pytest.mark.parametrize("world", ["exact grid", "exact tabular", "monte carlo"])
def test_the_test_phase_compiles_once_per_sweep(world, monkeypatch):
    """2 alphas x 3 horizons x 7 seeds = 42 agents in chunks of 17: each chunk
    holds groups of several horizons and sizes (once 7 traces); one now, on
    each of the three paths of the test phase."""
    from jaxqnav import greedy_success, planning
    from jaxqnav.envs import frozen_lake

    env, params = {"exact grid": lambda: jq.make("TeleportGrid-10x10"), "exact tabular": frozen_lake,
                   "monte carlo": lambda: jq.make("WanderGrid-10x10")}[world]()
    traced = {"exact grid": "greedy_success_probability", "exact tabular": "_exact_tabular_tile",
              "monte carlo": "_evaluate_impl"}[world]
    chex.clear_trace_counter()
    monkeypatch.setattr(greedy_success, traced, chex.assert_max_traces(getattr(greedy_success, traced), n=1))
    caches = (greedy_success._exact_fn, greedy_success._exact_tabular_fn, greedy_success._monte_carlo_fn)
    for cache in caches:
        cache.cache_clear()
    try:
        ds = jq.sweep(env, params, {"alpha": [0.1, 0.5], "max_steps": [5, 10, 20]}, num_seeds=7, num_episodes=3,
                      chunk_agents=17, workers=0, keep_q=True, greedy_trials=8)
    finally:
        for cache in caches:
            cache.cache_clear()
    assert ds.sizes["seed"] == 7
    if world == "monte carlo":
        return
    # each agent's value is the planner's, at its own horizon
    model = planning.cell_model(env, params)
    weights = np.asarray(planning.start_distribution(env, params))
    for alpha, t, seed in ((0.1, 5, 0), (0.5, 20, 6), (0.5, 10, 3)):
        cell = ds.sel(alpha=alpha, max_steps=t, seed=seed)
        for table, name in (("q", "greedy_success"), ("q_mean", "greedy_success_mean")):
            p = planning.success_probability_policy(
                model, planning.greedy_policy_matrix(jnp.asarray(cell[table].values)), t)
            assert float(cell[name]) == pytest.approx(float(weights @ np.asarray(p)), abs=1e-6)


@pytest.mark.parametrize("grid, base, field", [
    ({"temperature": [0.5, 1.0]}, {}, "temperature"),
    ({"temperature_schedule": ["constant", "exponential"]}, {}, "temperature_schedule"),
    ({"epsilon_decay": [0.9, 0.99]}, {}, "epsilon_decay"),
    ({"epsilon_decay_episodes": [10, 20]}, {"epsilon_schedule": "exponential"}, "epsilon_decay_episodes"),
    ({"temperature_decay": [0.9, 0.99]}, {"exploration": "boltzmann"}, "temperature_decay"),
])
def test_a_grid_over_a_field_no_configuration_reads_is_refused(grid, base, field):
    """temperature under epsilon-greedy, a schedule's decay under a constant schedule (or the
    linear schedule's length under an exponential one): every value would be the same run."""
    env, params = jq.make("TeleportGrid-10x10")
    with pytest.raises(ValueError, match=f"grid\\['{field}'\\]: no configuration reads it"):
        jq.sweep(env, params, grid, num_seeds=2, num_episodes=2, hp=jq.HParams(**base))


def test_a_grid_over_a_field_some_configuration_reads_runs():
    """Where one configuration's kinds read the field, the grid runs (and the values differ)."""
    env, params = jq.make("TeleportGrid-10x10")
    ds = jq.sweep(env, params, {"exploration": ["epsilon_greedy", "boltzmann"], "temperature": [0.05, 5.0]},
                  num_seeds=2, num_episodes=3, hp=jq.HParams(max_steps=30), greedy_success=False)
    boltzmann = ds["return"].sel(exploration="boltzmann")
    assert not np.array_equal(boltzmann.sel(temperature=0.05).values, boltzmann.sel(temperature=5.0).values)
    ds = jq.sweep(env, params, {"epsilon_decay": [0.5, 0.99]}, num_seeds=2, num_episodes=3,
                  hp=jq.HParams(max_steps=30, epsilon=1.0, epsilon_schedule="exponential"), greedy_success=False)
    assert ds.sizes["epsilon_decay"] == 2
