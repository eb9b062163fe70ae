"""One agent's training run: pure, jittable, written unbatched.

Each step builds the transition, asks the agent's update rule
(``HParams.rule``, :mod:`jaxqnav.learning.rules`) for its TD error, and applies
the change and its bookkeeping in one place for every rule
(:func:`_record_change`); see :mod:`jaxqnav.learning.contract`.

The run is a loop over *steps*, not over episodes: an agent resets itself
when its episode ends (goal reached or horizon T hit) and stops once it has
finished ``num_episodes`` episodes. In a batch (see :mod:`jaxqnav.sweeping`)
agents therefore never wait for each other's episodes, and an agent that has
finished is frozen bit for bit while the others go on, so a run inside a
batch equals the same run alone.

Randomness is keyed by meaning. With ``agent = hash32_key(key)``:

* episode ``e`` has key ``E_e = fold_in(agent, e)``; the environment is reset
  with ``E_e`` itself,
* step ``t`` of that episode gives the environment ``fold_in(E_e, 2t)`` and the
  exploration policy ``fold_in(E_e, 2t + 1)``,
* a random initial Q-table is drawn from ``fold_in(agent, 2**32 - 1)``.

So the obstacles of episode ``e``, step ``t`` are the same in every
configuration that reaches it (common random numbers across a sweep).

Seed 003's "average Q-table" (the mean of the tables saved after each
episode) is tracked without touching the whole table per step: with ``Q_e``
the table after episode ``e`` and ``delta_u`` the change made by update ``u``
during episode ``k_u`` (0-based),

    (1/E) sum_{e=1..E} Q_e = Q_E - (1/E) sum_u k_u * delta_u,

so a second table accumulates ``-k_u * delta_u``, updated beside ``Q`` in the
same scatter. The average after ``e < E`` episodes is the same expression with
the two tables as they were when episode ``e`` ended; ``Variant.snapshots``
keeps, for each such ``e``, a copy of both tables that follows every update
until episode ``e`` ends and is frozen after (the same scatter writes it), so
one run gives the final and the averaged table at several budgets.

Speed notes (XLA:CPU; each measured, see the README): the row ``tables[obs]``
the agent acts from is carried, so a step gathers from the table once (a
gather is a scalar loop on XLA:CPU) and every use of it is vectorised across
agents; ``Q`` and the average's correction share one ``[S, A, 2]`` table and
the four episode metrics one ``[E, 4]`` buffer, so a step writes two scatters
instead of six; keys are carried as pairs of uint32 words so that key
arithmetic is elementwise over agents.
"""

from __future__ import annotations

import functools
from typing import Any

import numpy as np
import jax
import jax.numpy as jnp

from ._devices import compiler_options
from ._fusion import materialize
from ._select import pick, tree_where
from ._pytree import pytree_dataclass
from . import rng
from .envs.contract import AutoResetOutput, HasTrackMemory, check_environment, env_allowed_actions
from .hparams import TRACK_MEMORY, HParams, Variant, hparams_as_arrays, validate_hparams, variant_of
from .learning import exploration as explore
from .learning import rules
from .learning.contract import NEXT_ACTION, POLICY_PROBABILITIES, Transition
from .learning.q_lambda import trace_update, watkins_traces
from .learning.schedules import schedule_value

__all__ = ["TrainOutput", "AgentState", "train", "train_with_probe", "record_episode", "init_agent", "run_block",
           "agent_done", "finish", "run_agents", "METRIC_FIELDS", "validate_run_args", "step_autoreset",
           "select_action", "check_track_memory"]

METRIC_FIELDS = ("return", "length", "success", "collisions")
MIN_BATCH = 2  # see _train_impl
_Q_INIT_TAG = 0xFFFFFFFF
DEFAULT_BLOCK_STEPS = 8


@pytree_dataclass
class TrainOutput:
    """Result of :func:`train`.

    Attributes:
      q: float32 ``[num_states, num_actions]`` final Q-table.
      q_mean: float32 ``[num_states, num_actions]`` mean of the tables after
        each episode (seed 003's averaged Q-table).
      metrics: dict of per-episode arrays ``[num_episodes]``: ``"return"``
        (float32, undiscounted sum of rewards), ``"length"`` (int32 steps),
        ``"success"`` (bool, reached the goal), ``"collisions"`` (int32).
      q_snapshots, q_mean_snapshots: float32 ``[len(snapshots), num_states,
        num_actions]``, the table and the averaged table after each episode
        count of ``Variant.snapshots`` (None without snapshots).
    """

    q: Any
    q_mean: Any
    metrics: Any
    q_snapshots: Any = None
    q_mean_snapshots: Any = None

    @property
    def steps(self):
        """Environment steps taken in all (the sum of episode lengths)."""
        return jnp.sum(self.metrics["length"], axis=-1)


@pytree_dataclass
class AgentState:
    """The carry of one agent's run.

    Attributes:
      tables: float32 ``[S, A, 2]``: ``[..., 0]`` is Q, ``[..., 1]`` the running
        correction of the average table (module docstring); ``[S, A, 1]`` when
        the average is not wanted (``Variant.q_mean`` False).
      env_state, obs: the environment's state and the observation to act on.
      row: float32 ``[A, 2]``, ``tables[obs]`` (kept so a step reads the table
        once; see "Speed notes").
      episode: int32 episodes finished; time: int32 steps into the current one.
      episode_return, episode_collisions: accumulators of the current episode.
      agent_key, episode_key: ``hash32`` keys as ``(k0, k1)`` uint32 words.
      metrics: int32 ``[E, 4]`` packed episode metrics (return as float32 bits).
      limit: int32 episodes this agent runs (``<= E``; 0 pads a batch).
      traces: float32 ``[S, A]`` eligibility traces of Q(lambda) (``[0, 0]`` when
        every lambda is 0: ``Variant.traces`` False).
      visited: bool ``[env.track_cells]``, the cells of the current episode
        (``HParams.track_memory``; ``[0]`` when no agent uses it).
      next_action: int32, the action an on-policy rule (SARSA) bootstrapped
        from at the previous step, which this step takes (read only when
        ``time > 0``; unused by the other rules).
    """

    tables: Any
    env_state: Any
    obs: Any
    row: Any
    episode: Any
    time: Any
    episode_return: Any
    episode_collisions: Any
    agent_key: Any
    episode_key: Any
    metrics: Any
    limit: Any
    traces: Any
    visited: Any
    next_action: Any


def validate_run_args(env, num_episodes) -> None:
    """``TypeError`` unless ``env`` satisfies :class:`jaxqnav.envs.Environment`;
    ``ValueError`` unless ``num_episodes`` is an integer >= 1."""
    check_environment(env)
    if isinstance(num_episodes, bool) or not isinstance(num_episodes, int) or num_episodes < 1:
        raise ValueError(f"num_episodes: must be an integer >= 1, got {num_episodes!r}")


def check_track_memory(env, hp: HParams) -> None:
    """Refuse ``track_memory="avoid_revisits"`` for an env without cells to remember.

    Raises:
      ValueError: naming the field.
    """
    if variant_of(hp).track_memory and not _has_track(env):
        raise ValueError(f"track_memory: 'avoid_revisits' needs an env with cells to remember "
                         f"(jaxqnav.envs.contract.HasTrackMemory, e.g. the grid worlds); {getattr(env, 'name', type(env).__name__)} "
                         f"has none")


def _has_track(env) -> bool:
    return isinstance(env, HasTrackMemory)


def _uses_track(env, variant: Variant) -> bool:
    return variant.track_memory and _has_track(env)


def _track_allowed(env, env_state, visited, hp: HParams):
    """bool ``[A]``: the moves whose target cell is not on this episode's track
    (cells visited or bumped into), or every move when all of them are (or
    the agent keeps no memory)."""
    _, targets = env.track_targets(env_state)
    fresh = ~visited[targets]
    use = (hp.track_memory == TRACK_MEMORY["avoid_revisits"]) & jnp.any(fresh)
    return jnp.where(use, fresh, True)


def _track_visit(env, env_state, visited, restart, tried=None, collision=None):
    """The track after a step: the target of a move that collided (``tried``,
    so the robot does not bump into it again), then emptied when a new
    episode starts, then the robot's cell added."""
    if tried is not None:
        visited = visited.at[tried].set(visited[tried] | collision)
    here, _ = env.track_targets(env_state)
    visited = jnp.where(restart, jnp.zeros_like(visited), visited)
    return visited.at[here].set(True)


def _scheduled(hp: HParams, episode, variant: Variant) -> dict:
    """``{exploration code: epsilon or temperature}`` at ``episode`` (schedules
    applied), for the kinds that may occur."""
    out = {}
    if explore.EPSILON_GREEDY in variant.exploration:
        out[explore.EPSILON_GREEDY] = schedule_value(hp.epsilon_schedule, hp.epsilon, hp.epsilon_end,
                                                     hp.epsilon_decay, hp.epsilon_decay_episodes, episode,
                                                     variant.epsilon_schedule)
    if explore.BOLTZMANN in variant.exploration:
        out[explore.BOLTZMANN] = schedule_value(hp.temperature_schedule, hp.temperature, hp.temperature_end,
                                                hp.temperature_decay, hp.temperature_decay_episodes, episode,
                                                variant.temperature_schedule)
    return out


def _by_kind(hp: HParams, per_kind: dict):
    """The value of the agent's exploration kind among ``{code: value}``."""
    codes = sorted(per_kind)
    out = per_kind[codes[-1]]
    for code in codes[:-1]:
        out = jnp.where(hp.exploration == code, per_kind[code], out)
    return out


def _action_from_words(words, q_values, hp: HParams, episode, variant: Variant, allowed=None):
    value = _scheduled(hp, episode, variant)
    actions = {}
    if explore.EPSILON_GREEDY in value:
        actions[explore.EPSILON_GREEDY] = explore.epsilon_greedy_action(words, q_values, value[explore.EPSILON_GREEDY],
                                                                        allowed)
    if explore.BOLTZMANN in value:
        actions[explore.BOLTZMANN] = explore.boltzmann_action(words[1], q_values, value[explore.BOLTZMANN], allowed)
    return _by_kind(hp, actions)


def _policy_probabilities(q_values, hp: HParams, episode, variant: Variant):
    """float32 ``[A]``: the distribution :func:`_action_from_words` draws from
    (no track memory: the rules that read it refuse it)."""
    value = _scheduled(hp, episode, variant)
    probs = {}
    if explore.EPSILON_GREEDY in value:
        probs[explore.EPSILON_GREEDY] = explore.epsilon_greedy_probabilities(q_values, value[explore.EPSILON_GREEDY])
    if explore.BOLTZMANN in value:
        probs[explore.BOLTZMANN] = explore.boltzmann_probabilities(q_values, value[explore.BOLTZMANN])
    return _by_kind(hp, probs)


def select_action(key, q_values, hp: HParams, episode, variant: Variant = Variant()):
    """The exploration policy of ``hp`` at episode ``episode`` (schedules applied).

    Args:
      key: a JAX key (two words of its ``hash32`` stream are used).
      q_values: float32 ``[A]``.
      hp: :class:`HParams` of scalars (may be traced).
      episode: int32 episode index for the schedules.
      variant: static code paths to compile.

    Returns:
      int32 action.
    """
    return _action_from_words(rng.stream_words(*rng.key_words(key), 2), q_values, hp, episode, variant)


def step_autoreset(env, key, reset_key, env_state, action, params, truncate):
    """One step that restarts the episode when it ends.

    Uses ``env.step_autoreset`` when the environment has one (a single pass),
    else ``env.step`` and ``env.reset`` selected by ``terminated | truncate``.

    Returns:
      :class:`~jaxqnav.envs.contract.AutoResetOutput` ``(obs, next_obs,
      next_state, reward, terminated, info)``: ``obs`` after the step (for
      the update), ``next_obs``/``next_state`` to act from.
    """
    if hasattr(env, "step_autoreset"):
        return env.step_autoreset(key, reset_key, env_state, action, params, truncate)
    obs, stepped, reward, terminated, _, info = env.step(key, env_state, action, params)
    reset_obs, reset_state = env.reset(reset_key, params)
    done = terminated | truncate
    next_obs, next_state = tree_where(done, (reset_obs, reset_state), (obs, stepped))
    return AutoResetOutput(obs, next_obs, next_state, reward, terminated, info)


def init_agent(env, params, hp: HParams, key: jax.Array, num_episodes: int,
               variant: Variant = Variant(), limit=None) -> AgentState:
    """The state of one agent before its first step.

    Args:
      env: environment object (static).
      params: its traced params.
      hp: :class:`HParams` of arrays (scalars for one agent).
      key: a JAX key naming the run.
      num_episodes: static number of episodes.
      variant: static code paths to compile.
      limit: int32 number of episodes to run (default ``num_episodes``; 0 =
        already finished, used to pad batches). Episodes beyond it stay zero.
    """
    agent_key = rng.key_words(key)
    s, a = env.num_states, env.num_actions
    if variant.random_q_init:
        init_key = rng.words_key(*rng.fold_words(*agent_key, _Q_INIT_TAG))
        words = jax.random.bits(init_key, (s, a), jnp.uint32)
        q = hp.q_init_low + (hp.q_init_high - hp.q_init_low) * rng.uniform_unit(words)
    else:
        q = jnp.full((s, a), hp.q_init_low, jnp.float32)
    q = q.astype(jnp.float32)
    # Without the average table, one table (half the memory, a lighter scatter).
    # Each snapshot adds a copy of (Q, correction) that is frozen when its
    # episode count is reached.
    zeros = jnp.zeros((s, a), jnp.float32)
    channels = [q, zeros] + [q, zeros] * len(variant.snapshots) if variant.q_mean else [q]
    tables = jnp.stack(channels, axis=-1)
    episode_key = rng.fold_words(*agent_key, 0)
    obs, env_state = env.reset(rng.words_key(*episode_key), params)
    if _uses_track(env, variant):
        visited = _track_visit(env, env_state, jnp.zeros((env.track_cells,), bool), True)
    else:
        visited = jnp.zeros((0,), bool)
    return AgentState(
        tables=tables,
        env_state=env_state,
        obs=obs,
        row=tables[obs],
        episode=jnp.int32(0),
        time=jnp.int32(0),
        episode_return=jnp.float32(0.0),
        episode_collisions=jnp.int32(0),
        agent_key=agent_key,
        episode_key=episode_key,
        metrics=jnp.zeros((num_episodes, 4), jnp.int32),
        limit=jnp.asarray(num_episodes if limit is None else limit, jnp.int32),
        traces=jnp.zeros((s, a) if variant.traces else (0, 0), jnp.float32),
        visited=visited,
        next_action=jnp.int32(0),
    )


def _policy_words(state: AgentState, time):
    return rng.stream_words(*rng.fold_words(*state.episode_key, 2 * time + 1), 2)


def _decide(env, state: AgentState, hp: HParams, variant: Variant, params):
    """The action of this step and the environment's keys (module docstring).

    The action is drawn from the current table, except under an on-policy
    rule (SARSA) after an episode's first step: it then takes the action its
    previous update bootstrapped from (drawn with these same words, before
    that update). Where the env masks actions (``envs.contract.env_allowed_actions``) both the
    exploring and the greedy choice are made among the allowed ones (the TD
    target's max is not masked: the agent's state need not tell them apart).
    """
    allowed = _track_allowed(env, state.env_state, state.visited, hp) if _uses_track(env, variant) else None
    mask = env_allowed_actions(env, state.env_state, params)
    if mask is not None:
        allowed = mask if allowed is None else jnp.where(jnp.any(allowed & mask), allowed & mask, mask)
    action = _action_from_words(_policy_words(state, state.time), state.row[:, 0], hp, state.episode, variant,
                                allowed)
    if NEXT_ACTION in rules.reads_of(variant.rules):
        carried = _carries_action(hp, variant) & (state.time > 0)
        action = jnp.where(carried, state.next_action, action)
    action = materialize(action)
    env_key = rng.words_key(*rng.fold_words(*state.episode_key, 2 * state.time))
    next_episode_key = rng.fold_words(*state.agent_key, state.episode + 1)
    return action, env_key, next_episode_key


def _agent_step(env, params, hp: HParams, num_episodes: int, variant: Variant, state: AgentState) -> AgentState:
    active = state.episode < state.limit
    action, env_key, next_episode_key = _decide(env, state, hp, variant, params)
    time = state.time + 1
    truncated = time >= hp.max_steps
    obs, next_obs, env_state, reward, terminated, info = step_autoreset(
        env, env_key, rng.words_key(*next_episode_key), state.env_state, action, params, truncated)

    # The rule's TD error for this transition (jaxqnav.learning.contract),
    # then its change: one entry, or the whole table along the traces.
    q_t = state.tables[obs, :, 0]
    transition = _transition(state, action, reward, terminated, q_t, hp, variant)
    td = rules.td_error(hp.rule, transition, variant.rules)
    traces = state.traces
    if variant.traces:
        traces = watkins_traces(state.traces, state.obs, action, state.row[:, 0], state.time == 0, hp)
        new_q = trace_update(state.tables[..., 0], traces, td, hp.alpha)
        tables = _record_change(state.tables, new_q, state, active, variant)
    else:
        old = jnp.stack([pick(state.row[:, c], action) for c in range(state.row.shape[1])])
        new_q = transition.q_tm1_a + hp.alpha * td
        tables = state.tables.at[state.obs, action].set(_record_change(old, new_q, state, active, variant))

    episode_return = state.episode_return + reward
    episode_collisions = state.episode_collisions + info.collision.astype(jnp.int32)
    done = terminated | truncated
    slot = jnp.where(active & done, state.episode, num_episodes)  # out of range: no write
    record = jnp.stack([jax.lax.bitcast_convert_type(episode_return, jnp.int32), time,
                        info.success.astype(jnp.int32), episode_collisions])
    metrics = state.metrics.at[slot].set(record, mode="drop")

    # A finished agent keeps stepping (in a batch, until its tile finishes), but
    # only the table and the metrics are outputs and both are frozen above, so
    # the rest of its state need not be.
    stepped = (time, episode_return, episode_collisions, state.episode_key)
    restarted = (jnp.int32(0), jnp.float32(0.0), jnp.int32(0), next_episode_key)
    time, episode_return, episode_collisions, episode_key = tree_where(done, restarted, stepped)
    episode = state.episode + done.astype(jnp.int32)
    obs = materialize(next_obs)
    next_action = state.next_action if transition.a_t is None else transition.a_t
    visited = state.visited
    if _uses_track(env, variant):
        tried = env.track_targets(state.env_state)[1][action]
        visited = _track_visit(env, env_state, visited, done, tried, info.collision)
    return AgentState(
        tables=tables,
        env_state=env_state,
        obs=obs,
        row=tables[obs],
        episode=episode,
        time=time,
        episode_return=episode_return,
        episode_collisions=episode_collisions,
        agent_key=state.agent_key,
        episode_key=episode_key,
        metrics=metrics,
        limit=state.limit,
        traces=traces,
        visited=visited,
        next_action=next_action,
    )


def _carries_action(hp: HParams, variant: Variant):
    """bool: the agent's rule takes the next action it bootstrapped from (SARSA)."""
    carried = jnp.bool_(False)
    for code in variant.rules:
        if NEXT_ACTION in rules.rule_of_code(code).reads:
            carried = carried | (hp.rule == code)
    return carried


def _transition(state: AgentState, action, reward, terminated, q_t, hp: HParams, variant: Variant) -> Transition:
    """The :class:`~jaxqnav.learning.contract.Transition` of this step, with the
    optional fields only a rule present in the batch reads."""
    reads = rules.reads_of(variant.rules)
    next_action = probs = None
    if NEXT_ACTION in reads:
        # the next step's action, drawn with its words from Q(s_t, .) before
        # the update (an episode's last step draws it with the words of a step
        # that never runs: truncation bootstraps from it, termination does not)
        next_action = _action_from_words(_policy_words(state, state.time + 1), q_t, hp, state.episode, variant)
    if POLICY_PROBABILITIES in reads:
        probs = _policy_probabilities(q_t, hp, state.episode, variant)
    return Transition(
        q_tm1_a=pick(state.row[:, 0], action),
        r_t=reward,
        discount_t=hp.gamma * (1.0 - terminated.astype(jnp.float32)),
        q_t=q_t,
        a_t=next_action,
        probs_t=probs,
    )


def _record_change(old, new_q, state: AgentState, active, variant: Variant):
    """The table channels after a rule changed Q: the one place where the
    change's bookkeeping is done, for every rule.

    ``old`` holds the channels ``[..., C]`` of the entries the rule changed
    (``[C]`` for one entry, ``[S, A, C]`` for the whole table) and ``new_q``
    their new Q values ``[...]``. A finished agent keeps its values bit for
    bit; the average table's correction accumulates ``-k * (new - old)``
    (``k`` the 0-based episode, module docstring); each snapshot follows
    the change until its episode count is reached.

    Returns:
      the new channels, shaped like ``old``.
    """
    q = old[..., 0]
    new_q = jnp.where(active, new_q, q)
    channels = [new_q]
    if variant.q_mean:
        lag = old[..., 1]
        new_lag = jnp.where(active, lag - (new_q - q) * state.episode.astype(jnp.float32), lag)
        channels.append(new_lag)
        for i, budget in enumerate(variant.snapshots):
            live = state.episode < budget
            channels += [jnp.where(live, new_q, old[..., 2 + 2 * i]), jnp.where(live, new_lag, old[..., 3 + 2 * i])]
    return jnp.stack(channels, axis=-1)


def run_block(env, params, hp: HParams, num_episodes: int, variant: Variant, block_steps: int,
              state: AgentState) -> AgentState:
    """``block_steps`` steps of one agent (finished agents stay frozen)."""
    step = functools.partial(_agent_step, env, params, hp, num_episodes, variant)
    state, _ = jax.lax.scan(lambda s, _: (step(s), None), state, None, length=block_steps)
    return state


def agent_done(state: AgentState) -> jax.Array:
    """bool: the agent has finished all its episodes."""
    return state.episode >= state.limit


def unpack_metrics(packed: jax.Array) -> dict:
    """int32 ``[..., E, 4]`` packed metrics -> dict of ``[..., E]`` arrays."""
    return {
        "return": jax.lax.bitcast_convert_type(packed[..., 0], jnp.float32),
        "length": packed[..., 1],
        "success": packed[..., 2].astype(bool),
        "collisions": packed[..., 3],
    }


def average_table(q, lag, count):
    """The averaged table ``q + lag / count`` (``lag``: the correction the loop keeps,
    ``count``: the episodes averaged over, float32 > 0, broadcast against ``q``).

    Rounded as ``q + lag * (1 / count)`` with the product rounded on its own (no fused
    multiply-add): XLA:CPU contracts ``q + lag * r`` into an FMA for some table shapes
    and not others (with 3 actions, two of the three columns were fused), so the select
    on ``lag == 0`` keeps the product apart and the bits the same on every shape; the
    native kernel rounds the same way. ``lag == 0`` (an entry never changed after its
    first episode) gives ``q`` exactly either way.
    """
    scaled = lag * (jnp.float32(1.0) / count)
    return q + jnp.where(lag == 0, jnp.float32(0.0), scaled)


def finish(state: AgentState, num_episodes: int, snapshots: tuple = ()) -> TrainOutput:
    """The :class:`TrainOutput` of a finished agent (``snapshots``: the
    ``Variant.snapshots`` it ran with)."""
    q = state.tables[..., 0]
    limit = jnp.maximum(state.limit, 1).astype(jnp.float32)
    if state.tables.shape[-1] > 1:
        q_mean = average_table(q, state.tables[..., 1], limit)
    else:
        q_mean = jnp.full_like(q, jnp.nan)  # not tracked (Variant.q_mean False)
    q_snap = q_mean_snap = None
    if snapshots:
        q_snap = jnp.moveaxis(state.tables[..., 2::2], -1, 0)
        # an agent stopped before a budget keeps its final tables there
        count = jnp.minimum(jnp.asarray(snapshots, jnp.float32), limit)
        q_mean_snap = average_table(q_snap, jnp.moveaxis(state.tables[..., 3::2], -1, 0), count[:, None, None])
    return TrainOutput(q=q, q_mean=q_mean, metrics=unpack_metrics(state.metrics), q_snapshots=q_snap,
                       q_mean_snapshots=q_mean_snap)


def run_agents(env, params, swept_params, hp, keys, limits, *, num_episodes, variant, block_steps):
    """A batch of agents in lockstep until the last one finishes.

    This is the one place where ``vmap`` is applied to the per-agent code;
    :func:`train` (a batch of one) and :mod:`jaxqnav.sweeping` (tiles of a
    sweep) both run through it, so a sweep cell and the same run alone are
    the same XLA program and agree bit for bit. (XLA:CPU contracts ``a*b + c``
    into fused multiply-adds differently in differently fused programs, so
    an unbatched copy of the loop would differ in the last bits.)

    Args:
      env, params: environment and params shared by the batch.
      swept_params: dict of per-agent env params fields (leading axis B),
        applied with ``params.replace``.
      hp: :class:`HParams` of arrays with leading axis B.
      keys: B JAX keys; limits: int32 ``[B]`` episodes per agent (<= num_episodes).

    Returns:
      :class:`TrainOutput` with leading axis B.
    """

    def agent_params(sw):
        return params.replace(**sw)

    def init(sw, h, k, lim):
        return init_agent(env, agent_params(sw), h, k, num_episodes, variant, lim)

    def block(sw, h, s):
        return run_block(env, agent_params(sw), h, num_episodes, variant, block_steps, s)

    state = jax.vmap(init)(swept_params, hp, keys, limits)
    state = jax.lax.while_loop(
        lambda s: ~jnp.all(agent_done(s)),
        lambda s: jax.vmap(block)(swept_params, hp, s),
        state,
    )
    return jax.vmap(lambda s: finish(s, num_episodes, variant.snapshots))(state)


def _train_impl(env, params, hp, key, *, num_episodes, variant, block_steps, backend="jax"):
    # A batch of two with the second agent inactive: XLA simplifies a batch
    # axis of size 1 and then fuses (and contracts FMAs) differently from the
    # tiles of a sweep, which are always >= 2 agents (MIN_BATCH).
    batch = jax.tree.map(lambda x: jnp.stack([x, x]), (hp, key))
    limits = jnp.array([num_episodes, 0], jnp.int32)
    if backend == "native":
        from .kernels import run_agents_native

        out = run_agents_native(env, params, batch[0], batch[1], limits, num_episodes=num_episodes,
                                checked=True, variant=variant)
    else:
        out = run_agents(env, params, {}, *batch, limits, num_episodes=num_episodes, variant=variant,
                         block_steps=block_steps)
    return jax.tree.map(lambda x: x[0], out)


@functools.lru_cache(maxsize=64)
def _compiled_train(env, num_episodes, variant, block_steps, backend="jax"):
    fn = functools.partial(_train_impl, env, num_episodes=num_episodes, variant=variant,
                           block_steps=block_steps, backend=backend)
    return jax.jit(fn, compiler_options=compiler_options())


def train(env, params, hp: HParams, key: jax.Array, num_episodes: int, *,
          block_steps: int = DEFAULT_BLOCK_STEPS, backend: str = "auto") -> TrainOutput:
    """Train one tabular agent (its rule: ``hp.rule``, Q-learning by default) for ``num_episodes`` episodes.

    Args:
      env: an environment (e.g. from :func:`jaxqnav.make`).
      params: its params.
      hp: :class:`HParams` with scalar fields (validated here).
      key: a JAX key naming the run; in a sweep, seed ``s`` is
        ``jax.random.fold_in(root_key, s)``.
      num_episodes: number of episodes (static).
      block_steps: steps per loop iteration (speed only; results do not depend on it).
      backend: ``"auto"`` (the native CPU kernel where it supports ``env``
        and ``hp``, else the JAX path), ``"jax"`` or ``"native"``; see
        :mod:`jaxqnav.backends` (the results are the same bits).

    Returns:
      :class:`TrainOutput`.
    """
    from .backends import resolve_backend, validate_backend

    validate_run_args(env, num_episodes)
    validate_backend(backend)
    validate_hparams(hp)
    check_track_memory(env, hp)
    if any(jnp.ndim(leaf) for leaf in jax.tree.leaves(hp)):
        raise ValueError("hp: train() runs one agent, so every HParams field must be a scalar; "
                         "use jaxqnav.sweep for grids of values")
    variant = variant_of(hp)
    if _traced(params, hp, key):
        # Inside the caller's jit/vmap: trace inline (a nested jit may not set
        # compiler options), on the JAX path unless the kernel was asked for.
        chosen = "jax" if backend == "auto" else resolve_backend(backend, env, hp, variant, params=params)
        return _train_impl(env, params, hparams_as_arrays(hp), key, num_episodes=num_episodes,
                           variant=variant, block_steps=block_steps, backend=chosen)
    chosen = resolve_backend(backend, env, hp, variant, params=params)
    fn = _compiled_train(env, num_episodes, variant, block_steps, chosen)
    return fn(params, hparams_as_arrays(hp), key)


def _traced(*trees) -> bool:
    return any(isinstance(leaf, jax.core.Tracer) for leaf in jax.tree.leaves(trees))


def record_episode(env, params, hp: HParams, key: jax.Array, episode: int, max_steps: int):
    """The environment states of one training episode of ``train(..., key)``.

    Runs the same agent as :func:`train` through ``episode`` episodes, then
    records episode ``episode`` (0-based) while it learns, step by step: the
    path seed 000 draws for its first and its 237th learning cycle.

    Args:
      env, params, hp, key: as for :func:`train` (scalars).
      episode: index of the episode to record (an integer >= 0; traced, so
        recording other episodes reuses the compiled program).
      max_steps: static length of the record (at least the episode's length
        to see all of it; the horizon ``hp.max_steps`` ends it anyway).

    Returns:
      ``(states, live)``: the environment state after each recorded step (a
      pytree with a leading axis ``max_steps``; the start state is
      ``env.reset`` of the episode) and bool ``[max_steps]``, True while the
      episode is still running.
    """
    check_environment(env)
    validate_hparams(hp)
    check_track_memory(env, hp)
    if isinstance(episode, bool) or not isinstance(episode, (int, np.integer)) or episode < 0:
        raise ValueError(f"episode: must be an integer >= 0, got {episode!r}")
    if isinstance(max_steps, bool) or not isinstance(max_steps, (int, np.integer)) or max_steps < 1:
        raise ValueError(f"max_steps: must be an integer >= 1, got {max_steps!r}")
    fn = _compiled_record(env, int(max_steps), variant_of(hp))
    return fn(params, hparams_as_arrays(hp), key, jnp.int32(episode))


@functools.lru_cache(maxsize=16)
def _compiled_record(env, max_steps, variant):
    return jax.jit(functools.partial(_record_impl, env, max_steps=max_steps, variant=variant))


def _record_impl(env, params, hp, key, episode, *, max_steps, variant):
    # A one-slot metrics buffer: the episodes' metrics are not recorded here
    # (their writes fall outside it and are dropped), so ``episode`` can be traced.
    state = init_agent(env, params, hp, key, 1, variant, limit=episode)
    state = jax.lax.while_loop(lambda s: ~agent_done(s),
                               lambda s: _agent_step(env, params, hp, 1, variant, s), state)
    state = state.replace(limit=episode + 1)

    def body(s, _):
        live = s.episode == episode
        # the state the step reaches, before any automatic reset
        action, env_key, _ = _decide(env, s, hp, variant, params)
        reached = env.step(env_key, s.env_state, action, params).state
        s = _agent_step(env, params, hp, 1, variant, s)
        return s, (reached, live)

    _, (states, live) = jax.lax.scan(body, state, None, length=max_steps)
    return states, live


def train_with_probe(env, params, hp: HParams, keys: jax.Array, num_episodes: int, probe, *,
                     block_steps: int = DEFAULT_BLOCK_STEPS):
    """Train a batch of agents as :func:`train` does, and evaluate ``probe`` on
    every agent's Q-table after each of its episodes.

    Agent ``i`` runs ``train(env, params, hp_i, keys[i], num_episodes)``'s
    steps, one episode at a time (the agents of the batch wait for each
    other at every episode's end), so "the greedy path after episode e" is
    read off one run instead of ``e`` re-runs. Its final table and metrics
    equal those of :func:`train` (tested).

    Args:
      env, params: environment and shared params.
      hp: :class:`HParams` whose fields are scalars or arrays with leading
        axis B (validated here).
      keys: B JAX keys.
      num_episodes: episodes per agent (static).
      probe: a jittable function of one Q-table ``[S, A]`` returning a pytree
        of arrays (e.g. :func:`jaxqnav.planning.greedy_path_check`); pass the
        same function object again to reuse the compiled program.
      block_steps: steps per loop iteration (speed only).

    Returns:
      ``(out, probes)``: :class:`TrainOutput` with leading axis B, and the
      probe's outputs with leading axes ``[B, num_episodes]``.
    """
    validate_run_args(env, num_episodes)
    validate_hparams(hp)
    check_track_memory(env, hp)
    n_agents = int(np.shape(keys)[0]) if np.ndim(keys) else 0
    for f in hp.__dataclass_fields__:
        shape = np.shape(getattr(hp, f))
        if n_agents < 1 or shape not in ((), (n_agents,)):
            raise ValueError(f"keys: expected one key per agent; got {np.shape(keys)} keys and HParams.{f} of "
                             f"shape {shape}")
    stacked = HParams(**{f: np.broadcast_to(np.asarray(getattr(hp, f)), (n_agents,))
                         for f in hp.__dataclass_fields__})
    variant = variant_of(stacked)._replace(q_mean=True)
    fn = _compiled_probe(env, num_episodes, variant, probe, block_steps)
    return fn(params, hparams_as_arrays(stacked), keys)


@functools.lru_cache(maxsize=16)
def _compiled_probe(env, num_episodes, variant, probe, block_steps):
    return jax.jit(jax.vmap(functools.partial(_probe_impl, env, num_episodes=num_episodes, variant=variant,
                                              probe=probe, block_steps=block_steps), in_axes=(None, 0, 0)))


def _probe_impl(env, params, hp, key, *, num_episodes, variant, probe, block_steps):
    state = init_agent(env, params, hp, key, num_episodes, variant)

    limit = state.limit

    def guarded_step(e, s, _):
        # Steps past the end of episode e leave the whole state as it is, so
        # that episode e + 1 starts exactly where train's does. The tables
        # and metrics, the large part of the state, are frozen by the step
        # itself (the limit is e + 1 during episode e), so only the small
        # rest is selected here.
        new = _agent_step(env, params, hp, num_episodes, variant, s)
        kept = tree_where(s.episode <= e, new.replace(tables=s.tables, metrics=s.metrics), s)
        return kept.replace(tables=new.tables, metrics=new.metrics), None

    def episode(state, e):
        block = lambda s: jax.lax.scan(functools.partial(guarded_step, e), s, None, length=block_steps)[0]
        state = jax.lax.while_loop(lambda s: s.episode <= e, block, state.replace(limit=jnp.minimum(limit, e + 1)))
        return state, probe(state.tables[..., 0])

    state, probes = jax.lax.scan(episode, state, jnp.arange(num_episodes, dtype=jnp.int32))
    return finish(state.replace(limit=limit), num_episodes), probes
