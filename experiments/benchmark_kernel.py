"""Throughput of the native grid kernel (jaxqnav.kernels) beside the JAX path and the numba peer.

Same work in all three: TeleportGrid-10x10 (K = 20 obstacles re-drawn after every step, T = 100,
alpha 0.1, gamma 0.95, epsilon 0.1), B agents x E episodes each, training only. Two obstacle
modes: ``distinct`` (the registered default, K distinct cells: obstacle_overlap=False; the
peer's ``distinct``, Floyd's algorithm over a bitset) and ``full`` (K independent draws that
may share a cell: obstacle_overlap=True, what benchmark_throughput.py's "full" rows and the
peer's ``full`` mode run). The kernel and the JAX path give the same results bit for bit
(tests/test_kernels.py; checked here on the metrics too); the peer uses its own random numbers.

Each rate is the best of ``--repeat`` timed calls after one untimed call (compilation); the
kernel's is the whole jitted call (the XLA program around the FFI call included).

    python experiments/benchmark_kernel.py [--batch 1024 8192] [--episodes 100] [--repeat 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import subprocess
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))

ALPHA, GAMMA, EPSILON, HORIZON, K = 0.1, 0.95, 0.1, 100, 20


def machine() -> str:
    try:
        out = subprocess.run(["lscpu"], capture_output=True, text=True).stdout
        model = next((line.split(":", 1)[1].strip() for line in out.splitlines() if line.startswith("Model name")),
                     platform.processor())
    except OSError:
        model = platform.processor()
    return f"{model}, {os.cpu_count()} logical CPUs"


def best_of(fn, repeat: int):
    fn()  # compile / warm up
    best, result = float("inf"), None
    for _ in range(repeat):
        t0 = time.perf_counter()
        result = fn()
        best = min(best, time.perf_counter() - t0)
    return best, result


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--batch", type=int, nargs="+", default=[1024, 8192])
    ap.add_argument("--episodes", type=int, default=100)
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--modes", nargs="+", default=["distinct", "full"], choices=["distinct", "full"])
    ap.add_argument("--threads", type=int, default=0, help="kernel threads (0: one per core)")
    ap.add_argument("--no-jax", action="store_true", help="skip the JAX path")
    args = ap.parse_args(argv)

    import jax

    import jaxqnav as jq
    from jaxqnav import kernels
    from jaxqnav.hparams import hparams_as_arrays

    print("command:", " ".join([os.path.basename(sys.executable)] + sys.argv))
    print("machine:", machine())
    print("load:", open("/proc/loadavg").read().split()[:3], "(1, 5, 15 min)")
    ok, why = kernels.available()
    print(f"kernel: {'available, isa ' + kernels.native_isa() if ok else 'UNAVAILABLE: ' + why}")
    try:
        import numba_peers as peers
    except ImportError:
        peers = None
    e = args.episodes
    print(f"\nTeleportGrid-10x10, K = {K}, T = {HORIZON}, E = {e} episodes; million agent-steps per second "
          f"(best of {args.repeat})")
    print(f"{'obstacles':>9} {'B':>7} {'kernel':>8} {'JAX':>8} {'peer':>8} {'kernel/JAX':>10} {'kernel/peer':>11}")
    for mode in args.modes:
        env, params = jq.make("TeleportGrid-10x10", obstacle_overlap=(mode == "full"))
        peer = peers.make_peer(10, 10, K, mode) if peers is not None else None
        for b in args.batch:
            hp = jq.HParams(alpha=ALPHA, gamma=GAMMA, epsilon=EPSILON, max_steps=HORIZON)
            keys = jax.random.split(jax.random.key(1), b)
            limits = np.full(b, e, np.int32)
            rates = {}
            if ok:
                hpa = hparams_as_arrays(hp)
                fn = jax.jit(lambda k, lim: kernels.run_agents_native(env, params, hpa, k, lim, num_episodes=e,
                                                                      threads=args.threads))
                dt, out = best_of(lambda: jax.block_until_ready(fn(keys, limits)), args.repeat)
                native_len = np.asarray(out.metrics["length"])
                rates["kernel"] = native_len.sum(dtype=np.int64) / dt
            if not args.no_jax:
                hps = jq.HParams(alpha=np.full(b, ALPHA, np.float32), gamma=GAMMA, epsilon=EPSILON, max_steps=HORIZON)
                dt, ref = best_of(lambda: jq.run_batch(env, params, hps, keys, e, keep_q=True, backend="jax"), args.repeat)
                rates["JAX"] = ref["length"].sum(dtype=np.int64) / dt
                if ok:
                    assert np.array_equal(native_len, ref["length"]), "kernel and JAX path differ"
            if peer is not None:
                states = peers.seeds(b, 1)
                dt, pout = best_of(lambda: peer(states, e, ALPHA, GAMMA, EPSILON, HORIZON), args.repeat)
                rates["peer"] = pout["length"].sum(dtype=np.int64) / dt
            cell = lambda k: f"{rates[k] / 1e6:8.1f}" if k in rates else f"{'-':>8}"
            ratio = lambda a, c: f"{rates[a] / rates[c]:.2f}x" if a in rates and c in rates else "-"
            print(f"{mode:>9} {b:>7} {cell('kernel')} {cell('JAX')} {cell('peer')} {ratio('kernel', 'JAX'):>10} "
                  f"{ratio('kernel', 'peer'):>11}", flush=True)
    print("load after:", open("/proc/loadavg").read().split()[:3])
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
