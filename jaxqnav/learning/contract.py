"""The update-rule contract: what a tabular learning rule gives the trainer.

A rule is written for *one* transition, in rlax's style and names: the
agent was in ``s_tm1``, took ``a_tm1``, received ``r_t`` and reached ``s_t``
with ``discount_t = gamma * (1 - terminated_t)`` (a time-limit truncation
still bootstraps). The trainer (:mod:`jaxqnav.training`) builds a
:class:`Transition` at every step, asks the rule for its TD error, and
applies the change in one place for every rule:

* one-step rules (Q-learning, SARSA, expected SARSA) change one entry,
  ``Q(s_tm1, a_tm1) <- Q(s_tm1, a_tm1) + alpha * td``;
* with eligibility traces (``HParams.lam > 0``, the rule's own carried state,
  :mod:`jaxqnav.learning.q_lambda`) the same TD error moves every entry along
  its trace, ``Q <- Q + alpha * td * e``.

The bookkeeping that follows a change (freezing a finished agent, the
averaged table's correction, the snapshots) is applied by the trainer to the
entries the change touched, the same way for every rule.

Adding a rule is one module with a class that satisfies :class:`UpdateRule`
plus one line in :data:`jaxqnav.learning.rules.RULES`; it is then sweepable as
``HParams(rule=name)`` and mixed rules in a sweep compile into one program
(the TD errors of the rules present are computed and one is selected per
agent, as the exploration kinds are).
"""

from __future__ import annotations

from typing import Any, NamedTuple, Protocol, runtime_checkable

import jax

from .._select import pick

__all__ = ["Transition", "UpdateRule", "NEXT_ACTION", "POLICY_PROBABILITIES", "TRANSITION_EXTRAS",
           "check_rule", "pick"]

# Optional inputs a rule may read, beyond Q-learning's: the behaviour policy's
# next action at s_t (on-policy rules, SARSA) and its distribution over the
# actions at s_t (expected SARSA). The trainer computes only those read by a
# rule present in the batch.
NEXT_ACTION = "a_t"
POLICY_PROBABILITIES = "probs_t"
TRANSITION_EXTRAS = (NEXT_ACTION, POLICY_PROBABILITIES)


class Transition(NamedTuple):
    """One transition, as a rule sees it (scalars and rows of one agent).

    Attributes:
      q_tm1_a: float32 scalar, ``Q(s_tm1, a_tm1)`` before this step's update.
      r_t: float32 scalar reward of the step.
      discount_t: float32 scalar, ``gamma * (1 - terminated_t)``.
      q_t: float32 ``[A]``, ``Q(s_t, .)`` before this step's update.
      a_t: int32 scalar, the action the behaviour policy takes in ``s_t``
        next (drawn with the next step's words from ``q_t``); None unless a
        rule of the batch reads it.
      probs_t: float32 ``[A]``, the behaviour policy's probabilities in
        ``s_t`` (the distribution ``a_t`` is drawn from); None unless a rule
        of the batch reads it.
    """

    q_tm1_a: Any
    r_t: Any
    discount_t: Any
    q_t: Any
    a_t: Any = None
    probs_t: Any = None


@runtime_checkable
class UpdateRule(Protocol):
    """A tabular update rule.

    Attributes:
      name: the name users pass as ``HParams(rule=name)``.
      reads: the optional :class:`Transition` fields it needs, a subset of
        :data:`TRANSITION_EXTRAS`.
      traces: True when eligibility traces (``HParams.lam > 0``) may spread
        its TD error (the trace mechanism's cut after exploratory actions is
        Watkins' form, written for the greedy target of Q-learning).
      citation: the paper and equation it implements.
    """

    name: str
    reads: frozenset
    traces: bool
    citation: str

    def td_error(self, t: Transition) -> jax.Array:
        """float32 scalar TD error of ``t`` (the update is ``alpha`` times it)."""
        ...


def check_rule(rule) -> None:
    """``TypeError`` unless ``rule`` satisfies :class:`UpdateRule`, naming what is missing."""
    missing = [name for name in ("name", "reads", "traces", "citation", "td_error") if not hasattr(rule, name)]
    if missing:
        raise TypeError(f"{type(rule).__name__} is not an UpdateRule: missing {missing}")
    unknown = set(rule.reads) - set(TRANSITION_EXTRAS)
    if unknown:
        raise TypeError(f"{rule.name}: reads unknown transition fields {sorted(unknown)}; "
                        f"valid: {list(TRANSITION_EXTRAS)}")
