"""Seed 002: Q-learning finds the shortest path on a 20x20 map with 8 moves.

The paper (seed 002) trains one agent with alpha = 0.9 and a second parameter
"b = 0.6" for 100 cycles (iterations, start to goal), starting from Q = 0, and
reports a shortest path of 29.4 after 57 iterations. Here, on
``StaticGrid-20x20`` (start (0,1), goal (18,19); its exact shortest path is
11 diagonal + 14 straight moves = 29.56, or 7 + 22 = 31.90 when a diagonal
may not cut a wall's corner), 200 seeds are trained side by side and after
every episode each agent's greedy path is checked exactly
(:func:`jaxqnav.planning.greedy_path_check`: every greedy move, ties
included, lies on a shortest path), so "the first episode at which the
greedy path is the shortest one" is measured, not sampled.

Settings, side by side (all: alpha 0.9, Q = 0, 100 episodes):

* paper protocol, "b" read as gamma: gamma 0.6, epsilon as our variant's;
* paper protocol, "b" read as epsilon: epsilon 0.6, gamma as our variant's;
* variant (documented here): gamma 1, epsilon 1 (the behaviour is a uniform
  random walk; Q-learning is off-policy, so the learned table's greedy path
  is what is measured);
* each of the last two with the paper's "track path in memory to avoid small
  loops" (``HParams(track_memory="avoid_revisits")``), the variant without
  corner cutting (``diagonal_rule="no_corner_cutting"``) and the variant with
  no goal reward (Q = 0 then starts above Q*: optimistic).

Rewards (chosen here; the paper gives only "the reward value of oblique
motion [is] 1"): a move costs its length (-1 straight, -sqrt(2) diagonal), a
collision -1 (the robot stays), the goal +100. With gamma = 1 the return of
a path to the goal is 100 minus its length, so return-maximising paths are
the shortest ones; 100 exceeds every path's length, so Q = 0 starts below
Q* everywhere. An episode ends at the goal or after --horizon moves.

Outputs (in --out): ``seed002.nc`` (greedy-path length and optimality per
setting, seed and episode, training steps per episode), ``seed002_curves.png``
(share of seeds whose greedy path is optimal, per episode, and the median
greedy-path length beside the exact shortest path) and ``seed002_path.png``
(a learned path and both exact shortest paths on the map).

Usage: python experiments/seed002_shortest_path.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import math
import os
import time

import numpy as np

PAPER_B = 0.6


def settings(variant_epsilon: float, variant_gamma: float) -> dict:
    """name -> (HParams overrides (and ``reward_goal``), GridSpec diagonal rule, paper protocol?)."""
    off, memory = "off", "avoid_revisits"
    return {
        "paper: b = gamma": (dict(gamma=PAPER_B, epsilon=variant_epsilon, track_memory=off), "corner_cutting", True),
        "paper: b = epsilon": (dict(gamma=variant_gamma, epsilon=PAPER_B, track_memory=off), "corner_cutting", True),
        "paper: b = epsilon, track memory": (dict(gamma=variant_gamma, epsilon=PAPER_B, track_memory=memory),
                                             "corner_cutting", True),
        "variant": (dict(gamma=variant_gamma, epsilon=variant_epsilon, track_memory=off), "corner_cutting", False),
        "variant, track memory": (dict(gamma=variant_gamma, epsilon=variant_epsilon, track_memory=memory),
                                  "corner_cutting", False),
        "variant, no corner cutting": (dict(gamma=variant_gamma, epsilon=variant_epsilon, track_memory=off),
                                       "no_corner_cutting", False),
        "variant, goal reward 0": (dict(gamma=variant_gamma, epsilon=variant_epsilon, track_memory=off,
                                        reward_goal=0.0), "corner_cutting", False),
    }


def first_optimal(optimal: np.ndarray) -> np.ndarray:
    """1-based first episode at which each row is True; 0 where never."""
    return np.where(optimal.any(axis=-1), np.argmax(optimal, axis=-1) + 1, 0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed002", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--episodes", type=int, default=100, help="episodes (the paper's 100 cycles)")
    parser.add_argument("--alpha", type=float, default=0.9, help="learning rate (seed 002: 0.9)")
    parser.add_argument("--epsilon", type=float, default=1.0, help="the variant's epsilon")
    parser.add_argument("--gamma", type=float, default=1.0, help="the variant's gamma")
    parser.add_argument("--horizon", type=int, default=20_000, help="moves per episode at most")
    parser.add_argument("--reward-goal", type=float, default=100.0)
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.episodes, args.horizon = 3, 4, 300

    import jax
    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav import planning
    from jaxqnav.envs.maps import STATIC_20X20, parse_ascii_map
    from jaxqnav.plotting import _pyplot, save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.training import train_with_probe

    os.makedirs(args.out, exist_ok=True)
    omap = parse_ascii_map(STATIC_20X20)
    rewards = dict(reward_step=-1.0, reward_diagonal_step=-math.sqrt(2.0), reward_collision=-1.0,
                   reward_goal=args.reward_goal)
    exact = {rule: planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=rule == "corner_cutting")
             for rule in ("corner_cutting", "no_corner_cutting")}
    table = settings(args.epsilon, args.gamma)
    if args.quick:  # the paper's two readings and the variant: one compiled program
        table = {n: table[n] for n in ("paper: b = gamma", "paper: b = epsilon", "variant")}
    names = list(table)
    seeds, episodes = args.seeds, args.episodes
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(0), s))(jnp.arange(seeds))
    optimal = np.zeros((len(names), seeds, episodes), bool)
    length = np.zeros((len(names), seeds, episodes), np.float32)
    steps = np.zeros((len(names), seeds, episodes), np.int32)
    final_q = {}
    timings = {}
    worlds = {}
    for rule, goal_reward in sorted({(table[n][1], table[n][0].get("reward_goal", args.reward_goal)) for n in names}
                                    | {("corner_cutting", args.reward_goal)}):
        env, params = jq.make("StaticGrid-20x20", diagonal_rule=rule, **{**rewards, "reward_goal": goal_reward})
        model = planning.cell_model(env, params)
        costs, lengths = planning.cost_to_goal(env, params), planning.move_lengths(env)
        start = int(params.start[0]) * env.spec.width + int(params.start[1])

        def probe(q, model=model, costs=costs, lengths=lengths, start=start):
            return planning.greedy_path_check(model, q, start, costs, lengths, max_steps=400)

        worlds[rule, goal_reward] = (env, params, model, probe)  # one probe object per world: one compile
    for i, name in enumerate(names):
        overrides, rule, _ = table[name]
        overrides = dict(overrides)
        env, params, _, probe = worlds[rule, overrides.pop("reward_goal", args.reward_goal)]
        hp = jq.HParams(alpha=args.alpha, max_steps=args.horizon, **overrides)
        t0 = time.perf_counter()
        out, check = train_with_probe(env, params, hp, keys, episodes, probe)
        optimal[i], length[i] = np.asarray(check.optimal), np.asarray(check.length)
        steps[i] = np.asarray(out.metrics["length"])
        timings[name] = time.perf_counter() - t0
        final_q[name] = (env, params, np.asarray(out.q[0]))

    first = first_optimal(optimal)  # [setting, seed]
    # What "b = gamma" optimises: the exact return-maximising policy at gamma 0.6 (value iteration)
    env, params, model, probe = worlds["corner_cutting", args.reward_goal]
    vi = planning.value_iteration(model, PAPER_B)
    vi_b = probe(vi.q)
    ds = xr.Dataset(
        {"greedy_path_optimal": (("setting", "seed", "episode"), optimal),
         "greedy_path_length": (("setting", "seed", "episode"), length),
         "first_optimal_episode": (("setting", "seed"), first.astype(np.int32)),
         "training_steps": (("setting", "seed", "episode"), steps)},
        coords={"setting": names, "seed": np.arange(seeds), "episode": np.arange(1, episodes + 1)},
        attrs={"env": "StaticGrid-20x20", "alpha": args.alpha, "horizon": args.horizon,
               "shortest_path_corner_cutting": exact["corner_cutting"].length,
               "shortest_path_no_corner_cutting": exact["no_corner_cutting"].length,
               "settings": str({n: (table[n][0], table[n][1]) for n in names}),
               "reward_goal": args.reward_goal,
               "rewards": f"step -1 (straight) / -sqrt(2) (diagonal), collision -1, goal +{args.reward_goal:g}",
               "first_optimal_episode": "1-based; 0 = never within the episodes"},
    )
    save_netcdf(ds, os.path.join(args.out, "seed002.nc"), compress=False)

    plt = _pyplot()
    x = np.arange(1, episodes + 1)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, name in enumerate(names):
        ls = "--" if table[name][2] else "-"
        axes[0].plot(x, optimal[i].mean(axis=0), ls=ls, label=name)
        finite = np.where(np.isfinite(length[i]), length[i], np.nan)
        reached = np.isfinite(length[i]).any(axis=0)
        med = np.full(episodes, np.nan)
        med[reached] = np.nanmedian(finite[:, reached], axis=0)
        axes[1].plot(x, med, ls=ls, label=name)
    axes[0].axvline(57, color="grey", ls=":", lw=1, label="the paper's 57 iterations")
    axes[0].set_ylabel(f"share of {seeds} seeds whose greedy path is optimal")
    for rule, style in (("corner_cutting", "k--"), ("no_corner_cutting", "k:")):
        axes[1].axhline(exact[rule].length, color="k", ls=style[1:], lw=1,
                        label=f"exact shortest, {rule.replace('_', ' ')}: {exact[rule].length:.2f}")
    axes[1].set_ylabel("median greedy-path length (seeds that reach the goal)")
    axes[1].set_ylim(exact["corner_cutting"].length - 1, exact["corner_cutting"].length + 25)
    for ax in axes:
        ax.set_xlabel("episode (iteration)")
        ax.legend(fontsize=7)
    fig.suptitle(f"seed 002 on StaticGrid-20x20: alpha {args.alpha}, Q = 0, {seeds} seeds", fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed002_curves.png"))

    fig, ax = plt.subplots(figsize=(5, 5))
    ax.imshow(omap, cmap="Greys", origin="upper")
    env, params, q = final_q["variant"]
    cells = np.asarray(jq.rollout(env, params, jnp.asarray(q), jax.random.key(1), max_steps=200).cells)
    path = [divmod(int(c), 20) for c in dict.fromkeys(cells.tolist())]
    ax.plot([c for _, c in path], [r for r, _ in path], "o-", ms=3,
            label=f"learned (variant, seed 0), {length[names.index('variant'), 0, -1]:.2f}")
    for rule, color in (("corner_cutting", "tab:red"), ("no_corner_cutting", "tab:green")):
        p = exact[rule].path
        ax.plot([c for _, c in p], [r for r, _ in p], "--", color=color,
                label=f"exact shortest, {rule.replace('_', ' ')}: {exact[rule].length:.2f}")
    ax.plot(1, 0, "g^", ms=10)
    ax.plot(19, 18, "r*", ms=12)
    ax.legend(loc="lower left", fontsize=7)
    ax.set_title(f"greedy path after episode {episodes}")
    save_figure(fig, os.path.join(args.out, "seed002_path.png"), bbox_inches="tight")

    cuts = sum(1 for (r, c), (r2, c2) in zip(exact["corner_cutting"].path[:-1], exact["corner_cutting"].path[1:])
               if r2 != r and c2 != c and (omap[r2, c] or omap[r, c2]))
    print(f"seed 002 on StaticGrid-20x20: {seeds} seeds x {episodes} episodes, alpha {args.alpha}, Q = 0, rewards "
          f"-1 / -sqrt(2) per move, -1 per collision, +{args.reward_goal:g} at the goal; at most {args.horizon} "
          f"moves per episode")
    print(f"exact shortest path: {exact['corner_cutting'].length:.4f} (11 diagonal + 14 straight; {cuts} of its "
          f"diagonals cut a wall corner; the paper: 29.4 with sqrt(2) ~ 1.4); without corner cutting "
          f"{exact['no_corner_cutting'].length:.4f} (7 diagonal + 22 straight)")
    mid = min(57, episodes)
    print(f"{'setting':34s} gamma  eps  memory goal  diagonals        | median first-optimal episode | optimal after "
          f"ep {mid} / ep {episodes} | median greedy path at ep {episodes} | moves per episode")
    for i, name in enumerate(names):
        overrides, rule, _ = table[name]
        never = int((first[i] == 0).sum())
        med = np.median(np.where(first[i] == 0, np.inf, first[i]))
        med_s = f"{med:g}" if np.isfinite(med) else f"> {episodes}"
        fin = np.median(length[i, :, -1])
        print(f"{name:34s} {overrides['gamma']:5.2f} {overrides['epsilon']:4.2f}  "
              f"{'on' if overrides['track_memory'] != 'off' else 'off':6s} {overrides.get('reward_goal', args.reward_goal):4g}"
              f"  {rule:17s}| {med_s:>6s} (never: {never:3d} seeds)   | {optimal[i, :, mid - 1].mean():6.1%} / "
              f"{optimal[i, :, -1].mean():6.1%}           | {fin:7.2f}                   | {steps[i].mean():8.1f}")
    print(f"the exact return-maximising policy at gamma {PAPER_B} (value iteration, these rewards): greedy path "
          f"{float(vi_b.length):.2f} long, {'a' if bool(vi_b.optimal) else 'not a'} shortest path")
    print("timings (s; compare them only on an otherwise idle machine): " + ", ".join(f"{n}: {t:.0f}" for n, t in timings.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
