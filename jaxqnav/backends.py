"""Which implementation trains a batch: the JAX path or the native CPU kernel.

The JAX path (:func:`jaxqnav.training.run_agents`) is the specification and
runs everywhere (GPUs included). The native kernel (:mod:`jaxqnav.kernels`,
C++ through XLA's FFI, agents in SIMD lanes) is an optimisation of it for the
configurations it supports, bit-identical to it (``tests/test_kernels.py``).

``backend`` arguments (``train``, ``run_batch``, ``sweep``,
``success_heatmap``, the CLI's ``--backend``):

* ``"jax"``: the JAX path;
* ``"native"``: the kernel, or a ``ValueError`` naming the first field it
  does not support (or why it is unavailable);
* ``"auto"`` (the default): the kernel where it supports the whole batch
  and JAX's default backend is the CPU, the JAX path everywhere else.
"""

from __future__ import annotations

import numpy as np
import jax

__all__ = ["BACKENDS", "validate_backend", "native_unsupported", "resolve_backend", "native_status"]

BACKENDS = ("auto", "jax", "native")


def validate_backend(backend) -> None:
    """``ValueError`` unless ``backend`` is one of :data:`BACKENDS`."""
    if not isinstance(backend, str) or backend not in BACKENDS:
        raise ValueError(f"backend: must be one of {list(BACKENDS)}, got {backend!r}")


def native_status() -> tuple[bool, str]:
    """``(True, "")`` when the native kernel is built and loaded here, else
    ``(False, reason)`` (no C++ compiler, a failed build, ...)."""
    from . import kernels

    return kernels.available()


def native_unsupported(env, hp, variant, swept_names=(), params=None) -> str | None:
    """None when the native kernel can train this batch, else a one-line
    reason naming the first field (or the platform) it does not support.

    Args:
      env: the environment.
      hp: :class:`~jaxqnav.hparams.HParams` of the whole batch (concrete
        arrays ``[B]`` or scalars).
      variant: its :class:`~jaxqnav.hparams.Variant`.
      swept_names: names of per-agent env params fields.
      params: the env's shared params (None: its defaults).
    """
    from . import kernels
    from .learning.rules import RULE_KINDS

    platform = jax.default_backend()
    if platform != "cpu":
        return f"platform: the native kernel runs on the CPU, JAX's default backend is {platform!r}"
    rule = np.asarray(hp.rule)
    if rule.dtype == object or np.any(rule != RULE_KINDS["q_learning"]):
        return "rule: the native kernel implements 'q_learning' only"
    reason = kernels.unsupported(env, hp, params)
    if reason is not None:
        return reason
    allowed = kernels.swept_fields(env)
    unknown = sorted(set(swept_names) - set(allowed))
    if unknown:
        return f"swept_params: the native kernel takes {list(allowed)} per agent, not {unknown}"
    ok, why = native_status()
    if not ok:
        return f"the native kernel is not available: {why}"
    return None


def resolve_backend(backend: str, env, hp, variant, swept_names=(), params=None) -> str:
    """``"jax"`` or ``"native"``: what ``backend`` means for this batch.

    Raises:
      ValueError: ``backend="native"`` where the kernel cannot run (naming
        the field), or an unknown ``backend``.
    """
    validate_backend(backend)
    if backend == "jax":
        return "jax"
    reason = native_unsupported(env, hp, variant, swept_names, params)
    if reason is None:
        return "native"
    if backend == "native":
        raise ValueError(f"backend='native': {reason}")
    return "jax"
