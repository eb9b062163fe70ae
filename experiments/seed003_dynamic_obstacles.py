"""Seed 003: Q-learning on a 10x10 grid whose 20 obstacles jump after every step.

The paper (seed 003) trains an epsilon-greedy Q-learner on a 10x10 grid with
20 obstacles re-drawn uniformly after every robot step (at most 100 steps),
takes the average of the per-episode Q-tables as its final table and tests
it greedily, sweeps alpha (0.001-1), gamma (0.01-1), epsilon (0.1-0.9) and the
horizon T (100/200/500/1000), and draws success-probability heatmaps over
every goal cell (its Algorithm 2: a random walker among 20 obstacles placed
once per trial) and parameter-combination heatmaps. Here, on
``TeleportGrid-10x10`` (start (0,0), goal (9,9), 20 distinct obstacle cells),
the paper's protocol first and jaxqnav's readings beside it, every learned
number next to its exact counterpart (:mod:`jaxqnav.planning`: the cell is
Markov when the obstacles are re-drawn every step):

* success heatmaps for T = 100, 200, 500, 1000 and training budgets of 10,
  20, 50, 100 and 500 episodes (one training run per agent, the averaged
  table recorded at each budget): Algorithm 2 as written (``random_fixed``),
  the walker among obstacles re-drawn every step (``random``), greedy
  learners tested on the averaged table (mean over seeds) and P*_T; learned
  success against the budget beside both walkers, with the paper's "2-3
  times in 10 episodes" (success 0.2-0.3) marked; goal by goal, the learned map against both
  walkers (mean absolute difference, correlation, success by distance from the start) and the
  difference map;
* the same learners tested on the last table instead of the averaged one;
* the heatmap means with independently drawn obstacles
  (``obstacle_overlap=True``) beside the 20 distinct cells;
* final training success (last 10 % of episodes, mean and 95 % band over
  seeds) against alpha, gamma, epsilon and T, each beside epsilon-greedy on
  Q* (the limit of epsilon-greedy Q-learning,
  ``planning.epsilon_greedy_on_q_star``) and the best epsilon-greedy success
  (a bound, ``planning.best_epsilon_greedy_success``), and the test phase
  (greedy success of the averaged table, exact) beside P*_T;
* parameter-combination heatmaps of training success and of test-phase
  success (alpha x gamma, alpha x epsilon, gamma x epsilon; the third held at
  alpha 0.1, gamma 0.95, epsilon 0.1);
* the averaged vs the final Q-table: both greedy policies evaluated exactly
  (DP) and by Monte Carlo (``jq.evaluate``), beside P*_100;
* one greedy episode with the obstacles of every step (PNG frames and a GIF).

Outputs (in --out): ``seed003_heatmap.nc`` (averaged table, all budgets),
``seed003_heatmap_final.nc`` (last table), ``seed003_heatmap_overlap.nc``,
``seed003_sweep.nc`` (alpha x gamma x epsilon), ``seed003_horizon.nc`` (T),
``seed003_qtables.nc`` and ``seed003_heatmaps.png`` (largest budget),
``seed003_heatmaps_budget<first>.png`` (smallest budget), ``seed003_budget.png``,
``seed003_difference.png`` (learned minus Algorithm 2 as written, goal by goal, T = 100),
``seed003_sensitivity.png``, ``seed003_param_heatmaps.png`` (training),
``seed003_param_heatmaps_test.png`` (test phase), ``seed003_learning_curves.png``,
``seed003_qtables.png``, ``seed003_rollout.png`` (+ ``seed003_rollout.gif``
where matplotlib has a Pillow writer). Each file is written to a temporary
name and renamed.

Usage: python experiments/seed003_dynamic_obstacles.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

HORIZONS = (100, 200, 500, 1000)
BUDGETS = (10, 20, 50, 100, 500)
BASE = {"alpha": 0.1, "gamma": 0.95, "epsilon": 0.1}  # the seed003 preset, T = 100
FULL_GRID = {"alpha": [0.001, 0.01, 0.1, 0.3, 0.5, 1.0], "gamma": [0.01, 0.5, 0.9, 0.95, 0.99, 1.0],
             "epsilon": [0.1, 0.3, 0.5, 0.7, 0.9]}
QUICK_GRID = {"alpha": [0.01, 0.1, 1.0], "gamma": [0.5, 0.95], "epsilon": [0.1, 0.5]}
Q_ALPHAS = (0.1, 0.5, 1.0)
REGIME = (0.2, 0.3)  # the paper: the robot "reached the goal 2-3 times in 10 episodes"
FAR_GOAL = (9, 9)


def _band(values):
    from jaxqnav.plotting import mean_and_band

    mean, lo, hi = mean_and_band(np.asarray(values, float), axis=0)
    # a probability: the normal-approximation band is clipped to [0, 1]
    return float(mean), float(np.clip(lo, 0, 1)), float(np.clip(hi, 0, 1))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed003", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes (well under a minute)")
    parser.add_argument("--seeds", type=int, default=50, help="seeds per sweep configuration")
    parser.add_argument("--episodes", type=int, default=500, help="training episodes per agent")
    parser.add_argument("--heatmap-seeds", type=int, default=20, help="learned agents per goal cell and T")
    parser.add_argument("--budgets", default=",".join(map(str, BUDGETS)),
                        help="training budgets of the heatmap agents, comma-separated and increasing")
    parser.add_argument("--trials", type=int, default=1000, help="Monte Carlo episodes per estimate")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    grid = FULL_GRID
    budgets = [int(b) for b in args.budgets.split(",") if b.strip()]
    if args.quick:
        args.seeds, args.episodes, args.heatmap_seeds, args.trials = 3, 30, 2, 20
        budgets = [2, 10]
        grid = QUICK_GRID

    import jax
    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.plotting import save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav import planning
    from jaxqnav.plotting import (
        _pyplot,
        grid_q_table,
        grid_rollout,
        grid_rollout_gif,
        learning_curves,
        param_heatmaps,
        sensitivity,
        success_by_budget,
        success_heatmaps,
    )

    os.makedirs(args.out, exist_ok=True)

    def out_path(name):
        return os.path.join(args.out, name)

    env, params = jq.make("TeleportGrid-10x10")
    base_hp = jq.HParams.preset("seed003")
    model = planning.cell_model(env, params)
    start = int(params.start[0]) * env.spec.width + int(params.start[1])
    optimum = {t: float(v) for t, v in zip(HORIZONS, np.asarray(
        planning.success_probability_optimal(model, jnp.asarray(HORIZONS)))[:, start])}
    plt = _pyplot()
    timings = {}
    lines = [(f"seed 003 on TeleportGrid-10x10 (20 obstacles on 20 distinct cells, re-drawn after every step, "
              f"start (0,0), goal (9,9)); alpha {BASE['alpha']}, gamma {BASE['gamma']}, epsilon {BASE['epsilon']} "
              "unless swept")]

    # ---------------------------------------------------------------- 1. heatmaps
    t0 = time.perf_counter()
    hm_args = dict(max_steps=HORIZONS, num_seeds=args.heatmap_seeds, num_episodes=budgets, num_trials=args.trials,
                   monte_carlo=False)
    hm = jq.success_heatmap(env, params, base_hp, jax.random.key(0), table="mean", **hm_args)
    save_netcdf(hm, out_path("seed003_heatmap.nc"))
    save_figure(success_heatmaps(hm), out_path("seed003_heatmaps.png"), dpi=100, bbox_inches="tight", close=True)
    save_figure(success_heatmaps(hm, num_episodes=budgets[0]), out_path(f"seed003_heatmaps_budget{budgets[0]}.png"),
                dpi=100, bbox_inches="tight", close=True)
    save_figure(success_by_budget(hm, regime=REGIME), out_path("seed003_budget.png"), dpi=100, bbox_inches="tight",
                close=True)
    n_goals = int(np.isfinite(hm["success"].sel(policy="optimal").isel(num_episodes=0, max_steps=0)).sum())
    lines.append(f"success heatmaps ({args.heatmap_seeds} learned seeds per goal cell and T, tested greedily on the "
                 f"averaged table; random_fixed = Algorithm 2 as written, {args.trials} trials; random = obstacles "
                 f"re-drawn every step, exact DP; mean over the {n_goals} goal cells):")

    def means(ds, policy, t, e=None):
        sub = ds["success"].sel(policy=policy, max_steps=t)
        return float((sub if e is None or "num_episodes" not in sub.dims else sub.sel(num_episodes=e)).mean())

    for t in HORIZONS:
        fixed, redraw, opt = (means(hm, p, t, budgets[0]) for p in ("random_fixed", "random", "optimal"))
        learned = ", ".join(f"{e}: {means(hm, 'learned', t, e):.3f}" for e in budgets)
        lines.append(f"  heatmap T={t}: random_fixed {fixed:.3f}, random {redraw:.3f}, optimal {opt:.3f}; "
                     f"learned by budget {learned}")
    last = hm.sel(num_episodes=budgets[-1])
    for t in HORIZONS:
        s_t = last["success"].sel(max_steps=t)
        close = float((abs(s_t.sel(policy="learned") - s_t.sel(policy="optimal")) <= 0.05).sum()
                      / np.isfinite(s_t.sel(policy="optimal")).sum())
        lines.append(f"  T={t}, {budgets[-1]} episodes: learned within 0.05 of optimal on {close:.0%} of cells")
    far = {(t, e): float(hm["success"].sel(policy="learned", max_steps=t, num_episodes=e,
                                            row=FAR_GOAL[0], col=FAR_GOAL[1])) for t in HORIZONS for e in budgets}
    lines.append(f"  learned at the far goal {FAR_GOAL} by budget: " + "; ".join(
        f"T={t}: " + ", ".join(f"{e}: {far[(t, e)]:.2f}" for e in budgets) for t in HORIZONS))
    regime = [(t, e) for t in HORIZONS for e in budgets if REGIME[0] <= means(hm, "learned", t, e) <= REGIME[1]]
    regime_far = [(t, e) for (t, e), v in far.items() if REGIME[0] <= v <= REGIME[1]]
    lines.append(f"  the paper's regime (\"2-3 times in 10 episodes\": success {REGIME[0]}-{REGIME[1]}): "
                 f"mean over goals at (T, budget) {regime or 'none'}; far goal at {regime_far or 'none'}")

    # Goal by goal: the learned map (each budget) against both readings of Algorithm 2 (as
    # written, and with the obstacles re-drawn every step): mean |difference|, the correlation
    # over goal cells, the share within 0.1, the shares of goals the learners nearly never /
    # nearly always reach, and success by distance (row + col: the fewest moves) from the start.
    distance = np.add.outer(np.arange(env.spec.height), np.arange(env.spec.width))
    dist_bins = ((1, 6), (7, 13), (14, 18))
    lines.append("  goal by goal (goal cells with a finite P*_T), learned (averaged table) vs Algorithm 2 as written "
                 "(random_fixed) and re-drawn (random): mean |difference|, correlation, share within 0.1; shares of "
                 "learned < 0.05 and > 0.95; mean success by moves from the start "
                 + ", ".join(f"{a}-{b}" for a, b in dist_bins) + " (learned / as written / re-drawn):")
    goal_by_goal = {}
    for t in HORIZONS:
        for e in budgets:
            sub = hm["success"].sel(max_steps=t)
            learned = np.asarray(sub.sel(policy="learned", num_episodes=e))
            walkers = {p: np.asarray(sub.sel(policy=p).isel(num_episodes=0) if "num_episodes" in sub.sel(policy=p).dims
                                     else sub.sel(policy=p)) for p in ("random_fixed", "random")}
            ok = np.isfinite(learned) & np.isfinite(walkers["random_fixed"])
            parts = []
            for p in ("random_fixed", "random"):
                diff = np.abs(learned[ok] - walkers[p][ok])
                corr = float(np.corrcoef(learned[ok], walkers[p][ok])[0, 1]) if learned[ok].std() > 0 else float("nan")
                goal_by_goal[t, e, p] = (float(diff.mean()), corr, float((diff <= 0.1).mean()))
                parts.append(f"{p} {diff.mean():.3f}, r {corr:.2f}, {(diff <= 0.1).mean():.0%}")
            by_distance = []
            for a, b in dist_bins:
                cells = ok & (distance >= a) & (distance <= b)
                by_distance.append("/".join(f"{x[cells].mean():.3f}" for x in (learned, walkers["random_fixed"],
                                                                           walkers["random"])))
            lines.append(f"    T={t}, {e} episodes: {'; '.join(parts)}; learned < 0.05 on "
                         f"{(learned[ok] < 0.05).mean():.0%}, > 0.95 on {(learned[ok] > 0.95).mean():.0%}; by moves "
                         + ", ".join(f"{a}-{b}: {v}" for (a, b), v in zip(dist_bins, by_distance)))
    # the difference map at T = 100 and the smallest budgets (the paper's 100 steps)
    shown = budgets[:2]
    fig, axes = plt.subplots(1, len(shown), figsize=(4.2 * len(shown), 3.6), squeeze=False)
    fixed_100 = hm["success"].sel(policy="random_fixed", max_steps=HORIZONS[0])
    fixed_100 = np.asarray(fixed_100.isel(num_episodes=0) if "num_episodes" in fixed_100.dims else fixed_100)
    for ax, e in zip(axes[0], shown):
        d = np.asarray(hm["success"].sel(policy="learned", max_steps=HORIZONS[0], num_episodes=e)) - fixed_100
        image = ax.imshow(d, origin="upper", cmap="RdBu", vmin=-1, vmax=1)
        ax.set_title(f"learned ({e} episodes) - Algorithm 2 as written, T = {HORIZONS[0]}", fontsize=8)
        fig.colorbar(image, ax=ax, shrink=0.8)
    fig.tight_layout()
    save_figure(fig, out_path("seed003_difference.png"), dpi=100, bbox_inches="tight", close=True)

    hm_final = jq.success_heatmap(env, params, base_hp, jax.random.key(0), table="final",
                                  **{**hm_args, "policies": ("learned",)})
    save_netcdf(hm_final, out_path("seed003_heatmap_final.nc"))
    lines.append("  learned, tested on the last table instead of the averaged one (same agents): " + "; ".join(
        f"T={t}: " + ", ".join(f"{e}: {means(hm_final, 'learned', t, e):.3f}" for e in budgets) for t in HORIZONS))

    env_ind, params_ind = jq.make("TeleportGrid-10x10", obstacle_overlap=True)
    hm_ind = jq.success_heatmap(env_ind, params_ind, base_hp, jax.random.key(0), table="mean",
                                **{**hm_args, "num_episodes": budgets[-1]})
    save_netcdf(hm_ind, out_path("seed003_heatmap_overlap.nc"))
    lines.append(f"  obstacle_overlap=True (20 independent draws, {98 * (1 - (97 / 98) ** 20):.1f} "
                 f"distinct cells on average) vs False (20 distinct cells), heatmap means, learned after "
                 f"{budgets[-1]} episodes:")
    for t in HORIZONS:
        parts = [f"{p} {means(hm_ind, p, t):.3f} vs {means(hm, p, t, budgets[-1]):.3f}"
                 for p in ("random_fixed", "random", "learned", "optimal")]
        lines.append(f"    T={t}: " + ", ".join(parts))
    timings["heatmaps"] = time.perf_counter() - t0

    # ---------------------------------------------------------------- 2. sweeps
    t0 = time.perf_counter()
    sweep = jq.sweep(env, params, grid=grid, num_seeds=args.seeds, num_episodes=args.episodes, hp=base_hp)
    horizon = jq.sweep(env, params, grid={"max_steps": list(HORIZONS)}, num_seeds=args.seeds,
                       num_episodes=args.episodes, hp=base_hp)
    timings["sweeps"] = time.perf_counter() - t0
    for ds in (sweep, horizon):
        ds.attrs["script"] = "experiments/seed003_dynamic_obstacles.py" + (" --quick" if args.quick else "")

    # Two exact references for training success (measured while exploring),
    # for every point needed, in one batch each: epsilon-greedy on Q* (the
    # limit of epsilon-greedy Q-learning; not a bound) and the best
    # epsilon-greedy success (a bound on every epsilon-greedy learner).
    def limit_one(gamma, epsilon, t):
        policy = planning.epsilon_greedy_policy_matrix(planning.value_iteration(model, gamma).q, epsilon)
        return planning.success_probability_policy(model, policy, t)[start]

    def bound_one(epsilon, t):
        return planning.success_probability_best_epsilon(model, epsilon, t)[start]

    points = ([(BASE["gamma"], BASE["epsilon"], 100)] + [(g, BASE["epsilon"], 100) for g in grid["gamma"]]
              + [(BASE["gamma"], e, 100) for e in grid["epsilon"]]
              + [(BASE["gamma"], BASE["epsilon"], t) for t in HORIZONS]
              + [(g, e, 100) for g in grid["gamma"] for e in grid["epsilon"]])
    g_arr, e_arr, t_arr = (jnp.asarray([p[i] for p in points], jnp.float32 if i < 2 else jnp.int32)
                           for i in range(3))
    limits = [float(v) for v in np.asarray(jax.jit(jax.vmap(limit_one))(g_arr, e_arr, t_arr))]
    bounds = [float(v) for v in np.asarray(jax.jit(jax.vmap(bound_one))(e_arr, t_arr))]
    point_keys = [(round(float(g), 6), round(float(e), 6), int(t)) for g, e, t in points]
    limit_table, bound_table = dict(zip(point_keys, limits)), dict(zip(point_keys, bounds))

    def limit_of(gamma, epsilon, t):
        return limit_table[(round(float(gamma), 6), round(float(epsilon), 6), int(t))]

    def bound_of(gamma, epsilon, t):
        return bound_table[(round(float(gamma), 6), round(float(epsilon), 6), int(t))]

    def along(fn):
        return {
            "alpha": [fn(BASE["gamma"], BASE["epsilon"], 100)] * len(grid["alpha"]),
            "gamma": [fn(g, BASE["epsilon"], 100) for g in grid["gamma"]],
            "epsilon": [fn(BASE["gamma"], e, 100) for e in grid["epsilon"]],
            "max_steps": [fn(BASE["gamma"], BASE["epsilon"], t) for t in HORIZONS],
        }

    refs, bound = along(limit_of), along(bound_of)
    sweep["epsilon_greedy_on_q_star_gamma"] = ("gamma", np.asarray(refs["gamma"], np.float32))
    sweep["epsilon_greedy_on_q_star_epsilon"] = ("epsilon", np.asarray(refs["epsilon"], np.float32))
    sweep["best_epsilon_greedy_epsilon"] = ("epsilon", np.asarray(bound["epsilon"], np.float32))
    horizon["epsilon_greedy_on_q_star"] = ("max_steps", np.asarray(refs["max_steps"], np.float32))
    horizon["best_epsilon_greedy"] = ("max_steps", np.asarray(bound["max_steps"], np.float32))
    horizon["optimal"] = ("max_steps", np.asarray([optimum[t] for t in HORIZONS], np.float32))
    for ds in (sweep, horizon):
        for name in [k for k in ds.data_vars if k.startswith(("epsilon_greedy_on_q_star", "best_epsilon_greedy"))]:
            ds[name].attrs["long_name"] = (
                "P(success within T) of epsilon-greedy on Q*: the limit of epsilon-greedy Q-learning (not a bound)"
                if name.startswith("epsilon_greedy") else
                "the highest P(success within T) of any epsilon-greedy policy: a bound on training success")
    save_netcdf(sweep, out_path("seed003_sweep.nc"))
    save_netcdf(horizon, out_path("seed003_horizon.nc"))

    limit_label, bound_label = "epsilon-greedy on Q* (limit of Q-learning)", "best epsilon-greedy (bound)"
    fig, axes = plt.subplots(2, 4, figsize=(19, 8))
    for col, dim in enumerate(("alpha", "gamma", "epsilon", "max_steps")):
        ds = horizon if dim == "max_steps" else sweep
        select = {} if dim == "max_steps" else {k: v for k, v in BASE.items() if k != dim}
        kw = dict(select=select, even=dim == "gamma", logx=True if dim == "max_steps" else None)
        sensitivity(ds, dim, ax=axes[0, col], reference=refs[dim], reference_label=limit_label, bound=bound[dim],
                    bound_label=bound_label, title=f"training success vs {dim} (last 10%, exploring)", **kw)
        p_star = [optimum[t] for t in HORIZONS] if dim == "max_steps" else [optimum[100]] * len(grid[dim])
        sensitivity(ds, dim, variable="greedy_success_mean", ax=axes[1, col], reference=p_star,
                    reference_label="optimal P*_T", title=f"test phase vs {dim}: greedy, averaged table", **kw)
        axes[1, col].set_ylabel("P(greedy reaches the goal within T)")
    fig.suptitle(f"seed 003: final training success (top) and test-phase success (bottom) vs each hyperparameter "
                 f"({args.seeds} seeds, {args.episodes} episodes)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_path("seed003_sensitivity.png"), dpi=100, bbox_inches="tight", close=True)
    save_figure(param_heatmaps(sweep, fixed=BASE), out_path("seed003_param_heatmaps.png"), dpi=100,
                bbox_inches="tight", close=True)
    save_figure(param_heatmaps(sweep, fixed=BASE, variable="greedy_success_mean"),
                out_path("seed003_param_heatmaps_test.png"), dpi=100, bbox_inches="tight", close=True)
    fig = learning_curves(horizon, "success", by="max_steps", smoothing=max(1, args.episodes // 50),
                          reference=dict(zip(HORIZONS, refs["max_steps"])), reference_label=limit_label,
                          bound=dict(zip(HORIZONS, bound["max_steps"])), bound_label=bound_label)
    save_figure(fig, out_path("seed003_learning_curves.png"), dpi=100, bbox_inches="tight", close=True)

    from jaxqnav.plotting import final_window

    lines.append("final training success (last 10% of episodes, exploring; mean [95% band] over seeds) beside "
                 "(limit: epsilon-greedy on Q*, the limit of epsilon-greedy Q-learning; bound: the best "
                 "epsilon-greedy success), then the test phase (greedy success of the averaged table, exact; "
                 "mean over seeds; optimal P*_T beside):")
    for dim in ("alpha", "gamma", "epsilon"):
        select = {k: v for k, v in BASE.items() if k != dim}
        per_seed = final_window(sweep["success"].sel(select), 0.1)
        test = sweep["greedy_success_mean"].sel(select).mean("seed")
        parts = []
        for v, ref, top in zip(grid[dim], refs[dim], bound[dim]):
            m, lo, hi = _band(per_seed.sel({dim: v}).values)
            parts.append(f"{v:g}: {m:.3f} [{lo:.3f}, {hi:.3f}] (limit {ref:.3f}, bound {top:.3f}; "
                         f"test {float(test.sel({dim: v})):.3f})")
        lines.append(f"  {dim}: " + "; ".join(parts))
    per_seed = final_window(horizon["success"], 0.1)
    test = horizon["greedy_success_mean"].mean("seed")
    parts = []
    for t, ref, top in zip(HORIZONS, refs["max_steps"], bound["max_steps"]):
        m, lo, hi = _band(per_seed.sel(max_steps=t).values)
        parts.append(f"{t}: {m:.3f} [{lo:.3f}, {hi:.3f}] (limit {ref:.3f}, bound {top:.3f}; "
                     f"test {float(test.sel(max_steps=t)):.3f}, optimal {optimum[t]:.3f})")
    lines.append("  T: " + "; ".join(parts))
    final = final_window(sweep["success"], 0.1).mean("seed")
    best = final.argmax(...)
    best_cfg = {d: float(final[d].values[i]) for d, i in best.items()}
    test = sweep["greedy_success_mean"].mean("seed")
    best_test = test.argmax(...)
    test_cfg = {d: float(test[d].values[i]) for d, i in best_test.items()}
    lines.append(f"parameter-combination heatmaps: best training success at (alpha, gamma, epsilon) = "
                 f"({best_cfg['alpha']:g}, {best_cfg['gamma']:g}, {best_cfg['epsilon']:g}): "
                 f"{float(final.isel(best)):.3f} (limit {limit_of(best_cfg['gamma'], best_cfg['epsilon'], 100):.3f}, "
                 f"bound {bound_of(best_cfg['gamma'], best_cfg['epsilon'], 100):.3f}), worst {float(final.min()):.3f}; "
                 f"test phase: best ({test_cfg['alpha']:g}, {test_cfg['gamma']:g}, {test_cfg['epsilon']:g}) "
                 f"{float(test.isel(best_test)):.3f}, worst {float(test.min()):.3f}, {float((test >= 0.99).mean()):.0%} "
                 f"of the {test.size} combinations >= 0.99")

    # ---------------------------------------------------------------- 3. averaged vs final Q-table
    t0 = time.perf_counter()
    qs = jq.sweep(env, params, grid={"alpha": list(Q_ALPHAS)}, num_seeds=args.seeds, num_episodes=args.episodes,
                  hp=base_hp, keep_q=True)
    tables = {k: np.asarray(qs[k].values) for k in ("q", "q_mean")}  # [alpha, seed, S, A]
    shape = tables["q"].shape

    @jax.jit
    def exact(q):
        return planning.success_probability_policy(model, planning.greedy_policy_matrix(q), 100)[start]

    eval_key = jax.random.key(1)
    trials = args.trials

    @jax.jit
    def monte_carlo(q):
        return jq.evaluate(env, params, q, eval_key, num_trials=trials, max_steps=100).success

    results = {}
    for k, tab in tables.items():
        flat = jnp.asarray(tab.reshape((-1,) + shape[2:]))
        results[f"exact_{k}"] = np.asarray(jax.lax.map(exact, flat)).reshape(shape[:2])
        results[f"mc_{k}"] = np.asarray(jax.lax.map(monte_carlo, flat)).reshape(shape[:2])
    timings["q-tables"] = time.perf_counter() - t0
    qres = xr.Dataset(
        {name: (("alpha", "seed"), v.astype(np.float32)) for name, v in results.items()}
        | {"q": qs["q"], "q_mean": qs["q_mean"],
           "optimal": ((), np.float32(optimum[100]))},
        coords={"alpha": list(Q_ALPHAS), "seed": qs["seed"].values},
        attrs={"definition": "P(greedy policy reaches the goal from the start within 100 steps); exact_* by DP, "
                             f"mc_* by jq.evaluate with {trials} fresh-obstacle trials",
               "q_mean": "mean of the per-episode Q-tables (seed 003's final table)",
               "num_episodes": args.episodes, "hparams": str(BASE)},
    )
    save_netcdf(qres, out_path("seed003_qtables.nc"))

    fig, axes = plt.subplots(1, 3, figsize=(15, 4.2))
    ax = axes[0]
    x = np.arange(len(Q_ALPHAS))
    for off, k, label in ((-0.1, "q", "final table"), (0.1, "q_mean", "averaged table (seed 003)")):
        stats = [_band(results[f"exact_{k}"][i]) for i in range(len(Q_ALPHAS))]
        m = np.array([s[0] for s in stats])
        err = np.array([[s[0] - s[1] for s in stats], [s[2] - s[0] for s in stats]])
        ax.errorbar(x + off, m, yerr=err, fmt="o", capsize=3, label=f"{label}, exact")
        ax.plot(x + off, results[f"mc_{k}"].mean(axis=1), "x", color="k", ms=6)
    ax.plot([], [], "x", color="k", label=f"Monte Carlo ({trials} trials)")
    ax.axhline(optimum[100], color="k", ls="--", lw=1, label=f"optimal P*_100 = {optimum[100]:.3f}")
    ax.set_xticks(x, [f"alpha = {a:g}" for a in Q_ALPHAS])
    ax.set_ylabel("P(greedy policy reaches the goal within 100)")
    ax.set_title(f"final vs averaged Q-table: mean and 95% band over {args.seeds} seeds", fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    i0 = Q_ALPHAS.index(BASE["alpha"])
    grid_q_table(env, params, tables["q"][i0, 0], ax=axes[1], title=f"final table (alpha {BASE['alpha']}, seed 0)")
    grid_q_table(env, params, tables["q_mean"][i0, 0], ax=axes[2],
                 title=f"averaged table (alpha {BASE['alpha']}, seed 0)")
    fig.tight_layout()
    save_figure(fig, out_path("seed003_qtables.png"), dpi=100, bbox_inches="tight", close=True)
    lines.append(f"final vs averaged Q-table (greedy, T=100, {args.seeds} seeds x {args.episodes} episodes; "
                 f"exact DP, Monte Carlo {trials} trials; optimal P*_100 = {optimum[100]:.3f}):")
    for i, a in enumerate(Q_ALPHAS):
        parts = []
        for k, name in (("q", "final"), ("q_mean", "averaged")):
            m, lo, hi = _band(results[f"exact_{k}"][i])
            parts.append(f"{name} {m:.3f} [{lo:.3f}, {hi:.3f}] (MC {results[f'mc_{k}'][i].mean():.3f})")
        lines.append(f"  alpha={a:g}: " + "; ".join(parts) + f" (optimal P*_100 {optimum[100]:.3f})")

    # ---------------------------------------------------------------- 4. one episode
    path = jq.rollout(env, params, jnp.asarray(tables["q"][i0, 0]), jax.random.key(2), max_steps=100)
    save_figure(grid_rollout(env, params, path, max_frames=12,
                           title=f"greedy episode of the final table (seed 0): "
                                 f"{'goal' if bool(path.success) else 'no goal'} in {int(path.length)} steps"),
              out_path("seed003_rollout.png"), dpi=100, bbox_inches="tight", close=True)
    every = 5 if args.quick else 1
    gif = grid_rollout_gif(env, params, path, os.path.join(args.out, ".seed003_rollout.tmp.gif"), fps=4, dpi=60,
                           frames=range(0, int(path.length) + 1, every))
    if gif is not None:
        os.replace(gif, out_path("seed003_rollout.gif"))
    lines.append(f"greedy episode (final table, seed 0): {'reached the goal' if bool(path.success) else 'no goal'} "
                 f"in {int(path.length)} steps; GIF {'written' if gif else 'skipped (no Pillow writer)'}")
    lines.append("time: " + ", ".join(f"{k} {v:.1f} s" for k, v in timings.items()))
    print("\n".join(lines))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
