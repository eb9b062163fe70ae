"""Seed 002: Q-learning finds the shortest path on a 20x20 map with 8 moves.

The paper (seed 002) trains one agent for 100 iterations with alpha = 0.9 and
reports a shortest path of 29.4 after 57 iterations. Here, on
``StaticGrid-20x20`` (start (0,1), goal (18,19); its exact shortest path is
11 diagonal + 14 straight moves = 29.56), many seeds are trained side by side
and, after every episode, each agent's greedy path is followed and measured.

Rewards are chosen so that return-maximising paths are the shortest ones
(gamma = 1, a move costs its length: -1 straight, -sqrt(2) diagonal; a
collision costs -1 and the robot stays; reaching the goal adds +10). The
paper's second parameter "0.6" is not identified in its text; gamma = 1 is our
choice because any gamma < 1 trades length against the time of the goal bonus.

Outputs (in --out): ``seed002.nc`` (greedy path length per seed and episode),
``seed002_curves.png`` (greedy path length and the fraction of seeds whose
greedy path is optimal, per episode, beside the exact shortest path) and
``seed002_path.png`` (a learned path and the exact shortest path on the map).

Usage: python experiments/seed002_shortest_path.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np


def greedy_path_lengths(env, params, tables, key, horizon):
    """Length (sum of move lengths) of each table's greedy path; inf if the
    goal is not reached within ``horizon`` steps. Deterministic map, ties broken
    by the greedy sampler with ``key``."""
    import jax
    import jax.numpy as jnp

    from jaxqnav.evaluation import _rollout_impl, greedy_policy

    diag = jnp.asarray(np.abs(env.action_deltas).sum(axis=1) == 2)

    def one(q):
        path = _rollout_impl(env, params, q, key, max_steps=horizon, policy=greedy_policy)
        steps = jnp.arange(horizon) < path.length
        moved = steps & ~path.collisions
        length = jnp.sum(jnp.where(moved, jnp.where(diag[path.actions], math.sqrt(2.0), 1.0), 0.0))
        return jnp.where(path.success, length, jnp.inf), path.cells

    fn = jax.jit(jax.vmap(one))
    lengths, cells = [], []
    for i in range(0, len(tables), 512):
        a, b = fn(jnp.asarray(tables[i:i + 512]))
        lengths.append(np.asarray(a))
        cells.append(np.asarray(b))
    return np.concatenate(lengths), np.concatenate(cells)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed002", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=600, help="episodes (the paper's iterations)")
    parser.add_argument("--every", type=int, default=10, help="measure the greedy path every N episodes")
    parser.add_argument("--alpha", type=float, default=0.9, help="learning rate (seed 002: 0.9)")
    parser.add_argument("--epsilon", type=float, default=0.3, help="epsilon-greedy exploration")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.episodes, args.every = 8, 40, 10

    import jax
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.plotting import save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map
    from jaxqnav.planning import shortest_path
    from jaxqnav.plotting import _pyplot

    os.makedirs(args.out, exist_ok=True)
    env, params = jq.make("StaticGrid-20x20", reward_step=-1.0, reward_diagonal_step=-math.sqrt(2.0),
                          reward_collision=-1.0, reward_goal=10.0)
    omap = parse_ascii_map(STATIC_20X20)
    exact = shortest_path(omap, (0, 1), (18, 19), 8)
    horizon = 400
    hp = jq.HParams(alpha=args.alpha, gamma=1.0, epsilon=args.epsilon, max_steps=horizon)

    # Agent (seed s, e episodes) for every checkpoint e: the first e episodes of
    # a run do not depend on how many follow, so this is "seed s after episode e".
    seeds, episodes = args.seeds, args.episodes
    checkpoints = np.unique(np.append(np.arange(args.every, episodes + 1, args.every), episodes))
    e_idx, s_idx = np.meshgrid(checkpoints, np.arange(seeds), indexing="ij")
    e_idx, s_idx = e_idx.ravel(), s_idx.ravel()
    stacked = jq.HParams(**{f: np.full(len(e_idx), getattr(hp, f)) for f in hp.__dataclass_fields__})
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(0), s))(jax.numpy.asarray(s_idx))
    t0 = time.perf_counter()
    out = jq.run_batch(env, params, stacked, keys, episodes, episode_limits=e_idx, keep_q=True)
    lengths, cells = greedy_path_lengths(env, params, out["q"], jax.random.key(1), horizon)
    elapsed = time.perf_counter() - t0
    lengths = lengths.reshape(len(checkpoints), seeds).T  # [seed, checkpoint]
    optimal = np.abs(lengths - exact.length) < 1e-3
    # "optimal by episode k": optimal at k and at every later episode of the run
    settled = np.flip(np.cumprod(np.flip(optimal, axis=1), axis=1), axis=1).astype(bool)

    ds = xr.Dataset(
        {"greedy_path_length": (("seed", "episode"), lengths.astype(np.float32)),
         "greedy_path_optimal": (("seed", "episode"), optimal),
         "optimal_from_here_on": (("seed", "episode"), settled)},
        coords={"seed": np.arange(seeds), "episode": checkpoints},
        attrs={"shortest_path_length": exact.length, "env": "StaticGrid-20x20",
               "hparams": f"alpha={args.alpha}, gamma=1, epsilon={args.epsilon}, T={horizon}",
               "rewards": "step -1 (straight) / -sqrt(2) (diagonal), collision -1, goal +10"},
    )
    save_netcdf(ds, os.path.join(args.out, "seed002.nc"), compress=False)

    frac = settled.mean(axis=0)
    budget = next((int(checkpoints[k]) for k, f in enumerate(frac) if f >= 0.99), None)
    first_opt = [int(checkpoints[np.argmax(row)]) if row.any() else None for row in optimal]

    plt = _pyplot()
    fig, axes = plt.subplots(1, 2, figsize=(11, 4))
    finite = np.where(np.isfinite(lengths), lengths, np.nan)
    reached = np.isfinite(lengths).any(axis=0)
    x = checkpoints
    med = np.full(len(x), np.nan)
    p10, p90 = med.copy(), med.copy()
    med[reached] = np.nanmedian(finite[:, reached], axis=0)
    p10[reached] = np.nanpercentile(finite[:, reached], 10, axis=0)
    p90[reached] = np.nanpercentile(finite[:, reached], 90, axis=0)
    axes[0].plot(x, med, label="median greedy path (seeds that reach the goal)")
    axes[0].fill_between(x, p10, p90, alpha=0.25, label="10-90 % of those seeds")
    axes[0].axhline(exact.length, color="k", ls="--", label=f"exact shortest path {exact.length:.2f}")
    axes[0].set_xlabel("episode (iteration)")
    axes[0].set_ylabel("greedy path length")
    axes[0].set_ylim(exact.length - 2, exact.length + 30)
    axes[0].legend(fontsize=8)
    axes[1].plot(x, frac, label="greedy path optimal from this episode on")
    axes[1].plot(x, np.isfinite(lengths).mean(axis=0), label="greedy path reaches the goal")
    axes[1].axhline(0.99, color="k", ls=":", lw=1)
    axes[1].set_xlabel("episode (iteration)")
    axes[1].set_ylabel(f"fraction of {seeds} seeds")
    axes[1].legend(fontsize=8)
    fig.suptitle(f"seed 002 on StaticGrid-20x20 (alpha {args.alpha}, gamma 1, epsilon {args.epsilon})", fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed002_curves.png"))

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.imshow(omap, cmap="Greys", origin="upper")
    seed0_cells = cells.reshape(len(checkpoints), seeds, -1)[-1, 0]
    path = [divmod(int(c), 20) for c in dict.fromkeys(seed0_cells.tolist())]
    ax.plot([c for _, c in path], [r for r, _ in path], "o-", ms=3, label=f"learned (seed 0), {lengths[0, -1]:.2f}")
    ax.plot([c for _, c in exact.path], [r for r, _ in exact.path], "--", color="tab:red",
            label=f"exact shortest, {exact.length:.2f}")
    ax.plot(1, 0, "g^", ms=10)
    ax.plot(19, 18, "r*", ms=12)
    ax.legend(loc="lower left", fontsize=8)
    ax.set_title("greedy path after the last episode")
    save_figure(fig, os.path.join(args.out, "seed002_path.png"), bbox_inches="tight")

    steps = int(out["length"][e_idx == episodes].sum())
    print(f"seed 002: {seeds} seeds x {episodes} episodes, greedy path measured every {args.every} "
          f"episodes (alpha {args.alpha}, gamma 1, epsilon {args.epsilon}); {elapsed:.1f} s")
    print(f"exact shortest path: {exact.length:.4f} (11 diagonal + 14 straight; the paper: 29.4 with sqrt(2) ~ 1.4)")
    print(f"greedy path optimal after the last episode: {optimal[:, -1].mean():.3f} of seeds; "
          f"median first optimal episode {np.median([f for f in first_opt if f is not None]) if any(first_opt) else 'never'}")
    print(f"episode budget for >= 99% of seeds optimal from then on: {budget if budget else 'not reached'} "
          f"(of {episodes}); training steps of the full runs: {steps:,}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
