"""Gymnasium adapters' speed: env-steps per second of ``jaxqnav.gym.to_vector_env`` (one jitted
vmap per step) at several batch sizes, beside ``to_gymnasium`` stepped one copy at a time and
Gymnasium's own ``SyncVectorEnv`` over ``to_gymnasium`` copies (which returns the same arrays,
tests/test_gym.py) on TeleportGrid-10x10 with action 0 everywhere.

    python experiments/benchmark_gym.py [--sizes 1024,8192] [--quick]
"""

from __future__ import annotations

import argparse
import os
import platform
import sys
import time


def rate(step, n_per_step: int, calls: int) -> float:
    step()
    t0 = time.perf_counter()
    for _ in range(calls):
        step()
    return calls * n_per_step / (time.perf_counter() - t0)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sizes", default="1024,8192", help="num_envs of to_vector_env, comma-separated")
    parser.add_argument("--quick", action="store_true", help="toy sizes (the tests)")
    args = parser.parse_args(argv)
    import numpy as np
    from gymnasium.vector import SyncVectorEnv

    import jaxqnav as jq
    import jaxqnav.gym as jg

    sizes = [16] if args.quick else [int(s) for s in args.sizes.split(",")]
    calls = 5 if args.quick else 200
    print(f"command: python {' '.join([os.path.basename(__file__)] + sys.argv[1:])}")
    print(f"machine: {platform.processor() or platform.machine()}, {os.cpu_count()} cores; jaxqnav {jq.__version__}")
    env, params = jq.make("TeleportGrid-10x10")
    for n in sizes:
        vec = jg.to_vector_env(env, params, n)
        vec.reset(seed=0)
        actions = np.zeros(n, np.int64)
        print(f"to_vector_env, num_envs = {n}: {rate(lambda: vec.step(actions), n, calls) / 1e6:.2f} M env-steps/s")
    single = jg.to_gymnasium(env, params)
    single.reset(seed=0)

    def one():
        _, _, terminated, truncated, _ = single.step(0)
        if terminated or truncated:
            single.reset()

    print(f"to_gymnasium, one copy: {rate(one, 1, calls * 10):,.0f} env-steps/s")
    copies = 8 if args.quick else 64
    sync = SyncVectorEnv([lambda: jg.to_gymnasium(env, params) for _ in range(copies)])
    sync.reset(seed=0)
    zeros = np.zeros(copies, np.int64)
    print(f"SyncVectorEnv of {copies} to_gymnasium copies: {rate(lambda: sync.step(zeros), copies, max(5, calls // 4)):,.0f} "
          "env-steps/s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
