"""One worker process per CPU core, each pinned to its core (a speed trick).

Why: XLA:CPU runs a program's kernels on a shared thread pool, so with one
host device per core the kernels of one device hop between cores and drag
their agents' Q-tables through the caches. Measured on the 2-core benchmark
machine (TeleportGrid-10x10, 256-agent tiles): one device pinned to one core
ran 29 M agent-steps/s, two devices in one process 43-47 M/s, and two
single-device processes each pinned to a core 55-60 M/s.

A worker is ``python -m jaxqnav._workers`` (a fresh interpreter: it never
imports the caller's ``__main__``), with one XLA host device and its CPU
affinity set to one core. It receives chunks of agents (NumPy arrays and the
environment object, pickled) and returns their results. Each agent runs the
same per-device program as in-process devices, so results do not depend on
whether workers are used (tested).

The pool is started lazily, kept for later calls (its compiled programs
too) and closed at interpreter exit.
"""

from __future__ import annotations

import atexit
import os
import pickle
import struct
import subprocess
import sys
import threading
import traceback

__all__ = ["WorkerPool", "get_pool", "shutdown"]

_HEADER = struct.Struct("<Q")


def _send(stream, obj) -> None:
    data = pickle.dumps(obj, protocol=pickle.HIGHEST_PROTOCOL)
    stream.write(_HEADER.pack(len(data)))
    stream.write(data)
    stream.flush()


def _recv(stream):
    header = stream.read(_HEADER.size)
    if len(header) < _HEADER.size:
        raise EOFError("worker closed its pipe")
    (size,) = _HEADER.unpack(header)
    chunks, remaining = [], size
    while remaining:
        chunk = stream.read(remaining)
        if not chunk:
            raise EOFError("worker closed its pipe")
        chunks.append(chunk)
        remaining -= len(chunk)
    return pickle.loads(b"".join(chunks))


class WorkerPool:
    """``n`` pinned single-device worker processes."""

    def __init__(self, n: int, cores: list[int] | None = None):
        cores = cores if cores is not None else sorted(_affinity())
        self.procs = []
        env = dict(os.environ)
        # One device per worker, on the CPU; the user's other XLA flags are kept.
        flags = " ".join(f for f in env.get("XLA_FLAGS", "").split()
                         if not f.startswith("--xla_force_host_platform_device_count"))
        env["XLA_FLAGS"] = flags
        env["JAX_NUM_CPU_DEVICES"] = "1"
        env["JAX_PLATFORMS"] = "cpu"
        for i in range(n):
            env_i = dict(env, JAXQNAV_WORKER_CORE=str(cores[i % len(cores)]))
            proc = subprocess.Popen([sys.executable, "-m", "jaxqnav._workers"], stdin=subprocess.PIPE,
                                    stdout=subprocess.PIPE, env=env_i)
            self.procs.append(proc)
        for proc in self.procs:  # wait for the imports to finish
            status = _recv(proc.stdout)
            if status != "ready":
                raise RuntimeError(f"worker failed to start: {status}")

    @property
    def size(self) -> int:
        return len(self.procs)

    def map(self, tasks: list) -> list:
        """Run ``tasks[i]`` (a picklable ``("module:function", kwargs)``) on worker
        ``i % size``; returns results in order (raises the first error)."""
        results = [None] * len(tasks)
        errors = []

        def drive(w):
            proc = self.procs[w]
            for i in range(w, len(tasks), self.size):
                try:
                    _send(proc.stdin, tasks[i])
                    status, value = _recv(proc.stdout)
                except Exception as err:  # noqa: BLE001 - a dead worker
                    errors.append(RuntimeError(f"worker {w} failed: {err}"))
                    return
                if status == "error":
                    errors.append(RuntimeError(f"worker {w} raised:\n{value}"))
                    return
                results[i] = value

        threads = [threading.Thread(target=drive, args=(w,), daemon=True) for w in range(min(self.size, len(tasks)))]
        for t in threads:
            t.start()
        try:
            for t in threads:
                t.join()
        except KeyboardInterrupt:  # Ctrl-C: the workers (which ignore it) stop now, not after their task
            self.kill()
            raise
        if errors:
            raise errors[0]
        return results

    def kill(self) -> None:
        """Stop every worker at once (their tasks are lost)."""
        for proc in self.procs:
            proc.kill()
            proc.wait()
        self.procs = []

    def close(self) -> None:
        for proc in self.procs:
            try:
                _send(proc.stdin, None)
                proc.stdin.close()
                proc.wait(timeout=10)
            except Exception:  # noqa: BLE001 - already gone
                proc.kill()
        self.procs = []


_POOL: WorkerPool | None = None
_LOCK = threading.Lock()


def _affinity() -> set[int]:
    try:
        return os.sched_getaffinity(0)
    except AttributeError:
        return set(range(os.cpu_count() or 1))


def get_pool(n: int) -> WorkerPool:
    """The shared pool with ``n`` workers (restarted if the size changes)."""
    global _POOL
    with _LOCK:
        if _POOL is None or _POOL.size != n or not _POOL.procs or any(p.poll() is not None for p in _POOL.procs):
            if _POOL is not None:
                _POOL.close()
            _POOL = WorkerPool(n)
        return _POOL


def shutdown() -> None:
    """Stop the shared pool (also done at interpreter exit)."""
    global _POOL
    with _LOCK:
        if _POOL is not None:
            _POOL.close()
            _POOL = None


atexit.register(shutdown)


def _resolve(name: str):
    """The function named ``"package.module:function"``."""
    import importlib

    module, _, function = name.partition(":")
    return getattr(importlib.import_module(module), function)


def _serve() -> None:
    import signal

    # Ctrl-C reaches the whole process group: the parent handles it (and stops the workers),
    # so a worker prints no traceback of its own
    signal.signal(signal.SIGINT, signal.SIG_IGN)
    core = os.environ.get("JAXQNAV_WORKER_CORE")
    if core is not None and hasattr(os, "sched_setaffinity"):
        try:
            os.sched_setaffinity(0, {int(core)})
        except OSError:
            pass
    stdin, stdout = sys.stdin.buffer, sys.stdout.buffer
    # Anything the library prints must not corrupt the protocol stream.
    sys.stdout = sys.stderr
    try:
        import jax  # noqa: F401  (the environment is set: start JAX now, not on the first task)
    except Exception:  # noqa: BLE001
        _send(stdout, traceback.format_exc())
        return
    _send(stdout, "ready")
    while True:
        try:
            task = _recv(stdin)
        except EOFError:
            return
        if task is None:
            return
        name, kwargs = task
        try:
            t0 = __import__("time").perf_counter()
            value = _resolve(name)(**kwargs)
            if os.environ.get("JAXQNAV_WORKER_DEBUG"):
                print(f"worker {core}: {name} {__import__('time').perf_counter() - t0:.3f} s", file=sys.stderr)
            _send(stdout, ("ok", value))
        except Exception:  # noqa: BLE001 - report to the parent
            _send(stdout, ("error", traceback.format_exc()))


if __name__ == "__main__":
    _serve()
