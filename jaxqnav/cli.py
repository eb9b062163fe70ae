"""The ``jaxqnav`` command.

``jaxqnav sweep``  trains a grid of hyperparameters x seeds and writes a
labeled results file (netCDF) and a figure; ``--set NAME=V1,V2`` sweeps any
HParams field or scalar env param, ``--config sweep.toml`` reads the same
settings from a file, ``--map FILE`` uses your own text map. Re-running it
on a finished folder reports the stored result without computing or drawing
anything again. ``jaxqnav heatmap`` computes success probabilities for every
goal cell (random, learned, optimal). ``jaxqnav plot DIR`` draws a saved
sweep (learning curves, sensitivity curves, parameter heatmaps);
``jaxqnav summarize DIR`` prints the mean and IQM with 95 % intervals per
configuration. ``jaxqnav envs [--verbose]`` lists the environments (with
their spec and params fields, defaults and ranges). Every flag is
documented in ``--help``; unknown flags or bad values print one line and
exit with status 2, with nothing written.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import sys
import time

__all__ = ["main", "PRESETS", "CONFIG_KEYS"]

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
# Keys of a --config TOML file: the sweep flags (dashes as underscores), a
# [set] table of NAME = [values] (as --set) and a [spec] table of NAME = value (as --spec).
CONFIG_KEYS = ("preset", "env", "map", "motion", "connectivity", "n_obstacles", "seeds", "episodes", "root_seed",
               "out", "memory_budget", "chunk_agents", "keep_q") + GRID_FLAGS + ("set", "spec")
# the exact references' cache (jaxqnav.references)
from .references import (CACHE_FILE as OPTIMA_FILE, CACHE_VERSION as OPTIMA_VERSION,  # noqa: E402
                         ReferenceCache, figure_references)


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
    from . import __version__

    parser.add_argument("--version", action="version", version=f"jaxqnav {__version__}")
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)

    sw = sub.add_parser("sweep", help="train a grid of hyperparameters x seeds; write results and a figure",
                        description="Train every combination of the grid values x seeds in one batch and "
                                    "write <out>/sweep.nc (xarray/netCDF) and <out>/sweep.png. Flags not given "
                                    "take the preset's values.")
    sw.add_argument("--preset", choices=sorted(PRESETS),
                    help="starting values for every flag (default: default, under a minute on 2 cores)")
    sw.add_argument("--config", metavar="FILE",
                    help="a TOML file with any of these settings (keys: " + ", ".join(CONFIG_KEYS[:-1]) +
                         "; and a [set] table of NAME = [values]); flags given here override it; stored in "
                         "the manifest")
    sw.add_argument("--env", help="registered environment id (see `jaxqnav envs`), or MODULE:ID / MODULE:FACTORY: "
                                  "import MODULE (from the working folder too), then an id it registered or a "
                                  "function of it returning (env, params)")
    _map_flags(sw)
    sw.add_argument("--set", dest="set", action="append", default=None, metavar="NAME=V1,V2",
                    help="sweep any HParams field (alpha, gamma, epsilon, temperature, max_steps, exploration, rule, "
                         "lam, traces, trace_cut, q_init_low, q_init_high, epsilon_schedule, epsilon_end, "
                         "epsilon_decay, epsilon_decay_episodes, and the temperature_* ones) or scalar env param "
                         "(reward_goal, reward_step, reward_collision, move_probability, ...; see `jaxqnav envs "
                         "--verbose`) over comma-separated values; repeat for several names")
    sw.add_argument("--alpha", type=_float_list, help="learning rates, comma-separated, each in (0, 1]")
    sw.add_argument("--gamma", type=_float_list, help="discount factors, each in [0, 1]")
    sw.add_argument("--epsilon", type=_float_list, help="epsilon-greedy exploration probabilities, each in [0, 1]")
    sw.add_argument("--max-steps", dest="max_steps", type=_int_list, help="horizons T (integers >= 1)")
    sw.add_argument("--temperature", type=_float_list, help="Boltzmann temperatures (> 0)")
    sw.add_argument("--exploration", type=_str_list, help="exploration kinds: epsilon_greedy, boltzmann")
    sw.add_argument("--seeds", type=_positive_int, help="seeds per configuration")
    sw.add_argument("--episodes", type=_positive_int, help="episodes per agent")
    sw.add_argument("--root-seed", dest="root_seed", type=int,
                    help="root key jax.random.key(ROOT_SEED); seed s runs with fold_in(root, s) (default 0)")
    sw.add_argument("--out",
                    help="output folder (default: results); a folder holding the same sweep is resumed (or, when "
                         "finished, reported without computing anything), one holding a different sweep is refused")
    sw.add_argument("--redraw", action="store_true",
                    help="on a finished sweep, draw sweep.png again (otherwise nothing on disk is redone)")
    sw.add_argument("--overwrite", action="store_true",
                    help="replace the sweep held in --out (deletes its manifest, chunks/, sweep.nc, sweep.png)")
    sw.add_argument("--backend", choices=("auto", "jax", "native"), default="auto",
                    help="trainer: the native CPU kernel where it supports the sweep ('auto', the default), "
                         "the JAX path ('jax'), or the kernel or an error naming what it lacks ('native'); "
                         "the results are the same bits")
    sw.add_argument("--memory-budget", dest="memory_budget", type=_bytes,
                    help="working memory per chunk, e.g. 512M or 2G (default: an eighth of the free RAM, "
                         "at most 1G)")
    sw.add_argument("--chunk-agents", dest="chunk_agents", type=_positive_int,
                    help="agents per chunk file (default: from the memory budget)")
    sw.add_argument("--process-index", dest="process_index", type=int,
                    help="run only the chunks i with i %% COUNT == INDEX (default: jax.process_index())")
    sw.add_argument("--process-count", dest="process_count", type=_positive_int,
                    help="number of processes sharing --out (default: jax.process_count())")
    sw.add_argument("--keep-q", dest="keep_q", action="store_true", default=None,
                    help="also store every agent's final and averaged Q-table (q, q_mean) in the results, for "
                         "`jaxqnav export` and jq.greedy_policy (memory: 8 bytes per state and action per agent)")
    sw.add_argument("--log", metavar="KIND",
                    help="also report each finished chunk and the learning curves to an experiment tracker: jsonl, "
                         "csv, tensorboard or wandb (offline unless WANDB_MODE says otherwise; each of the last two "
                         "needs its package), written under OUT/logs/KIND")
    sw.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors (no progress bar)")

    hm = sub.add_parser("heatmap", help="success probability for every goal cell: random walkers, learned, optimal",
                        description="For every goal cell and horizon T: the success probability of seed 003's "
                                    "random walker with the obstacles fixed per trial (random_fixed, its Algorithm 2 "
                                    "as written) and re-drawn every step (random), of greedy Q-learning agents "
                                    "trained for that goal (one per seed, tested on the averaged or the last "
                                    "Q-table, at one or several training budgets) and the exact optimum; writes "
                                    "<out>/heatmap.nc and <out>/heatmap.png.")
    hm.add_argument("--env", default="TeleportGrid-10x10", help="registered environment id (default: %(default)s)")
    _map_flags(hm)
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
    hm.add_argument("--backend", choices=("auto", "jax", "native"), default="auto",
                    help="trainer of the learned agents (see sweep --backend)")
    hm.add_argument("--quick", action="store_true",
                    help="toy sizes: 2 seeds, 50 episodes (unless --episodes is given), 50 trials, T 20,50")
    hm.add_argument("--out", default="results", help="output folder (default: %(default)s)")
    hm.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")

    pl = sub.add_parser("plot", help="draw a saved sweep: learning curves, sensitivity curves, parameter heatmaps",
                        description="Read a sweep (DIR/sweep.nc, a sweep folder's chunks, or a netCDF file) and "
                                    "write PNGs: learning_curves.png (success and episode length per episode, "
                                    "mean and 95% band over seeds), sensitivity.png (final metric against each "
                                    "swept value) and, when two numeric values are swept, param_heatmaps.png. "
                                    "Exact optima are drawn where the sweep's folder has them (optima.json).")
    pl.add_argument("dir", metavar="DIR", nargs="+",
                    help="a sweep folder (jaxqnav sweep --out DIR) or a results file; several folders of one sweep "
                         "(e.g. one per process) are merged as jq.load merges them")
    pl.add_argument("--select", metavar="NAME=VALUE,...",
                    help="draw only these cells, e.g. alpha=0.1 (the named dims are fixed; default: every cell)")
    pl.add_argument("--metric", default="success", help="metric of the sensitivity and heatmap panels "
                                                          "(success, return, length, collisions; default success)")
    pl.add_argument("--window", type=_window,
                    help="final episodes each run's score averages: an integer, or a fraction in (0, 1] "
                         "(default: the last tenth)")
    pl.add_argument("--out", help="folder for the PNGs (default: DIR, or the file's folder)")
    pl.add_argument("-q", "--quiet", action="store_true", help="print nothing but errors")

    sm = sub.add_parser("summarize", help="mean and IQM with 95%% intervals per configuration of a saved sweep",
                        description="Per configuration of a saved sweep: the mean and the interquartile mean "
                                    "(IQM) over seeds of each run's final-window score, each with a 95% "
                                    "stratified-bootstrap interval (jaxqnav.summarize), best first (the "
                                    "highest success or return, the shortest length, the fewest collisions).")
    sm.add_argument("dir", metavar="DIR", nargs="+",
                    help="a sweep folder (jaxqnav sweep --out DIR) or a results file; several folders of one sweep "
                         "are merged")
    sm.add_argument("--metric", default="success",
                    help="success, return, length or collisions (the last episodes of training), or "
                         "greedy_success / greedy_success_mean (the test phase on the last / averaged table) "
                         "(default: success)")
    sm.add_argument("--select", metavar="NAME=VALUE,...", help="only these cells, e.g. alpha=0.1")
    sm.add_argument("--window", type=_window,
                    help="final episodes each run's score averages: an integer, or a fraction in (0, 1] "
                         "(default: the last tenth)")
    sm.add_argument("--format", dest="fmt", choices=("table", "csv", "markdown"), default="table",
                    help="output format (default: table)")

    ex = sub.add_parser("export", help="write the Q-tables and greedy policies of a saved --keep-q sweep",
                        description="Write the final and averaged Q-tables (q, q_mean) and their greedy policies "
                                    "(policy_final / policy_mean: the first greedy action per state; "
                                    "policy_probabilities_*: uniform over tied actions, as the test phase breaks "
                                    "ties) of the selected cells of a sweep run with --keep-q, with the dims, "
                                    "coordinates, action names and the env's spec and params.")
    ex.add_argument("dir", metavar="DIR", nargs="+",
                    help="a sweep folder (jaxqnav sweep --keep-q --out DIR) or a results file; several folders of "
                         "one sweep are merged")
    ex.add_argument("--select", metavar="NAME=VALUE,...",
                    help="cells to export, e.g. alpha=0.1,epsilon=0.1 (default: every cell)")
    ex.add_argument("--format", dest="fmt", choices=("npz", "json"), default="npz",
                    help="file format (default: npz)")
    ex.add_argument("--out", metavar="FILE", help="file to write (default: DIR/policies.npz or .json)")

    ev = sub.add_parser("envs", help="list the registered environments",
                        description="List the registered environment ids; with --verbose, every spec field "
                                    "(static) and params field (traced, sweepable when scalar) with its "
                                    "default and allowed range, and the HParams fields.")
    ev.add_argument("--verbose", "-v", action="store_true",
                    help="show spec and params fields with defaults and ranges, and the HParams fields")
    return parser


def _map_flags(p) -> None:
    p.add_argument("--map", metavar="FILE",
                   help="your own world: a text map ('#' wall, '.' free, 'S' start, 'G' goal, 'o' a wandering "
                        "obstacle's start), used instead of --env")
    p.add_argument("--motion", choices=("static", "teleport", "wander"),
                   help="obstacle motion (with --map: default static, or wander when the map has 'o' cells; "
                        "with --env: overrides the env's)")
    p.add_argument("--connectivity", type=int, choices=(4, 8),
                   help="4 or 8 moves (with --map: default 4; with --env: overrides the env's)")
    p.add_argument("--n-obstacles", dest="n_obstacles", type=int,
                   help="moving obstacles K (with --map: needed for teleport, and for wander without 'o' cells)")
    p.add_argument("--spec", dest="spec", action="append", default=None, metavar="NAME=VALUE",
                   help="set a static spec field of the world, e.g. observation=cell+neighbours or "
                        "obstacle_sampling=marginal (see `jaxqnav envs --verbose`); repeat for several; changing "
                        "one recompiles, so it is one setting, not a sweep axis")


def _window(text: str):
    try:
        value = float(text)
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected an integer or a fraction, got {text!r}") from None
    if value == int(value) and "." not in text:
        if value < 1:
            raise argparse.ArgumentTypeError(f"must be >= 1 episode, got {text}")
        return int(value)
    if not 0.0 < value <= 1.0:
        raise argparse.ArgumentTypeError(f"a fraction must be in (0, 1], got {text}")
    return value


def _read_config(path: str) -> dict:
    """The settings of a ``--config`` TOML file (standard library ``tomllib``).

    Raises:
      ValueError: one line: unreadable file, a TOML syntax error (with its
        line and column), an unknown key (listing the valid ones) or a value
        of the wrong type.
    """
    import tomllib

    try:
        with open(path, "rb") as f:
            config = tomllib.load(f)
    except OSError as err:
        raise ValueError(f"--config: cannot read {path!r}: {err.strerror or err}") from None
    except tomllib.TOMLDecodeError as err:
        raise ValueError(f"--config {path}: TOML syntax error: {err}") from None
    unknown = sorted(set(config) - set(CONFIG_KEYS))
    if unknown:
        raise ValueError(f"--config {path}: unknown key(s) {unknown}; valid keys: {list(CONFIG_KEYS)}")
    checks = {"preset": str, "env": str, "map": str, "motion": str, "out": str, "connectivity": int,
              "n_obstacles": int, "seeds": int, "episodes": int, "root_seed": int, "chunk_agents": int,
              "keep_q": bool}
    for key, kind in checks.items():
        if key in config and (not isinstance(config[key], kind) or (kind is not bool and isinstance(config[key], bool))):
            raise ValueError(f"--config {path}: {key}: expected "
                             f"{ {str: 'a string', int: 'an integer', bool: 'true or false'}[kind]}, "
                             f"got {config[key]!r}")
    if "map" in config and not os.path.isabs(config["map"]):
        beside = os.path.join(os.path.dirname(os.path.abspath(path)), config["map"])
        if os.path.isfile(beside):  # a map file named relative to the config file
            config["map"] = beside
    if "preset" in config and config["preset"] not in PRESETS:
        raise ValueError(f"--config {path}: preset: unknown {config['preset']!r}; valid: {sorted(PRESETS)}")
    for key in ("seeds", "episodes", "chunk_agents"):
        if key in config and config[key] < 1:
            raise ValueError(f"--config {path}: {key}: must be >= 1, got {config[key]}")
    if "memory_budget" in config:
        try:
            config["memory_budget"] = _bytes(str(config["memory_budget"]))
        except argparse.ArgumentTypeError as err:
            raise ValueError(f"--config {path}: memory_budget: {err}") from None
    table = config.get("set", {})
    if not isinstance(table, dict):
        raise ValueError(f"--config {path}: set: expected a table of NAME = [values], got {table!r}")
    for key in GRID_FLAGS:
        if key in config:
            table = dict(table)
            if key in config.get("set", {}):
                raise ValueError(f"--config {path}: {key} is given both as a key and in [set]")
            table[key] = config.pop(key)
    from .hparams import CODE_FIELDS

    swept = {}
    for name, values in table.items():
        values = values if isinstance(values, list) else [values]
        if not values or any(isinstance(v, (bool, dict, list)) or not isinstance(v, (int, float, str))
                             for v in values):
            raise ValueError(f"--config {path}: {name}: expected a value or a list of numbers or names, "
                             f"got {table[name]!r}")
        # a value has the type of its field: names for the kinds, numbers for everything else
        if name in CODE_FIELDS and not all(isinstance(v, str) for v in values):
            raise ValueError(f"--config {path}: {name}: expected names (strings), got {table[name]!r}")
        if name not in CODE_FIELDS and any(isinstance(v, str) for v in values):
            raise ValueError(f"--config {path}: {name}: expected numbers, got {table[name]!r} (write them "
                             "without quotes)")
        swept[name] = values
    config["set"] = swept
    spec = config.get("spec", {})
    if not isinstance(spec, dict) or any(isinstance(v, (dict, list)) for v in spec.values()):
        raise ValueError(f"--config {path}: spec: expected a table of NAME = value, got {spec!r}")
    config["spec"] = dict(spec)
    return config


def _set_values(text: str):
    """``NAME=V1,V2`` -> ``(name, [raw strings])``."""
    name, sep, raw = text.partition("=")
    name = name.strip()
    if not sep or not name:
        raise ValueError(f"--set: expected NAME=V1,V2,..., got {text!r}")
    values = [v.strip() for v in raw.split(",") if v.strip()]
    if not values:
        raise ValueError(f"--set {name}: expected at least one value after '='")
    return name, values


def _typed(name: str, values, params) -> list:
    """Values of grid key ``name`` as the type the field takes (names for
    kinds, ints for integer fields, floats otherwise)."""
    import numpy as np

    from .hparams import CODE_FIELDS, HPARAM_FIELDS, _INT_FIELDS

    if name in CODE_FIELDS:
        return [str(v) for v in values]
    integer = name in _INT_FIELDS or (name not in HPARAM_FIELDS and params is not None
                                      and np.issubdtype(np.asarray(getattr(params, name)).dtype, np.integer))
    out = []
    for v in values:
        if isinstance(v, bool):
            raise ValueError(f"{name}: expected numbers, got {v!r}")
        try:
            f = float(v)
        except (TypeError, ValueError):
            raise ValueError(f"{name}: expected comma-separated numbers, got {v!r}") from None
        if integer:
            if f != int(f):
                raise ValueError(f"{name}: expected integers, got {v!r}")
            out.append(int(f))
        else:
            out.append(f)
    return out


def _resolve(args) -> dict:
    """Every sweep setting from (in order of precedence) the flags, the
    ``--config`` file, the preset and the defaults. Raises ValueError."""
    config = _read_config(args.config) if args.config else {}
    preset_name = args.preset or config.get("preset", "default")
    preset = PRESETS[preset_name]

    def pick(name, default=None):
        value = getattr(args, name, None)
        if value is not None:
            return value
        return config.get(name, default)

    settings = {
        "preset": preset_name,
        "map": pick("map"), "motion": pick("motion"), "connectivity": pick("connectivity"),
        "n_obstacles": pick("n_obstacles"),
        "seeds": pick("seeds", preset["seeds"]), "episodes": pick("episodes", preset["episodes"]),
        "root_seed": pick("root_seed", 0), "out": pick("out", "results"),
        "memory_budget": pick("memory_budget"), "chunk_agents": pick("chunk_agents"),
        "keep_q": bool(pick("keep_q", False)),
        "spec": {**config.get("spec", {}), **_spec_values(args.spec)},
        "config": config,
    }
    # the world: --env or --map on the command line win over the file's env or map
    if args.env is not None and args.map is not None:
        raise ValueError("--env and --map: give one of them (--map builds your own world)")
    if args.env is not None or args.map is not None:
        settings["env"], settings["map"] = args.env, args.map
    else:
        if "env" in config and "map" in config:
            raise ValueError(f"--config {args.config}: env and map: give one of them")
        settings["map"] = config.get("map")
        settings["env"] = None if settings["map"] is not None else config.get("env", preset["env"])
    # grid: preset < config ([set] and grid keys) < flags (--alpha ... and --set)
    raw = {k: list(v) for k, v in preset.items() if k in GRID_FLAGS}
    raw.update(config.get("set", {}))
    for name in GRID_FLAGS:
        if getattr(args, name) is not None:
            raw[name] = getattr(args, name)
    given = {}
    for text in args.set or []:
        name, values = _set_values(text)
        if name in given:
            raise ValueError(f"--set {name}: given twice; list every value once: --set {name}=V1,V2")
        if name in GRID_FLAGS and getattr(args, name) is not None:
            raise ValueError(f"--set {name}: also given as --{name.replace('_', '-')}; use one")
        given[name] = values
    raw.update(given)
    settings["raw_grid"] = raw
    return settings


def _warn_blind(env, settings, command: str) -> None:
    """On your own map: warn when obstacles move but the observation cannot show them."""
    spec = getattr(env, "spec", None)
    if settings.get("map") is None or getattr(spec, "motion", "static") == "static":
        return
    if getattr(spec, "observation", None) == "cell":
        sys.stderr.write(f"jaxqnav {command}: warning: the obstacles move ({spec.motion}) but observation='cell' "
                         "shows an agent only its own cell, so no policy can see them coming; "
                         "--spec observation=cell+neighbours shows it its four neighbours\n")


def _spec_values(items) -> dict:
    """``--spec NAME=VALUE`` flags -> ``{name: text}`` (typed by :func:`_typed_spec`)."""
    from .selection import parse_assignments

    return parse_assignments(items or [], "--spec")


def _typed_spec(spec_class, values: dict) -> dict:
    """``values`` typed as the fields of ``spec_class`` (the type of each field's default).

    Raises:
      ValueError: an unknown field (listing them) or a value that is not of the field's type.
    """
    import dataclasses

    fields = {f.name: f for f in dataclasses.fields(spec_class)}
    out = {}
    for name, value in values.items():
        if name not in fields:
            raise ValueError(f"--spec {name}: not a spec field of {spec_class.__name__}; valid: {sorted(fields)}")
        default = fields[name].default
        kind = type(default) if default is not dataclasses.MISSING else str
        try:
            if kind is bool:
                if isinstance(value, bool):
                    out[name] = value
                elif str(value).lower() in ("true", "1", "yes"):
                    out[name] = True
                elif str(value).lower() in ("false", "0", "no"):
                    out[name] = False
                else:
                    raise ValueError
            elif kind in (int, float):
                if isinstance(value, bool) or (isinstance(value, str) and not value.strip()):
                    raise ValueError
                number = float(value)
                if kind is int and number != int(number):
                    raise ValueError
                out[name] = float(number) if kind is float else int(number)
            else:
                if not isinstance(value, str):
                    raise ValueError
                out[name] = value
        except (TypeError, ValueError):
            raise ValueError(f"--spec {name}: expected {'true or false' if kind is bool else kind.__name__ + ' value'},"
                             f" got {value!r}") from None
    return out


def _make_env(settings):
    """``(env, params, label)`` for the sweep/heatmap settings."""
    import jaxqnav as jq

    spec_overrides = {k: settings[k] for k in ("motion", "connectivity", "n_obstacles") if settings.get(k) is not None}
    if settings.get("spec"):
        from .envs import registry
        from .envs.grid import GridSpec

        if settings.get("map") is not None or ":" in str(settings.get("env")):
            spec_class = GridSpec if settings.get("map") is not None else None
        else:
            entry = registry._REGISTRY.get(registry.resolve(settings["env"]))
            spec_class = GridSpec if entry is None else entry[0].spec_class
        typed = _typed_spec(spec_class, settings["spec"]) if spec_class is not None else dict(settings["spec"])
        clash = sorted(set(typed) & set(spec_overrides))
        if clash:
            raise ValueError(f"--spec {clash[0]}: also given as --{clash[0].replace('_', '-')}; use one")
        spec_overrides.update(typed)
    if settings.get("map") is not None:
        env, params = jq.make("Grid", map=settings["map"], **spec_overrides)
        return env, params, f"Grid from {settings['map']}"
    if ":" in str(settings["env"]):
        env, params = _env_from_module(settings["env"], spec_overrides)
        return env, params, settings["env"]
    env, params = jq.make(settings["env"], **spec_overrides)
    return env, params, settings["env"]


def _env_from_module(text: str, overrides: dict):
    """``--env MODULE:NAME``: import MODULE (from the working folder too, as ``python -m``
    does), then NAME is an id it registered (``jaxqnav.envs.register``) or a function
    returning ``(env, params)`` (called with the spec overrides given on the command line)."""
    import importlib

    import jaxqnav as jq
    from .envs import registry
    from .envs.contract import Environment

    module_name, _, name = str(text).partition(":")
    if not module_name or not name:
        raise ValueError(f"--env: {text!r}: expected MODULE:ID or MODULE:FACTORY")
    if os.getcwd() not in sys.path:
        sys.path.insert(0, os.getcwd())
    try:
        module = importlib.import_module(module_name)
    except ImportError as err:
        raise ValueError(f"--env: cannot import module {module_name!r} ({type(err).__name__}: {err})") from None
    if name in registry.registered() or name in registry.aliases():
        return jq.make(name, **overrides)
    factory = getattr(module, name, None)
    if not callable(factory):
        raise ValueError(f"--env: {name!r} is neither an id registered by {module_name!r} nor a function in it "
                         f"(registered ids: {sorted(registry.registered())})")
    try:
        made = factory(**overrides)
    except TypeError as err:
        raise ValueError(f"--env: {text}({', '.join(f'{k}={v!r}' for k, v in overrides.items())}) failed: "
                         f"{err}") from None
    if not (isinstance(made, tuple) and len(made) == 2 and isinstance(made[0], Environment)):
        raise ValueError(f"--env: {text} returned {type(made).__name__}, not (env, params) with a jaxqnav "
                         "environment")
    made[0].validate_params(made[1])
    return made


def _grid_of(raw: dict, env, params) -> dict:
    """The typed grid, every name checked (HParams fields or scalar env params)."""
    import dataclasses

    from .hparams import HPARAM_FIELDS
    from .sweeping import sweepable_params

    env_fields = sweepable_params(params)
    grid = {}
    for name, values in raw.items():
        spec = getattr(env, "spec", None)
        if name not in HPARAM_FIELDS and name not in env_fields and dataclasses.is_dataclass(spec) and \
                name in {f.name for f in dataclasses.fields(spec)}:
            raise ValueError(f"--set {name}: a static spec field of the world (one value per sweep): use "
                             f"--spec {name}=VALUE (or a [spec] table in --config)")
        if name not in HPARAM_FIELDS and name not in env_fields:
            raise ValueError(f"--set {name}: unknown name; valid: HParams fields {list(HPARAM_FIELDS)} and "
                             f"scalar env params of {getattr(env, 'name', 'the env')} {list(env_fields)}")
        grid[name] = _typed(name, values, params)
    return grid


def _sweep(args) -> int:
    try:
        settings = _resolve(args)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err}\n")
        return 2

    import jax

    import jaxqnav as jq
    from . import results as results_lib
    from .sweeping import sweep_configs, sweep_manifest

    seeds, episodes, out = settings["seeds"], settings["episodes"], settings["out"]
    metadata = {"command": " ".join(["jaxqnav"] + (sys.argv[1:] if sys.argv else ["sweep"]))}
    if args.config:
        metadata["config_file"] = os.path.abspath(args.config)
        with open(args.config, encoding="utf-8") as f:
            metadata["config"] = f.read()  # the file as given
    try:
        env, params, env_label = _make_env(settings)
        env_id = getattr(env, "name", env_label)
        if not args.quiet:
            _warn_blind(env, settings, "sweep")
        grid = _grid_of(settings["raw_grid"], env, params)
        # Validate the whole grid before anything is compiled or written.
        sweep_configs(grid, None, params, env)
        if args.process_index is not None and args.process_index < 0:
            raise ValueError(f"--process-index: must be >= 0, got {args.process_index}")
        if (args.process_index is None) != (args.process_count is None):
            raise ValueError("--process-index and --process-count: give both or neither")
        root_seed = settings["root_seed"]
        if not -2**63 <= root_seed < 2**64:
            raise ValueError(f"--root-seed: must fit in 64 bits, got {root_seed}")
        count = args.process_count if args.process_count is not None else jax.process_count()
        index = args.process_index if args.process_index is not None else jax.process_index()
        if index >= count:
            raise ValueError(f"--process-index: must be < --process-count = {count}, got {index}")
        if args.log is not None:
            import importlib.util

            from .tracking import EXTRAS, KINDS

            if args.log not in KINDS:
                raise ValueError(f"--log: unknown logger {args.log!r}; valid: {', '.join(KINDS)}")
            extra = EXTRAS[args.log]
            if extra is not None and importlib.util.find_spec(extra) is None:
                raise ValueError(f"--log {args.log}: the {extra} package is missing; pip install "
                                 f"'jaxqnav[{extra}]' (or pip install {extra})")
        key = jax.random.key(root_seed)
        wanted = sweep_manifest(env, params, grid, seeds, episodes, key=key, keep_q=settings["keep_q"])
        finished = None if args.overwrite else results_lib.finished_result(out, wanted)
        created = not os.path.exists(out)
        if finished is None:
            try:
                os.makedirs(out, exist_ok=True)
            except OSError as err:
                raise ValueError(f"--out: cannot create {out!r}: {err.strerror or err}") from None
            if not os.access(out, os.W_OK | os.X_OK):
                raise ValueError(f"--out: {out!r} is not writable")
    except (ValueError, OSError) as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err}\n")
        return 2

    n_configs = 1
    for v in grid.values():
        n_configs *= len(v)
    nc_path = os.path.join(out, "sweep.nc")
    png_path = os.path.join(out, "sweep.png")
    optima = ReferenceCache(env, params, os.path.join(out, OPTIMA_FILE), results_lib.stored_digest(out))
    if finished is not None:
        return _report_finished(args, finished, grid, optima, png_path, env_id, n_configs, seeds, episodes)

    before = None if args.overwrite else _chunk_status(out)
    if not args.quiet:
        share = f", process {index} of {count}" if count > 1 else ""
        print(f"jaxqnav sweep: {env_label}, {n_configs} configurations x {seeds} seeds x {episodes} episodes "
              f"on {len(jax.local_devices())} {jax.default_backend()} device(s){share}")
        if before is not None and before[0]:
            print(f"resuming: {before[0]} of {before[1]} chunks are already in {out}")
        print("compiling the training program (the progress bar moves once the first block is trained) ...",
              flush=True)
    t0 = time.perf_counter()
    logger = None
    if args.log is not None:
        from .tracking import make_logger

        logger = make_logger(args.log, os.path.join(out, "logs", args.log))
    try:
        ds = jq.sweep(env, params, grid=grid, num_seeds=seeds, num_episodes=episodes,
                      key=key, out=out, overwrite=args.overwrite,
                      memory_budget=settings["memory_budget"], chunk_agents=settings["chunk_agents"],
                      progress=False if args.quiet else None, process_index=index, process_count=count,
                      metadata={k: v for k, v in metadata.items() if k != "command"},
                      backend=args.backend, keep_q=settings["keep_q"], logger=logger)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err}\n")
        if created and os.path.isdir(out) and not os.listdir(out):
            os.rmdir(out)  # refused before anything was written: leave no empty folder behind
        return 2
    except OSError as err:
        sys.stderr.write(f"jaxqnav sweep: error: {err.strerror if err.filename is None and err.strerror else err}\n")
        return 1
    except KeyboardInterrupt:
        status = _chunk_status(out)
        kept = f"{status[0]} of {status[1]} chunks kept in {out}" if status else "no chunk was finished"
        sys.stderr.write(f"\njaxqnav sweep: interrupted: {kept}; run the same command again to resume\n")
        return 130
    finally:
        if logger is not None:
            logger.close()
    elapsed = time.perf_counter() - t0
    if ds is None:
        if not args.quiet:
            print(f"finished this process's chunks in {elapsed:.1f} s; other chunks are still missing: "
                  f"when every process is done, jaxqnav.load({out!r}) merges them")
        return 0
    steps = int(ds["length"].sum(dtype="int64"))
    ds.attrs["command"] = metadata["command"]
    # marks sweep.nc as the finished result of the manifest beside it (see results.finished_result)
    ds.attrs["config_digest"] = results_lib.stored_digest(out) or ""
    optima = ReferenceCache(env, params, os.path.join(out, OPTIMA_FILE), ds.attrs["config_digest"])

    from .plotting import save_figure
    from .results import save_netcdf

    try:
        save_netcdf(ds, nc_path, command=ds.attrs["command"])
        save_figure(_figure(ds, grid, optima=optima), png_path, bbox_inches="tight")
    except OSError as err:
        sys.stderr.write(f"jaxqnav sweep: error: could not write {out}: {err.strerror or err} "
                         "(the chunk files are complete: jaxqnav.load(out) reads them)\n")
        return 1

    if not args.quiet:
        print(f"trained {ds['length'].size // episodes} agents, {steps:,} agent-steps in {elapsed:.1f} s "
              f"({steps / elapsed / 1e6:.1f} M agent-steps/s, compile and any resumed chunks included)")
        if before is not None and before[0]:
            print(f"resumed: {before[0]} of {before[1]} chunks came from the earlier run")
    lines = _summary(ds, grid, optima=optima, echo=False)  # also fills the optima cache for a re-run
    optima.set_report(lines)
    if not args.quiet:
        print("\n".join(lines))
        print(f"wrote {nc_path} and {png_path} (chunks in {os.path.join(out, 'chunks')})")
    optima.save()
    return 0


def _selected(ds, text, command: str):
    """``ds`` at the cells of ``--select`` (or ``ds`` when none is given), or None after a
    one-line error."""
    if not text:
        return ds
    from .selection import parse_selection, select

    try:
        return select(ds, parse_selection(text))
    except ValueError as err:
        sys.stderr.write(f"jaxqnav {command}: error: {err}\n")
        return None


def _chunk_status(out: str):
    """``(done, total)`` chunks of the sweep folder ``out``, or None where it holds no sweep."""
    from . import results as results_lib

    try:
        store = results_lib.SweepStore(out, results_lib._read_manifest(os.path.join(out, results_lib.MANIFEST)))
        total = store.num_chunks
        return total - len(store.missing()), total
    except (OSError, ValueError, KeyError, TypeError):
        return None


def _report_finished(args, nc_path, grid, optima, png_path, env_id, n_configs, seeds, episodes) -> int:
    """A finished sweep found on disk: report it; redo nothing unless asked."""
    redraw = args.redraw or not os.path.isfile(png_path)
    ds = None
    if redraw or optima.report is None:
        import xarray as xr

        ds = xr.load_dataset(nc_path, engine="netcdf4")
    if redraw:
        from .plotting import save_figure

        try:
            save_figure(_figure(ds, grid, optima=optima), png_path, bbox_inches="tight")
        except OSError as err:
            sys.stderr.write(f"jaxqnav sweep: error: could not write {png_path}: {err.strerror or err}\n")
            return 1
    if not args.quiet:
        print(f"jaxqnav sweep: {os.path.dirname(nc_path) or '.'} already holds this finished sweep ({env_id}, "
              f"{n_configs} configurations x {seeds} seeds x {episodes} episodes): nothing recomputed"
              + (", figure redrawn" if redraw else "") + " (--overwrite runs it again, --redraw redraws the figure)")
    if optima.report is None:  # a folder finished by an older jaxqnav: summarise once, then keep it
        optima.set_report(_summary(ds, grid, optima=optima, echo=False))
    if not args.quiet:
        print("\n".join(optima.report))
        print(f"results: {nc_path} and {png_path}")
    optima.save()
    return 0


def _summary(ds, grid, env=None, params=None, optima=None, echo=True) -> list[str]:
    """Print (with ``echo``) and return the best configurations by final
    training success, each with its test phase (``greedy_success_mean``,
    ``greedy_success``) and, where the cell model applies, its two exact
    references: epsilon-greedy on Q* (the limit of epsilon-greedy
    Q-learning) and the best epsilon-greedy success (a bound; with track
    memory, where it is none, a note in its place)."""
    from .planning import NO_BOUND_WITH_TRACK_MEMORY
    from .summary import final_window

    if optima is None and env is not None:
        optima = ReferenceCache(env, params)
    final = final_window(ds[["success", "length"]]).mean("seed")
    success, length = final["success"], final["length"]
    flat_s = success.stack(config=list(grid)).to_series()
    flat_l = length.stack(config=list(grid)).to_series()
    tests = {k: ds[k].mean("seed").stack(config=list(grid)).to_series()
             for k in ("greedy_success_mean", "greedy_success") if k in ds}
    # rank by success, then by shorter episodes
    order = sorted(flat_s.index, key=lambda c: (-flat_s[c], flat_l[c]))[:5]
    n = ds.sizes["episode"]
    lines = [f"best configurations (training success and length: mean over seeds and the last {max(1, n // 10)} "
             "episodes, while exploring):"]
    for cfg in order:
        values = cfg if isinstance(cfg, tuple) else (cfg,)
        label = ", ".join(f"{k}={v}" for k, v in zip(grid, values))
        line = f"  {label}: training success {flat_s[cfg]:.3f}, episode length {flat_l[cfg]:.1f}"
        if tests:
            line += (f"; greedy test success {tests['greedy_success_mean'][cfg]:.3f} (averaged table), "
                     f"{tests['greedy_success'][cfg]:.3f} (last table)")
        lines.append(line)
        refs = None if optima is None else optima({k: (v.item() if hasattr(v, "item") else v)
                                                   for k, v in zip(grid, values)})
        if refs is not None:
            (limit_s, limit_l), bound = refs
            if bound is None:  # track memory: the learner is not epsilon-greedy over the cell
                lines.append(f"      exact: epsilon-greedy on Q* (the limit of epsilon-greedy Q-learning without "
                             f"track memory) {limit_s:.3f}, {limit_l:.1f} steps; {NO_BOUND_WITH_TRACK_MEMORY}")
            else:
                lines.append(f"      exact: epsilon-greedy on Q* (the limit of epsilon-greedy Q-learning) "
                             f"{limit_s:.3f}, {limit_l:.1f} steps; best epsilon-greedy (bound) {bound:.3f}")
    lines += _degenerate_notes(ds, flat_s, flat_l, order[0])
    if echo:
        print("\n".join(lines))
    return lines


def _degenerate_notes(ds, flat_s, flat_l, best) -> list[str]:
    """Warnings for a sweep whose results say the setup, not the learner, decided them: no
    agent of any configuration ever reached the goal, or the best configuration's episodes end
    within two steps (a policy that ends the episode at once, e.g. by walking into a wall that
    ends it)."""
    notes = []
    if not bool(ds["success"].any()):
        notes.append("  note: no agent of any configuration reached the goal in any episode; check the goal is "
                     "reachable within max_steps and the rewards lead to it")
    if flat_l[best] <= 2:
        notes.append(f"  note: the best configuration's episodes end within {flat_l[best]:.1f} steps: the agents "
                     "learn to end each episode at once (a collision that ends it costs less than the way to the "
                     "goal?); check reward_collision, reward_step and the observation")
    return notes


def _grid_dims(ds) -> dict:
    """The swept dims of a sweep Dataset and their values."""
    return {d: list(ds[d].values) for d in ds["success"].dims if d not in ("seed", "episode")}


def _figure(ds, grid, optima=None):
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
    refs = figure_references(ds, by, select, optima)
    fig, axes = plt.subplots(1, 2, figsize=(12, 4.2))
    label = "epsilon-greedy on Q* (limit of Q-learning)"
    learning_curves(ds, "success", by=by, select=select, ax=axes[0], reference=refs["success"],
                    reference_label=label, bound=refs["bound"])
    learning_curves(ds, "length", by=by, select=select, ax=axes[1], reference=refs["length"],
                    reference_label=label)
    fig.suptitle(f"{ds.attrs.get('env', '')}: {ds.sizes['seed']} seeds per configuration", fontsize=10)
    fig.tight_layout()
    return fig


# ------------------------------------------------------------------ envs
def _attribute_docs(cls) -> dict[str, str]:
    """``field -> description`` from the "Attributes:" section of a
    Google-style class docstring (``a, b: text`` documents both)."""
    import inspect

    doc = inspect.getdoc(cls) or ""
    lines = doc.splitlines()
    if "Attributes:" not in [line.strip() for line in lines]:
        return {}
    start = [line.strip() for line in lines].index("Attributes:") + 1
    out, current = {}, []
    for line in lines[start:]:
        if line and not line.startswith(" "):
            break
        stripped = line.strip()
        head, sep, text = stripped.partition(": ")
        if sep and line.startswith("  ") and not line.startswith("    ") and \
                all(part.strip().isidentifier() for part in head.split(",")):
            current = [part.strip() for part in head.split(",")]
            for name in current:
                out[name] = text
        elif current and stripped:
            for name in current:
                out[name] += " " + stripped
    import re

    def plain(text):  # reST markup out: ``x`` -> x, :func:`y` -> y
        return re.sub(r":\w+:`~?([^`]+)`", r"\1", " ".join(text.split()).replace("``", ""))

    # "a: text; b: more" documents b inside a's entry (e.g. the point robot's start_heading)
    fields = {f.name for f in getattr(cls, "__dataclass_fields__", {}).values()}
    for name in list(out):
        for other, text in re.findall(r";\s*(\w+): ([^;]+)", out[name]):
            if other in fields and other not in out:
                out[other] = text
    return {k: plain(v) for k, v in out.items()}


def _short(value) -> str:
    arr = np.asarray(value)
    if arr.ndim == 0:
        v = arr.item()
        return f"{v:.6g}" if isinstance(v, float) else repr(v)
    if arr.size <= 4:
        return str(arr.tolist())
    return f"{arr.dtype} array {list(arr.shape)}"


def _envs(verbose: bool = False) -> int:
    import dataclasses

    import jaxqnav as jq
    from .envs import registry
    from .hparams import HParams
    from .sweeping import sweepable_params

    for env_id, doc in jq.registered().items():
        print(f"{env_id:22s} {doc}")
        if not verbose:
            continue
        env, params = jq.make(env_id)
        spec = env.spec
        spec_docs = _attribute_docs(type(spec))
        if env_id == registry.GRID_ID:
            print("    spec (static; height, width and walls come from the map, motion is 'static' unless given, or "
                  "'wander' with 'o' cells; shown for the default map, an open 10 x 10 room):")
        else:
            print("    spec (static; jq.make(id, field=value), changing it recompiles):")
        for f in dataclasses.fields(spec):
            print(f"      {f.name} = {_short(getattr(spec, f.name))}: {spec_docs.get(f.name, '')}")
        param_docs = _attribute_docs(type(params))
        scalar = set(sweepable_params(params))
        print("    params (traced; scalar ones sweepable with --set NAME=V1,V2):")
        for f in dataclasses.fields(params):
            mark = " [sweepable]" if f.name in scalar else ""
            print(f"      {f.name} = {_short(getattr(params, f.name))}{mark}: {param_docs.get(f.name, '')}")
    if verbose:
        from .backends import native_status

        ok, why = native_status()
        if ok:
            from . import kernels

            where = f"{kernels.library_origin()}, {kernels.native_isa()}: {kernels.library_path()}"
        print("native CPU kernel: " + (f"loaded ({where}); the default trainer where it supports a sweep, "
                                       "--backend jax for the JAX path" if ok else
                                       f"absent ({why}); every sweep runs on the JAX path"))
        hp, docs = HParams(), _attribute_docs(HParams)
        print("HParams (every field traced and sweepable: --set NAME=V1,V2):")
        from .hparams import CODE_FIELDS

        for f in dataclasses.fields(hp):
            value = getattr(hp, f.name)
            if f.name in CODE_FIELDS:
                value = {code: name for name, code in CODE_FIELDS[f.name].items()}[int(value)]
            print(f"  {f.name} = {_short(value)}: {docs.get(f.name, '')}")
    return 0


# ------------------------------------------------------------- plot, summarize
def _load_saved(path, command: str):
    """The Dataset of a saved sweep (sweep.nc, a folder's chunks, a file, or a list of
    folders of one sweep, merged), or None after printing a one-line error."""
    import jaxqnav as jq

    paths = [path] if isinstance(path, str) else list(path)
    if len(paths) == 1:
        path = paths[0]
        target = path
        if os.path.isdir(path) and os.path.isfile(os.path.join(path, "sweep.nc")):
            target = os.path.join(path, "sweep.nc")
    else:
        path = " ".join(paths)
        target = paths
    try:
        ds = jq.load(target)
    except (ValueError, FileNotFoundError, OSError) as err:
        sys.stderr.write(f"jaxqnav {command}: error: {err}\n")
        return None
    if "success" not in ds or "seed" not in ds.dims or "episode" not in ds.dims:
        sys.stderr.write(f"jaxqnav {command}: error: {path} is not a sweep result (no success over seed and "
                         "episode)\n")
        return None
    return ds


def _env_of(ds):
    """``(env, params)`` of a saved sweep when it can be rebuilt from the
    Dataset alone (``jq.make_from`` where available; else a registered id
    whose default spec and params are the ones stored), or ``(None, None)``."""
    import jaxqnav as jq

    make_from = getattr(jq, "make_from", None)
    if make_from is not None:
        try:
            return make_from(ds)
        except (ValueError, KeyError, TypeError):
            return None, None
    env_id = ds.attrs.get("env")
    if env_id not in jq.registered():
        return None, None
    import dataclasses

    from .sweeping import _json

    env, params = jq.make(env_id)
    same_spec = _json(dataclasses.asdict(env.spec)) == ds.attrs.get("env_spec")
    same_params = _json({f.name: getattr(params, f.name) for f in dataclasses.fields(params)}) == \
        ds.attrs.get("env_params")
    return (env, params) if same_spec and same_params else (None, None)


def _plot(args) -> int:
    from .summary import window_episodes

    ds = _load_saved(args.dir, "plot")
    if ds is None:
        return 2
    ds = _selected(ds, args.select, "plot")
    if ds is None:
        return 2
    if args.metric not in ("success", "return", "length", "collisions") or args.metric not in ds:
        sys.stderr.write(f"jaxqnav plot: error: --metric: {args.metric!r} is not a metric of the sweep; "
                         "valid: success, return, length, collisions\n")
        return 2
    try:
        window_episodes(ds.sizes["episode"], args.window)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav plot: error: --window: {err}\n")
        return 2
    first = args.dir[0]
    folder = first if os.path.isdir(first) else (os.path.dirname(first) or ".")
    out = args.out or folder
    try:
        os.makedirs(out, exist_ok=True)
    except OSError as err:
        sys.stderr.write(f"jaxqnav plot: error: --out: cannot create {out!r}: {err.strerror or err}\n")
        return 2
    grid = _grid_dims(ds)
    env, params = _env_of(ds)
    from .results import stored_digest

    optima = ReferenceCache(env, params, os.path.join(folder, OPTIMA_FILE), stored_digest(folder))
    import matplotlib

    matplotlib.use("Agg", force=False)
    import matplotlib.pyplot as plt

    from .plotting import param_heatmaps, param_heatmap, save_figure, sensitivity

    window = 0.1 if args.window is None else args.window
    written = []
    if grid:
        written.append(("learning_curves.png", _figure(ds, grid, optima=optima)))
        swept = [d for d, v in grid.items() if len(v) > 1]
        if swept:
            fig, axes = plt.subplots(1, len(swept), figsize=(5 * len(swept), 3.8), squeeze=False)
            for ax, d in zip(axes[0], swept):
                numeric = all(isinstance(x, (int, float, np.number)) for x in grid[d])
                sensitivity(ds, d, variable=args.metric, window=window, ax=ax, even=not numeric or len(grid[d]) < 3)
            fig.tight_layout()
            written.append(("sensitivity.png", fig))
        numeric = [d for d in swept if all(isinstance(x, (int, float, np.number)) for x in grid[d])]
        if len(numeric) >= 3:
            written.append(("param_heatmaps.png", param_heatmaps(ds, variable=args.metric, window=window,
                                                                 dims=tuple(numeric[:3]))))
        elif len(numeric) == 2:
            written.append(("param_heatmaps.png", param_heatmap(ds, numeric[0], numeric[1], variable=args.metric,
                                                                window=window)))
    else:
        from .plotting import learning_curves

        written.append(("learning_curves.png", learning_curves(ds, "success")))
    paths = []
    try:
        for name, fig in written:
            path = os.path.join(out, name)
            save_figure(fig, path, close=True, bbox_inches="tight")
            paths.append(path)
    except OSError as err:
        sys.stderr.write(f"jaxqnav plot: error: could not write {out}: {err.strerror or err}\n")
        return 1
    optima.save()
    if not args.quiet:
        print("wrote " + ", ".join(paths))
    return 0


# the metrics for which a lower score is better (summarize sorts them ascending)
LOWER_IS_BETTER = ("length", "collisions")


def _export(args) -> int:
    from .policies import export_policies
    from .selection import parse_selection

    try:
        selection = parse_selection(args.select) if args.select else None
    except ValueError as err:
        sys.stderr.write(f"jaxqnav export: error: {err}\n")
        return 2
    ds = _load_saved(args.dir, "export")
    if ds is None:
        return 2
    first = args.dir[0]
    folder = first if os.path.isdir(first) else os.path.dirname(os.path.abspath(first))
    path = args.out or os.path.join(folder, f"policies.{args.fmt}")
    try:
        export_policies(ds, path, selection=selection, fmt=args.fmt)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav export: error: {err}\n")
        return 2
    except OSError as err:
        sys.stderr.write(f"jaxqnav export: error: {err}\n")
        return 1
    print(f"wrote {path}")
    return 0


def _summarize(args) -> int:
    import jaxqnav as jq

    ds = _load_saved(args.dir, "summarize")
    if ds is None:
        return 2
    metrics = [m for m in ("success", "return", "length", "collisions", "greedy_success", "greedy_success_mean")
               if m in ds]
    if args.metric not in metrics:
        sys.stderr.write(f"jaxqnav summarize: error: --metric: {args.metric!r} is not a metric of the sweep; "
                         f"valid: {', '.join(metrics)}\n")
        return 2
    ds = _selected(ds, args.select, "summarize")
    if ds is None:
        return 2
    try:
        table = jq.summarize(ds, metric=args.metric, window=args.window)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav summarize: error: {err}\n")
        return 2
    dims = [d for d in table["mean"].dims]
    frame = table[["mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high"]].to_dataframe().reset_index() \
        if dims else None
    header = dims + ["mean", "mean 95% CI", "IQM", "IQM 95% CI"]
    rows = []
    if frame is None:
        records = [{k: float(table[k]) for k in ("mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high")}]
    else:
        # best first: success and return higher is better, length and collisions lower
        frame = frame.sort_values(["iqm", "mean"], ascending=args.metric in LOWER_IS_BETTER, kind="stable")
        records = frame.to_dict("records")
    for rec in records:
        rows.append([_short(rec[d]).strip("'") for d in dims] +
                    [f"{rec['mean']:.4f}", f"[{rec['mean_low']:.4f}, {rec['mean_high']:.4f}]",
                     f"{rec['iqm']:.4f}", f"[{rec['iqm_low']:.4f}, {rec['iqm_high']:.4f}]"])
    runs, window = int(table["num_runs"]), int(table.attrs["window"])
    per_run = (f"per run the mean over the last {window} episodes" if window else
               "per run its test phase after training (the greedy policy's success probability)")
    note = (f"{args.metric}: {per_run}; {runs} runs (seeds) per "
            f"configuration; 95% stratified-bootstrap intervals ({table.attrs['reps']} resamples); best first "
            f"({'lowest' if args.metric in LOWER_IS_BETTER else 'highest'} IQM first)")
    if args.fmt == "csv":
        import csv

        writer = csv.writer(sys.stdout, lineterminator="\n")
        writer.writerow(dims + ["mean", "mean_low", "mean_high", "iqm", "iqm_low", "iqm_high", "runs"])
        for rec in records:
            writer.writerow([_short(rec[d]).strip("'") for d in dims] +
                            [f"{rec[k]:.6g}" for k in ("mean", "mean_low", "mean_high", "iqm", "iqm_low",
                                                       "iqm_high")] + [runs])
        return 0
    if args.fmt == "markdown":
        print(f"{note}\n")
        print("| " + " | ".join(header) + " |")
        print("|" + "|".join("---" if i < len(dims) else "---:" for i in range(len(header))) + "|")
        for row in rows:
            print("| " + " | ".join(row) + " |")
        return 0
    widths = [max(len(h), *(len(r[i]) for r in rows)) for i, h in enumerate(header)]
    print(note)
    print("  ".join(h.rjust(w) for h, w in zip(header, widths)))
    for row in rows:
        print("  ".join(c.rjust(w) for c, w in zip(row, widths)))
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
        settings = {"env": args.env, "map": args.map, "motion": args.motion, "connectivity": args.connectivity,
                    "n_obstacles": args.n_obstacles, "spec": _spec_values(args.spec)}
        env, params, env_label = _make_env(settings)
        from .envs.grid import GridWorld

        if not isinstance(env, GridWorld):
            raise ValueError(f"--env: the heatmap needs a grid world, got {env_label}")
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
        bad = [t for t in args.max_steps if t < 1]
        if bad:
            raise ValueError(f"--max-steps: horizons must be integers >= 1, got {bad[0]}")
        created = not os.path.exists(args.out)
        os.makedirs(args.out, exist_ok=True)
    except (ValueError, OSError) as err:
        sys.stderr.write(f"jaxqnav heatmap: error: {err}\n")
        return 2
    t0 = time.perf_counter()
    try:
        ds = jq.success_heatmap(env, params, hp, jax.random.key(args.root_seed), max_steps=args.max_steps,
                                num_seeds=args.seeds, num_episodes=episodes, num_trials=args.trials,
                                policies=args.policies, table=args.table, backend=args.backend)
    except ValueError as err:
        sys.stderr.write(f"jaxqnav heatmap: error: {err}\n")
        if created and os.path.isdir(args.out) and not os.listdir(args.out):
            os.rmdir(args.out)
        return 2
    elapsed = time.perf_counter() - t0
    ds.attrs["command"] = " ".join(["jaxqnav"] + (sys.argv[1:] if sys.argv else ["heatmap"]))
    ds.attrs["wall_seconds"] = round(elapsed, 3)
    nc_path = os.path.join(args.out, "heatmap.nc")
    png_path = os.path.join(args.out, "heatmap.png")
    from .plotting import save_figure, success_heatmaps
    from .results import save_netcdf

    save_netcdf(ds, nc_path, compress=False, command=ds.attrs["command"])
    save_figure(success_heatmaps(ds), png_path, bbox_inches="tight")
    if not args.quiet:
        first = ds["success"].isel(policy=0, max_steps=0)
        n_goals = int(np.isfinite(first.isel(num_episodes=0) if "num_episodes" in first.dims else first).sum())
        print(f"jaxqnav heatmap: {env_label}, {n_goals} goal cells x {len(args.max_steps)} horizons; "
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
                    values = sub["success"].sel(policy=p, max_steps=t).values
                    if np.isfinite(values).any():
                        parts.append(f"{p} {float(np.nanmean(values)):.3f}")
                    else:  # the optimum needs an exact model (none for wandering obstacles)
                        parts.append(f"{p} n/a (no exact model)")
                line = f"  T={t}: mean success " + ", ".join(parts)
                if {"learned", "optimal"} <= set(sub["policy"].values) and ds.attrs.get("exact"):
                    gap = (sub["success"].sel(policy="optimal", max_steps=t)
                           - sub["success"].sel(policy="learned", max_steps=t))
                    ok = float((gap.values[np.isfinite(gap.values)] <= 0.05).mean())
                    line += f"; learned within 0.05 of optimal on {100 * ok:.0f}% of cells"
                print(line)
        print(f"wrote {nc_path} and {png_path}")
    return 0


def _redeliver_interrupts() -> None:
    """A Ctrl-C that lands inside a callback Python cannot raise from (a garbage-collector hook
    of JAX's) is printed as "Exception ignored" and lost; deliver it to the main thread instead,
    where :func:`main` turns it into one line."""
    import _thread

    default = sys.unraisablehook
    if getattr(default, "_jaxqnav_redelivers", False):  # installed by an earlier main() in this process
        return

    def hook(unraisable):
        if isinstance(unraisable.exc_value, KeyboardInterrupt):
            _thread.interrupt_main()
        else:
            default(unraisable)

    hook._jaxqnav_redelivers = True
    sys.unraisablehook = hook


def main(argv=None) -> int:
    _redeliver_interrupts()
    try:
        return _main(argv)
    except KeyboardInterrupt:  # Ctrl-C outside a sweep's chunks: one line, no traceback
        sys.stderr.write("\njaxqnav: interrupted\n")
        return 130
    except BrokenPipeError:  # e.g. `jaxqnav summarize DIR | head`: the reader left
        devnull = os.open(os.devnull, os.O_WRONLY)
        os.dup2(devnull, sys.stdout.fileno())
        return 0


def _main(argv=None) -> int:
    args = _parser().parse_args(argv)
    from ._devices import use_cpu_cores

    # One JAX CPU device per core unless the user chose a count
    # (JAX_NUM_CPU_DEVICES or XLA_FLAGS); a no-op once JAX has started.
    use_cpu_cores()
    if args.command == "sweep":
        return _sweep(args)
    if args.command == "heatmap":
        return _heatmap(args)
    if args.command == "plot":
        return _plot(args)
    if args.command == "summarize":
        return _summarize(args)
    if args.command == "export":
        return _export(args)
    return _envs(args.verbose)


if __name__ == "__main__":
    raise SystemExit(main())
