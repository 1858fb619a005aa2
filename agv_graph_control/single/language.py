"""Excursions and pattern blocks on a guide-path graph (paper section 2, MATH.md section 8).

An excursion is a sequence of edges in which consecutive edges share a vertex. A block
``B = B_0 ... B_{M-1}`` is the pattern to repeat; it must be a closed legal cycle (E15: the
pair ``B_{M-1} B_0`` must be legal too). Consecutive block letters must differ: an AGV that
docks at the far end of an edge and comes back along it adds no letter.
"""

from __future__ import annotations

from typing import Sequence, TYPE_CHECKING

from agv_graph_control.graph import GraphError

if TYPE_CHECKING:
    from agv_graph_control.graph.guide_path import GuidePathGraph


class BlockError(ValueError):
    """A pattern block is not a closed legal cycle of the graph; the message says why."""


def is_legal(graph: GuidePathGraph, e: str, f: str) -> bool:
    """True when ``e f`` is a legal block: the two edges share a vertex."""
    return graph.share_vertex(e, f)


def first_illegal(graph: GuidePathGraph, seq: Sequence[str], closed: bool = False) -> int | None:
    """Index ``k`` of the first pair ``seq[k], seq[k+1]`` that does not meet, or None.

    With ``closed=True`` the pair ``seq[-1], seq[0]`` is checked last (index ``len - 1``).
    """
    n = len(seq)
    last = n if closed and n > 1 else n - 1
    for k in range(max(last, 0)):
        if not graph.share_vertex(seq[k], seq[(k + 1) % n]):
            return k
    return None


def is_excursion(graph: GuidePathGraph, seq: Sequence[str]) -> bool:
    """True when every two consecutive edges of ``seq`` share a vertex."""
    return first_illegal(graph, seq) is None


def _ends(graph, e: str) -> str:
    edge = graph.edge(e)
    return f"{edge.tail}-{edge.head}"


def parse_block(graph: GuidePathGraph, spec: str | Sequence[str]) -> tuple[tuple[str, ...], tuple[float | None, ...]]:
    """Parse and check a block.

    Parameters
    ----------
    graph : GuidePathGraph
    spec : str or sequence of str
        ``"a,b,c"`` or ``["a", "b", "c"]``. A letter may carry its goal point,
        ``EDGE@DIST`` (distance from the edge's tail, strictly inside the edge). A subdivided
        homoclinic edge's name stands for its three pieces.

    Returns
    -------
    edges : tuple of str
    goals : tuple of float or None
        Per letter; None means the default goal.

    Raises
    ------
    BlockError
        Empty block, an empty letter (``a,,b``), ``EDGE@`` without a goal, unknown edge, a
        letter repeated in place, two consecutive edges (or the last and the first) that do
        not meet.
    """
    if isinstance(spec, str):
        items = [s.strip() for s in spec.split(",")]
    else:
        items = [str(s).strip() for s in spec]
    example = ",".join(graph.edge_names[:2])
    if not any(items):
        raise BlockError(f"the block is empty: give the edges to visit in turn, e.g. {example}")
    if not all(items):
        k = items.index("")
        raise BlockError(f"block letter {k + 1} of {len(items)} is empty (two commas in a row, or a "
                         f"comma at an end): separate the edges by single commas, e.g. {example}")
    edges: list[str] = []
    goals: list[float | None] = []
    for item in items:
        name, at, goal = item.partition("@")
        if at and not goal.strip():
            raise BlockError(f"block letter '{item}': no goal after '@': give EDGE@DIST (the distance "
                             f"from the edge's tail) or drop the '@'")
        name, goal = name.strip(), goal.strip()
        try:
            pieces = graph.expand_edges([name])
            for p in pieces:
                graph.edge(p)
        except GraphError as exc:
            raise BlockError(f"block letter '{item}': {exc}") from None
        g = None
        if goal:
            if len(pieces) > 1:
                raise BlockError(f"block letter '{item}': a goal cannot be given on a subdivided "
                                 f"homoclinic edge; give it on one of {', '.join(pieces)}")
            try:
                g = float(goal)
            except ValueError:
                raise BlockError(f"block letter '{item}': goal '{goal}' is not a number") from None
            length = graph.edge(name).length
            if not 0.0 < g < length:
                raise BlockError(f"block letter '{item}': the goal must lie strictly inside the "
                                 f"edge, 0 < DIST < {length:g}")
        edges.extend(pieces)
        goals.extend([g] * len(pieces))
    m = len(edges)
    if m > 1:
        for k in range(m):
            if edges[k] == edges[(k + 1) % m]:
                where = (f"positions {k + 1} and {k + 2}" if k + 1 < m
                         else "the last and the first position (the block repeats cyclically)")
                raise BlockError(
                    f"edge '{edges[k]}' follows itself at {where}: consecutive block edges must "
                    "differ (going to the far end of an edge and back adds no letter)")
    k = first_illegal(graph, edges, closed=True)
    if k is not None:
        e, f = edges[k], edges[(k + 1) % m]
        if k < m - 1:
            raise BlockError(f"edges '{e}' and '{f}' do not meet ('{e}' joins {_ends(graph, e)}, "
                             f"'{f}' joins {_ends(graph, f)}): consecutive block edges must "
                             "share a vertex")
        back = list(reversed(edges[1:-1]))
        hint = ""
        if back and first_illegal(graph, edges + back, closed=True) is None:
            hint = f"; close it, e.g. {','.join(edges + back)}"
        raise BlockError(f"the block is not a closed legal cycle: its last edge '{e}' and its first "
                         f"edge '{f}' do not meet ('{e}' joins {_ends(graph, e)}, '{f}' joins "
                         f"{_ends(graph, f)}), so B B B ... is not an excursion{hint}")
    return tuple(edges), tuple(goals)


def block_tail_start(seq: Sequence[str], block: Sequence[str]) -> int | None:
    """Smallest ``t`` with ``seq[t:]`` a run of the block repeated, at any phase; None if empty.

    ``seq[t:]`` must be at least one full block long.
    """
    m, n = len(block), len(seq)
    if n < m:
        return None
    best = None
    for phase in range(m):
        t = n
        # walk backwards while seq matches block^infinity ending at this phase
        k = phase
        while t > 0 and seq[t - 1] == block[k]:
            t -= 1
            k = (k - 1) % m
        if n - t >= m and (best is None or t < best):
            best = t
    return best


def realizes(seq: Sequence[str], block: Sequence[str]) -> bool:
    """True when the finite excursion ``seq`` ends in at least one full repetition of ``block``
    (up to rotation), the finite witness of "reaches B B B ... under the shift"."""
    return block_tail_start(seq, block) is not None
