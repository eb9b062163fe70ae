"""jaxqnav.backends: which trainer runs a batch, and that the choice changes no
bit of any result (train, run_batch, sweep, success_heatmap), with the
refusals of backend="native" naming the field."""

import numpy as np
import jax
import jax.numpy as jnp
import pytest

import jaxqnav as jq
from jaxqnav import backends
from jaxqnav.hparams import HParams, variant_of

NATIVE, WHY = backends.native_status()
needs_native = pytest.mark.skipif(not NATIVE, reason=f"native kernel unavailable: {WHY}")


def _bits(x):
    x = np.asarray(x)
    return x.view(np.uint32) if x.dtype == np.float32 else x


def _same(a: dict, b: dict):
    assert set(a) == set(b)
    for k in a:
        assert np.array_equal(_bits(a[k]), _bits(b[k])), k


@needs_native
@pytest.mark.parametrize("name, overrides", [
    ("TeleportGrid-10x10", {}),
    ("TeleportGrid-10x10", dict(obstacle_overlap=True)),
    ("TeleportGrid-10x10", dict(obstacle_sampling="marginal")),
    ("TeleportGrid-10x10", dict(obstacle_sampling="marginal", obstacle_overlap=True)),
    ("StaticGrid-20x20", dict(connectivity=4)),
    ("StaticGrid-20x20", {}),  # seed 002's world: 8-connected
])
def test_train_is_the_same_bits_on_both_backends(name, overrides):
    env, params = jq.make(name, **overrides)
    hp = jq.HParams(alpha=0.3, gamma=0.9, epsilon=0.2, max_steps=60, q_init_low=0.1, q_init_high=0.1)
    a = jq.train(env, params, hp, jax.random.key(4), 25, backend="jax")
    b = jq.train(env, params, hp, jax.random.key(4), 25, backend="native")
    _same({"q": a.q, "q_mean": a.q_mean, **a.metrics}, {"q": b.q, "q_mean": b.q_mean, **b.metrics})
    hp = hp.replace(epsilon=0.9, epsilon_schedule="exponential", epsilon_decay=0.9, epsilon_end=0.05)
    a = jq.train(env, params, hp, jax.random.key(4), 25, backend="jax")
    b = jq.train(env, params, hp, jax.random.key(4), 25, backend="native")
    _same({"q": a.q, "q_mean": a.q_mean, **a.metrics}, {"q": b.q, "q_mean": b.q_mean, **b.metrics})


@needs_native
def test_run_batch_with_ragged_limits_and_swept_goals_is_the_same_bits():
    env, params = jq.make("TeleportGrid-10x10", height=6, width=6, n_obstacles=5)
    n = 7
    hp = HParams(alpha=np.linspace(0.1, 0.9, n), epsilon=np.linspace(0.05, 0.5, n),
                 max_steps=np.array([10, 20, 30, 40, 15, 25, 35]))
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.key(1), i))(jnp.arange(n))
    kw = dict(episode_limits=np.array([12, 3, 0, 12, 7, 1, 12]), swept_params={"goal": np.array(
        [[5, 5], [0, 5], [5, 0], [3, 3], [5, 5], [2, 4], [4, 2]])}, workers=0)
    _same(jq.run_batch(env, params, hp, keys, 12, backend="jax", **kw),
          jq.run_batch(env, params, hp, keys, 12, backend="native", **kw))
    # without the tables (the kernel then learns in tables of its own and returns only the metrics)
    a = jq.run_batch(env, params, hp, keys, 12, backend="jax", keep_q=False, **kw)
    b = jq.run_batch(env, params, hp, keys, 12, backend="native", keep_q=False, **kw)
    assert set(a) == set(b) and "q" not in b
    _same(a, b)


@needs_native
def test_sweep_and_heatmap_are_the_same_bits_and_say_which_backend_ran(tmp_path):
    env, params = jq.make("TeleportGrid-10x10", height=5, width=5, n_obstacles=4)
    kw = dict(grid={"alpha": [0.2, 0.6], "gamma": [0.9]}, num_seeds=3, num_episodes=15, keep_q=True)
    a = jq.sweep(env, params, backend="jax", **kw)
    b = jq.sweep(env, params, backend="native", out=tmp_path / "native", **kw)
    assert (a.attrs["training_backend"], b.attrs["training_backend"]) == ("jax", "native")
    for v in a.data_vars:
        assert np.array_equal(_bits(a[v].values), _bits(b[v].values)), v
    # a resumed folder keeps the bits whatever the backend
    c = jq.sweep(env, params, backend="jax", out=tmp_path / "native", **kw)
    for v in a.data_vars:
        assert np.array_equal(_bits(a[v].values), _bits(c[v].values)), v
    hm = dict(max_steps=(8,), num_seeds=2, num_episodes=6, num_trials=20, policies=("learned",),
              monte_carlo=False)
    h1 = jq.success_heatmap(env, params, key=jax.random.key(2), backend="jax", **hm)
    h2 = jq.success_heatmap(env, params, key=jax.random.key(2), backend="native", **hm)
    assert np.array_equal(h1["success"].values, h2["success"].values, equal_nan=True)
    assert (h1.attrs["training_backend"], h2.attrs["training_backend"]) == ("jax", "native")
    budgets = [jq.success_heatmap(env, params, key=jax.random.key(2), backend=b, **{**hm, "num_episodes": [3, 6]})
               for b in ("jax", "native")]  # the episode budgets: the snapshots, on both backends
    assert [h.attrs["training_backend"] for h in budgets] == ["jax", "native"]
    assert np.array_equal(budgets[0]["success"].values, budgets[1]["success"].values, equal_nan=True)


def test_auto_picks_the_kernel_only_where_it_runs(teleport):
    env, params = teleport
    variant = variant_of(HParams())
    expected = "native" if NATIVE else "jax"
    assert backends.resolve_backend("auto", env, HParams(), variant) == expected
    for hp in (HParams(rule="sarsa"), HParams(exploration="boltzmann"), HParams(lam=0.5),
               HParams(rule="expected_sarsa")):
        assert backends.resolve_backend("auto", env, hp, variant_of(hp)) == "jax"
    # epsilon schedules (their per-episode values come from the JAX path) and a random Q init
    # run on the kernel
    for hp in (HParams(epsilon_schedule="linear", epsilon_end=0.01, epsilon_decay_episodes=50),
               HParams(q_init_low=0.0, q_init_high=1.0)):
        assert backends.resolve_backend("auto", env, hp, variant_of(hp)) == expected
    assert backends.resolve_backend("jax", env, HParams(), variant) == "jax"
    marginal, _ = jq.make("TeleportGrid-10x10", obstacle_sampling="marginal")
    assert backends.resolve_backend("auto", marginal, HParams(), variant) == expected
    robot, _ = jq.make("PointRobot-Goal-30")
    assert backends.resolve_backend("auto", robot, HParams(), variant) == "jax"


@pytest.mark.parametrize("hp, overrides, message", [
    (dict(rule="sarsa"), {}, "rule: the native kernel implements 'q_learning' only"),
    (dict(exploration="boltzmann"), {}, "exploration: the native kernel supports 'epsilon_greedy' only"),
    (dict(lam=0.5), {}, "lam: the native kernel supports 0 only"),
    ({}, dict(motion="wander", n_obstacles=70), "n_obstacles: at most 64 wandering obstacles in the native kernel"),
])
def test_native_where_it_cannot_run_is_a_one_line_error(hp, overrides, message):
    env, params = jq.make("TeleportGrid-10x10", **overrides)
    with pytest.raises(ValueError, match="backend='native': " + message):
        jq.train(env, params, jq.HParams(**hp), jax.random.key(0), 2, backend="native")
    with pytest.raises(ValueError, match="backend='native': " + message):
        jq.sweep(env, params, grid={"alpha": [0.1]}, hp=jq.HParams(**hp), num_seeds=1, num_episodes=2,
                 backend="native")


@needs_native
def test_snapshots_are_the_same_bits_on_both_backends(teleport):
    """The tables after 2 and 5 of 6 episodes (ragged limits: agents stopped before a budget
    keep their final tables there) from run_batch on either backend."""
    env, params = teleport
    keys = jax.random.split(jax.random.key(0), 5)
    kw = dict(snapshots=(2, 5), episode_limits=np.array([6, 1, 3, 0, 6]), workers=0)
    hp = HParams(alpha=np.array([0.1, 0.2, 0.5, 0.9, 1.0]), epsilon=0.3)
    a = jq.run_batch(env, params, hp, keys, 6, backend="jax", **kw)
    b = jq.run_batch(env, params, hp, keys, 6, backend="native", **kw)
    assert "q_snapshots" in b and b["q_snapshots"].shape == (5, 2, env.num_states, env.num_actions)
    _same(a, b)


def test_bad_backend_names_are_refused(teleport):
    env, params = teleport
    for call in (lambda: jq.train(env, params, HParams(), jax.random.key(0), 2, backend="gpu"),
                 lambda: jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=1, num_episodes=2, backend=None)):
        with pytest.raises(ValueError, match="backend: must be one of \\['auto', 'jax', 'native'\\]"):
            call()


@pytest.mark.slow
def test_without_a_compiler_the_jax_path_runs_and_native_says_why(tmp_path):
    """A machine without a C++ compiler (CXX names none, an empty kernel
    cache): jaxqnav imports and sweeps on the JAX path, `jaxqnav envs
    --verbose` says the kernel is absent, and backend='native' names why."""
    import os
    import subprocess
    import sys

    code = """
import jax, jaxqnav as jq
from jaxqnav import backends
ok, why = backends.native_status()
env, params = jq.make("TeleportGrid-10x10", height=4, width=4, n_obstacles=2)
ds = jq.sweep(env, params, grid={"alpha": [0.1]}, num_seeds=2, num_episodes=3)
try:
    jq.train(env, params, jq.HParams(), jax.random.key(0), 2, backend="native")
    native = "ran"
except ValueError as err:
    native = str(err)
print(ok, ds.attrs["training_backend"], "|", native)
"""
    # (JAXQNAV_KERNEL_REBUILD: nor a kernel built at install, as on a machine that had no compiler then)
    env = {**os.environ, "CXX": str(tmp_path / "no-compiler"), "JAXQNAV_KERNEL_CACHE": str(tmp_path / "cache"),
           "JAXQNAV_KERNEL_REBUILD": "1"}
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    line = out.stdout.strip().splitlines()[-1]
    assert line.startswith("False jax | backend='native': the native kernel is not available:"), line
    listing = subprocess.run([sys.executable, "-m", "jaxqnav.cli", "envs", "--verbose"], capture_output=True,
                             text=True, env=env, timeout=600)
    assert "native CPU kernel: absent (" in listing.stdout
