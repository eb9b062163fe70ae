"""Success-probability heatmaps over goal cells (seed 003, figures 5-8).

For every goal cell of a grid world (the start and static obstacles masked)
and every horizon T, the probability that the robot reaches the goal from
the start within T steps, for four policies:

* ``"random_fixed"``: seed 003's Algorithm 2 as written: per trial, K
  obstacles (20 on ``TeleportGrid-10x10``) are placed once ("for each trial
  do / Randomly place 20 obstacles on the grid") on cells other than the
  start and the goal, distinct unless ``GridSpec.obstacle_overlap``, and stay
  fixed while the walker moves to a uniformly chosen in-grid neighbour and is
  bounced back by obstacles (Algorithm 2's "move robot to a valid adjacent
  cell": that "valid" means on the grid and the choice is uniform is chosen
  here [003.8]). Monte Carlo only (the layout persists, so the cell is not Markov),
  with a 95 % Wilson interval;
* ``"random"``: the same walker in the environment's own dynamics (on a
  teleport grid the obstacles are re-drawn after every step, as in the world
  the learned agents train in);
* ``"learned"``: Q-learning agents trained for that goal and horizon, one per
  seed (all goals x seeds x horizons in one batch), tested greedily on the
  table of the paper's test phase: the average of the per-episode tables
  (``table="mean"``, Alg. 1 lines 13-16) or the last table (``"final"``);
* ``"optimal"``: the best achievable, P*_T from finite-horizon DP.

Where the robot's cell is Markov (static maps, teleport obstacles re-drawn
every step) ``success`` is exact for ``random``, ``learned`` and ``optimal``:
DP for the walker and the optimum, and for each learned agent the exact
success probability of its greedy policy (:mod:`jaxqnav.planning`), averaged
over seeds. ``success_mc`` holds Monte Carlo estimates with ``num_trials``
episodes for the random walkers and the learned agents (for ``wander`` grids
it is the only estimate). The learned panels come with a 95 % bootstrap
interval over seeds.

Training budget: ``num_episodes`` may be a list (e.g. ``[10, 20, 50, 100,
500]``): every agent trains once for the largest budget and its table is
recorded at each one (:func:`jaxqnav.run_batch` snapshots), giving a
``num_episodes`` dim.

Keys: training seed ``s`` uses ``fold_in(fold_in(key, 0), s)`` (the same for
every goal and horizon: common random numbers), Monte Carlo evaluation
``fold_in(key, 1)`` folded with the seed (learned) or the goal index, and
the fixed-obstacle walker ``fold_in(key, 2)`` folded with the goal index,
then the trial.
"""

from __future__ import annotations

import json
import functools
from typing import NamedTuple, Sequence

import numpy as np
import jax
import jax.numpy as jnp

from ._devices import compiler_options
from . import planning, rng
from .envs.maps import reachable_cells
from .evaluation import _evaluate_impl, greedy_policy
from .greedy_success import greedy_success_probability
from .backends import resolve_backend
from .hparams import HPARAM_FIELDS, HParams, validate_hparams, variant_of
from .results import env_attrs
from .sweeping import run_batch, seed_key

__all__ = ["POLICIES", "TABLES", "success_heatmap", "bootstrap_interval", "wilson_interval", "goal_cells",
           "fixed_obstacle_walk"]

POLICIES = ("random_fixed", "random", "learned", "optimal")
TABLES = ("mean", "final")


def bootstrap_interval(values: np.ndarray, level: float = 0.95, resamples: int = 1000,
                       seed: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Percentile bootstrap interval of the mean over the last axis: the
    one-stratum case of :func:`jaxqnav.summary.stratified_bootstrap` (so one
    bootstrap serves the heatmaps and the sweep summaries).

    Args:
      values: float ``[..., n]`` (NaNs propagate).
      level: coverage (default 95 %).
      resamples: number of bootstrap resamples.
      seed: NumPy seed of the resampling.

    Returns:
      ``(low, high)`` arrays of shape ``values.shape[:-1]``.
    """
    from .summary import stratified_bootstrap

    values = np.asarray(values, dtype=np.float64)
    _, low, high = stratified_bootstrap(values[..., None], "mean", reps=resamples, confidence=level, seed=seed)
    return low, high


def wilson_interval(successes: np.ndarray, trials: int, level: float = 0.95) -> tuple[np.ndarray, np.ndarray]:
    """Wilson score interval of a binomial proportion (``successes`` of
    ``trials``), elementwise: ``(low, high)``. Unlike the normal
    approximation it stays inside [0, 1] and is not empty at 0 or 1."""
    from scipy import stats

    z = stats.norm.ppf(0.5 + level / 2)
    n = float(trials)
    p = np.asarray(successes, np.float64) / n
    centre = (p + z * z / (2 * n)) / (1 + z * z / n)
    half = z / (1 + z * z / n) * np.sqrt(p * (1 - p) / n + z * z / (4 * n * n))
    return np.clip(centre - half, 0.0, 1.0), np.clip(centre + half, 0.0, 1.0)


def goal_cells(env, params) -> tuple[np.ndarray, np.ndarray]:
    """Goal cells of a heatmap: every cell but the start, static obstacles and the
    wandering obstacles' start cells (a goal there would start under an obstacle),
    and the subset reachable from the start (static maps).

    Returns:
      ``(goals, reachable)``: int ``[G, 2]`` (row, col) and bool ``[G]``.
    """
    spec = env.spec
    omap = np.asarray(params.obstacle_map, bool)
    start = tuple(int(v) for v in np.asarray(params.start))
    starts = np.asarray(getattr(params, "obstacle_start", np.zeros((0, 2))), np.int64).reshape(-1, 2)
    occupied = {tuple(int(v) for v in rc) for rc in starts if spec.motion == "wander" and (rc >= 0).all()}
    cells = [(r, c) for r in range(spec.height) for c in range(spec.width)
             if (r, c) != start and not omap[r, c] and (r, c) not in occupied]
    reach = reachable_cells(omap, start, spec.connectivity, corner_cutting=spec.diagonal_rule == "corner_cutting")
    return np.array(cells, np.int32).reshape(-1, 2), np.array([reach[r, c] for r, c in cells], bool)


def _q_random_walk(env, params) -> np.ndarray:
    """A table whose greedy policy (random tie-breaking) is the random walker:
    every in-grid move ties at 0, off-grid moves rank last."""
    model = planning.cell_model(env, params) if planning.has_exact_model(env, params) else None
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
def _fixed_walk_fn(env, num_trials, longest):
    spec = env.spec
    h, w, k = spec.height, spec.width, spec.n_obstacles

    def trial(params, goal_cell, start_cell, words):
        # The layout: K cells other than start and goal, distinct unless the
        # env draws overlapping obstacles, placed once for the whole trial.
        layout = env._decode_layout(words, start_cell, goal_cell) if k else jnp.zeros((0,), jnp.int32)
        walls = params.obstacle_map.reshape(-1)

        def cond(c):
            t, cell, _ = c
            return (t < longest) & (cell != goal_cell)

        def body(c):
            t, cell, _ = c
            targets, off_grid = env._targets(cell)
            valid = [~off for off in off_grid]
            n_valid = sum(v.astype(jnp.int32) for v in valid)
            (word,) = rng.stream_words(*rng.fold_words(*words, t + 1), 1)
            pick = rng.uniform_index(word, n_valid)
            target, rank = cell, jnp.int32(0)
            for v, tgt in zip(valid, targets):
                target = jnp.where(v & (rank == pick), tgt, target)
                rank = rank + v.astype(jnp.int32)
            blocked = walls[target] | jnp.any(layout == target)
            cell = jnp.where(blocked, cell, target)
            return t + 1, cell, t + 1

        t, cell, steps = jax.lax.while_loop(cond, body, (jnp.int32(0), start_cell, jnp.int32(0)))
        # steps to the goal; longest + 1 when it was not reached
        return jnp.where(cell == goal_cell, steps, longest + 1)

    def per_goal(params, goal_cell, start_cell, goal_words):
        trial_words = rng.fold_words(*goal_words, jnp.arange(num_trials, dtype=jnp.uint32))
        return jax.vmap(lambda a, b: trial(params, goal_cell, start_cell, (a, b)))(*trial_words)

    return jax.jit(jax.vmap(per_goal, in_axes=(None, 0, None, 0)), compiler_options=compiler_options())


def fixed_obstacle_walk(env, params, goals, key, num_trials: int, max_steps) -> np.ndarray:
    """Seed 003's Algorithm 2 as written, by Monte Carlo: per trial, the
    obstacles are placed once and stay; the walker moves to a uniformly
    chosen in-grid neighbour, bounced back by obstacles (and static walls).

    Args:
      env, params: a grid world and its params; the trial's K =
        ``env.spec.n_obstacles`` obstacles go on cells other than the start
        and the goal, distinct unless ``env.spec.obstacle_overlap``.
      goals: int ``[G, 2]`` goal cells (row, col).
      key: a JAX key; goal ``g``, trial ``i`` uses ``fold_in(fold_in(key, g), i)``
        (as hash32 words: the layout is the first K words of its stream, the
        move of step ``t`` one word of ``fold_in(., t + 1)``).
      num_trials: trials per goal.
      max_steps: the horizons T (ints >= 1).

    Returns:
      float ``[len(max_steps), G]``: the fraction of trials that reached the
      goal within T steps (one simulation to the longest T serves all).
    """
    horizons = np.atleast_1d(np.asarray(max_steps, np.int64))
    goals = np.asarray(goals, np.int32).reshape(-1, 2)
    w = env.spec.width
    fn = _fixed_walk_fn(env, int(num_trials), int(horizons.max()))
    root = rng.key_words(key)
    goal_words = rng.fold_words(*root, jnp.arange(len(goals), dtype=jnp.uint32))
    start_cell = jnp.int32(int(params.start[0]) * w + int(params.start[1]))
    steps = np.asarray(fn(params, jnp.asarray(goals[:, 0] * w + goals[:, 1], jnp.int32), start_cell,
                          jnp.stack(goal_words, axis=-1)))  # [G, trials]
    return (steps[None, :, :] <= horizons[:, None, None]).mean(axis=2)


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
        # q: [seeds, S, A] tables of one goal; the exact greedy success from the start
        start = (params.start[0] * env.spec.width + params.start[1]).astype(jnp.int32)
        return greedy_success_probability(model(params, goal), q, horizon, start)

    return (jax.jit(jax.vmap(optimal, in_axes=(None, 0, None))),
            jax.jit(jax.vmap(walker, in_axes=(None, 0, None))),
            jax.jit(jax.vmap(learned, in_axes=(None, 0, 0, None))))


def _budgets(num_episodes) -> tuple[list[int], bool]:
    """``(budgets, as_dim)``: an int gives one budget and no dim; a list gives
    its budgets (strictly increasing ints >= 1) and a ``num_episodes`` dim."""
    if isinstance(num_episodes, (int, np.integer)) and not isinstance(num_episodes, bool):
        if num_episodes < 1:
            raise ValueError(f"num_episodes: must be an integer >= 1, got {num_episodes!r}")
        return [int(num_episodes)], False
    if isinstance(num_episodes, (str, bytes)) or not isinstance(num_episodes, (Sequence, np.ndarray)):
        raise ValueError(f"num_episodes: expected an integer >= 1 or a list of them, got {num_episodes!r}")
    values = list(num_episodes)
    if not values:
        raise ValueError("num_episodes: the list of training budgets is empty")
    if any(isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < 1 for v in values):
        raise ValueError(f"num_episodes: budgets must be integers >= 1, got {values}")
    if any(b <= a for a, b in zip(values, values[1:])):
        raise ValueError(f"num_episodes: budgets must be strictly increasing, got {[int(v) for v in values]}")
    return [int(v) for v in values], True


def success_heatmap(env, params, hp: HParams | None = None, key: jax.Array | None = None,
                    max_steps: Sequence[int] = (100, 200, 500, 1000), num_seeds: int = 100,
                    num_episodes: int | Sequence[int] = 500, num_trials: int = 1000,
                    policies: Sequence[str] = POLICIES, *, table: str = "mean", monte_carlo: bool = True,
                    memory_budget: int | None = None, backend: str = "auto"):
    """Success probability from the start to every goal cell (module docstring).

    Args:
      env, params: a grid world and its params (``params.goal`` is replaced
        by each goal cell in turn).
      hp: training hyperparameters of the learned agents (``max_steps`` is
        replaced by each horizon). Default :class:`HParams`.
      key: root key (default ``jax.random.key(0)``).
      max_steps: horizons T.
      num_seeds: learned agents per (goal, T).
      num_episodes: their training episodes, or a strictly increasing list
        of budgets (one training run to the largest; the table recorded at
        each), which adds a ``num_episodes`` dim.
      num_trials: Monte Carlo episodes per estimate (``random_fixed`` is
        Monte Carlo only).
      policies: any of :data:`POLICIES`: ``"random_fixed"``, ``"random"``,
        ``"learned"``, ``"optimal"``.
      table: the learned agents' test-phase table: ``"mean"`` (default, the
        average of the per-episode tables, as seed 003's test phase) or
        ``"final"`` (the last table).
      monte_carlo: also estimate ``random`` and ``learned`` by simulation
        (``success_mc``; the learned ones at every budget).
      memory_budget: for training, see :func:`jaxqnav.sweep`.
      backend: the learned agents' trainer, ``"auto"``, ``"jax"`` or
        ``"native"`` (:mod:`jaxqnav.backends`; the same bits either way).

    Returns:
      ``xarray.Dataset`` with dims ``(policy, [num_episodes,] max_steps, row,
      col)`` and variables ``success``, ``success_low``, ``success_high`` (the
      95 % bootstrap interval over seeds for ``learned``, the Wilson interval
      of the Monte Carlo proportion for ``random_fixed``; equal to ``success``
      for exact policies), ``success_mc``, and ``learned_by_seed``
      ``([num_episodes,] max_steps, seed, row, col)``. Policies other than
      ``learned`` do not depend on the budget (the same values along
      ``num_episodes``). Masked cells (the start, static obstacles, the
      wandering obstacles' start cells, goals unreachable on a static map) are
      NaN; attributes list them.

    Raises:
      ValueError: naming the argument (an unknown policy or table, bad
        horizons, budgets, seeds or trials, bad hyperparameters), before
        anything is trained.
    """
    hp = HParams() if hp is None else hp
    key = jax.random.key(0) if key is None else key
    policies, horizons, budgets, budget_dim = _checked_arguments(hp, policies, table, max_steps, num_episodes,
                                                                 num_seeds, num_trials)
    setup = _setup(env, params, hp, key, horizons, budgets, num_seeds, num_trials, table, monte_carlo,
                   memory_budget, backend, budget_dim)
    maps = _Maps.empty(len(policies), len(budgets), len(horizons), num_seeds, env.spec.height, env.spec.width)
    fill = {"optimal": _optimal_map, "random_fixed": _random_fixed_map, "random": _random_map}
    trained_on = "none"  # the learned agents' trainer, when there are any
    for pi, policy in enumerate(policies):
        if policy == "learned":
            trained_on = _learned_maps(setup, maps, pi)
        else:
            fill[policy](setup, maps, pi)
            maps.repeat_over_budgets(pi)  # computed once, the same at every budget
    ds = _heatmap_dataset(setup, maps, policies)
    ds.attrs["training_backend"] = trained_on
    return ds


def _checked_arguments(hp, policies, table, max_steps, num_episodes, num_seeds, num_trials):
    """``(policies, horizons, budgets, budget_dim)`` after checking every
    argument of :func:`success_heatmap` (``ValueError`` naming it)."""
    validate_hparams(hp)
    if isinstance(policies, str):
        policies = (policies,)
    policies = tuple(policies)
    for p in policies:
        if p not in POLICIES:
            raise ValueError(f"policies: unknown policy {p!r}; valid: {list(POLICIES)}")
    if not policies or len(set(policies)) != len(policies):
        raise ValueError(f"policies: expected distinct names from {list(POLICIES)}, got {list(policies)}")
    if table not in TABLES:
        raise ValueError(f"table: must be one of {list(TABLES)} (the averaged or the last Q-table), got {table!r}")
    horizons = [int(t) for t in max_steps]
    if not horizons or any(t < 1 for t in horizons) or any(t != float(v) for t, v in zip(horizons, max_steps)):
        raise ValueError(f"max_steps: expected integers >= 1, got {list(max_steps)}")
    budgets, budget_dim = _budgets(num_episodes)
    for name, value in (("num_seeds", num_seeds), ("num_trials", num_trials)):
        if isinstance(value, bool) or not isinstance(value, int) or value < 1:
            raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")
    return policies, horizons, budgets, budget_dim


class _Setup(NamedTuple):
    """What every panel of one :func:`success_heatmap` call shares."""

    env: object
    params: object
    hp: HParams
    horizons: list
    budgets: list
    budget_dim: bool
    num_seeds: int
    num_trials: int
    table: str
    monte_carlo: bool
    memory_budget: object
    backend: str
    goals: np.ndarray  # every goal cell [n, 2]
    reachable: np.ndarray  # bool [n]
    g_all: np.ndarray  # the reachable ones [G, 2]
    exact: bool  # the exact planners apply
    train_root: jax.Array
    eval_root: jax.Array
    fixed_root: jax.Array
    start_cell: int
    fns: tuple  # the exact planners (optimal, walker, learned) or Nones

    @property
    def rows(self):
        return self.g_all[:, 0]

    @property
    def cols(self):
        return self.g_all[:, 1]


def _setup(env, params, hp, key, horizons, budgets, num_seeds, num_trials, table, monte_carlo, memory_budget,
           backend, budget_dim) -> _Setup:
    goals, reachable = goal_cells(env, params)
    # The exact planners work on the robot's cell: a learned policy that also
    # sees its neighbours is evaluated by Monte Carlo only.
    exact = planning.has_exact_model(env, params)
    train_root, eval_root, fixed_root = (jax.random.fold_in(key, i) for i in range(3))
    return _Setup(env=env, params=params, hp=hp, horizons=horizons, budgets=budgets, budget_dim=budget_dim,
                  num_seeds=num_seeds, num_trials=num_trials, table=table, monte_carlo=monte_carlo,
                  memory_budget=memory_budget, backend=backend, goals=goals, reachable=reachable,
                  g_all=goals[np.flatnonzero(reachable)], exact=exact, train_root=train_root, eval_root=eval_root,
                  fixed_root=fixed_root, start_cell=int(params.start[0]) * env.spec.width + int(params.start[1]),
                  fns=_exact_fns(env) if exact else (None, None, None))


class _Maps(NamedTuple):
    """The panels being filled: float ``[policy, budget, T, H, W]`` each, and
    the learned agents' per-seed values ``[budget, T, seed, H, W]``."""

    success: np.ndarray
    low: np.ndarray
    high: np.ndarray
    mc: np.ndarray
    by_seed: np.ndarray

    @classmethod
    def empty(cls, n_policies, n_budgets, n_horizons, num_seeds, h, w) -> "_Maps":
        shape = (n_policies, n_budgets, n_horizons, h, w)
        return cls(*(np.full(shape, np.nan) for _ in range(4)),
                   by_seed=np.full((n_budgets, n_horizons, num_seeds, h, w), np.nan))

    def repeat_over_budgets(self, pi: int) -> None:
        for arr in (self.success, self.low, self.high, self.mc):
            arr[pi][1:] = arr[pi][0]


def _optimal_map(setup: _Setup, maps: _Maps, pi: int) -> None:
    """P*_T by finite-horizon DP (NaN without an exact model)."""
    if not setup.exact:
        return
    vals = np.asarray(setup.fns[0](setup.params, jnp.asarray(setup.g_all),
                                   jnp.asarray(setup.horizons, jnp.int32)))  # [G, T, C]
    maps.success[pi][:, :, setup.rows, setup.cols] = vals[:, :, setup.start_cell].T
    maps.low[pi], maps.high[pi] = maps.success[pi], maps.success[pi]


def _random_fixed_map(setup: _Setup, maps: _Maps, pi: int) -> None:
    """Algorithm 2 as written: the walker among obstacles placed once per trial (Monte Carlo, Wilson)."""
    frac = fixed_obstacle_walk(setup.env, setup.params, setup.g_all, setup.fixed_root, setup.num_trials,
                               setup.horizons)  # [T, G]
    maps.success[pi][:, :, setup.rows, setup.cols] = frac
    maps.mc[pi] = maps.success[pi]
    lo, hi = wilson_interval(np.round(frac * setup.num_trials), setup.num_trials)
    maps.low[pi][:, :, setup.rows, setup.cols], maps.high[pi][:, :, setup.rows, setup.cols] = lo, hi


def _random_map(setup: _Setup, maps: _Maps, pi: int) -> None:
    """The random walker in the env's own dynamics: exact, and by Monte Carlo."""
    env, params, rows, cols = setup.env, setup.params, setup.rows, setup.cols
    if setup.exact:
        vals = np.asarray(setup.fns[1](params, jnp.asarray(setup.g_all), jnp.asarray(setup.horizons, jnp.int32)))
        maps.success[pi][:, :, rows, cols] = vals[:, :, setup.start_cell].T
    if setup.monte_carlo or not setup.exact:
        q_walk = _q_random_walk(env, params)
        n_goals = len(setup.g_all)
        tables = np.broadcast_to(q_walk, (n_goals,) + q_walk.shape)
        keys = jax.vmap(lambda i: jax.random.fold_in(setup.eval_root, i))(jnp.arange(n_goals))
        for ti, horizon in enumerate(setup.horizons):
            maps.mc[pi][:, ti, rows, cols] = _monte_carlo(env, params, setup.g_all, tables, keys, setup.num_trials,
                                                          horizon)
    if not setup.exact:
        maps.success[pi] = maps.mc[pi]
    maps.low[pi], maps.high[pi] = maps.success[pi], maps.success[pi]


def _learned_maps(setup: _Setup, maps: _Maps, pi: int) -> str:
    """Greedy Q-learning agents trained for each goal and T, tested on their
    test-phase table at every budget (exact DP, and Monte Carlo), with a
    bootstrap interval over seeds. Returns the trainer they ran on."""
    env, params, hp, horizons = setup.env, setup.params, setup.hp, setup.horizons
    n_goals, n_t, num_seeds = len(setup.g_all), len(horizons), setup.num_seeds
    n_agents = n_t * n_goals * num_seeds
    t_idx, g_idx, s_idx = np.unravel_index(np.arange(n_agents), (n_t, n_goals, num_seeds))
    fields = {f: np.full(n_agents, getattr(hp, f)) for f in HPARAM_FIELDS}
    fields["max_steps"] = np.asarray(horizons)[t_idx]
    seed_keys = jax.vmap(lambda s: seed_key(setup.train_root, s))(jnp.arange(num_seeds))
    agents_hp = HParams(**fields)
    snapshots = setup.budgets if setup.budget_dim else None
    # resolved here so that the Dataset can say which trainer ran; run_batch
    # then gets "jax" or "native" (and agrees with it)
    trained_on = resolve_backend(setup.backend, env, agents_hp,
                                 variant_of(agents_hp)._replace(snapshots=tuple(snapshots or ())), ("goal",), params)
    out = run_batch(env, params, agents_hp, seed_keys[jnp.asarray(s_idx)], setup.budgets[-1],
                    swept_params={"goal": setup.g_all[g_idx]}, keep_q=not setup.budget_dim,
                    snapshots=snapshots, memory_budget=setup.memory_budget, backend=trained_on)
    if setup.budget_dim:
        q_all = out["q_mean_snapshots" if setup.table == "mean" else "q_snapshots"]  # [B, n_b, S, A]
    else:
        q_all = out["q_mean" if setup.table == "mean" else "q"][:, None]
    del out
    rows, cols = setup.rows, setup.cols
    for bi in range(len(setup.budgets)):
        q = np.ascontiguousarray(q_all[:, bi])
        per_seed = np.full((n_t, n_goals, num_seeds), np.nan)
        if setup.exact:
            for ti, horizon in enumerate(horizons):
                # agents are in (T, goal, seed) order: the tables of T as [goal, seed, S, A]
                tables = q[t_idx == ti].reshape((n_goals, num_seeds) + q.shape[1:])
                step = max(1, 4096 // num_seeds)
                for g0 in range(0, n_goals, step):
                    vals = setup.fns[2](params, jnp.asarray(setup.g_all[g0:g0 + step]),
                                        jnp.asarray(tables[g0:g0 + step]), jnp.int32(horizon))
                    per_seed[ti, g0:g0 + step] = np.asarray(vals)
        if setup.monte_carlo or not setup.exact:
            per_seed_mc = np.full_like(per_seed, np.nan)
            eval_keys = jax.vmap(lambda s: jax.random.fold_in(setup.eval_root, s))(jnp.asarray(s_idx))
            for ti, horizon in enumerate(horizons):
                sel = np.flatnonzero(t_idx == ti)
                vals = _monte_carlo(env, params, setup.g_all[g_idx[sel]], q[sel], eval_keys[jnp.asarray(sel)],
                                    setup.num_trials, horizon)
                per_seed_mc[ti, g_idx[sel], s_idx[sel]] = vals
            maps.mc[pi][bi][:, rows, cols] = per_seed_mc.mean(axis=2)
            if not setup.exact:
                per_seed = per_seed_mc
        maps.success[pi][bi][:, rows, cols] = per_seed.mean(axis=2)
        lo, hi = bootstrap_interval(per_seed)
        maps.low[pi][bi][:, rows, cols], maps.high[pi][bi][:, rows, cols] = lo, hi
        maps.by_seed[bi][:, :, rows, cols] = per_seed.transpose(0, 2, 1)
    return trained_on


def _heatmap_dataset(setup: _Setup, maps: _Maps, policies) -> "xr.Dataset":
    """The labeled result of :func:`success_heatmap`."""
    import xarray as xr

    env, params, hp, spec = setup.env, setup.params, setup.hp, setup.env.spec
    h, w, budgets = spec.height, spec.width, setup.budgets
    success, low, high, mc, by_seed = maps
    masked = [tuple(int(v) for v in g) for g in setup.goals[~setup.reachable]]
    coords = {"policy": list(policies), "max_steps": setup.horizons, "row": np.arange(h), "col": np.arange(w),
              "seed": np.arange(setup.num_seeds)}
    dims = ("policy", "num_episodes", "max_steps", "row", "col")
    seed_dims = ("num_episodes", "max_steps", "seed", "row", "col")
    if setup.budget_dim:
        coords["num_episodes"] = budgets
    else:
        success, low, high, mc = (a[:, 0] for a in (success, low, high, mc))
        by_seed = by_seed[0]
        dims, seed_dims = dims[:1] + dims[2:], seed_dims[1:]
    ds = xr.Dataset(
        {
            "success": (dims, success.astype(np.float32)),
            "success_low": (dims, low.astype(np.float32)),
            "success_high": (dims, high.astype(np.float32)),
            "success_mc": (dims, mc.astype(np.float32)),
            "learned_by_seed": (seed_dims, by_seed.astype(np.float32)),
            "obstacle_map": (("row", "col"), np.asarray(params.obstacle_map, bool)),
        },
        coords=coords,
        attrs={
            # the env's id, class, spec and base params as JSON (jq.make_from rebuilds the world;
            # each cell's goal is its row and col)
            **env_attrs(env, params),
            "start": [int(v) for v in np.asarray(params.start)],
            "exact": int(setup.exact),
            "masked_unreachable_goals": json.dumps(masked),
            "num_seeds": setup.num_seeds, "num_episodes": budgets if setup.budget_dim else budgets[0],
            "num_trials": setup.num_trials,
            "table": setup.table,
            "table_meaning": ("the average of the per-episode Q-tables (seed 003's test phase)"
                              if setup.table == "mean" else "the last Q-table"),
            "hparams": json.dumps({f: (np.asarray(getattr(hp, f)).item()) for f in HPARAM_FIELDS}),
            "definition": "P(reach the goal cell from the start within max_steps steps)",
            "policies_meaning": json.dumps({p: _POLICY_MEANING[p] for p in policies}),
        },
    )
    ds["success"].attrs["long_name"] = "success probability"
    return ds


_POLICY_MEANING = {
    "random_fixed": "seed 003's Algorithm 2 as written: a random walker, the obstacles placed once per trial "
                    "(Monte Carlo, 95 % Wilson interval)",
    "random": "the random walker in the environment's dynamics (teleport: obstacles re-drawn every step)",
    "learned": "greedy Q-learning agents trained for that goal, the test-phase table, mean over seeds",
    "optimal": "P*_T, the highest success probability of any policy (finite-horizon DP)",
}
