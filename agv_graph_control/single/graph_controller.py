"""The graph controller G (paper eq_graph_control) on the (edge, phase) state of E16.

On level 0 the state is ``(B_k, k)``, ``k`` the position in the block, and
``G(B_k, k) = (B_{k+1}, k+1 mod M)``; so a block with a repeated edge is realized. From level
1, G enters the block at the least ``k`` with ``e B_k`` legal. From level ``p >= 2``,
``G(e^p_i) = e^{p-1}_{L(e^p_i)}`` with the least legal successor of `levels`. Off level 0 the
phase is -1.
"""

from __future__ import annotations

from typing import NamedTuple, Sequence, TYPE_CHECKING

from .language import BlockError, parse_block
from .levels import LevelPartition, least_legal_successor, level_partition

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph


class State(NamedTuple):
    """Discrete state of G: an edge and its block phase (-1 off level 0)."""

    edge: str
    phase: int


class GraphController:
    """The graph controller G for one block on one graph.

    Parameters
    ----------
    graph : GuidePathGraph
    block : str or sequence of str
        The pattern (see `parse_block`); a closed legal cycle.

    Attributes
    ----------
    block : tuple of str
    goals : tuple of float or None
        Per block position, the goal given with ``EDGE@DIST`` (None: default).
    partition : LevelPartition
    unreachable : tuple of str
        Edges from which the block cannot be reached; G is undefined there.
    """

    def __init__(self, graph: GuidePathGraph, block: str | Sequence[str]):
        self.graph = graph
        self.block, self.goals = parse_block(graph, block)
        self.partition: LevelPartition = level_partition(graph, self.block)
        self.unreachable = self.partition.unreachable

    @property
    def M(self) -> int:
        """Block length."""
        return len(self.block)

    def level(self, edge: str) -> int:
        """Level of ``edge`` (`BlockError` if the block cannot be reached from it)."""
        self.graph.edge(edge)
        try:
            return self.partition.level_of[edge]
        except KeyError:
            raise BlockError(
                f"edge '{edge}' is in the part of the graph from which the block cannot be "
                f"reached (edges {', '.join(self.unreachable)}); start on an edge connected "
                "to the block") from None

    def initial_state(self, edge: str) -> State:
        """State of an AGV starting on ``edge`` (level 0: the first phase with that edge)."""
        if self.level(edge) == 0:
            return State(edge, self.block.index(edge))
        return State(edge, -1)

    def successor(self, state: State) -> State:
        """``G(state)``."""
        edge, phase = state
        p = self.level(edge)
        if p == 0:
            if not (0 <= phase < self.M and self.block[phase] == edge):
                raise ValueError(f"state {tuple(state)} is not a block position")
            k = (phase + 1) % self.M
            return State(self.block[k], k)
        if p == 1:
            for k, f in enumerate(self.block):
                if self.graph.share_vertex(edge, f):
                    return State(f, k)
            raise AssertionError(f"level-1 edge '{edge}' meets no block edge")
        j = least_legal_successor(self.graph, self.partition, edge)
        return State(self.partition.levels[p - 1][j], -1)

    __call__ = successor

    def orbit(self, start: str | State | tuple, n: int) -> list[State]:
        """The first ``n`` states of the orbit of G from ``start`` (an edge or a `State`)."""
        s = self.initial_state(start) if isinstance(start, str) else State(*start)
        out = []
        for _ in range(n):
            out.append(s)
            s = self.successor(s)
        return out

    def edge_orbit(self, start: str | State | tuple, n: int) -> list[str]:
        """Edges of the first ``n`` G-iterates from ``start``."""
        return [s.edge for s in self.orbit(start, n)]

    def depth(self, edge: str) -> int:
        """Number of G-steps from ``edge`` until the state is on level 0 (its level)."""
        return self.level(edge)

    def describe(self) -> dict:
        """JSON-ready levels, block and unreachable part."""
        return {"block": list(self.block),
                "levels": [list(lv) for lv in self.partition.levels],
                "unreachable": list(self.unreachable)}


def check_orbit(controller: GraphController, start: str, extra_cycles: int = 2) -> Sequence[str]:
    """G-orbit from ``start`` long enough to reach the block and repeat it ``extra_cycles``
    times; raises AssertionError if it is not legal or does not end in the block repeated."""
    from .language import block_tail_start, is_excursion

    n = controller.depth(start) + extra_cycles * controller.M + 1
    seq = controller.edge_orbit(start, n)
    if not is_excursion(controller.graph, seq):
        raise AssertionError(f"G-orbit {seq} is not an excursion")
    t = block_tail_start(seq, controller.block)
    if t is None or t > controller.depth(start):
        raise AssertionError(f"G-orbit {seq} does not end in {controller.block} repeated")
    return seq
