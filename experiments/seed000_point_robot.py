"""Seed 000: a point robot learns to reach a target among 30 and 40 circles,
as the paper ran it and as jaxqnav's variant.

The paper (seed 000) trains with Boltzmann selection and eligibility traces
(Steps 5-6: ``e(s, a) <- 1``, then ``Q <- Q + alpha delta e`` over all pairs,
no decay written; ``e = 0`` once, in Step 1) and shows the path of the first
learning cycle (chaotic, failing) and the path "after 237 learning cycles" (a
feasible, collision-free path), with 30 and then 40 random circles placed
across the straight route from start to target. Here, for 200 seeds per
condition and 300 learning cycles of at most 2,000 steps:

* **paper protocol**: the ``seed000_paper`` preset: Steps 5-6 as written
  (``lam = 1, trace_decay="lambda", trace_cut="none", trace_reset="never"``)
  and Step 5's TD error without a discount (gamma 1); the values the paper
  does not give (temperature schedule, alpha, steps per cycle) as in the
  variant;
* **variant** (jaxqnav's choice): the ``seed000`` preset (Watkins' Q(lambda),
  lambda 0.7, gamma 0.95, cut after exploratory actions, traces reset per
  cycle) with alpha 0.1 (``VARIANT_HP``) and the env option
  ``reward_rotate=-0.5`` (``VARIANT_ENV``: a cost of turning in place), the
  best of the measured candidate fixes of the late standing still (see the
  departures table (docs/departures.md) for why and ``--causes`` for the candidates);

each on four layouts: the registered one (``PointRobot-Goal-30/-40``, 3
circles on the straight segment from start to target, as in the paper's
figures), the previously registered one (no circle on that segment: a
corridor), one feasible random layout per seed
(``jaxqnav.envs.feasible_layouts``) and one feasible random layout per seed
with 3 circles on the segment (``n_blocking=3``).

Reported per condition: the share of cycles 200-300 that reach the target
without a collision (mean over seeds; the paper's claim is about cycle 237),
the last cycles' steps, and, as an extra, the first cycle that reaches the
target without a collision (median over seeds and the share of seeds by
cycle 237). The figure of paths shows cycle 1 and cycle 237 of seed 0 on the
registered layouts, as the paper's Figs. 1-4.

Outputs (in --out): ``seed000.nc`` (per-cycle metrics of every condition),
``seed000_paths.png``, ``seed000_late.png`` (the share of cycles reaching the
target cleanly per seed, cycles 200-300), ``seed000_curves.png`` (success and
steps per cycle, mean over seeds with 95 % bands).

Usage: python experiments/seed000_point_robot.py [--out DIR] [--quick]
"""

from __future__ import annotations

import argparse
import os
import time

import numpy as np

PAPER_CYCLE = 237
LATE_CYCLES = (200, 300)  # 1-based, inclusive
PROTOCOLS = {"paper": "seed000_paper", "variant": "seed000"}
# the variant's changes to the seed000 preset and the env options of the variant (params of
# PointRobot-Goal-*; the paper's are the registry defaults): chosen here [000.2, 000.3], the best measured
# candidate against the late standing still (docs/departures.md)
VARIANT_HP = {"alpha": 0.1}
VARIANT_ENV = {"reward_rotate": -0.5}
LAYOUTS = ("registered", "old registered (corridor)", "random", "random, blocked")
N_BLOCKING = 3


def clean_cycles(ds):
    """bool: the cycle reached the target without a collision."""
    return ds["success"] & (ds["collisions"] == 0)


def first_clean_cycle(clean: np.ndarray) -> np.ndarray:
    """Per seed: the first cycle (1-based) that reached the target with no
    collision, NaN if none (``clean`` bool ``[..., cycles]``)."""
    return np.where(clean.any(axis=-1), clean.argmax(axis=-1) + 1.0, np.nan)


def late_window(num_cycles: int) -> slice:
    """Cycles 200-300 (0-based slice), or the last third of a shorter run."""
    lo, hi = LATE_CYCLES
    if num_cycles >= hi:
        return slice(lo - 1, hi)
    return slice(num_cycles - max(1, num_cycles // 3), num_cycles)


# Candidate causes of the late "standing still" on random layouts, each one
# change from the previous default (the seed000 preset with the paper's
# rewards), and the chosen variant: (label, HParams overrides, env overrides).
CAUSES = (
    ("seed000 preset, paper rewards (the previous default)", {}, {}),
    ("time cost: reward_step -0.1", {}, {"reward_step": -0.1}),
    ("turning in place: reward_rotate -0.1", {}, {"reward_rotate": -0.1}),
    ("turning in place: reward_rotate -0.3", {}, {"reward_rotate": -0.3}),
    ("temperature floor 0.2", {"temperature_end": 0.2}, {}),
    ("temperature floor 0.5", {"temperature_end": 0.5}, {}),
    ("aliasing: alpha 0.1 (averages over the poses of a state)", {"alpha": 0.1}, {}),
    ("horizon: gamma 0.99", {"gamma": 0.99}, {}),
    ("traces: lambda 0", {"lam": 0.0}, {}),
    ("a positive discrete reward: r_angle[0] +0.2", {}, {"r_angle": (0.2, -0.05, -0.1, -0.2)}),
    ("alpha 0.1 and reward_rotate -0.3", {"alpha": 0.1}, {"reward_rotate": -0.3}),
    ("alpha 0.05 and reward_rotate -0.3", {"alpha": 0.05}, {"reward_rotate": -0.3}),
    ("chosen: alpha 0.1 and reward_rotate -0.5", {"alpha": 0.1}, {"reward_rotate": -0.5}),
)


# The departures of the variant from the paper's protocol, each alone on the paper's protocol and
# then all together (the variant), with the near-class penalty r_distance[near] and the
# collision distance varied on top of the variant (the env's values are chosen here [000.4,
# 000.5]): (label, preset, HParams overrides, env overrides). The variant's traces: Watkins'
# Q(lambda) as in the seed000 preset (lambda 0.7, decaying by gamma lambda, cut after an
# exploratory action, reset each cycle).
CLEARANCE_SPLIT = 2.0  # seed 000's d_min: the near class's edge
WATKINS = {"lam": 0.7, "trace_decay": "gamma_lambda", "trace_cut": "watkins", "trace_reset": "episode"}
ABLATION = (
    ("paper protocol (seed000_paper)", "seed000_paper", {}, {}),
    ("paper + Watkins traces", "seed000_paper", WATKINS, {}),
    ("paper + gamma 0.95", "seed000_paper", {"gamma": 0.95}, {}),
    ("paper + alpha 0.1", "seed000_paper", {"alpha": 0.1}, {}),
    ("paper + turning cost reward_rotate -0.5", "seed000_paper", {}, {"reward_rotate": -0.5}),
    ("paper + near-class penalty -0.2", "seed000_paper", {}, {"r_distance": (0.0, -0.2, -0.2)}),
    ("variant: all of them but the penalty (near -1)", "seed000", VARIANT_HP, VARIANT_ENV),
    ("variant, near-class penalty -0.5", "seed000", VARIANT_HP, {**VARIANT_ENV, "r_distance": (0.0, -0.2, -0.5)}),
    ("variant, near-class penalty -0.2", "seed000", VARIANT_HP, {**VARIANT_ENV, "r_distance": (0.0, -0.2, -0.2)}),
    ("variant, collision distance 1.0", "seed000", VARIANT_HP, {**VARIANT_ENV, "collision_distance": 1.0}),
)


def run_causes(counts, seeds, cycles, toy, quick, rows=None):
    """The share of cycles 200-300 reaching the target cleanly for every row of ``rows``
    (``CAUSES`` by default: (label, HParams overrides, env overrides) on the seed000 preset; or
    (label, preset, HParams overrides, env overrides)) on one feasible random layout per seed
    (the layouts of the main study), all rows of one obstacle count in one batch."""
    import jax

    import jaxqnav as jq
    from jaxqnav.envs import feasible_layouts, route_clearance
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.sweeping import seed_words

    rows = [(label, "seed000", hp, env) for label, hp, env in CAUSES] if rows is None else list(rows)
    words = seed_words(jax.random.key(0), seeds)
    late = late_window(cycles)
    table = {}
    for k in counts:
        env, params = jq.make(f"PointRobot-Goal-{k}", **toy)
        centers, radii = feasible_layouts(jax.random.key(1), seeds, params)
        hps = [jq.HParams.preset(preset, **({"max_steps": 300} if quick else {})).replace(**hp)
               for _, preset, hp, _ in rows]
        batch = jq.HParams(**{f: np.repeat([np.asarray(getattr(h, f)) for h in hps], seeds, axis=0)
                              for f in HPARAM_FIELDS})
        swept = {"centers": np.tile(centers, (len(rows), 1, 1)), "radii": np.tile(radii, (len(rows), 1))}
        for field in sorted({f for *_, e in rows for f in e}):
            default = np.asarray(getattr(params, field), np.float32)
            swept[field] = np.concatenate([np.broadcast_to(np.asarray(e.get(field, default), np.float32),
                                                           (seeds,) + default.shape) for *_, e in rows])
        out = jq.run_batch(env, params, batch, np.tile(words, (len(rows), 1)), cycles, swept_params=swept,
                           keep_q=False)
        clean = (out["success"] & (out["collisions"] == 0)).reshape(len(rows), seeds, cycles)[..., late]
        success = out["success"].reshape(len(rows), seeds, cycles)[..., late]
        # the clearance of each layout's widest start-target route (envs.route_clearance)
        width = np.array([route_clearance(params.replace(centers=c, radii=r)) for c, r in zip(centers, radii)])
        for i, (label, *_) in enumerate(rows):
            per_seed = clean[i].mean(axis=-1)
            table[env.spec.n_obstacles, label] = (clean[i].mean(), success[i].mean(), (per_seed >= 0.9).mean(),
                                                  per_seed, width)
    return table, late


def print_causes(counts, seeds, cycles, toy, quick, rows=None, title="candidate causes of standing still"):
    """Run :func:`run_causes` and print its table."""
    t0 = time.perf_counter()
    table, late = run_causes(counts, seeds, cycles, toy, quick, rows)
    ks = sorted({k for k, _ in table})
    labels = list(dict.fromkeys(label for _, label in table))
    print(f"{title}: one feasible random layout per seed, {seeds} seeds, share of cycles {late.start + 1}-"
          f"{late.stop} reaching the target without a collision (reaching it at all; per seed: share of seeds "
          f">= 90 % clean, median, share of seeds < 50 % clean); {time.perf_counter() - t0:.1f} s")
    for label in labels:
        cells = "   ".join(f"{k} circles {100 * table[k, label][0]:5.1f}% ({100 * table[k, label][1]:5.1f}%; "
                           f"{100 * table[k, label][2]:5.1f}%, {100 * np.median(table[k, label][3]):5.1f}%, "
                           f"{100 * (table[k, label][3] < 0.5).mean():5.1f}%)" for k in ks)
        print(f"  {label:58} {cells}")
    print(f"  by the clearance of each layout's widest start-target route (envs.route_clearance), below or above "
          f"d_min = {CLEARANCE_SPLIT:g}: mean late clean share (seeds), and its correlation with the clearance")
    for label in labels:
        parts = []
        for k in ks:
            per_seed, width = table[k, label][3], table[k, label][4]
            narrow = width < CLEARANCE_SPLIT
            corr = np.corrcoef(width, per_seed)[0, 1] if per_seed.std() > 0 and width.std() > 0 else float("nan")
            share = lambda m: f"{100 * per_seed[m].mean():5.1f}%" if m.any() else "    -"  # noqa: E731
            parts.append(f"{k} circles: < {CLEARANCE_SPLIT:g} {share(narrow)} ({int(narrow.sum())}), "
                         f">= {CLEARANCE_SPLIT:g} {share(~narrow)} ({int((~narrow).sum())}), r {corr:.2f}")
        print(f"  {label:58} " + "   ".join(parts))
    return table


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--out", default="results/seed000", help="output folder")
    parser.add_argument("--quick", action="store_true", help="toy sizes")
    parser.add_argument("--seeds", type=int, default=200)
    parser.add_argument("--cycles", type=int, default=300, help="learning cycles (episodes)")
    parser.add_argument("--causes", action="store_true",
                        help="also measure the candidate causes of standing still (CAUSES) on random layouts")
    parser.add_argument("--causes-seeds", type=int, default=50, help="seeds per row of --causes")
    parser.add_argument("--causes-only", action="store_true", help="run --causes without the main study")
    parser.add_argument("--ablation", action="store_true",
                        help="run the ablation (ABLATION: each departure alone, then together, and the near-class "
                             "penalty and collision distance on the variant) on random layouts, without the main study")
    parser.add_argument("--ablation-seeds", type=int, default=200, help="seeds per row of --ablation")
    parser.add_argument("--ablation-rows", default="",
                        help="comma-separated row numbers of ABLATION to run (default: all)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    counts = (30, 40)
    toy = {}
    if args.quick:  # toy sizes: 3 seeds, 6 cycles, 6 circles (the program compiles faster)
        args.seeds, args.cycles, counts, toy = 3, 6, (30,), {"n_obstacles": 6}

    if args.causes_only:
        print_causes(counts, 3 if args.quick else args.causes_seeds, args.cycles, toy, args.quick)
        return 0
    if args.ablation:
        picked = [ABLATION[int(i)] for i in args.ablation_rows.split(",") if i.strip()] or list(ABLATION)
        print_causes(counts, 3 if args.quick else args.ablation_seeds, args.cycles, toy, args.quick, picked,
                     "ablation")
        return 0

    import jax
    import jax.numpy as jnp
    import xarray as xr

    import jaxqnav as jq
    from jaxqnav.envs import feasible_layouts, first_feasible_layout
    from jaxqnav.hparams import HPARAM_FIELDS
    from jaxqnav.plotting import _pyplot, learning_curves, point_robot_paths, save_figure
    from jaxqnav.results import save_netcdf
    from jaxqnav.sweeping import seed_words
    from jaxqnav.training import record_episode

    os.makedirs(args.out, exist_ok=True)
    overrides = {"max_steps": 300} if args.quick else {}
    hps = {proto: jq.HParams.preset(name, **overrides) for proto, name in PROTOCOLS.items()}
    hps["variant"] = hps["variant"].replace(**VARIANT_HP)
    horizon = int(hps["variant"].max_steps)
    root = jax.random.key(0)
    words = seed_words(root, args.seeds)
    late = late_window(args.cycles)
    plt = _pyplot()
    # --quick draws the variant's paths only (each path compiles its own replay)
    path_protocols = ("variant",) if args.quick else tuple(PROTOCOLS)
    rows = len(path_protocols) * len(counts)
    fig_paths, axes_paths = plt.subplots(rows, 2, figsize=(12, 4.75 * rows), squeeze=False)
    merged, ks = [], []
    t0 = time.perf_counter()
    for row, k in enumerate(counts):
        name = f"PointRobot-Goal-{k}"
        env, params = jq.make(name, **toy)
        k = env.spec.n_obstacles
        ks.append(k)
        old_c, old_r, _ = first_feasible_layout(params.replace(centers=np.zeros((k, 2)), radii=np.zeros(k)),
                                                (1.0, 2.5), 1.5, n_blocking=0)
        layouts = {
            "registered": (np.repeat(np.asarray(params.centers)[None], args.seeds, 0),
                           np.repeat(np.asarray(params.radii)[None], args.seeds, 0)),
            "old registered (corridor)": (np.repeat(old_c[None], args.seeds, 0), np.repeat(old_r[None], args.seeds, 0)),
            "random": feasible_layouts(jax.random.key(1), args.seeds, params),
            "random, blocked": feasible_layouts(jax.random.key(2), args.seeds, params, n_blocking=N_BLOCKING),
        }
        # every protocol x layout x seed of this obstacle count in one batch (one compile)
        cells = [(proto, lay) for proto in PROTOCOLS for lay in LAYOUTS]
        n = len(cells) * args.seeds
        batch = jq.HParams(**{f: np.concatenate([np.full(args.seeds, np.asarray(getattr(hps[proto], f)))
                                                 for proto, _ in cells]) for f in HPARAM_FIELDS})
        swept = {"centers": np.concatenate([layouts[lay][0] for _, lay in cells]),
                 "radii": np.concatenate([layouts[lay][1] for _, lay in cells])}
        for field, value in VARIANT_ENV.items():
            default = np.asarray(getattr(params, field))
            swept[field] = np.concatenate([np.full(args.seeds, value if proto == "variant" else default, np.float32)
                                           for proto, _ in cells])
        out = jq.run_batch(env, params, batch, np.tile(words, (len(cells), 1)), args.cycles, swept_params=swept,
                           keep_q=False)
        assert out["length"].shape[0] == n
        shape = (len(PROTOCOLS), len(LAYOUTS), args.seeds, args.cycles)
        ds = xr.Dataset({m: (("protocol", "layout", "seed", "episode"), out[m].reshape(shape))
                         for m in ("return", "length", "success", "collisions")},
                        coords={"protocol": list(PROTOCOLS), "layout": list(LAYOUTS), "seed": np.arange(args.seeds),
                                "episode": np.arange(args.cycles)})
        merged.append(ds.assign_coords(obstacles=k))

        # the paths of cycle 1 and cycle 237 of seed 0 on the registered layout (Figs. 1-4)
        key = jq.seed_key(root, 0)
        cycle_late = min(PAPER_CYCLE, args.cycles) - 1
        for p_row, proto in enumerate(path_protocols):
            p = params.replace(**({f: jnp.float32(v) for f, v in VARIANT_ENV.items()} if proto == "variant" else {}))
            for col, cycle in enumerate((0, cycle_late)):
                states, live = record_episode(env, p, hps[proto], key, cycle, horizon)
                live = np.asarray(live)
                path = np.stack([np.asarray(states.x)[live], np.asarray(states.y)[live]], axis=1)
                path = np.concatenate([np.asarray(params.start)[None], path])
                m = ds.sel(protocol=proto, layout="registered").isel(seed=0, episode=cycle)
                label = (f"cycle {cycle + 1}: {int(m['length'])} steps, {int(m['collisions'])} collisions, "
                         f"{'reached' if bool(m['success']) else 'did not reach'} the target")
                point_robot_paths(env, params, [path], [label], ax=axes_paths[len(path_protocols) * row + p_row, col],
                                  title=f"{name}, {proto} protocol, seed 0, learning cycle {cycle + 1}")
    elapsed = time.perf_counter() - t0
    fig_paths.tight_layout()
    save_figure(fig_paths, os.path.join(args.out, "seed000_paths.png"))

    merged = xr.concat(merged, dim="obstacles")
    clean = clean_cycles(merged)
    merged["first_clean_cycle"] = (("obstacles", "protocol", "layout", "seed"), first_clean_cycle(clean.values))
    merged["late_clean_share"] = clean.isel(episode=late).mean("episode")
    merged.attrs.update({"protocols": "paper: seed000_paper preset; variant: seed000 preset with "
                         + ", ".join(f"{k}={v}" for k, v in {**VARIANT_HP, **VARIANT_ENV}.items()),
                         "paper_cycle": PAPER_CYCLE, "late_cycles": f"{late.start + 1}-{late.stop}",
                         "layouts": "registered (3 circles on the start-target segment); the previous registered "
                                    "layout (first_feasible_layout, n_blocking=0); feasible_layouts(key(1)); "
                                    f"feasible_layouts(key(2), n_blocking={N_BLOCKING})"})
    save_netcdf(merged, os.path.join(args.out, "seed000.nc"), compress=False)

    fig, axes = plt.subplots(1, len(ks), figsize=(7 * len(ks), 4), squeeze=False)
    for col, k in enumerate(ks):
        ax = axes[0, col]
        share = merged["late_clean_share"].sel(obstacles=k)
        for i, proto in enumerate(PROTOCOLS):
            for j, lay in enumerate(LAYOUTS):
                values = share.sel(protocol=proto, layout=lay).values
                pos = j + 0.2 * (2 * i - 1)
                ax.boxplot(values, positions=[pos], widths=0.35, showfliers=False,
                           boxprops={"color": f"C{i}"}, medianprops={"color": f"C{i}"})
                ax.plot(pos, values.mean(), marker="D", color=f"C{i}", label=proto if j == 0 else None)
        ax.set_xticks(range(len(LAYOUTS)), LAYOUTS, fontsize=7)
        ax.set_ylim(-0.02, 1.02)
        ax.set_ylabel(f"share of cycles {late.start + 1}-{late.stop} reaching the target cleanly")
        ax.set_title(f"{k} circles: per seed (box) and mean (diamond), {args.seeds} seeds", fontsize=9)
        ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed000_late.png"))

    fig, axes = plt.subplots(2, 2 * len(ks), figsize=(12 * len(ks), 7.5), squeeze=False)
    for col, k in enumerate(ks):
        for p_col, proto in enumerate(PROTOCOLS):
            sub = merged.sel(obstacles=k, protocol=proto)
            learning_curves(sub, "success", by="layout", smoothing=5, ax=axes[0, 2 * col + p_col],
                            title=f"{k} circles, {proto}: reached the target (mean of 5 cycles), 95% band")
            learning_curves(sub, "length", by="layout", smoothing=5, ax=axes[1, 2 * col + p_col],
                            title=f"{k} circles, {proto}: steps per cycle (at most {horizon})")
    fig.tight_layout()
    save_figure(fig, os.path.join(args.out, "seed000_curves.png"))

    print(f"seed 000: {args.seeds} seeds x {args.cycles} cycles (<= {horizon} steps) per condition, "
          f"{len(PROTOCOLS) * len(LAYOUTS) * len(ks)} conditions; {elapsed:.1f} s")
    print(f"  share of cycles {late.start + 1}-{late.stop} that reach the target without a collision (mean over "
          f"seeds), steps per cycle there; extra: first cycle reaching it without a collision (median, share of "
          f"seeds by cycle {PAPER_CYCLE})")
    print(f"  {'':42} {'paper protocol':>46}   {'variant':>46}")
    for k in ks:
        for lay in LAYOUTS:
            parts = []
            for proto in PROTOCOLS:
                d = merged.sel(obstacles=k, protocol=proto, layout=lay)
                first = d["first_clean_cycle"].values
                median = np.nanmedian(first) if np.isfinite(first).any() else float("nan")
                parts.append(f"{100 * float(d['late_clean_share'].mean()):5.1f}% {float(d['length'].isel(episode=late).mean()):7.1f} steps"
                             f" | first {median:4.0f}, {100 * np.mean(first <= PAPER_CYCLE):5.1f}% by {PAPER_CYCLE}")
            print(f"  {f'{k} circles, {lay} layout':42} {parts[0]:>46}   {parts[1]:>46}")
    if args.causes:
        print_causes(counts, 3 if args.quick else args.causes_seeds, args.cycles, toy, args.quick)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
