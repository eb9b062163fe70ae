"""Pure-functional environments and the registry."""

from .contract import AutoResetOutput, Environment, ResetOutput, StepInfo, StepOutput
from .grid import GridParams, GridSpec, GridState, GridWorld, blocked_probability, diagonal_step_reward
from .maps import STATIC_20X20, TextMap, from_text, parse_ascii_map, read_map, to_text
from .point_robot import (PointRobot, PointRobotParams, PointRobotSpec, PointRobotState, feasible_layouts,
                          first_feasible_layout, layout_is_feasible, random_layout,
                          route_clearance)
from .registry import make, make_grid, register, registered
from .tabular import TabularMDP, TabularModel, TabularParams, TabularSpec, TabularState, frozen_lake, tabular_mdp
from .street_graph import (StreetGraph, StreetGraphParams, StreetGraphSpec, StreetGraphState, random_street_graph,
                           graph_from_edges, validate_graph)

__all__ = ["Environment", "ResetOutput", "StepOutput", "AutoResetOutput", "StepInfo",
           "GridParams", "GridSpec", "GridState", "GridWorld", "blocked_probability", "diagonal_step_reward",
           "STATIC_20X20", "parse_ascii_map", "TextMap", "from_text", "read_map", "to_text",
           "make", "make_grid", "register", "registered",
           "TabularMDP", "TabularModel", "TabularParams", "TabularSpec", "TabularState", "tabular_mdp", "frozen_lake",
           "PointRobot", "PointRobotParams", "PointRobotSpec", "PointRobotState", "random_layout",
           "feasible_layouts", "first_feasible_layout", "layout_is_feasible", "route_clearance",
           "StreetGraph", "StreetGraphParams", "StreetGraphSpec", "StreetGraphState", "random_street_graph",
           "graph_from_edges", "validate_graph"]
