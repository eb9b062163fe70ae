"""Any finite MDP given by its arrays: transitions, rewards, start, terminal states.

``env, params = tabular_mdp(transitions, rewards, start, terminal)`` turns the
arrays of a user's own Markov decision process into an environment that
:func:`jaxqnav.train`, :func:`jaxqnav.sweep`, :func:`jaxqnav.evaluate` and
the exact planners (:func:`jaxqnav.planning.cell_model`, then
``value_iteration``, ``success_probability_optimal``, ``policy_evaluation``,
...) use exactly as they use a grid world. Every array lives in the traced
:class:`TabularParams`, so a batch of MDPs with the same numbers of states
and actions is one ``vmap`` (``tabular_mdp`` accepts leading batch axes).
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

from .._pytree import pytree_dataclass
from .. import rng
from .contract import ResetOutput, StepInfo, StepOutput

__all__ = ["TabularSpec", "TabularParams", "TabularState", "TabularMDP", "TabularModel", "TabularStepInfo",
           "tabular_mdp", "frozen_lake", "FROZEN_LAKE_4X4"]

# Rows of ``transitions`` must sum to 1 within this (float32 inputs included).
ROW_SUM_TOLERANCE = 1e-5


@dataclasses.dataclass(frozen=True)
class TabularSpec:
    """Static sizes of a tabular MDP (changing them recompiles).

    Attributes:
      num_states: S >= 1; num_actions: A >= 1.
    """

    num_states: int = 2
    num_actions: int = 1

    def __post_init__(self):
        for name in ("num_states", "num_actions"):
            value = getattr(self, name)
            if not isinstance(value, (int, np.integer)) or isinstance(value, bool) or value < 1:
                raise ValueError(f"{name}: must be an integer >= 1, got {value!r}")


@pytree_dataclass
class TabularParams:
    """Traced arrays of a tabular MDP (every field may carry leading batch axes).

    Attributes:
      transitions: float32 ``[S, A, S]``, ``P(s' | s, a)``; each row sums to 1.
      rewards: float32 ``[S, A, S]``, the reward of the transition
        ``(s, a, s')`` (a ``[S, A]`` input is broadcast over ``s'``).
      start: float32 ``[S]``, the distribution of the first state.
      terminal: bool ``[S]``: reaching such a state ends the episode (no
        bootstrap from it: ``V(terminal) = 0``).
      goal: bool ``[S]``: the states that count as ``success`` (default the
        terminal states; FrozenLake's goal but not its holes).
    """

    transitions: Any
    rewards: Any
    start: Any
    terminal: Any
    goal: Any


@pytree_dataclass
class TabularState:
    """Attributes: state: int32, the current state index."""

    state: Any


# The step info of every env (:class:`jaxqnav.envs.StepInfo`): ``collision``
# is always False (a tabular MDP has none), ``success`` is "the new state is
# a goal state". The old name stays for code that imported it.
TabularStepInfo = StepInfo


@pytree_dataclass
class TabularModel:
    """The exact model of a tabular MDP, for :mod:`jaxqnav.planning`.

    Attributes:
      transitions: float32 ``[S, A, S]``.
      reward: float32 ``[S, A]``, the expected reward ``sum_s' P(s'|s,a) r(s,a,s')``.
      terminal, goal: bool ``[S]``.
      start: float32 ``[S]`` start distribution.
      valid_move: bool ``[S, A]``, all True (every action is available).
    """

    transitions: Any
    reward: Any
    terminal: Any
    goal: Any
    start: Any
    valid_move: Any


def _sample(word, probabilities):
    """The index drawn from ``probabilities`` ``[S]`` by one uniform word
    (inverse CDF; ``u`` scaled by the total so float32 rounding of the
    cumulative sum can never pick a state of probability 0)."""
    cdf = jnp.cumsum(probabilities)
    u = rng.uniform_unit(word) * cdf[-1]
    return jnp.argmax(cdf > u).astype(jnp.int32)


@dataclasses.dataclass(frozen=True)
class TabularMDP:
    """A finite MDP given by arrays (see :class:`TabularParams`).

    Observation: int32 state index in ``[0, S)``.
    Actions: ``A`` actions named ``a0, a1, ...`` (``action_names`` may be given).
    Reward: ``rewards[s, a, s']`` of the transition taken.
    Dynamics: ``reset`` draws ``s_0 ~ start``; ``step`` draws ``s' ~
      transitions[s, a]`` with one uniform word of the step key (inverse CDF).
    Termination vs truncation: ``terminated`` is ``terminal[s']``; the horizon
      belongs to the caller (``HParams.max_steps``), so ``truncated`` is False.
    Info: ``success`` is ``goal[s']``; ``collision`` is always False.
    """

    spec: TabularSpec = TabularSpec()
    name: str = "TabularMDP"
    action_labels: tuple | None = None

    spec_class = TabularSpec
    params_class = TabularParams

    @property
    def num_states(self) -> int:
        return self.spec.num_states

    @property
    def num_actions(self) -> int:
        return self.spec.num_actions

    @property
    def action_names(self) -> tuple[str, ...]:
        if self.action_labels is not None:
            return tuple(self.action_labels)
        return tuple(f"a{i}" for i in range(self.spec.num_actions))

    # ---------------------------------------------------------------- params
    def make_params(self, transitions, rewards, start, terminal, goal=None) -> TabularParams:
        """Validated :class:`TabularParams` (leading batch axes allowed, shared by all arrays).

        Raises:
          ValueError: one line naming the field and, where it applies, the
            state and action: shapes that disagree, a negative or non-finite
            probability, a transition row or start distribution that does not
            sum to 1, a terminal or goal mask of the wrong length, start
            probability on a terminal state.
        """
        s, a = self.spec.num_states, self.spec.num_actions
        p = _float_array("transitions", transitions)
        if p.ndim < 3 or p.shape[-3:] != (s, a, s):
            raise ValueError(f"transitions: expected shape [..., S, A, S] = [..., {s}, {a}, {s}], got {p.shape}")
        batch = p.shape[:-3]
        _check_probabilities("transitions", p, lambda idx: f"state {idx[-3]}, action {idx[-2]}, next state "
                                                         f"{idx[-1]}" + _batch_text(idx[:-3]))
        sums = p.sum(axis=-1)
        bad = np.abs(sums - 1.0) > ROW_SUM_TOLERANCE
        if bad.any():
            idx = tuple(int(i) for i in np.argwhere(bad)[0])
            raise ValueError(f"transitions: the row of state {idx[-2]}, action {idx[-1]}{_batch_text(idx[:-2])} sums "
                             f"to {sums[idx]:.6g}, not 1 (P(s' | s, a) over s')")
        r = _float_array("rewards", rewards)
        if r.shape == batch + (s, a):
            r = np.broadcast_to(r[..., None], batch + (s, a, s))
        if r.shape != batch + (s, a, s):
            raise ValueError(f"rewards: expected shape {list(batch) + [s, a]} ([S, A]) or {list(batch) + [s, a, s]} "
                             f"([S, A, S]), got {list(r.shape)}")
        if not np.isfinite(r).all():
            idx = tuple(int(i) for i in np.argwhere(~np.isfinite(r))[0])
            raise ValueError(f"rewards: non-finite value at state {idx[-3]}, action {idx[-2]}, next state {idx[-1]}")
        d = _float_array("start", start)
        if d.shape != batch + (s,):
            raise ValueError(f"start: expected a distribution over the {s} states, shape {list(batch) + [s]}, "
                             f"got {list(d.shape)}")
        _check_probabilities("start", d, lambda idx: f"state {idx[-1]}" + _batch_text(idx[:-1]))
        total = d.sum(axis=-1)
        if (np.abs(total - 1.0) > ROW_SUM_TOLERANCE).any():
            raise ValueError(f"start: the distribution sums to {np.ravel(total)[0]:.6g}, not 1")
        term = _mask("terminal", terminal, batch + (s,))
        g = term if goal is None else _mask("goal", goal, batch + (s,))
        on_terminal = (d > 0) & term
        if on_terminal.any():
            idx = tuple(int(i) for i in np.argwhere(on_terminal)[0])
            raise ValueError(f"start: probability {d[idx]:.6g} on terminal state {idx[-1]}{_batch_text(idx[:-1])}; "
                             "an episode must start in a non-terminal state")
        return TabularParams(transitions=jnp.asarray(p, jnp.float32), rewards=jnp.asarray(r, jnp.float32),
                             start=jnp.asarray(d, jnp.float32), terminal=jnp.asarray(term),
                             goal=jnp.asarray(g))

    def validate_params(self, params: TabularParams) -> None:
        """Re-check concrete params (e.g. after ``params.replace``); traced ones are left alone."""
        if any(isinstance(x, jax.core.Tracer) for x in jax.tree.leaves(params)):
            return
        self.make_params(**{f.name: np.asarray(getattr(params, f.name)) for f in dataclasses.fields(params)})

    def has_exact_model(self, params: TabularParams) -> bool:
        """Always: the arrays are the model."""
        return True

    def start_distribution(self, params: TabularParams) -> jax.Array:
        """float32 ``[S]``: ``params.start``."""
        return jnp.asarray(params.start, jnp.float32)

    def exact_model(self, params: TabularParams) -> TabularModel:
        """The model :mod:`jaxqnav.planning` solves (params may be traced)."""
        p = jnp.asarray(params.transitions, jnp.float32)
        expected = jnp.sum(p * params.rewards, axis=-1)
        return TabularModel(transitions=p, reward=expected.astype(jnp.float32),
                            terminal=jnp.asarray(params.terminal, bool), goal=jnp.asarray(params.goal, bool),
                            start=jnp.asarray(params.start, jnp.float32),
                            valid_move=jnp.ones(p.shape[:-1], bool))

    # ------------------------------------------------------------------- API
    def reset(self, key: jax.Array, params: TabularParams) -> ResetOutput:
        """``ResetOutput(obs, state)`` with ``s_0 ~ params.start`` (one word of ``key``)."""
        (word,) = rng.stream_words(*rng.key_words(key), 1)
        s0 = _sample(word, params.start)
        return ResetOutput(s0, TabularState(state=s0))

    def step(self, key: jax.Array, state: TabularState, action: jax.Array, params: TabularParams) -> StepOutput:
        """``StepOutput(obs, state, reward, terminated, truncated, info)``; ``s' ~ transitions[s, a]``."""
        (word,) = rng.stream_words(*rng.key_words(key), 1)
        s = state.state
        nxt = _sample(word, params.transitions[s, action])
        reward = params.rewards[s, action, nxt].astype(jnp.float32)
        terminated = params.terminal[nxt]
        info = StepInfo(collision=jnp.bool_(False), success=params.goal[nxt])
        return StepOutput(nxt, TabularState(state=nxt), reward, terminated, jnp.bool_(False), info)


def tabular_mdp(transitions, rewards, start, terminal, goal=None, *, name: str = "TabularMDP",
                action_names=None):
    """An environment from the arrays of a finite MDP.

    Every array may carry the same leading batch axes (a batch of MDPs of the same size, for
    ``jax.vmap``).

    Args:
      transitions: ``[S, A, S]`` probabilities ``P(s' | s, a)`` (rows sum to 1).
      rewards: ``[S, A]`` or ``[S, A, S]``.
      start: ``[S]`` start distribution (e.g. one-hot).
      terminal: bool ``[S]`` terminal mask.
      goal: optional bool ``[S]``: the states that count as success (default
        ``terminal``).
      name: the env's name (stored in sweep results).
      action_names: optional ``A`` labels (default ``a0, a1, ...``).

    Returns:
      ``(env, params)``: a :class:`TabularMDP` and its :class:`TabularParams`.

    Raises:
      ValueError: see :meth:`TabularMDP.make_params`.
    """
    p = np.asarray(transitions)
    if p.ndim < 3 or p.shape[-1] != p.shape[-3]:
        raise ValueError(f"transitions: expected shape [..., S, A, S] (the first and last axes are states), "
                         f"got {list(p.shape)}")
    s, a = int(p.shape[-3]), int(p.shape[-2])
    if action_names is not None and len(action_names) != a:
        raise ValueError(f"action_names: expected {a} names, got {len(action_names)}")
    env = TabularMDP(TabularSpec(num_states=s, num_actions=a), name=name,
                     action_labels=None if action_names is None else tuple(str(x) for x in action_names))
    return env, env.make_params(transitions, rewards, start, terminal, goal)


FROZEN_LAKE_4X4 = ("SFFF", "FHFH", "FFFH", "HFFG")


def frozen_lake(desc=FROZEN_LAKE_4X4, slippery: bool = True):
    """Gymnasium's FrozenLake-v1 as a tabular MDP, from its transition rule
    (``gymnasium/envs/toy_text/frozen_lake.py``): actions left, down, right,
    up (0-3); with ``slippery`` the move goes in each of the directions
    ``(a - 1) % 4, a, (a + 1) % 4`` with probability 1/3 (clipped at the
    border), else in direction ``a``; reward 1 on entering ``G``; entering
    ``G`` or ``H`` ends the episode; the start is uniform over the ``S``
    cells. ``goal`` is the ``G`` cells (holes end an episode unsuccessfully).

    Args:
      desc: rows of ``S`` start, ``F`` frozen, ``H`` hole, ``G`` goal.
      slippery: gymnasium's ``is_slippery``.

    Returns:
      ``(env, params)`` of :func:`tabular_mdp` (states ``row * ncol + col``).
    """
    rows = [str(r) for r in desc]
    nrow, ncol = len(rows), len(rows[0])
    if any(len(r) != ncol for r in rows) or not set("".join(rows)) <= set("SFHG"):
        raise ValueError(f"desc: expected equal rows of 'S', 'F', 'H', 'G', got {rows}")
    flat = "".join(rows)
    n = nrow * ncol
    deltas = ((0, -1), (1, 0), (0, 1), (-1, 0))  # left, down, right, up
    transitions, rewards = np.zeros((n, 4, n)), np.zeros((n, 4, n))
    for s in range(n):
        r, c = divmod(s, ncol)
        for a in range(4):
            if flat[s] in "GH":
                transitions[s, a, s] = 1.0  # absorbing (never reached by the trainer: terminal)
                continue
            for b in ((a - 1) % 4, a, (a + 1) % 4) if slippery else (a,):
                rr = min(max(r + deltas[b][0], 0), nrow - 1)
                cc = min(max(c + deltas[b][1], 0), ncol - 1)
                t = rr * ncol + cc
                transitions[s, a, t] += 1.0 / 3.0 if slippery else 1.0
                rewards[s, a, t] = float(flat[t] == "G")
    start = np.array([ch == "S" for ch in flat], float)
    if start.sum() == 0:
        raise ValueError("desc: no start cell 'S'")
    return tabular_mdp(transitions, rewards, start / start.sum(), np.array([ch in "GH" for ch in flat]),
                       goal=np.array([ch == "G" for ch in flat]), name="FrozenLake",
                       action_names=("left", "down", "right", "up"))


def _batch_text(idx) -> str:
    return f" (batch index {tuple(idx)})" if len(idx) else ""


def _float_array(name: str, value) -> np.ndarray:
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected an array of numbers, got {type(value).__name__}") from None
    return arr


def _check_probabilities(name: str, arr: np.ndarray, where) -> None:
    bad = ~np.isfinite(arr) | (arr < 0)
    if bad.any():
        idx = tuple(int(i) for i in np.argwhere(bad)[0])
        kind = "negative" if np.isfinite(arr[idx]) else "non-finite"
        raise ValueError(f"{name}: {kind} probability {arr[idx]:.6g} at {where(idx)}")


def _mask(name: str, value, shape) -> np.ndarray:
    arr = np.asarray(value)
    if arr.shape != shape:
        raise ValueError(f"{name}: expected a mask over the {shape[-1]} states, shape {list(shape)}, "
                         f"got {list(arr.shape)}")
    if arr.dtype != bool:
        if not np.isin(arr, (0, 1)).all():
            raise ValueError(f"{name}: entries must be booleans (or 0/1)")
        arr = arr.astype(bool)
    return arr
