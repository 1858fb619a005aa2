"""Moved to `agv_graph_control.plan.time_optimal` (a live controller needs it); kept for old imports."""

from agv_graph_control.plan.time_optimal import *  # noqa: F401,F403
from agv_graph_control.plan.time_optimal import __doc__ as _moved_doc  # noqa: F401
