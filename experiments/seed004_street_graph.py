"""Seed 004: Q-learning vs value iteration on a street graph of irregular intersections.

The paper (seed 004) runs a robot on streets whose intersections have a
varying number of streets. Its Q-learner sees 8 states (quadrant of the goal
x whether the last move brought it nearer), picks one of 36 headings greedily
("x = Max(Q(x, u'))", exploring only through a zero or random initial table)
and is rewarded +1 nearer / -1 farther / 0; its value-iteration robot keeps one
value per intersection and backs it up where it stands. Its tests, with the
iteration counts it gives (an iteration runs from the start to the goal):

* Test 1: Q vs VI, goal fixed, 20 iterations; Test 2: Q with a zero vs a
  random table, goal fixed (20 iterations, as Test 1);
* Test 3: Q zero vs random, 40 iterations, the goal moved every 10;
* Test 4: Q vs VI with its "learning end" condition, 40 iterations, moving goal;
* Test 5: Q vs VI without learning end, 20 iterations, moving goal;
* Test 6: Q vs VI re-initialised at each goal move, with learning end, 20.

Here, on ``StreetGraph-Irregular`` (50 nodes, start node 0, goal node 49; the
moving goal visits 49, 40, 9, 25 for 10 iterations each), many seeds run side
by side, each method on each task, with two rewards for both learners: the
paper's +1/-1/0 ("pm1") and -1 per street ("step"), and with the real
robot's heading error of +-10 degrees as an extra. Runs are 40 iterations
long; a 20-iteration test reads the first 20 (no run depends on later
iterations). Methods:

* paper protocol: ``Q greedy zero``, ``Q greedy random`` (epsilon 0, Q = 0 or
  Q ~ U[0, 1], the paper's Table 2 range), ``VI learning end`` (Tests 1 and 4,
  and Test 6 with ``VI re-init``), ``VI no learning end`` (Test 5);
* the paper protocol under the other reading of how a chosen heading becomes a street (the
  paper does not say): ``Q greedy zero, streets`` and ``Q greedy random, streets`` choose only
  among the headings of the streets at their intersection (``heading_rule="existing_streets"``:
  each street's direction rounded to the nearest 10 degrees) instead of taking the street
  nearest to any of the 36 headings;
* extras: ``Q eps0.1 zero`` / ``Q eps0.1 random`` (epsilon-greedy 0.1),
  ``Q node eps0.1`` (state = intersection, as value iteration's) and
  ``VI no learning end g1`` (gamma 1: with -1 per street this robot is
  LRTA*, which reaches the goal in every iteration and converges to a
  shortest path).

Not in the paper, chosen here [004.2, 004.4]: alpha 0.5 and gamma 0.9 for Q-learning, gamma
0.9 for value iteration too (equal terms; with gamma 1 seed 004's +-1 reward
makes values grow without bound on cycles of positive return), an iteration
cut after 200 streets (a greedy learner on 8 aliased states can circle for
ever), the goals of the moving task, the uniform heading error. Every curve
stands beside the fewest streets from the start to the current goal (BFS):
the exact optimum of the node-view task and a lower bound for every learner.

Outputs (in --out): ``seed004.nc`` (steps and success per method, reward,
heading error, task, seed and iteration, greedy-policy streets after the
fixed-goal runs, the shortest paths), ``seed004_fixed.png`` (Tests 1-2),
``seed004_moving.png`` (Tests 3-6) and ``seed004_map.png``.

Usage: python experiments/seed004_street_graph.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import itertools
import os
import time

import numpy as np

# name -> (kind, options)
METHODS = {
    "Q greedy zero": ("Q", dict(view="heading", epsilon=0.0, init=(0.0, 0.0))),
    "Q greedy random": ("Q", dict(view="heading", epsilon=0.0, init=(0.0, 1.0))),
    "VI learning end": ("VI", dict(learning_end=True, reinit=False)),
    "VI no learning end": ("VI", dict(learning_end=False, reinit=False)),
    "VI re-init": ("VI", dict(learning_end=True, reinit=True)),
    "VI no learning end g1": ("VI", dict(learning_end=False, reinit=False, gamma=1.0)),
    "Q eps0.1 zero": ("Q", dict(view="heading", epsilon=0.1, init=(0.0, 0.0))),
    "Q eps0.1 random": ("Q", dict(view="heading", epsilon=0.1, init=(0.0, 1.0))),
    "Q node eps0.1": ("Q", dict(view="node", epsilon=0.1, init=(0.0, 0.0))),
    # the paper's learner under the other reading of how a heading becomes a street: it chooses
    # among the headings of the streets at its intersection (heading_rule "existing_streets")
    "Q greedy zero, streets": ("Q", dict(view="heading", epsilon=0.0, init=(0.0, 0.0), rule="existing_streets")),
    "Q greedy random, streets": ("Q", dict(view="heading", epsilon=0.0, init=(0.0, 1.0), rule="existing_streets")),
}
PAPER_Q = ("Q greedy zero", "Q greedy random", "Q greedy zero, streets", "Q greedy random, streets")
REWARDS = {"pm1": {}, "step": dict(reward_nearer=-1.0, reward_farther=-1.0, reward_equal=-1.0)}
TASKS = ("fixed goal", "moving goal")
MOVING_GOALS = (49, 40, 9, 25)  # top right, top left, bottom right, centre
# The paper's tests: (task, iterations, methods compared)
TESTS = {
    "Test 1": (0, 20, PAPER_Q + ("VI learning end",)),
    "Test 2": (0, 20, PAPER_Q),
    "Test 3": (1, 40, PAPER_Q),
    "Test 4": (1, 40, PAPER_Q + ("VI learning end",)),
    "Test 5": (1, 20, PAPER_Q + ("VI no learning end",)),
    "Test 6": (1, 20, PAPER_Q + ("VI re-init",)),
}


def mean_band(x):
    """Mean over axis 0 and its 95 % confidence band (normal, 1.96 standard errors)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(axis=0)
    half = 1.96 * x.std(axis=0, ddof=1) / np.sqrt(x.shape[0]) if x.shape[0] > 1 else np.zeros_like(mean)
    return mean, mean - half, mean + half


def greedy_steps(env, params, tables, horizon):
    """Streets the greedy policy of each Q-table takes from the start to
    episode 0's goal (ties to the lowest heading, no heading error);
    ``horizon`` if it does not arrive."""
    import jax
    import jax.numpy as jnp

    from jaxqnav.envs.contract import env_allowed_actions

    params = params.replace(heading_error=jnp.float32(0.0))

    def one(q):
        obs, state = env.reset(jax.random.key(0), params)

        def body(c):
            t, obs, state, _ = c
            allowed = env_allowed_actions(env, state, params)  # the env's heading rule
            row = q[obs] if allowed is None else jnp.where(allowed, q[obs], -jnp.inf)
            obs, state, _, term, _, _ = env.step(jax.random.key(0), state, jnp.argmax(row), params)
            return t + 1, obs, state, term

        t, *_ = jax.lax.while_loop(lambda c: (c[0] < horizon) & ~c[3], body,
                                   (jnp.int32(0), obs, state, jnp.bool_(False)))
        return t

    return np.asarray(jax.jit(jax.vmap(one))(jnp.asarray(tables)))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed004", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--period", type=int, default=10, help="iterations per goal (the paper: 10)")
    parser.add_argument("--alpha", type=float, default=0.5, help="Q-learning's beta (not given: chosen here [004.2])")
    parser.add_argument("--gamma", type=float, default=0.9, help="discount of both learners (chosen here [004.2])")
    parser.add_argument("--horizon", type=int, default=200, help="streets per iteration at most (chosen here [004.4])")
    parser.add_argument("--heading-error", type=float, default=10.0, help="the extra runs' error (the robot: 10)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.period, args.horizon = 4, 3, 60
    episodes = args.period * len(MOVING_GOALS)
    short = episodes // 2  # the paper's 20 of 40
    errors = (0.0, args.heading_error)

    import jax
    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.envs.street_graph import goal_of_episode, street_rewards
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.learning.value_iteration_agent import run_value_iteration_agent
    from jaxqnav.planning import graph_bfs_hops, graph_value_iteration
    from jaxqnav.plotting import _pyplot, save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.sweeping import seed_words

    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    env, base = jq.make("StreetGraph-Irregular")
    env_node, _ = jq.make("StreetGraph-Irregular", view="node")
    env_streets, _ = jq.make("StreetGraph-Irregular", heading_rule="existing_streets")
    start, goal = int(base.start), int(base.goal)
    assert goal == MOVING_GOALS[0]
    next_goals = np.array(MOVING_GOALS[1:], np.int32)
    nb, mask, xy = np.asarray(base.neighbours), np.asarray(base.mask), np.asarray(base.xy)

    def task_params(reward, task, error):
        # The fixed goal is a schedule that "moves" the goal onto itself, so
        # that every run of a view has the same params shapes (one compile).
        schedule = next_goals if task else np.full(len(next_goals), goal, np.int32)
        return env.make_params(**{**{f: np.asarray(getattr(base, f)) for f in ("xy", "neighbours", "mask")},
                                  "start": start, "goal": goal, **REWARDS[reward], "heading_error": error,
                                  "next_goals": schedule, "goal_period": args.period})

    goals = np.array([[goal] * episodes,
                      [int(goal_of_episode(task_params("pm1", 1, 0.0), e)) for e in range(episodes)]])
    hops = {g: graph_bfs_hops(nb, mask, g) for g in MOVING_GOALS}
    shortest = np.vectorize(lambda g: hops[g][start])(goals)

    seeds = args.seeds
    names = list(METHODS)
    shape = (len(METHODS), len(REWARDS), len(errors), len(TASKS), seeds, episodes)
    steps = np.zeros(shape, np.int32)
    success = np.zeros(shape, bool)
    greedy = np.full((len(METHODS), len(REWARDS), len(errors), seeds), -1, np.int32)
    # Every (method, reward, error, task, seed) is one agent; one batch per kind of learner and view.
    cells = list(itertools.product(range(len(METHODS)), range(len(REWARDS)), range(len(errors)),
                                   range(len(TASKS)), range(seeds)))
    swept_fields = ("reward_nearer", "reward_farther", "reward_equal", "heading_error", "next_goals")

    def batch_params(rows):
        per = [task_params(list(REWARDS)[r], t, errors[h]) for _, r, h, t, _ in rows]
        return {f: np.stack([np.asarray(getattr(p, f)) for p in per]) for f in swept_fields}

    q_keys = seed_words(jax.random.key(4), seeds)
    for view, rule, view_env in (("heading", "nearest_street", env), ("node", "nearest_street", env_node),
                                 ("heading", "existing_streets", env_streets)):
        rows = [c for c in cells if METHODS[names[c[0]]][0] == "Q" and METHODS[names[c[0]]][1]["view"] == view
                and METHODS[names[c[0]]][1].get("rule", "nearest_street") == rule]
        opts = [METHODS[names[c[0]]][1] for c in rows]
        hp = {f: np.full(len(rows), np.asarray(getattr(jq.HParams(), f))) for f in HPARAM_FIELDS}
        hp.update(alpha=np.full(len(rows), args.alpha), gamma=np.full(len(rows), args.gamma),
                  max_steps=np.full(len(rows), args.horizon), epsilon=np.array([o["epsilon"] for o in opts]),
                  q_init_low=np.array([o["init"][0] for o in opts]), q_init_high=np.array([o["init"][1] for o in opts]))
        out = jq.run_batch(view_env, task_params("pm1", 0, 0.0), jq.HParams(**hp), q_keys[[c[4] for c in rows]],
                           episodes, swept_params=batch_params(rows), keep_q=True, workers=0)
        for i, (m, r, h, t, sd) in enumerate(rows):
            steps[m, r, h, t, sd], success[m, r, h, t, sd] = out["length"][i], out["success"][i]
        fixed = [i for i, c in enumerate(rows) if c[3] == 0]
        g = greedy_steps(view_env, task_params("pm1", 0, 0.0), out["q"][fixed], args.horizon)
        for i, gi in zip(fixed, g):
            m, r, h, _, sd = rows[i]
            greedy[m, r, h, sd] = gi

    rows = [c for c in cells if METHODS[names[c[0]]][0] == "VI"]
    vi_params = jax.tree.map(jnp.asarray, task_params("pm1", 0, 0.0).replace(**batch_params(rows)))
    flags = np.array([[METHODS[names[c[0]]][1]["learning_end"], METHODS[names[c[0]]][1]["reinit"]] for c in rows])
    vi_gamma = np.array([METHODS[names[c[0]]][1].get("gamma", args.gamma) for c in rows], np.float32)
    vi_keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(5), s))(jnp.asarray([c[4] for c in rows]))
    in_axes = jax.tree.map(lambda _: None, vi_params).replace(**{f: 0 for f in swept_fields})
    vi_fn = jax.jit(jax.vmap(lambda k, p, le, ri, g: run_value_iteration_agent(
        k, p, episodes, args.horizon, gamma=g, learning_end=le, reinit_on_goal_move=ri)[:2],
        in_axes=(0, in_axes, 0, 0, 0)))
    vi_steps, vi_success = (np.asarray(a) for a in vi_fn(vi_keys, vi_params, jnp.asarray(flags[:, 0]),
                                                         jnp.asarray(flags[:, 1]), jnp.asarray(vi_gamma)))
    for i, (m, r, h, t, sd) in enumerate(rows):
        steps[m, r, h, t, sd], success[m, r, h, t, sd] = vi_steps[i], vi_success[i]
    elapsed = time.perf_counter() - t0

    # The paper's +-1 reward under exact value iteration on the node graph: does its greedy policy arrive?
    vi_pm1 = {}
    for gamma in (args.gamma, 1.0):
        rewards = np.asarray(street_rewards(task_params("pm1", 0, 0.0)))
        _, slot, iters = graph_value_iteration(nb, mask, rewards, goal, gamma, max_iterations=2000)
        node, arrived = start, None
        for t in range(4 * len(xy)):
            node = int(nb[node, int(slot[node])])
            if node == goal:
                arrived = t + 1
                break
        vi_pm1[gamma] = (int(iters), arrived)

    ds = xr.Dataset(
        {"steps": (("method", "reward", "heading_error", "task", "seed", "iteration"), steps),
         "success": (("method", "reward", "heading_error", "task", "seed", "iteration"), success),
         "greedy_steps_fixed": (("method", "reward", "heading_error", "seed"), greedy),
         "goal": (("task", "iteration"), goals.astype(np.int32)),
         "shortest_streets": (("task", "iteration"), shortest.astype(np.int32))},
        coords={"method": names, "reward": list(REWARDS), "heading_error": list(errors), "task": list(TASKS),
                "seed": np.arange(seeds), "iteration": np.arange(1, episodes + 1)},
        attrs={"env": "StreetGraph-Irregular", "start": start, "moving_goals": list(MOVING_GOALS),
               "goal_period": args.period, "horizon": args.horizon,
               "q_hparams": f"alpha={args.alpha}, gamma={args.gamma}",
               "vi": f"online backups at visited intersections, gamma {args.gamma}, V0 = 0",
               "rewards": "pm1: +1 nearer / -1 farther / 0; step: -1 per street",
               "greedy_steps_fixed": "streets of the greedy policy of the final fixed-goal Q-table (VI: -1)"},
    )
    save_netcdf(ds, os.path.join(args.out, "seed004.nc"), compress=False)

    plt = _pyplot()
    x = np.arange(1, episodes + 1)
    for task, fname in ((0, "fixed"), (1, "moving")):
        fig, axes = plt.subplots(1, 2, figsize=(13, 4.5), sharey=True)
        for ax, (r, reward) in zip(axes, enumerate(REWARDS)):
            for m, name in enumerate(names):
                if name in ("Q eps0.1 random",) or (task == 0 and name == "VI re-init"):
                    continue
                mean, lo, hi = mean_band(steps[m, r, 0, task])
                ax.plot(x, mean, label=name, ls="--" if METHODS[name][0] == "VI" else "-")
                ax.fill_between(x, lo, hi, alpha=0.15)
            ax.step(x, shortest[task], where="mid", color="k", ls=":", label="shortest path (lower bound)")
            if task == 1:
                for e in range(args.period, episodes, args.period):
                    ax.axvline(e + 0.5, color="grey", lw=0.8, ls=":")
            ax.set_yscale("log")
            ax.set_xlabel("iteration (start to goal)")
            ax.set_title(f"reward {reward} ({'+1 nearer / -1 farther' if reward == 'pm1' else '-1 per street'})",
                         fontsize=9)
        axes[0].set_ylabel(f"streets to the goal (at most {args.horizon})")
        axes[1].legend(fontsize=7)
        fig.suptitle(f"seed 004, StreetGraph-Irregular, {TASKS[task]}: mean of {seeds} seeds, 95 % bands",
                     fontsize=10)
        fig.tight_layout()
        save_figure(fig, os.path.join(args.out, f"seed004_{fname}.png"))

    fig, ax = plt.subplots(figsize=(9, 5))
    for i in range(len(xy)):
        for j in nb[i][mask[i]]:
            if i < j:
                ax.plot(xy[[i, j], 0], xy[[i, j], 1], color="tab:blue", lw=1.5)
    ax.plot(xy[:, 0], xy[:, 1], "ko", ms=4)
    path = [start]
    _, slot, _ = graph_value_iteration(nb, mask, -np.ones(nb.shape, np.float32), goal, 1.0)
    while path[-1] != goal:
        path.append(int(nb[path[-1], int(slot[path[-1]])]))
    ax.plot(xy[path, 0], xy[path, 1], color="tab:red", lw=3, alpha=0.6, label=f"a shortest path, {len(path) - 1} streets")
    ax.plot(*xy[start], "g^", ms=12, label=f"start {start}")
    for k, g in enumerate(MOVING_GOALS):
        ax.plot(*xy[g], "r*", ms=14)
        ax.annotate(f"goal {k + 1} (node {g})", xy[g], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.05), ncol=2)
    ax.set_title("StreetGraph-Irregular (random_street_graph(seed=4))", fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed004_map.png"))

    # ------------------------------------------------------------------ report
    k = max(1, min(5, short // 4))

    def row(m, r, h, task, n):
        s, ok = steps[m, r, h, task, :, :n], success[m, r, h, task, :, :n]
        return (f"it1 {s[:, 0].mean():6.1f}  last{k} {s[:, n - k:n].mean():6.1f}  total {s.sum(1).mean():7.1f}  "
                f"reached {ok.mean():6.1%}")

    def goal_rows(m, r, h, n):
        parts = []
        for i in range(n // args.period):
            a, b = i * args.period, (i + 1) * args.period
            parts.append(f"{steps[m, r, h, 1, :, a].mean():.1f}/{steps[m, r, h, 1, :, b - 1].mean():.1f}")
        return "  ".join(parts)

    print(f"seed 004 on StreetGraph-Irregular: {seeds} seeds x {episodes} iterations (goal moved every {args.period}); "
          f"Q alpha {args.alpha}, both learners gamma {args.gamma}; at most {args.horizon} streets per iteration; "
          f"{elapsed:.1f} s")
    print(f"fixed goal {goal}: shortest path {shortest[0, 0]} streets; moving goals {MOVING_GOALS}: shortest "
          f"{[int(hops[g][start]) for g in MOVING_GOALS]} streets")
    print(f"streets per iteration (mean over seeds): iteration 1, the last {k} of the test, the total, and the share "
          f"of iterations that reached the goal; moving goal: first/last iteration of each goal")
    for label, (r, h) in (("paper reward +1/-1/0", (0, 0)), ("-1 per street for both (variant)", (1, 0)),
                          (f"paper reward, heading error +-{args.heading_error:g} deg (extra)", (0, 1))):
        print(f"== {label} ==")
        for test, (task, n, shown) in TESTS.items():
            n = min(n, episodes) if not args.quick else (short if n == 20 else episodes)
            print(f"  {test} ({TASKS[task]}, {n} iterations):")
            for name in shown:
                m = names.index(name)
                extra = f"   per goal {goal_rows(m, r, h, n)}" if task == 1 else ""
                print(f"    {name:26s} {row(m, r, h, task, n)}{extra}")
        print(f"  extras (fixed goal, {short} iterations; moving goal, {episodes}):")
        for name in ("Q eps0.1 zero", "Q eps0.1 random", "Q node eps0.1", "VI no learning end", "VI re-init",
                     "VI no learning end g1"):
            m = names.index(name)
            print(f"    {name:26s} fixed {row(m, r, h, 0, short)}")
            print(f"    {'':26s} moving {row(m, r, h, 1, episodes)}   per goal {goal_rows(m, r, h, episodes)}")
        for name in names:
            m = names.index(name)
            if METHODS[name][0] == "Q":
                g = greedy[m, r, h]
                print(f"    greedy policy of {name} after {episodes} fixed-goal iterations: reaches the goal for "
                      f"{np.mean(g < args.horizon):.0%} of seeds, by a shortest path for {np.mean(g == shortest[0, 0]):.0%}")
    for gamma, (iters, arrived) in vi_pm1.items():
        print(f"exact value iteration on the node graph with the paper's +1/-1/0 reward, gamma {gamma:g}: "
              f"{'converged in ' + str(iters) + ' sweeps' if iters < 2000 else 'did not converge in 2000 sweeps'}; "
              f"its greedy policy {'reaches the goal in ' + str(arrived) + ' streets' if arrived else 'never reaches the goal'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
