"""Seed 001: LIDAR obstacle avoidance: exploration strategies, alpha and gamma,
the final and the extended training, as the paper ran them and as jaxqnav's
variant.

The paper (seed 001) trains a Q-table over 144 LIDAR states and 3 (v, w)
actions for 200 epochs of at most 300 steps. It compares epsilon-greedy
(whose epsilon shrinks over training: "in the early stages ... many actions
at random ... over time ... greedy") with softmax (temperature 25 decaying by
0.95 per epoch) at alpha 0.3, gamma 0.9, then studies alpha and gamma (three
values each), settles on alpha 0.5, gamma 0.9 (Table II), and finally trains
longer, with more epochs and more steps per epoch (Fig. 6). Here, on
``PointRobot-Lidar``, with 100 seeds per configuration:

* **paper protocol**: r2 with eq. (6)'s printed sign (``r2_sign=-1``: +0.2
  when the weighted obstacle distance shrinks);
* **variant** (jaxqnav's default): ``r2_sign=+1`` (+0.2 when it grows: the
  paper's text wants r2 to keep the agent away from obstacles);

and for each:

* the strategies softmax, epsilon-greedy with epsilon decaying (1 x 0.95 per
  epoch, floor 0.01: chosen here [001.2], the rate of the softmax temperature) and
  epsilon-greedy with constant epsilon 0.1 (chosen here [001.2]), at alpha 0.3 (the
  paper's comparison) and at alpha 0.5 (Table II);
* softmax at alpha 0.1 / 0.3 / 0.5 (gamma 0.9) and gamma 0.5 / 0.7 / 0.9
  (alpha 0.5): the paper's studies (its three values are not all given:
  chosen here [001.6]);
* Table II's final training and its extension (Fig. 6: 1000 epochs of at
  most 1000 steps, chosen here [001.6]);
* per configuration over the last 20 epochs: steps per epoch, accumulated
  reward per epoch, the share of epochs without a collision; and what the
  learned (greedy) policy does in a 300-step episode: steps survived, reward,
  share of forward actions, distance travelled;
* why softmax survives by circling: the values of the free state (nothing
  within 1 m, state (2, 2, 3, 3)) in the final tables, the one-step Q-learning
  target of its forward action measured from the poses the greedy policy
  visits (how far one update would move the value), and the discounted
  return (gamma 0.9) of the greedy policy beside the same policy driving
  forward in the free state.

Outputs (in --out): ``seed001.nc``, ``seed001_exploration.png`` (steps and
reward per epoch, both protocols, both alphas), ``seed001_alpha_gamma.png``,
``seed001_final.png`` (Table II and the extended training),
``seed001_qtable.png``.

Usage: python experiments/seed001_lidar_exploration.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import functools
import os
import time

import numpy as np

PROTOCOLS = {"paper": -1.0, "variant": 1.0}  # r2_sign
STRATEGIES = ("softmax", "epsilon decaying", "epsilon 0.1")
FREE_STATE = 143  # x1 = x2 = 2, x3 = x4 = 3: nothing within 1 m in [-75, 75] degrees
WINDOW = 20  # last epochs summarised


def greedy_behaviour(env, params, q, horizon, gamma, forward_in_free_state=False):
    """What greedy policies do in one episode from the start (no learning).

    Args:
      env, params: ``PointRobot-Lidar`` and its params.
      q: float32 ``[B, S, A]`` Q-tables.
      horizon: steps (static).
      gamma: discount of the ``discounted`` return.
      forward_in_free_state: drive forward whenever the state is
        ``FREE_STATE`` instead of the table's greedy action.

    Returns:
      dict of ``[B]`` numpy arrays: ``steps`` (survived), ``reward``,
      ``discounted``, ``forward_share`` (of the actions taken), ``distance``
      (travelled), ``collided``; and ``free_target``: the mean over the poses
      visited in the free state of ``r + gamma * max_a Q(s', a)`` after a
      forward step (``r`` alone when it collides), NaN if never there.
    """
    import jax.numpy as jnp

    out = _behaviour_fn(env, horizon)(params, jnp.asarray(q), jnp.float32(gamma), jnp.bool_(forward_in_free_state))
    return {k: np.asarray(v) for k, v in out.items()}


@functools.lru_cache(maxsize=None)
def _behaviour_fn(env, horizon):
    import jax
    import jax.numpy as jnp

    forward = env.action_names.index("forward")

    def one(params, q, gamma, forward_in_free_state):
        obs, state = env.reset(None, params)

        def body(carry, t):
            obs, state, done = carry
            action = jnp.where(forward_in_free_state & (obs == FREE_STATE), forward, jnp.argmax(q[obs]))
            new_obs, new_state, reward, terminated, _, info = env.step(None, state, action, params)
            # the one-step target of (free state, forward) from this pose
            f_obs, _, f_reward, f_term, _, _ = env.step(None, state, jnp.int32(forward), params)
            target = f_reward + jnp.where(f_term, 0.0, gamma * jnp.max(q[f_obs]))
            live = ~done
            moved = jnp.hypot(new_state.x - state.x, new_state.y - state.y)
            out = (live, jnp.where(live, reward, 0.0), live & (action == forward), jnp.where(live, moved, 0.0),
                   live & info.collision, live & (obs == FREE_STATE), target)
            obs, state = jax.tree.map(lambda a, b: jnp.where(live, a, b), (new_obs, new_state), (obs, state))
            return (obs, state, done | terminated), out

        _, (live, reward, fwd, moved, collided, free, target) = jax.lax.scan(
            body, (obs, state, jnp.bool_(False)), jnp.arange(horizon))
        steps = jnp.sum(live)
        n_free = jnp.sum(free)
        return dict(steps=steps, reward=jnp.sum(reward), discounted=jnp.sum(reward * gamma ** jnp.arange(horizon)),
                    forward_share=jnp.sum(fwd) / jnp.maximum(steps, 1), distance=jnp.sum(moved),
                    collided=jnp.any(collided),
                    free_target=jnp.where(n_free > 0, jnp.sum(jnp.where(free, target, 0.0)) / n_free, jnp.nan))

    return jax.jit(jax.vmap(one, in_axes=(None, 0, None, None)))


def run_cells(env, params, presets, cells, num_seeds, num_episodes, key=None):
    """Train every cell ``(strategy, alpha, gamma, r2_sign)`` x ``num_seeds``
    seeds as one batch (one compile); seed ``s`` of every cell runs with
    ``jq.seed_key(key, s)``, as in ``jq.sweep``, so a cell equals the same
    ``jq.train`` alone.

    Returns:
      ``{cell: {"length", "return", "collisions", "success": [seeds, E],
      "q", "q_mean": [seeds, S, A]}}``.
    """
    import jax

    import jaxqnav as jq
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.sweeping import seed_words

    key = jax.random.key(0) if key is None else key
    hps = [presets[strat].replace(alpha=a, gamma=g) for strat, a, g, _ in cells]
    stacked = jq.HParams(**{f: np.repeat([np.asarray(getattr(h, f)) for h in hps], num_seeds) for f in HPARAM_FIELDS})
    words = np.tile(seed_words(key, num_seeds), (len(cells), 1))
    signs = np.repeat(np.array([c[3] for c in cells], np.float32), num_seeds)
    out = jq.run_batch(env, params, stacked, words, num_episodes, swept_params={"r2_sign": signs}, keep_q=True)
    return {c: {m: v[i * num_seeds:(i + 1) * num_seeds] for m, v in out.items()} for i, c in enumerate(cells)}


def summary(ds, window=WINDOW):
    """Means over seeds of the last ``window`` epochs (per remaining dims)."""
    last = ds.isel(episode=slice(-window, None))
    return {"steps": last["length"].mean(("seed", "episode")), "reward": last["return"].mean(("seed", "episode")),
            "clean": (last["collisions"] == 0).mean(("seed", "episode"))}


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed001", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=100)
    parser.add_argument("--epochs", type=int, default=200)
    parser.add_argument("--final-epochs", type=int, default=1000, help="extended training (Fig. 6): epochs")
    parser.add_argument("--final-steps", type=int, default=1000, help="extended training: steps per epoch")
    parser.add_argument("--collision-distance", type=float, default=None,
                        help="metres a move's segment must keep from a circle or a wall (default: the registered "
                             "0.05, chosen here [001.7]; 0 counts only eq. (8)'s LIDAR test and contact)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    toy = {}
    if args.quick:  # toy sizes (4 circles: the program compiles faster)
        args.seeds, args.epochs, args.final_epochs, args.final_steps = 4, 12, 12, 40
        toy = {"n_obstacles": 4}
    window = min(WINDOW, args.epochs)

    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.learning.schedules import exponential_schedule
    from jaxqnav.plotting import _pyplot, learning_curves, q_table, save_figure
    from jaxqnav.results import save_netcdf

    os.makedirs(args.out, exist_ok=True)
    env, params = jq.make("PointRobot-Lidar", **toy)
    if args.collision_distance is not None:
        if args.collision_distance < 0:
            parser.error(f"--collision-distance: {args.collision_distance} is negative (allowed: >= 0 m)")
        params = params.replace(collision_distance=args.collision_distance)
    presets = {"softmax": jq.HParams.preset("seed001_softmax"),
               "epsilon decaying": jq.HParams.preset("seed001_egreedy_decaying"),
               "epsilon 0.1": jq.HParams.preset("seed001_egreedy")}
    horizon = int(presets["softmax"].max_steps)
    signs = list(PROTOCOLS.values())
    # every configuration of the 200-epoch studies, trained as one batch (one compile)
    cells = {}
    for sign in signs:
        for strat in STRATEGIES:
            for a in (0.3, 0.5):
                cells[strat, a, 0.9, sign] = None
        for a in (0.1, 0.3, 0.5):
            cells["softmax", a, 0.9, sign] = None
        for g in (0.5, 0.7, 0.9):
            cells["softmax", 0.5, g, sign] = None
    presets["final"] = presets["softmax"].replace(max_steps=args.final_steps)
    final_cells = [("final", 0.5, 0.9, sign) for sign in signs]
    t0 = time.perf_counter()
    if args.final_epochs == args.epochs:  # one batch, one compile (--quick)
        runs = run_cells(env, params, presets, list(cells) + final_cells, args.seeds, args.epochs)
        final = runs
    else:
        runs = run_cells(env, params, presets, list(cells), args.seeds, args.epochs)
        final = run_cells(env, params, presets, final_cells, args.seeds, args.final_epochs)
    elapsed = time.perf_counter() - t0

    def dataset(dims, keys, cell_of):
        """The cells ``cell_of(k)`` for the coordinate tuples ``keys`` (C-order
        over ``dims``) as a Dataset with dims ``(*dims, seed, episode)``."""
        coords = {d: list(dict.fromkeys(k[i] for k in keys)) for i, d in enumerate(dims)}
        shape = tuple(len(v) for v in coords.values())
        parts = [runs[cell_of(*k)] for k in keys]
        data = {m: (dims + (("seed", "state", "action") if m == "q" else ("seed", "episode")),
                    np.stack([p[m] for p in parts]).reshape(shape + parts[0][m].shape))
                for m in ("length", "return", "collisions", "q")}
        return xr.Dataset(data, coords={**coords, "seed": np.arange(args.seeds), "episode": np.arange(args.epochs)})

    strategies = dataset(("strategy", "alpha", "r2_sign"),
                         [(st, a, sg) for st in STRATEGIES for a in (0.3, 0.5) for sg in signs],
                         lambda st, a, sg: (st, a, 0.9, sg))
    alpha = dataset(("alpha", "r2_sign"), [(a, sg) for a in (0.1, 0.3, 0.5) for sg in signs],
                    lambda a, sg: ("softmax", a, 0.9, sg))
    gamma = dataset(("gamma", "r2_sign"), [(g, sg) for g in (0.5, 0.7, 0.9) for sg in signs],
                    lambda g, sg: ("softmax", 0.5, g, sg))
    final = xr.Dataset({m: (("r2_sign", "seed", "episode"), np.stack([final["final", 0.5, 0.9, sg][m]
                                                                        for sg in signs]))
                        for m in ("length", "return", "collisions")},
                       coords={"r2_sign": signs, "seed": np.arange(args.seeds),
                               "episode": np.arange(args.final_epochs)})
    for ds in (strategies, alpha, gamma, final):
        ds.coords["protocol"] = ("r2_sign", list(PROTOCOLS))

    # what the learned policies do, and the free state's values
    behaviour, free_values, forward_free = {}, {}, {}
    for proto, sign in PROTOCOLS.items():
        p = params.replace(r2_sign=jnp.float32(sign))
        for strat in STRATEGIES:
            for a in (0.3, 0.5):
                q = strategies["q"].sel(strategy=strat, alpha=a, r2_sign=sign).values
                behaviour[proto, strat, a] = greedy_behaviour(env, p, q, horizon, 0.9)
                free_values[proto, strat, a] = q[:, FREE_STATE].mean(axis=0)
        q = strategies["q"].sel(strategy="softmax", alpha=0.5, r2_sign=sign).values
        forward_free[proto] = greedy_behaviour(env, p, q, horizon, 0.9, forward_in_free_state=True)

    plt = _pyplot()
    fig, axes = plt.subplots(2, 4, figsize=(22, 8.5))
    for row, (proto, sign) in enumerate(PROTOCOLS.items()):
        for col, a in enumerate((0.3, 0.5)):
            sub = strategies.sel(r2_sign=sign, alpha=a)
            learning_curves(sub, "length", by="strategy", smoothing=10, ax=axes[row, 2 * col],
                            title=f"{proto} (r2_sign {sign:+.0f}), alpha {a}: steps per epoch (mean of 10)")
            learning_curves(sub, "return", by="strategy", smoothing=10, ax=axes[row, 2 * col + 1],
                            title=f"{proto}, alpha {a}: accumulated reward per epoch (mean of 10)")
    fig.suptitle(f"seed 001 on PointRobot-Lidar: {args.seeds} seeds per curve, <= {horizon} steps per epoch, "
                 "95% bands", fontsize=10)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed001_exploration.png"))

    fig, axes = plt.subplots(2, 4, figsize=(22, 8.5))
    for row, (proto, sign) in enumerate(PROTOCOLS.items()):
        for col, (ds, dim) in enumerate(((alpha, "alpha"), (gamma, "gamma"))):
            sub = ds.sel(r2_sign=sign)
            learning_curves(sub, "length", by=dim, smoothing=10, ax=axes[row, 2 * col],
                            title=f"{proto}: steps per epoch, softmax, {dim} study")
            learning_curves(sub, "return", by=dim, smoothing=10, ax=axes[row, 2 * col + 1],
                            title=f"{proto}: reward per epoch, softmax, {dim} study")
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed001_alpha_gamma.png"))

    fig, axes = plt.subplots(1, 3, figsize=(17, 4.3))
    learning_curves(final, "length", by="r2_sign", smoothing=10, ax=axes[0],
                    title=f"extended training (Fig. 6): steps per epoch (<= {args.final_steps})\nsoftmax, "
                          "alpha 0.5, gamma 0.9; r2_sign -1 = paper, +1 = variant")
    learning_curves(final, "return", by="r2_sign", smoothing=10, ax=axes[1],
                    title="extended training: accumulated reward per epoch")
    epochs = np.arange(args.final_epochs)
    axes[2].plot(epochs, np.asarray(exponential_schedule(25.0, 0.95, 0.0)(epochs)),
                 label="softmax temperature 25 x 0.95^epoch")
    axes[2].plot(epochs, np.asarray(exponential_schedule(1.0, 0.95, 0.01)(epochs)),
                 label="decaying epsilon max(0.01, 0.95^epoch)")
    axes[2].axhline(0.1, color="tab:green", label="constant epsilon 0.1")
    axes[2].set_yscale("log")
    axes[2].set_xlabel("epoch")
    axes[2].set_title("exploration parameters per epoch (Fig. 6, left)", fontsize=9)
    axes[2].legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed001_final.png"))

    q = strategies["q"].sel(strategy="softmax", alpha=0.5, r2_sign=1.0, seed=0).values
    fig = q_table(q, env.action_names, title="final Q-table, softmax, alpha 0.5, variant, seed 0 "
                  "(144 LIDAR states, 100 reachable)", state_label="state (x1, x2, x3, x4)")
    save_figure(fig, os.path.join(args.out, "seed001_qtable.png"), bbox_inches="tight")

    out = xr.Dataset({
        "strategy_length": strategies["length"], "strategy_return": strategies["return"],
        "alpha_length": alpha["length"].rename(seed="seed_a"), "alpha_return": alpha["return"].rename(seed="seed_a"),
        "gamma_length": gamma["length"].rename(seed="seed_g"), "gamma_return": gamma["return"].rename(seed="seed_g"),
        "final_length": final["length"].rename(seed="seed_f", episode="epoch_f"),
        "final_return": final["return"].rename(seed="seed_f", episode="epoch_f"),
    })
    out.attrs.update({"env": "PointRobot-Lidar", "protocols": "paper: r2_sign -1 (eq. (6) as printed); "
                      "variant: r2_sign +1", "hparams": "seed001_softmax, seed001_egreedy_decaying, "
                      "seed001_egreedy presets", "final_steps": args.final_steps})
    save_netcdf(out, os.path.join(args.out, "seed001.nc"), compress=False)

    def cell(s, **sel):
        return tuple(float(s[k].sel(sel)) for k in ("steps", "reward", "clean"))

    print(f"seed 001: {args.seeds} seeds x {args.epochs} epochs (<= {horizon} steps) per configuration, 30 "
          f"configurations, and {args.final_epochs} epochs of <= {args.final_steps} steps x 2; {elapsed:.1f} s")
    print(f"  last {window} epochs: steps / reward per epoch / epochs without a collision; then the greedy policy "
          "of the final table over one episode: steps, reward, forward share, distance travelled (m)")
    print(f"  {'':34} {'paper protocol (r2_sign -1)':>55}   {'variant (r2_sign +1)':>55}")
    s_str = summary(strategies, window)
    for a in (0.3, 0.5):
        for strat in STRATEGIES:
            parts = []
            for proto, sign in PROTOCOLS.items():
                steps, reward, clean = cell(s_str, strategy=strat, alpha=a, r2_sign=sign)
                b = behaviour[proto, strat, a]
                parts.append(f"{steps:6.1f} / {reward:7.1f} / {100 * clean:3.0f}% | greedy {b['steps'].mean():5.1f} "
                             f"{b['reward'].mean():7.1f} {100 * b['forward_share'].mean():3.0f}% "
                             f"{b['distance'].mean():5.1f}")
            print(f"  {strat + ', alpha ' + str(a):34} " + "   ".join(parts))
    for ds, dim in ((alpha, "alpha"), (gamma, "gamma")):
        s = summary(ds, window)
        for v in ds[dim].values:
            parts = ["{:6.1f} / {:7.1f} / {:3.0f}%".format(*np.multiply(cell(s, **{dim: v, "r2_sign": sign}),
                                                                         (1, 1, 100)))
                     for sign in signs]
            print(f"  {'softmax, ' + dim + ' ' + str(v):34} {parts[0]:>55}   {parts[1]:>55}")
    s = summary(final, min(WINDOW, args.final_epochs))
    parts = ["{:6.1f} / {:7.1f} / {:3.0f}%".format(*np.multiply(cell(s, r2_sign=sign), (1, 1, 100))) for sign in signs]
    print(f"  {'extended (' + str(args.final_epochs) + ' x <= ' + str(args.final_steps) + ')':34} "
          f"{parts[0]:>55}   {parts[1]:>55}")
    print("  why softmax circles (alpha 0.5): Q of the free state (2, 2, 3, 3) forward / left / right, mean over seeds;"
          " one-step target of (free, forward) from the visited poses; discounted return (gamma 0.9) of the greedy "
          "policy vs the same policy driving forward in the free state (steps survived, reward)")
    for proto in PROTOCOLS:
        v = free_values[proto, "softmax", 0.5]
        b, f = behaviour[proto, "softmax", 0.5], forward_free[proto]
        print(f"  {proto:>8}: Q(free) = {v[0]:.2f} / {v[1]:.2f} / {v[2]:.2f}; target of (free, forward) "
              f"{np.nanmean(b['free_target']):.2f}; discounted {b['discounted'].mean():.2f} (greedy, "
              f"{b['steps'].mean():.0f} steps, reward {b['reward'].mean():.1f}) vs {f['discounted'].mean():.2f} "
              f"(forward in the free state, {f['steps'].mean():.0f} steps, reward {f['reward'].mean():.1f}, "
              f"{100 * f['collided'].mean():.0f}% collide)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
