"""The environment contract: what the trainer, the sweeps, the planners and the
evaluators need from a world, and the NamedTuples its functions return.

A world plugs into jaxqnav by satisfying :class:`Environment` (checked with
``isinstance`` at every public entry point), not by a branch in the trainer.
``tests/test_contract.py`` runs one contract test over every registered id:
shapes and dtypes of ``reset``/``step``, observations in ``[0, num_states)``,
the same key giving the same result, ``jit`` and ``vmap`` over params, and
``validate_params`` refusing bad values with the field's name.

Signatures (gymnax style, keys and params always explicit)::

    env.reset(key, params) -> ResetOutput(obs, state)
    env.step(key, state, action, params)
        -> StepOutput(obs, state, reward, terminated, truncated, info)

``obs`` is an int32 scalar in ``[0, env.num_states)``, ``reward`` a float32
scalar, ``terminated``/``truncated`` bool scalars and ``info`` a
:class:`StepInfo`. Only ``terminated`` stops the bootstrap; the horizon T
belongs to the caller, so a world's own ``truncated`` is normally False.

Optional members, used when present:

* ``step_autoreset(key, reset_key, state, action, params, truncate) ->
  AutoResetOutput`` (a fused step-then-reset; otherwise the trainer calls
  ``step`` and ``reset`` and selects);

Optional capabilities are declared by satisfying a protocol of their own
(:data:`CAPABILITIES`), never guessed from a world's class or spec:

* :class:`HasExactModel`: an exact tabular model (value iteration, the
  finite-horizon DPs, the exact test phase, the epsilon-greedy bound);
* :class:`HasTrackMemory`: cells a track memory can remember
  (``HParams.track_memory``);
* :class:`DrawsRollouts`: obstacle cells and occupancy for ``jq.rollout``
  and its figures.

Which params fields a world reads is derived, not declared:
:func:`used_params` traces ``reset``, ``step`` and ``step_autoreset`` with
the params as inputs and keeps the fields their outputs depend on. A sweep
over a field the env accepts but never reads for its spec is refused (it
would repeat one run under several labels).

Static settings (``spec``) and the env object are hashable (frozen
dataclasses): they are compile-time constants and cache keys.
"""

from __future__ import annotations

import dataclasses
import functools
from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax
import jax.numpy as jnp

__all__ = ["Environment", "ResetOutput", "StepOutput", "AutoResetOutput", "StepInfo", "params_fields",
           "used_params", "check_environment", "HasExactModel", "HasTrackMemory", "DrawsRollouts", "CAPABILITIES",
           "capabilities", "env_allowed_actions"]


class StepInfo(NamedTuple):
    """Extra outputs of a step.

    Attributes:
      collision: bool, the move hit an obstacle or a wall (False where a world
        has none).
      success: bool, the robot reached its goal on this step.
    """

    collision: jax.Array
    success: jax.Array


class ResetOutput(NamedTuple):
    """``env.reset``: the first observation (int32) and the state."""

    obs: jax.Array
    state: Any


class StepOutput(NamedTuple):
    """``env.step``: observation after the step (int32), new state, reward
    (float32), ``terminated`` and ``truncated`` (bool) and :class:`StepInfo`."""

    obs: jax.Array
    state: Any
    reward: jax.Array
    terminated: jax.Array
    truncated: jax.Array
    info: StepInfo


class AutoResetOutput(NamedTuple):
    """``env.step_autoreset``: ``obs`` after the step (what the update learns
    from), ``next_obs``/``next_state`` to act from (after the reset when the
    episode ended), the step's ``reward``, ``terminated`` and ``info``."""

    obs: jax.Array
    next_obs: jax.Array
    next_state: Any
    reward: jax.Array
    terminated: jax.Array
    info: StepInfo


@runtime_checkable
class Environment(Protocol):
    """What jaxqnav needs from a world (see the module docstring).

    Attributes:
      name: the registry id (or the class name).
      spec: the static, hashable settings.
      num_states: observations are int32 in ``[0, num_states)``.
      num_actions: actions are int32 in ``[0, num_actions)``.
      action_names: one name per action, in index order.
    """

    name: str
    spec: Any

    @property
    def num_states(self) -> int: ...

    @property
    def num_actions(self) -> int: ...

    @property
    def action_names(self) -> tuple[str, ...]: ...

    def make_params(self, **values) -> Any:
        """Validated params from Python values (``ValueError`` naming the field)."""

    def validate_params(self, params) -> None:
        """Re-check concrete params (``ValueError`` naming the field)."""

    def reset(self, key: jax.Array, params) -> ResetOutput:
        """Start an episode."""

    def step(self, key: jax.Array, state, action: jax.Array, params) -> StepOutput:
        """Take one action."""


@runtime_checkable
class HasExactModel(Protocol):
    """An environment with an exact model that :mod:`jaxqnav.planning` solves."""

    def has_exact_model(self, params) -> bool:
        """Whether :meth:`exact_model` applies to these (concrete) params, and a
        table over the env's states is a policy of that model."""

    def exact_model(self, params):
        """The model (a :class:`jaxqnav.planning.CellModel` or a
        :class:`jaxqnav.envs.tabular.TabularModel`); params may be traced.
        ``ValueError`` where it does not apply."""

    def start_distribution(self, params) -> jax.Array:
        """float32 ``[S]``: where an episode starts."""


@runtime_checkable
class HasTrackMemory(Protocol):
    """An environment whose moves have target cells a track memory can remember."""

    track_cells: int

    def track_targets(self, state):
        """``(cell, targets)``: the current cell and, int32 ``[A]``, each move's target."""


@runtime_checkable
class DrawsRollouts(Protocol):
    """An environment whose episodes ``jq.rollout`` records and the grid figures draw."""

    def obstacle_cells(self, state, params) -> jax.Array:
        """int32 ``[K]``: the obstacle cells of ``state``."""

    def occupancy(self, state, params) -> jax.Array:
        """bool ``[H, W]``: cells occupied by walls or obstacles."""


def env_allowed_actions(env, state, params):
    """bool ``[A]``: the actions ``env`` lets a policy choose in ``state``, or None (every
    action). An env restricts them by a ``masks_actions`` attribute that is True and an
    ``allowed_actions(state, params)`` method (a street graph with ``heading_rule=
    "existing_streets"``); the trainer's epsilon-greedy and Boltzmann choices, the greedy
    evaluations and rollouts choose among them."""
    if getattr(env, "masks_actions", False):
        return env.allowed_actions(state, params)
    return None


# capability name -> the protocol that declares it
CAPABILITIES = {"exact_model": HasExactModel, "track_memory": HasTrackMemory, "rollout": DrawsRollouts}


def capabilities(env) -> frozenset[str]:
    """The names of :data:`CAPABILITIES` whose protocol ``env`` satisfies."""
    return frozenset(name for name, proto in CAPABILITIES.items() if isinstance(env, proto))


def check_environment(env, what: str = "env") -> None:
    """Raise ``TypeError`` unless ``env`` satisfies :class:`Environment`,
    naming the members it lacks."""
    if isinstance(env, Environment):
        return
    members = ("name", "spec", "num_states", "num_actions", "action_names", "make_params", "validate_params",
               "reset", "step")
    missing = [m for m in members if not hasattr(env, m)]
    raise TypeError(f"{what}: expected an environment (jaxqnav.envs.Environment), got {type(env).__name__} "
                    f"lacking {missing}")


def params_fields(params) -> tuple[str, ...]:
    """The field names of a params dataclass, in order."""
    return tuple(f.name for f in dataclasses.fields(params))


def used_params(env, params) -> frozenset[str]:
    """The params fields ``env`` reads for its spec, derived from its code.

    ``reset``, ``step`` (with a traced action, so every action's code is
    live) and, when the env has it, ``step_autoreset`` are traced with every
    params leaf as an input; a field is read when an output depends on one
    of its leaves (a backward pass over the traced equations, counting every
    input of an equation whose output is needed, so a field used anywhere
    inside a loop or a branch counts). Fields the env's Python code skips
    for its spec (``reward_diagonal_step`` on a 4-connected grid, a street
    graph's ``goal_period`` without ``next_goals``) and fields that are None
    are not read.

    Args:
      env: an :class:`Environment`.
      params: its params (concrete; their shapes and dtypes matter, not their
        values).

    Returns:
      frozenset of field names.
    """
    leaves, treedef = jax.tree_util.tree_flatten_with_path(params)
    names = tuple(str(path[0].name) if hasattr(path[0], "name") else str(path[0]) for path, _ in leaves)
    avals = tuple(jax.ShapeDtypeStruct(jnp.shape(x), jnp.result_type(x)) for _, x in leaves)
    return _traced_reads(env, treedef, names, avals)


@functools.lru_cache(maxsize=256)
def _traced_reads(env, treedef, names, avals) -> frozenset[str]:
    def run(action, truncate, *xs):
        p = jax.tree.unflatten(treedef, xs)
        key = jax.random.key(0)
        obs, state = env.reset(key, p)
        outs = [obs, state, env.step(key, state, action, p)]
        if hasattr(env, "step_autoreset"):
            outs.append(env.step_autoreset(key, key, state, action, p, truncate))
        return outs

    jaxpr = jax.make_jaxpr(run)(jnp.int32(0), jnp.bool_(False), *avals).jaxpr
    var = jax.extend.core.Var
    needed = {v for v in jaxpr.outvars if isinstance(v, var)}
    for eqn in reversed(jaxpr.eqns):
        if any(v in needed for v in eqn.outvars):
            needed |= {v for v in eqn.invars if isinstance(v, var)}
    return frozenset(name for name, v in zip(names, jaxpr.invars[2:]) if v in needed)
