"""The registry of update rules: ``HParams(rule=name)`` for every name here.

A rule's code (stored in ``HParams.rule`` so that rules can be swept in one
compiled program) is its position in :data:`RULES`; append new rules at the
end so existing codes keep their meaning in stored results.
"""

from __future__ import annotations

import jax.numpy as jnp

from .contract import Transition, check_rule
from .expected_sarsa import ExpectedSarsa
from .q_learning import QLearning
from .sarsa import Sarsa

__all__ = ["RULES", "RULE_KINDS", "Q_LEARNING", "rule_named", "rule_of_code", "reads_of", "td_error"]

RULES = (
    QLearning(),
    Sarsa(),
    ExpectedSarsa(),
)
RULE_KINDS = {rule.name: code for code, rule in enumerate(RULES)}
Q_LEARNING = RULE_KINDS["q_learning"]
for _rule in RULES:
    check_rule(_rule)


def rule_named(name: str):
    """The registered rule called ``name`` (``ValueError`` naming the valid ones)."""
    if name not in RULE_KINDS:
        raise ValueError(f"rule: unknown rule {name!r}; valid: {sorted(RULE_KINDS)}")
    return RULES[RULE_KINDS[name]]


def rule_of_code(code: int):
    """The registered rule with code ``code``."""
    return RULES[int(code)]


def reads_of(codes) -> frozenset:
    """The optional transition fields read by any of the rules ``codes``."""
    out = set()
    for code in codes:
        out |= RULES[code].reads
    return frozenset(out)


def td_error(code, t: Transition, codes) -> jnp.ndarray:
    """The TD error of the rule with (traced) ``code``, among the rules ``codes``
    that may occur (static): each present rule's error is computed and one is
    selected, so a batch mixing rules is one program.

    Args:
      code: int32 scalar rule code (``HParams.rule``).
      t: the :class:`~jaxqnav.learning.contract.Transition`.
      codes: static tuple of the codes present (``Variant.rules``).
    """
    codes = sorted(codes)
    out = RULES[codes[-1]].td_error(t)
    for c in codes[:-1]:
        out = jnp.where(code == c, RULES[c].td_error(t), out)
    return out
