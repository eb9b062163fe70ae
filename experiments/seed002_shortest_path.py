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

Settings, side by side (all: alpha 0.9, Q = 0, 100 episodes). The paper leaves three things open,
so its protocol is run under every reading its text allows (a target is missed by the paper only
when every reading misses it):

* what "b = 0.6" is: gamma (gamma 0.6, epsilon 1: the behaviour is a uniform random walk) or
  epsilon (epsilon 0.6, gamma 1);
* what a move costs: its length (-1 straight, -sqrt(2) diagonal: the Euclidean reading, chosen
  first here), one move whatever its direction (-1 and -1: "let the reward value of oblique motion
  [be] 1" read as a diagonal counting as one move, the hop count; the env's
  ``reward_diagonal_step = reward_step``), or nothing (0: only the goal pays, the discount making
  the nearer goal worth more);
* whether reaching the goal pays (+100) or not (0, the reward matrix being move costs only; not
  with free moves, where nothing would be learned);

and each greedy path is judged two ways: every greedy move, ties included, on a Euclidean-shortest
path (jaxqnav's check), and the path the paper's rule walks, "the action with the highest Q value"
with ties to the first action in the paper's order (up, down, left, right, right-lower,
left-lower, right-upper, left-upper), whose Euclidean length must be the shortest 29.56. Under the
hop-count reading the share of greedy paths with the fewest moves (25) is printed too.

Variants (documented here, not the paper's): gamma 1, epsilon 1 (Q-learning is off-policy, so the
learned table's greedy path is what is measured); with the paper's "track path in memory to avoid
small loops" (``HParams(track_memory="avoid_revisits")``, also beside b = epsilon), without corner
cutting (``diagonal_rule="no_corner_cutting"``) and with no goal reward (Q = 0 then starts above Q*:
optimistic).

Rewards besides the readings: a collision -1 (the robot stays). With gamma = 1 and the Euclidean
cost the return of a path to the goal is 100 minus its length, so return-maximising paths are the
shortest ones; 100 exceeds every path's length, so Q = 0 starts below Q* everywhere. An episode ends
at the goal or after --horizon moves.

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


# the paper's list of moves (its "reward matrix"): upward, downward, left, right, right-lower,
# left-lower, right-upper, left-upper, as indices of jaxqnav's ACTIONS_8 (up, down, left, right,
# up_left, up_right, down_left, down_right)
PAPER_ORDER = (0, 1, 2, 3, 7, 6, 5, 4)
# the move cost readings: (straight, diagonal) rewards
MOVE_REWARDS = {"sqrt2": (-1.0, -math.sqrt(2.0)), "one": (-1.0, -1.0), "free": (0.0, 0.0)}
COST_LABELS = {"sqrt2": "moves -1/-sqrt(2)", "one": "moves -1/-1", "free": "moves free"}


def settings(variant_epsilon: float, variant_gamma: float, reward_goal: float) -> dict:
    """name -> (HParams overrides, GridSpec diagonal rule, move cost reading, goal reward, paper reading?)."""
    off, memory = "off", "avoid_revisits"
    table = {}
    for b in ("gamma", "epsilon"):
        for cost in MOVE_REWARDS:
            for goal in ((reward_goal, 0.0) if cost != "free" else (reward_goal,)):
                hp = dict(gamma=PAPER_B, epsilon=variant_epsilon) if b == "gamma" else \
                    dict(gamma=variant_gamma, epsilon=PAPER_B)
                name = f"paper: b = {b}, {COST_LABELS[cost]}, goal {goal:g}"
                table[name] = (dict(hp, track_memory=off), "corner_cutting", cost, goal, True)
    table["paper: b = epsilon, track memory"] = (dict(gamma=variant_gamma, epsilon=PAPER_B, track_memory=memory),
                                                 "corner_cutting", "sqrt2", reward_goal, True)
    variant = dict(gamma=variant_gamma, epsilon=variant_epsilon)
    table["variant"] = (dict(variant, track_memory=off), "corner_cutting", "sqrt2", reward_goal, False)
    table["variant, track memory"] = (dict(variant, track_memory=memory), "corner_cutting", "sqrt2", reward_goal,
                                      False)
    table["variant, no corner cutting"] = (dict(variant, track_memory=off), "no_corner_cutting", "sqrt2",
                                           reward_goal, False)
    table["variant, goal reward 0"] = (dict(variant, track_memory=off), "corner_cutting", "sqrt2", 0.0, False)
    return table


def paper_order(model):
    """``model`` (a CellModel) with its actions in the paper's order, so that the lowest index
    of a tie is the paper's first action."""
    import jax.numpy as jnp

    perm = jnp.asarray(PAPER_ORDER)
    return model.replace(target=model.target[:, perm], fail=model.fail[:, perm],
                         reward_move=model.reward_move[:, perm], valid_move=model.valid_move[:, perm])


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
    rewards = dict(reward_collision=-1.0)
    exact = {rule: planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=rule == "corner_cutting")
             for rule in ("corner_cutting", "no_corner_cutting")}
    fewest = {rule: planning.shortest_path(omap, (0, 1), (18, 19), 8, corner_cutting=rule == "corner_cutting",
                                           diagonal_cost="one") for rule in ("corner_cutting", "no_corner_cutting")}
    table = settings(args.epsilon, args.gamma, args.reward_goal)
    if args.quick:  # two readings of each open point and the variant
        table = {n: table[n] for n in (f"paper: b = gamma, moves -1/-sqrt(2), goal {args.reward_goal:g}",
                                       "paper: b = epsilon, moves -1/-1, goal 0", "variant")}
    names = list(table)
    seeds, episodes = args.seeds, args.episodes
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(0), s))(jnp.arange(seeds))
    shape = (len(names), seeds, episodes)
    optimal, paper_path = np.zeros(shape, bool), np.zeros(shape, bool)
    fewest_moves = np.zeros(shape, bool)
    length, paper_length = np.zeros(shape, np.float32), np.zeros(shape, np.float32)
    steps = np.zeros(shape, np.int32)
    final_q = {}
    timings = {}
    worlds = {}
    for rule, cost, goal_reward in sorted({table[n][1:4] for n in names} | {("corner_cutting", "sqrt2",
                                                                            args.reward_goal)}):
        env, params = jq.make("StaticGrid-20x20", diagonal_rule=rule, reward_step=MOVE_REWARDS[cost][0],
                              reward_diagonal_step=MOVE_REWARDS[cost][1], reward_goal=goal_reward, **rewards)
        model = planning.cell_model(env, params)
        costs, lengths = planning.cost_to_goal(env, params), planning.move_lengths(env)
        hops, ones = planning.cost_to_goal(env, params, diagonal_cost="one"), planning.move_lengths(env, "one")
        start = int(params.start[0]) * env.spec.width + int(params.start[1])
        in_paper_order = paper_order(model)
        lengths_paper = lengths[list(PAPER_ORDER)]

        def probe(q, model=model, costs=costs, lengths=lengths, start=start, hops=hops, ones=ones,
                  in_paper_order=in_paper_order, lengths_paper=lengths_paper):
            # every greedy move (ties included) on a Euclidean-shortest path; the path of the
            # paper's first-action ties (its Euclidean length); every greedy move on a path of
            # the fewest moves
            return (planning.greedy_path_check(model, q, start, costs, lengths, max_steps=400),
                    planning.greedy_path_check(in_paper_order, q[:, jnp.asarray(PAPER_ORDER)], start, costs,
                                               lengths_paper, max_steps=400).length,
                    planning.greedy_path_check(model, q, start, hops, ones, max_steps=400).optimal)

        worlds[rule, cost, goal_reward] = (env, params, model, probe)  # one probe object per world: one compile
    for i, name in enumerate(names):
        overrides, rule, cost, goal_reward, _ = table[name]
        env, params, _, probe = worlds[rule, cost, goal_reward]
        hp = jq.HParams(alpha=args.alpha, max_steps=args.horizon, **overrides)
        t0 = time.perf_counter()
        out, (check, first_tie_length, hop_optimal) = train_with_probe(env, params, hp, keys, episodes, probe)
        optimal[i], length[i] = np.asarray(check.optimal), np.asarray(check.length)
        paper_length[i] = np.asarray(first_tie_length)
        paper_path[i] = np.abs(paper_length[i] - exact[rule].length) < 1e-3
        fewest_moves[i] = np.asarray(hop_optimal)
        steps[i] = np.asarray(out.metrics["length"])
        timings[name] = time.perf_counter() - t0
        final_q[name] = (env, params, np.asarray(out.q[0]))

    first = first_optimal(optimal)  # [setting, seed]
    first_paper = first_optimal(paper_path)
    # What "b = gamma" optimises: the exact return-maximising policy at gamma 0.6 (value iteration)
    # under each reward reading, judged as the learned tables are
    vi_paths = {}
    for (rule, cost, goal_reward), (_, _, model, probe) in worlds.items():
        if rule == "corner_cutting":
            check, tie_length, hop_optimal = probe(planning.value_iteration(model, PAPER_B).q)
            vi_paths[cost, goal_reward] = (bool(check.optimal), float(tie_length), bool(hop_optimal))
    ds = xr.Dataset(
        {"greedy_path_optimal": (("setting", "seed", "episode"), optimal),
         "greedy_path_length": (("setting", "seed", "episode"), length),
         "paper_tie_path_length": (("setting", "seed", "episode"), paper_length),
         "paper_tie_path_optimal": (("setting", "seed", "episode"), paper_path),
         "greedy_path_fewest_moves": (("setting", "seed", "episode"), fewest_moves),
         "first_optimal_episode": (("setting", "seed"), first.astype(np.int32)),
         "first_paper_tie_optimal_episode": (("setting", "seed"), first_paper.astype(np.int32)),
         "training_steps": (("setting", "seed", "episode"), steps)},
        coords={"setting": names, "seed": np.arange(seeds), "episode": np.arange(1, episodes + 1)},
        attrs={"env": "StaticGrid-20x20", "alpha": args.alpha, "horizon": args.horizon,
               "shortest_path_corner_cutting": exact["corner_cutting"].length,
               "shortest_path_no_corner_cutting": exact["no_corner_cutting"].length,
               "fewest_moves_corner_cutting": fewest["corner_cutting"].length,
               "settings": str({n: table[n][:4] for n in names}),
               "reward_goal": args.reward_goal,
               "rewards": f"per setting (MOVE_REWARDS {MOVE_REWARDS}); collision -1",
               "paper_action_order": str(PAPER_ORDER),
               "first_optimal_episode": "1-based; 0 = never within the episodes"},
    )
    save_netcdf(ds, os.path.join(args.out, "seed002.nc"), compress=False)

    plt = _pyplot()
    x = np.arange(1, episodes + 1)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.5))
    for i, name in enumerate(names):
        ls = "--" if table[name][4] else "-"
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
    print(f"seed 002 on StaticGrid-20x20: {seeds} seeds x {episodes} episodes, alpha {args.alpha}, Q = 0, moves "
          f"per setting (-1 / -sqrt(2), -1 / -1 or free), -1 per collision, goal +{args.reward_goal:g} or 0; at most "
          f"{args.horizon} moves per episode")
    print(f"exact shortest path: {exact['corner_cutting'].length:.4f} (11 diagonal + 14 straight = "
          f"{len(exact['corner_cutting'].path) - 1} moves; {cuts} of its diagonals cut a wall corner; the paper: 29.4 "
          f"with sqrt(2) ~ 1.4); without corner cutting {exact['no_corner_cutting'].length:.4f} (7 diagonal + 22 "
          f"straight); the fewest moves: {fewest['corner_cutting'].length:g} ({fewest['no_corner_cutting'].length:g} "
          f"without corner cutting)")
    mid = min(57, episodes)
    print("all ties: every greedy move, ties included, on a Euclidean-shortest path; paper ties: the greedy path with "
          "ties to the first action in the paper's order, Euclidean-shortest; fewest moves: every greedy move on a "
          "path of the fewest moves")
    print(f"{'setting':48s} gamma  eps  memory | all ties: median first, at ep {mid} / {episodes} | paper ties: median "
          f"first, at ep {mid} / {episodes} | fewest moves at ep {mid} | median paper-tie path at ep {episodes} | "
          f"moves per episode")

    def median_first(f):
        med = np.median(np.where(f == 0, np.inf, f))
        return f"{med:g}" if np.isfinite(med) else f"> {episodes}"

    for i, name in enumerate(names):
        overrides = table[name][0]
        fin = np.median(paper_length[i, :, -1])
        print(f"{name:48s} {overrides['gamma']:5.2f} {overrides['epsilon']:4.2f}  "
              f"{'on' if overrides['track_memory'] != 'off' else 'off':6s} | {median_first(first[i]):>6s}, "
              f"{optimal[i, :, mid - 1].mean():6.1%} / {optimal[i, :, -1].mean():6.1%}        | "
              f"{median_first(first_paper[i]):>6s}, {paper_path[i, :, mid - 1].mean():6.1%} / "
              f"{paper_path[i, :, -1].mean():6.1%}          | {fewest_moves[i, :, mid - 1].mean():6.1%}            | "
              f"{fin:7.2f}                      | {steps[i].mean():8.1f}")
    for (cost, goal_reward), (all_ties, tie_length, hop_optimal) in sorted(vi_paths.items()):
        print(f"value iteration at gamma {PAPER_B}, {COST_LABELS[cost]}, goal {goal_reward:g}: all ties "
              f"{'shortest' if all_ties else 'not all shortest'}; paper-tie path {tie_length:.2f} "
              f"({'shortest' if abs(tie_length - exact['corner_cutting'].length) < 1e-3 else 'not shortest'}); "
              f"{'fewest moves' if hop_optimal else 'not all on fewest-move paths'}")
    print("timings (s; compare them only on an otherwise idle machine): " + ", ".join(f"{n}: {t:.0f}" for n, t in timings.items()))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
