"""The level partition of the edges and the least legal successor (paper eq_successor, E14).

``E^0`` is the set of block edges, ordered by first appearance; ``E^{n+1}`` the edges not yet
used that share a vertex with an edge of ``E^n`` (a breadth-first search). Higher levels are
ordered by the graph's edge order. Edges in no level are those from which the block cannot be
reached (another component of a disconnected graph).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Sequence, TYPE_CHECKING

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph


@dataclass(frozen=True)
class LevelPartition:
    """Levels ``E^0, E^1, ...`` and the unreachable rest.

    Attributes
    ----------
    levels : tuple of tuple of str
        ``levels[p]`` lists ``E^p`` in its order (``e^p_1, e^p_2, ...``).
    unreachable : tuple of str
        Edges from which the block cannot be reached.
    level_of : dict str -> int
    """

    levels: tuple
    unreachable: tuple
    level_of: dict

    def index(self, edge: str) -> int:
        """Position of ``edge`` in its level (0-based)."""
        return self.levels[self.level_of[edge]].index(edge)


def level_partition(graph: GuidePathGraph, block: Sequence[str]) -> LevelPartition:
    """Level partition of ``graph``'s edges for a block (MATH.md section 8)."""
    first: list[str] = []
    for e in block:
        if e not in first:
            first.append(e)
    levels = [tuple(first)]
    level_of = {e: 0 for e in first}
    frontier_vertices = {v for e in first for v in (graph.edges[e].tail, graph.edges[e].head)}
    while True:
        nxt = tuple(n for n, e in graph.edges.items() if n not in level_of
                    and (e.tail in frontier_vertices or e.head in frontier_vertices))
        if not nxt:
            break
        p = len(levels)
        for n in nxt:
            level_of[n] = p
        levels.append(nxt)
        frontier_vertices = {v for n in nxt for v in (graph.edges[n].tail, graph.edges[n].head)}
    unreachable = tuple(n for n in graph.edges if n not in level_of)
    return LevelPartition(tuple(levels), unreachable, level_of)


def least_legal_successor(graph: GuidePathGraph, partition: LevelPartition, edge: str) -> int:
    """``L(e^p_i)`` for ``p > 0``: the least ``j`` (0-based) with ``e^p_i e^{p-1}_j`` legal.

    The bound is ``j < M_{p-1}``, the size of the level below (E14; the paper prints ``M_p``).
    Level 0 is not handled here: it follows the block's phase (see `GraphController`).
    """
    p = partition.level_of[edge]
    if p == 0:
        raise ValueError(f"edge '{edge}' is on level 0; its successor follows the block phase")
    below = partition.levels[p - 1]
    for j, f in enumerate(below):
        if graph.share_vertex(edge, f):
            return j
    raise AssertionError(f"edge '{edge}' on level {p} meets no edge of level {p - 1}")
