"""Seed 003: Q-learning on a 10x10 grid whose 20 obstacles jump after every step.

The paper (seed 003) trains an epsilon-greedy Q-learner on a 10x10 grid with
20 obstacles re-drawn uniformly after every robot step (at most 100 steps),
takes the average of the per-episode Q-tables as its final table, sweeps
alpha (0.001-1), gamma (0.01-1), epsilon (0.1-0.9) and the horizon T
(100/200/500/1000), and draws success-probability heatmaps over every goal
cell (its Algorithm 2 random walker) and parameter-combination heatmaps. Here,
on ``TeleportGrid-10x10`` (start (0,0), goal (9,9)), every learned number
has its exact counterpart beside it (:mod:`jaxqnav.planning`: the cell is
Markov when the obstacles are re-drawn every step):

* success heatmaps for T = 100, 200, 500, 1000: the random walker, greedy
  learners trained for each goal (mean over seeds) and the optimum P*_T;
* final training success (last 10 % of episodes, mean and 95 % band over
  seeds) against alpha, gamma, epsilon and T, each beside the best an
  epsilon-greedy learner can show (epsilon-greedy on Q*,
  ``planning.epsilon_greedy_optimum``);
* parameter-combination heatmaps (alpha x gamma, alpha x epsilon, gamma x
  epsilon; the third held at alpha 0.1, gamma 0.95, epsilon 0.1);
* the averaged vs the final Q-table: both greedy policies evaluated exactly
  (DP) and by Monte Carlo (``jq.evaluate``), beside P*_100;
* one greedy episode with the obstacles of every step (PNG frames and a GIF).

Outputs (in --out): ``seed003_heatmap.nc``, ``seed003_sweep.nc`` (alpha x
gamma x epsilon), ``seed003_horizon.nc`` (T), ``seed003_qtables.nc`` and
``seed003_heatmaps.png``, ``seed003_sensitivity.png``,
``seed003_param_heatmaps.png``, ``seed003_learning_curves.png``,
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
BASE = {"alpha": 0.1, "gamma": 0.95, "epsilon": 0.1}  # the seed003 preset, T = 100
FULL_GRID = {"alpha": [0.001, 0.01, 0.1, 0.3, 0.5, 1.0], "gamma": [0.01, 0.5, 0.9, 0.95, 0.99, 1.0],
             "epsilon": [0.1, 0.3, 0.5, 0.7, 0.9]}
QUICK_GRID = {"alpha": [0.01, 0.1, 1.0], "gamma": [0.5, 0.95], "epsilon": [0.1, 0.5]}
Q_ALPHAS = (0.1, 0.5, 1.0)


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
    parser.add_argument("--heatmap-episodes", type=int, default=500, help="training episodes of the heatmap agents")
    parser.add_argument("--trials", type=int, default=1000, help="Monte Carlo episodes per estimate")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    grid = FULL_GRID
    if args.quick:
        args.seeds, args.episodes, args.heatmap_seeds, args.heatmap_episodes, args.trials = 3, 30, 2, 10, 20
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
    lines = [(f"seed 003 on TeleportGrid-10x10 (20 obstacles re-drawn after every step, start (0,0), goal (9,9)); "
              f"alpha {BASE['alpha']}, gamma {BASE['gamma']}, epsilon {BASE['epsilon']} unless swept")]

    # ---------------------------------------------------------------- 1. heatmaps
    t0 = time.perf_counter()
    hm = jq.success_heatmap(env, params, base_hp, jax.random.key(0), max_steps=HORIZONS,
                            num_seeds=args.heatmap_seeds, num_episodes=args.heatmap_episodes, num_trials=args.trials)
    timings["heatmaps"] = time.perf_counter() - t0
    save_netcdf(hm, out_path("seed003_heatmap.nc"))
    save_figure(success_heatmaps(hm), out_path("seed003_heatmaps.png"), dpi=100, bbox_inches="tight", close=True)
    lines.append(f"success heatmaps ({args.heatmap_seeds} learned seeds x {args.heatmap_episodes} episodes per goal cell "
                 f"and T; exact DP; mean over the {int(np.isfinite(hm['success'][0, 0]).sum())} goal cells):")
    for t in HORIZONS:
        s = hm["success"].sel(max_steps=t)
        rnd, lrn, opt = (float(s.sel(policy=p).mean()) for p in ("random", "learned", "optimal"))
        close = float((abs(s.sel(policy="learned") - s.sel(policy="optimal")) <= 0.05).sum()
                      / np.isfinite(s.sel(policy="optimal")).sum())
        lines.append(f"  heatmap T={t}: random {rnd:.3f}, learned {lrn:.3f}, optimal {opt:.3f} "
                     f"(learned within 0.05 of optimal on {close:.0%} of cells)")

    # ---------------------------------------------------------------- 2. sweeps
    t0 = time.perf_counter()
    sweep = jq.sweep(env, params, grid=grid, num_seeds=args.seeds, num_episodes=args.episodes, hp=base_hp)
    horizon = jq.sweep(env, params, grid={"max_steps": list(HORIZONS)}, num_seeds=args.seeds,
                       num_episodes=args.episodes, hp=base_hp)
    timings["sweeps"] = time.perf_counter() - t0
    for ds in (sweep, horizon):
        ds.attrs["script"] = "experiments/seed003_dynamic_obstacles.py" + (" --quick" if args.quick else "")

    # The best an epsilon-greedy learner can show: epsilon-greedy on Q*
    # (planning.epsilon_greedy_optimum), for all the points needed in one batch.
    def eg_one(gamma, epsilon, t):
        policy = planning.epsilon_greedy_policy_matrix(planning.value_iteration(model, gamma).q, epsilon)
        return planning.success_probability_policy(model, policy, t)[start]

    points = ([(BASE["gamma"], BASE["epsilon"], 100)] + [(g, BASE["epsilon"], 100) for g in grid["gamma"]]
              + [(BASE["gamma"], e, 100) for e in grid["epsilon"]]
              + [(BASE["gamma"], BASE["epsilon"], t) for t in HORIZONS]
              + [(g, e, 100) for g in grid["gamma"] for e in grid["epsilon"]])
    g_arr, e_arr, t_arr = (jnp.asarray([p[i] for p in points], jnp.float32 if i < 2 else jnp.int32)
                           for i in range(3))
    values = [float(v) for v in np.asarray(jax.jit(jax.vmap(eg_one))(g_arr, e_arr, t_arr))]
    eg_table = dict(zip(((round(float(g), 6), round(float(e), 6), int(t)) for g, e, t in points), values))

    def eg_opt(gamma, epsilon, t):
        return eg_table[(round(float(gamma), 6), round(float(epsilon), 6), int(t))]

    refs = {
        "alpha": [eg_opt(BASE["gamma"], BASE["epsilon"], 100)] * len(grid["alpha"]),
        "gamma": [eg_opt(g, BASE["epsilon"], 100) for g in grid["gamma"]],
        "epsilon": [eg_opt(BASE["gamma"], e, 100) for e in grid["epsilon"]],
        "max_steps": [eg_opt(BASE["gamma"], BASE["epsilon"], t) for t in HORIZONS],
    }
    sweep["epsilon_greedy_optimum_gamma"] = ("gamma", np.asarray(refs["gamma"], np.float32))
    sweep["epsilon_greedy_optimum_epsilon"] = ("epsilon", np.asarray(refs["epsilon"], np.float32))
    horizon["epsilon_greedy_optimum"] = ("max_steps", np.asarray(refs["max_steps"], np.float32))
    save_netcdf(sweep, out_path("seed003_sweep.nc"))
    save_netcdf(horizon, out_path("seed003_horizon.nc"))

    fig, axes = plt.subplots(1, 4, figsize=(19, 4))
    for ax, dim in zip(axes, ("alpha", "gamma", "epsilon")):
        select = {k: v for k, v in BASE.items() if k != dim}
        sensitivity(sweep, dim, select=select, ax=ax, reference=refs[dim], even=dim == "gamma",
                    reference_label="exact optimum (eps-greedy on Q*)")
    sensitivity(horizon, "max_steps", ax=axes[3], reference=refs["max_steps"],
                reference_label="exact optimum (eps-greedy on Q*)", logx=True)
    fig.suptitle(f"seed 003: final training success vs each hyperparameter ({args.seeds} seeds, "
                 f"{args.episodes} episodes)", fontsize=10)
    fig.tight_layout()
    save_figure(fig, out_path("seed003_sensitivity.png"), dpi=100, bbox_inches="tight", close=True)
    save_figure(param_heatmaps(sweep, fixed=BASE), out_path("seed003_param_heatmaps.png"), dpi=100, bbox_inches="tight", close=True)
    fig = learning_curves(horizon, "success", by="max_steps", smoothing=max(1, args.episodes // 50),
                          reference=dict(zip(HORIZONS, refs["max_steps"])))
    save_figure(fig, out_path("seed003_learning_curves.png"), dpi=100, bbox_inches="tight", close=True)

    from jaxqnav.plotting import final_window

    lines.append("final training success (last 10% of episodes; mean [95% band] over seeds) "
                 "beside the exact optimum (eps-greedy on Q*):")
    for dim in ("alpha", "gamma", "epsilon"):
        select = {k: v for k, v in BASE.items() if k != dim}
        per_seed = final_window(sweep["success"].sel(select), 0.1)
        parts = []
        for v, ref in zip(grid[dim], refs[dim]):
            m, lo, hi = _band(per_seed.sel({dim: v}).values)
            parts.append(f"{v:g}: {m:.3f} [{lo:.3f}, {hi:.3f}] (opt {ref:.3f})")
        lines.append(f"  {dim}: " + "; ".join(parts))
    per_seed = final_window(horizon["success"], 0.1)
    parts = []
    for t, ref in zip(HORIZONS, refs["max_steps"]):
        m, lo, hi = _band(per_seed.sel(max_steps=t).values)
        parts.append(f"{t}: {m:.3f} [{lo:.3f}, {hi:.3f}] (opt {ref:.3f})")
    lines.append("  T: " + "; ".join(parts))
    final = final_window(sweep["success"], 0.1).mean("seed")
    best = final.argmax(...)
    best_cfg = {d: float(final[d].values[i]) for d, i in best.items()}
    lines.append(f"parameter-combination heatmaps: best (alpha, gamma, epsilon) = "
                 f"({best_cfg['alpha']:g}, {best_cfg['gamma']:g}, {best_cfg['epsilon']:g}), final success "
                 f"{float(final.isel(best)):.3f} (opt {eg_opt(best_cfg['gamma'], best_cfg['epsilon'], 100):.3f}); "
                 f"worst {float(final.min()):.3f}")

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
        lines.append(f"  alpha={a:g}: " + "; ".join(parts) + f" (opt {optimum[100]:.3f})")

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
