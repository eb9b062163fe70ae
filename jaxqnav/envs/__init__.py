"""Pure-functional environments and the registry."""

from .grid import GridParams, GridSpec, GridState, GridWorld, StepInfo, blocked_probability
from .maps import STATIC_20X20, parse_ascii_map
from .point_robot import (PointRobot, PointRobotParams, PointRobotSpec, PointRobotState, feasible_layouts,
                          first_feasible_layout, layout_is_feasible, random_layout)
from .registry import make, register, registered
from .street_graph import (StreetGraph, StreetGraphParams, StreetGraphSpec, StreetGraphState, random_street_graph,
                           graph_from_edges, validate_graph)

__all__ = ["GridParams", "GridSpec", "GridState", "GridWorld", "StepInfo", "blocked_probability",
           "STATIC_20X20", "parse_ascii_map", "make", "register", "registered",
           "PointRobot", "PointRobotParams", "PointRobotSpec", "PointRobotState", "random_layout",
           "feasible_layouts", "first_feasible_layout", "layout_is_feasible",
           "StreetGraph", "StreetGraphParams", "StreetGraphSpec", "StreetGraphState", "random_street_graph",
           "graph_from_edges", "validate_graph"]
