"""Running a flat batch of agents on this process's devices.

The one piece both :mod:`jaxqnav.sweeping` (in-process runs) and
:mod:`jaxqnav._workers` (worker processes, task ``"jaxqnav.runner:run_local"``)
call, so neither imports the other.

Layout of a batch (speed only; no result depends on it): agents are ordered
by horizon T, cut into tiles of a few hundred agents that each run their own
step loop until their last agent finishes (:func:`device_batch`), and the
tiles are dealt round-robin to the local devices (``shard_map``).

One compile per sweep: everything that sets the compiled program (the
static code paths :class:`~jaxqnav.hparams.Variant`, the tile, the devices,
and the number of agents in one program call) is a :class:`BatchPlan`,
decided once for a whole batch or sweep (:func:`plan_batch`) and passed to
every call; the agents of a call are padded to ``call_agents``. So a ragged
last chunk, the blocks inside a chunk, worker shares and resumed runs all
reuse one program (``tests/test_sweeping.py`` counts the traces).

Memory: :func:`bytes_per_agent` sizes one agent from ``jax.eval_shape`` of
its carried state (Q-table, average-table correction, Q(lambda) traces,
episode metrics, the environment's state) and of its outputs.
"""

from __future__ import annotations

import functools
import math
from typing import NamedTuple

import numpy as np
import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from ._devices import compiler_options
from . import rng
from .hparams import HPARAM_FIELDS, HParams, Variant, hparams_as_arrays, hparams_as_host_arrays
from .training import METRIC_FIELDS, MIN_BATCH, finish, init_agent, run_agents

__all__ = ["BatchPlan", "plan_batch", "run_local", "device_batch", "compiled_runner", "bytes_per_agent"]


class BatchPlan(NamedTuple):
    """Everything that sets the compiled program of a batch (hashable, static).

    Attributes:
      variant: the static code paths (:class:`~jaxqnav.hparams.Variant`).
      tile: agents per tile (a tile's agents step in lockstep).
      n_devices: local devices the tiles are dealt to.
      call_agents: agents per program call, a multiple of ``n_devices * tile``;
        the agents of every call are padded to it (padding agents run 0
        episodes).
      block_steps: steps per loop iteration.
      backend: ``"jax"`` (:func:`jaxqnav.training.run_agents`) or ``"native"``
        (:func:`jaxqnav.kernels.run_agents_native`: one device, one tile per
        call, the kernel's own threads over the cores); see
        :mod:`jaxqnav.backends`.
    """

    variant: Variant
    tile: int
    n_devices: int
    call_agents: int
    block_steps: int
    backend: str = "jax"


def plan_batch(env, params, num_episodes: int, variant: Variant, *, max_agents: int, tile: int,
               devices: int | None, block_steps: int, budget: int, backend: str = "jax") -> BatchPlan:
    """The :class:`BatchPlan` for calls of at most ``max_agents`` agents each.

    Args:
      env, params, num_episodes: what the agents run (sizes the memory).
      variant: the static code paths of every agent of the batch or sweep.
      max_agents: the most agents any one ``run_local`` call will get.
      tile: the wanted tile (capped so that one call fills the devices).
      devices: local devices to use (None: all).
      block_steps: steps per loop iteration.
      budget: bytes one program call may use (a call holds at least one
        tile per device).
      backend: ``"jax"`` or ``"native"`` (resolved: :func:`jaxqnav.backends.resolve_backend`).
    """
    per_agent = bytes_per_agent(env, num_episodes, variant.q_mean, params=params, variant=variant)
    if backend == "native":
        # One device and one tile per call: the kernel spreads its agents over
        # the cores itself.
        call_agents = max(MIN_BATCH, min(max(1, budget // per_agent), max_agents))
        return BatchPlan(variant=variant, tile=int(call_agents), n_devices=1, call_agents=int(call_agents),
                         block_steps=int(block_steps), backend="native")
    n_local = len(jax.local_devices())
    n_dev = n_local if devices is None else max(1, min(int(devices), n_local))
    tile = max(MIN_BATCH, min(tile, math.ceil(max_agents / n_dev)))
    group = n_dev * tile
    fit = max(1, budget // (per_agent * group))
    call_agents = min(fit, math.ceil(max_agents / group)) * group
    return BatchPlan(variant=variant, tile=int(tile), n_devices=int(n_dev), call_agents=int(call_agents),
                     block_steps=int(block_steps))


def device_batch(env, shared_params, swept_params, hp, keys, limits, *, num_episodes, variant,
                  block_steps, tile, backend="jax"):
    """All agents of one device: tiles one after another (``lax.map``), the
    agents of a tile in lockstep (:func:`jaxqnav.training.run_agents`); or,
    with ``backend="native"``, all of them in one call of the native kernel.

    Shapes: every leaf of ``swept_params``, ``hp``, ``keys``, ``limits`` has a
    leading axis ``n_tiles * tile``.
    """
    if backend == "native":
        from .kernels import run_agents_native

        # Without the average the tables are not returned at all: every caller
        # that reads them (run_local with keep_q) tracks the average
        # (Variant.q_mean), so the kernel learns in cache-resident tables of its
        # own and writes only the metrics.
        return run_agents_native(env, shared_params, hp, jax.random.key_data(keys), limits,
                                 num_episodes=num_episodes, swept_params=swept_params, checked=True,
                                 variant=variant, keep_q=variant.q_mean)

    def one_tile(args):
        return run_agents(env, shared_params, *args, num_episodes=num_episodes, variant=variant,
                          block_steps=block_steps)

    def tiles(x):
        return x.reshape((-1, tile) + x.shape[1:])

    out = jax.lax.map(one_tile, jax.tree.map(tiles, (swept_params, hp, keys, limits)))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)


@functools.lru_cache(maxsize=32)
def compiled_runner(env, num_episodes, variant, block_steps, tile, n_devices, backend="jax"):
    devices = jax.local_devices()[:n_devices]
    mesh = Mesh(np.array(devices), ("agents",))

    def per_device(shared, swept, hp, key_words, limits):
        # Keys travel as their hash32 words (plain uint32) and are wrapped here,
        # inside the compiled program, so no host-side key op is compiled.
        keys = jax.random.wrap_key_data(key_words, impl=rng.HASH32)
        return device_batch(env, shared, swept, hp, keys, limits, num_episodes=num_episodes,
                             variant=variant, block_steps=block_steps, tile=tile, backend=backend)

    batched = P("agents")
    fn = jax.shard_map(per_device, mesh=mesh, in_specs=(P(), batched, batched, batched, batched),
                       out_specs=batched, check_vma=False)
    return jax.jit(fn, compiler_options=compiler_options()), NamedSharding(mesh, batched)


def bytes_per_agent(env, num_episodes: int, keep_q: bool = True, *, params=None, variant: Variant | None = None) -> int:
    """Bytes one agent of a batch needs: an upper bound, from ``jax.eval_shape``.

    Counts the agent's inputs (its hyperparameters, key words, episode limit
    and a copy of ``params``), twice its carried state (the loop's state and
    the tables and traces a step writes beside it: Q-table, the average
    table's correction, Q(lambda) traces when ``variant.traces``, packed
    episode metrics, the environment's state), its outputs (Q, mean Q,
    metrics) and their copy on the host. ``tests/test_runner.py`` checks it
    against XLA's own accounting of the compiled program.

    Args:
      env, num_episodes: what the agent runs.
      keep_q: the tables are returned (and the average table tracked).
      params: the env's params (None: ``env.default_params()``).
      variant: the code paths (None: every path, traces included).
    """
    variant = Variant() if variant is None else variant
    variant = variant._replace(q_mean=bool(keep_q) or bool(variant.snapshots))
    if params is None:
        params = env.default_params()
    leaves, treedef = jax.tree.flatten(params)
    shapes = tuple((tuple(np.shape(x)), (np.dtype(x.dtype) if hasattr(x, 'dtype') else np.asarray(x).dtype).str)
                   for x in leaves)
    return _bytes_per_agent(env, int(num_episodes), bool(keep_q), treedef, shapes, variant)


@functools.lru_cache(maxsize=256)
def _bytes_per_agent(env, num_episodes, keep_q, treedef, shapes, variant) -> int:
    # the shapes of params alone decide the answer, so it is computed once per
    # (env, episodes, keep_q, params' shapes, variant): a sweep asks several times
    params = jax.tree.unflatten(treedef, [jax.ShapeDtypeStruct(s, np.dtype(d)) for s, d in shapes])
    hp = hparams_as_arrays(HParams())
    key = rng.words_key(jnp.uint32(0), jnp.uint32(0))
    state = jax.eval_shape(lambda p, h, k: init_agent(env, p, h, k, num_episodes, variant), params, hp, key)
    out = jax.eval_shape(lambda st: finish(st, num_episodes, variant.snapshots), state)

    def nbytes(tree):
        return sum(int(np.prod(x.shape)) * np.dtype(x.dtype).itemsize for x in jax.tree.leaves(tree))

    inputs = nbytes(hp) + 8 + 4 + nbytes(params)
    table = env.num_states * env.num_actions * 4
    host = num_episodes * (4 + 4 + 1 + 4) + (2 * table if keep_q else 0) + 2 * len(variant.snapshots) * table
    return inputs + 2 * nbytes(state) + nbytes(out) + host


def run_local(env, params, stacked, key_words, swept, limits, num_episodes, keep_q, plan: BatchPlan) -> dict:
    """Run agents in this process on its devices, in calls of
    ``plan.call_agents`` agents (also a worker's entry point:
    ``"jaxqnav.runner:run_local"``)."""
    n_agents = len(limits)
    params = jax.tree.map(jnp.asarray, params)
    # Order by horizon so that tiles are homogeneous in cost.
    order = np.argsort(stacked["max_steps"], kind="stable")
    n_dev, tile, chunk = plan.n_devices, plan.tile, plan.call_agents
    if n_dev > len(jax.local_devices()):
        raise ValueError(f"plan: {n_dev} devices planned, this process has {len(jax.local_devices())}")

    snapshots = plan.variant.snapshots
    if keep_q and not plan.variant.q_mean:
        raise ValueError("plan: keep_q needs a variant that tracks the averaged table (Variant.q_mean)")
    runner, sharding = compiled_runner(env, num_episodes, plan.variant, plan.block_steps, tile, n_dev, plan.backend)
    results = {k: np.zeros((n_agents, num_episodes), dtype=d) for k, d in
               (("return", np.float32), ("length", np.int32), ("success", bool), ("collisions", np.int32))}
    if keep_q:
        q_shape = (n_agents, env.num_states, env.num_actions)
        results["q"] = np.zeros(q_shape, np.float32)
        results["q_mean"] = np.zeros(q_shape, np.float32)
    if snapshots:
        snap_shape = (n_agents, len(snapshots), env.num_states, env.num_actions)
        results["q_snapshots"] = np.zeros(snap_shape, np.float32)
        results["q_mean_snapshots"] = np.zeros(snap_shape, np.float32)

    for start in range(0, n_agents, chunk):
        idx = order[start:start + chunk]
        n_real = len(idx)
        padded = np.concatenate([idx, np.full(chunk - n_real, idx[-1])])
        active = np.arange(chunk) < n_real
        # Deal tiles round-robin to devices: device d gets tiles d, d + n_dev, ...
        deal = np.concatenate([np.arange(chunk).reshape(-1, tile)[d::n_dev] for d in range(n_dev)]).reshape(-1)
        dealt, active = padded[deal], active[deal]
        hp_chunk = hparams_as_host_arrays(HParams(**{f: stacked[f][dealt] for f in HPARAM_FIELDS}))
        swept_chunk = {n: np.ascontiguousarray(v[dealt]) for n, v in swept.items()}
        keys_chunk = np.ascontiguousarray(key_words[dealt])
        limits_chunk = np.where(active, limits[dealt], 0).astype(np.int32)
        args = jax.device_put((swept_chunk, hp_chunk, keys_chunk, limits_chunk), sharding)
        out = runner(params, *args)
        target = dealt[active]
        for k in METRIC_FIELDS:
            results[k][target] = np.asarray(out.metrics[k])[active]
        if keep_q:
            results["q"][target] = np.asarray(out.q)[active]
            results["q_mean"][target] = np.asarray(out.q_mean)[active]
        if snapshots:
            results["q_snapshots"][target] = np.asarray(out.q_snapshots)[active]
            results["q_mean_snapshots"][target] = np.asarray(out.q_mean_snapshots)[active]
    return results
