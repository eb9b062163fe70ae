"""Watkins' Q(lambda) eligibility traces for one agent (seed 000, Steps 5-6).

Sutton & Barto (1998), section 7.6. After the action ``a_t`` in ``s_t`` is
chosen, the traces of the previous step decay and the visited pair is marked:

    e(s, a) <- gamma * lambda * e(s, a)                  for every (s, a),
    e(s_t, a_t) <- 1            (replacing traces)   or  e(s_t, a_t) + 1 (accumulating),

and every entry of the table moves along the trace by the step's TD error
``delta_t = r + gamma * max_a' Q(s', a') - Q(s_t, a_t)``:

    Q(s, a) <- Q(s, a) + alpha * delta_t * e(s, a).

In Watkins' form the traces are cut to zero whenever ``a_t`` is exploratory
(not greedy for ``Q(s_t, .)``), because the return that follows no longer
belongs to the greedy policy; seed 000 writes the update without that cut
(``keep`` True here), and without any decay: ``e(s_t, a_t) <- 1``, then the
whole table moves by ``alpha * delta * e`` (``decay = 1``; the trainer's
``trace_decay="lambda"`` with ``lam = 1``). The trainer starts the traces
from zero at each episode by default; seed 000's Step 1 sets ``e = 0`` once,
before the first cycle (the trainer's ``trace_reset="never"``).

When the next action is chosen: Sutton & Barto's box (Figure 7.14) chooses
``a'`` from Q *before* the step's update; the trainer chooses every action
at its own step from the current Q, as seed 000's Steps 2-6 and the
one-step Q-learning box (Figure 6.12) do, so that ``lambda = 0`` is exactly
one-step Q-learning. The two orders differ only when an update touches
``Q(s', .)``. ``tests/reference.py`` writes the box out in NumPy with both
orders, and ``tests/test_training.py`` checks the trainer against it step
for step.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from .contract import pick

__all__ = ["mark_trace", "trace_update", "watkins_traces", "TRACE_KINDS", "TRACE_CUTS", "TRACE_DECAYS",
           "TRACE_RESETS"]

# The trace options, stored as int codes in HParams (sweepable).
TRACE_KINDS = {"replacing": 0, "accumulating": 1}
TRACE_CUTS = {"watkins": 0, "none": 1}
TRACE_DECAYS = {"gamma_lambda": 0, "lambda": 1}
TRACE_RESETS = {"episode": 0, "never": 1}


def mark_trace(e: jax.Array, s_t, a_t, keep, decay, replacing) -> jax.Array:
    """Decay (or cut) the traces and mark the pair visited now.

    Args:
      e: float32 ``[S, A]`` traces after the previous step.
      s_t, a_t: int32 scalars, the state and the action taken now.
      keep: bool scalar; False cuts every trace to zero first (an exploratory
        action in Watkins' form, or the first step of an episode).
      decay: float scalar in [0, 1], ``gamma * lambda`` (Watkins) or ``lambda``.
      replacing: bool scalar; True sets ``e(s_t, a_t) = 1``, False adds 1.

    Returns:
      float32 ``[S, A]`` traces for this step's update.
    """
    e = jnp.where(keep, e * decay, 0.0)
    # the mark as an elementwise select, not a scatter: one pass over the table,
    # which XLA fuses with the decay and with the update that reads it
    here = (jnp.arange(e.shape[0])[:, None] == s_t) & (jnp.arange(e.shape[1])[None, :] == a_t)
    return jnp.where(here, jnp.where(replacing, 1.0, e + 1.0), e)


def trace_update(q: jax.Array, e: jax.Array, td, alpha, apply=True) -> jax.Array:
    """``Q + alpha * td * e`` (the whole table; unchanged when ``apply`` is False).

    Args:
      q, e: float32 ``[S, A]`` table and traces.
      td: float scalar TD error of this step.
      alpha: step size.
      apply: bool (may be traced); False returns ``q`` bit for bit.
    """
    return jnp.where(apply, q + alpha * (td * e), q)


def watkins_traces(e: jax.Array, s_tm1, a_tm1, q_tm1: jax.Array, first_step, hp) -> jax.Array:
    """The traces for this step's update: the carried state of the trace rule.

    The previous step's traces decay by ``gamma * lam`` (``hp.trace_decay ==
    "gamma_lambda"``) or by ``lam`` (``"lambda"``) now that the action taken
    after them is known; they are cut to zero instead when that action was
    exploratory (not greedy for ``Q(s_tm1, .)``; ``hp.trace_cut == "watkins"``)
    and at the first step of an episode (unless ``hp.trace_reset ==
    "never"``). Then ``e(s_tm1, a_tm1)`` is set to 1 (replacing) or
    incremented (accumulating); see :func:`mark_trace`.

    Args:
      e: float32 ``[S, A]`` traces after the previous step.
      s_tm1, a_tm1: int32 scalars, the state and the action taken now.
      q_tm1: float32 ``[A]``, ``Q(s_tm1, .)`` before the update (greedy test).
      first_step: bool scalar, the step is the first of its episode.
      hp: :class:`~jaxqnav.hparams.HParams` of scalars (``gamma``, ``lam``,
        ``traces``, ``trace_cut``, ``trace_decay``, ``trace_reset``).

    Returns:
      float32 ``[S, A]`` traces; the update is then :func:`trace_update`.
    """
    greedy = pick(q_tm1, a_tm1) == jnp.max(q_tm1)
    in_episode = ~first_step | (hp.trace_reset == TRACE_RESETS["never"])
    keep = in_episode & (greedy | (hp.trace_cut == TRACE_CUTS["none"]))
    decay = jnp.where(hp.trace_decay == TRACE_DECAYS["lambda"], hp.lam, hp.gamma * hp.lam)
    return mark_trace(e, s_tm1, a_tm1, keep, decay, hp.traces == TRACE_KINDS["replacing"])
