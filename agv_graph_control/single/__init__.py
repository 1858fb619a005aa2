"""One AGV on any guide-path graph (paper section 2, MATH.md section 8).

Excursions and blocks (`language`), the level partition and least legal successor (`levels`),
the graph controller G on the (edge, phase) state (`graph_controller`), edge point fields and
"prepares" (`edge_point_field`), the latched hybrid controller (`hybrid_controller`) and its
event-exact simulation (`simulate`).
"""

from .edge_point_field import EdgePointField, prepares, sublevel_intervals
from .graph_controller import GraphController, State
from .hybrid_controller import Command, HybridController
from .language import BlockError, block_tail_start, is_excursion, is_legal, parse_block, realizes
from .levels import LevelPartition, least_legal_successor, level_partition
from .simulate import SingleRun, simulate_single

__all__ = ["EdgePointField", "prepares", "sublevel_intervals", "GraphController", "State",
           "Command", "HybridController", "BlockError", "block_tail_start", "is_excursion",
           "is_legal", "parse_block", "realizes", "LevelPartition", "least_legal_successor",
           "level_partition", "SingleRun", "simulate_single"]
