"""Baselines measured against the paper's controllers (outside the product path).

``time_optimal`` and ``cspace_grid`` moved to `agv_graph_control.plan` (the time-tuned and fin
fields, live controllers, need them); the old module names stay importable here as aliases of
the moved modules, so ``agv_graph_control.baselines.time_optimal`` is
``agv_graph_control.plan.time_optimal``.
"""

import sys as _sys

from agv_graph_control.plan import cspace_grid, time_optimal

_sys.modules[__name__ + ".time_optimal"] = time_optimal
_sys.modules[__name__ + ".cspace_grid"] = cspace_grid
