"""Guide-path graphs (paper section 2): vertices in the plane, named edges with lengths.

Positions are intrinsic, ``(edge, dist)`` with ``dist`` measured from the edge's tail.
"""

from .guide_path import VERTEX_TOL, Edge, GraphError, GuidePathGraph, read_edge_dist, ygraph
from .open_rmf import from_open_rmf, is_open_rmf
from .yaml_io import graph_from_dict, load_graph, read_graph_file

__all__ = ["VERTEX_TOL", "Edge", "GraphError", "GuidePathGraph", "ygraph", "load_graph",
           "graph_from_dict", "read_graph_file", "from_open_rmf", "is_open_rmf"]
