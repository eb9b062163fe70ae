"""Use every CPU core: one XLA host device per core, when asked.

XLA runs one CPU device's work largely on one thread, so on a CPU machine the
trainer shards its batch over one host device per core. Importing jaxqnav
changes nothing; :func:`use_cpu_cores` (exported as ``jaxqnav.use_cpu_cores``)
sets JAX's public ``jax_num_cpu_devices`` option, which must happen before
JAX starts its CPU backend. The ``jaxqnav`` command, the experiment scripts
and the notebooks call it first thing.

Opting out: set ``JAX_NUM_CPU_DEVICES=N`` (JAX's own variable) or
``XLA_FLAGS=--xla_force_host_platform_device_count=N`` before starting Python;
:func:`use_cpu_cores` then leaves the count alone. Without any of these JAX
gives one CPU device, and ``jaxqnav.sweep`` still uses every core for big
batches through its worker processes (:mod:`jaxqnav._workers`).
"""

from __future__ import annotations

import os

__all__ = ["use_cpu_cores", "usable_cores", "compiler_options"]

_FLAG = "--xla_force_host_platform_device_count"


def usable_cores() -> int:
    """The number of cores this process may run on (its CPU affinity)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not Linux
        return os.cpu_count() or 1


def _user_chose() -> bool:
    import jax

    return (_FLAG in os.environ.get("XLA_FLAGS", "") or "JAX_NUM_CPU_DEVICES" in os.environ
            or jax.config.jax_num_cpu_devices >= 0)


def use_cpu_cores(count: int | None = None) -> int:
    """Give JAX ``count`` CPU devices (default: one per usable core).

    Call it before any JAX computation (right after the imports). It leaves
    the count alone when the user already chose one (``JAX_NUM_CPU_DEVICES``,
    ``XLA_FLAGS`` naming ``--xla_force_host_platform_device_count``, or
    ``jax.config.update("jax_num_cpu_devices", n)``) unless ``count`` is
    given, and when JAX's backend has already started.

    Args:
      count: number of CPU devices (an integer >= 1), or None for the core count.

    Returns:
      The number of CPU devices JAX has or will have: the count set here, or
      the one in effect when this call changed nothing.

    Raises:
      ValueError: ``count`` is not an integer >= 1.
    """
    import jax

    if count is not None and (isinstance(count, bool) or not isinstance(count, int) or count < 1):
        raise ValueError(f"count: must be an integer >= 1, got {count!r}")
    if count is None and _user_chose():
        return _current_count()
    wanted = usable_cores() if count is None else count
    try:
        jax.config.update("jax_num_cpu_devices", wanted)
    except RuntimeError:  # the backend has started: too late to change
        return len(jax.local_devices(backend="cpu"))
    return wanted


def _current_count() -> int:
    """The CPU device count in effect or to come, without starting JAX's backend."""
    import jax

    if jax.config.jax_num_cpu_devices >= 0:
        return int(jax.config.jax_num_cpu_devices)
    if "JAX_NUM_CPU_DEVICES" in os.environ:
        return int(os.environ["JAX_NUM_CPU_DEVICES"])
    for flag in os.environ.get("XLA_FLAGS", "").split():
        if flag.startswith(_FLAG + "="):
            return int(flag.split("=", 1)[1])
    return 1


def compiler_options() -> dict:
    """XLA options for jaxqnav's compiled loops (scoped to them, not global).

    ``xla_cpu_prefer_vector_width=512``: the step of a batch of agents is long
    chains of 32-bit integer and float operations over the batch axis; letting
    LLVM use full AVX-512 registers measured 21.6 -> 27.3 M agent-steps/s on
    the benchmark (2-core Xeon, B = 8192). Harmless where AVX-512 is absent.
    """
    import jax

    if jax.default_backend() != "cpu":
        return {}
    return {"xla_cpu_prefer_vector_width": 512}
