"""Running a flat batch of agents on this process's devices.

The one piece both :mod:`jaxqnav.sweeping` (in-process runs) and
:mod:`jaxqnav._workers` (worker processes, task ``"jaxqnav.runner:run_local"``)
call, so neither imports the other.

Layout of a batch (speed only; no result depends on it): agents are ordered
by horizon T, cut into tiles of a few hundred agents that each run their own
step loop until their last agent finishes (:func:`device_batch`), and the
tiles are dealt round-robin to the local devices (``shard_map``).
"""

from __future__ import annotations

import functools
import math

import numpy as np
import jax
import jax.numpy as jnp
from jax.sharding import Mesh, NamedSharding, PartitionSpec as P

from ._devices import compiler_options
from . import rng
from .hparams import HPARAM_FIELDS, HParams, hparams_as_arrays, variant_of
from .training import METRIC_FIELDS, MIN_BATCH, run_agents

__all__ = ["run_local", "device_batch", "compiled_runner", "bytes_per_agent"]


def device_batch(env, shared_params, swept_params, hp, keys, limits, *, num_episodes, variant,
                  block_steps, tile):
    """All agents of one device: tiles one after another (``lax.map``), the
    agents of a tile in lockstep (:func:`jaxqnav.training.run_agents`).

    Shapes: every leaf of ``swept_params``, ``hp``, ``keys``, ``limits`` has a
    leading axis ``n_tiles * tile``.
    """

    def one_tile(args):
        return run_agents(env, shared_params, *args, num_episodes=num_episodes, variant=variant,
                          block_steps=block_steps)

    def tiles(x):
        return x.reshape((-1, tile) + x.shape[1:])

    out = jax.lax.map(one_tile, jax.tree.map(tiles, (swept_params, hp, keys, limits)))
    return jax.tree.map(lambda x: x.reshape((-1,) + x.shape[2:]), out)


@functools.lru_cache(maxsize=32)
def compiled_runner(env, num_episodes, variant, block_steps, tile, n_devices):
    devices = jax.local_devices()[:n_devices]
    mesh = Mesh(np.array(devices), ("agents",))

    def per_device(shared, swept, hp, key_words, limits):
        # Keys travel as their hash32 words (plain uint32) and are wrapped here,
        # inside the compiled program, so no host-side key op is compiled.
        keys = jax.random.wrap_key_data(key_words, impl=rng.HASH32)
        return device_batch(env, shared, swept, hp, keys, limits, num_episodes=num_episodes,
                             variant=variant, block_steps=block_steps, tile=tile)

    batched = P("agents")
    fn = jax.shard_map(per_device, mesh=mesh, in_specs=(P(), batched, batched, batched, batched),
                       out_specs=batched, check_vma=False)
    return jax.jit(fn, compiler_options=compiler_options()), NamedSharding(mesh, batched)


def bytes_per_agent(env, num_episodes, q_mean: bool = True, snapshots: int = 0) -> int:
    table = env.num_states * env.num_actions * 4
    # each snapshot: two carried tables and two output tables
    return (2 if q_mean else 1) * table + 4 * snapshots * table + num_episodes * 16 + 256


def run_local(env, params, stacked, key_words, swept, limits, num_episodes, keep_q, budget, tile,
               block_steps, devices, snapshots=()) -> dict:
    """Run agents in this process on its devices (also a worker's entry point:
    ``"jaxqnav.runner:run_local"``)."""
    n_agents = len(limits)
    params = jax.tree.map(jnp.asarray, params)
    snapshots = tuple(int(e) for e in snapshots)
    variant = variant_of(HParams(**stacked))._replace(q_mean=keep_q or bool(snapshots), snapshots=snapshots)
    # Order by horizon so that tiles are homogeneous in cost.
    order = np.argsort(stacked["max_steps"], kind="stable")
    n_dev = len(jax.local_devices()) if devices is None else int(devices)
    n_dev = max(1, min(n_dev, len(jax.local_devices())))
    tile = max(MIN_BATCH, min(tile, math.ceil(n_agents / n_dev)))
    per_agent = bytes_per_agent(env, num_episodes, keep_q, len(snapshots))
    group = n_dev * tile
    chunk_tiles = max(1, budget // (per_agent * group))
    chunk = min(chunk_tiles, math.ceil(n_agents / group)) * group

    runner, sharding = compiled_runner(env, num_episodes, variant, block_steps, tile, n_dev)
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
        hp_chunk = hparams_as_arrays(HParams(**{f: stacked[f][dealt] for f in HPARAM_FIELDS}))
        swept_chunk = {n: jnp.asarray(v[dealt]) for n, v in swept.items()}
        keys_chunk = np.ascontiguousarray(key_words[dealt])
        limits_chunk = jnp.asarray(np.where(active, limits[dealt], 0))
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
