"""Tabular MDPs on both trainers: FrozenLake 8x8 (slippery) trained by the JAX path and by the
native kernel, the same batch, bit-identical results checked, each rate the best of two calls
after one that compiles.

Usage: python experiments/benchmark_tabular.py [--batch B] [--episodes E] [--quick]
"""

from __future__ import annotations

import argparse
import platform
import sys
import time

import numpy as np

FROZEN_LAKE_8X8 = ("SFFFFFFF", "FFFFFFFF", "FFFHFFFF", "FFFFFHFF", "FFFHFFFF", "FHHFFFHF", "FHFFHFHF", "FFFHFFFG")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", type=int, default=8192, help="agents B")
    parser.add_argument("--episodes", type=int, default=200, help="episodes E per agent")
    parser.add_argument("--quick", action="store_true", help="toy sizes (the test suite)")
    args = parser.parse_args(argv)
    if args.quick:
        args.batch, args.episodes = 64, 5
    import jax

    import jaxqnav as jq
    from jaxqnav.envs import frozen_lake

    env, params = frozen_lake(FROZEN_LAKE_8X8)
    b, e = args.batch, args.episodes
    hp = jq.HParams(alpha=np.full(b, 0.1, np.float32), gamma=0.99, epsilon=0.1, max_steps=200)
    keys = jax.random.split(jax.random.key(0), b)
    print("command:", " ".join([sys.executable.rsplit("/", 1)[-1]] + sys.argv))
    print(f"machine: {platform.processor() or platform.machine()}, jax {jax.__version__}; FrozenLake 8x8 slippery, "
          f"B = {b}, E = {e}, alpha 0.1, gamma 0.99, epsilon 0.1, T 200")
    outs, rates = {}, {}
    for backend in ("jax", "native"):
        run = lambda: jq.run_batch(env, params, hp, keys, e, backend=backend, workers=0)  # noqa: E731
        run()
        best = np.inf
        for _ in range(2):
            t0 = time.perf_counter()
            outs[backend] = jax.block_until_ready(run())
            best = min(best, time.perf_counter() - t0)
        steps = int(np.asarray(outs[backend]["length"]).astype(np.int64).sum())
        rates[backend] = steps / best
        print(f"  {backend:6s}: {best:.3f} s, {steps:,} agent-steps, {rates[backend] / 1e6:.1f} M agent-steps/s")
    same = all(np.array_equal(np.asarray(outs["jax"][k]).view(np.uint32) if np.asarray(outs["jax"][k]).dtype ==
                              np.float32 else np.asarray(outs["jax"][k]),
                              np.asarray(outs["native"][k]).view(np.uint32) if np.asarray(outs["native"][k]).dtype ==
                              np.float32 else np.asarray(outs["native"][k]))
               for k in ("q", "q_mean", "return", "length", "success"))
    print(f"  native / JAX: {rates['native'] / rates['jax']:.1f}x; the same bits: {'yes' if same else 'NO'}")
    return 0 if same else 1


if __name__ == "__main__":
    raise SystemExit(main())
