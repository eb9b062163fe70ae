"""Seed 001: LIDAR obstacle avoidance, epsilon-greedy vs softmax, alpha and gamma.

The paper (seed 001) trains a Q-table over 144 LIDAR states and 3 (v, w)
actions for 200 epochs of at most 300 steps, compares epsilon-greedy with
softmax (temperature 25 decaying by 0.95 per epoch), then studies alpha and
gamma (three values each) and settles on alpha 0.5, gamma 0.9. Here, on
``PointRobot-Lidar``, with >= 100 seeds per configuration:

* steps per epoch and accumulated reward per epoch, smoothed over 10 epochs,
  mean and 95 % band over seeds, for epsilon-greedy (0.1, chosen here) and
  softmax;
* the same curves for alpha in (0.1, 0.3, 0.5) and gamma in (0.5, 0.7, 0.9)
  with softmax (the paper's values are not all given: chosen here);
* the final Q-table of one softmax agent as a picture, and the temperature
  schedule.

Outputs (in --out): ``seed001.nc`` and ``seed001_exploration.png``,
``seed001_alpha_gamma.png``, ``seed001_qtable.png``.

Usage: python experiments/seed001_lidar_exploration.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed001", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--epochs", type=int, default=200)
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.epochs = 4, 12

    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.plotting import save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.learning.schedules import exponential_schedule
    from jaxqnav.plotting import _pyplot, learning_curves, q_table

    os.makedirs(args.out, exist_ok=True)
    env, params = jq.make("PointRobot-Lidar")
    softmax = jq.HParams.preset("seed001_softmax")
    kwargs = dict(num_seeds=args.seeds, num_episodes=args.epochs)
    t0 = time.perf_counter()
    explore = jq.sweep(env, params, grid={"exploration": ["epsilon_greedy", "boltzmann"]}, hp=softmax.replace(
        epsilon=0.1), keep_q=True, **kwargs)
    alpha = jq.sweep(env, params, grid={"alpha": [0.1, 0.3, 0.5]}, hp=softmax, **kwargs)
    gamma = jq.sweep(env, params, grid={"gamma": [0.5, 0.7, 0.9]}, hp=softmax, **kwargs)
    elapsed = time.perf_counter() - t0

    plt = _pyplot()
    fig, axes = plt.subplots(1, 3, figsize=(16, 4.2))
    learning_curves(explore, "length", by="exploration", smoothing=10, ax=axes[0],
                    title="steps per epoch (smoothed over 10), 95% band")
    learning_curves(explore, "return", by="exploration", smoothing=10, ax=axes[1],
                    title="accumulated reward per epoch (smoothed over 10)")
    epochs = np.arange(args.epochs)
    tau = np.asarray(exponential_schedule(25.0, 0.95, 0.0)(epochs))
    axes[2].plot(epochs, tau, label="softmax temperature 25 x 0.95^epoch")
    axes[2].axhline(0.1, color="tab:orange", label="epsilon-greedy epsilon 0.1")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("epoch")
    axes[2].set_title("exploration parameters per epoch", fontsize=9)
    axes[2].legend(fontsize=8)
    fig.suptitle(f"seed 001 on PointRobot-Lidar: {args.seeds} seeds per strategy (max 300 steps per epoch)",
                 fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed001_exploration.png"))

    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    for col, (ds, dim) in enumerate(((alpha, "alpha"), (gamma, "gamma"))):
        learning_curves(ds, "length", by=dim, smoothing=10, ax=axes[0, col],
                        title=f"steps per epoch, softmax, {dim} study")
        learning_curves(ds, "return", by=dim, smoothing=10, ax=axes[1, col],
                        title=f"accumulated reward per epoch, {dim} study")
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed001_alpha_gamma.png"))

    q = explore["q"].sel(exploration="boltzmann", seed=0).values
    fig = q_table(q, env.action_names, title="final Q-table, softmax, seed 0 (144 LIDAR states)",
                  state_label="state (x1, x2, x3, x4)")
    save_figure(fig, os.path.join(args.out, "seed001_qtable.png"), bbox_inches="tight")

    out = xr.Dataset({
        "explore_length": explore["length"], "explore_return": explore["return"],
        "alpha_length": alpha["length"].rename(seed="seed_a"), "gamma_length": gamma["length"].rename(seed="seed_g"),
    })
    out.attrs.update({"env": "PointRobot-Lidar", "hparams": "seed001_softmax preset; epsilon-greedy 0.1"})
    save_netcdf(out, os.path.join(args.out, "seed001.nc"), compress=False)

    window = slice(-max(1, args.epochs // 10), None)
    print(f"seed 001: {args.seeds} seeds x {args.epochs} epochs per configuration, 8 configurations; {elapsed:.1f} s")
    for kind in ("epsilon_greedy", "boltzmann"):
        d = explore.sel(exploration=kind).isel(episode=window)
        full = float((d["length"] == 300).mean())
        print(f"  {kind}: last epochs {float(d['length'].mean()):.1f} steps (of 300; {100 * full:.0f}% of epochs "
              f"without a collision), reward {float(d['return'].mean()):.1f}")
    for ds, dim in ((alpha, "alpha"), (gamma, "gamma")):
        parts = [f"{dim}={v}: {float(ds.sel({dim: v}).isel(episode=window)['length'].mean()):.1f}"
                 for v in ds[dim].values]
        print("  softmax, last epochs, steps: " + ", ".join(parts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
