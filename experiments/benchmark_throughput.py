"""Throughput of the jaxqnav trainer (``jq.sweep``) beside the fastest numba peer we could write.

Work per agent-step (one environment step + one Q-learning update): ``TeleportGrid-HxW`` with K
obstacles re-drawn uniformly after every step (``TeleportGrid-10x10``: H = W = 10, K = 20),
epsilon-greedy 0.1 with uniform random tie-breaking, alpha 0.1, gamma 0.95, zero-initialised Q,
horizon T, automatic reset, E episodes per agent. Obstacle modes: ``full`` (every obstacle drawn)
and ``marginal`` (only "is the target blocked", exact in distribution for the cell observation).

The peer is ``experiments/numba_peers.py`` (a ``prange`` loop over agents, a per-agent
xoroshiro128+ generator, branch-free ties, a range test per obstacle word); its learning curves
are compared with jaxqnav's first (part ``curves``): same work, other random numbers, so they
must agree within sampling noise.

Parts (``--parts``, all by default):

* ``curves``: success per episode (mean over B agents) of jaxqnav and the peer on
  TeleportGrid-10x10, full and marginal; the largest |difference| / binomial standard error
  over the episodes must stay below ``Z_CURVE`` (and the pooled difference below ``Z_POOLED``).
  ``distinct`` obstacles are compared only if ``GridSpec`` has ``obstacle_overlap``.
* ``batch``: TeleportGrid-10x10 at each ``--batch`` size, full and marginal: jq.sweep vs peer.
* ``worlds``: TeleportGrid at each ``--sizes`` HxH with K = 0.2*H*W, full and marginal, at
  ``--world-batch`` agents: agent-steps/s of both and jaxqnav's bytes per agent beside its
  Q-table (peak RSS of a fresh process, and the planner's bound ``runner.bytes_per_agent``).
* ``robots``: PointRobot-Goal-30 (preset seed000, T 300), Q-learning and Watkins Q(lambda)
  lambda 0.7, at ``--robot-batch`` agents.
* ``profile``: where the time goes: the timed ``jq.sweep`` call of TeleportGrid-10x10 (full,
  marginal) and PointRobot-Goal-30 Q(lambda) at ``--profile-batch`` agents under JAX's profiler,
  time per XLA kernel with the kernel's ops and source functions read from XLA's optimised-HLO
  dump of the same program (``profile_kernels``), and per source function. Needs no numba.

Beside every jaxqnav rate: its share of a measured limit, the rate (agent-steps/s) at which JAX
alone produces the step's random words with ``jaxqnav.rng.stream_words`` in a jitted loop
(K + 3 words per agent-step in the full simulation: K layout words, the re-draw coin and the
two policy words; 3 in marginal mode; 2 for the point robot, whose step draws nothing).

Every jaxqnav rate is measured in a fresh subprocess (so its peak memory is its own), after a
first call that compiles. Usage:

  python experiments/benchmark_throughput.py [--quick] [--parts curves,batch,worlds,robots,profile]
      [--batch 1024,8192,131072,1000000] [--sizes 10,20,50,100] [--world-batch 2048]
"""

from __future__ import annotations

import argparse
import contextlib
import importlib.util
import json
import math
import os
import platform
import resource
import subprocess
import sys
import time

import numpy as np

ALPHA, GAMMA, EPSILON = 0.1, 0.95, 0.1
Z_CURVE = 4.5  # per-episode |z| bound: P(|Z| > 4.5) = 7e-6 per episode under agreement
Z_POOLED = 4.0  # pooled (all episodes) |z| bound
PARTS = ("curves", "batch", "worlds", "robots", "profile", "horizon", "hlo")
PROFILE_WORLDS = {"full": ("TeleportGrid", 10, "full"), "marginal": ("TeleportGrid", 10, "marginal"),
                  "robot": ("PointRobot-Goal-30", None, 0.7)}  # name -> (env, H = W, obstacles or lambda)
QUICK_B, QUICK_E = 128, 20  # one batch shape for every grid part of --quick: programs compile once


def _peers():
    path = os.path.join(os.path.dirname(os.path.abspath(__file__)), "numba_peers.py")
    spec = importlib.util.spec_from_file_location("numba_peers", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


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


def horizon(size: int) -> int:
    """T of an HxH world: 100 for 10x10, four shortest paths (4 * (2H - 2)) for larger ones."""
    return max(100, 4 * (2 * size - 2))


def n_obstacles(size: int) -> int:
    return 20 if size == 10 else int(0.2 * size * size)


def words_per_step(mode: str, k: int) -> int:
    return {"full": k + 3, "marginal": 3, "robot": 2}[mode]


# ----------------------------------------------------------------- jaxqnav
def _rss() -> int:
    with open("/proc/self/statm") as f:
        return int(f.read().split()[1]) * os.sysconf("SC_PAGE_SIZE")


def _grid_env(size: int, mode: str):
    import jaxqnav as jq

    spec = dict(height=size, width=size, n_obstacles=n_obstacles(size))
    if mode == "distinct":  # K distinct cells (the registered default, Floyd's algorithm)
        return jq.make("TeleportGrid-10x10", **spec, obstacle_sampling="full", obstacle_overlap=False)
    # the peer's "full" and "marginal": K independent draws that may share a cell
    return jq.make("TeleportGrid-10x10", **spec, obstacle_sampling=mode, obstacle_overlap=True)


def run_one(task: dict) -> dict:
    """One jaxqnav measurement (called in a fresh subprocess): two jq.sweep calls, the second timed."""
    import jax

    import jaxqnav as jq
    from jaxqnav.runner import bytes_per_agent

    batch, episodes = task["batch"], task["episodes"]
    if task["env"] == "PointRobot-Goal-30":
        env, params = jq.make("PointRobot-Goal-30")
        hp = jq.HParams.preset("seed000", max_steps=300, lam=task["lam"])
    else:
        env, params = _grid_env(task["size"], task["mode"])
        hp = jq.HParams(alpha=ALPHA, gamma=GAMMA, epsilon=EPSILON, max_steps=horizon(task["size"]))
    kwargs = dict(grid={"alpha": [hp.alpha]}, hp=hp, num_seeds=batch, num_episodes=episodes,
                  workers=task["workers"], progress=False, memory_budget=512 * 2**20,
                  greedy_success=False,  # training only, as the peer (no test phase)
                  backend=task.get("backend", "jax"))
    rss_start = _rss()
    t0 = time.perf_counter()
    jq.sweep(env, params, **kwargs)  # compile (and start the workers)
    warmup = time.perf_counter() - t0
    # part 'profile': the timed call under JAX's profiler
    traced = (jax.profiler.trace(task["trace_dir"], create_perfetto_trace=True) if task.get("trace_dir")
              else contextlib.nullcontext())
    t0 = time.perf_counter()
    with traced:
        ds = jq.sweep(env, params, **kwargs)
    elapsed = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss * 1024
    steps = int(ds["length"].values.sum(dtype=np.int64))
    out = dict(rate=steps / elapsed, steps=steps, seconds=elapsed, warmup=warmup,
               rss_per_agent=max(peak - rss_start, 0) / batch,
               bound_per_agent=bytes_per_agent(env, episodes, False, params=params),
               q_bytes=env.num_states * env.num_actions * 4)
    if task.get("curves"):
        out["success"] = ds["success"].values.reshape(batch, episodes).mean(axis=0).tolist()
    return out


def measure(task: dict, in_process: bool = False, timeout: float | None = None,
            env: dict | None = None) -> dict | None:
    """``run_one(task)`` in a fresh subprocess (None when it runs past ``timeout`` seconds), or in
    this process (``--quick``: programs compiled once are reused, peak memory is not measured)."""
    if in_process:
        out = run_one(task)
        out["rss_per_agent"] = float("nan")
        return out
    cmd = [sys.executable, os.path.abspath(__file__), "--one", json.dumps(task)]
    try:
        out = subprocess.run(cmd, capture_output=True, text=True, timeout=timeout,
                             env=None if env is None else {**os.environ, **env})
    except subprocess.TimeoutExpired:
        return None
    if out.returncode != 0:
        raise RuntimeError(f"measurement {task} failed:\n{out.stderr[-3000:]}")
    return json.loads(out.stdout.strip().splitlines()[-1])


# --------------------------------------------------------------- the limit
_LIMITS: dict = {}


def word_limit(n_words: int, quick: bool) -> float:
    """Agent-steps/s at which JAX alone produces ``n_words`` words per agent-step.

    A jitted ``fori_loop`` over steps; each step draws ``rng.stream_words(k0 + step, k1, n)`` for
    every agent (the trainer's word function) and XOR-folds them into a carried word, so nothing
    is dead code. Agents are sharded over the XLA host devices, as the trainer's are. For many
    words (n > 24) the same words are also drawn as one array axis (``rng.stream_word`` over
    ``arange(n)``, as the trainer's layout test does above ``LAYOUT_UNROLL_MAX`` obstacles), and
    the faster of the two forms is the limit (only the array form above 128 words).
    """
    if n_words in _LIMITS:
        return _LIMITS[n_words]
    import jax
    import jax.numpy as jnp
    from jax.sharding import NamedSharding, PartitionSpec

    from jaxqnav import rng

    devices = jax.devices()
    # enough agents per loop iteration that the loop's own overhead does not count
    batch = 2048 * len(devices) if quick else 65536
    steps = max(2, int((1e7 if quick else 1e9) / (batch * n_words)))
    mesh = jax.sharding.Mesh(np.array(devices), ("agents",))
    sharding = NamedSharding(mesh, PartitionSpec("agents"))

    def unrolled(k0, k1):
        words = rng.stream_words(k0, k1, n_words)
        folded = words[0]
        for w in words[1:]:
            folded = folded ^ w
        return folded

    def array_axis(k0, k1):
        words = rng.stream_word(k0[:, None], k1[:, None], jnp.arange(n_words))
        return jax.lax.reduce(words, np.uint32(0), jax.lax.bitwise_xor, (1,))

    k0 = jax.device_put(np.arange(batch, dtype=np.uint32) * np.uint32(2654435761), sharding)
    k1 = jax.device_put(np.full(batch, 12345, np.uint32), sharding)
    forms = ([unrolled] if n_words <= 128 else []) + ([array_axis] if n_words > 24 else [])
    rate = 0.0
    for draw in forms:
        @jax.jit
        def loop(k0, k1, draw=draw):
            body = lambda t, acc: acc ^ draw(k0 + t.astype(jnp.uint32), k1)
            return jax.lax.fori_loop(0, steps, body, jnp.zeros_like(k0))

        loop(k0, k1).block_until_ready()  # compile
        t0 = time.perf_counter()
        loop(k0 + np.uint32(1), k1).block_until_ready()
        rate = max(rate, batch * steps / (time.perf_counter() - t0))
    _LIMITS[n_words] = rate
    return rate


# ------------------------------------------------------------------ the peer
_PEERS: dict = {}


def make_peer(peers, size: int, k: int, mode: str):
    """The compiled peer of an HxH world with k obstacles (compiled once per process)."""
    if (size, k, mode) not in _PEERS:
        _PEERS[size, k, mode] = peers.make_peer(size, size, k, mode)
    return _PEERS[size, k, mode]


def peer_run(peers, size: int, mode: str, batch: int, episodes: int, seed: int = 1):
    """(agent-steps/s, metrics) of the numba peer, compiled first."""
    run = make_peer(peers, size, n_obstacles(size), mode)
    if run is None:
        return float("nan"), None
    states = peers.seeds(batch, seed)
    t0 = time.perf_counter()
    out = run(states, episodes, ALPHA, GAMMA, EPSILON, horizon(size))
    elapsed = time.perf_counter() - t0
    return float(out["length"].sum(dtype=np.int64)) / elapsed, out


def episodes_for(batch: int, mean_length: float, target_steps: float) -> int:
    return int(max(2, min(2000, target_steps / (batch * mean_length))))


# ------------------------------------------------------------------ parts
def part_curves(peers, args) -> bool:
    """Learning curves of jaxqnav and the peer on TeleportGrid-10x10 agree within sampling noise."""
    batch, episodes = (QUICK_B, QUICK_E) if args.quick else (args.curve_batch, args.curve_episodes)
    print(f"\n== same work: success per episode, mean over B = {batch:,} agents, {episodes} episodes, "
          f"TeleportGrid-10x10 ==")
    print(f"agreement: max over episodes of |p_jaxqnav - p_peer| / SE < {Z_CURVE} (SE = binomial standard "
          f"error sqrt(p(1-p) * 2/B), p the pooled mean of the episode), and the mean over all episodes "
          f"within {Z_POOLED} SE (SE from the per-agent means)")
    ok = True
    import jaxqnav as jq

    for mode in ("full", "marginal", "distinct"):
        if mode == "distinct":
            spec_fields = jq.GridSpec.__dataclass_fields__ if hasattr(jq, "GridSpec") else {}
            if "obstacle_overlap" not in spec_fields:
                print("distinct: NOT COMPARED (jaxqnav has no obstacle_overlap option on this branch; "
                      "the peer's distinct mode runs, unchecked)")
                continue
        k = 40 if args.broken_peer and mode == "full" else 20
        run = make_peer(peers, 10, k, mode)
        peer = run(peers.seeds(batch, 7), episodes, ALPHA, GAMMA, EPSILON, 100)
        ours = measure(dict(env="TeleportGrid", size=10, mode=mode, batch=batch, episodes=episodes, workers=0,
                            curves=True), in_process=args.quick)
        p_j = np.asarray(ours["success"])
        p_n = peer["success"].mean(axis=0)
        pooled = (p_j + p_n) / 2
        se = np.sqrt(np.maximum(pooled * (1 - pooled), 1.0 / batch) * 2 / batch)
        z = np.abs(p_j - p_n) / se
        agent_means = peer["success"].mean(axis=1)
        se_all = math.sqrt(2 * agent_means.var(ddof=1) / batch)
        z_all = abs(p_j.mean() - p_n.mean()) / max(se_all, 1e-12)
        agree = bool(z.max() < Z_CURVE and z_all < Z_POOLED)
        ok &= agree
        marks = ", ".join(f"e{e}: {p_j[e]:.3f}/{p_n[e]:.3f}" for e in sorted({0, episodes // 4, episodes // 2,
                                                                                 episodes - 1}))
        print(f"{mode}: jaxqnav/peer {marks}; mean {p_j.mean():.4f}/{p_n.mean():.4f}; max |z| {z.max():.2f} "
              f"(episode {int(z.argmax())}), pooled |z| {z_all:.2f}: {'agree' if agree else 'DISAGREE'}")
    return ok


_KERNEL_LIMITS: dict = {}


def kernel_word_limit(n_words: int, quick: bool) -> float:
    """Agent-steps/s at which the native kernel's own SIMD code produces ``n_words`` words per
    agent-step (``jaxqnav.kernels.word_rate``: the same words and XOR fold as ``word_limit``'s
    JAX loop, 65,536 agents on every core); 0 where the kernel is unavailable."""
    if n_words not in _KERNEL_LIMITS:
        from jaxqnav import kernels

        ok, _ = kernels.available()
        _KERNEL_LIMITS[n_words] = (0.0 if not ok else
                                   kernels.word_rate(n_words, agents=4096 if quick else 65536,
                                                     steps=4 if quick else None))
    return _KERNEL_LIMITS[n_words]


def _kernel_columns(backend: str, rate: float, kernel_limit: float) -> tuple[str, str]:
    """A row's kernel-limit columns: the kernel's word limit and the rate's share of it
    (native rows only)."""
    if backend != "native" or kernel_limit <= 0:
        return "-", "-"
    return f"{kernel_limit / 1e6:.1f}", _share(rate, kernel_limit).strip()


def _share(rate: float, limit: float) -> str:
    return f"{rate / limit:>7.1%}" if limit > 0 else "      -"


def _native_supports(size: int, mode: str) -> bool:
    """Whether jaxqnav's native kernel trains this world (else only the JAX path is measured)."""
    import jaxqnav as jq
    from jaxqnav import backends
    from jaxqnav.hparams import variant_of

    env, params = _grid_env(size, mode)
    hp = jq.HParams(alpha=ALPHA, gamma=GAMMA, epsilon=EPSILON, max_steps=horizon(size))
    return backends.native_unsupported(env, hp, variant_of(hp), params=params) is None


def _backends(size: int, mode: str, args) -> list[str]:
    wanted = [b for b in args.backends.split(",") if b]
    return [b for b in wanted if b == "jax" or _native_supports(size, mode)]


def part_batch(peers, args):
    batches = [QUICK_B] if args.quick else [int(b) for b in args.batch.split(",")]
    print("\n== TeleportGrid-10x10 (K = 20, T 100): jq.sweep vs the numba peer ==")
    print("limit: agent-steps/s at which JAX alone produces the step's words (K + 3 full, 3 marginal); "
          "'share' = jaxqnav / limit; kernel limit: the same words drawn by the native kernel's own SIMD code "
          "(jaxqnav.kernels.word_rate), and k-share = jaxqnav / kernel limit (native rows); backend: "
          "jq.sweep(backend=...), the JAX path or the native kernel (the same bits; measured where the kernel "
          "supports the world)")
    header = (f"{'obstacles':>9} {'backend':>7} {'B':>9} {'E':>5} {'jaxqnav M/s':>11} {'share':>7} {'peer M/s':>9} "
              f"{'ratio':>6} {'limit M/s':>9} {'kernel limit M/s':>16} {'k-share':>7} {'compile+1st s':>13} "
              f"{'RSS B/agent':>11}")
    print(header)
    rows = []
    for mode in ("full", "marginal"):
        limit = word_limit(words_per_step(mode, 20), args.quick)
        klimit = kernel_word_limit(words_per_step(mode, 20), args.quick)
        for b in batches:
            episodes = QUICK_E if args.quick else episodes_for(b, 60, args.steps)
            peer_rate, _ = peer_run(peers, 10, mode, b, episodes)
            for backend in _backends(10, mode, args):
                workers = 0 if (args.quick or b < 8192 or backend == "native") else "auto"
                ours = measure(dict(env="TeleportGrid", size=10, mode=mode, batch=b, episodes=episodes,
                                    workers=workers, backend=backend), in_process=args.quick)
                rows.append((mode, backend, b, ours["rate"], peer_rate))
                kl, ks = _kernel_columns(backend, ours["rate"], klimit)
                print(f"{mode:>9} {backend:>7} {b:>9,} {episodes:>5} {ours['rate'] / 1e6:>11.2f} "
                      f"{_share(ours['rate'], limit)} {peer_rate / 1e6:>9.2f} {ours['rate'] / peer_rate:>6.2f} "
                      f"{limit / 1e6:>9.1f} {kl:>16} {ks:>7} {ours['warmup']:>13.1f} "
                      f"{ours['rss_per_agent']:>11,.0f}", flush=True)
    return rows


def part_worlds(peers, args):
    sizes = [10] if args.quick else [int(s) for s in args.sizes.split(",")]
    batch = QUICK_B if args.quick else args.world_batch
    print(f"\n== larger worlds: TeleportGrid HxH, K = 0.2*H*W (20 at 10x10), T = max(100, 4(2H-2)), "
          f"B = {batch:,} ==")
    print("bytes/agent: peak RSS of the measuring process minus RSS after import, over B (outputs "
          "included), and runner.bytes_per_agent (the planner's bound); Q = the agent's Q-table")
    print(f"{'H=W':>4} {'K':>5} {'obstacles':>9} {'backend':>7} {'E':>4} {'jaxqnav M/s':>11} {'share':>7} "
          f"{'peer M/s':>9} {'ratio':>6} {'kernel limit M/s':>16} {'k-share':>7} {'RSS B/agent':>11} "
          f"{'bound B/agent':>13} {'Q bytes':>8} {'RSS/Q':>6} {'bound/Q':>7}")
    rows = []
    for size in sizes:
        k = n_obstacles(size)
        for mode in ("full", "marginal"):
            limit = word_limit(words_per_step(mode, k), args.quick)
            klimit = kernel_word_limit(words_per_step(mode, k), args.quick)
            mean_length = min(horizon(size), 6.0 * size)
            episodes = QUICK_E if args.quick else episodes_for(batch, mean_length, args.world_steps)
            peer_rate, _ = peer_run(peers, size, mode, batch, episodes)
            for backend in _backends(size, mode, args):
                ours = measure(dict(env="TeleportGrid", size=size, mode=mode, batch=batch, episodes=episodes,
                                    workers=0, backend=backend), in_process=args.quick, timeout=args.time_limit)
                rows.append((size, mode, backend, ours, peer_rate))
                if ours is None:
                    print(f"{size:>4} {k:>5} {mode:>9} {backend:>7} {episodes:>4} {'-':>11} {'-':>7} "
                          f"{peer_rate / 1e6:>9.2f} {'-':>6}  jaxqnav: compile + two calls did not finish in "
                          f"{args.time_limit:.0f} s", flush=True)
                    continue
                kl, ks = _kernel_columns(backend, ours["rate"], klimit)
                print(f"{size:>4} {k:>5} {mode:>9} {backend:>7} {episodes:>4} {ours['rate'] / 1e6:>11.2f} "
                      f"{_share(ours['rate'], limit)} {peer_rate / 1e6:>9.2f} {ours['rate'] / peer_rate:>6.2f} "
                      f"{kl:>16} {ks:>7} {ours['rss_per_agent']:>11,.0f} {ours['bound_per_agent']:>13,} {ours['q_bytes']:>8,} "
                      f"{ours['rss_per_agent'] / ours['q_bytes']:>6.2f} "
                      f"{ours['bound_per_agent'] / ours['q_bytes']:>7.2f}", flush=True)
    return rows


def part_robots(args):
    batch = 64 if args.quick else args.robot_batch
    print(f"\n== PointRobot-Goal-30 (preset seed000, T 300), B = {batch:,}; lambda 0 is Q-learning, 0.7 "
          f"Watkins Q(lambda) with replacing traces; no peer ==")
    print(f"{'lambda':>6} {'E':>3} {'jaxqnav M/s':>11} {'share':>7} {'limit M/s':>9} {'steps/episode':>13}")
    limit = word_limit(words_per_step("robot", 0), args.quick)
    for lam in ((0.7,) if args.quick else (0.0, 0.7)):  # --quick: one compile of the point robot
        episodes = 1 if args.quick else args.robot_episodes
        ours = measure(dict(env="PointRobot-Goal-30", batch=batch, episodes=episodes, lam=lam,
                            workers=0 if args.quick else "auto"), in_process=args.quick)
        print(f"{lam:>6.1f} {episodes:>3} {ours['rate'] / 1e6:>11.2f} {_share(ours['rate'], limit)} "
              f"{limit / 1e6:>9.1f} {ours['steps'] / (batch * episodes):>13.1f}", flush=True)


def part_horizon(args):
    """Sweeping the horizon T in one batch against running each T alone (jq.sweep, in this process)."""
    import jaxqnav as jq

    seeds, episodes = (16, 10) if args.quick else (512, 300)
    env, params = jq.make("TeleportGrid-10x10")
    horizons = [100, 200, 500, 1000]
    kwargs = dict(num_seeds=seeds, num_episodes=episodes, workers=0, progress=False, greedy_success=False)

    def timed(values):
        jq.sweep(env, params, grid={"max_steps": values}, **kwargs)  # compile
        t0 = time.perf_counter()
        jq.sweep(env, params, grid={"max_steps": values}, **kwargs)
        return time.perf_counter() - t0

    together = timed(horizons)
    alone = sum(timed([t]) for t in horizons)
    print(f"\n== horizon sweep T in (100, 200, 500, 1000), {seeds} seeds x {episodes} episodes each: one batch "
          f"{together:.2f} s, each T alone {alone:.2f} s in all, ratio {together / alone:.2f} ==")


# ------------------------------------------------------------------ profile
def _hlo_tables(path: str):
    """From an optimised HLO text dump: instruction -> (opcode, fused computation, stack frame, shape),
    fused computation -> [(opcode, stack frame)], and stack frame -> (file, function, line)."""
    import re

    files, funcs, locs, frames = {}, {}, {}, {}
    instr, comps, current, section = {}, {}, None, None
    table = {"FileNames": files, "FunctionNames": funcs, "FileLocations": locs, "StackFrames": frames}
    line_re = re.compile(r"^\s+(?:ROOT )?%([\w.\-]+) = (\S+?)(?:\{[\d,]*\})? .*?([\w-]+)\(")
    with open(path) as f:
        for line in f:
            stripped = line.rstrip("\n")
            if stripped in table:
                section = stripped
                continue
            if section and re.match(r"^\d+ ", stripped):
                key, value = stripped.split(" ", 1)
                table[section][int(key)] = value
                continue
            section = None
            head = re.match(r"^(?:ENTRY )?%([\w.\-]+) .*\{\s*$", stripped)
            if head:
                current = head.group(1)
                comps[current] = []
                continue
            m = line_re.match(stripped)
            if m and current is not None:
                frame = re.search(r"stack_frame_id=(\d+)", stripped)
                called = re.search(r"calls=%([\w.\-]+)", stripped)
                frame = int(frame.group(1)) if frame else 0
                instr[m.group(1)] = (m.group(3), called.group(1) if called else None, frame, m.group(2))
                comps[current].append((m.group(3), frame))

    def where(frame_id: int):
        if frame_id not in frames:
            return ("?", "?", 0)
        loc = int(re.search(r"file_location_id=(\d+)", frames[frame_id]).group(1))
        fields = dict(re.findall(r"(\w+)=(\d+)", locs[loc]))
        file = os.path.basename(files[int(fields["file_name_id"])].strip('"'))
        return (file, funcs[int(fields["function_name_id"])].strip('"'), int(fields["line"]))

    return instr, comps, where


def profile_kernels(trace_dir: str, dump_dir: str, module: str = "jit_per_device"):
    """Where the trainer's time goes: JAX's profiler trace (one event per executed XLA thunk,
    i.e. per fused kernel) summed per kernel, with each kernel's ops and source lines read from
    the optimised HLO that XLA dumped for the same program.

    Returns ``(kernels, functions, totals)``: per kernel (name, calls, microseconds, opcode
    counts, source functions), per source function (microseconds; a kernel's time is split
    over its ops equally), and totals: ``busy`` (the program's outermost thunks, per device
    thread, summed), ``kernels`` (leaf thunks) and their difference ``between`` (loop control and
    the gaps between kernels).
    """
    import collections
    import glob
    import gzip

    traces = sorted(glob.glob(os.path.join(trace_dir, "**", "perfetto_trace.json.gz"), recursive=True))
    with gzip.open(traces[-1]) as f:
        data = json.load(f)
    events = [e for e in (data["traceEvents"] if isinstance(data, dict) else data)
              if e.get("ph") == "X" and e.get("args", {}).get("hlo_module") == module]
    names = {e["name"] for e in events}
    texts = {}
    for p in glob.glob(os.path.join(dump_dir, f"*.{module}.cpu_after_optimizations.txt")):
        with open(p) as f:
            texts[p] = f.read()
    # the dumped module that holds every traced thunk (a program may be dumped more than once)
    path = max(texts, key=lambda p: sum(f"%{n} " in texts[p] for n in names))
    instr, comps, where = _hlo_tables(path)
    containers = ("while", "conditional", "call")

    def is_leaf(name):
        return instr.get(name, (name,))[0] not in containers and not name.startswith(containers)

    busy = 0.0
    by_thread = collections.defaultdict(list)
    for e in events:
        by_thread[e["tid"]].append(e)
    for evs in by_thread.values():
        evs.sort(key=lambda e: (e["ts"], -e["dur"]))
        end = -1.0
        for e in evs:  # outermost events: not inside the previous outermost one
            if e["ts"] >= end:
                busy += e["dur"]
                end = e["ts"] + e["dur"]
    calls, micros = collections.Counter(), collections.Counter()
    for e in events:
        if is_leaf(e["name"]):
            calls[e["name"]] += 1
            micros[e["name"]] += e["dur"]
    kernels, functions = [], collections.Counter()
    for name, us in micros.most_common():
        opcode, called, frame, shape = instr.get(name, ("?", None, 0, "?"))
        ops = [(op, fr) for op, fr in comps.get(called, [])
               if op not in ("parameter", "bitcast", "constant", "get-tuple-element", "tuple")] if called else []
        ops = ops or [(opcode, frame)]
        sources = collections.Counter()
        for _, fr in ops:
            file, func, _ = where(fr)
            sources[f"{file.removesuffix('.py')}.{func}"] += 1
        for src, n in sources.items():
            functions[src] += us * n / len(ops)
        kernels.append(dict(name=name, calls=calls[name], us=us, shape=shape,
                            ops=collections.Counter(op for op, _ in ops), sources=sources))
    total = sum(micros.values())
    return kernels, functions, dict(busy=busy, kernels=total, between=busy - total)


def part_profile(args):
    """A timed profile of jq.sweep's program: JAX's profiler, per XLA kernel and per source function."""
    import shutil
    import tempfile

    batch = QUICK_B if args.quick else args.profile_batch
    names = [w for w in args.profile_worlds.split(",") if w]
    worlds = [PROFILE_WORLDS[w] for w in names if not (args.quick and w == "robot")]
    print(f"\n== profile: where jq.sweep's time goes (JAX profiler trace of the timed call, B = {batch:,}, "
          f"one process, 2 XLA devices; the trace's own overhead is in the elapsed time, not in the shares) ==")
    print("kernel: one XLA thunk (a fused loop over the agents); share = its time / all kernels' time; "
          "'between' = time inside the program outside every kernel (loop control, dispatch)")
    for env_name, size, mode in worlds:
        work = tempfile.mkdtemp(prefix="jaxqnav_profile_")
        trace_dir, dump_dir = os.path.join(work, "trace"), os.path.join(work, "dump")
        if env_name == "PointRobot-Goal-30":
            task = dict(env=env_name, batch=batch, episodes=1, lam=mode, workers=0)
            label = f"PointRobot-Goal-30, Q(lambda {mode})"
        else:
            task = dict(env=env_name, size=size, mode=mode, batch=batch,
                        episodes=QUICK_E if args.quick else episodes_for(batch, 60, args.profile_steps), workers=0)
            label = f"TeleportGrid-{size}x{size} {mode}"
        flags = (f"{os.environ.get('XLA_FLAGS', '')} --xla_dump_to={dump_dir} --xla_dump_hlo_as_text "
                 f"--xla_dump_hlo_module_re=jit_per_device").strip()
        try:
            ours = measure({**task, "trace_dir": trace_dir}, env={"XLA_FLAGS": flags})
            kernels, functions, totals = profile_kernels(trace_dir, dump_dir)
        finally:
            shutil.rmtree(work, ignore_errors=True)
        busy = totals["busy"]
        print(f"\n-- {label}: {ours['steps']:,} agent-steps in {ours['seconds']:.2f} s under the profiler; "
              f"program busy {busy / 1e3:.0f} ms of device-thread time: kernels {totals['kernels'] / busy:.1%}, "
              f"between kernels {totals['between'] / busy:.1%}; {len(kernels)} kernels, "
              f"{sum(k['calls'] >= 0.99 * kernels[0]['calls'] for k in kernels)} of them called about as often as "
              f"the costliest ({kernels[0]['calls']:,} calls: every step of every tile)")
        print(f"{'share':>6} {'calls':>7} {'us/call':>8}  kernel: ops (source functions)")
        for k in kernels[:args.profile_top]:
            ops = ", ".join(f"{op} {n}" for op, n in k["ops"].most_common(4))
            src = ", ".join(s for s, _ in k["sources"].most_common(3))
            print(f"{k['us'] / totals['kernels']:>6.1%} {k['calls']:>7} {k['us'] / k['calls']:>8.1f}  "
                  f"{k['name']} -> {k['shape']}: {ops} ({src})")
        print("by source function (a kernel's time split over its ops):")
        for src, us in functions.most_common(args.profile_top):
            print(f"{us / totals['kernels']:>6.1%}  {src}")


def part_hlo(args):
    """Static op counts of the optimised HLO of ``jq.train``'s program (one step per loop iteration).

    Not a timing profile: it counts the u32 multiplies (three per ``stream_words`` word, two per
    ``mix32``), xors, compares and all ops, to show how the program grows with K.
    """
    import collections
    import re

    import jax

    import jaxqnav as jq
    from jaxqnav import training
    from jaxqnav.hparams import hparams_as_arrays, variant_of

    worlds = [(10, "full"), (10, "marginal")] + ([] if args.quick else [(20, "full")])
    print("\n== HLO op counts of jq.train's compiled program (block_steps 1: one step per loop iteration; "
          "'step' = the while loop's body and what it calls, 'all' = the whole program) ==")
    print(f"{'world':>20} {'step u32 mul':>12} {'step compare':>12} {'step ops':>8} {'all u32 mul':>11} "
          f"{'all ops':>8} {'compile s':>9}")
    pattern = re.compile(r"=\s*(\w+)\[[^\]]*\]\S*\s+([\w-]+)\(")
    for size, mode in worlds:
        env, params = _grid_env(size, mode)
        hp = jq.HParams(alpha=ALPHA, gamma=GAMMA, epsilon=EPSILON, max_steps=100)
        fn = training._compiled_train(env, 2, variant_of(hp), 1)
        t0 = time.perf_counter()
        text = fn.lower(params, hparams_as_arrays(hp), jax.random.key(0)).compile().as_text()
        seconds = time.perf_counter() - t0
        computations, current = {}, None
        for line in text.splitlines():
            head = re.match(r"^(?:ENTRY )?%?([\w.\-]+) .*\{\s*$", line)
            if head and not line.startswith(" "):
                current = head.group(1)
                computations[current] = []
            elif current is not None:
                computations[current].append(line)

        def reachable(name, seen):
            if name in seen or name not in computations:
                return seen
            seen.add(name)
            for line in computations[name]:
                for group in re.findall(r"(?:calls|body|condition|to_apply)=\{?([^,}\s]+(?:,\s*%[\w.\-]+)*)", line):
                    for callee in group.split(","):
                        reachable(callee.strip().lstrip("%"), seen)
            return seen

        def count(names):
            counts = collections.Counter()
            for name in names:
                for line in computations[name]:
                    m = pattern.search(line)
                    if m:
                        counts[m.group(1), m.group(2)] += 1
            return counts

        bodies = {b for lines in computations.values() for line in lines for b in re.findall(r"body=%?([\w.\-]+)", line)}
        step = count(set().union(*(reachable(b, set()) for b in bodies)))
        whole = count(computations)
        print(f"{f'{size}x{size} K {n_obstacles(size)} {mode}':>20} {step['u32', 'multiply']:>12} "
              f"{sum(v for (_, op), v in step.items() if op == 'compare'):>12} {sum(step.values()):>8} "
              f"{whole['u32', 'multiply']:>11} {sum(whole.values()):>8} {seconds:>9.1f}", flush=True)


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--quick", action="store_true", help="every part at toy sizes (the test suite)")
    parser.add_argument("--parts", default=",".join(PARTS[:5]),
                        help=f"comma-separated, of {PARTS} (the extras 'horizon' and 'hlo' run only when named)")
    parser.add_argument("--batch", default="1024,8192,131072,1000000", help="B of part 'batch'")
    parser.add_argument("--steps", type=float, default=3e7, help="agent-steps per measurement of 'batch'")
    parser.add_argument("--sizes", default="10,20,50,100", help="H = W of part 'worlds'")
    parser.add_argument("--world-batch", type=int, default=2048, help="B of part 'worlds'")
    parser.add_argument("--world-steps", type=float, default=1e7, help="agent-steps per measurement of 'worlds'")
    parser.add_argument("--time-limit", type=float, default=90.0,
                        help="seconds a 'worlds' measurement of jaxqnav may take (compile included)")
    parser.add_argument("--robot-batch", type=int, default=8192, help="B of part 'robots'")
    parser.add_argument("--robot-episodes", type=int, default=3, help="E of part 'robots'")
    parser.add_argument("--curve-batch", type=int, default=4096, help="B of part 'curves'")
    parser.add_argument("--curve-episodes", type=int, default=200, help="E of part 'curves'")
    parser.add_argument("--broken-peer", action="store_true",
                        help="give the full-mode peer 40 obstacles instead of 20 in 'curves' (the check must fail)")
    parser.add_argument("--profile-batch", type=int, default=8192, help="B of part 'profile'")
    parser.add_argument("--profile-steps", type=float, default=1e7, help="agent-steps per grid profile")
    parser.add_argument("--profile-worlds", default="full,marginal,robot",
                        help="worlds of part 'profile': TeleportGrid-10x10 full, marginal, PointRobot-Goal-30 Q(lambda)")
    parser.add_argument("--profile-top", type=int, default=12, help="rows per table of part 'profile'")
    parser.add_argument("--backends", default="jax,native",
                        help="jaxqnav trainers measured in parts 'batch' and 'worlds' (native only where it "
                             "supports the world)")
    parser.add_argument("--one", help=argparse.SUPPRESS)
    args = parser.parse_args(argv)
    parts = [p for p in args.parts.split(",") if p]
    bad = [p for p in parts if p not in PARTS]
    if bad:
        print(f"--parts: unknown part {bad[0]!r}; valid: {', '.join(PARTS)}", file=sys.stderr)
        return 2
    bad = [w for w in args.profile_worlds.split(",") if w and w not in PROFILE_WORLDS]
    if bad:
        print(f"--profile-worlds: unknown world {bad[0]!r}; valid: {', '.join(PROFILE_WORLDS)}", file=sys.stderr)
        return 2
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.one is not None:  # a subprocess measurement
        print(json.dumps(run_one(json.loads(args.one))))
        return 0

    import jax

    import jaxqnav as jq

    peers = _peers()
    print(f"command: {' '.join([os.path.basename(sys.executable)] + (sys.argv if argv is None else ['benchmark_throughput.py'] + list(argv)))}")
    print(f"machine: {machine()}")
    try:
        import numba
        nb_version = numba.__version__
    except ImportError:
        nb_version = None
    print(f"jax {jax.__version__}, jaxqnav {jq.__version__}, numba {nb_version or 'not installed'}, "
          f"{len(jax.devices())} {jax.default_backend()} device(s); epsilon {EPSILON}, alpha {ALPHA}, gamma {GAMMA}")
    if nb_version is None:
        print("numba not installed (pip install '.[bench]'): no peer, nothing compared")
        parts = [p for p in parts if p in ("robots", "profile")]
    ok = True
    if "curves" in parts:
        ok = part_curves(peers, args)
    if "batch" in parts:
        part_batch(peers, args)
    if "worlds" in parts:
        part_worlds(peers, args)
    if "robots" in parts:
        part_robots(args)
    if "profile" in parts:
        part_profile(args)
    if "horizon" in parts:
        part_horizon(args)
    if "hlo" in parts:
        part_hlo(args)
    if not ok:
        print("the peer's learning curves DISAGREE with jaxqnav's: its rates are not of the same work")
    return 0 if ok else 1


if __name__ == "__main__":
    raise SystemExit(main())
