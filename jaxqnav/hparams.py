"""Learning hyperparameters: one frozen pytree of arrays, every field sweepable.

``HParams`` holds everything a user may sweep for the tabular learners. Each
field is a scalar for one agent, or an array with leading batch axes inside a
sweep (``vmap`` over any field needs no code change). Kinds (exploration,
schedules) are stored as int32 codes so they can be swept too; pass their
names as strings.
"""

from __future__ import annotations

import dataclasses
from typing import Any, NamedTuple

import numpy as np
import jax
import jax.numpy as jnp

from ._pytree import pytree_dataclass
from .learning.exploration import EXPLORATION_KINDS
from .learning.q_lambda import TRACE_CUTS, TRACE_DECAYS, TRACE_KINDS, TRACE_RESETS
from .learning.rules import RULE_KINDS, RULES
from .learning.schedules import SCHEDULE_KINDS

__all__ = ["HParams", "Variant", "validate_hparams", "hparams_as_arrays", "variant_of", "CODE_FIELDS",
           "RULE_KINDS", "TRACE_KINDS", "TRACE_CUTS", "TRACE_DECAYS", "TRACE_RESETS", "TRACK_MEMORY", "PRESETS"]

TRACK_MEMORY = {"off": 0, "avoid_revisits": 1}
# Fields stored as int codes, with their name -> code tables.
CODE_FIELDS = {
    "rule": RULE_KINDS,
    "exploration": EXPLORATION_KINDS,
    "epsilon_schedule": SCHEDULE_KINDS,
    "temperature_schedule": SCHEDULE_KINDS,
    "traces": TRACE_KINDS,
    "trace_cut": TRACE_CUTS,
    "trace_decay": TRACE_DECAYS,
    "trace_reset": TRACE_RESETS,
    "track_memory": TRACK_MEMORY,
}
_INT_FIELDS = ("max_steps", "epsilon_decay_episodes", "temperature_decay_episodes")


def _to_code(field: str, value):
    table = CODE_FIELDS[field]
    if isinstance(value, str):
        if value not in table:
            raise ValueError(f"{field}: unknown kind {value!r}; valid: {sorted(table)}")
        return table[value]
    return value


@pytree_dataclass
class HParams:
    """Hyperparameters of the tabular learners (all traced, all sweepable).

    Attributes:
      alpha: step size, in (0, 1].
      gamma: discount factor, in [0, 1].
      epsilon: exploration probability of epsilon-greedy (the schedule's
        initial value), in [0, 1].
      temperature: Boltzmann temperature tau > 0 (the schedule's initial value).
      max_steps: horizon T, an integer >= 1; an episode that reaches T steps is
        truncated (and still bootstraps).
      exploration: ``"epsilon_greedy"`` or ``"boltzmann"``.
      epsilon_schedule, temperature_schedule: ``"constant"``, ``"exponential"``
        (``max(end, init * decay**episode)``) or ``"linear"`` (``init`` to
        ``end`` over ``decay_episodes`` episodes); see
        :mod:`jaxqnav.learning.schedules`.
      epsilon_end, epsilon_decay, epsilon_decay_episodes: epsilon schedule
        parameters (floor or final value in [0, 1], factor per episode in
        (0, 1], length in episodes >= 1).
      temperature_end, temperature_decay, temperature_decay_episodes: the same
        for the temperature (floor >= 0; seed 001 uses T0 = 25, decay 0.95).
      q_init_low, q_init_high: the Q-table starts uniform in
        ``[q_init_low, q_init_high]``; equal values give a constant table
        (0, 0 = zeros, the default; positive = optimistic).
      lam: lambda of Watkins' Q(lambda), in [0, 1]; 0 (the default) is plain
        one-step Q-learning. A decay above 1 is refused: the traces would
        grow geometrically and the update diverge.
      traces: ``"replacing"`` (e(s, a) <- 1, seed 000) or ``"accumulating"``
        (e(s, a) <- e(s, a) + 1) eligibility traces.
      trace_cut: ``"watkins"`` (cut all traces after an exploratory action) or
        ``"none"`` (never cut, as seed 000 writes its algorithm).
      trace_decay: what the traces are multiplied by at each step:
        ``"gamma_lambda"`` (``gamma * lam``, Watkins' Q(lambda) as in Sutton &
        Barto) or ``"lambda"`` (``lam`` alone, so ``lam = 1`` keeps every trace
        at 1: seed 000's Steps 5-6 as written, ``e(s, a) <- 1`` and no decay).
      trace_reset: ``"episode"`` (traces start from zero at each episode) or
        ``"never"`` (only at the start of the run: seed 000 sets ``e = 0`` once,
        in Step 1, with ``Q = 0``).
      track_memory: ``"off"`` or ``"avoid_revisits"``: the agent remembers
        the cells of its current episode (those it stood on and those it
        bumped into) and its behaviour policy (greedy and exploratory
        choices alike) picks only among the moves whose target is not one of
        them, or among all moves when every target is (seed 002's "keeping
        the track path in memory to avoid small loops").
        Only the behaviour changes: the update is still Q-learning's, so the
        learned table's greedy policy is measured as before. Needs an env
        with cells (``jaxqnav.envs.contract.HasTrackMemory``: the grid worlds).
      rule: the update rule, a name of :data:`jaxqnav.learning.rules.RULES`:
        ``"q_learning"`` (the default; Watkins' Q(lambda) when ``lam > 0``),
        ``"sarsa"`` or ``"expected_sarsa"`` (one-step only: ``lam`` must be 0,
        and no ``track_memory``).
    """

    alpha: Any = 0.1
    gamma: Any = 0.95
    epsilon: Any = 0.1
    temperature: Any = 1.0
    max_steps: Any = 100
    exploration: Any = "epsilon_greedy"
    epsilon_schedule: Any = "constant"
    epsilon_end: Any = 0.01
    epsilon_decay: Any = 0.99
    epsilon_decay_episodes: Any = 500
    temperature_schedule: Any = "constant"
    temperature_end: Any = 0.0
    temperature_decay: Any = 0.95
    temperature_decay_episodes: Any = 500
    q_init_low: Any = 0.0
    q_init_high: Any = 0.0
    lam: Any = 0.0
    traces: Any = "replacing"
    trace_cut: Any = "watkins"
    trace_decay: Any = "gamma_lambda"
    trace_reset: Any = "episode"
    track_memory: Any = "off"
    rule: Any = "q_learning"

    def __post_init__(self):
        # Names -> codes. Unflattening inside jit passes arrays/tracers, which
        # are left alone.
        for field in CODE_FIELDS:
            object.__setattr__(self, field, _to_code(field, getattr(self, field)))


HPARAM_FIELDS = tuple(f.name for f in dataclasses.fields(HParams))


def _values(field: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - anything that is not array-like
        raise ValueError(f"{field}: must be a number, got {value!r}") from None
    if arr.dtype == object or not (np.issubdtype(arr.dtype, np.number) or arr.dtype == bool):
        raise ValueError(f"{field}: must be a number, got {value!r}")
    if arr.dtype == bool:
        raise ValueError(f"{field}: must be a number, not a boolean, got {value!r}")
    return arr.astype(np.float64)


def _check(field, value, ok, allowed):
    arr = _values(field, value)
    bad = ~ok(arr)
    if np.any(bad):
        shown = np.asarray(value).ravel()[np.flatnonzero(bad.ravel())[0]]
        shown = shown.item() if hasattr(shown, "item") else shown
        raise ValueError(f"{field}: {shown!r} is outside the allowed range {allowed}")


def _is_traced(value) -> bool:
    return isinstance(value, jax.core.Tracer)


def validate_hparams(hp: HParams) -> None:
    """Check every concrete field of ``hp`` (scalars or arrays) before compiling.

    Traced fields (``train`` called under ``jit``/``vmap``) cannot be checked
    and are skipped.

    Raises:
      ValueError: naming the field, the value and the allowed range.
    """
    if not isinstance(hp, HParams):
        raise TypeError(f"expected HParams, got {type(hp).__name__}")
    if any(_is_traced(leaf) for leaf in jax.tree.leaves(hp)):
        concrete = {f: getattr(hp, f) for f in HPARAM_FIELDS if not _is_traced(getattr(hp, f))}
        defaults = HParams()
        hp = HParams(**{f: concrete.get(f, getattr(defaults, f)) for f in HPARAM_FIELDS})
    finite = np.isfinite
    _check("alpha", hp.alpha, lambda x: finite(x) & (x > 0) & (x <= 1), "(0, 1]")
    _check("gamma", hp.gamma, lambda x: finite(x) & (x >= 0) & (x <= 1), "[0, 1]")
    _check("epsilon", hp.epsilon, lambda x: finite(x) & (x >= 0) & (x <= 1), "[0, 1]")
    _check("temperature", hp.temperature, lambda x: ~np.isnan(x) & (x > 0), "tau > 0 (not NaN)")
    _check("max_steps", hp.max_steps, lambda x: finite(x) & (x >= 1) & (x == np.round(x)) & (x < 2**31),
           "integers >= 1")
    for field, table in CODE_FIELDS.items():
        codes = sorted(table.values())
        _check(field, getattr(hp, field), lambda x, c=codes: np.isin(x, c),
               f"{sorted(table)} (codes {codes})")
    _check("epsilon_end", hp.epsilon_end, lambda x: finite(x) & (x >= 0) & (x <= 1), "[0, 1]")
    _check("temperature_end", hp.temperature_end, lambda x: finite(x) & (x >= 0), "[0, inf)")
    for field in ("epsilon_decay", "temperature_decay"):
        _check(field, getattr(hp, field), lambda x: finite(x) & (x > 0) & (x <= 1), "(0, 1]")
    for field in ("epsilon_decay_episodes", "temperature_decay_episodes"):
        _check(field, getattr(hp, field), lambda x: finite(x) & (x >= 1) & (x == np.round(x)),
               "integers >= 1")
    for field in ("q_init_low", "q_init_high"):
        _check(field, getattr(hp, field), finite, "finite numbers")
    _check("lam", hp.lam, lambda x: finite(x) & (x >= 0) & (x <= 1),
           "[0, 1] (the traces decay by gamma * lam or by lam per step; above 1 they would grow "
           "geometrically and the update diverge)")
    _check_rule_options(hp)
    low, high = np.broadcast_arrays(_values("q_init_low", hp.q_init_low), _values("q_init_high", hp.q_init_high))
    if np.any(low > high):
        raise ValueError(
            f"q_init_high: must be >= q_init_low, got low={low[low > high].ravel()[0]}, "
            f"high={high[low > high].ravel()[0]}"
        )


def _check_rule_options(hp: HParams) -> None:
    """Refuse eligibility traces with a rule that has none, and track memory
    with a rule that reads the behaviour policy's next action or
    probabilities (the trainer draws those without the track)."""
    rule, lam, memory = np.broadcast_arrays(np.asarray(hp.rule), _values("lam", hp.lam), np.asarray(hp.track_memory))
    for code, r in enumerate(RULES):
        mine = rule == code
        if not r.traces and np.any(mine & (lam > 0)):
            raise ValueError(f"lam: {float(lam[mine & (lam > 0)].ravel()[0])} needs eligibility traces, which rule "
                             f"{r.name!r} does not use (Watkins' Q(lambda) is rule 'q_learning' with lam > 0); "
                             f"use lam=0 with {r.name!r}")
        if r.reads and np.any(mine & (memory == TRACK_MEMORY["avoid_revisits"])):
            raise ValueError(f"track_memory: 'avoid_revisits' is implemented for rule 'q_learning' only, "
                             f"not {r.name!r} (it reads the behaviour policy in s', drawn without the track)")


def _working_dtype(field: str):
    return np.int32 if field in _INT_FIELDS or field in CODE_FIELDS else np.float32


def hparams_as_arrays(hp: HParams) -> HParams:
    """``hp`` with every field a jnp array of its working dtype (float32 or int32)."""
    return HParams(**{f: jnp.asarray(getattr(hp, f), dtype=_working_dtype(f)) for f in HPARAM_FIELDS})


def hparams_as_host_arrays(hp: HParams) -> HParams:
    """``hp`` with every field a NumPy array of its working dtype (the host copy that
    :func:`hparams_as_arrays` makes on the device; one ``jax.device_put`` moves it)."""
    return HParams(**{f: np.asarray(getattr(hp, f), dtype=_working_dtype(f)) for f in HPARAM_FIELDS})


class Variant(NamedTuple):
    """Static facts about a batch of hyperparameters that let the trainer
    compile only the code paths that can occur (tuples of int codes), whether
    the average Q-table is tracked, and the episode counts after which the
    final and the average table are also recorded (``snapshots``, increasing;
    needs ``q_mean``)."""

    rules: tuple = tuple(sorted(RULE_KINDS.values()))
    exploration: tuple = tuple(sorted(EXPLORATION_KINDS.values()))
    epsilon_schedule: tuple = tuple(sorted(SCHEDULE_KINDS.values()))
    temperature_schedule: tuple = tuple(sorted(SCHEDULE_KINDS.values()))
    random_q_init: bool = True
    q_mean: bool = True
    traces: bool = True
    snapshots: tuple = ()
    track_memory: bool = True


def _codes_present(value, all_codes) -> tuple:
    try:
        arr = np.asarray(value)
    except Exception:  # noqa: BLE001 - a tracer: anything may occur
        return tuple(sorted(all_codes))
    if arr.dtype == object:
        return tuple(sorted(all_codes))
    return tuple(sorted({int(v) for v in np.unique(arr)}))


def variant_of(hp: HParams) -> Variant:
    """The :class:`Variant` of concrete ``hp`` (every path when values are traced)."""
    if any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(hp)):
        return Variant()
    rules = _codes_present(hp.rule, RULE_KINDS.values())
    exploration = _codes_present(hp.exploration, EXPLORATION_KINDS.values())
    eps = _codes_present(hp.epsilon_schedule, SCHEDULE_KINDS.values())
    tau = _codes_present(hp.temperature_schedule, SCHEDULE_KINDS.values())
    random_init = bool(np.any(np.asarray(hp.q_init_low) != np.asarray(hp.q_init_high)))
    traces = bool(np.any(np.asarray(hp.lam, dtype=np.float64) > 0))
    memory = bool(np.any(np.asarray(hp.track_memory) == TRACK_MEMORY["avoid_revisits"]))
    return Variant(rules=rules, exploration=exploration, epsilon_schedule=eps, temperature_schedule=tau,
                   random_q_init=random_init, traces=traces, track_memory=memory)


# Named hyperparameter presets of the seed papers: ``HParams(**PRESETS[name])``
# or ``HParams.preset(name, **overrides)``.
PRESETS = {
    # seed 001, Table II: softmax with T0 = 25 decaying by 0.95 per epoch
    "seed001_softmax": dict(exploration="boltzmann", temperature=25.0, temperature_schedule="exponential",
                            temperature_decay=0.95, temperature_end=0.0, alpha=0.5, gamma=0.9, max_steps=300),
    # seed 001's epsilon-greedy comparison (its epsilon is not given: 0.1 chosen here [001.2])
    "seed001_egreedy": dict(exploration="epsilon_greedy", epsilon=0.1, alpha=0.5, gamma=0.9, max_steps=300),
    # seed 001's epsilon-greedy as it describes it, shrinking over training
    # (values not given: 1 x 0.95 per epoch, the softmax temperature's rate, floor 0.01, chosen here [001.2])
    "seed001_egreedy_decaying": dict(exploration="epsilon_greedy", epsilon=1.0, epsilon_schedule="exponential",
                                     epsilon_decay=0.95, epsilon_end=0.01, alpha=0.5, gamma=0.9, max_steps=300),
    # seed 000 as written (Steps 5-6): Boltzmann selection, e(s, a) <- 1 and
    # Q <- Q + alpha delta e with no decay, no cut and e = 0 only once (Step 1),
    # delta without a discount (Step 5: gamma 1); the temperature schedule,
    # alpha and the steps per cycle are not given (as in "seed000")
    "seed000_paper": dict(exploration="boltzmann", temperature=1.0, temperature_schedule="exponential",
                          temperature_decay=0.99, temperature_end=0.05, alpha=0.5, gamma=1.0, lam=1.0,
                          trace_decay="lambda", traces="replacing", trace_cut="none", trace_reset="never",
                          max_steps=2000),
    # seed 000, jaxqnav's variant: Watkins' Q(lambda) (decay gamma * lambda, the
    # traces cut after an exploratory action and reset per cycle), gamma 0.95;
    # temperature, alpha, lambda and the steps per cycle chosen here [000.2] (the
    # README's departures table)
    "seed000": dict(exploration="boltzmann", temperature=1.0, temperature_schedule="exponential",
                    temperature_decay=0.99, temperature_end=0.05, alpha=0.5, gamma=0.95, lam=0.7,
                    traces="replacing", trace_cut="watkins", max_steps=2000),
    # seed 003's defaults
    "seed003": dict(alpha=0.1, gamma=0.95, epsilon=0.1, max_steps=100),
}


def _preset(cls, name: str, **overrides) -> "HParams":
    """The named preset (see :data:`PRESETS`), with any field overridden."""
    if name not in PRESETS:
        raise ValueError(f"preset: unknown name {name!r}; valid: {sorted(PRESETS)}")
    return cls(**{**PRESETS[name], **overrides})


HParams.preset = classmethod(_preset)
