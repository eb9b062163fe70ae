"""The ``jaxqnav`` command.

``jaxqnav sweep``  trains a grid of hyperparameters x seeds and writes a
labeled results file (netCDF) and a figure. ``jaxqnav heatmap`` computes
success probabilities for every goal cell (random, learned, optimal).
``jaxqnav envs`` lists the registered environments. Every flag is documented in ``--help``; unknown
flags or bad values print one line and exit with status 2.
"""

from __future__ import annotations

import argparse
import math
import os
import sys
import time

__all__ = ["main", "PRESETS"]

# Presets: the values of every grid flag (lists) plus seeds/episodes.
PRESETS = {
    "default": dict(env="TeleportGrid-10x10", alpha=[0.05, 0.1, 0.3, 0.5], gamma=[0.9, 0.95, 0.99],
                    epsilon=[0.05, 0.1, 0.2], max_steps=[100], seeds=100, episodes=1000),
    "smoke": dict(env="TeleportGrid-10x10", alpha=[0.1, 0.5], gamma=[0.95], epsilon=[0.1],
                  max_steps=[50], seeds=4, episodes=20),
    # seed 003's parameter ranges (alpha 0.001-1, gamma 0.01-1, epsilon 0.1-0.9,
    # horizons 100/200/500/1000); about 10 minutes on a 2-core laptop.
    "seed003": dict(env="TeleportGrid-10x10", alpha=[0.001, 0.01, 0.1, 0.5, 1.0],
                    gamma=[0.01, 0.5, 0.9, 0.99, 1.0], epsilon=[0.1, 0.3, 0.5, 0.7, 0.9],
                    max_steps=[100, 200, 500, 1000], seeds=100, episodes=500),
}
GRID_FLAGS = ("alpha", "gamma", "epsilon", "max_steps", "temperature", "exploration")


class _Parser(argparse.ArgumentParser):
    """argparse with one-line errors (exit status 2)."""

    def error(self, message):  # noqa: D401 - argparse API
        sys.stderr.write(f"{self.prog}: error: {message}\n")
        raise SystemExit(2)


def _float_list(text: str) -> list[float]:
    try:
        values = [float(v) for v in text.split(",") if v.strip()]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None
    if not values:
        raise argparse.ArgumentTypeError("expected at least one value")
    return values


def _int_list(text: str) -> list[int]:
    values = _float_list(text)
    if any(v != int(v) for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated integers, got {text!r}")
    return [int(v) for v in values]


def _str_list(text: str) -> list[str]:
    values = [v.strip() for v in text.split(",") if v.strip()]
    if not values:
        raise argparse.ArgumentTypeError("expected at least one value")
    return values


def _positive_int(text: str) -> int:
    try:
        value = int(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer, got {text!r}") from None
    if value < 1:
        raise argparse.ArgumentTypeError(f"must be >= 1, got {value}")
    return value


def _bytes(text: str) -> int:
    units = {"": 1, "K": 2**10, "M": 2**20, "G": 2**30, "T": 2**40}
    raw = text.strip().upper().removesuffix("B").removesuffix("I")
    number, unit = (raw[:-1], raw[-1]) if raw and raw[-1] in units else (raw, "")
    try:
        value = float(number) * units[unit]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected a size such as 512M or 2G, got {text!r}") from None
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite size such as 512M or 2G, got {text!r}")
    if not value >= 1:
        raise argparse.ArgumentTypeError(f"must be at least 1 byte, got {text!r}")
    return int(value)


def _parser() -> _Parser:
    parser = _Parser(prog="jaxqnav", description="Tabular Q-learning navigation agents in JAX batches.")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sw = sub.add_parser("sweep", help="train a grid of hyperparameters x seeds; write results and a figure",
                        description="Train every combination of the grid values x seeds in one batch and "
                                    "write <out>/sweep.nc (xarray/netCDF) and <out>/sweep.png. Flags not given "
                                    "take the preset's values.")
    sw.add_argument("--preset", choices=sorted(PRESETS), default="default",
                    help="starting values for every flag (default: %(default)s, under a minute on 2 cores)")
    sw.add_argument("--env", help="registered environment id (see `jaxqnav envs`)")
    sw.add_argument("--alpha", type=_float_list, help="learning rates, comma-separated, each in (0, 1]")
    sw.add_argument("--gamma", type=_float_list, help="discount factors, each in [0, 1]")
    sw.add_argument("--epsilon", type=_float_list, help="epsilon-greedy exploration probabilities, each in [0, 1]")
    sw.add_argument("--max-steps", dest="max_steps", type=_int_list, help="horizons T (integers >= 1)")
    sw.add_argument("--temperature", type=_float_list, help="Boltzmann temperatures (> 0)")
    sw.add_argument("--exploration", type=_str_list, help="exploration kinds: epsilon_greedy, boltzmann")
    sw.add_argument("--seeds", type=_positive_int, help="seeds per configuration")
    sw.add_argument("--episodes", type=_positive_int, help="episodes per agent")
    sw.add_argument("--root-seed", dest="root_seed", type=int, default=0,
                    help="root key jax.random.key(ROOT_SEED); seed s runs with fold_in(root, s) (default 0)")
    sw.add_argument("--out", default="results",
                    help="output folder (default: %(default)s); a folder holding the same sweep is resumed, "
                         "one holding a different sweep is refused")
    sw.add_argument("--overwrite", action="store_true",
                    help="replace the sweep held in --out (deletes its manifest, chunks/, sweep.nc, sweep.png)")
    sw.add_argument("--memory-budget", dest="memory_budget", type=_bytes,
                    help="working memory per chunk, e.g. 512M or 2G (default: an eighth of the free RAM, "
                         "at most 1G)")
    sw.add_argument("--chunk-agents", dest="chunk_agents", type=_positive_int,
                    help="agents per chunk file (default: from the memory budget)")
    sw.add_argument("--process-index", dest="process_index", type=int,
                    help="run only the chunks i with i %% COUNT == INDEX (default: jax.process_index())")
    sw.add_argument("--process-count", dest="process_count", type=_positive_int,
                    help="number of processes sharing --out (default: jax.process_count())")
    sw.add_argument("--quiet", action="store_true", help="print nothing but errors (no progress bar)")

    hm = sub.add_parser("heatmap", help="success probability for every goal cell: random walkers, learned, optimal",
                        description="For every goal cell and horizon T: the success probability of seed 003's "
                                    "random walker with the obstacles fixed per trial (random_fixed, its Algorithm 2 "
                                    "as written) and re-drawn every step (random), of greedy Q-learning agents "
                                    "trained for that goal (one per seed, tested on the averaged or the last "
                                    "Q-table, at one or several training budgets) and the exact optimum; writes "
                                    "<out>/heatmap.nc and <out>/heatmap.png.")
    hm.add_argument("--env", default="TeleportGrid-10x10", help="registered environment id (default: %(default)s)")
    hm.add_argument("--max-steps", dest="max_steps", type=_int_list, default=[100, 200, 500, 1000],
                    help="horizons T, comma-separated (default: 100,200,500,1000)")
    hm.add_argument("--seeds", type=_positive_int, default=100, help="learned agents per goal and T (default: 100)")
    hm.add_argument("--episodes", type=_int_list, default=None,
                    help="training episodes per agent, or increasing budgets, comma-separated (e.g. 10,20,50,100,500: "
                         "one training run, the table recorded at each; default: 500)")
    hm.add_argument("--table", choices=["mean", "final"], default="mean",
                    help="the learned agents' test table: mean = the average of the per-episode Q-tables (seed 003's "
                         "test phase), final = the last one (default: %(default)s)")
    hm.add_argument("--trials", type=_positive_int, default=1000,
                    help="Monte Carlo episodes per estimate (default: 1000)")
    hm.add_argument("--policies", type=_str_list, default=["random_fixed", "random", "learned", "optimal"],
                    help="any of random_fixed, random, learned, optimal (default: all)")
    hm.add_argument("--alpha", type=float, default=0.1, help="learning rate of the learned agents (default: 0.1)")
    hm.add_argument("--gamma", type=float, default=0.95, help="discount factor (default: 0.95)")
    hm.add_argument("--epsilon", type=float, default=0.1, help="epsilon-greedy exploration (default: 0.1)")
    hm.add_argument("--root-seed", dest="root_seed", type=int, default=0, help="root key seed (default 0)")
    hm.add_argument("--quick", action="store_true",
                    help="toy sizes: 2 seeds, 50 episodes (unless --episodes is given), 50 trials, T 20,50")
    hm.add_argument("--out", default="results", help="output folder (default: %(default)s)")
    hm.add_argument("--quiet", action="store_true", help="print nothing but errors")

    sub.add_parser("envs", help="list the registered environments")
    return parser


def _sweep(args) -> int:
    import jax

    import jaxqnav as jq

    preset = PRESETS[args.preset]
    env_id = args.env or preset["env"]
    grid = {}
    for name in GRID_FLAGS:
        values = getattr(args, name) if getattr(args, name) is not None else preset.get(name)
        if values is not None:
            grid[name] = values
    seeds = args.seeds or preset["seeds"]
    episodes = args.episodes or preset["episodes"]
    try:
        env, params = jq.make(env_id)
        # Validate the whole grid before anything is compiled or written.
        from .sweeping import sweep_configs

        sweep_configs(grid, None, params, env)
        if args.process_index is not None and args.process_index < 0:
            raise ValueError(f"--process-index: must be >= 0, got {args.process_index}")
        if (args.process_index is None) != (args.process_count is None):
            raise ValueError("--process-index and --process-count: give both or neither")
        if not -2**63 <= args.root_seed < 2**64:
            raise ValueError(f"--root-seed: must fit in 64 bits, got {args.root_seed}")
        count = args.process_count if args.process_count is not None else jax.process_count()
        index = args.process_index if args.process_index is not None else jax.process_index()
        if index >= count:
            raise ValueError(f"--process-index: must be < --process-count = {count}, got {index}")
        try:
            os.makedirs(args.out, exist_ok=True)
        except OSError as err:
            raise ValueError(f"--out: cannot create {args.out!r}: {err.strerror or err}") from None
        if not os.access(args.out, os.W_OK | os.X_OK):
            raise ValueError(f"--out: {args.out!r} is not writable")
    except (ValueError, OSError) as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err}\n")
        return 2

    n_configs = 1
    for v in grid.values():
        n_configs *= len(v)
    if not args.quiet:
        share = f", process {index} of {count}" if count > 1 else ""
        print(f"jaxqnav sweep: {env_id}, {n_configs} configurations x {seeds} seeds x {episodes} episodes "
              f"on {len(jax.local_devices())} {jax.default_backend()} device(s){share}")
    t0 = time.perf_counter()
    try:
        ds = jq.sweep(env, params, grid=grid, num_seeds=seeds, num_episodes=episodes,
                      key=jax.random.key(args.root_seed), out=args.out, overwrite=args.overwrite,
                      memory_budget=args.memory_budget, chunk_agents=args.chunk_agents,
                      progress=False if args.quiet else None, process_index=index, process_count=count)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err}\n")
        return 2
    except OSError as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err.strerror if err.filename is None and err.strerror else err}\n")
        return 1
    elapsed = time.perf_counter() - t0
    if ds is None:
        if not args.quiet:
            print(f"finished this process's chunks in {elapsed:.1f} s; other chunks are still missing: "
                  f"when every process is done, jaxqnav.load({args.out!r}) merges them")
        return 0
    steps = int(ds["length"].sum(dtype="int64"))
    ds.attrs["command"] = " ".join(["jaxqnav"] + sys.argv[1:]) if sys.argv else "jaxqnav sweep"

    nc_path = os.path.join(args.out, "sweep.nc")
    png_path = os.path.join(args.out, "sweep.png")
    from .plotting import save_figure
    from .results import save_netcdf

    try:
        save_netcdf(ds, nc_path)
        save_figure(_figure(ds, grid), png_path, bbox_inches="tight")
    except OSError as err:
        sys.stderr.write(f"jaxqnav sweep: error: could not write {args.out}: {err.strerror or err} "
                         "(the chunk files are complete: jaxqnav.load(out) reads them)\n")
        return 1

    if not args.quiet:
        print(f"trained {ds['length'].size // episodes} agents, {steps:,} agent-steps in {elapsed:.1f} s "
              f"({steps / elapsed / 1e6:.1f} M agent-steps/s, compile and any resumed chunks included)")
        _summary(ds, grid, env, params)
        print(f"wrote {nc_path} and {png_path} (chunks in {os.path.join(args.out, 'chunks')})")
    return 0


def _summary(ds, grid, env=None, params=None) -> None:
    """Print the best configurations by final training success, each with its
    test phase and, where the cell model applies, two exact references: the
    limit of epsilon-greedy Q-learning (epsilon-greedy on Q*) and the bound
    over every epsilon-greedy policy."""
    from .hparams import HParams
    from .summary import final_window

    final = final_window(ds[["success", "length"]]).mean("seed")
    success, length = final["success"], final["length"]
    flat_s = success.stack(config=list(grid)).to_series()
    flat_l = length.stack(config=list(grid)).to_series()
    tests = {k: ds[k].mean("seed").stack(config=list(grid)).to_series()
             for k in ("greedy_success_mean", "greedy_success") if k in ds}
    # rank by success, then by shorter episodes
    order = sorted(flat_s.index, key=lambda c: (-flat_s[c], flat_l[c]))[:5]
    n = ds.sizes["episode"]
    print(f"best configurations (training success and length: mean over seeds and the last {max(1, n // 10)} "
          "episodes, while exploring):")
    for cfg in order:
        values = cfg if isinstance(cfg, tuple) else (cfg,)
        label = ", ".join(f"{k}={v}" for k, v in zip(grid, values))
        line = f"  {label}: training success {flat_s[cfg]:.3f}, episode length {flat_l[cfg]:.1f}"
        if tests:
            line += (f"; greedy test success {tests['greedy_success_mean'][cfg]:.3f} (averaged table), "
                     f"{tests['greedy_success'][cfg]:.3f} (last table)")
        print(line)
        if env is not None:
            refs = _references_of(env, params, {k: (v.item() if hasattr(v, "item") else v)
                                                for k, v in zip(grid, values)}, HParams())
            if refs is not None:
                (limit_s, limit_l), bound = refs
                print(f"      exact: epsilon-greedy on Q* (the limit of epsilon-greedy Q-learning) {limit_s:.3f}, "
                      f"{limit_l:.1f} steps; best epsilon-greedy (bound) {bound:.3f}")


def _references_of(env, params, config: dict, base):
    """``((success, length) of epsilon-greedy on Q*, best epsilon-greedy
    success)`` for one configuration, or None (no cell model, Boltzmann
    exploration or an epsilon schedule)."""
    from .hparams import HParams
    from .planning import best_epsilon_greedy_success, epsilon_greedy_on_q_star, has_exact_model

    hp = base.replace(**{k: v for k, v in config.items() if k in HParams.__dataclass_fields__})
    if not has_exact_model(env, params) or hp.exploration != 0 or hp.epsilon_schedule != 0:
        return None
    p = params.replace(**{k: v for k, v in config.items() if k in ("reward_goal", "reward_collision", "reward_step",
                                                                     "reward_diagonal_step")})
    limit = epsilon_greedy_on_q_star(env, p, float(hp.gamma), float(hp.epsilon), int(hp.max_steps))
    return limit, best_epsilon_greedy_success(env, p, float(hp.epsilon), int(hp.max_steps))


def _references(ds, by, select):
    import jaxqnav as jq
    from .hparams import HParams

    env, params = jq.make(ds.attrs["env"]) if ds.attrs.get("env") in jq.registered() else (None, None)
    out = {"success": {}, "length": {}, "bound": {}}
    if env is None:
        return {"success": None, "length": None, "bound": None}
    for v in ds[by].values:
        config = dict(select)
        config[by] = v
        config = {k: (x.item() if hasattr(x, "item") else x) for k, x in config.items()}
        refs = _references_of(env, params, config, HParams())
        if refs is not None:
            (out["success"][config[by]], out["length"][config[by]]), out["bound"][config[by]] = refs
    return out


def _figure(ds, grid, references=True):
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .plotting import learning_curves

    from .summary import final_window

    best = final_window(ds["success"]).mean("seed")
    flat = int(np.argmax(best.values))
    best_idx = {d: best[d].values[i] for d, i in zip(best.dims, np.unravel_index(flat, best.shape))}
    by = max(grid, key=lambda k: len(grid[k]))
    select = {d: v for d, v in best_idx.items() if d != by}
    refs = _references(ds, by, select) if references else {"success": None, "length": None, "bound": None}
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    label = "epsilon-greedy on Q* (limit of Q-learning)"
    learning_curves(ds, "success", by=by, select=select, ax=axes[0], reference=refs["success"],
                    reference_label=label, bound=refs["bound"])
    learning_curves(ds, "length", by=by, select=select, ax=axes[1], reference=refs["length"],
                    reference_label=label)
    fig.suptitle(f"{ds.attrs.get('env', '')}: {ds.sizes['seed']} seeds per configuration", fontsize=10)
    fig.tight_layout()
    return fig


def _envs() -> int:
    import jaxqnav as jq

    for env_id, doc in jq.registered().items():
        print(f"{env_id:22s} {doc}")
    return 0


import numpy as np  # noqa: E402  (used by _figure; kept out of the argument parsing path)


def _heatmap(args) -> int:
    import jax

    import jaxqnav as jq
    from .heatmap import POLICIES, _budgets

    if args.quick:
        args.seeds, args.trials, args.max_steps = 2, 50, [20, 50]
        args.episodes = args.episodes or [50]
    args.episodes = args.episodes or [500]
    episodes = args.episodes[0] if len(args.episodes) == 1 else args.episodes
    try:
        env, params = jq.make(args.env)
        hp = jq.HParams(alpha=args.alpha, gamma=args.gamma, epsilon=args.epsilon)
        from .hparams import validate_hparams

        validate_hparams(hp)
        for p in args.policies:
            if p not in POLICIES:
                raise ValueError(f"--policies: unknown policy {p!r}; valid: {list(POLICIES)}")
        try:
            _budgets(episodes)
        except ValueError as err:
            raise ValueError(f"--episodes: {str(err).split(': ', 1)[1]}") from None
        os.makedirs(args.out, exist_ok=True)
    except (ValueError, OSError) as err:
        sys.stderr.write(f"jaxqnav heatmap: error: {err}\n")
        return 2
    t0 = time.perf_counter()
    ds = jq.success_heatmap(env, params, hp, jax.random.key(args.root_seed), max_steps=args.max_steps,
                            num_seeds=args.seeds, num_episodes=episodes, num_trials=args.trials,
                            policies=args.policies, table=args.table)
    elapsed = time.perf_counter() - t0
    ds.attrs["command"] = " ".join(["jaxqnav"] + (sys.argv[1:] if sys.argv else ["heatmap"]))
    ds.attrs["wall_seconds"] = round(elapsed, 3)
    nc_path = os.path.join(args.out, "heatmap.nc")
    png_path = os.path.join(args.out, "heatmap.png")
    from .plotting import save_figure, success_heatmaps
    from .results import save_netcdf

    save_netcdf(ds, nc_path, compress=False)
    save_figure(success_heatmaps(ds), png_path, bbox_inches="tight")
    if not args.quiet:
        first = ds["success"].isel(policy=0, max_steps=0)
        n_goals = int(np.isfinite(first.isel(num_episodes=0) if "num_episodes" in first.dims else first).sum())
        print(f"jaxqnav heatmap: {args.env}, {n_goals} goal cells x {len(args.max_steps)} horizons; "
              f"{args.seeds} seeds x {episodes} episodes (test table: {args.table}), {args.trials} trials; "
              f"{elapsed:.1f} s")
        budgets = list(ds["num_episodes"].values) if "num_episodes" in ds.dims else [None]
        for e in budgets:
            sub = ds if e is None else ds.sel(num_episodes=e)
            if e is not None:
                print(f"  after {e} training episodes:")
            for t in sub["max_steps"].values:
                parts = []
                for p in sub["policy"].values:
                    parts.append(f"{p} {float(sub['success'].sel(policy=p, max_steps=t).mean()):.3f}")
                line = f"  T={t}: mean success " + ", ".join(parts)
                if {"learned", "optimal"} <= set(sub["policy"].values) and ds.attrs.get("exact"):
                    gap = (sub["success"].sel(policy="optimal", max_steps=t)
                           - sub["success"].sel(policy="learned", max_steps=t))
                    ok = float((gap.values[np.isfinite(gap.values)] <= 0.05).mean())
                    line += f"; learned within 0.05 of optimal on {100 * ok:.0f}% of cells"
                print(line)
        print(f"wrote {nc_path} and {png_path}")
    return 0


def main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ._devices import use_cpu_cores

    # One JAX CPU device per core unless the user chose a count
    # (JAX_NUM_CPU_DEVICES or XLA_FLAGS); a no-op once JAX has started.
    use_cpu_cores()
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "heatmap":
        return _heatmap(args)
    return _envs()


if __name__ == "__main__":
    raise SystemExit(main())
