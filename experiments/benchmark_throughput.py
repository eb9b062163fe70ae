"""Throughput of the jaxqnav trainer on TeleportGrid-10x10, beside compiled peers.

Workload (one agent-step = one environment step + one Q-learning update):
TeleportGrid-10x10 (20 obstacles re-drawn uniformly after every step),
epsilon-greedy 0.1 with random tie-breaking, alpha 0.1, gamma 0.95, horizon
T = 100, zero-initialised Q, automatic reset, E episodes per agent. Obstacle
modes: ``full`` (every obstacle drawn, independently: ``obstacle_overlap=True``,
the peers' model) and ``marginal`` (only "is the target blocked", exact in
distribution for this world), and ``distinct`` / ``marginal_distinct``, the
same with the 20 obstacles on 20 distinct cells (``obstacle_overlap=False``,
the registered default; no peer).

Peers: a numba loop (``prange`` over agents, each agent with its own
counter-based generator: the ``bench`` extra), and a vectorised NumPy
implementation. For each batch size B the script prints agent-steps/s of
jaxqnav in this process (one XLA device per core) and on one pinned worker
process per core, the compile time, the peak memory per agent, and the
ratio of jaxqnav's best to numba's; then the cost of sweeping the horizon T
in one batch against running each T alone.

Every jaxqnav measurement runs in a fresh subprocess, so its peak memory is
its own: bytes/agent = (peak RSS - RSS after importing jaxqnav) / B, which
includes the outputs (per-episode metrics) and, for small B, the fixed cost
of compiling.

Usage:
  python experiments/benchmark_throughput.py [--batch 1,64,1024,8192,32768,1000000] [--quick]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

H = W = 10
K = 20
A = 4
GOAL = H * W - 1
N_FREE = H * W - 2


def machine() -> str:
    cpu = platform.processor() or "cpu"
    try:
        with open("/proc/cpuinfo") as f:
            for line in f:
                if line.startswith("model name"):
                    cpu = line.split(":", 1)[1].strip()
                    break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}"


def episodes_for(batch: int, quick: bool) -> int:
    """Episodes per agent so that a run is a few seconds (toy sizes if quick)."""
    target = 2e6 if quick else 1e8
    return int(max(5, min(2000, target / (batch * 60))))


# ----------------------------------------------------------------- jaxqnav
def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


# mode -> (obstacle_sampling, obstacle_overlap)
MODES = {"full": ("full", True), "marginal": ("marginal", True), "distinct": ("full", False),
         "marginal_distinct": ("marginal", False)}
ROBOT_HPARAMS = {"PointRobot-Lidar": ("seed001_softmax", {}),
                 "PointRobot-Goal-30": ("seed000", {"max_steps": 300})}


def run_one(batch: int, episodes: int, mode: str, workers: int, env_name: str = "TeleportGrid-10x10",
            lam: float = 0.0) -> dict:
    """One measurement (called in a fresh subprocess)."""
    import jax

    import jaxqnav as jq

    if env_name in ROBOT_HPARAMS:
        env, params = jq.make(env_name)
        preset, overrides = ROBOT_HPARAMS[env_name]
        hp = jq.HParams.preset(preset, **overrides, lam=lam)
    else:
        sampling, overlap = MODES[mode]
        env, params = jq.make(env_name, obstacle_sampling=sampling, obstacle_overlap=overlap)
        hp = jq.HParams(alpha=0.1, gamma=0.95, epsilon=0.1, max_steps=100)
    rss_start = _rss()
    stacked = jq.HParams(**{f: np.full(batch, getattr(hp, f)) for f in hp.__dataclass_fields__})
    keys = jax.vmap(lambda s: jq.seed_key(jax.random.key(0), s))(np.arange(batch))
    budget = 512 * 2**20  # chunks of at most 512 MiB of working memory
    kwargs = dict(keep_q=False, memory_budget=budget, workers=workers)
    t0 = time.perf_counter()
    jq.run_batch(env, params, stacked, keys, episodes, **kwargs)  # compile (and start the workers)
    warmup = time.perf_counter() - t0
    t0 = time.perf_counter()
    out = jq.run_batch(env, params, stacked, keys, episodes, **kwargs)
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    steps = int(out["length"].sum(dtype=np.int64))
    return dict(rate=steps / elapsed, steps=steps, seconds=elapsed, warmup=warmup,
                bytes_per_agent=max(peak - rss_start, 0) / batch)


def measure_subprocess(batch: int, episodes: int, mode: str, workers: int, env_name: str = "TeleportGrid-10x10",
                       lam: float = 0.0) -> dict:
    cmd = [sys.executable, __file__, "--one", str(batch), "--episodes", str(episodes), "--mode", mode,
           "--workers", str(workers), "--env", env_name, "--lam", str(lam)]
    out = subprocess.run(cmd, capture_output=True, text=True, check=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def compile_seconds() -> float:
    """Compile time of a sweep's program (first call minus second call)."""
    import jax

    import jaxqnav as jq

    env, params = jq.make("TeleportGrid-10x10")
    kwargs = dict(grid={"alpha": [0.1, 0.5], "gamma": [0.9, 0.99]}, num_seeds=64, num_episodes=20, workers=0)
    t0 = time.perf_counter()
    jq.sweep(env, params, key=jax.random.key(1), **kwargs)
    first = time.perf_counter() - t0
    t0 = time.perf_counter()
    jq.sweep(env, params, key=jax.random.key(1), **kwargs)
    return first - (time.perf_counter() - t0)


# ------------------------------------------------------------- numba peer
def numba_peer():
    """The same work as a numba ``prange`` loop, or None without numba."""
    try:
        import numba as nb
    except ImportError:
        return None
    u32 = np.uint32
    p_block = 1.0 - (1.0 - 1.0 / N_FREE) ** K
    block_threshold = u32(int(p_block * 2**32))

    @nb.njit(inline="always")
    def mix32(x):
        x = u32(x)
        x = x ^ (x >> u32(16))
        x = u32(x * u32(0x21F0AAAD))
        x = x ^ (x >> u32(15))
        x = u32(x * u32(0x735A2D97))
        x = x ^ (x >> u32(15))
        return u32(x)

    @nb.njit(inline="always")
    def uindex(u, n):
        return np.int64((np.uint64(u) * np.uint64(n)) >> np.uint64(32))

    @nb.njit(parallel=True, fastmath=True, error_model="numpy")
    def run(batch, episodes, alpha, gamma, eps, horizon, marginal):
        steps = np.zeros(batch, np.int64)
        for b in nb.prange(batch):
            q = np.zeros((H * W, A), np.float32)
            key = mix32(u32(u32(b) * u32(0x9E3779B9)) + u32(12345))
            ctr = u32(0)
            s = 0
            t = 0
            e = 0
            n = 0
            while e < episodes:
                base = mix32(key ^ mix32(ctr))
                ctr = u32(ctr + u32(1))
                u0 = mix32(u32(base + u32(1)))
                u1 = mix32(u32(base + u32(2)))
                m = q[s, 0]
                for j in range(1, A):
                    if q[s, j] > m:
                        m = q[s, j]
                if (u0 >> u32(8)) * (1.0 / 16777216.0) < eps:
                    a = uindex(u1, A)
                else:
                    cnt = 0
                    for j in range(A):
                        if q[s, j] == m:
                            cnt += 1
                    k = uindex(u1, cnt)
                    a = 0
                    for j in range(A):
                        if q[s, j] == m:
                            if k == 0:
                                a = j
                                break
                            k -= 1
                r = s // W
                c = s % W
                if a == 0:
                    r -= 1
                elif a == 1:
                    r += 1
                elif a == 2:
                    c -= 1
                else:
                    c += 1
                blocked = r < 0 or r >= H or c < 0 or c >= W
                target = r * W + c
                if not blocked and target != GOAL:
                    if marginal:
                        blocked = mix32(u32(base + u32(3))) < block_threshold
                    else:
                        lo = min(s, GOAL)
                        hi = max(s, GOAL)
                        jt = target - (target > lo) - (target > hi)
                        hit = 0
                        for i in range(K):
                            u = mix32(u32(base + u32(u32(3 + i) * u32(0x9E3779B9))))
                            hit |= uindex(u, N_FREE) == jt
                        blocked = hit != 0
                s2 = s if blocked else target
                term = s2 == GOAL
                reward = -0.1 if blocked else (-0.01 + (1.0 if term else 0.0))
                mx = q[s2, 0]
                for j in range(1, A):
                    mx = max(mx, q[s2, j])
                td = reward + (0.0 if term else gamma * mx) - q[s, a]
                q[s, a] += np.float32(alpha * td)
                t += 1
                n += 1
                s = s2
                if term or t >= horizon:
                    e += 1
                    s = 0
                    t = 0
            steps[b] = n
        return steps

    run(64, 3, 0.1, 0.95, 0.1, 100, False)
    run(64, 3, 0.1, 0.95, 0.1, 100, True)
    return run


def bench_numba(run, batch: int, episodes: int, mode: str) -> float:
    t0 = time.perf_counter()
    steps = run(batch, episodes, 0.1, 0.95, 0.1, 100, mode == "marginal")
    return float(steps.sum()) / (time.perf_counter() - t0)


# ----------------------------------------------------------- NumPy peer
def bench_numpy(batch: int, seconds: float, seed: int = 0) -> float:
    """The same work, vectorised over agents in NumPy (full simulation)."""
    rng = np.random.default_rng(seed)
    q = np.zeros((batch, H * W, A), np.float32)
    agents = np.arange(batch)
    moves = np.array([[-1, 0], [1, 0], [0, -1], [0, 1]])
    pos = np.zeros(batch, np.int64)
    t = np.zeros(batch, np.int64)
    t0 = time.perf_counter()
    steps = 0
    while time.perf_counter() - t0 < seconds:
        steps += 1
        qs = q[agents, pos]
        ties = qs == qs.max(axis=1, keepdims=True)
        greedy = np.argmax(np.where(ties, rng.random((batch, A), np.float32), -1.0), axis=1)
        a = np.where(rng.random(batch) < 0.1, rng.integers(A, size=batch), greedy)
        r = pos // W + moves[a, 0]
        c = pos % W + moves[a, 1]
        off = (r < 0) | (r >= H) | (c < 0) | (c >= W)
        target = np.clip(r, 0, H - 1) * W + np.clip(c, 0, W - 1)
        j = rng.integers(N_FREE, size=(batch, K))
        lo = np.minimum(pos, GOAL)[:, None]
        hi = np.maximum(pos, GOAL)[:, None]
        cells = j + (j >= lo)
        cells = cells + (cells >= hi)
        collision = off | ((cells == target[:, None]).any(axis=1) & (target != GOAL))
        new = np.where(collision, pos, target)
        success = new == GOAL
        reward = np.where(collision, -0.1, -0.01 + np.where(success, 1.0, 0.0))
        boot = np.where(success, 0.0, 0.95 * q[agents, new].max(axis=1))
        q[agents, pos, a] += 0.1 * (reward + boot - q[agents, pos, a])
        t += 1
        done = success | (t >= 100)
        pos = np.where(done, 0, new)
        t = np.where(done, 0, t)
    return batch * steps / (time.perf_counter() - t0)


# ------------------------------------------------------------- T sweep
def bench_horizon_sweep(seeds: int, episodes: int):
    import jaxqnav as jq

    env, params = jq.make("TeleportGrid-10x10")
    horizons = [100, 200, 500, 1000]
    kwargs = dict(num_seeds=seeds, num_episodes=episodes, workers=0)
    jq.sweep(env, params, grid={"max_steps": horizons}, **kwargs)  # compile
    t0 = time.perf_counter()
    jq.sweep(env, params, grid={"max_steps": horizons}, **kwargs)
    together = time.perf_counter() - t0
    alone = 0.0
    for horizon in horizons:
        jq.sweep(env, params, grid={"max_steps": [horizon]}, **kwargs)  # compile
        t0 = time.perf_counter()
        jq.sweep(env, params, grid={"max_steps": [horizon]}, **kwargs)
        alone += time.perf_counter() - t0
    return together, alone


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--batch", default="1,64,1024,8192,32768,131072,1000000",
                        help="comma-separated batch sizes B")
    parser.add_argument("--modes", default="full,marginal,distinct",
                        help=f"obstacle modes to measure, of {sorted(MODES)}")
    parser.add_argument("--quick", action="store_true", help="toy sizes (for the test suite)")
    parser.add_argument("--one", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--episodes", type=int, help=argparse.SUPPRESS)
    parser.add_argument("--mode", default="full", help=argparse.SUPPRESS)
    parser.add_argument("--workers", type=int, default=0, help=argparse.SUPPRESS)
    parser.add_argument("--env", default="TeleportGrid-10x10", help=argparse.SUPPRESS)
    parser.add_argument("--lam", type=float, default=0.0, help=argparse.SUPPRESS)
    parser.add_argument("--robots", default="PointRobot-Lidar,PointRobot-Goal-30",
                        help="point-robot envs to measure at B = 1,024 and 8,192 ('' for none)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.one is not None:  # a subprocess measurement
        print(json.dumps(run_one(args.one, args.episodes, args.mode, args.workers, args.env, args.lam)))
        return 0
    batches = [int(b) for b in args.batch.split(",")]
    modes = args.modes.split(",")
    if args.quick:
        batches = [b for b in batches if b <= 1024][:2] or [64]
        modes = modes[:1]

    import jax

    import jaxqnav as jq
    from jaxqnav._devices import usable_cores

    cores = usable_cores()
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"machine: {machine()}")
    print(f"jax {jax.__version__}, jaxqnav {jq.__version__}, {len(jax.devices())} {jax.default_backend()} "
          f"device(s); TeleportGrid-10x10, K=20, eps 0.1, alpha 0.1, gamma 0.95, T 100; Q table 1600 bytes/agent")
    peer = None if args.quick else numba_peer()
    if peer is None and not args.quick:
        print("numba not installed (pip install '.[bench]'): no numba column")
    print(f"compile time of a sweep: {compile_seconds():.2f} s")
    header = (f"{'mode':>8} {'B':>8} {'E':>5} {'in-process M/s':>15} {'workers M/s':>12} {'bytes/agent':>12} "
              f"{'numba M/s':>10} {'numpy M/s':>10} {'jaxqnav/numba':>14}")
    print(header)
    for mode in modes:
        for b in batches:
            episodes = episodes_for(b, args.quick)
            local = measure_subprocess(b, episodes, mode, 0)
            pool = measure_subprocess(b, episodes, mode, cores) if (cores > 1 and not args.quick and b >= 1024) \
                else None
            nb_rate = bench_numba(peer, b, episodes, mode) if (peer is not None and MODES[mode][1]) \
                else float("nan")
            np_rate = bench_numpy(b, 0.3 if args.quick else 1.5) if (mode == "full" and b <= 131072) \
                else float("nan")
            best = max(local["rate"], pool["rate"] if pool else 0.0)
            memory = min(local["bytes_per_agent"], pool["bytes_per_agent"] if pool else np.inf)
            print(f"{mode:>8} {b:>8} {episodes:>5} {local['rate'] / 1e6:>15.2f} "
                  f"{(pool['rate'] / 1e6 if pool else float('nan')):>12.2f} {memory:>12.0f} "
                  f"{nb_rate / 1e6:>10.2f} {np_rate / 1e6:>10.2f} {best / nb_rate:>14.2f}", flush=True)
    robots = [r for r in args.robots.split(",") if r][:1 if args.quick else None]
    if robots:
        print("point robots (presets seed001_softmax / seed000 with T 300; lambda 0 is Q-learning, "
              "0.7 Watkins Q(lambda) with replacing traces):")
        print(f"{'env':>20} {'lambda':>6} {'B':>6} {'E':>4} {'in-process M/s':>15} {'workers M/s':>12} "
              f"{'mean steps/episode':>19}")
        for name in robots:
            for lam in ((0.0,) if args.quick else (0.0, 0.7)):
                for b in ([64] if args.quick else [1024, 8192]):
                    episodes = 2 if args.quick else max(2, int(3e7 / (b * 250)))
                    local = measure_subprocess(b, episodes, "full", 0, name, lam)
                    pool = measure_subprocess(b, episodes, "full", cores, name, lam) if (
                        cores > 1 and not args.quick) else None
                    print(f"{name:>20} {lam:>6.1f} {b:>6} {episodes:>4} {local['rate'] / 1e6:>15.2f} "
                          f"{(pool['rate'] / 1e6 if pool else float('nan')):>12.2f} "
                          f"{local['steps'] / (b * episodes):>19.1f}", flush=True)
    seeds, episodes = (16, 20) if args.quick else (512, 300)
    together, alone = bench_horizon_sweep(seeds, episodes)
    print(f"horizon sweep T in (100, 200, 500, 1000), {seeds} seeds x {episodes} episodes each: "
          f"one batch {together:.2f} s, each T alone {alone:.2f} s in all, ratio {together / alone:.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
