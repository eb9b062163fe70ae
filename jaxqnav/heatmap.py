"""Success-probability heatmaps over goal cells (seed 003, figures 5-8).

For every goal cell of a grid world (the start and static obstacles masked)
and every horizon T, the probability that the robot reaches the goal from
the start within T steps, for three policies:

* ``"random"``: seed 003's Algorithm 2 walker (a uniformly random move to an
  in-grid neighbour, bounced back by obstacles);
* ``"learned"``: a Q-learning agent trained for that goal and horizon, one
  per seed (all goals x seeds x horizons in one batch), acting greedily;
* ``"optimal"``: the best achievable, P*_T from finite-horizon DP.

Where the robot's cell is Markov (static maps, teleport obstacles) ``success``
is exact: DP for the random and optimal policies, and for each learned agent
the exact success probability of its greedy policy (:mod:`jaxqnav.planning`),
averaged over seeds. ``success_mc`` holds Monte Carlo estimates with
``num_trials`` fresh-obstacle episodes for the random and learned policies
(for ``wander`` grids it is the only estimate). The learned panels come with
a 95 % bootstrap interval over seeds.

Keys: training seed ``s`` uses ``fold_in(fold_in(key, 0), s)`` (the same for
every goal and horizon: common random numbers), Monte Carlo evaluation
``fold_in(key, 1)`` folded with the seed (learned) or the goal index.
"""

from __future__ import annotations

import functools
from typing import Sequence

import numpy as np
import jax
import jax.numpy as jnp

from ._devices import compiler_options
from . import planning
from .envs.maps import reachable_cells
from .evaluation import _evaluate_impl, greedy_policy
from .hparams import HPARAM_FIELDS, HParams, validate_hparams
from .sweeping import run_batch, seed_key

__all__ = ["POLICIES", "success_heatmap", "bootstrap_interval", "goal_cells"]

POLICIES = ("random", "learned", "optimal")


def bootstrap_interval(values: np.ndarray, level: float = 0.95, resamples: int = 1000,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean over the last axis.

    Args:
      values: float ``[..., n]`` (NaNs propagate).
      level: coverage (default 95 %).
      resamples: number of bootstrap resamples.
      seed: NumPy seed of the resampling.

    Returns:
      ``(low, high)`` arrays of shape ``values.shape[:-1]``.
    """
    values = np.asarray(values, dtype=np.float64)
    n = values.shape[-1]
    idx = np.random.default_rng(seed).integers(0, n, size=(resamples, n))
    means = values[..., idx].mean(axis=-1)  # [..., resamples]
    tail = (1 - level) / 2 * 100
    return np.percentile(means, tail, axis=-1), np.percentile(means, 100 - tail, axis=-1)


def goal_cells(env, params) -> tuple[np.ndarray, np.ndarray]:
    """Goal cells of a heatmap: every cell but the start and static obstacles,
    and the subset reachable from the start (static maps).

    Returns:
      ``(goals, reachable)``: int ``[G, 2]`` (row, col) and bool ``[G]``.
    """
    spec = env.spec
    omap = np.asarray(params.obstacle_map, bool)
    start = tuple(int(v) for v in np.asarray(params.start))
    cells = [(r, c) for r in range(spec.height) for c in range(spec.width)
             if (r, c) != start and not omap[r, c]]
    reach = reachable_cells(omap, start, spec.connectivity, corner_cutting=spec.diagonal_rule == "corner_cutting")
    return np.array(cells, np.int32).reshape(-1, 2), np.array([reach[r, c] for r, c in cells], bool)


def _q_random_walk(env, params) -> np.ndarray:
    """A table whose greedy policy (random tie-breaking) is the random walker:
    every in-grid move ties at 0, off-grid moves rank last."""
    model = planning.cell_model(env, params) if env.spec.motion != "wander" else None
    if model is not None:
        valid = np.asarray(model.valid_move)
    else:
        h, w = env.spec.height, env.spec.width
        cells = np.arange(h * w)
        valid = np.stack([(0 <= cells // w + dr) & (cells // w + dr < h) & (0 <= cells % w + dc) & (cells % w + dc < w)
                          for dr, dc in env.action_deltas.tolist()], axis=1)
    q_cell = np.where(valid, 0.0, -1.0).astype(np.float32)
    per_cell = env.num_states // (env.spec.height * env.spec.width)
    return np.repeat(q_cell, per_cell, axis=0)  # cell+neighbours: the same row for every bit pattern


@functools.lru_cache(maxsize=16)
def _batched_evaluate(env, num_trials):
    def one(params, goal, q, key, max_steps):
        return _evaluate_impl(env, params.replace(goal=goal), q, key, max_steps, num_trials=num_trials,
                              policy=greedy_policy).success

    return jax.jit(jax.vmap(one, in_axes=(None, 0, 0, 0, None)), compiler_options=compiler_options())


def _monte_carlo(env, params, goals, tables, keys, num_trials, horizon, chunk=256):
    fn = _batched_evaluate(env, num_trials)
    out = []
    for i in range(0, len(goals), chunk):
        out.append(np.asarray(fn(params, jnp.asarray(goals[i:i + chunk]), jnp.asarray(tables[i:i + chunk]),
                                 keys[i:i + chunk], jnp.int32(horizon))))
    return np.concatenate(out)


@functools.lru_cache(maxsize=16)
def _exact_fns(env):
    def model(params, goal):
        return planning.cell_model(env, params.replace(goal=goal))

    def optimal(params, goal, horizons):
        return planning.success_probability_optimal(model(params, goal), horizons)

    def walker(params, goal, horizons):
        m = model(params, goal)
        return planning.success_probability_policy(m, planning.random_walk_policy(m), horizons)

    def learned(params, goal, q, horizon):
        m = model(params, goal)
        return planning.success_probability_policy(m, planning.greedy_policy_matrix(q), horizon)

    return (jax.jit(jax.vmap(optimal, in_axes=(None, 0, None))),
            jax.jit(jax.vmap(walker, in_axes=(None, 0, None))),
            jax.jit(jax.vmap(learned, in_axes=(None, 0, 0, None))))


def success_heatmap(env, params, hp: HParams | None = None, key: jax.Array | None = None,
                    max_steps: Sequence[int] = (100, 200, 500, 1000), num_seeds: int = 100,
                    num_episodes: int = 500, num_trials: int = 1000,
                    policies: Sequence[str] = POLICIES, *, monte_carlo: bool = True,
                    memory_budget: int | None = None):
    """Success probability from the start to every goal cell (module docstring).

    Args:
      env, params: a grid world and its params (``params.goal`` is replaced
        by each goal cell in turn).
      hp: training hyperparameters of the learned agents (``max_steps`` is
        replaced by each horizon). Default :class:`HParams`.
      key: root key (default ``jax.random.key(0)``).
      max_steps: horizons T.
      num_seeds, num_episodes: learned agents per (goal, T) and their episodes.
      num_trials: Monte Carlo episodes per estimate.
      policies: any of ``"random"``, ``"learned"``, ``"optimal"``.
      monte_carlo: also estimate by simulation (``success_mc``).
      memory_budget: for training, see :func:`jaxqnav.sweep`.

    Returns:
      ``xarray.Dataset`` with dims ``(policy, max_steps, row, col)`` and
      variables ``success``, ``success_low``, ``success_high`` (the 95 %
      bootstrap interval over seeds for ``learned``; equal to ``success`` for
      exact policies), ``success_mc``, and ``learned_by_seed``
      ``(max_steps, seed, row, col)``. Masked cells (the start, static
      obstacles, goals unreachable on a static map) are NaN; attributes list
      them.
    """
    import xarray as xr

    hp = HParams() if hp is None else hp
    key = jax.random.key(0) if key is None else key
    validate_hparams(hp)
    policies = tuple(policies)
    for p in policies:
        if p not in POLICIES:
            raise ValueError(f"policies: unknown policy {p!r}; valid: {list(POLICIES)}")
    if not policies or len(set(policies)) != len(policies):
        raise ValueError(f"policies: expected distinct names from {list(POLICIES)}, got {list(policies)}")
    horizons = [int(t) for t in max_steps]
    if not horizons or any(t < 1 for t in horizons) or any(t != float(v) for t, v in zip(horizons, max_steps)):
        raise ValueError(f"max_steps: expected integers >= 1, got {list(max_steps)}")
    for name, value in (("num_seeds", num_seeds), ("num_episodes", num_episodes), ("num_trials", num_trials)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")

    spec = env.spec
    h, w = spec.height, spec.width
    goals, reachable = goal_cells(env, params)
    use = np.flatnonzero(reachable)
    g_all = goals[use]
    n_goals, n_t = len(g_all), len(horizons)
    # The exact planners work on the robot's cell: a learned policy that also
    # sees its neighbours is evaluated by Monte Carlo only.
    exact_available = spec.observation == "cell" and (spec.motion == "static" or (
        spec.motion == "teleport" and float(np.asarray(params.move_probability)) == 1.0))
    train_root, eval_root = jax.random.fold_in(key, 0), jax.random.fold_in(key, 1)
    shape = (len(policies), n_t, h, w)
    success = np.full(shape, np.nan)
    low, high, mc = np.full(shape, np.nan), np.full(shape, np.nan), np.full(shape, np.nan)
    by_seed = np.full((n_t, num_seeds, h, w), np.nan)
    rows, cols = g_all[:, 0], g_all[:, 1]
    t_arr = jnp.asarray(horizons, jnp.int32)
    optimal_fn, walker_fn, learned_fn = _exact_fns(env) if exact_available else (None, None, None)

    for pi, policy in enumerate(policies):
        if policy == "optimal":
            if not exact_available:
                continue  # no exact planner: NaN
            vals = np.asarray(optimal_fn(params, jnp.asarray(g_all), t_arr))  # [G, T, C]
            start_cell = int(params.start[0]) * w + int(params.start[1])
            success[pi][:, rows, cols] = vals[:, :, start_cell].T
            low[pi], high[pi] = success[pi], success[pi]
        elif policy == "random":
            if exact_available:
                vals = np.asarray(walker_fn(params, jnp.asarray(g_all), t_arr))
                start_cell = int(params.start[0]) * w + int(params.start[1])
                success[pi][:, rows, cols] = vals[:, :, start_cell].T
            if monte_carlo or not exact_available:
                q_walk = _q_random_walk(env, params)
                tables = np.broadcast_to(q_walk, (n_goals,) + q_walk.shape)
                keys = jax.vmap(lambda i: jax.random.fold_in(eval_root, i))(jnp.arange(n_goals))
                for ti, horizon in enumerate(horizons):
                    mc[pi, ti][rows, cols] = _monte_carlo(env, params, g_all, tables, keys, num_trials, horizon)
            if not exact_available:
                success[pi] = mc[pi]
            low[pi], high[pi] = success[pi], success[pi]
        else:  # learned
            n_agents = n_t * n_goals * num_seeds
            t_idx, g_idx, s_idx = np.unravel_index(np.arange(n_agents), (n_t, n_goals, num_seeds))
            fields = {f: np.full(n_agents, getattr(hp, f)) for f in HPARAM_FIELDS}
            fields["max_steps"] = np.asarray(horizons)[t_idx]
            seed_keys = jax.vmap(lambda s: seed_key(train_root, s))(jnp.arange(num_seeds))
            out = run_batch(env, params, HParams(**fields), seed_keys[jnp.asarray(s_idx)], num_episodes,
                            swept_params={"goal": g_all[g_idx]}, keep_q=True, memory_budget=memory_budget)
            q = out["q"]
            per_seed = np.full((n_t, n_goals, num_seeds), np.nan)
            if exact_available:
                start_cell = int(params.start[0]) * w + int(params.start[1])
                for ti, horizon in enumerate(horizons):
                    sel = np.flatnonzero(t_idx == ti)
                    for i in range(0, len(sel), 2048):
                        part = sel[i:i + 2048]
                        vals = learned_fn(params, jnp.asarray(g_all[g_idx[part]]), jnp.asarray(q[part]),
                                          jnp.int32(horizon))
                        per_seed[ti, g_idx[part], s_idx[part]] = np.asarray(vals)[:, start_cell]
            if monte_carlo or not exact_available:
                per_seed_mc = np.full_like(per_seed, np.nan)
                eval_keys = jax.vmap(lambda s: jax.random.fold_in(eval_root, s))(jnp.asarray(s_idx))
                for ti, horizon in enumerate(horizons):
                    sel = np.flatnonzero(t_idx == ti)
                    vals = _monte_carlo(env, params, g_all[g_idx[sel]], q[sel], eval_keys[jnp.asarray(sel)],
                                        num_trials, horizon)
                    per_seed_mc[ti, g_idx[sel], s_idx[sel]] = vals
                mc[pi][:, rows, cols] = per_seed_mc.mean(axis=2)
                if not exact_available:
                    per_seed = per_seed_mc
            success[pi][:, rows, cols] = per_seed.mean(axis=2)
            lo, hi = bootstrap_interval(per_seed)
            low[pi][:, rows, cols], high[pi][:, rows, cols] = lo, hi
            by_seed[:, :, rows, cols] = per_seed.transpose(0, 2, 1)

    masked = [tuple(int(v) for v in g) for g in goals[~reachable]]
    coords = {"policy": list(policies), "max_steps": horizons, "row": np.arange(h), "col": np.arange(w),
              "seed": np.arange(num_seeds)}
    dims = ("policy", "max_steps", "row", "col")
    ds = xr.Dataset(
        {
            "success": (dims, success.astype(np.float32)),
            "success_low": (dims, low.astype(np.float32)),
            "success_high": (dims, high.astype(np.float32)),
            "success_mc": (dims, mc.astype(np.float32)),
            "learned_by_seed": (("max_steps", "seed", "row", "col"), by_seed.astype(np.float32)),
            "obstacle_map": (("row", "col"), np.asarray(params.obstacle_map, bool)),
        },
        coords=coords,
        attrs={
            "env": getattr(env, "name", type(env).__name__),
            "start": [int(v) for v in np.asarray(params.start)],
            "exact": int(exact_available),
            "masked_unreachable_goals": str(masked),
            "num_seeds": num_seeds, "num_episodes": num_episodes, "num_trials": num_trials,
            "hparams": str({f: (np.asarray(getattr(hp, f)).item()) for f in HPARAM_FIELDS}),
            "definition": "P(reach the goal cell from the start within max_steps steps)",
        },
    )
    ds["success"].attrs["long_name"] = "success probability"
    return ds
