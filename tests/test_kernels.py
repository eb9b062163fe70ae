"""The native Q-learning kernel (jaxqnav.kernels) equals the JAX path bit for bit, on the grid
worlds and on tabular MDPs (FrozenLake and random ones).

Each equality test trains a small ragged batch (40 agents x 30 episodes, per-agent alpha,
gamma, epsilon, horizon and episode limit, some limits 0) with ``jq.run_batch`` (the JAX
trainer, ``training.run_agents``) and with ``run_agents_native``, and compares the float32
bits of Q and the averaged table and every packed metric exactly. The references name
``backend="jax"``: the default ``"auto"`` runs the kernel itself wherever it is supported.
"""

from __future__ import annotations

import types

import numpy as np
import pytest
import jax
import jax.numpy as jnp

import jaxqnav as jq
from jaxqnav import kernels
from jaxqnav.hparams import hparams_as_arrays, variant_of

OK, REASON = kernels.available()
pytestmark = pytest.mark.skipif(not OK, reason=f"native kernel unavailable: {REASON}")

B, E = 40, 30
METRICS = ("return", "length", "success", "collisions")


def _wall_map():
    m = np.zeros((8, 8), bool)
    m[2, 1:6] = True
    m[5, 3:8] = True
    m[6, 1] = True
    return m


def _static_env(**kw):
    return jq.make("TeleportGrid-10x10", motion="static", n_obstacles=0, height=8, width=8, obstacle_map=_wall_map(),
                   start=(0, 0), goal=(7, 7), **kw)


def _walled_env(**kw):
    return jq.make("TeleportGrid-10x10", height=8, width=8, n_obstacles=6, walls=True, obstacle_map=_wall_map(),
                   start=(0, 0), goal=(7, 7), **kw)


def _random_mdp(s, a, seed, density=1.0):
    """A random MDP: transition rows of ``density`` (a fraction of the next states, at least
    one), random rewards on (s, a, s'), about 10 % terminal states (half of them goals) and a
    start distribution over the others."""
    rs = np.random.default_rng(seed)
    p = rs.random((s, a, s)) ** 3 * (rs.random((s, a, s)) < density)
    p[np.arange(s), :, rs.integers(0, s, s)] += 0.01  # no empty row
    p /= p.sum(-1, keepdims=True)
    terminal = rs.random(s) < 0.1
    terminal[0] = False
    start = rs.random(s) * ~terminal
    return jq.envs.tabular_mdp(p, rs.normal(size=(s, a, s)), start / start.sum(), terminal,
                               goal=terminal & (rs.random(s) < 0.5))


FROZEN_LAKE_8X8 = ("SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF", "FFFHFFFF", "FHHFFFHF", "FHFFHFHF", "FFFHFFFG")

ENVS = {
    "teleport_distinct": lambda: jq.make("TeleportGrid-10x10"),
    "teleport_overlap": lambda: jq.make("TeleportGrid-10x10", obstacle_overlap=True),
    "teleport_persisting": lambda: jq.make("TeleportGrid-10x10", height=7, width=9, n_obstacles=9,
                                           move_probability=0.5),
    # 15 distinct obstacles among 23 cells: long chains in the kernel's Floyd membership test
    "teleport_dense": lambda: jq.make("TeleportGrid-10x10", height=5, width=5, n_obstacles=15),
    "static_map": _static_env,
    # marginal sampling: one word per step against round(blocked_probability * 2**32), whose
    # probability differs with obstacle_overlap (K / n distinct, 1 - (1 - 1/n)**K independent)
    "marginal_distinct": lambda: jq.make("TeleportGrid-10x10", obstacle_sampling="marginal"),
    "marginal_overlap": lambda: jq.make("TeleportGrid-10x10", obstacle_sampling="marginal",
                                        obstacle_overlap=True),
    # a small dense world: 15 of 23 cells blocked with probability 15/23
    "marginal_dense": lambda: jq.make("TeleportGrid-10x10", height=5, width=5, n_obstacles=15,
                                      obstacle_sampling="marginal"),
    # more than the 256 distinct obstacles full sampling allows (no layout is drawn)
    "marginal_many": lambda: jq.make("TeleportGrid-10x10", height=18, width=18, n_obstacles=300,
                                     obstacle_sampling="marginal", start=(0, 0), goal=(17, 17)),
    # 8-connectivity (seed 002): the diagonals, both diagonal rules, a diagonal move's own reward
    "teleport8_distinct": lambda: jq.make("TeleportGrid-10x10", connectivity=8),
    "teleport8_overlap_no_cut": lambda: jq.make("TeleportGrid-10x10", connectivity=8, obstacle_overlap=True,
                                                diagonal_rule="no_corner_cutting"),
    "teleport8_dense_no_cut": lambda: jq.make("TeleportGrid-10x10", height=6, width=6, n_obstacles=12,
                                              connectivity=8, diagonal_rule="no_corner_cutting",
                                              reward_diagonal_step=-0.3),
    "static8_no_cut": lambda: _static_env(connectivity=8, diagonal_rule="no_corner_cutting"),
    "static8_cut": lambda: _static_env(connectivity=8, reward_diagonal_step=-2.0),
    "marginal8": lambda: jq.make("TeleportGrid-10x10", connectivity=8, obstacle_sampling="marginal"),
    # a text map's fixed walls beside teleporting obstacles (GridSpec.walls), 4 and 8 connected
    "teleport_walls": lambda: _walled_env(),
    "teleport8_walls_no_cut": lambda: _walled_env(connectivity=8, diagonal_rule="no_corner_cutting"),
    "marginal_walls": lambda: _walled_env(obstacle_sampling="marginal"),
    # the observation "cell+neighbours": the table's state is cell * 16 + the four blocked bits
    "teleport_neighbours": lambda: jq.make("TeleportGrid-10x10", observation="cell+neighbours"),
    "teleport_overlap_neighbours": lambda: jq.make("TeleportGrid-10x10", obstacle_overlap=True,
                                                   observation="cell+neighbours", move_probability=0.5),
    "static_neighbours": lambda: _static_env(observation="cell+neighbours"),
    "teleport_walls_neighbours": lambda: _walled_env(observation="cell+neighbours"),
    "teleport8_walls_neighbours": lambda: _walled_env(connectivity=8, diagonal_rule="no_corner_cutting",
                                                      observation="cell+neighbours"),
    # wandering obstacles (an obstacle hit ends the episode): MiniGrid's rule (WanderGrid-10x10:
    # the 3x3 box, the obstacles move before the robot enters) and von Neumann's (4
    # neighbours, after the robot), 4 and 8 connected, both observations
    "wander_minigrid": lambda: jq.make("WanderGrid-10x10"),
    "wander_minigrid_cell": lambda: jq.make("WanderGrid-10x10", observation="cell", n_obstacles=14),
    "wander_von_neumann": lambda: jq.make("WanderGrid-10x10", wander_rule="von_neumann", move_probability=0.6),
    "wander8_dense": lambda: jq.make("WanderGrid-10x10", height=6, width=6, n_obstacles=16, connectivity=8,
                                     observation="cell"),
    # tabular MDPs (TabularMDP): Gymnasium's FrozenLake, slippery and not, and random ones, dense
    # and sparse, of 1 to 6 actions (3: the shape where XLA:CPU fused the average's
    # multiply-add for two columns of three, before training.average_table kept it apart)
    "tabular_frozen_lake": lambda: jq.envs.frozen_lake(),
    "tabular_frozen_lake_8x8_still": lambda: jq.envs.frozen_lake(FROZEN_LAKE_8X8, slippery=False),
    "tabular_random_dense3": lambda: _random_mdp(60, 3, 1),
    "tabular_random_sparse6": lambda: _random_mdp(150, 6, 2, density=0.03),
    "tabular_random_one_action": lambda: _random_mdp(9, 1, 3),
    # rows that do not sum to 1 (params.replace skips make_params' check): the JAX path scales
    # each draw by the row's total, so these are FrozenLake's distributions again
    "tabular_unnormalised_rows": lambda: (lambda env, prm: (env, prm.replace(
        transitions=prm.transitions * 0.37, start=prm.start * 2.5)))(*jq.envs.frozen_lake()),
}
TABULAR = sorted(name for name in ENVS if name.startswith("tabular"))
MARGINAL = sorted(name for name in ENVS if name.startswith("marginal"))


def _batch(seed=0, n=B):
    rs = np.random.default_rng(seed)
    hp = jq.HParams(alpha=rs.choice([0.1, 0.3, 0.7, 1.0], n).astype(np.float32),
                    gamma=rs.choice([0.9, 0.95, 0.99, 1.0], n).astype(np.float32),
                    epsilon=rs.choice([0.0, 0.05, 0.1, 0.3, 1.0], n).astype(np.float32),
                    max_steps=rs.choice([1, 20, 50, 100], n).astype(np.int32),
                    q_init_low=0.5, q_init_high=0.5)
    keys = jax.random.split(jax.random.key(seed + 3), n)
    limits = rs.integers(0, E + 1, n).astype(np.int32)
    limits[:3] = (0, E, 1)
    return hp, keys, limits


_REFS: dict = {}


def _reference(name):
    if name not in _REFS:
        env, params = ENVS[name]()
        hp, keys, limits = _batch()
        _REFS[name] = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, workers=0, backend="jax")
    return _REFS[name]


def _bits(x):
    x = np.asarray(x)
    return x.view(np.uint32) if x.dtype == np.float32 else x


def _assert_identical(out, ref):
    for field, got in (("q", out.q), ("q_mean", out.q_mean)) + tuple((m, out.metrics[m]) for m in METRICS):
        a, b = _bits(got), _bits(ref[field])
        assert a.shape == b.shape, field
        bad = a != b
        assert not bad.any(), (f"{field}: {int(bad.sum())} of {bad.size} values differ (agents "
                               f"{np.unique(np.nonzero(bad)[0])[:8].tolist()})")


def _native(name, isa="auto", threads=0):
    env, params = ENVS[name]()
    hp, keys, limits = _batch()
    return kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E, isa=isa,
                                     threads=threads)


def _isa_ok(isa):
    if isa == "portable":
        return True
    try:
        flags = open("/proc/cpuinfo").read()
    except OSError:
        return False
    return (isa == "avx2" and " avx2" in flags) or (isa == "avx512" and " avx512f" in flags)


@pytest.mark.parametrize("name", sorted(ENVS))
def test_equal_to_jax_path(name):
    _assert_identical(_native(name), _reference(name))


@pytest.mark.parametrize("isa", ["portable", "avx2", "avx512"])
def test_every_instruction_set_equal(isa):
    if not _isa_ok(isa):
        pytest.skip(f"this CPU lacks {isa}")
    for name in ("teleport_distinct", "static_map", "marginal_distinct", "marginal_overlap", "marginal_dense",
                 "teleport8_dense_no_cut", "teleport_walls", "teleport_neighbours", "wander_minigrid",
                 "wander8_dense", "tabular_frozen_lake", "tabular_random_sparse6"):
        _assert_identical(_native(name, isa=isa, threads=1), _reference(name))


@pytest.mark.parametrize("name", ["teleport_overlap", "static_map", "marginal_distinct", "tabular_frozen_lake"])
def test_without_the_average_or_the_tables_the_rest_is_equal(name):
    """q_mean=False skips the average's correction (q_mean NaN, as training.finish gives
    without it) and keep_q=False also the tables (None): Q and the metrics are unchanged."""
    env, params = ENVS[name]()
    hp, keys, limits = _batch()
    run = lambda **kw: kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits,
                                                 num_episodes=E, **kw)
    ref = _reference(name)
    untracked = variant_of(hp)._replace(q_mean=False)
    no_mean, metrics_only = run(variant=untracked), run(variant=untracked, keep_q=False)
    np.testing.assert_array_equal(_bits(no_mean.q), _bits(ref["q"]))
    assert np.isnan(np.asarray(no_mean.q_mean)).all()
    assert metrics_only.q is None and metrics_only.q_mean is None
    for out in (no_mean, metrics_only):
        for m in METRICS:
            np.testing.assert_array_equal(_bits(out.metrics[m]), _bits(ref[m]), err_msg=m)
    with pytest.raises(ValueError, match="q_mean: the averaged table needs keep_q=True"):
        run(keep_q=False)


def _scheduled_batch(kinds, seed=11, n=B):
    hp, keys, limits = _batch(seed=seed, n=n)
    rs = np.random.default_rng(seed)
    return hp.replace(epsilon=rs.choice([0.3, 0.9, 1.0], n).astype(np.float32),
                      epsilon_schedule=np.array(kinds * (n // len(kinds)) + kinds[:n % len(kinds)]),
                      epsilon_end=rs.choice([0.0, 0.05, 0.2], n).astype(np.float32),
                      epsilon_decay=rs.choice([0.5, 0.8, 0.93, 0.999], n).astype(np.float32),
                      epsilon_decay_episodes=rs.choice([1, 7, 20, 100], n).astype(np.int32)), keys, limits


@pytest.mark.parametrize("kinds", [["exponential"], ["linear"], ["constant", "exponential", "linear"]])
@pytest.mark.parametrize("name", ["teleport_distinct", "static_map", "marginal_overlap", "tabular_frozen_lake"])
def test_epsilon_schedules_equal(name, kinds):
    """Epsilon decaying per episode (exponential: max(end, init * decay ** episode); linear:
    init to end over decay_episodes), alone and mixed in one batch, gives the JAX path's bits."""
    from jaxqnav.learning.schedules import SCHEDULE_KINDS

    env, params = ENVS[name]()
    hp, keys, limits = _scheduled_batch([SCHEDULE_KINDS[k] for k in kinds])
    ref = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, workers=0, backend="jax")
    out = kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E)
    _assert_identical(out, ref)
    # the schedule matters: the same batch with constant epsilon differs
    flat = kernels.run_agents_native(env, params, hparams_as_arrays(hp.replace(epsilon_schedule=0)), keys, limits,
                                     num_episodes=E)
    assert not np.array_equal(np.asarray(flat.metrics["length"]), np.asarray(ref["length"]))


@pytest.mark.parametrize("name", ["teleport_overlap", "static_map", "marginal_distinct", "tabular_random_dense3"])
def test_random_q_init_equal(name):
    """Q drawn uniformly in [q_init_low, q_init_high) per agent (some agents with low == high
    in the same batch) gives the JAX path's bits, the initial tables included (limit 0)."""
    env, params = ENVS[name]()
    hp, keys, limits = _batch(seed=4)
    rs = np.random.default_rng(4)
    # spans and lows with full mantissas, so that the rounding of low + span * u is tested
    low = rs.choice([-1.1, 0.0, 0.37], B).astype(np.float32)
    span = rs.choice([0.0, 0.3, 2.1], B).astype(np.float32)
    span[0] = 2.1
    hp = hp.replace(q_init_low=low, q_init_high=low + span)
    ref = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, workers=0, backend="jax")
    out = kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E)
    _assert_identical(out, ref)
    assert np.asarray(ref["q"])[0].std() > 0  # agent 0 (limit 0) keeps a random table


@pytest.mark.parametrize("name", ["teleport_distinct", "static8_no_cut", "wander_minigrid", "tabular_random_dense3"])
def test_snapshots_equal(name):
    """The tables after 1, 7 and 20 episodes (Variant.snapshots; the batch's limits are ragged,
    some below a budget, which then holds the agent's final tables) give the JAX path's bits,
    the averaged snapshots included, on AVX-512 and the portable lanes."""
    env, params = ENVS[name]()
    hp, keys, limits = _batch(seed=8)
    snaps = (1, 7, 20)
    ref = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, snapshots=snaps, workers=0, backend="jax")
    for isa in ("auto", "portable"):
        out = kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E,
                                        variant=variant_of(hp)._replace(snapshots=snaps), isa=isa)
        _assert_identical(out, ref)
        for field in ("q_snapshots", "q_mean_snapshots"):
            got, want = _bits(getattr(out, field)), _bits(ref[field])
            assert got.shape == want.shape and np.array_equal(got, want), (isa, field)
    # the snapshots differ from the final tables where an agent ran past them
    assert not np.array_equal(np.asarray(ref["q_snapshots"])[:, 1], np.asarray(ref["q"]))
    with pytest.raises(ValueError, match="snapshots: expected increasing episode counts"):
        kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E,
                                  variant=variant_of(hp)._replace(snapshots=(3, 3)))


def test_marginal_is_supported_and_its_threshold_is_the_jax_paths():
    """unsupported() lets marginal sampling through (either overlap, any K), and the two
    overlap values give different thresholds (so the equality tests above tell them apart)."""
    from jaxqnav.envs.grid import blocked_probability

    hp = hparams_as_arrays(_batch(n=4)[0])
    for name in MARGINAL:
        assert kernels.unsupported(ENVS[name]()[0], hp) is None, name
    distinct, overlap = (blocked_probability(10, 10, 20, o) for o in (False, True))
    assert round(distinct * 2**32) != round(overlap * 2**32)
    # the marginal batch collides (the kernel draws blocked targets) at about the expected rate
    ref = _reference("marginal_dense")
    assert np.asarray(ref["collisions"]).sum() > 0


def test_swept_goals_equal():
    env, params = jq.make("TeleportGrid-10x10", obstacle_overlap=True)
    hp, keys, limits = _batch(seed=5, n=24)
    goals = np.array([[9, 9], [0, 9], [5, 4], [9, 0]] * 6, np.int32)
    ref = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, swept_params={"goal": goals}, workers=0,
                       backend="jax")
    out = kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E,
                                    swept_params={"goal": goals})
    _assert_identical(out, ref)


def test_jit_and_vmap():
    env, params = ENVS["teleport_distinct"]()
    hp, keys, limits = _batch()
    hpa = hparams_as_arrays(hp)
    plain = kernels.run_agents_native(env, params, hpa, keys, limits, num_episodes=E)

    @jax.jit
    def run(alpha, keys, limits):
        return kernels.run_agents_native(env, params, hpa.replace(alpha=alpha), keys, limits, num_episodes=E)

    jitted = run(hpa.alpha, keys, limits)
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(jitted)):
        np.testing.assert_array_equal(_bits(a), _bits(b))

    # the agent axis split in two under vmap: the same agents
    half = B // 2
    split = lambda x: jnp.reshape(x, (2, half) + jnp.shape(x)[1:])
    fields = {f: split(jnp.broadcast_to(getattr(hpa, f), (B,))) for f in ("alpha", "gamma", "epsilon", "max_steps")}

    def one(f, k, lim):
        return kernels.run_agents_native(env, params, hpa.replace(**f), k, lim, num_episodes=E)

    mapped = jax.jit(jax.vmap(one))(fields, split(jax.random.key_data(jq.rng.hash32_key(keys))), split(limits))
    for a, b in zip(jax.tree.leaves(plain), jax.tree.leaves(mapped)):
        np.testing.assert_array_equal(_bits(a), _bits(np.reshape(b, np.shape(a))))


@pytest.mark.parametrize("override, field", [
    (dict(motion="wander", obstacle_start=[(3, 3)], n_obstacles=1), "obstacle_start"),
])
def test_unsupported_env_is_a_value_error(override, field):
    env, params = jq.make("TeleportGrid-10x10", **override)
    hp, keys, limits = _batch(n=4)
    with pytest.raises(ValueError, match=field):
        kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E)


@pytest.mark.parametrize("change, field", [
    (dict(exploration="boltzmann"), "exploration"),
    (dict(lam=0.5), "lam"),
    (dict(track_memory="avoid_revisits"), "track_memory"),
])
def test_unsupported_hparams_is_a_value_error(change, field):
    env, params = jq.make("TeleportGrid-10x10")
    hp, keys, limits = _batch(n=4)
    hp = jq.HParams(**{**{f: getattr(hp, f) for f in hp.__dataclass_fields__}, **change})
    with pytest.raises(ValueError, match=field):
        kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E)


def test_bad_inputs_are_value_errors():
    env, params = jq.make("TeleportGrid-10x10")
    hp, keys, limits = _batch(n=4)
    hpa = hparams_as_arrays(hp)
    run = lambda **kw: kernels.run_agents_native(env, params, kw.get("hp", hpa), kw.get("keys", keys),
                                                 kw.get("limits", limits), num_episodes=kw.get("e", E))
    with pytest.raises(ValueError, match="keys"):
        run(keys=np.zeros((4, 3), np.uint32))
    with pytest.raises(ValueError, match="keys"):
        run(keys=np.zeros((4, 2), np.int64))
    with pytest.raises(ValueError, match="limits"):
        run(limits=np.zeros(5, np.int32))
    with pytest.raises(ValueError, match="limits"):
        run(limits=np.full(4, E + 1, np.int32))
    with pytest.raises(ValueError, match="alpha"):
        run(hp=hpa.replace(alpha=jnp.zeros(3, jnp.float32)))
    with pytest.raises(ValueError, match="max_steps"):
        run(hp=hpa.replace(max_steps=jnp.zeros(4, jnp.int32)))
    with pytest.raises(ValueError, match="num_episodes"):
        run(e=0)


@pytest.mark.parametrize("overrides", [{}, dict(obstacle_sampling="marginal"),
                                       dict(obstacle_sampling="marginal", obstacle_overlap=True)])
def test_equal_to_train(overrides):
    """jq.train (one agent, its own program) gives the same bits as the kernel's batch."""
    env, params = jq.make("TeleportGrid-10x10", **overrides)
    keys = jax.random.split(jax.random.key(9), 2)
    alphas = np.array([0.1, 0.9], np.float32)
    hp = jq.HParams(alpha=alphas, gamma=0.95, epsilon=0.1, max_steps=60)
    out = kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, np.full(2, E, np.int32),
                                    num_episodes=E)
    for i in range(2):
        one = jq.train(env, params, jq.HParams(alpha=float(alphas[i]), gamma=0.95, epsilon=0.1, max_steps=60),
                       keys[i], E, backend="jax")
        ref = {"q": one.q, "q_mean": one.q_mean, **one.metrics}
        _assert_identical(jax.tree.map(lambda x: x[i], out), {k: np.asarray(v) for k, v in ref.items()})


@pytest.mark.parametrize("isa", ["portable", "avx2", "avx512"])
def test_word_probe_draws_the_trainers_words(isa):
    """The kernel's word limit times the words it says: the probe's fold equals the XOR of
    jaxqnav.rng.stream_word(k0 + step, k1, i) over agents, steps and words (k0 = agent *
    2654435761, k1 = 12345), computed by the JAX path; and word_rate checks its arguments."""
    import ctypes

    if not _isa_ok(isa):
        pytest.skip(f"this CPU lacks {isa}")
    agents, steps, n_words = 37, 3, 5  # 37: a group with lanes past the last agent is folded too
    probe = kernels._load()["lib"].jaxqnav_word_probe
    probe.restype = ctypes.c_uint32
    probe.argtypes = (ctypes.c_int64, ctypes.c_int64, ctypes.c_int, ctypes.c_int, ctypes.c_int)
    got = probe(agents, steps, n_words, 2, kernels.ISAS[isa])
    lanes = {"portable": 4, "avx2": 8, "avx512": 16}[isa]
    padded = -(-agents // lanes) * lanes  # the probe's lanes: whole groups
    k0 = jnp.arange(padded, dtype=jnp.uint32) * jnp.uint32(2654435761)
    words = jq.rng.stream_word((k0[:, None, None] + jnp.arange(steps, dtype=jnp.uint32)[None, :, None]),
                               jnp.uint32(12345), jnp.arange(n_words, dtype=jnp.uint32)[None, None, :])
    expected = np.bitwise_xor.reduce(np.asarray(words).reshape(-1)) | 1
    assert got == expected
    assert probe(0, steps, n_words, 1, 0) == 0  # refused
    assert kernels.word_rate(3, agents=64, steps=2) > 0
    with pytest.raises(ValueError, match="n_words: an integer >= 1"):
        kernels.word_rate(0)


def test_the_kernel_built_at_install_is_used_only_where_it_fits():
    """An installed package holds the library setup.py built (against the vendored FFI
    headers); it is loaded when those headers are the installed jaxlib's, else the kernel is
    rebuilt on first use and says why. (In a source checkout there is none: first use.)"""
    from jaxqnav.kernels import _build

    origin = kernels.library_origin()
    installed = (_build.HERE / _build.INSTALLED_NAME).exists()
    same_headers = _build.headers_digest(jax.ffi.include_dir()) == _build.headers_digest(_build.VENDORED_INCLUDE)
    if installed and same_headers:
        assert origin == "built at install", origin
        assert kernels.library_path() == _build.HERE / _build.INSTALLED_NAME
    elif installed:
        assert origin.startswith("built on first use (the kernel built at install used other FFI headers"), origin
    else:
        assert origin == "built on first use (no kernel was built at install)", origin


@pytest.mark.slow
def test_install_build_records_and_checks_its_digests(tmp_path):
    """setup.py's step (build_installed) on a copy of the kernel folder: the library and its
    digests are written, found by installed_library, and refused for other headers or sources."""
    import importlib.util
    import shutil

    from jaxqnav.kernels import _build

    copy = tmp_path / "kernels"
    shutil.copytree(_build.HERE, copy, ignore=shutil.ignore_patterns("*.so", "*.json", "__pycache__"))
    spec = importlib.util.spec_from_file_location("build_copy", copy / "_build.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    assert mod.installed_library(mod.VENDORED_INCLUDE) == (None, "no kernel was built at install")
    report = mod.build_installed(copy)
    assert report.startswith("jaxqnav: built the native kernel"), report
    assert mod.installed_library(mod.VENDORED_INCLUDE) == (copy / mod.INSTALLED_NAME, "")
    other = tmp_path / "other" / "xla" / "ffi" / "api"
    other.mkdir(parents=True)
    for h in (mod.VENDORED_INCLUDE / "xla" / "ffi" / "api").glob("*.h"):
        (other / h.name).write_bytes(h.read_bytes() + b"\n// another jaxlib\n")
    lib, why = mod.installed_library(tmp_path / "other")
    assert lib is None and "other FFI headers" in why
    (copy / "grid_qlearning.cc").write_text((copy / "grid_qlearning.cc").read_text() + "\n// changed\n")
    lib, why = mod.installed_library(mod.VENDORED_INCLUDE)
    assert lib is None and "other sources" in why
    # no compiler: the install goes on with a one-line report
    import os

    old = os.environ.get("CXX")
    os.environ["CXX"] = str(tmp_path / "no-compiler")
    try:
        assert "was not built at install" in mod.build_installed(tmp_path / "elsewhere")
    finally:
        if old is None:
            del os.environ["CXX"]
        else:
            os.environ["CXX"] = old


@pytest.mark.parametrize("change, field", [
    ("nine_actions", "num_actions"),
    ("batched", "transitions"),
    ("boltzmann", "exploration"),
])
def test_unsupported_tabular_is_a_value_error(change, field):
    """A tabular MDP of more than 8 actions, a batch of MDPs in one call and Boltzmann
    exploration stay on the JAX path: asking the kernel for them is a ValueError naming the
    field, and backend="auto" picks the JAX path for them."""
    env, params = jq.envs.frozen_lake()
    hp, keys, limits = _batch(n=4)
    if change == "nine_actions":
        env, params = _random_mdp(5, 9, 0)
    elif change == "batched":
        params = jax.tree.map(lambda x: jnp.stack([x, x]), params)
    else:
        hp = hp.replace(exploration="boltzmann")
    with pytest.raises(ValueError, match=field):
        kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E)
    from jaxqnav.backends import resolve_backend

    assert resolve_backend("auto", env, hp, variant_of(hp), params=params) == "jax"
    with pytest.raises(ValueError, match=f"backend='native': {field}"):
        resolve_backend("native", env, hp, variant_of(hp), params=params)


def test_tabular_swept_params_are_refused():
    """A tabular MDP's arrays are shared by the batch: per-agent ones are refused (the runner's
    backend resolution sends such a batch to the JAX path)."""
    env, params = jq.envs.frozen_lake()
    hp, keys, limits = _batch(n=4)
    with pytest.raises(ValueError, match="swept_params: the native kernel takes \\[\\] per agent"):
        kernels.run_agents_native(env, params, hparams_as_arrays(hp), keys, limits, num_episodes=E,
                                  swept_params={"rewards": jnp.stack([params.rewards] * 4)})
    from jaxqnav.backends import native_unsupported

    assert native_unsupported(env, hp, variant_of(hp), ("rewards",), params).startswith("swept_params")


def test_tabular_through_train_run_batch_and_vmap():
    """FrozenLake through the public entry points: run_batch and train pick the kernel
    (backend "auto") and give the JAX path's bits; under jax.vmap over two different MDPs
    (FrozenLake slippery and not) each mapped MDP is a call of its own, equal to it alone."""
    from jaxqnav.backends import resolve_backend

    env, params = jq.envs.frozen_lake()
    hp, keys, limits = _batch(seed=2)
    assert resolve_backend("auto", env, hp, variant_of(hp), params=params) == "native"
    auto = jq.run_batch(env, params, hp, keys, E, episode_limits=limits, workers=0)
    auto = types.SimpleNamespace(q=auto["q"], q_mean=auto["q_mean"], metrics={m: auto[m] for m in METRICS})
    _assert_identical(auto, jq.run_batch(env, params, hp, keys, E, episode_limits=limits, workers=0, backend="jax"))
    one = jq.HParams(alpha=0.5, gamma=0.95, epsilon=0.2, max_steps=50)
    got = jq.train(env, params, one, jax.random.key(4), E)
    want = jq.train(env, params, one, jax.random.key(4), E, backend="jax")
    for a, b in zip(jax.tree.leaves(got), jax.tree.leaves(want)):
        np.testing.assert_array_equal(_bits(a), _bits(b))

    _, still = jq.envs.frozen_lake(slippery=False)
    both = jax.tree.map(lambda x, y: jnp.stack([x, y]), params, still)
    hpa = hparams_as_arrays(hp)
    mapped = jax.jit(jax.vmap(lambda prm: kernels.run_agents_native(env, prm, hpa, keys, limits, num_episodes=E)))(
        both)
    for i, prm in enumerate((params, still)):
        alone = kernels.run_agents_native(env, prm, hpa, keys, limits, num_episodes=E)
        for a, b in zip(jax.tree.leaves(alone), jax.tree.leaves(mapped)):
            np.testing.assert_array_equal(_bits(a), _bits(np.asarray(b)[i]))
    assert not np.array_equal(np.asarray(mapped.q[0]), np.asarray(mapped.q[1]))
