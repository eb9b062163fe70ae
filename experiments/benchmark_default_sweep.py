"""The default ``jaxqnav sweep`` (36 configurations x 100 seeds x 1,000 episodes of
TeleportGrid-10x10) trained by each backend in one run: the time of the training alone
(``greedy_success=False``; the second of two calls, so compilation is excluded) and of the
whole ``jq.sweep`` call with the test phase, the JAX path and the native kernel side by side,
with a check that both give the same bits.

    python experiments/benchmark_default_sweep.py [--repeat 2]
"""

from __future__ import annotations

import argparse
import os
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from benchmark_kernel import machine  # noqa: E402  (one machine line for the benchmarks)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeat", type=int, default=2, help="timed calls per backend (the best counts)")
    ap.add_argument("--seeds", type=int, default=100)
    ap.add_argument("--episodes", type=int, default=1000)
    args = ap.parse_args(argv)

    import jaxqnav as jq

    jq.use_cpu_cores()
    import jax
    import numpy as np

    from jaxqnav.cli import PRESETS

    preset = PRESETS["default"]
    env, params = jq.make(preset["env"])
    grid = {k: preset[k] for k in ("alpha", "gamma", "epsilon", "max_steps") if k in preset}
    print(f"command: python experiments/benchmark_default_sweep.py {' '.join(argv or sys.argv[1:])}".rstrip())
    print(f"machine: {machine()}; jax {jax.__version__}, {len(jax.devices())} {jax.default_backend()} device(s)")
    n_configs = int(np.prod([len(v) for v in grid.values()]))
    print(f"workload: {preset['env']}, {n_configs} configurations x {args.seeds} seeds x {args.episodes} episodes")
    results, times = {}, {}
    for test_phase in (False, True):
        for backend in ("jax", "native"):
            kw = dict(grid=grid, num_seeds=args.seeds, num_episodes=args.episodes, progress=False,
                      greedy_success=test_phase, backend=backend)
            jq.sweep(env, params, **kw)  # compile
            best = float("inf")
            for _ in range(args.repeat):
                t0 = time.perf_counter()
                ds = jq.sweep(env, params, **kw)
                best = min(best, time.perf_counter() - t0)
            times[test_phase, backend] = best
            results[test_phase, backend] = ds
            steps = int(ds["length"].values.sum(dtype=np.int64))
            print(f"  {'with' if test_phase else 'without'} test phase, {backend:>6}: {best:7.2f} s "
                  f"({steps / best / 1e6:6.1f} M agent-steps/s)", flush=True)
        same = all(np.array_equal(results[test_phase, "jax"][v].values, results[test_phase, "native"][v].values)
                   for v in results[test_phase, "jax"].data_vars)
        print(f"  {'with' if test_phase else 'without'} test phase: native / jax speed "
              f"{times[test_phase, 'jax'] / times[test_phase, 'native']:.2f}x; same bits: {same}")
        if not same:
            return 1
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
