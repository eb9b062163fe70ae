"""Seed 000: a point robot learns to reach a target among 30 and 40 circles.

The paper (seed 000) trains with Boltzmann selection and eligibility traces
and shows the path of the first learning cycle (chaotic, failing) and of the
237th (a feasible, collision-free path). Here, for ``PointRobot-Goal-30`` and
``PointRobot-Goal-40``, many seeds learn side by side with the ``seed000``
preset (Boltzmann, temperature 1 decaying by 0.99 per cycle to 0.05, alpha
0.5, gamma 0.95, Watkins Q(lambda = 0.7) with replacing traces, 2,000 steps
per cycle; the paper does not give these values: chosen here), and for each
seed the first cycle in which the robot reaches the target without a
collision is found.

The paper draws one random layout per obstacle count; the registered envs fix
one each. Beyond the paper, the same study runs with a fresh feasible random
layout per seed (``jaxqnav.envs.feasible_layouts``), which shows how much the
figure depends on the layout, and whether the learned behaviour lasts.

Outputs (in --out): ``seed000.nc`` (per-cycle metrics), ``seed000_paths.png``
(the first and the 237th learning cycle of seed 0 for each layout),
``seed000_first_cycle.png`` (the distribution over seeds of the first
collision-free cycle, beside the paper's 237), ``seed000_curves.png``
(success rate and steps per cycle, mean over seeds with 95 % bands).

Usage: python experiments/seed000_point_robot.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

PAPER_CYCLE = 237
LAYOUTS = ("fixed", "random per seed")


def first_clean_cycle(ds):
    """Per seed: the first cycle (1-based) that reached the target with no
    collision, NaN if none."""
    clean = (ds["success"] & (ds["collisions"] == 0)).values
    first = np.where(clean.any(axis=-1), clean.argmax(axis=-1) + 1.0, np.nan)
    return first


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed000", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--cycles", type=int, default=300, help="learning cycles (episodes)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    counts = (30, 40)
    if args.quick:
        args.seeds, args.cycles, counts = 4, 6, (30,)

    import jax
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.plotting import save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.envs import feasible_layouts
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.plotting import _pyplot, learning_curves, point_robot_paths
    from jaxqnav.sweeping import run_batch, seed_words
    from jaxqnav.training import record_episode

    os.makedirs(args.out, exist_ok=True)
    hp = jq.HParams.preset("seed000", **({"max_steps": 300} if args.quick else {}))
    horizon = int(hp.max_steps)
    root = jax.random.key(0)
    plt = _pyplot()
    fig_paths, axes_paths = plt.subplots(len(counts), 2, figsize=(12, 4.75 * len(counts)), squeeze=False)
    results = {}
    t0 = time.perf_counter()
    for row, k in enumerate(counts):
        name = f"PointRobot-Goal-{k}"
        env, params = jq.make(name)
        fixed = jq.sweep(env, params, grid={"lam": [float(hp.lam)]}, num_seeds=args.seeds,
                         num_episodes=args.cycles, hp=hp, key=root).isel(lam=0, drop=True)
        # one feasible random layout per seed, keyed by the seed index
        centers, radii = feasible_layouts(jax.random.key(1), args.seeds, params)
        batch_hp = jq.HParams(**{f: np.full(args.seeds, np.asarray(getattr(hp, f))) for f in HPARAM_FIELDS})
        out = run_batch(env, params, batch_hp, seed_words(root, args.seeds), args.cycles,
                        swept_params={"centers": centers, "radii": radii}, keep_q=False)
        per_seed = xr.Dataset({m: (("seed", "episode"), out[m]) for m in ("return", "length", "success",
                                                                          "collisions")},
                              coords={"seed": fixed["seed"], "episode": fixed["episode"]})
        for layout, ds in (("fixed", fixed), ("random per seed", per_seed)):
            results[k, layout] = (ds, first_clean_cycle(ds))
        key = jq.seed_key(root, 0)
        late = min(PAPER_CYCLE, args.cycles) - 1
        for col, cycle in enumerate((0, late)):
            states, live = record_episode(env, params, hp, key, cycle, horizon)
            live = np.asarray(live)
            path = np.stack([np.asarray(states.x)[live], np.asarray(states.y)[live]], axis=1)
            path = np.concatenate([np.asarray(params.start)[None], path])
            m = fixed.isel(seed=0, episode=cycle)
            label = (f"cycle {cycle + 1}: {int(m['length'])} steps, {int(m['collisions'])} collisions, "
                     f"{'reached' if bool(m['success']) else 'did not reach'} the target")
            point_robot_paths(env, params, [path], [label], ax=axes_paths[row, col],
                              title=f"{name}, seed 0, learning cycle {cycle + 1}")
    elapsed = time.perf_counter() - t0
    fig_paths.tight_layout()
    save_figure(fig_paths, os.path.join(args.out, "seed000_paths.png"))

    merged = xr.concat([xr.concat([results[k, lay][0].assign_coords(layout=lay) for lay in LAYOUTS], "layout")
                        .assign_coords(obstacles=k) for k in counts], dim="obstacles")
    merged["first_clean_cycle"] = (("obstacles", "layout", "seed"),
                                   np.stack([[results[k, lay][1] for lay in LAYOUTS] for k in counts]))
    merged.attrs.update({"hparams": "seed000 preset", "paper_first_cycle": PAPER_CYCLE,
                         "random_layouts": "jaxqnav.envs.feasible_layouts(jax.random.key(1), seeds, params)"})

    fig_hist, ax_hist = plt.subplots(figsize=(7, 4))
    bins = np.unique(np.geomspace(1, args.cycles + 1, 40).round()) - 0.5
    for (k, lay), (_, first) in results.items():
        finite = first[np.isfinite(first)]
        median = np.median(finite) if len(finite) else float("nan")
        ax_hist.hist(finite, bins=bins, histtype="step", lw=1.5,
                     label=f"{k} circles, {lay} layout (median {median:.0f}, never {np.isnan(first).sum()})")
    ax_hist.axvline(PAPER_CYCLE, color="k", ls="--", label=f"the paper: cycle {PAPER_CYCLE}")
    ax_hist.set_xscale("log")
    ax_hist.set_xlabel("first learning cycle that reaches the target without a collision")
    ax_hist.set_ylabel(f"seeds (of {args.seeds})")
    ax_hist.legend(fontsize=7)
    fig_hist.tight_layout()
    save_figure(fig_hist, os.path.join(args.out, "seed000_first_cycle.png"))

    fig_c, axes_c = plt.subplots(2, len(counts), figsize=(6 * len(counts), 7.5), squeeze=False)
    for col, k in enumerate(counts):
        sub = merged.sel(obstacles=k)
        learning_curves(sub, "success", by="layout", smoothing=5, ax=axes_c[0, col],
                        title=f"{k} circles: reached the target (mean of 5 cycles), 95% band")
        learning_curves(sub, "length", by="layout", smoothing=5, ax=axes_c[1, col],
                        title=f"{k} circles: steps per cycle (at most {horizon})")
    fig_c.tight_layout()
    save_figure(fig_c, os.path.join(args.out, "seed000_curves.png"))
    save_netcdf(merged, os.path.join(args.out, "seed000.nc"), compress=False)

    print(f"seed 000: {args.seeds} seeds x {args.cycles} cycles per condition (<= {horizon} steps each); "
          f"{elapsed:.1f} s")
    for (k, lay), (ds, first) in results.items():
        by = np.mean(first <= PAPER_CYCLE)
        last = ds.isel(episode=slice(-max(1, args.cycles // 10), None))
        print(f"  {k} circles, {lay} layout: collision-free path by cycle {PAPER_CYCLE} in {100 * by:.1f}% "
              f"of seeds (median first cycle "
              f"{np.nanmedian(first) if np.isfinite(first).any() else float('nan'):.0f}); last cycles: "
              f"success {float(last['success'].mean()):.3f}, {float(last['length'].mean()):.1f} steps, "
              f"{float(last['collisions'].mean()):.2f} collisions")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
