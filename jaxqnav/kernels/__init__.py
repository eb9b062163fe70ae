"""Native CPU kernels called from JAX through XLA's FFI.

:func:`run_agents_native` runs a batch of tabular Q-learning agents on a grid world or a
tabular MDP with the C++ kernel ``grid_qlearning.cc`` and returns what
:func:`jaxqnav.training.run_agents` returns for the same inputs, bit for bit
(``tests/test_kernels.py``), for the configuration it supports (:func:`unsupported` names the
first field that is not):

* ``GridWorld`` with ``motion="static"`` (a map, no moving obstacles), ``"teleport"``
  (``TeleportGrid-10x10``: the layout re-drawn with probability ``move_probability`` after
  every step) or ``"wander"`` (``WanderGrid-10x10``: either ``wander_rule``, at most 64
  obstacles, drawn at each reset: no ``obstacle_start``, no walls), ``connectivity`` 4 or 8 with either ``diagonal_rule``, ``observation`` ``"cell"``
  or ``"cell+neighbours"`` (the cell and its four blocked bits),
  the fixed walls of a text map beside teleporting obstacles (``walls=True``);
  ``obstacle_sampling="full"`` with distinct (``obstacle_overlap=False``, at most 256
  obstacles) or independent (``True``) obstacles, or ``obstacle_sampling="marginal"``
  (teleport only: one word per step says whether the target is blocked, compared with
  ``round(blocked_probability * 2**32)`` as the JAX path does; either ``obstacle_overlap``,
  which sets that probability, and any number of obstacles);
* ``TabularMDP`` (``tabular_mdp``, ``frozen_lake``) of 1 to 8 actions, one MDP shared by the
  batch (no per-agent ``swept_params``; under ``jax.vmap`` over the params each mapped MDP is
  a call of its own): the next state is ``argmax(cdf > u)`` of ``tabular._sample``, found by
  a binary search over the running maxima of ``jnp.cumsum`` of each row, computed here by JAX
  (the same bits as the JAX path's step);
* epsilon-greedy with a constant epsilon or any epsilon schedule (its value per episode is
  computed before the kernel runs by the JAX path's own ``schedule_value``, the same bits),
  jaxqnav's random tie-breaking, a constant or random (``q_init_low < q_init_high``) Q init,
  ``lam = 0``, ``track_memory="off"``;
* the averaged table (``q_mean``) and its snapshots (``Variant.snapshots``), the packed
  episode metrics, auto-reset, truncation at ``max_steps`` and per-agent episode limits.

``pip install`` compiles the shared library (``setup.py``, against the FFI headers vendored in
``kernels/include``, those of jaxlib 0.10.2) where a C++ compiler is found; it is loaded when
it was built from these sources and the installed jaxlib's FFI headers are the same bytes.
Otherwise (an editable install, another jaxlib, no compiler at install) it is built on first
use with the system ``g++`` into a per-user cache folder (``$JAXQNAV_KERNEL_CACHE``, else
``$XDG_CACHE_HOME/jaxqnav/kernels``, else ``~/.cache/jaxqnav/kernels``) named by a hash of the
sources, the flags, the compiler's version and the FFI headers' folder. :func:`available` says
whether either worked and, if not, why; :func:`library_origin` which one it was.
"""

from __future__ import annotations

import ctypes
import hashlib
import math
import os
import subprocess
import threading
from pathlib import Path

import numpy as np
import jax
import jax.numpy as jnp

from .. import rng
from . import _build as build_lib

__all__ = ["available", "run_agents_native", "unsupported", "swept_fields", "library_path", "library_origin",
           "native_isa", "word_rate", "ISAS", "TARGET_NAME", "TABULAR_TARGET_NAME", "CXXFLAGS"]

TARGET_NAME = "jaxqnav_grid_qlearning"
TABULAR_TARGET_NAME = "jaxqnav_tabular_qlearning"
MAX_TABULAR_ACTIONS = 8  # the kernel's instantiations for a tabular MDP: 1 to 8 actions
CXXFLAGS = build_lib.CXXFLAGS
ISAS = {"auto": 0, "portable": 1, "avx2": 2, "avx512": 3}
_MOTIONS = {"static": 0, "teleport": 1, "wander": 2}
_SAMPLINGS = {"full": 0, "marginal": 1}
# XLA:CPU's fused multiply-adds in the JAX step (bit 1: TD target, 2: Q update, 4: the
# average's correction, 8: the random Q init low + (high - low) * u; see grid_qlearning.cc).
# Found by comparing with the JAX path: all four are contracted (any other choice differs in
# the last bits within a few episodes; the init in the first table, tests/test_kernels.py).
_FMA = 15

_lock = threading.Lock()
_state: dict = {}


def _cache_dir() -> Path:
    if os.environ.get("JAXQNAV_KERNEL_CACHE"):
        return Path(os.environ["JAXQNAV_KERNEL_CACHE"])
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxqnav" / "kernels"


def _flags() -> tuple[str, ...]:
    # JAXQNAV_KERNEL_SANITIZE=1: an AddressSanitizer + UndefinedBehaviorSanitizer build (load it
    # with libasan preloaded; experiments/kernel_sanitizers.py does)
    if os.environ.get("JAXQNAV_KERNEL_SANITIZE") == "1":
        return CXXFLAGS + ("-g", "-fno-omit-frame-pointer", "-fsanitize=address,undefined",
                           "-fno-sanitize-recover=undefined")
    return CXXFLAGS


def _library() -> tuple[Path, str]:
    """The library to load and where it came from: the one ``pip install`` built (when it
    matches these sources and the installed jaxlib's FFI headers), else one compiled now
    (once per source hash) into the cache folder. Raises RuntimeError."""
    include = jax.ffi.include_dir()
    flags = _flags()
    if flags == CXXFLAGS and not os.environ.get("JAXQNAV_KERNEL_REBUILD"):
        installed, why = build_lib.installed_library(include)
        if installed is not None:
            return installed, "built at install"
    else:
        why = "a sanitizer build or JAXQNAV_KERNEL_REBUILD asked for"
    cxx = build_lib.compiler()
    if cxx is None:
        raise RuntimeError(f"no C++ compiler (g++ not on PATH and $CXX unset), and {why}")
    try:
        version = subprocess.run([cxx, "--version"], capture_output=True, text=True, timeout=30).stdout
    except (OSError, subprocess.SubprocessError) as e:
        raise RuntimeError(f"C++ compiler {cxx!r} does not run: {e}") from None
    digest = hashlib.sha256()
    digest.update(build_lib.sources_digest(flags).encode())
    digest.update("\0".join((cxx, version, include)).encode())
    target = _cache_dir() / f"grid_qlearning-{digest.hexdigest()[:16]}.so"
    if not target.exists():
        build_lib.compile_library(target, include, flags, cxx)
    return target, f"built on first use ({why})"


def _load():
    with _lock:
        if "ok" in _state:
            return _state
        try:
            path, origin = _library()
            lib = ctypes.CDLL(str(path))
            jax.ffi.register_ffi_target(TARGET_NAME, jax.ffi.pycapsule(lib.JaxqnavGridQLearning), platform="cpu")
            jax.ffi.register_ffi_target(TABULAR_TARGET_NAME, jax.ffi.pycapsule(lib.JaxqnavTabularQLearning),
                                        platform="cpu")
            lib.jaxqnav_grid_qlearning_isa.restype = ctypes.c_int
            _state.update(ok=True, reason="", lib=lib, path=path, origin=origin)
        except Exception as e:  # noqa: BLE001 - any failure means "not available", with its reason
            _state.update(ok=False, reason=f"{type(e).__name__}: {e}", lib=None, path=None, origin=None)
        return _state


def available() -> tuple[bool, str]:
    """``(True, "")`` when the kernel is built and registered, else ``(False, reason)``."""
    st = _load()
    return st["ok"], st["reason"]


def library_path() -> Path | None:
    """The loaded shared library (None when unavailable)."""
    return _load()["path"]


def library_origin() -> str | None:
    """Where the loaded library came from: ``"built at install"`` (by ``pip install``), or
    ``"built on first use (why the install's was not used)"``; None when unavailable."""
    return _load()["origin"]


def native_isa() -> str | None:
    """The instruction set ``isa="auto"`` uses on this CPU (None when unavailable)."""
    st = _load()
    if not st["ok"]:
        return None
    code = st["lib"].jaxqnav_grid_qlearning_isa()
    return {v: k for k, v in ISAS.items()}[code]


def word_rate(n_words: int, *, agents: int = 65536, steps: int | None = None, threads: int = 0,
              isa: str = "auto") -> float:
    """The kernel's word limit: agent-steps per second at which the kernel's own SIMD code
    produces ``n_words`` hash32 words per agent-step (``stream_word(k0 + step, k1, i)``, the
    trainer's word function, XOR-folded so that none is dead code), for ``agents`` agents on
    ``threads`` threads (0: one per core). The benchmark's counterpart of the JAX path's
    word limit (``experiments/benchmark_throughput.py``); a trained step needs these words and
    more, so a trainer's rate over this limit is the share of its time the words would take
    if nothing else cost anything.

    Raises:
      ValueError: bad arguments, or the kernel unavailable (with the reason).
    """
    import time

    for name, v, least in (("n_words", n_words, 1), ("agents", agents, 1), ("threads", threads, 0)):
        if isinstance(v, bool) or not isinstance(v, (int, np.integer)) or v < least:
            raise ValueError(f"{name}: an integer >= {least}, got {v!r}")
    if isa not in ISAS:
        raise ValueError(f"isa: one of {sorted(ISAS)}, got {isa!r}")
    ok, why = available()
    if not ok:
        raise ValueError(f"the native kernel is not available: {why}")
    probe = _state["lib"].jaxqnav_word_probe
    probe.restype = ctypes.c_uint32
    probe.argtypes = (ctypes.c_int64, ctypes.c_int64, ctypes.c_int, ctypes.c_int, ctypes.c_int)
    if steps is None:  # about 2e9 words: a second or two
        steps = max(2, int(2e9 / (agents * n_words)))
    probe(agents, 2, n_words, threads, ISAS[isa])  # start the threads' caches
    t0 = time.perf_counter()
    if probe(agents, steps, n_words, threads, ISAS[isa]) == 0:
        raise ValueError("the word probe refused its arguments")
    return agents * steps / (time.perf_counter() - t0)


# ------------------------------------------------------------------ support check
def _concrete(x):
    if isinstance(x, jax.core.Tracer):
        return None
    return np.asarray(x)


def unsupported(env, hp, params=None) -> str | None:
    """None when the kernel runs ``env`` with ``hp`` (and ``params``; None: the env's
    defaults), else a sentence naming the first field that it does not support. Code-path
    fields of ``hp`` must be concrete (not traced)."""
    from ..envs.grid import GridWorld
    from ..envs.tabular import TabularMDP

    if isinstance(env, TabularMDP):
        if env.num_actions > MAX_TABULAR_ACTIONS:
            return (f"num_actions: the native kernel runs tabular MDPs of at most {MAX_TABULAR_ACTIONS} actions, "
                    f"got {env.num_actions}")
        if params is not None and np.ndim(params.transitions) != 3:
            return ("transitions: the native kernel runs one tabular MDP per batch, got a batch of them "
                    f"(shape {tuple(np.shape(params.transitions))})")
        return _unsupported_hparams(hp)
    if not isinstance(env, GridWorld):
        return f"env: the native kernel runs GridWorld and TabularMDP only, got {type(env).__name__}"
    spec = env.spec
    if spec.motion not in _MOTIONS:
        return f"motion: the native kernel supports {sorted(_MOTIONS)}, got {spec.motion!r}"
    if spec.motion == "wander":
        if spec.walls:
            return "walls: the native kernel does not support walls with wandering obstacles"
        if spec.n_obstacles > 64:
            return f"n_obstacles: at most 64 wandering obstacles in the native kernel, got {spec.n_obstacles}"
        start = (env.default_params() if params is None else params).obstacle_start
        if start is not None and _concrete(start) is None:
            return "obstacle_start: must be concrete (not traced) for the native kernel"
        if start is not None and np.size(start) and np.any(np.asarray(start)[..., 0] >= 0):
            return "obstacle_start: the native kernel draws every initial obstacle (fixed ones: the JAX path)"
    if spec.observation not in ("cell", "cell+neighbours"):
        return f"observation: the native kernel supports 'cell' and 'cell+neighbours', got {spec.observation!r}"
    if spec.obstacle_sampling not in _SAMPLINGS:
        return (f"obstacle_sampling: the native kernel supports {sorted(_SAMPLINGS)}, "
                f"got {spec.obstacle_sampling!r}")
    if spec.motion == "teleport" and spec.obstacle_sampling == "full" and not spec.obstacle_overlap \
            and spec.n_obstacles > 256:
        return f"n_obstacles: at most 256 distinct obstacles in the native kernel, got {spec.n_obstacles}"
    return _unsupported_hparams(hp)


def _unsupported_hparams(hp) -> str | None:
    from ..hparams import TRACK_MEMORY
    from ..learning.exploration import EPSILON_GREEDY
    from ..learning.rules import RULE_KINDS

    checks = (
        ("rule", lambda v: np.all(v == RULE_KINDS["q_learning"]), "'q_learning'"),
        ("exploration", lambda v: np.all(v == EPSILON_GREEDY), "'epsilon_greedy'"),
        ("track_memory", lambda v: np.all(v == TRACK_MEMORY["off"]), "'off'"),
        ("lam", lambda v: np.all(v == 0), "0"),
    )
    for field, ok, wanted in checks:
        value = _concrete(getattr(hp, field))
        if value is None:
            return f"{field}: must be concrete (not traced) for the native kernel: it selects the code path"
        if not ok(value):
            return f"{field}: the native kernel supports {wanted} only"
    return None


def swept_fields(env) -> tuple[str, ...]:
    """The env params fields the native kernel takes per agent (``swept_params``): a grid's
    start, goal, map, rewards and move probability; none of a tabular MDP's (its arrays are
    shared by the batch)."""
    from ..envs.tabular import TabularMDP

    return () if isinstance(env, TabularMDP) else _PARAM_FIELDS


# ------------------------------------------------------------------------- call
_PARAM_FIELDS = ("start", "goal", "obstacle_map", "reward_goal", "reward_collision", "reward_step",
                 "reward_diagonal_step", "move_probability")


def _per_agent(name, value, n, dtype, tail=()):
    """``value`` as ``dtype [n, *tail]``: a shared value is broadcast, a per-agent one checked."""
    x = jnp.asarray(value)
    if x.dtype != dtype:
        if not (jnp.issubdtype(x.dtype, jnp.floating) and jnp.issubdtype(dtype, jnp.floating)) and \
                not (jnp.issubdtype(x.dtype, jnp.integer) and jnp.issubdtype(dtype, jnp.integer)) and \
                not (x.dtype == jnp.bool_ and dtype == jnp.uint8):
            raise ValueError(f"{name}: expected {jnp.dtype(dtype).name} values, got {x.dtype}")
        x = x.astype(dtype)
    if x.shape == tuple(tail):
        return jnp.broadcast_to(x, (n,) + tuple(tail))
    if x.shape == (n,) + tuple(tail):
        return x
    raise ValueError(f"{name}: expected shape {tuple(tail)} (shared) or {(n,) + tuple(tail)} (one per agent), "
                     f"got {x.shape}")


def _grid_inputs(env, params, hp, swept, n, max_steps, limits):
    """The grid kernel's inputs after the keys: fparams, iparams, the map; and its attributes."""
    spec = env.spec
    h, w, a = spec.height, spec.width, env.num_actions
    p = {f: swept.get(f, getattr(params, f)) for f in _PARAM_FIELDS}
    start = _per_agent("start", p["start"], n, jnp.int32, (2,))
    goal = _per_agent("goal", p["goal"], n, jnp.int32, (2,))
    start_cell = start[:, 0] * w + start[:, 1]
    goal_cell = goal[:, 0] * w + goal[:, 1]
    for name, cell in (("start", start_cell), ("goal", goal_cell)):
        c = _concrete(cell)
        if c is not None and (c.min() < 0 or c.max() >= h * w):
            raise ValueError(f"{name}: off the grid")
    fields = [("alpha", hp.alpha), ("gamma", hp.gamma), ("epsilon", hp.epsilon), ("q_init_low", hp.q_init_low),
              ("reward_goal", p["reward_goal"]), ("reward_collision", p["reward_collision"]),
              ("reward_step", p["reward_step"]), ("move_probability", p["move_probability"]),
              ("q_init_high", hp.q_init_high)]
    columns = [_per_agent(name, v, n, jnp.float32) for name, v in fields]
    # grid.diagonal_step_reward per agent: reward_diagonal_step, or sqrt(2) * reward_step when NaN
    diagonal = _per_agent("reward_diagonal_step", p["reward_diagonal_step"], n, jnp.float32)
    columns.append(jnp.where(jnp.isnan(diagonal), jnp.float32(math.sqrt(2.0)) * columns[6], diagonal))
    fparams = jnp.stack(columns, axis=-1)
    iparams = jnp.stack([max_steps, limits, start_cell, goal_cell], axis=-1)
    if spec.motion == "static" or spec.walls:
        omap = _per_agent("obstacle_map", jnp.asarray(p["obstacle_map"]).astype(jnp.uint8).reshape(
            np.shape(p["obstacle_map"])[:-2] + (h * w,)), n, jnp.uint8, (h * w,))
    else:
        omap = jnp.zeros((n, 1), jnp.uint8)

    blocked_threshold = 0
    if spec.obstacle_sampling == "marginal":
        # GridWorld._move_robot's threshold on the step's word 0, computed the same way
        from ..envs.grid import blocked_probability

        p_blocked = blocked_probability(spec.height, spec.width, spec.n_obstacles, spec.obstacle_overlap)
        blocked_threshold = int(np.uint32(round(p_blocked * 2**32)))

    attrs = dict(height=h, width=w, n_obstacles=spec.n_obstacles, motion=_MOTIONS[spec.motion],
                 overlap=bool(spec.obstacle_overlap), sampling=_SAMPLINGS[spec.obstacle_sampling],
                 blocked_threshold=blocked_threshold, n_actions=a,
                 no_corner_cutting=spec.diagonal_rule == "no_corner_cutting",
                 walls=bool(spec.walls) and spec.motion != "static",
                 neighbours=spec.observation == "cell+neighbours", minigrid=spec.wander_rule == "minigrid")
    return (fparams, iparams, omap), attrs


def _tabular_inputs(env, params, hp, n, max_steps, limits):
    """The tabular kernel's inputs after the keys: fparams, iparams, the MDP's tables (see
    ``TabularTables`` in grid_qlearning.cc); and its attributes.

    ``cdf`` ``[S * A + 1, S + 1]``: for each row ``(s, a)`` of ``transitions`` and then for
    ``start``, the running maxima of ``jnp.cumsum`` of the row (as ``TabularMDP.step`` and
    ``reset`` compute it, the same bits) followed by its last entry, so that the kernel's
    binary search finds ``argmax(cdf > u)`` (``tabular._sample``).
    """
    s, a = env.num_states, env.num_actions
    transitions = jnp.asarray(params.transitions, jnp.float32)
    rewards = jnp.asarray(params.rewards, jnp.float32)
    start = jnp.asarray(params.start, jnp.float32)
    if transitions.shape != (s, a, s) or rewards.shape != (s, a, s) or start.shape != (s,) or \
            jnp.shape(params.terminal) != (s,) or jnp.shape(params.goal) != (s,):
        raise ValueError(f"params: expected one MDP's arrays (transitions and rewards [{s}, {a}, {s}], start, "
                         f"terminal and goal [{s}]), got transitions {tuple(transitions.shape)}")
    rows = jnp.concatenate([jnp.cumsum(transitions, axis=-1).reshape(s * a, s), jnp.cumsum(start)[None]], axis=0)
    cdf = jnp.concatenate([jax.lax.cummax(rows, axis=1), rows[:, -1:]], axis=1)
    flags = jnp.asarray(params.terminal, bool).astype(jnp.int32) + 2 * jnp.asarray(params.goal, bool).astype(jnp.int32)
    zero = jnp.zeros((n,), jnp.float32)
    fields = [("alpha", hp.alpha), ("gamma", hp.gamma), ("epsilon", hp.epsilon), ("q_init_low", hp.q_init_low)]
    columns = [_per_agent(name, v, n, jnp.float32) for name, v in fields] + [zero] * 4 + \
        [_per_agent("q_init_high", hp.q_init_high, n, jnp.float32), zero]
    fparams = jnp.stack(columns, axis=-1)
    iparams = jnp.stack([max_steps, limits, jnp.zeros((n,), jnp.int32), jnp.zeros((n,), jnp.int32)], axis=-1)
    attrs = dict(num_states=s, n_actions=a)
    return (fparams, iparams, cdf, rewards.reshape(-1), flags), attrs


def run_agents_native(env, params, hp, keys, limits, *, num_episodes: int, swept_params=None,
                      isa: str = "auto", threads: int = 0, checked: bool = False, variant=None,
                      keep_q: bool = True):
    """:func:`jaxqnav.training.run_agents` on the native kernel (same inputs, same
    :class:`~jaxqnav.training.TrainOutput`, bit for bit).

    Args:
      env, params: a supported ``GridWorld`` or ``TabularMDP`` (see the module docstring) and
        its params.
      hp: :class:`~jaxqnav.hparams.HParams` whose fields are scalars or arrays ``[B]``
        (codes as from ``hparams_as_arrays`` or names); ``alpha``, ``gamma``,
        ``epsilon``, ``max_steps`` and ``q_init_low`` may be traced, the fields that
        choose the code path may not.
      keys: ``B`` JAX keys, or their ``hash32`` words (uint32 ``[B, 2]``).
      limits: int32 ``[B]`` episodes per agent, in ``[0, num_episodes]``.
      num_episodes: static number of episodes ``E``.
      swept_params: optional dict of per-agent params fields (leading axis ``B``).
      isa: ``"auto"`` (AVX-512, AVX2 or portable, from the CPU's features), or one of them.
      threads: threads the kernel's agent groups are shared among (0: one per core).
      checked: the caller has checked the configuration with :func:`unsupported` on
        the concrete batch (the trainer and the runner do, before they compile), so
        the code-path fields of ``hp`` may be traced here.
      variant: the batch's :class:`~jaxqnav.hparams.Variant`, as the JAX trainer takes it
        (None: ``variant_of(hp)``, every code path when ``hp`` is traced). It says, as
        there:

        * ``q_mean``: track the averaged table; without it the kernel skips the
          correction's gather and scatter per step and ``q_mean`` is NaN;
        * ``epsilon_schedule``: unless only ``constant`` occurs, each agent's epsilon per
          episode is computed here with :func:`jaxqnav.learning.schedules.schedule_value`,
          as the JAX path computes it at each step, and passed to the kernel as a
          ``[B, E]`` table;
        * ``random_q_init``: draw the initial table uniformly in ``[q_init_low,
          q_init_high)`` as :func:`jaxqnav.training.init_agent` does (else every entry is
          ``q_init_low``);
        * ``snapshots``: increasing episode counts after which the table and the averaged
          table are also kept (``q_snapshots``, ``q_mean_snapshots`` ``[B, len(snapshots),
          S, A]``; an agent stopped before a count keeps its final tables there).
      keep_q: return the tables; without them (``variant.q_mean`` must then be False) each
        kernel thread learns in a table of its own that stays in cache, the output's
        ``q`` and ``q_mean`` are None and only the metrics come back.

    Returns:
      :class:`~jaxqnav.training.TrainOutput` with leading axis ``B``.

    Raises:
      ValueError: an unsupported configuration (naming the field), bad shapes or dtypes,
        or the kernel unavailable (with the reason).
    """
    from ..training import TrainOutput, unpack_metrics

    if isinstance(num_episodes, bool) or not isinstance(num_episodes, (int, np.integer)) or num_episodes < 1:
        raise ValueError(f"num_episodes: must be an integer >= 1, got {num_episodes!r}")
    if isa not in ISAS:
        raise ValueError(f"isa: one of {sorted(ISAS)}, got {isa!r}")
    if isinstance(threads, bool) or not isinstance(threads, (int, np.integer)) or threads < 0:
        raise ValueError(f"threads: an integer >= 0, got {threads!r}")
    reason = None if checked else unsupported(env, hp, params)
    if reason is not None:
        raise ValueError(reason)
    ok, why = available()
    if not ok:
        raise ValueError(f"the native kernel is not available: {why}")
    s, a, e = env.num_states, env.num_actions, int(num_episodes)

    # keys -> hash32 words [B, 2]
    if jnp.issubdtype(getattr(keys, "dtype", np.float32), jax.dtypes.prng_key):
        if jnp.ndim(keys) != 1:
            raise ValueError(f"keys: expected a 1-d array of B keys, got shape {tuple(jnp.shape(keys))}")
        words = jax.random.key_data(rng.hash32_key(keys))
    else:
        words = jnp.asarray(keys)
        if words.ndim != 2 or words.shape[1] != 2 or words.dtype != jnp.uint32:
            raise ValueError(f"keys: expected B typed keys or uint32 [B, 2] hash32 words, got "
                             f"{words.dtype} {tuple(words.shape)}")
    n = int(words.shape[0])
    if n < 1:
        raise ValueError("keys: at least one agent")
    limits = jnp.asarray(limits)
    if limits.shape != (n,) or not jnp.issubdtype(limits.dtype, jnp.integer):
        raise ValueError(f"limits: expected integer [{n}], got {limits.dtype} {tuple(limits.shape)}")
    limits = limits.astype(jnp.int32)
    lim = _concrete(limits)
    if lim is not None and (lim.min() < 0 or lim.max() > e):
        raise ValueError(f"limits: expected integers in [0, {e}]")

    from ..envs.tabular import TabularMDP

    swept = dict(swept_params or {})
    allowed = swept_fields(env)
    unknown = set(swept) - set(allowed)
    if unknown:
        raise ValueError(f"swept_params: the native kernel takes {list(allowed)} per agent, got {sorted(unknown)}")
    max_steps = _per_agent("max_steps", hp.max_steps, n, jnp.int32)
    ms = _concrete(max_steps)
    if ms is not None and ms.min() < 1:
        raise ValueError("max_steps: must be >= 1")
    from ..hparams import variant_of
    from ..learning.schedules import CONSTANT, schedule_value

    variant = variant_of(hp) if variant is None else variant
    q_mean, snapshots = variant.q_mean, tuple(int(c) for c in variant.snapshots)
    epsilon_schedules = tuple(sorted(variant.epsilon_schedule))
    if epsilon_schedules == (CONSTANT,):
        eps_table = jnp.zeros((0,), jnp.float32)  # [0]: epsilon is fparams' constant
    else:
        episodes = jnp.arange(e, dtype=jnp.int32)
        fields = ("epsilon_schedule", "epsilon", "epsilon_end", "epsilon_decay", "epsilon_decay_episodes")
        dtypes = (jnp.int32, jnp.float32, jnp.float32, jnp.float32, jnp.int32)
        per_agent = [_per_agent(f, getattr(hp, f), n, d) for f, d in zip(fields, dtypes)]
        one = lambda kind, init, end, decay, length: jax.vmap(
            lambda count: schedule_value(kind, init, end, decay, length, count, epsilon_schedules))(episodes)
        eps_table = jax.vmap(one)(*per_agent).astype(jnp.float32)

    if isinstance(env, TabularMDP):
        inputs, attrs = _tabular_inputs(env, params, hp, n, max_steps, limits)
        # one MDP per call: under vmap each mapped element is a call of its own
        target, vmap_method = TABULAR_TARGET_NAME, "sequential"
    else:
        inputs, attrs = _grid_inputs(env, params, hp, swept, n, max_steps, limits)
        target, vmap_method = TARGET_NAME, "broadcast_all"
    if q_mean and not keep_q:
        raise ValueError("q_mean: the averaged table needs keep_q=True")
    if snapshots and not q_mean:
        raise ValueError("snapshots: they need the averaged table (q_mean=True)")
    if any(c < 1 for c in snapshots) or any(b <= a for a, b in zip(snapshots, snapshots[1:])):
        raise ValueError(f"snapshots: expected increasing episode counts >= 1, got {snapshots}")
    snap_shape = (n, len(snapshots), s, a) if snapshots else (0,)
    q_shape = (n, s, a) if keep_q else (0,)  # [0]: the kernel does not return the table
    mean_shape = (n, s, a) if q_mean else (0,)  # [0]: the kernel does not track the average
    call = jax.ffi.ffi_call(
        target,
        (jax.ShapeDtypeStruct(q_shape, jnp.float32), jax.ShapeDtypeStruct(mean_shape, jnp.float32),
         jax.ShapeDtypeStruct((n, e, 4), jnp.int32), jax.ShapeDtypeStruct(snap_shape, jnp.float32),
         jax.ShapeDtypeStruct(snap_shape, jnp.float32)),
        vmap_method=vmap_method,
    )
    attrs.update(fma=_FMA, isa=ISAS[isa], threads=threads, random_init=bool(variant.random_q_init))
    q, mean, packed, q_snap, mean_snap = call(words, *inputs, eps_table, jnp.asarray(snapshots, jnp.int32).reshape(-1),
                                              **{k: np.int64(v) for k, v in attrs.items()})
    if not keep_q:
        q = mean = None
    elif not q_mean:
        mean = jnp.full_like(q, jnp.nan)  # not tracked (Variant.q_mean False), as training.finish
    if not snapshots:
        q_snap = mean_snap = None
    return TrainOutput(q=q, q_mean=mean, metrics=unpack_metrics(packed), q_snapshots=q_snap,
                       q_mean_snapshots=mean_snap)
