"""Update rules, exploration policies and schedules (each written for one agent)."""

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
from .q_lambda import mark_trace, trace_update
from .q_learning import q_learning_td_error, q_learning_update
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
    "BOLTZMANN", "EPSILON_GREEDY", "EXPLORATION_KINDS", "boltzmann_action", "boltzmann_probabilities",
    "epsilon_greedy_action", "epsilon_greedy_probabilities", "greedy_action", "greedy_probabilities",
    "mark_trace", "trace_update", "q_learning_td_error", "q_learning_update", "CONSTANT", "EXPONENTIAL", "LINEAR", "SCHEDULE_KINDS",
    "constant_schedule", "exponential_schedule", "linear_schedule", "schedule_value",
]
