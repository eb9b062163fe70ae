"""The README's figures: small PNGs under docs/ (each under 150 KB).

* ``docs/heatmap.png``: seed 003's success-probability heatmaps on
  ``TeleportGrid-10x10`` (the random walker of Algorithm 2 with obstacles
  fixed per trial and re-drawn every step, learned greedy agents tested on
  the averaged table, exact optimum) for T = 100, 200, 500, 1000;
* ``docs/learning_curves.png``: training success per episode for three
  step sizes, mean and 95 % band over seeds, beside epsilon-greedy on Q*
  (the limit of epsilon-greedy Q-learning) and the best epsilon-greedy
  success (a bound);
* ``docs/grid_path.png``: one greedy episode of a learned agent with the
  obstacles of every step shown.

Usage: python experiments/make_docs_figures.py [--out docs] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

MAX_BYTES = 150_000


def _save_small(fig, path, dpi=80):
    """Save ``fig`` as PNG (write-then-rename), lowering the resolution until
    the file is under ``MAX_BYTES``. Returns ``(bytes, dpi)``."""
    import io
    import pathlib

    import matplotlib.pyplot as plt

    from jaxqnav.results import write_atomic

    while True:
        buffer = io.BytesIO()
        fig.savefig(buffer, dpi=dpi, bbox_inches="tight", format="png")
        if buffer.tell() < MAX_BYTES or dpi <= 40:
            break
        dpi = int(dpi * 0.85)
    write_atomic(path, lambda p: pathlib.Path(p).write_bytes(buffer.getvalue()))
    plt.close(fig)
    return buffer.tell(), dpi


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="docs", help="output folder (default: %(default)s)")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    seeds, episodes, hm_seeds, hm_episodes, trials = (3, 20, 2, 10, 20) if args.quick else (200, 300, 20, 150, 500)

    import jax

    import jaxqnav as jq
    from jaxqnav import planning
    from jaxqnav.plotting import grid_rollout, learning_curves, success_heatmaps

    os.makedirs(args.out, exist_ok=True)
    env, params = jq.make("TeleportGrid-10x10")
    hp = jq.HParams.preset("seed003")
    t0 = time.perf_counter()
    report = []

    hm = jq.success_heatmap(env, params, hp, jax.random.key(0), max_steps=(100, 200, 500, 1000),
                            num_seeds=hm_seeds, num_episodes=hm_episodes, num_trials=trials)
    fig = success_heatmaps(hm)
    fig.suptitle(f"TeleportGrid-10x10: P(reach each goal cell from S within T steps); learned = greedy on the "
                 f"averaged table after {hm_episodes} episodes ({hm_seeds} seeds)", fontsize=10)
    report.append(("heatmap.png", _save_small(fig, os.path.join(args.out, "heatmap.png"), dpi=70)))

    ds = jq.sweep(env, params, grid={"alpha": [0.01, 0.1, 0.5]}, num_seeds=seeds, num_episodes=episodes, hp=hp)
    limit, _ = planning.epsilon_greedy_on_q_star(env, params, 0.95, 0.1, 100)
    bound = planning.best_epsilon_greedy_success(env, params, 0.1, 100)
    alphas = (0.01, 0.1, 0.5)
    fig = learning_curves(ds, "success", by="alpha", smoothing=10, reference={a: limit for a in alphas},
                          reference_label=f"epsilon-greedy on Q* (limit of Q-learning): {limit:.3f}",
                          bound={a: bound for a in alphas}, bound_label=f"best epsilon-greedy (bound): {bound:.3f}",
                          title=f"TeleportGrid-10x10: training success, mean and 95% band over {seeds} seeds")
    fig.set_size_inches(6, 3.6)
    report.append(("learning_curves.png", _save_small(fig, os.path.join(args.out, "learning_curves.png"))))

    out = jq.train(env, params, hp, jq.seed_key(jax.random.key(0), 0), num_episodes=max(episodes, 300))
    path = jq.rollout(env, params, out.q, jax.random.key(2), max_steps=100)
    fig = grid_rollout(env, params, path, max_frames=12, ncols=6,
                       title=f"a learned greedy episode among obstacles that jump after every step "
                             f"({int(path.length)} steps)")
    report.append(("grid_path.png", _save_small(fig, os.path.join(args.out, "grid_path.png"))))

    for name, (size, dpi) in report:
        print(f"{os.path.join(args.out, name)}: {size / 1000:.0f} kB at {dpi} dpi")
    print(f"docs figures in {time.perf_counter() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
