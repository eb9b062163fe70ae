"""The environment contract (jaxqnav.envs.contract), checked on every registered id:
shapes and dtypes, observations in range, same key same result, jit and vmap
over params, used_params, step_autoreset = step then reset, validate_params."""

import functools

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav.envs import AutoResetOutput, Environment, ResetOutput, StepInfo, StepOutput
from jaxqnav.envs.contract import check_environment, params_fields, used_params

# Every registered id, and a tabular MDP (jaxqnav.envs.tabular_mdp builds
# worlds that are not in the registry): FrozenLake 4x4, slippery.
IDS = sorted(jq.registered()) + ["tabular_mdp:FrozenLake-4x4"]


@functools.lru_cache(maxsize=None)
def _made(env_id):
    if env_id == "tabular_mdp:FrozenLake-4x4":
        from jaxqnav.envs import frozen_lake

        return frozen_lake()
    return jq.make(env_id)


def _scalar_float_fields(params, names):
    return [n for n in names
            if np.ndim(getattr(params, n)) == 0 and np.issubdtype(np.asarray(getattr(params, n)).dtype, np.floating)]


def _float_fields(params, names):
    """The scalar float fields among ``names``, or, where there are none (a
    tabular MDP has only arrays), every float field."""
    floats = [n for n in names if np.issubdtype(np.asarray(getattr(params, n)).dtype, np.floating)]
    return _scalar_float_fields(params, names) or sorted(floats)


def _keys(i):
    key = jax.random.fold_in(jax.random.key(17), i)
    return jax.random.fold_in(key, 0), jax.random.fold_in(key, 1), jax.random.fold_in(key, 2)


def _transition(env, params, i):
    """reset, one step and one fused step of env under keys named by i (traced)."""
    k_reset, k_step, k_next = _keys(i)
    action = (i % env.num_actions).astype(jnp.int32)
    first = env.reset(k_reset, params)
    stepped = env.step(k_step, first.state, action, params)
    fused = env.step_autoreset(k_step, k_next, first.state, action, params, i % 2 == 0) \
        if hasattr(env, "step_autoreset") else None
    return first, stepped, fused


@functools.lru_cache(maxsize=None)
def _run(env_id):
    env, _ = _made(env_id)
    return jax.jit(functools.partial(_transition, env))




def _equal(a, b):
    return all(np.array_equal(np.asarray(x), np.asarray(y), equal_nan=True)
               for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)))


def _close(a, b):
    for x, y in zip(jax.tree.leaves(a), jax.tree.leaves(b)):
        x, y = np.asarray(x), np.asarray(y)
        if np.issubdtype(x.dtype, np.floating):
            np.testing.assert_allclose(x, y, rtol=1e-5, atol=1e-5)
        elif not np.array_equal(x, y):
            return False
    return True


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_registered_env_satisfies_the_contract(env_id):
    env, params = _made(env_id)
    assert isinstance(env, Environment)
    hash(env)  # a compile-time constant and cache key
    assert len(env.action_names) == env.num_actions >= 1 and env.num_states >= 1
    assert used_params(env, params) <= set(params_fields(params))
    env.validate_params(params)  # the registered params are valid

    run = _run(env_id)
    for i in range(3):
        first, stepped, fused = run(params, jnp.int32(i))
        assert isinstance(first, ResetOutput) and isinstance(stepped, StepOutput)
        assert isinstance(stepped.info, StepInfo)
        for obs in (first.obs, stepped.obs):
            assert obs.shape == () and obs.dtype == jnp.int32
            assert 0 <= int(obs) < env.num_states
        assert stepped.reward.shape == () and stepped.reward.dtype == jnp.float32
        for flag in (stepped.terminated, stepped.truncated, stepped.info.collision, stepped.info.success):
            assert flag.shape == () and flag.dtype == jnp.bool_
        assert not bool(stepped.truncated)  # the horizon belongs to the caller
        # same key, same result (nothing random outside the keys)
        assert _equal(run(params, jnp.int32(i)), (first, stepped, fused))
        if fused is not None:
            # step_autoreset: the step's outputs, then the next episode's start
            # where it ended (the state may carry what a world counts across
            # episodes, e.g. the street graph's episode index: its own tests)
            assert isinstance(fused, AutoResetOutput)
            _, _, k_next = _keys(i)
            done = bool(stepped.terminated) or i % 2 == 0
            assert _close(fused.next_obs, env.reset(k_next, params).obs if done else stepped.obs)
            assert jax.tree.structure(fused.next_state) == jax.tree.structure(stepped.state)
            assert _close((fused.obs, fused.reward, fused.terminated, fused.info),
                          (stepped.obs, stepped.reward, stepped.terminated, stepped.info))


@pytest.mark.slow
@pytest.mark.parametrize("env_id", IDS)
def test_jit_and_vmap_over_params(env_id):
    """Under jit, a batch of two params (a read scalar field changed) gives,
    row by row, the unbatched results (floats to rounding: XLA may fuse a
    batched program differently)."""
    env, params = _made(env_id)
    field = sorted(_float_fields(params, used_params(env, params)))[0]
    value = np.asarray(getattr(params, field)) * 0.5 + 0.25
    other = params.replace(**{field: jnp.asarray(value, jnp.float32)})
    env.validate_params(other)
    batch = jax.tree.map(lambda a, b: jnp.stack([jnp.asarray(a), jnp.asarray(b)]), params, other)
    batched = jax.jit(jax.vmap(lambda p: _transition(env, p, jnp.int32(1))))(batch)
    for row, p in enumerate((params, other)):
        assert _close(jax.tree.map(lambda x: x[row], batched), _run(env_id)(p, jnp.int32(1))), (field, row)


@pytest.mark.parametrize("env_id", IDS)
def test_validate_params_names_the_field(env_id):
    env, params = _made(env_id)
    fields = _float_fields(params, params_fields(params))
    assert fields
    for field in fields:
        bad = np.full(np.shape(getattr(params, field)), np.inf, np.float32)
        with pytest.raises(ValueError, match=f"^{field}: "):
            env.validate_params(params.replace(**{field: jnp.asarray(bad)}))


def test_what_is_not_an_environment_is_refused_by_name():
    with pytest.raises(TypeError, match=r"env: expected an environment .* lacking \['name', 'spec'"):
        check_environment(object())
    env, params = _made("TeleportGrid-10x10")
    with pytest.raises(TypeError, match="env: expected an environment"):
        jq.train(params, params, jq.HParams(), jax.random.key(0), 2)
    with pytest.raises(TypeError, match="env: expected an environment"):
        jq.evaluate("TeleportGrid-10x10", params, jnp.zeros((100, 4)), jax.random.key(0), 2, 5)


_GRID_ALWAYS = {"start", "goal", "reward_goal", "reward_collision", "reward_step"}


@pytest.mark.parametrize("spec, expected", [
    # a static map reads its walls; 4-connected, so no diagonal reward
    (dict(motion="static", n_obstacles=0), _GRID_ALWAYS | {"obstacle_map"}),
    (dict(motion="static", n_obstacles=0, connectivity=8), _GRID_ALWAYS | {"obstacle_map", "reward_diagonal_step"}),
    # full teleport sampling moves a layout with move_probability; no walls unless asked
    (dict(motion="teleport", n_obstacles=3), _GRID_ALWAYS | {"move_probability"}),
    (dict(motion="teleport", n_obstacles=3, walls=True), _GRID_ALWAYS | {"move_probability", "obstacle_map"}),
    # marginal sampling requires move_probability 1 and never reads it
    (dict(motion="teleport", n_obstacles=3, obstacle_sampling="marginal"), _GRID_ALWAYS),
    # wandering obstacles start on obstacle_start and move with move_probability
    (dict(motion="wander", n_obstacles=2), _GRID_ALWAYS | {"obstacle_start", "move_probability"}),
])
def test_used_params_of_grid_specs_by_hand(spec, expected):
    env = jq.GridWorld(jq.GridSpec(height=4, width=5, **spec))
    assert used_params(env, env.default_params()) == expected


def test_used_params_of_the_street_graph_and_a_tabular_mdp():
    env, params = jq.make("StreetGraph-Irregular")
    reads = used_params(env, params)
    # without a goal schedule the period is never read; with one it is
    assert "goal_period" not in reads and {"goal", "start", "xy", "next_goals"} <= reads
    moving = params.replace(next_goals=jnp.array([9, 25], jnp.int32), goal_period=jnp.int32(10))
    assert {"goal_period", "next_goals"} <= used_params(env, moving)
    env, params = _made("tabular_mdp:FrozenLake-4x4")
    assert used_params(env, params) == set(params_fields(params))


def test_a_sweep_over_a_field_the_street_graph_never_reads_is_refused():
    env, params = jq.make("StreetGraph-Irregular")
    with pytest.raises(ValueError, match="never reads 'goal_period'"):
        jq.sweep(env, params, grid={"goal_period": [0, 5]}, num_seeds=1, num_episodes=2)


def test_capabilities_are_declared_by_protocol():
    from jaxqnav.envs.contract import capabilities

    expected = {"TeleportGrid-10x10": {"exact_model", "track_memory", "rollout"},
                "StaticGrid-20x20": {"exact_model", "track_memory", "rollout"},
                "WanderGrid-10x10": {"exact_model", "track_memory", "rollout"},
                "PointRobot-Goal-30": set(), "PointRobot-Lidar": set(), "StreetGraph-Irregular": set(),
                "tabular_mdp:FrozenLake-4x4": {"exact_model"}}
    for env_id, caps in expected.items():
        env, params = _made(env_id)
        assert capabilities(env) == caps, env_id
    # declaring the model is not having it for every spec: wandering obstacles persist
    env, params = _made("WanderGrid-10x10")
    assert not jq.planning.has_exact_model(env, params)
    with pytest.raises(ValueError, match="motion: 'wander'"):
        jq.planning.cell_model(env, params)
    env, params = _made("TeleportGrid-10x10")
    assert jq.planning.has_exact_model(env, params)
    assert not jq.planning.has_exact_model(env, params.replace(move_probability=jnp.float32(0.5)))
    robot, robot_params = _made("PointRobot-Goal-30")
    with pytest.raises(TypeError, match="declares no exact model"):
        jq.planning.cell_model(robot, robot_params)
