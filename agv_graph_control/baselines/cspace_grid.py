"""Moved to `agv_graph_control.plan.cspace_grid`; kept for old imports."""

from agv_graph_control.plan.cspace_grid import *  # noqa: F401,F403
