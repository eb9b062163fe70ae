"""Grids of hyperparameters x seeds, run as one compiled, batched, sharded job.

``sweep`` builds the cartesian product of the grid, pairs every configuration
with every seed, and trains all those agents with the same per-agent code as
:func:`jaxqnav.train` (``vmap`` over agents is applied once, in
:func:`jaxqnav.training.run_agents`; tiles and devices in :mod:`jaxqnav.runner`).

Layout of a batch (speed only; no result depends on it):

* agents are ordered by horizon T (then by configuration and seed) and cut
  into *tiles* of a few hundred agents; each tile runs its own step loop until
  its last agent finishes, so a short-horizon tile never waits for a long one
  (sweeping T costs about what running each T alone does), and a tile's
  Q-tables stay in the core's cache;
* tiles are dealt round-robin to the devices (``shard_map`` over all local
  devices; on a CPU one device per core, see :mod:`jaxqnav._devices`);
* a sweep larger than the memory budget runs in chunks (and a long chunk in
  blocks); one :class:`~jaxqnav.runner.BatchPlan` for the whole sweep (its
  code paths, tile and call size, decided from every configuration and the
  largest block) makes every chunk, block, worker share and resumed run one
  compiled program.

Seed ``s`` of every configuration uses ``seed_key(key, s) =
jax.random.fold_in(key, s)``, so ``ds.sel(alpha=..., seed=s)`` equals
``jq.train(env, params, hp_of_that_cell, seed_key(key, s), num_episodes)``
bit for bit.
"""

from __future__ import annotations

import dataclasses
import itertools
import json
import math
import os
import time
from typing import Mapping, NamedTuple, Sequence

import numpy as np
import jax
import jax.numpy as jnp

from . import greedy_success as test_phase
from . import rng
from .envs.contract import params_fields, used_params
from .hparams import CODE_FIELDS, HPARAM_FIELDS, HParams, validate_hparams, variant_of
from .backends import resolve_backend, validate_backend
from .runner import BatchPlan, bytes_per_agent, plan_batch, run_local
from .training import DEFAULT_BLOCK_STEPS, check_track_memory, validate_run_args

__all__ = ["sweep", "run_batch", "seed_key", "seed_words", "sweep_configs", "sweepable_params", "DEFAULT_TILE",
           "validate_per_seed_params", "sweep_manifest"]

DEFAULT_TILE = 512
# Scalar grid-world params that may be swept beside the hyperparameters when
# no params are given to check against (any scalar field of the env's params
# may be swept: see :func:`sweepable_params`).
SWEEPABLE_PARAMS = ("reward_goal", "reward_collision", "reward_step", "reward_diagonal_step",
                    "move_probability")


def sweepable_params(params) -> tuple[str, ...]:
    """The env-param fields a grid may name: every scalar (0-d) numeric field
    of ``params`` (``SWEEPABLE_PARAMS`` when ``params`` is None)."""
    if params is None:
        return SWEEPABLE_PARAMS
    names = []
    for f in dataclasses.fields(params):
        value = np.asarray(getattr(params, f.name))
        if value.ndim == 0 and (np.issubdtype(value.dtype, np.number)):
            names.append(f.name)
    return tuple(names)


def seed_key(key: jax.Array, seed) -> jax.Array:
    """The key of seed ``seed`` in a sweep with root ``key``: ``fold_in(key, seed)``."""
    return jax.random.fold_in(key, seed)


@jax.jit
def _seed_words_jit(key, seeds):
    return jax.random.key_data(rng.hash32_key(jax.vmap(lambda s: seed_key(key, s))(seeds)))


def seed_words(key: jax.Array, num_seeds: int) -> np.ndarray:
    """uint32 ``[num_seeds, 2]``: the hash32 words of ``seed_key(key, s)`` for
    every seed, as the trainer uses them."""
    return np.asarray(_seed_words_jit(key, jnp.arange(num_seeds)))


# ------------------------------------------------------------------ configs
def _grid_values(name: str, values) -> list:
    if isinstance(values, (str, bytes)) or not isinstance(values, Sequence | np.ndarray):
        raise ValueError(f"grid[{name!r}]: must be a list of values, got {values!r}")
    values = list(values)
    if not values:
        raise ValueError(f"grid[{name!r}]: the list of values is empty")
    if name in CODE_FIELDS:
        table = CODE_FIELDS[name]
        for v in values:
            if not isinstance(v, str) or v not in table:
                raise ValueError(f"grid[{name!r}]: unknown kind {v!r}; valid: {sorted(table)}")
        if len(set(values)) != len(values):
            raise ValueError(f"grid[{name!r}]: values repeat: {values}")
        return values
    for v in values:
        if isinstance(v, bool) or not isinstance(v, (int, float, np.integer, np.floating)):
            raise ValueError(f"grid[{name!r}]: values must be numbers, got {v!r}")
    if len(set(values)) != len(values):
        raise ValueError(f"grid[{name!r}]: values repeat: {values}")
    return values


def sweep_configs(grid: Mapping[str, Sequence], base: HParams | None = None, params=None, env=None):
    """Validate ``grid`` and list its configurations.

    Args:
      grid: dict of HParams field or scalar env-param field -> list of values.
      base: HParams for the fields not in the grid.
      params: the env's params (names the sweepable env fields; without it
        only ``SWEEPABLE_PARAMS``).
      env: when given with ``params``, a swept env field the env never reads
        (:func:`jaxqnav.envs.contract.used_params`) is refused, and every swept env value is
        checked by ``env.validate_params`` (one field at a time) before
        anything runs.

    Returns:
      ``(names, values, hp_list, param_updates)``: grid keys in order, their
      value lists, one :class:`HParams` per configuration (C-order over the
      grid) and one dict of swept env-param values per configuration.
    """
    base = HParams() if base is None else base
    if not isinstance(grid, Mapping):
        raise ValueError(f"grid: must be a dict of name -> list of values, got {type(grid).__name__}")
    names = list(grid)
    env_fields = sweepable_params(params)
    valid = set(HPARAM_FIELDS) | set(env_fields)
    for name in names:
        if name not in valid:
            raise ValueError(
                f"grid: unknown key {name!r}; valid keys: HParams fields {list(HPARAM_FIELDS)} "
                f"and scalar env params {list(env_fields)}"
            )
    if env is not None and params is not None:
        _check_read(env, params, [n for n in names if n not in HPARAM_FIELDS], "grid[{}]")
    values = [_grid_values(n, grid[n]) for n in names]
    hps, updates = [], []
    for combo in itertools.product(*values):
        hp_changes = {n: v for n, v in zip(names, combo) if n in HPARAM_FIELDS}
        hp = dataclasses.replace(base, **hp_changes)
        hps.append(hp)
        updates.append({n: v for n, v in zip(names, combo) if n not in HPARAM_FIELDS})
    # One validation of everything, as arrays, before anything is compiled.
    stacked = HParams(**{f: np.array([getattr(h, f) for h in hps]) for f in HPARAM_FIELDS})
    for name, vals in zip(names, values):
        if name in HPARAM_FIELDS:
            try:
                validate_hparams(dataclasses.replace(HParams(), **{name: np.array(
                    [CODE_FIELDS[name][v] if name in CODE_FIELDS else v for v in vals])}))
            except ValueError as err:
                raise ValueError(f"grid[{name!r}]: {err}") from None
    validate_hparams(stacked)
    _check_hparams_read(names, values, hps)
    for name, vals in zip(names, values):
        if name in HPARAM_FIELDS:
            continue
        if not all(isinstance(v, (int, float, np.number)) and not isinstance(v, bool) and math.isfinite(float(v))
                   for v in vals):
            raise ValueError(f"grid[{name!r}]: values must be finite numbers, got {vals}")
        if name == "move_probability" and not all(0.0 <= float(v) <= 1.0 for v in vals):
            raise ValueError(f"grid['move_probability']: values must be in [0, 1], got {vals}")
        if env is not None and params is not None and hasattr(env, "validate_params"):
            dtype = np.asarray(getattr(params, name)).dtype
            for v in vals:
                try:
                    env.validate_params(params.replace(**{name: np.asarray(v, dtype)}))
                except ValueError as err:
                    raise ValueError(f"grid[{name!r}] = {v}: {err}") from None
    return names, values, hps, updates


def validate_per_seed_params(per_seed_params, env, params, num_seeds: int, grid_names=()) -> dict:
    """Check ``sweep``'s ``per_seed_params``: known fields, leading axis
    ``num_seeds``, the field's shape after it, and every seed's params valid
    for ``env`` (e.g. a reachable goal on each map).

    Returns:
      dict of field -> NumPy array in the field's dtype.

    Raises:
      ValueError: naming the field (and the seed whose params are invalid).
    """
    if not per_seed_params:
        return {}
    if not isinstance(per_seed_params, Mapping):
        raise ValueError(f"per_seed_params: expected a dict of params field -> array, got "
                         f"{type(per_seed_params).__name__}")
    fields = [f.name for f in dataclasses.fields(params)]
    out = {}
    for name, value in per_seed_params.items():
        if name not in fields:
            raise ValueError(f"per_seed_params: unknown field {name!r}; params fields: {fields}")
        if name in grid_names:
            raise ValueError(f"per_seed_params: {name!r} is also a grid key; sweep it one way only")
        base = np.asarray(getattr(params, name))
        arr = np.asarray(value)
        if arr.shape != (num_seeds,) + base.shape:
            raise ValueError(f"per_seed_params[{name!r}]: expected shape {[num_seeds] + list(base.shape)} "
                             f"(num_seeds x the field's shape), got {list(arr.shape)}")
        if base.dtype == bool and arr.dtype != bool and not np.isin(arr, (0, 1)).all():
            raise ValueError(f"per_seed_params[{name!r}]: entries must be booleans")
        out[name] = np.ascontiguousarray(arr.astype(base.dtype))
    if hasattr(env, "validate_params"):
        for s in range(num_seeds):
            try:
                env.validate_params(params.replace(**{n: v[s] for n, v in out.items()}))
            except ValueError as err:
                raise ValueError(f"per_seed_params: seed {s}: {err}") from None
    return out


def _check_layout(tile, block_steps) -> None:
    for name, value in (("tile", tile), ("block_steps", block_steps)):
        if isinstance(value, bool) or not isinstance(value, (int, np.integer)) or value < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")


# HParams fields that only some kinds read: field -> (the kind field, the codes that read it).
# A grid over such a field where no configuration has a kind that reads it would run copies
# of one run under several labels (the epsilon-greedy bound and the test phase read neither).
_READ_BY = {
    **{f: ("exploration", {"boltzmann"}) for f in ("temperature", "temperature_schedule")},
    "temperature_end": ("temperature_schedule", {"exponential", "linear"}),
    "temperature_decay": ("temperature_schedule", {"exponential"}),
    "temperature_decay_episodes": ("temperature_schedule", {"linear"}),
    "epsilon_end": ("epsilon_schedule", {"exponential", "linear"}),
    "epsilon_decay": ("epsilon_schedule", {"exponential"}),
    "epsilon_decay_episodes": ("epsilon_schedule", {"linear"}),
}
_EXPLORATION_OF = {"temperature": "boltzmann", "epsilon": "epsilon_greedy"}


def _kind_name(field, value) -> str:
    codes = CODE_FIELDS[field]
    if isinstance(value, str):
        return value
    return {v: k for k, v in codes.items()}[int(np.asarray(value))]


def _check_hparams_read(names, values, hps) -> None:
    """``ValueError`` for a grid over an HParams field that no configuration's kinds read
    (``temperature`` without Boltzmann exploration, ``epsilon_decay`` without an exponential
    epsilon schedule, ...): every value would give the same run."""
    for name, vals in zip(names, values):
        if name not in _READ_BY or len(vals) < 2:
            continue
        kind_field, readers = _READ_BY[name]
        family = name.split("_")[0]  # the schedule fields are read only under their exploration too

        def reads(hp):
            if family in _EXPLORATION_OF and _kind_name("exploration", hp.exploration) != _EXPLORATION_OF[family]:
                return False
            return _kind_name(kind_field, getattr(hp, kind_field)) in readers

        if not any(reads(hp) for hp in hps):
            kinds = sorted({_kind_name(kind_field, getattr(hp, kind_field)) for hp in hps})
            explorations = sorted({_kind_name("exploration", hp.exploration) for hp in hps})
            seen = f"{kind_field} {kinds}" + ("" if kind_field == "exploration" else f", exploration {explorations}")
            raise ValueError(f"grid[{name!r}]: no configuration reads it ({seen}; it is read with {kind_field} in "
                             f"{sorted(readers)}), so every value would give the same run")


def _check_read(env, params, names, label: str) -> None:
    """``ValueError`` for a params field ``env`` accepts but never reads: a
    sweep over it would give one run under several labels."""
    reads = used_params(env, params)
    for name in names:
        if name not in reads:
            raise ValueError(f"{label.format(repr(name))}: {getattr(env, 'name', type(env).__name__)} never reads "
                             f"{name!r} with its spec {getattr(env, 'spec', None)}, so every value would give the "
                             f"same run; the fields it reads: {sorted(reads)}")


def _validate_swept_rows(env, params, swept: dict, n_agents: int) -> None:
    """Each agent's params (``params`` with its row of ``swept``) checked by
    ``env.validate_params`` like :func:`jaxqnav.make`'s, once per distinct row
    (a row may change a field's shape, e.g. a goal schedule ``next_goals``
    where the base params have none; the env checks it)."""
    fields = params_fields(params)
    for name, v in swept.items():
        if name not in fields:
            raise ValueError(f"swept_params: unknown field {name!r} of {type(params).__name__}; fields: {list(fields)}")
        if v.shape[:1] != (n_agents,):
            raise ValueError(f"swept_params[{name!r}]: leading axis must be {n_agents}, got shape {v.shape}")
    if not swept:
        return
    _check_read(env, params, list(swept), "swept_params[{}]")
    rows = np.concatenate([np.ascontiguousarray(v).reshape(n_agents, -1).view(np.uint8).reshape(n_agents, -1)
                           for v in swept.values()], axis=1)
    _, first = np.unique(rows, axis=0, return_index=True)
    for i in np.sort(first):
        try:
            env.validate_params(params.replace(**{n: v[i] for n, v in swept.items()}))
        except ValueError as err:
            raise ValueError(f"swept_params: agent {int(i)}: {err}") from None


def _default_budget() -> int:
    try:
        with open("/proc/meminfo") as f:
            info = dict(line.split(":", 1) for line in f)
        available = int(info["MemAvailable"].split()[0]) * 1024
    except (OSError, KeyError, ValueError):
        available = 4 * 2**30
    # Chunks only bound memory: tiles run one after another anyway, so a
    # bigger chunk is not faster. An eighth of the free memory, at most 1 GiB.
    return min(available // 8, 2**30)


def _json(obj) -> str:
    def default(o):
        if isinstance(o, (np.ndarray, jax.Array)):
            return np.asarray(o).tolist()
        if isinstance(o, np.generic):
            return o.item()
        return str(o)

    return json.dumps(obj, default=default, sort_keys=True)


def run_batch(env, params, hp: HParams, keys: jax.Array, num_episodes: int, *,
              swept_params: Mapping[str, np.ndarray] | None = None,
              episode_limits: np.ndarray | None = None, keep_q: bool = True,
              memory_budget: int | None = None, tile: int = DEFAULT_TILE,
              block_steps: int = DEFAULT_BLOCK_STEPS, devices: int | None = None,
              workers: int | str | None = "auto", snapshots: Sequence[int] | None = None,
              backend: str = "auto") -> dict:
    """Train a flat batch of B agents, each with its own hyperparameters and key.

    The batch is ordered by horizon, cut into tiles, dealt to the devices (or
    worker processes) and run in chunks that fit ``memory_budget``; results
    come back in the caller's order, and agent ``i`` equals
    ``train(env, params.replace(**swept_i), hp_i, keys[i], num_episodes)``.

    Args:
      env, params: environment and shared params.
      hp: :class:`HParams` whose fields are arrays with leading axis B
        (validated here).
      keys: B JAX keys (or, equivalently, their ``hash32`` words: uint32
        ``[B, 2]`` as from ``jax.random.key_data(jaxqnav.rng.hash32_key(keys))``).
      num_episodes: episodes per agent.
      swept_params: optional dict of params fields with leading axis B
        (e.g. ``{"goal": int array [B, 2]}``), replacing those of ``params``
        per agent.
      episode_limits: optional int ``[B]``: agent ``i`` stops after
        ``episode_limits[i] <= num_episodes`` episodes (its later metrics are
        zero). A run's first ``e`` episodes do not depend on how many follow,
        so this gives "the agent after e episodes" for many ``e`` at once.
      keep_q: also return the final and mean Q-tables.
      snapshots: optional increasing episode counts in ``[1, num_episodes]``:
        also return each agent's table and averaged table as they were when
        it finished that many episodes, recorded during the one run (the
        averaged table at ``e`` equals that of the same agent trained for
        ``e`` episodes; an agent stopped earlier by ``episode_limits`` keeps
        its final tables there).
      memory_budget, tile, block_steps, devices: see :func:`sweep`.
      workers: ``0`` runs in this process on its devices; ``n > 0`` on ``n``
        worker processes pinned one per core (see :mod:`jaxqnav._workers`);
        ``"auto"`` (default) uses one worker per core on a multi-core CPU
        when the batch is big enough to repay their start (about 3 s). The
        native kernel always runs in this process (it threads over the cores).
      backend: ``"auto"``, ``"jax"`` or ``"native"`` (:mod:`jaxqnav.backends`;
        results do not depend on it).

    Returns:
      dict of numpy arrays: ``return``, ``length``, ``success``,
      ``collisions`` ``[B, num_episodes]`` and, with ``keep_q``, ``q`` and
      ``q_mean`` ``[B, num_states, num_actions]``; with ``snapshots``,
      ``q_snapshots`` and ``q_mean_snapshots`` ``[B, len(snapshots),
      num_states, num_actions]``.
    """
    validate_run_args(env, num_episodes)
    validate_backend(backend)
    snapshots = validate_snapshots(snapshots, num_episodes)
    _check_layout(tile, block_steps)
    validate_hparams(hp)
    check_track_memory(env, hp)
    stacked = {f: np.asarray(getattr(hp, f)) for f in HPARAM_FIELDS}
    n_agents = max(np.size(v) for v in stacked.values())
    stacked = {f: np.ascontiguousarray(np.broadcast_to(v, (n_agents,))) for f, v in stacked.items()}
    typed = jnp.issubdtype(getattr(keys, "dtype", np.float32), jax.dtypes.prng_key)
    expected = (n_agents,) if typed else (n_agents, 2)
    if tuple(keys.shape) != expected:
        raise ValueError(f"keys: expected {n_agents} keys (one per agent), got shape {tuple(keys.shape)}")
    swept = {n: np.asarray(v) for n, v in (swept_params or {}).items()}
    _validate_swept_rows(env, params, swept, n_agents)
    limits = np.full(n_agents, num_episodes, np.int32) if episode_limits is None else \
        np.asarray(episode_limits, np.int32)
    if limits.shape != (n_agents,) or limits.min() < 0 or limits.max() > num_episodes:
        raise ValueError(f"episode_limits: expected {n_agents} integers in [0, {num_episodes}]")
    budget = _default_budget() if memory_budget is None else int(memory_budget)
    variant = variant_of(HParams(**stacked))._replace(q_mean=bool(keep_q) or bool(snapshots), snapshots=snapshots)
    per_agent = bytes_per_agent(env, num_episodes, keep_q, params=params, variant=variant)
    if budget < per_agent:
        raise ValueError(
            f"memory_budget: {budget} bytes is less than one agent needs ({per_agent} bytes)"
        )
    # hash32 words of every agent's key: what the trainer derives from it.
    key_words = np.asarray(jax.random.key_data(rng.hash32_key(keys))) if typed else \
        np.asarray(keys, np.uint32)

    resolved = resolve_backend(backend, env, HParams(**stacked), variant, tuple(swept), params)
    n_workers = _choose_workers(workers, n_agents, num_episodes, stacked["max_steps"], resolved)
    plan = _plan(env, params, num_episodes, variant, n_agents, n_workers, tile, devices, block_steps, budget,
                 resolved)
    return _run_planned(env, params, stacked, key_words, swept, limits, num_episodes, keep_q, plan, n_workers)


def _plan(env, params, num_episodes, variant, max_block, n_workers, tile, devices, block_steps, budget,
          backend="jax") -> BatchPlan:
    """The plan of calls of at most ``max_block`` agents, in this process or
    shared among ``n_workers`` single-device workers (never for the native
    kernel: :func:`_choose_workers`)."""
    if n_workers:
        return plan_batch(env, params, num_episodes, variant, max_agents=math.ceil(max_block / n_workers),
                          tile=tile, devices=1, block_steps=block_steps, budget=budget // n_workers)
    return plan_batch(env, params, num_episodes, variant, max_agents=max_block, tile=tile, devices=devices,
                      block_steps=block_steps, budget=budget, backend=backend)


def _run_planned(env, params, stacked, key_words, swept, limits, num_episodes, keep_q, plan: BatchPlan,
                 n_workers: int) -> dict:
    """Run validated agent arrays with ``plan``, here or on the worker pool."""
    args = dict(env=env, num_episodes=num_episodes, keep_q=keep_q, plan=plan)
    if n_workers == 0:
        return run_local(params=params, stacked=stacked, key_words=key_words, swept=swept, limits=limits, **args)

    from ._workers import get_pool

    n_agents = len(limits)
    pool = get_pool(n_workers)
    # Deal horizon-ordered tiles round-robin so that workers get equal work.
    order = np.argsort(stacked["max_steps"], kind="stable")
    share = [order[w::n_workers] for w in range(n_workers)]
    host_params = jax.tree.map(np.asarray, params)
    tasks = [("jaxqnav.runner:run_local", dict(params=host_params, stacked={f: v[idx] for f, v in stacked.items()},
                                 key_words=key_words[idx], swept={n: v[idx] for n, v in swept.items()},
                                 limits=limits[idx], **args))
             for idx in share if len(idx)]
    parts = pool.map(tasks)
    results = {k: np.empty((n_agents,) + v.shape[1:], v.dtype) for k, v in parts[0].items()}
    for idx, part in zip([idx for idx in share if len(idx)], parts):
        for k, v in part.items():
            results[k][idx] = v
    return results


def validate_snapshots(snapshots, num_episodes: int, name: str = "snapshots") -> tuple[int, ...]:
    """``snapshots`` as a tuple of strictly increasing ints in ``[1, num_episodes]``
    (``()`` for None); ``ValueError`` naming ``name`` otherwise."""
    if snapshots is None:
        return ()
    values = list(snapshots) if isinstance(snapshots, (Sequence, np.ndarray)) and \
        not isinstance(snapshots, (str, bytes)) else None
    if not values or any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) for v in values):
        raise ValueError(f"{name}: expected a non-empty list of episode counts (integers), got {snapshots!r}")
    if any(b <= a for a, b in zip(values, values[1:])) or values[0] < 1 or values[-1] > num_episodes:
        raise ValueError(f"{name}: expected strictly increasing episode counts in [1, {num_episodes}], "
                         f"got {[int(v) for v in values]}")
    return tuple(int(v) for v in values)


# Below this many estimated agent-steps, starting worker processes (about 3 s
# for the imports and the compile) costs more than it saves.
_WORKER_MIN_STEPS = 3e8


def _choose_workers(workers, n_agents, num_episodes, max_steps, backend: str = "jax") -> int:
    """Worker processes for a batch (``workers`` checked whatever the backend;
    0 for the native kernel, which threads over the cores itself)."""
    n = _requested_workers(workers, n_agents, num_episodes, max_steps)
    return 0 if backend == "native" else n


def _requested_workers(workers, n_agents, num_episodes, max_steps) -> int:
    if workers is None or workers == 0:
        return 0
    if isinstance(workers, str):
        if workers != "auto":
            raise ValueError(f"workers: expected an integer >= 0 or 'auto', got {workers!r}")
        from ._devices import usable_cores

        cores = usable_cores()
        if cores < 2 or jax.default_backend() != "cpu" or os.environ.get("JAXQNAV_WORKER_CORE"):
            return 0
        # early episodes of untrained agents run to the horizon; later ones are shorter
        estimate = n_agents * num_episodes * float(np.minimum(np.mean(max_steps), 50.0))
        return cores if estimate >= _WORKER_MIN_STEPS else 0
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 0:
        raise ValueError(f"workers: expected an integer >= 0 or 'auto', got {workers!r}")
    return int(workers)


def _chunk_agents(n_agents: int, budget: int, per_agent: int, backend: str = "jax") -> int:
    """Agents per chunk: what the memory budget holds, and no more than a
    sixteenth of the sweep (that cap is never below 4,096 agents, or
    ``NATIVE_PROGRESS_MIN_AGENTS`` for the native kernel, whose agents are
    faster and whose calls cost as much), so that a long sweep saves its work
    and reports progress often."""
    least = NATIVE_PROGRESS_MIN_AGENTS if backend == "native" else 4096
    cap = max(least, math.ceil(n_agents / 16))
    return int(max(1, min(budget // per_agent, cap, n_agents)))


def _progress_bar(total: int, initial: int, progress):
    from tqdm.auto import tqdm

    # progress None: a bar only on a terminal (tqdm's disable=None rule).
    disable = None if progress is None else not progress
    return tqdm(total=total, initial=initial, disable=disable, unit=" agents", unit_scale=True,
                desc="jaxqnav sweep", dynamic_ncols=True, leave=False,
                mininterval=0.0, miniters=1)  # updates come once per block of agents: draw each one


# A chunk bigger than this many agents runs in up to this many blocks of
# agents, so that the progress bar moves inside a long chunk (a block is
# never smaller than PROGRESS_MIN_AGENTS, which keeps the calls efficient).
PROGRESS_BLOCKS = 8
PROGRESS_MIN_AGENTS = 8192
# The native kernel steps an agent several times faster than the JAX path and
# pays a few milliseconds per call around it, so its blocks are larger: about as
# long in time as the JAX path's (measured: 112 calls of 8,930 agents, E = 2,
# spent 30 % of a 1M-agent sweep outside the kernel).
NATIVE_PROGRESS_MIN_AGENTS = 65536


def _agent_blocks(start: int, stop: int, backend: str = "jax") -> list[tuple[int, int]]:
    """``[start, stop)`` cut into at most ``PROGRESS_BLOCKS`` near-equal
    blocks of at least ``PROGRESS_MIN_AGENTS`` agents (``NATIVE_PROGRESS_MIN_AGENTS``
    for the native kernel; one block if smaller)."""
    n = stop - start
    least = NATIVE_PROGRESS_MIN_AGENTS if backend == "native" else PROGRESS_MIN_AGENTS
    count = max(1, min(PROGRESS_BLOCKS, n // least))
    edges = start + (np.arange(count + 1) * n) // count
    return [(int(a), int(b)) for a, b in zip(edges[:-1], edges[1:])]


def sweep(env, params, grid: Mapping[str, Sequence], num_seeds: int, num_episodes: int, *,
          hp: HParams | None = None, key: jax.Array | None = None, keep_q: bool = False,
          memory_budget: int | None = None, tile: int = DEFAULT_TILE,
          block_steps: int = DEFAULT_BLOCK_STEPS, devices: int | None = None,
          workers: int | str | None = "auto", out: str | os.PathLike | None = None, overwrite: bool = False,
          progress: bool | None = None, chunk_agents: int | None = None,
          process_index: int | None = None, process_count: int | None = None,
          per_seed_params: Mapping[str, np.ndarray] | None = None, metadata: Mapping[str, str] | None = None,
          greedy_success: bool = True, greedy_trials: int = 100, backend: str = "auto", logger=None):
    """Train every configuration of ``grid`` x ``num_seeds`` seeds in one batch.

    Args:
      env, params: the environment and its params (shared by all agents
        except for env params named in ``grid``).
      grid: dict of HParams field (or scalar env param) -> list of values,
        e.g. ``{"alpha": [0.1, 0.5], "max_steps": [100, 200]}``. Kinds are
        given by name (``{"exploration": ["epsilon_greedy", "boltzmann"]}``).
      num_seeds: seeds per configuration (seed coordinates ``0..num_seeds-1``).
      num_episodes: episodes per agent.
      hp: base :class:`HParams` for the fields not in ``grid``.
      key: root key (default ``jax.random.key(0)``); seed ``s`` runs with
        ``seed_key(key, s)``.
      keep_q: also return the final and mean Q-tables (``q``, ``q_mean``).
      memory_budget: bytes of working memory for one chunk of agents
        (default an eighth of the available RAM, at most 1 GiB).
      tile, block_steps, devices, workers: batch layout and worker
        processes (speed only; results do not depend on them), see
        :func:`run_batch`.
      out: a folder to persist the sweep in (see :mod:`jaxqnav.results`):
        each chunk is written as it finishes; calling again with the same
        folder and config resumes (finished chunks are skipped, the result
        is bit-identical); a folder of a different sweep raises
        ``ValueError`` unless ``overwrite``.
      overwrite: replace whatever jaxqnav sweep ``out`` holds.
      progress: a progress bar over agents, with agent-steps/s and ETA,
        moving after every block of a chunk (None: only on a terminal).
      chunk_agents: agents per chunk (default from ``memory_budget``; a
        resumed folder keeps the plan it was started with).
      process_index, process_count: run only the chunks ``i`` with
        ``i % process_count == process_index`` (default
        ``jax.process_index()`` / ``jax.process_count()``, i.e. the hosts of
        ``jax.distributed.initialize()``); needs ``out`` when
        ``process_count > 1``.
      per_seed_params: dict of env-params field -> array with leading axis
        ``num_seeds``: seed ``s`` of every configuration runs with
        ``params.replace(field=value[s])`` (e.g. one random map per seed:
        ``{"obstacle_map": maps}`` with ``maps`` bool ``[num_seeds, H, W]``
        from :mod:`jaxqnav.envs.generators`). Each seed's params are checked
        by the env first. The values are stored in the manifest and returned
        as variables of the Dataset (dims ``("seed", ...)``).
      metadata: extra string attributes stored in the manifest and the
        Dataset's attrs (not part of the sweep's identity; e.g. the CLI's
        config file).
      logger: an experiment tracker (:class:`jaxqnav.tracking.Logger`, e.g.
        ``jaxqnav.tracking.make_logger("csv", folder)``): ``log_chunk`` after each
        chunk this call computes, ``log_sweep`` with the finished Dataset; it never
        changes a result.
      greedy_success: record each agent's test phase at the end of training
        (:mod:`jaxqnav.greedy_success`): the probability that the greedy
        policy of its last table (``greedy_success``) and of its averaged
        table (``greedy_success_mean``, seed 003's test table) reaches the
        goal within its T; exact by DP where the cell model applies, else
        Monte Carlo with ``greedy_trials`` episodes (the variables' ``method``
        attribute says which). False skips it (no averaged table is tracked
        then, unless ``keep_q``).
      greedy_trials: Monte Carlo episodes per agent and table.
      backend: ``"auto"`` (the native kernel where it supports the whole
        sweep on a CPU, else the JAX path), ``"jax"`` or ``"native"`` (a
        ``ValueError`` naming the unsupported field where it cannot run); see
        :mod:`jaxqnav.backends`. Results do not depend on it (bit-identical);
        the Dataset's ``training_backend`` attribute says which one the
        sweep was started with.

    Returns:
      ``xarray.Dataset`` with dims ``(*grid, "seed", "episode")`` and variables
      ``return``, ``length``, ``success``, ``collisions`` (training, while
      exploring), ``greedy_success``, ``greedy_success_mean`` ``(*grid,
      "seed")`` (the test phase) and ``q``, ``q_mean`` with dims ``(*grid,
      "seed", "state", "action")`` when ``keep_q``. With
      several processes, the process that finds every chunk on disk at its
      end returns the merged Dataset and the others return ``None``
      (``jaxqnav.load(out)`` merges them at any time).
    """
    from . import results as store_lib

    validate_run_args(env, num_episodes)
    validate_backend(backend)
    if isinstance(num_seeds, bool) or not isinstance(num_seeds, (int, np.integer)) or num_seeds < 1:
        raise ValueError(f"num_seeds: must be an integer >= 1, got {num_seeds!r}")
    _check_layout(tile, block_steps)
    names, values, hps, updates = sweep_configs(grid, hp, params, env)
    per_seed = validate_per_seed_params(per_seed_params, env, params, num_seeds, names)
    if logger is not None:
        from .tracking import Logger, chunk_record

        if not isinstance(logger, Logger):
            raise ValueError(f"logger: {type(logger).__name__} has no log_chunk, log_sweep and close methods "
                             "(see jaxqnav.tracking.Logger)")
    test_method = _test_method(env, params, names, values, greedy_success, greedy_trials)
    need_q = bool(keep_q) or test_method is not None
    for config_hp in hps:
        check_track_memory(env, config_hp)
    key = jax.random.key(0) if key is None else key
    n_configs = len(hps)
    n_agents = n_configs * num_seeds
    process_index, process_count = _process_share(process_index, process_count, out)
    budget = _default_budget() if memory_budget is None else int(memory_budget)
    # Flat agent arrays in (config, seed) order.
    stacked = {f: np.repeat(np.array([np.asarray(getattr(h, f)) for h in hps]), num_seeds) for f in HPARAM_FIELDS}
    # The code paths of the whole sweep (not of one chunk): one program for all.
    variant = variant_of(HParams(**stacked))._replace(q_mean=need_q)
    per_agent = bytes_per_agent(env, num_episodes, need_q, params=params, variant=variant)
    if budget < per_agent:
        raise ValueError(f"memory_budget: {budget} bytes is less than one agent needs ({per_agent} bytes)")
    if chunk_agents is not None and (isinstance(chunk_agents, bool) or not isinstance(chunk_agents, (int, np.integer))
                                     or chunk_agents < 1):
        raise ValueError(f"chunk_agents: must be an integer >= 1, got {chunk_agents!r}")
    swept_names = tuple(n for n in names if n not in HPARAM_FIELDS) + tuple(per_seed)
    resolved = resolve_backend(backend, env, HParams(**stacked), variant, swept_names, params)
    chunk = int(chunk_agents) if chunk_agents is not None else _chunk_agents(n_agents, budget, per_agent, resolved)

    manifest = _build_manifest(env, params, names, values, HParams() if hp is None else hp, key, num_seeds,
                               num_episodes, keep_q, n_agents, chunk, per_seed, metadata,
                               _greedy_description(test_method, greedy_trials), resolved)
    store = None
    if out is not None:
        store = store_lib.SweepStore.open(os.fspath(out), manifest, overwrite=overwrite)
        manifest = store.manifest
        chunk = int(manifest["chunk_agents"])  # a resumed folder keeps the plan it was started with
    num_chunks = int(manifest["num_chunks"])

    swept = _swept_env_values(names, updates, per_seed, params, num_seeds, n_configs)
    keys = seed_words(key, num_seeds)[np.tile(np.arange(num_seeds), n_configs)]
    # One decision about worker processes for the whole sweep (not per chunk),
    # and one plan: sized for the largest block of any chunk, done or not, so
    # a resumed run compiles the program of an uninterrupted one.
    n_workers = _choose_workers(workers, n_agents, num_episodes, stacked["max_steps"], resolved)
    chunks = [_agent_blocks(i * chunk, min(n_agents, (i + 1) * chunk), resolved) for i in range(num_chunks)]
    largest = max(stop - start for i in {0, num_chunks - 1} for start, stop in chunks[i])
    plan = _plan(env, params, num_episodes, variant, largest, n_workers, tile, devices, block_steps, budget,
                 resolved)
    # And one test-phase program: every call of it has as many agents (sized
    # from the blocks of every chunk, done or not) and takes T as a value.
    all_blocks = [b for blocks in chunks for b in blocks]
    test_tile = None if test_method is None else test_phase.sweep_tile(stacked["max_steps"], swept, all_blocks)
    run = _ChunkRun(env=env, params=params, stacked=stacked, keys=keys, swept=swept,
                    limits=np.full(n_agents, num_episodes, np.int32), num_episodes=num_episodes, need_q=need_q,
                    keep_q=bool(keep_q), plan=plan, n_workers=n_workers, test_method=test_method,
                    greedy_trials=int(greedy_trials), test_tile=test_tile)

    mine = store_lib.my_chunks(num_chunks, process_index, process_count)
    todo = [i for i in mine if store is None or not store.is_done(i, repair=True)]
    size = [chunks[i][-1][1] - chunks[i][0][0] for i in range(num_chunks)]
    collected = {}
    bar = _progress_bar(sum(size[i] for i in mine), sum(size[i] for i in mine if i not in todo), progress)
    rate = _Rate()
    claimed = []
    try:
        queue = list(todo)
        while queue:
            elsewhere = []  # chunks another run sharing the folder is computing
            for i in queue:
                if store is not None:
                    if not store.claim(i):
                        elsewhere.append(i)
                        continue
                    if store.is_done(i):  # another run finished it (and released its claim) meanwhile
                        store.release(i)
                        bar.update(size[i])
                        continue
                    claimed.append(i)
                t_chunk = time.perf_counter()
                part = _run_chunk(run, chunks[i], bar, rate, f"chunk {i + 1}/{num_chunks}")
                if store is not None:
                    store.write_chunk(i, part)
                    store.release(i)
                    claimed.remove(i)
                else:
                    collected[i] = part
                if logger is not None:  # after the chunk is safe: a logger's failure loses no work
                    logger.log_chunk(chunk_record(i, num_chunks, chunks[i][0][0], chunks[i][-1][1], part,
                                                  time.perf_counter() - t_chunk))
            # wait for the other run's chunks; those whose run died are computed here
            queue = _wait_for_claims(store, elsewhere, bar, size, progress) if elsewhere else []
    finally:
        for i in claimed:  # interrupted: leave nothing claimed
            store.release(i)
        bar.close()
    if store is not None:
        if process_count > 1 and store.missing():
            return None
        ds = store.load()
    else:
        arrays = {k: np.concatenate([collected[i][k] for i in range(num_chunks)]) if num_chunks > 1
                  else collected[0][k] for k in collected[0]}
        del collected
        ds = store_lib.assemble_dataset(manifest, arrays)
    if logger is not None:
        logger.log_sweep(ds)
    return ds


def _wait_for_claims(store, chunks: list[int], bar, size, progress, poll: float = 0.5) -> list[int]:
    """Wait while another run sharing the folder computes ``chunks`` (their claim files);
    returns those whose run died before finishing them (to be computed here)."""
    import sys

    if progress is not False:
        print(f"waiting for {len(chunks)} chunk(s) another run sharing {store.folder} is computing ...",
              file=sys.stderr, flush=True)
    pending, orphaned = list(chunks), []
    while pending:
        for i in list(pending):
            if store.is_done(i):
                pending.remove(i)
                bar.update(size[i])
            elif not store.claim_alive(i):
                pending.remove(i)
                orphaned.append(i)
        if pending:
            time.sleep(poll)
    return orphaned


def _process_share(process_index, process_count, out) -> tuple[int, int]:
    """This process's share of the chunks: ``(index, count)``, by default
    ``jax.process_index()`` / ``jax.process_count()`` (checked)."""
    process_index = jax.process_index() if process_index is None else process_index
    process_count = jax.process_count() if process_count is None else process_count
    for name, v, low in (("process_count", process_count, 1), ("process_index", process_index, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < low:
            raise ValueError(f"{name}: must be an integer >= {low}, got {v!r}")
    if process_index >= process_count:
        raise ValueError(f"process_index: must be < process_count = {process_count}, got {process_index}")
    if process_count > 1 and out is None:
        raise ValueError("out: a sweep split over several processes needs an output folder (out=...)")
    return int(process_index), int(process_count)


def _swept_env_values(names, updates, per_seed, params, num_seeds, n_configs) -> dict:
    """Per-agent env params in (config, seed) order: the grid's env keys, and
    the per-seed values (agent ``i`` = config ``i // num_seeds``, seed ``i % num_seeds``)."""
    swept = {n: np.repeat(np.array([u[n] for u in updates], np.asarray(getattr(params, n)).dtype), num_seeds)
             for n in names if n not in HPARAM_FIELDS}
    for n, v in per_seed.items():
        swept[n] = np.tile(v, (n_configs,) + (1,) * (v.ndim - 1))
    return swept


class _ChunkRun(NamedTuple):
    """Everything a chunk of a sweep runs with (the flat agent arrays, the plan, the test phase)."""

    env: object
    params: object
    stacked: dict
    keys: np.ndarray
    swept: dict
    limits: np.ndarray
    num_episodes: int
    need_q: bool
    keep_q: bool
    plan: BatchPlan
    n_workers: int
    test_method: str | None
    greedy_trials: int
    test_tile: int | None


class _Rate:
    """Agent-steps and seconds so far, for the progress bar."""

    def __init__(self):
        self.steps, self.seconds = 0, 0.0


def _run_chunk(run: _ChunkRun, blocks, bar, rate: _Rate, label: str) -> dict:
    """Train the agents of one chunk, block by block (with each block's test
    phase), moving the progress bar; returns the chunk's arrays."""
    parts = []
    for start, stop in blocks:
        t0 = time.perf_counter()
        swept = {n: v[start:stop] for n, v in run.swept.items()}
        part = _run_planned(run.env, run.params, {f: v[start:stop] for f, v in run.stacked.items()},
                            run.keys[start:stop], swept, run.limits[start:stop], run.num_episodes, run.need_q,
                            run.plan, run.n_workers)
        if run.test_method is not None:  # the test phase of this block's agents
            part["greedy_success"], part["greedy_success_mean"] = test_phase.greedy_success_of(
                part, run.env, run.params, max_steps=run.stacked["max_steps"][start:stop], swept=swept,
                key_words=run.keys[start:stop], method=run.test_method, num_trials=run.greedy_trials,
                tile=run.test_tile)
            if not run.keep_q:
                del part["q"], part["q_mean"]
        parts.append(part)
        rate.seconds += time.perf_counter() - t0
        rate.steps += int(part["length"].sum(dtype=np.int64))
        bar.set_postfix_str(f"{label}, {rate.steps / max(rate.seconds, 1e-9) / 1e6:.1f} M agent-steps/s",
                            refresh=False)
        bar.update(stop - start)
    return parts[0] if len(parts) == 1 else {k: np.concatenate([b[k] for b in parts]) for k in parts[0]}


def _test_method(env, params, names, values, greedy_success: bool, greedy_trials) -> str | None:
    """The test phase's method for the grid's env values (None: off), after
    checking ``greedy_trials``."""
    if isinstance(greedy_trials, bool) or not isinstance(greedy_trials, (int, np.integer)) or greedy_trials < 1:
        raise ValueError(f"greedy_trials: must be an integer >= 1, got {greedy_trials!r}")
    if not greedy_success:
        return None
    return test_phase.greedy_success_method(env, params, {n: v for n, v in zip(names, values)
                                                         if n not in HPARAM_FIELDS})


def _greedy_description(test_method, greedy_trials) -> str:
    """The manifest's ``greedy_success`` entry: how the test phase is computed."""
    return "off" if test_method is None else test_phase.method_description(test_method, int(greedy_trials))


def _build_manifest(env, params, names, values, base, key, num_seeds, num_episodes, keep_q, n_agents, chunk,
                    per_seed, metadata, greedy: str = "off", training_backend: str = "jax") -> dict:
    """The manifest of a sweep (:mod:`jaxqnav.results`): its config and chunk plan."""
    from . import results as store_lib

    attrs = {
        **store_lib.env_attrs(env, params),
        "base_hparams": _json({f: getattr(base, f) for f in HPARAM_FIELDS}),
        "num_episodes": num_episodes,
        "num_seeds": num_seeds,
        "root_key_data": _json(jax.random.key_data(key)),
        "root_key_impl": str(jax.random.key_impl(key)),
        "seed_key": "jax.random.fold_in(root_key, seed)",
        "jaxqnav_version": _version(),
        "jax_version": jax.__version__,
        "backend": jax.default_backend() + (" x64" if jax.config.jax_enable_x64 else ""),
        # not part of the sweep's identity: both backends give the same bits
        "training_backend": training_backend,
    }
    for k, v in (metadata or {}).items():
        if k in attrs or not isinstance(k, str) or not isinstance(v, str):
            raise ValueError(f"metadata: expected new string keys with string values, got {k!r}")
        attrs[k] = v
    extra = {"per_seed_params": {n: v.tolist() for n, v in per_seed.items()}} if per_seed else {}
    manifest = json.loads(_json(dict(
        attrs, format=store_lib.FORMAT, attrs_keys=sorted(attrs), grid_names=names, grid_values=values,
        keep_q=bool(keep_q), num_agents=n_agents, chunk_agents=chunk, greedy_success=greedy,
        num_chunks=store_lib.chunk_plan(n_agents, chunk), num_states=env.num_states,
        action_names=list(getattr(env, "action_names", range(env.num_actions))), **extra,
    )))
    return manifest


def sweep_manifest(env, params, grid: Mapping[str, Sequence], num_seeds: int, num_episodes: int, *,
                   hp: HParams | None = None, key: jax.Array | None = None, keep_q: bool = False,
                   per_seed_params: Mapping[str, np.ndarray] | None = None,
                   metadata: Mapping[str, str] | None = None, greedy_success: bool = True,
                   greedy_trials: int = 100) -> dict:
    """The manifest :func:`sweep` would write for these arguments, without
    running anything (its chunk plan is a placeholder: only the config keys
    of :data:`jaxqnav.results.CONFIG_KEYS` are meaningful). With
    :func:`jaxqnav.results.finished_result` it tells whether a folder
    already holds this sweep, finished."""
    validate_run_args(env, num_episodes)
    names, values, hps, _ = sweep_configs(grid, hp, params, env)
    per_seed = validate_per_seed_params(per_seed_params, env, params, num_seeds, names)
    key = jax.random.key(0) if key is None else key
    n_agents = len(hps) * num_seeds
    test_method = _test_method(env, params, names, values, greedy_success, greedy_trials)
    return _build_manifest(env, params, names, values, HParams() if hp is None else hp, key, num_seeds,
                           num_episodes, keep_q, n_agents, n_agents, per_seed, metadata,
                           _greedy_description(test_method, greedy_trials))


def _version() -> str:
    from . import __version__

    return __version__
