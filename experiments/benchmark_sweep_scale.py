"""A sweep at scale: time and peak memory of a persisted sweep, and the cost of resuming it.

Default workload (the scale issue's target): ``TeleportGrid-10x10``, 10 alpha
x 10 gamma x 10 epsilon x 1,000 seeds = 1,000,000 agents x 100 episodes
(T 100), run with ``jaxqnav sweep --out DIR`` in a subprocess whose whole
process tree (worker processes included) has its resident memory sampled
every 0.1 s.

Resume overhead: the same sweep is run (1) uninterrupted and (2) killed with
SIGKILL once half of its chunks are on disk, then resumed with the same
command. The overhead is ``(killed run + resumed run) - uninterrupted run``
(process start, compile, checking the finished chunks, and the part of the
chunks in flight at the kill that is lost), as a fraction of the
uninterrupted time. It is measured on a smaller sweep (``--resume-seeds``)
to keep the benchmark short.

Usage::

    python experiments/benchmark_sweep_scale.py            # the 1M-agent sweep + resume overhead
    python experiments/benchmark_sweep_scale.py --quick    # toy sizes (the test suite)
"""

from __future__ import annotations

import argparse
import os
import platform
import shutil
import signal
import subprocess
import sys
import tempfile
import time

ALPHA = "0.05,0.1,0.2,0.3,0.4,0.5,0.6,0.7,0.8,0.9"
GAMMA = "0.5,0.6,0.7,0.8,0.85,0.9,0.93,0.95,0.97,0.99"
EPSILON = "0.01,0.05,0.1,0.15,0.2,0.3,0.4,0.5,0.6,0.7"


def _children(pid: int) -> list[int]:
    kids: dict[int, list[int]] = {}
    for name in os.listdir("/proc"):
        if name.isdigit():
            try:
                with open(f"/proc/{name}/stat") as f:
                    ppid = int(f.read().rsplit(")", 1)[1].split()[1])
                kids.setdefault(ppid, []).append(int(name))
            except (OSError, IndexError, ValueError):
                pass
    out, todo = [], [pid]
    while todo:
        p = todo.pop()
        out.append(p)
        todo += kids.get(p, [])
    return out


def _rss(pid: int) -> int:
    try:
        with open(f"/proc/{pid}/status") as f:
            for line in f:
                if line.startswith("VmRSS:"):
                    return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def run_sampled(cmd: list[str], kill_when=None) -> tuple[float, int, int]:
    """Run ``cmd``; return (wall seconds, peak RSS of its process tree in
    bytes, return code). ``kill_when()`` true: SIGKILL the tree."""
    t0 = time.perf_counter()
    proc = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    peak = 0
    while proc.poll() is None:
        tree = _children(proc.pid) if os.path.isdir("/proc") else [proc.pid]
        peak = max(peak, sum(_rss(p) for p in tree))
        if kill_when is not None and kill_when():
            for p in reversed(tree):
                try:
                    os.kill(p, signal.SIGKILL)
                except OSError:
                    pass
            proc.wait()
            break
        time.sleep(0.1)
    err = proc.stderr.read() if proc.stderr else ""
    if proc.returncode not in (0, -signal.SIGKILL):
        raise RuntimeError(f"{' '.join(cmd)} failed ({proc.returncode}): {err[-2000:]}")
    return time.perf_counter() - t0, peak, proc.returncode


def sweep_command(out: str, seeds: int, episodes: int, chunk_agents: int | None = None) -> list[str]:
    code = "import sys; from jaxqnav.cli import main; sys.exit(main(sys.argv[1:]))"
    cmd = [sys.executable, "-c", code, "sweep", "--alpha", ALPHA, "--gamma", GAMMA, "--epsilon", EPSILON,
           "--max-steps", "100", "--seeds", str(seeds), "--episodes", str(episodes), "--out", out, "--quiet"]
    if chunk_agents:
        cmd += ["--chunk-agents", str(chunk_agents)]
    return cmd


def _done_chunks(out: str) -> int:
    folder = os.path.join(out, "chunks")
    return len([n for n in os.listdir(folder) if n.endswith(".sha256")]) if os.path.isdir(folder) else 0


def machine() -> str:
    cpu = platform.processor() or platform.machine()
    try:
        with open("/proc/cpuinfo") as f:
            names = [line.split(":", 1)[1].strip() for line in f if line.startswith("model name")]
        cpu = names[0] if names else cpu
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, {platform.system()} {platform.machine()}"


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--seeds", type=int, default=1000, help="seeds per configuration (1,000 configurations)")
    parser.add_argument("--episodes", type=int, default=100, help="episodes per agent")
    parser.add_argument("--resume-seeds", dest="resume_seeds", type=int, default=100,
                        help="seeds per configuration of the resume-overhead sweep")
    parser.add_argument("--quick", action="store_true", help="toy sizes (for the test suite)")
    parser.add_argument("--out", default=None, help="scratch folder (default: a temporary one, removed)")
    args = parser.parse_args(argv)
    from jaxqnav import use_cpu_cores

    use_cpu_cores()  # one JAX CPU device per core, before any JAX work
    if args.quick:
        args.seeds, args.episodes, args.resume_seeds = 2, 5, 2
    scratch = args.out or tempfile.mkdtemp(prefix="jaxqnav-scale-")
    os.makedirs(scratch, exist_ok=True)
    print(f"command: {' '.join([os.path.basename(sys.executable)] + sys.argv)}")
    print(f"machine: {machine()}")
    try:
        import jax

        import jaxqnav as jq

        agents = 1000 * args.seeds
        out = os.path.join(scratch, "scale")
        shutil.rmtree(out, ignore_errors=True)
        wall, peak, _ = run_sampled(sweep_command(out, args.seeds, args.episodes))
        ds = jq.load(out)
        steps = int(ds["length"].sum(dtype="int64"))
        print(f"jax {jax.__version__}, jaxqnav {jq.__version__}; TeleportGrid-10x10, 10 alpha x 10 gamma x "
              f"10 epsilon x {args.seeds} seeds = {agents:,} agents x {args.episodes} episodes, T 100")
        print(f"sweep: {wall:.1f} s wall (process start, compile, writing chunks and sweep.nc included), "
              f"{steps:,} agent-steps ({steps / wall / 1e6:.1f} M/s overall), peak RSS of the process tree "
              f"{peak / 2**30:.2f} GiB ({peak / agents:.0f} bytes/agent)")
        del ds

        # Resume overhead on a sweep of 16 chunks.
        seeds = args.resume_seeds
        chunk = max(1, 1000 * seeds // 16)
        ref = os.path.join(scratch, "uninterrupted")
        shutil.rmtree(ref, ignore_errors=True)
        start_full = time.time()
        t_full, _, _ = run_sampled(sweep_command(ref, seeds, args.episodes, chunk))
        end_full = start_full + t_full
        killed = os.path.join(scratch, "killed")
        shutil.rmtree(killed, ignore_errors=True)
        start_killed = time.time()
        t_first, _, rc = run_sampled(sweep_command(killed, seeds, args.episodes, chunk),
                                     kill_when=lambda: _done_chunks(killed) >= 8)
        done = _done_chunks(killed)
        t_resume, _, _ = run_sampled(sweep_command(killed, seeds, args.episodes, chunk))
        same = jq.load(ref).identical(jq.load(killed))
        print(f"resume: {1000 * seeds:,} agents in 16 chunks of {chunk:,}; uninterrupted {t_full:.1f} s; killed "
              f"({'SIGKILL' if rc else 'finished before the kill'}) after {t_first:.1f} s with {done} chunks done; "
              f"resumed in {t_resume:.1f} s; resumed result bit-identical: {same}")
        if rc and 0 < done < 16:
            # Chunk files are written in index order by one process: their
            # times split each run into start-up, chunks and the final merge.
            stamp = lambda folder, i: os.stat(os.path.join(folder, "chunks", f"chunk-{i:05d}.nc.sha256")).st_mtime  # noqa: E731
            same_work = stamp(ref, 15) - stamp(ref, done - 1)  # the chunks the resumed run had to compute
            tail = end_full - stamp(ref, 15)  # merging and writing sweep.nc, in both runs
            overhead = t_resume - same_work - tail
            lost = t_first - (stamp(killed, done - 1) - start_killed)
            print(f"resume overhead (start-up, compile, checking the {done} finished chunks) {overhead:.1f} s = "
                  f"{overhead / t_full:.1%} of the uninterrupted sweep; work lost in the chunk in flight at the kill "
                  f"{lost:.1f} s = {lost / t_full:.1%} (at most one chunk, 1/16 of the sweep)")
    finally:
        if args.out is None:
            shutil.rmtree(scratch, ignore_errors=True)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
