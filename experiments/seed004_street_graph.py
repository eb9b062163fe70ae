"""Seed 004: Q-learning vs value iteration on a street graph of irregular intersections.

The paper (seed 004) runs a robot on streets whose intersections have a
varying number of streets. Q-learning sees 8 states (quadrant of the goal x
whether the last move brought it nearer) and picks one of 36 headings; value
iteration keeps one value per intersection. Its Tests 1-2 compare learning
curves (steps to the goal per iteration) with the goal fixed, for value
iteration and for Q-learning with a zero or a random Q-matrix; Tests 3-6 move
the goal every 10 iterations over 40, with value iteration keeping its values
(Tests 4-5) or re-initialising them when the goal moves (Test 6).

Here, on ``StreetGraph-Irregular`` (50 nodes, start node 0, goal node 49),
many seeds run side by side:

* Q-learning (``jq.run_batch``; alpha 0.5, gamma 0.9, epsilon-greedy 0.1,
  at most 200 streets per iteration; the paper gives no values: chosen here)
  with Q = 0 or Q uniform in [0, 1] (the paper's Table 2 shows values in
  [0, 1]), on the 8-state heading view, and, for comparison, with Q = 0 on
  the node view (state = intersection, same 36 headings).
* The paper's online value-iteration robot
  (:func:`jaxqnav.envs.street_graph.run_value_iteration_agent`: a Bellman
  backup at each intersection it visits, reward -1 per street, gamma 1, ties
  broken at random; why not +-1 is in its docstring and printed below).

The moving goal is the environment's goal schedule (``next_goals``,
``goal_period``): the environment counts episodes across the trainer's
automatic resets, so one training run carries its Q-table from goal to goal.
Each curve is beside the fewest streets from the start to the current goal
(BFS; value iteration on the node graph with -1 per street gives the same):
the exact optimum of the value-iteration robot's task and a lower bound for
every learner (with seed 004's +-1 reward and gamma 0.9 the node-graph
optimum never reaches the goal, which the script prints).

Outputs (in --out): ``seed004.nc`` (steps and success per method, task, seed
and iteration, plus the shortest paths), ``seed004_fixed.png`` (Tests 1-2),
``seed004_moving.png`` (Tests 3-6) and ``seed004_map.png`` (the graph, the
goals and a shortest path).

Usage: python experiments/seed004_street_graph.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

METHODS = ("Q zero init", "Q random init", "Q node view", "VI keep values", "VI re-init")
TASKS = ("fixed goal", "moving goal")
MOVING_GOALS = (49, 40, 9, 25)  # top right, top left, bottom right, centre


def mean_band(x):
    """Mean over axis 0 and its 95 % confidence band (normal, 1.96 standard errors)."""
    x = np.asarray(x, np.float64)
    mean = x.mean(axis=0)
    half = 1.96 * x.std(axis=0, ddof=1) / np.sqrt(x.shape[0]) if x.shape[0] > 1 else np.zeros_like(mean)
    return mean, mean - half, mean + half


def greedy_steps(env, params, tables, horizon):
    """Streets the greedy policy of each Q-table takes from the start (episode 0's
    goal); ``horizon`` if it does not arrive. Ties go to the lowest heading."""
    import jax
    import jax.numpy as jnp

    def one(q):
        obs, state = env.reset(jax.random.key(0), params)

        def body(c):
            t, obs, state, _ = c
            obs, state, _, term, _, _ = env.step(jax.random.key(0), state, jnp.argmax(q[obs]), params)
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
    parser.add_argument("--alpha", type=float, default=0.5)
    parser.add_argument("--gamma", type=float, default=0.9)
    parser.add_argument("--epsilon", type=float, default=0.1)
    parser.add_argument("--horizon", type=int, default=200, help="streets per iteration at most")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.period, args.horizon = 6, 3, 100
    episodes = args.period * len(MOVING_GOALS)

    import jax
    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.plotting import save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.envs.street_graph import (
        goal_of_episode,
        run_value_iteration_agent,
        street_rewards,
    )
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.planning import graph_bfs_hops, graph_dijkstra, graph_value_iteration
    from jaxqnav.plotting import _pyplot
    from jaxqnav.sweeping import seed_words

    os.makedirs(args.out, exist_ok=True)
    t0 = time.perf_counter()
    env, params = jq.make("StreetGraph-Irregular")
    env_node, params_node = jq.make("StreetGraph-Irregular", view="node")
    start, goal = int(params.start), int(params.goal)
    assert goal == MOVING_GOALS[0]
    next_goals = np.array(MOVING_GOALS[1:], np.int32)
    moving = params.replace(next_goals=jnp.asarray(next_goals), goal_period=jnp.int32(args.period))
    env.validate_params(moving)
    nb, mask, xy = np.asarray(params.neighbours), np.asarray(params.mask), np.asarray(params.xy)

    # Exact optima: the goal of every iteration and the shortest path to it.
    goals = np.array([[goal] * episodes, [int(goal_of_episode(moving, e)) for e in range(episodes)]])
    hops = {g: graph_bfs_hops(nb, mask, g) for g in MOVING_GOALS}
    euclid = {g: graph_dijkstra(xy, nb, mask, g) for g in MOVING_GOALS}
    shortest = np.vectorize(lambda g: hops[g][start])(goals)
    shortest_len = np.vectorize(lambda g: euclid[g][start])(goals)
    vi_steps, _, _ = graph_value_iteration(nb, mask, -np.ones(nb.shape, np.float32), goal, 1.0)
    assert -float(vi_steps[start]) == hops[goal][start]
    # The paper's +-1 reward under value iteration: does its greedy policy arrive?
    _, slot_pm1, _ = graph_value_iteration(nb, mask, street_rewards(params), goal, args.gamma)
    node, pm1_steps = start, None
    for t in range(4 * len(xy)):
        node = int(nb[node, int(slot_pm1[node])])
        if node == goal:
            pm1_steps = t + 1
            break

    # Q-learning: one batch per view, over (task, init, seed).
    seeds = args.seeds
    hp = jq.HParams(alpha=args.alpha, gamma=args.gamma, epsilon=args.epsilon, max_steps=args.horizon)
    q_runs = {}
    for view_env, view_params, inits in ((env, params, ((0.0, 0.0), (0.0, 1.0))), (env_node, params_node,
                                                                                    ((0.0, 0.0),))):
        n = len(TASKS) * len(inits) * seeds
        task_i, init_i, seed_i = (a.ravel() for a in np.meshgrid(np.arange(len(TASKS)), np.arange(len(inits)),
                                                                 np.arange(seeds), indexing="ij"))
        values = {f: np.full(n, np.asarray(getattr(hp, f))) for f in HPARAM_FIELDS}
        values["q_init_low"] = np.array([inits[i][0] for i in init_i], np.float32)
        values["q_init_high"] = np.array([inits[i][1] for i in init_i], np.float32)
        # the fixed-goal task: a period as long as the run (the goal never moves)
        swept = {"next_goals": np.tile(next_goals, (n, 1)),
                 "goal_period": np.where(task_i == 1, args.period, episodes).astype(np.int32)}
        out = jq.run_batch(view_env, view_params, jq.HParams(**values), seed_words(jax.random.key(4), seeds)[seed_i],
                           episodes, swept_params=swept, keep_q=True, workers=0)
        for k in range(n):
            q_runs.setdefault((view_env.spec.view, init_i[k]), {})[task_i[k], seed_i[k]] = (
                out["length"][k], out["success"][k], out["q"][k])

    # Value iteration: vmap over seeds for (fixed), (moving, keep), (moving, re-init).
    vi = jax.jit(jax.vmap(lambda k, p, r: run_value_iteration_agent(k, p, episodes, args.horizon,
                                                                    reinit_on_goal_move=r)[:2],
                          in_axes=(0, None, None)), static_argnums=())
    vi_keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(5), s))(jnp.arange(seeds))
    vi_fixed = vi(vi_keys, params, False)
    vi_moving = {r: vi(vi_keys, moving, r) for r in (False, True)}

    steps = np.zeros((len(METHODS), len(TASKS), seeds, episodes), np.int32)
    success = np.zeros(steps.shape, bool)
    greedy = np.full((len(METHODS), seeds), -1, np.int32)
    for m, key in enumerate((("heading", 0), ("heading", 1), ("node", 0))):
        for (task, s), (length, ok, q) in q_runs[key].items():
            steps[m, task, s], success[m, task, s] = length, ok
        tables = np.stack([q_runs[key][0, s][2] for s in range(seeds)])
        greedy[m] = greedy_steps(env if key[0] == "heading" else env_node, params if key[0] == "heading"
                                 else params_node, tables, args.horizon)
    for m, r in ((3, False), (4, True)):
        steps[m, 0], success[m, 0] = (np.asarray(a) for a in vi_fixed)
        steps[m, 1], success[m, 1] = (np.asarray(a) for a in vi_moving[r])
    elapsed = time.perf_counter() - t0

    ds = xr.Dataset(
        {"steps": (("method", "task", "seed", "iteration"), steps),
         "success": (("method", "task", "seed", "iteration"), success),
         "greedy_steps_fixed": (("method", "seed"), greedy),
         "goal": (("task", "iteration"), goals.astype(np.int32)),
         "shortest_streets": (("task", "iteration"), shortest.astype(np.int32)),
         "shortest_length": (("task", "iteration"), shortest_len.astype(np.float32))},
        coords={"method": list(METHODS), "task": list(TASKS), "seed": np.arange(seeds),
                "iteration": np.arange(1, episodes + 1)},
        attrs={"env": "StreetGraph-Irregular", "start": start, "moving_goals": list(MOVING_GOALS),
               "goal_period": args.period, "horizon": args.horizon,
               "q_hparams": f"alpha={args.alpha}, gamma={args.gamma}, epsilon-greedy {args.epsilon}",
               "q_init": "zero: Q = 0; random: Q ~ U[0, 1]; node view: Q = 0",
               "vi": "online backups at visited intersections, reward -1 per street, gamma 1, V0 = 0",
               "greedy_steps_fixed": "streets of the greedy policy of the final fixed-goal Q-table (VI: -1)",
               "pm1_value_iteration_reaches_goal": int(pm1_steps is not None)},
    )
    save_netcdf(ds, os.path.join(args.out, "seed004.nc"), compress=False)

    plt = _pyplot()
    x = np.arange(1, episodes + 1)
    for task, name, shown in ((0, "fixed", (0, 1, 2, 3)), (1, "moving", (0, 1, 3, 4))):
        fig, ax = plt.subplots(figsize=(8, 4.5))
        for m in shown:
            mean, lo, hi = mean_band(steps[m, task])
            ax.plot(x, mean, label=METHODS[m])
            ax.fill_between(x, lo, hi, alpha=0.2)
        ax.step(x, shortest[task], where="mid", color="k", ls="--", label="shortest path (lower bound)")
        if task == 1:
            for e in range(args.period, episodes, args.period):
                ax.axvline(e + 0.5, color="grey", lw=0.8, ls=":")
        ax.set_yscale("log")
        ax.set_xlabel("iteration (start to goal)")
        ax.set_ylabel(f"streets to the goal (at most {args.horizon})")
        ax.set_title(f"seed 004, StreetGraph-Irregular, {TASKS[task]}: mean of {seeds} seeds, 95 % bands",
                     fontsize=10)
        ax.legend(fontsize=8)
        fig.tight_layout()
        save_figure(fig, os.path.join(args.out, f"seed004_{name}.png"))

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
    ax.plot(xy[path, 0], xy[path, 1], color="tab:red", lw=3, alpha=0.6,
            label=f"a shortest path, {len(path) - 1} streets")
    ax.plot(*xy[start], "g^", ms=12, label=f"start {start}")
    for k, g in enumerate(MOVING_GOALS):
        ax.plot(*xy[g], "r*", ms=14)
        ax.annotate(f"goal {k + 1} (node {g})", xy[g], textcoords="offset points", xytext=(5, 5), fontsize=8)
    ax.set_aspect("equal")
    ax.legend(fontsize=8, loc="upper center", bbox_to_anchor=(0.5, -0.05), ncol=2)
    ax.set_title("StreetGraph-Irregular (random_street_graph(seed=4))", fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed004_map.png"))

    def seg(m, task, lo, hi):
        return steps[m, task, :, lo:hi].mean()

    print(f"seed 004 on StreetGraph-Irregular: {seeds} seeds x {episodes} iterations, goal moved every "
          f"{args.period}; Q: alpha {args.alpha}, gamma {args.gamma}, epsilon {args.epsilon}; horizon "
          f"{args.horizon}; {elapsed:.1f} s")
    print(f"fixed goal {goal}: shortest path {shortest[0, 0]} streets (Euclidean {shortest_len[0, 0]:.2f}); "
          f"value iteration on the node graph: {-float(vi_steps[start]):.0f}")
    k = max(1, min(5, episodes // 4))
    for m in (0, 1, 2, 3):
        g = greedy[m]
        tail = (f"; greedy policy after training: reaches the goal for {np.mean(g < args.horizon):.0%} of seeds, "
                f"shortest for {np.mean(g == shortest[0, 0]):.0%}") if m < 3 else ""
        print(f"  {METHODS[m]:14s} iteration 1: {seg(m, 0, 0, 1):6.1f}  last {k}: {seg(m, 0, episodes - k, episodes):5.1f}"
              f"  (vs {shortest[0, 0]}); reached {success[m, 0].mean():.1%}{tail}")
    print(f"moving goal {MOVING_GOALS}, shortest {[int(hops[g][start]) for g in MOVING_GOALS]} streets; mean "
          f"streets in the first iteration / the last {k if k < args.period else 1} iterations of each goal:")
    kk = k if k < args.period else 1
    for m in (0, 1, 3, 4):
        parts = [f"{seg(m, 1, i * args.period, i * args.period + 1):.1f}/"
                 f"{seg(m, 1, (i + 1) * args.period - kk, (i + 1) * args.period):.1f}" for i in range(len(MOVING_GOALS))]
        print(f"  {METHODS[m]:14s} " + "  ".join(parts) + f"; total {steps[m, 1].sum(axis=1).mean():.0f} streets")
    print("value iteration with the paper's +-1 reward (gamma {:.2f}): greedy policy {}".format(
        args.gamma, f"reaches the goal in {pm1_steps} streets" if pm1_steps else
        "never reaches the goal (a cycle of positive return)"))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
