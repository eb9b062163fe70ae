"""Gymnasium both ways: a jaxqnav world as a ``gymnasium.Env`` or ``gymnasium.vector.VectorEnv``,
and a Gymnasium world with a toy-text transition table as a jaxqnav tabular MDP.

Gymnasium is an optional extra (``pip install "jaxqnav[gym]"``). Importing this module registers
every jaxqnav id with Gymnasium under the ``jaxqnav/`` namespace, with its version::

    import gymnasium, jaxqnav.gym
    env = gymnasium.make("jaxqnav/TeleportGrid-10x10-v0")
    # or, without the import: gymnasium.make("jaxqnav.gym:jaxqnav/TeleportGrid-10x10-v0")

* :func:`to_gymnasium` wraps ``(env, params)`` as a ``gymnasium.Env``: ``Discrete`` observation
  and action spaces (jaxqnav observations are state indices), ``reset(seed=...)`` reproducible,
  ``info`` with ``collision`` and ``success`` (and ``action_mask`` where the world restricts the
  actions), truncation at ``max_steps`` (the horizon T of :class:`jaxqnav.HParams`).
* :func:`to_vector_env` runs ``num_envs`` copies as one jitted ``vmap`` per step, with
  Gymnasium's next-step autoreset (its default) or same-step autoreset; it returns what
  ``gymnasium.vector.SyncVectorEnv`` over :func:`to_gymnasium` copies returns, to the bit (the
  tests check it).
* :func:`from_gymnasium` turns an env exposing ``unwrapped.P`` (FrozenLake, CliffWalking, Taxi)
  into a :func:`jaxqnav.envs.tabular_mdp`, so jaxqnav's exact planners and trainers apply.

Randomness: ``reset(seed=s)`` keys the env with ``jax.random.key`` of ``s``'s low 32-bit word
folded with its high word (``s`` modulo 2**64);
episode ``k`` after it (0 the first) draws from ``fold_in(key, k)``: its reset from
``fold_in(., 0)``, its step ``t`` (1, 2, ...) from ``fold_in(., t)``. ``reset()`` without a seed
starts the next episode, or on a fresh env draws the key from Gymnasium's ``np_random``. A vector
env seeded with ``s`` keys copy ``i`` with ``s + i``, as ``SyncVectorEnv`` does.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np

try:
    import gymnasium
    from gymnasium import spaces
    from gymnasium.vector import AutoresetMode, VectorEnv
    from gymnasium.vector.utils import batch_space
except ImportError as err:  # pragma: no cover - exercised where gymnasium is absent
    raise ImportError("jaxqnav.gym needs Gymnasium: pip install 'jaxqnav[gym]' (or pip install gymnasium)") from err

import jax
import jax.numpy as jnp

from .envs.contract import Environment, env_allowed_actions

__all__ = ["to_gymnasium", "to_vector_env", "from_gymnasium", "JaxqnavEnv", "JaxqnavVectorEnv",
           "register_gymnasium_envs", "gymnasium_id", "DEFAULT_MAX_STEPS"]

# The horizon T a registered id gets from gymnasium.make (the HParams preset for its seed study;
# HParams' own default, 100, elsewhere).
DEFAULT_MAX_STEPS = {"PointRobot-Goal-30": 2000, "PointRobot-Goal-40": 2000, "PointRobot-Lidar": 300}


def _check_max_steps(max_steps) -> int:
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or not 1 <= max_steps < 2**31:
        raise ValueError(f"max_steps: {max_steps!r} is not an integer in [1, 2**31) (the horizon T: an episode is "
                         "truncated after that many steps)")
    return int(max_steps)


def _check_env(env, params) -> None:
    if not isinstance(env, Environment):
        raise ValueError(f"env: {type(env).__name__} does not satisfy jaxqnav.envs.Environment (reset, step, "
                         "num_states, num_actions, ...)")
    env.validate_params(params)


def _base_key(seed) -> jax.Array:
    """``jax.random.key`` of a seed's low 32-bit word, folded with its high word."""
    seed = int(seed)
    if seed < 0:
        raise ValueError(f"seed: {seed} is negative (allowed: integers >= 0)")
    seed %= 2**64
    return jax.random.fold_in(jax.random.key(seed % 2**32), seed >> 32)


@functools.lru_cache(maxsize=64)
def _functions(env):
    """Jitted :func:`_copy_functions`."""
    reset, step = _copy_functions(env)
    return jax.jit(reset), jax.jit(step)


def _copy_functions(env):
    """``reset(base, episode, params)`` and ``step(base, episode, t, state, action, params)`` of
    one env copy (the key scheme of the module docstring)."""

    def reset(base, episode, params):
        obs, state = env.reset(jax.random.fold_in(jax.random.fold_in(base, episode), 0), params)
        return obs, state, _mask(state, params)

    def step(base, episode, t, state, action, params):
        key = jax.random.fold_in(jax.random.fold_in(base, episode), t)
        out = env.step(key, state, action, params)
        return out.obs, out.state, out.reward, out.terminated, out.truncated, out.info, _mask(out.state, params)

    def _mask(state, params):
        allowed = env_allowed_actions(env, state, params)
        return jnp.ones(env.num_actions, bool) if allowed is None else allowed

    return reset, step


class JaxqnavEnv(gymnasium.Env):
    """One jaxqnav world as a ``gymnasium.Env`` (see :func:`to_gymnasium`)."""

    metadata = {"render_modes": []}

    def __init__(self, env, params, max_steps: int = 100):
        _check_env(env, params)
        self.env, self.params = env, params
        self.max_steps = _check_max_steps(max_steps)
        self.observation_space = spaces.Discrete(env.num_states)
        self.action_space = spaces.Discrete(env.num_actions)
        self.action_names = tuple(env.action_names)
        self._masks = bool(getattr(env, "masks_actions", False))
        self._reset_fn, self._step_fn = _functions(env)
        self._base = None
        self._episode = 0
        self._t = 0
        self._state = None
        self._ended = True

    def reset(self, *, seed: int | None = None, options: dict | None = None):
        """Start an episode; ``seed`` re-keys the env (see the module docstring).

        Returns:
          ``(obs, info)``: the state index (int) and ``{}`` (``{"action_mask": ...}`` where the
          world restricts the actions).
        """
        if seed is not None:
            _base_key(seed)  # refuses a negative seed with the field named
        super().reset(seed=seed)
        if seed is not None or self._base is None:
            self._base = _base_key(seed if seed is not None else self.np_random.integers(2**63))
            self._episode = 0
        else:
            self._episode += 1
        obs, self._state, mask = self._reset_fn(self._base, np.int32(self._episode), self.params)
        self._t, self._ended = 0, False
        return int(obs), self._info(None, mask)

    def step(self, action):
        """Take ``action``.

        Returns:
          ``(obs, reward, terminated, truncated, info)``; ``truncated`` is True when the world
          truncates or ``max_steps`` steps have been taken; ``info`` holds ``collision`` and
          ``success`` (bools).

        Raises:
          ValueError: ``action`` outside the action space.
          RuntimeError: no episode is running (call ``reset``).
        """
        if not self.action_space.contains(action):
            raise ValueError(f"action: {action!r} is outside the action space Discrete({self.action_space.n}) "
                             f"(allowed: integers 0 to {self.action_space.n - 1})")
        if self._ended:
            raise RuntimeError("step: no episode is running (the last one ended, or reset was never called); "
                               "call reset()")
        self._t += 1
        obs, self._state, reward, terminated, truncated, info, mask = self._step_fn(
            self._base, np.int32(self._episode), np.int32(self._t), self._state, np.int32(action), self.params)
        terminated = bool(terminated)
        truncated = bool(truncated) or self._t >= self.max_steps
        self._ended = terminated or truncated
        return int(obs), float(reward), terminated, truncated, self._info(info, mask)

    def _info(self, info, mask) -> dict[str, Any]:
        out = {} if info is None else {"collision": bool(info.collision), "success": bool(info.success)}
        if self._masks:
            out["action_mask"] = np.asarray(mask, np.int8)
        return out


def to_gymnasium(env, params, max_steps: int = 100) -> JaxqnavEnv:
    """``(env, params)`` as a ``gymnasium.Env``.

    Args:
      env: a jaxqnav environment (``jq.make(...)[0]``, a tabular MDP, your own).
      params: its params (one world: no batch axes).
      max_steps: the horizon T: an episode is truncated after this many steps (as
        ``HParams.max_steps`` truncates a training episode).

    Returns:
      a :class:`JaxqnavEnv` (``observation_space = Discrete(env.num_states)``,
      ``action_space = Discrete(env.num_actions)``).

    Raises:
      ValueError: an object that is not a jaxqnav environment, bad params, or a bad ``max_steps``.
    """
    return JaxqnavEnv(env, params, max_steps)


def _rows_where(where, new, old):
    """Per copy (leading axis), ``new`` where ``where`` else ``old``, leaf by leaf of a pytree."""
    def one(a, b):
        return jnp.where(where.reshape(where.shape + (1,) * (a.ndim - 1)), a, b)

    return jax.tree.map(one, new, old)


@functools.lru_cache(maxsize=64)
def _vector_functions(env):
    """Jitted batched reset and step of :class:`JaxqnavVectorEnv` (one vmap over the copies)."""
    reset_one, step_one = _copy_functions(env)
    reset_batch = jax.vmap(reset_one, in_axes=(0, 0, None))

    def reset(base, episode, params, state, obs, mask, where):
        return _rows_where(where, reset_batch(base, episode, params), (obs, state, mask))

    def step(base, episode, t, state, action, params, reset_first, same_step, max_steps):
        """One step of every copy. Next-step autoreset: copies with ``reset_first`` reset
        instead (reward 0, no end). Same-step autoreset (``same_step``): copies whose episode
        ends reset at once; ``final_obs``/``final_mask`` keep what the step returned."""
        episode = episode + reset_first
        t = jnp.where(reset_first, 0, t + 1)
        obs, s, reward, term, trunc, info, mask = jax.vmap(step_one, in_axes=(0, 0, 0, 0, 0, None))(
            base, episode, t, state, action, params)
        term = term & ~reset_first
        trunc = (trunc | (t >= max_steps)) & ~reset_first
        reward = jnp.where(reset_first, 0.0, reward)
        restart = same_step & (term | trunc)  # same-step autoreset: the next episode starts now
        episode = episode + restart
        again = reset_first | restart
        final_obs, final_mask = obs, mask
        obs, s, mask = _rows_where(again, reset_batch(base, episode, params), (obs, s, mask))
        t = jnp.where(restart, 0, t)
        return obs, s, reward, term, trunc, info.collision, info.success, mask, final_obs, final_mask, episode, t

    return jax.jit(reset_batch), jax.jit(reset), jax.jit(step)


class JaxqnavVectorEnv(VectorEnv):
    """``num_envs`` copies of one jaxqnav world as a ``gymnasium.vector.VectorEnv`` (see
    :func:`to_vector_env`)."""

    def __init__(self, env, params, num_envs: int, max_steps: int = 100,
                 autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP):
        _check_env(env, params)
        if isinstance(num_envs, bool) or not isinstance(num_envs, (int, np.integer)) or num_envs < 1:
            raise ValueError(f"num_envs: {num_envs!r} is not an integer >= 1 (the number of copies)")
        try:
            mode = AutoresetMode(autoreset_mode)
        except ValueError:
            raise ValueError(f"autoreset_mode: {autoreset_mode!r} is not one of 'NextStep', 'SameStep'") from None
        if mode not in (AutoresetMode.NEXT_STEP, AutoresetMode.SAME_STEP):
            raise ValueError(f"autoreset_mode: {mode.value!r} is not supported (allowed: 'NextStep', 'SameStep')")
        self.env, self.params = env, params
        self.num_envs = int(num_envs)
        self.max_steps = _check_max_steps(max_steps)
        self.autoreset_mode = mode
        self.metadata = {"autoreset_mode": mode}
        self.single_observation_space = spaces.Discrete(env.num_states)
        self.single_action_space = spaces.Discrete(env.num_actions)
        self.observation_space = batch_space(self.single_observation_space, self.num_envs)
        self.action_space = batch_space(self.single_action_space, self.num_envs)
        self.action_names = tuple(env.action_names)
        self._masks = bool(getattr(env, "masks_actions", False))
        self._reset_all_fn, self._reset_fn, self._step_fn = _vector_functions(env)
        self._base = None
        self._episode = np.zeros(self.num_envs, np.int32)
        self._t = np.zeros(self.num_envs, np.int32)
        self._state = self._obs = self._mask = None
        self._autoreset = np.zeros(self.num_envs, bool)
        self._rng = np.random.default_rng()

    def reset(self, *, seed: int | list | None = None, options: dict | None = None):
        """Reset every copy (or those of ``options["reset_mask"]``); ``seed``: None, an int
        (copy ``i`` gets ``seed + i``) or one seed (or None) per copy.

        Returns:
          ``(obs, info)``: int64 ``[num_envs]`` and ``{}`` (``action_mask`` where the world
          restricts the actions).
        """
        n = self.num_envs
        options = dict(options or {})
        where = np.ones(n, bool)
        if "reset_mask" in options:
            where = np.asarray(options.pop("reset_mask"))
            if where.shape != (n,) or where.dtype != np.bool_ or not where.any():
                raise ValueError(f"options['reset_mask']: expected a bool array of shape ({n},) with a True, "
                                 f"got {where!r}")
        if seed is None:
            seeds = [None] * n
        elif isinstance(seed, (int, np.integer)) and not isinstance(seed, bool):
            seeds = [int(seed) + i for i in range(n)]
        else:
            seeds = list(seed)
            if len(seeds) != n:
                raise ValueError(f"seed: {len(seeds)} seeds for num_envs={n}")
        if self._base is None:  # a fresh vector env: unseeded copies draw their key
            bases = [s if s is not None else int(self._rng.integers(2**63)) for s in seeds]
            self._base = jnp.stack([_base_key(s) for s in bases])
            self._episode[:] = 0
        else:
            fresh = [i for i, s in enumerate(seeds) if s is not None and where[i]]
            if fresh:
                self._base = self._base.at[np.array(fresh)].set(jnp.stack([_base_key(seeds[i]) for i in fresh]))
            for i in range(n):
                if where[i]:
                    self._episode[i] = 0 if seeds[i] is not None else self._episode[i] + 1
        if self._state is None:  # first reset: every copy
            where = np.ones(n, bool)
            obs, state, mask = self._reset_all_fn(self._base, jnp.asarray(self._episode), self.params)
        else:
            obs, state, mask = self._reset_fn(self._base, jnp.asarray(self._episode), self.params, self._state,
                                              self._obs, self._mask, jnp.asarray(where))
        self._obs, self._state, self._mask = obs, state, mask
        self._t[where] = 0
        self._autoreset[where] = False
        info = {}
        if self._masks:
            info = {"action_mask": np.where(where[:, None], np.asarray(mask, np.int8), 0), "_action_mask": where}
        return np.asarray(obs, np.int64), info

    def step(self, actions):
        """Step every copy (next-step mode: copies whose episode ended last step reset instead,
        reward 0; same-step mode: copies whose episode ends reset at once, their last
        observation and info in ``info["final_obs"]`` / ``info["final_info"]``).

        Returns:
          ``(obs, rewards, terminations, truncations, info)``: int64, float64, bool, bool arrays
          of ``[num_envs]``; ``info`` as ``SyncVectorEnv`` builds it (``collision``, ``success``
          and their ``_collision``/``_success`` masks).

        Raises:
          ValueError: actions of the wrong shape or outside the action space.
          RuntimeError: ``reset`` was never called.
        """
        if self._state is None:
            raise RuntimeError("step: call reset() first")
        a = np.asarray(actions)
        if a.shape != (self.num_envs,) or not np.issubdtype(a.dtype, np.integer):
            raise ValueError(f"actions: expected {self.num_envs} integers (one per copy), got {actions!r}")
        bad = np.flatnonzero((a < 0) | (a >= self.env.num_actions))
        if bad.size:
            raise ValueError(f"actions: copy {int(bad[0])} has action {int(a[bad[0]])}, outside Discrete("
                             f"{self.env.num_actions}) (allowed: 0 to {self.env.num_actions - 1})")
        next_step = self.autoreset_mode == AutoresetMode.NEXT_STEP
        reset_first = self._autoreset if next_step else np.zeros(self.num_envs, bool)
        out = self._step_fn(self._base, jnp.asarray(self._episode), jnp.asarray(self._t), self._state,
                            jnp.asarray(a, jnp.int32), self.params, jnp.asarray(reset_first),
                            jnp.bool_(not next_step), jnp.int32(self.max_steps))
        obs, state, reward, term, trunc, collision, success, mask, final_obs, final_mask, episode, t = out
        term, trunc = np.asarray(term), np.asarray(trunc)
        collision, success = np.asarray(collision), np.asarray(success)
        ended = term | trunc
        info = {}
        if next_step:
            stepped = ~reset_first
        else:  # same-step autoreset: the ended copies' last observation and info
            stepped = ~ended
            if ended.any():
                info["final_obs"] = np.array([int(o) if e else None for o, e in zip(np.asarray(final_obs), ended)],
                                             object)
                info["_final_obs"] = ended.copy()
                info["final_info"] = self._step_info(collision, success, np.asarray(final_mask, np.int8), ended,
                                                     ended)
                info["_final_info"] = ended.copy()
        # every copy has a step's info or a reset's (which holds only the action mask)
        info.update(self._step_info(collision, success, np.asarray(mask, np.int8), stepped,
                                    np.ones(self.num_envs, bool)))
        self._obs, self._state, self._mask = obs, state, mask
        self._episode, self._t = np.array(episode, np.int32), np.array(t, np.int32)
        self._autoreset = ended if next_step else np.zeros(self.num_envs, bool)
        return (np.asarray(obs, np.int64), np.asarray(reward, np.float64), term, trunc, info)

    def _step_info(self, collision, success, mask, where, has_mask) -> dict[str, Any]:
        """Infos as ``SyncVectorEnv`` merges the copies' dicts: a key appears where any copy has
        it (``collision``/``success`` for the copies in ``where``, ``action_mask`` for those in
        ``has_mask``), its values zero elsewhere, with a ``_key`` mask."""
        info = {}
        if where.any():
            info["collision"] = np.where(where, collision, False)
            info["_collision"] = where.copy()
            info["success"] = np.where(where, success, False)
            info["_success"] = where.copy()
        if self._masks and has_mask.any():
            info["action_mask"] = np.where(has_mask[:, None], mask, 0).astype(np.int8)
            info["_action_mask"] = has_mask.copy()
        return info


def to_vector_env(env, params, num_envs: int, max_steps: int = 100,
                  autoreset_mode: str | AutoresetMode = AutoresetMode.NEXT_STEP) -> JaxqnavVectorEnv:
    """``num_envs`` copies of ``(env, params)`` as a ``gymnasium.vector.VectorEnv`` whose step is
    one jitted ``vmap`` over the copies.

    Args:
      env, params: one jaxqnav world (as for :func:`to_gymnasium`).
      num_envs: the number of copies, >= 1.
      max_steps: the horizon T of each copy's episodes.
      autoreset_mode: Gymnasium's ``AutoresetMode.NEXT_STEP`` (``"NextStep"``, the default: the
        step after an episode ends resets that copy, ignores its action, reward 0) or
        ``SAME_STEP`` (``"SameStep"``: the copy resets in the step that ends it; the last
        observation is in ``info["final_obs"]``).

    Returns:
      a :class:`JaxqnavVectorEnv` (``metadata["autoreset_mode"]`` names the mode).

    Raises:
      ValueError: ``num_envs`` < 1, an unsupported mode, or what :func:`to_gymnasium` refuses.
    """
    return JaxqnavVectorEnv(env, params, num_envs, max_steps, autoreset_mode)


# Gymnasium's toy-text envs keep no action names; these are their documented meanings.
_TOY_TEXT_ACTIONS = {
    "FrozenLakeEnv": ("left", "down", "right", "up"),
    "CliffWalkingEnv": ("up", "right", "down", "left"),
    "TaxiEnv": ("south", "north", "east", "west", "pickup", "dropoff"),
}


def from_gymnasium(gym_env, *, goal=None, start=None, name: str | None = None):
    """A Gymnasium env with a toy-text transition table as a jaxqnav tabular MDP.

    The table is ``gym_env.unwrapped.P[s][a] = [(probability, next_state, reward, terminated),
    ...]``. A state that a transition enters with ``terminated`` becomes terminal (absorbing:
    its own rows stay in place with reward 0); outcomes landing in the same state are merged
    (their probabilities summed, the reward their probability-weighted mean).

    Args:
      gym_env: e.g. ``gymnasium.make("FrozenLake-v1")``; ``Discrete`` observation and action
        spaces.
      goal: optional bool ``[S]``, the states that count as success. Default: the terminal
        states entered with the highest reward of any episode-ending transition (FrozenLake's
        ``G``, CliffWalking's goal, Taxi's drop-offs).
      start: optional ``[S]`` start distribution. Default: ``unwrapped.initial_state_distrib``.
      name: the env's name (default ``gym_env.spec.id``).

    Returns:
      ``(env, params)`` of :func:`jaxqnav.envs.tabular_mdp`; action names from the env's
      ``action_names`` attribute or, for FrozenLake, CliffWalking and Taxi, their documented
      meanings. The episode limit of ``gym_env.spec.max_episode_steps`` (100 for FrozenLake
      4x4) is the ``HParams.max_steps`` to train with.

    Raises:
      ValueError: no transition table, spaces that are not ``Discrete``, no start
        distribution, or an episode end that depends on more than the state entered (on states
        reachable from the start).
    """
    from .envs.tabular import tabular_mdp

    unwrapped = getattr(gym_env, "unwrapped", gym_env)
    label = getattr(getattr(gym_env, "spec", None), "id", None) or type(unwrapped).__name__
    table = getattr(unwrapped, "P", None)
    if not isinstance(table, dict) or not table:
        raise ValueError(f"gym_env: {label} has no transition table (unwrapped.P, as Gymnasium's toy-text envs "
                         "have); from_gymnasium needs one")
    obs_space, act_space = getattr(gym_env, "observation_space", None), getattr(gym_env, "action_space", None)
    for field, space in (("observation_space", obs_space), ("action_space", act_space)):
        if not isinstance(space, spaces.Discrete):
            raise ValueError(f"gym_env: {label}'s {field} is {space!r}, not Discrete")
    n_s, n_a = int(obs_space.n), int(act_space.n)
    p = np.zeros((n_s, n_a, n_s), np.float64)
    r_sum = np.zeros((n_s, n_a, n_s), np.float64)
    ends = np.zeros(n_s, bool)
    end_reward = np.full(n_s, -np.inf)
    for s in range(n_s):
        for a in range(n_a):
            outcomes = table.get(s, {}).get(a)
            if not outcomes:
                raise ValueError(f"gym_env: {label}'s P[{s}][{a}] is missing or empty")
            for prob, s2, reward, done in outcomes:
                p[s, a, s2] += prob
                r_sum[s, a, s2] += prob * reward
                if done and prob > 0:
                    ends[s2] = True
                    end_reward[s2] = max(end_reward[s2], reward)
    rewards = np.divide(r_sum, p, out=np.zeros_like(r_sum), where=p > 0)
    if start is None:
        start = getattr(unwrapped, "initial_state_distrib", None)
        if start is None:
            raise ValueError(f"gym_env: {label} has no initial_state_distrib; pass start= (the [S] start "
                             "distribution)")
    start = np.asarray(start, np.float64)
    # an episode's end must be a property of the state entered, on the states an episode can visit
    reachable = np.zeros(n_s, bool)
    frontier = list(np.flatnonzero(start > 0))
    reachable[frontier] = True
    while frontier:
        s = frontier.pop()
        if ends[s]:
            continue
        for a in range(n_a):
            for prob, s2, _, done in table[s][a]:
                if prob > 0 and bool(done) != ends[s2]:
                    raise ValueError(f"gym_env: {label}'s P[{s}][{a}] enters state {s2} with terminated={done}, "
                                     f"while another transition enters it with terminated={not done}: an episode "
                                     "end that depends on more than the state entered is not a tabular MDP here")
                if prob > 0 and not reachable[s2]:
                    reachable[s2] = True
                    frontier.append(s2)
    for s in np.flatnonzero(ends):  # terminal states are absorbing
        p[s] = 0.0
        p[s, :, s] = 1.0
        rewards[s] = 0.0
    if goal is None:
        best = end_reward[ends].max() if ends.any() else -np.inf
        goal = ends & (end_reward == best)
    names = getattr(unwrapped, "action_names", None) or _TOY_TEXT_ACTIONS.get(type(unwrapped).__name__)
    if names is not None and len(names) != n_a:
        names = None
    return tabular_mdp(p.astype(np.float32), rewards.astype(np.float32), start.astype(np.float32), ends,
                       np.asarray(goal, bool), name=name or label, action_names=names)


def gymnasium_id(env_id: str) -> str:
    """The Gymnasium id of a jaxqnav id: ``jaxqnav/<versioned id>``."""
    from .envs import registry

    return f"jaxqnav/{registry.resolve(env_id)}"


def make_registered(env_id: str, max_steps: int | None = None, **overrides) -> JaxqnavEnv:
    """``gymnasium.make``'s entry point: ``jq.make(env_id, **overrides)`` wrapped by
    :func:`to_gymnasium` (``max_steps`` default: :data:`DEFAULT_MAX_STEPS` or 100)."""
    from .envs import registry

    env, params = registry.make(env_id, **overrides)
    base = registry.resolve(env_id).rsplit("-v", 1)[0]
    return to_gymnasium(env, params, DEFAULT_MAX_STEPS.get(base, 100) if max_steps is None else max_steps)


def register_gymnasium_envs() -> list[str]:
    """Register every jaxqnav id with Gymnasium (done on import of this module).

    Returns:
      the Gymnasium ids (``jaxqnav/TeleportGrid-10x10-v0``, ...).
    """
    from .envs import registry

    ids = []
    for env_id in registry.registered():
        gym_id = f"jaxqnav/{env_id}"
        if gym_id not in gymnasium.registry:
            # the env truncates at its own horizon (max_steps), so no TimeLimit wrapper
            gymnasium.register(id=gym_id, entry_point="jaxqnav.gym:make_registered",
                               kwargs={"env_id": env_id}, disable_env_checker=False)
        ids.append(gym_id)
    return ids


register_gymnasium_envs()
