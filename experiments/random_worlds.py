"""One random world per seed: obstacle fields and perfect mazes, learned vs exact.

For each kind of world (11 x 11 obstacle fields of density 0.3 with a
guaranteed start-goal path, and 11 x 11 perfect mazes by randomised
Kruskal), one map per seed is generated in one ``vmap`` call
(:mod:`jaxqnav.envs.generators`) and all maps x step sizes x seeds are
trained in one ``jq.sweep(..., per_seed_params={"obstacle_map": maps})``.
Each seed's greedy policy is then scored exactly on its own map
(:mod:`jaxqnav.planning`: DP on the learned greedy policy gives its exact
success probability within T and its expected number of steps) beside that
map's exact shortest path (Dijkstra) and optimum P*_T, and the training
curves beside the exact optimum of an epsilon-greedy learner
(epsilon-greedy on Q*, averaged over the maps).

Usage: python experiments/random_worlds.py [--out results/random_worlds] [--figure PATH] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default=os.path.join("results", "random_worlds"), help="output folder")
    parser.add_argument("--figure", help="also write the figure here (e.g. docs/random_worlds.png)")
    parser.add_argument("--quick", action="store_true", help="toy sizes (the tests)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()
    import jax
    import jax.numpy as jnp
    import numpy as np
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav import planning
    from jaxqnav.envs import generators
    from jaxqnav.plotting import learning_curves, save_figure
    from jaxqnav.results import save_netcdf

    seeds, episodes = (2, 10) if args.quick else (100, 300)
    horizon, alphas, gamma, epsilon = 200, [0.1, 0.5], 0.95, 0.1
    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    keys = jax.random.split(jax.random.key(2024), seeds)
    worlds = {
        "field": (11, 11, jax.jit(jax.vmap(lambda k: generators.obstacle_field(k, 11, 11, 0.3).obstacle_map))(keys)),
        "maze": (11, 11, jax.jit(jax.vmap(lambda k: generators.perfect_maze(k, 11, 11, "kruskal")))(keys)),
    }
    hp = jq.HParams(alpha=0.1, gamma=gamma, epsilon=epsilon, max_steps=horizon)
    results, summary = {}, []
    # one open 11 x 11 grid; each seed's params get its own walls (same env: one compile for both kinds)
    env, params = jq.make("Grid", map="S" + "." * 10 + "\n" + ("." * 11 + "\n") * 9 + "." * 10 + "G\n")

    def exact(omap, q):
        model = planning.cell_model(env, params.replace(obstacle_map=omap))
        greedy = planning.greedy_policy_matrix(q)
        learned = planning.success_probability_policy(model, greedy, horizon)[0]
        steps = planning.expected_steps_policy(model, greedy, horizon)[0]
        best = planning.success_probability_optimal(model, horizon)[0]
        vi = planning.value_iteration(model, gamma)
        explore = planning.epsilon_greedy_policy_matrix(vi.q, epsilon)
        return (learned, steps, best, planning.success_probability_policy(model, explore, horizon)[0],
                planning.expected_steps_policy(model, explore, horizon)[0])

    fn = jax.jit(jax.vmap(exact))
    for kind, (h, w, maps) in worlds.items():
        maps = np.asarray(maps)
        shortest = np.array([planning.shortest_path(m, (0, 0), (h - 1, w - 1), 4).length for m in maps])
        ds = jq.sweep(env, params, {"alpha": alphas}, num_seeds=seeds, num_episodes=episodes, hp=hp, keep_q=True,
                      per_seed_params={"obstacle_map": maps})
        per_alpha = []
        for alpha in alphas:
            q = ds["q"].sel(alpha=alpha).values
            learned, steps, best, explore, explore_steps = (np.asarray(x) for x in fn(jnp.asarray(maps),
                                                                                       jnp.asarray(q)))
            per_alpha.append((learned, steps, best, explore, explore_steps))
            last = slice(-max(1, episodes // 10), None)
            final = ds["success"].sel(alpha=alpha).isel(episode=last).mean()
            final_len = ds["length"].sel(alpha=alpha).isel(episode=last).mean()
            on_shortest = (learned == 1.0) & (np.abs(steps - shortest) < 1e-3)
            summary.append(f"{kind:5s} alpha {alpha}: training success (last tenth) {float(final):.3f} vs "
                           f"epsilon-greedy on Q* {explore.mean():.3f}, length {float(final_len):.1f} vs "
                           f"{explore_steps.mean():.1f}; greedy policy: success within T {learned.mean():.3f} "
                           f"(optimal {best.mean():.3f}), on an exact shortest path for {100 * on_shortest.mean():.0f}% "
                           f"of {seeds} maps (mean shortest path {shortest.mean():.1f} steps)")
        ds["greedy_success"] = (("alpha", "seed"), np.stack([p[0] for p in per_alpha]))
        ds["greedy_steps"] = (("alpha", "seed"), np.stack([p[1] for p in per_alpha]))
        ds["optimal_success"] = (("seed",), per_alpha[0][2])
        ds["shortest_path"] = (("seed",), shortest)
        ds["egreedy_success"] = (("seed",), per_alpha[0][3])
        ds["egreedy_length"] = (("seed",), per_alpha[0][4])
        results[kind] = (env, params, ds.drop_vars(["q", "q_mean", "state", "action"]), maps)
    elapsed = time.perf_counter() - t0

    combined = xr.concat([results[k][2].drop_vars("obstacle_map") for k in results], dim="world")
    combined = combined.assign_coords(world=list(results))
    combined.attrs["wall_seconds"] = round(elapsed, 1)
    save_netcdf(combined, os.path.join(args.out, "random_worlds.nc"))

    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    fig = plt.figure(figsize=(16, 7.2))
    grid = fig.add_gridspec(2, 5, width_ratios=[1, 1, 1, 2.6, 2.2])
    for row, kind in enumerate(results):
        env, params, ds, maps = results[kind]
        for j in range(min(3, len(maps))):
            ax = fig.add_subplot(grid[row, j])
            ax.imshow(maps[j], cmap="gray_r", vmin=0, vmax=1.6)
            ax.plot(0, 0, "s", color="tab:green", ms=4)
            ax.plot(maps.shape[2] - 1, maps.shape[1] - 1, "*", color="tab:red", ms=7)
            ax.set_xticks([])
            ax.set_yticks([])
            ax.set_title(f"{kind}, seed {j}", fontsize=8)
        ax = fig.add_subplot(grid[row, 3])
        learning_curves(ds, "length", by="alpha", ax=ax,
                        reference={a: float(ds["egreedy_length"].mean()) for a in alphas},
                        reference_label="epsilon-greedy on Q* (exact, mean over maps)",
                        title=f"{kind}: training, one map per seed ({seeds} seeds)")
        ax.set_yscale("log")
        ax.set_ylabel("episode length (steps, moving mean of 10)", fontsize=8)
        ax = fig.add_subplot(grid[row, 4])
        shortest = ds["shortest_path"].values
        for k, alpha in enumerate(alphas):
            jitter = (k - 0.5) * 0.25
            ax.plot(shortest + jitter, ds["greedy_steps"].sel(alpha=alpha).values, "o", ms=3, alpha=0.6,
                    label=f"alpha = {alpha}")
        lim = [0, max(float(shortest.max()), 1.0) * 1.15]
        ax.plot(lim, lim, "k--", lw=1, label="= shortest path")
        ax.set_xlim(lim)
        ax.set_xlabel("exact shortest path of the seed's map (steps)", fontsize=8)
        ax.set_ylabel(f"learned greedy policy: E[min(steps, {horizon})]", fontsize=8)
        ax.set_title(f"{kind}: greedy policy after {episodes} episodes", fontsize=9)
        ax.legend(fontsize=7)
        ax.grid(alpha=0.3)
    fig.tight_layout()
    png = os.path.join(args.out, "random_worlds.png")
    save_figure(fig, png, dpi=80)
    if args.figure:
        save_figure(fig, args.figure, dpi=80)
    plt.close(fig)
    print(f"random worlds: {seeds} maps per kind x {len(alphas)} step sizes x {episodes} episodes, T = {horizon}, "
          f"gamma {gamma}, epsilon {epsilon}; {elapsed:.1f} s")
    for line in summary:
        print("  " + line)
    print(f"wrote {os.path.join(args.out, 'random_worlds.nc')} and {png}" + (f" and {args.figure}" if args.figure
                                                                            else ""))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
