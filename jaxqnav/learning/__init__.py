"""Update rules (the contract, the registry and one module per rule), exploration
policies and schedules, each written for one agent."""

from .contract import Transition, UpdateRule, check_rule

from .exploration import (
    BOLTZMANN,
    EPSILON_GREEDY,
    EXPLORATION_KINDS,
    boltzmann_action,
    boltzmann_probabilities,
    epsilon_greedy_action,
    epsilon_greedy_probabilities,
    greedy_action,
    greedy_probabilities,
)
from .expected_sarsa import ExpectedSarsa, expected_sarsa_td_error
from .q_lambda import mark_trace, trace_update, watkins_traces
from .q_learning import QLearning, q_learning_td_error, q_learning_update
from .rules import RULE_KINDS, RULES, rule_named
from .sarsa import Sarsa, sarsa_td_error
from .schedules import (
    CONSTANT,
    EXPONENTIAL,
    LINEAR,
    SCHEDULE_KINDS,
    constant_schedule,
    exponential_schedule,
    linear_schedule,
    schedule_value,
)

__all__ = [
    "Transition", "UpdateRule", "check_rule", "RULES", "RULE_KINDS", "rule_named", "QLearning", "Sarsa",
    "ExpectedSarsa", "sarsa_td_error", "expected_sarsa_td_error", "watkins_traces",
    "BOLTZMANN", "EPSILON_GREEDY", "EXPLORATION_KINDS", "boltzmann_action", "boltzmann_probabilities",
    "epsilon_greedy_action", "epsilon_greedy_probabilities", "greedy_action", "greedy_probabilities",
    "mark_trace", "trace_update", "q_learning_td_error", "q_learning_update", "CONSTANT", "EXPONENTIAL", "LINEAR", "SCHEDULE_KINDS",
    "constant_schedule", "exponential_schedule", "linear_schedule", "schedule_value",
]
