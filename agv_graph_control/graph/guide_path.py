"""Guide-path graphs: vertices in the plane, named edges with lengths, intrinsic positions.

A position on a graph is intrinsic: ``(edge, dist)`` with ``dist`` the distance along the edge
from its tail, in ``[0, edge.length]``. ``dist == 0`` is the tail vertex, ``dist == length`` the
head vertex. Every method that is evaluated on many positions accepts arrays (edge names or
integer edge indices, and distances) and broadcasts.
"""

from __future__ import annotations

import math
import numbers
from dataclasses import dataclass, field
from typing import Iterable, Mapping, Sequence, TYPE_CHECKING

import numpy as np

if TYPE_CHECKING:
    from numpy.typing import ArrayLike

#: Distances below this (in the graph's length unit) count as "at the vertex".
VERTEX_TOL = 1e-9


class GraphError(ValueError):
    """A guide-path graph, or a position on it, is malformed; the message names the item."""


def read_edge_dist(text: str, example: str = "e1:0.5") -> tuple[str, float]:
    """Split ``"EDGE:DIST"`` into (edge name, distance): the one reader of that syntax.

    Used by `GuidePathGraph.parse_position` (any graph) and
    `agv_graph_control.ygraph.configuration.parse_position` (the Y-graph), which check the edge
    and the distance each on its own graph.

    Raises
    ------
    ValueError
        If there is no ``:`` or the distance is not a number (``example`` shows the form).
    """
    edge, sep, d = str(text).strip().rpartition(":")
    if not sep:
        raise ValueError(f"write EDGE:DIST, e.g. {example}")
    try:
        dist = float(d)
    except ValueError:
        raise ValueError(f"the distance {d!r} is not a number; write EDGE:DIST, e.g. {example}") from None
    return edge.strip(), dist


@dataclass(frozen=True)
class Edge:
    """A guide-path edge.

    Attributes
    ----------
    name : str
        Unique edge name.
    tail, head : str
        End vertices; positions are measured from ``tail``.
    length : float
        Along-path length (> 0).
    points : tuple of (float, float)
        Planar polyline from the tail vertex to the head vertex (both included). The embedding
        of ``(edge, dist)`` is the point at arc-length fraction ``dist / length`` of it.
    """

    name: str
    tail: str
    head: str
    length: float
    points: tuple = field(default=(), compare=False, repr=False)


def real_number(value: object) -> float:
    """A number as float; `TypeError` for anything else (YAML's true and "7" included)."""
    if isinstance(value, bool) or not isinstance(value, numbers.Real):
        raise TypeError(value)
    return float(value)


def number_text_hint(value: object) -> str:
    """For text that reads as a number (``1e3``, ``1.0e12``: text to YAML 1.1, which PyYAML reads),
    how to write it as a number; else ``""``."""
    if not isinstance(value, str):
        return ""
    try:
        x = float(value)
    except ValueError:
        return ""
    if not math.isfinite(x):
        return ""
    if "e" not in value.lower():
        return f" ('{value}' is text: it is quoted; write it without the quotes)"
    mantissa, exponent = f"{x:.6e}".split("e")
    short = f"{mantissa.rstrip('0').rstrip('.')}"
    short = (short if "." in short else short + ".0") + f"e{int(exponent):+d}"
    return (f" ('{value}' is text: quoted, or a number YAML 1.1 does not read, which needs a dot and a "
            f"signed exponent: write {x!r} or {short})")


def _finite_xy(value, what: str) -> tuple[float, float]:
    try:
        if isinstance(value, (str, bytes)) or len(value) != 2:
            raise TypeError
        x, y = real_number(value[0]), real_number(value[1])
    except (TypeError, ValueError):
        hint = next((h for h in map(number_text_hint, value if isinstance(value, (list, tuple)) else ()) if h), "")
        raise GraphError(f"{what} must be a pair of numbers [x, y], got {value!r}{hint}") from None
    if not (math.isfinite(x) and math.isfinite(y)):
        raise GraphError(f"{what} must be finite numbers, got {value!r}")
    return x, y


def _polyline_length(points: np.ndarray) -> float:
    return float(np.sum(np.hypot(*np.diff(points, axis=0).T)))


class GuidePathGraph:
    """A guide-path graph (paper section 2): vertices with planar coordinates and named edges.

    Parameters
    ----------
    vertices : mapping str -> (x, y)
        Vertex names and planar coordinates.
    edges : iterable of Edge or of mappings/tuples
        Each item is an `Edge`, a tuple ``(name, tail, head[, length])`` or a mapping with keys
        ``name, tail, head`` and optional ``length`` (default: planar length of the polyline),
        ``points`` (intermediate planar points of the polyline, tail and head excluded).
    name : str, optional
        Human-readable name of the layout.
    allow_disconnected : bool
        Accept a disconnected graph (the level partition of `agv_graph_control.single` then
        reports the part from which a block cannot be reached). Default: refuse it.

    Raises
    ------
    GraphError
        Unknown vertex, non-positive or non-finite length, duplicate name, a name both a
        vertex's and an edge's (a position given by name would be ambiguous), no edges, a
        disconnected graph (unless allowed). The message names the offending item.

    Notes
    -----
    A homoclinic edge (both ends at one vertex) is not contractible, so no edge point field
    exists on it (paper, Lemma EPF). It is subdivided into three edges ``NAME.1``, ``NAME.2``,
    ``NAME.3`` (tail to head) through new vertices ``NAME.a``, ``NAME.b``, each a third of the
    length; ``subdivided[NAME]`` lists the pieces and `expand_edges` rewrites a block.
    """

    def __init__(self, vertices: Mapping, edges: Iterable, name: str = "",
                 allow_disconnected: bool = False):
        self.name = str(name or "")
        if not isinstance(vertices, Mapping) or not vertices:
            raise GraphError("'vertices' must be a non-empty mapping NAME: [x, y], got "
                             f"{vertices!r}"[:200])
        self.vertices: dict[str, tuple[float, float]] = {}
        for vname, xy in vertices.items():
            vname = str(vname)
            if not vname:
                raise GraphError("a vertex has an empty name; every vertex needs a unique name")
            self.vertices[vname] = _finite_xy(xy, f"coordinates of vertex '{vname}'")
        self.subdivided: dict[str, tuple[str, str, str]] = {}
        self.edges: dict[str, Edge] = {}
        raw = list(edges)
        if not raw:
            raise GraphError("a guide-path graph needs at least one edge")
        for item in raw:
            self._add_edge(item)
        self.allow_disconnected = bool(allow_disconnected)
        self._finish()
        self.validate()

    # ------------------------------------------------------------------ construction
    def _add_edge(self, item) -> None:
        if isinstance(item, Edge):
            ename, tail, head, length, pts = item.name, item.tail, item.head, item.length, None
            if item.points:
                pts = list(item.points)[1:-1]
        elif isinstance(item, Mapping):
            unknown = set(item) - {"name", "tail", "head", "length", "points"}
            if unknown:
                raise GraphError(f"edge '{item.get('name', '?')}' has unknown keys "
                                 f"{sorted(unknown)}; allowed: name, tail, head, length, points")
            missing = [k for k in ("name", "tail", "head") if k not in item]
            if missing:
                raise GraphError(f"edge {item.get('name', item)!r} lacks {missing}; an edge "
                                 "needs name, tail and head (length and points are optional)")
            ename, tail, head = item["name"], item["tail"], item["head"]
            length, pts = item.get("length"), item.get("points")
        elif isinstance(item, (tuple, list)) and len(item) in (3, 4):
            ename, tail, head = item[:3]
            length, pts = (item[3] if len(item) == 4 else None), None
        else:
            raise GraphError(f"cannot read edge {item!r}: give (name, tail, head[, length]) or "
                             "a mapping with name, tail, head")
        ename, tail, head = str(ename), str(tail), str(head)
        if not ename:
            raise GraphError("an edge has an empty name; every edge needs a unique name")
        if ename in self.edges or ename in self.subdivided:
            raise GraphError(f"edge name '{ename}' is used twice; edge names must be unique")
        if ename in self.vertices:
            raise GraphError(f"edge name '{ename}' is also a vertex name: a position written '{ename}' "
                             f"(e.g. --start {ename}) would mean either the vertex or the edge's midpoint; "
                             "give the edge and the vertex different names")
        for end in (tail, head):
            if end not in self.vertices:
                known = ", ".join(sorted(self.vertices)[:12])
                raise GraphError(f"edge '{ename}' refers to unknown vertex '{end}' "
                                 f"(known vertices: {known}{', ...' if len(self.vertices) > 12 else ''})")
        inner = [] if pts is None else [
            _finite_xy(p, f"point {k} of edge '{ename}'") for k, p in enumerate(pts)]
        if length is not None:
            try:
                length = real_number(length)
            except TypeError:
                raise GraphError(f"edge '{ename}' has length {length!r}; a length must be a "
                                 f"positive number{number_text_hint(length)}") from None
            if not math.isfinite(length) or length <= 0.0:
                raise GraphError(f"edge '{ename}' has length {length!r}; a length must be a "
                                 "positive finite number")
        if tail == head:
            self._subdivide(ename, tail, length, inner)
            return
        poly = np.array([self.vertices[tail], *inner, self.vertices[head]], dtype=float)
        if length is None:
            length = _polyline_length(poly)
            if length <= 0.0:
                raise GraphError(f"edge '{ename}' has length 0 (its ends '{tail}' and '{head}' "
                                 "are at the same point); give it a positive 'length' or move a "
                                 "vertex")
        self.edges[ename] = Edge(ename, tail, head, float(length), tuple(map(tuple, poly)))

    def _subdivide(self, ename: str, vertex: str, length, inner) -> None:
        vx, vy = self.vertices[vertex]
        if inner:
            poly = np.array([(vx, vy), *inner, (vx, vy)], dtype=float)
        else:
            if length is None:
                # Its ends are one point: no drawing gives it a length, and none is made up.
                raise GraphError(f"edge '{ename}' is a loop at vertex '{vertex}' with neither a "
                                 "length nor points; give it a positive 'length' (it is drawn "
                                 "as a circle) or 'points'")
            # No drawing given: a circle through the vertex, of circumference `length`.
            circ = float(length)
            radius = circ / (2.0 * math.pi)
            ang = np.linspace(0.0, 2.0 * math.pi, 25)
            poly = np.stack([vx + radius * np.cos(-math.pi / 2.0 + ang),
                             vy + radius * (1.0 + np.sin(-math.pi / 2.0 + ang))], axis=1)
            poly[-1] = poly[0] = (vx, vy)
            length = circ
        total = _polyline_length(poly)
        if length is None:
            length = total
            if length <= 0.0:
                raise GraphError(f"edge '{ename}' is homoclinic (both ends at '{vertex}') and has "
                                 "no length; give it a positive 'length' or 'points'")
        cum = np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(poly, axis=0).T))])
        cuts = [0.0, total / 3.0, 2.0 * total / 3.0, total]
        names = (f"{ename}.1", f"{ename}.2", f"{ename}.3")
        mids = (f"{ename}.a", f"{ename}.b")
        for m, c in zip(mids, cuts[1:3]):
            if m in self.vertices or m in self.edges:
                raise GraphError(f"cannot subdivide homoclinic edge '{ename}': name '{m}' "
                                 f"is taken by a {'vertex' if m in self.vertices else 'edge'}; rename it")
            self.vertices[m] = (float(np.interp(c, cum, poly[:, 0])),
                                float(np.interp(c, cum, poly[:, 1])))
        ends = (vertex, *mids, vertex)
        for k in range(3):
            if names[k] in self.edges or names[k] in self.vertices:
                raise GraphError(f"cannot subdivide homoclinic edge '{ename}': name '{names[k]}' is taken "
                                 f"by {'an edge' if names[k] in self.edges else 'a vertex'}; rename it")
            lo, hi = cuts[k], cuts[k + 1]
            keep = (cum > lo) & (cum < hi)
            seg = [(float(np.interp(lo, cum, poly[:, 0])), float(np.interp(lo, cum, poly[:, 1])))]
            seg += [tuple(p) for p in poly[keep]]
            seg.append((float(np.interp(hi, cum, poly[:, 0])), float(np.interp(hi, cum, poly[:, 1]))))
            self.edges[names[k]] = Edge(names[k], ends[k], ends[k + 1], float(length) / 3.0,
                                        tuple(seg))
        self.subdivided[ename] = names

    def _finish(self) -> None:
        self.edge_names: tuple[str, ...] = tuple(self.edges)
        self.vertex_names: tuple[str, ...] = tuple(self.vertices)
        self._eidx = {n: k for k, n in enumerate(self.edge_names)}
        self._vidx = {n: k for k, n in enumerate(self.vertex_names)}
        self.tail_index = np.array([self._vidx[e.tail] for e in self.edges.values()], dtype=int)
        self.head_index = np.array([self._vidx[e.head] for e in self.edges.values()], dtype=int)
        self.lengths = np.array([e.length for e in self.edges.values()], dtype=float)
        self._incident: dict[str, list[str]] = {v: [] for v in self.vertices}
        for e in self.edges.values():
            self._incident[e.tail].append(e.name)
            self._incident[e.head].append(e.name)
        self._vdist = None
        self._poly = [np.asarray(e.points, dtype=float) for e in self.edges.values()]
        self._polycum = [np.concatenate([[0.0], np.cumsum(np.hypot(*np.diff(p, axis=0).T))])
                         for p in self._poly]

    # ------------------------------------------------------------------ structure
    def components(self) -> list[list[str]]:
        """Connected components as lists of vertex names (the first holds the first vertex)."""
        seen: set[str] = set()
        comps = []
        for start in self.vertex_names:
            if start in seen:
                continue
            comp, stack = [], [start]
            seen.add(start)
            while stack:
                v = stack.pop()
                comp.append(v)
                for en in self._incident[v]:
                    w = self.other_end(en, v)
                    if w not in seen:
                        seen.add(w)
                        stack.append(w)
            comps.append(sorted(comp, key=self._vidx.get))
        return comps

    def validate(self) -> None:
        """Check the graph; raise `GraphError` naming what is wrong.

        Checks: every edge joins known vertices with a positive finite length, no homoclinic
        edge is left, and (unless ``allow_disconnected``) the graph is connected.
        """
        for e in self.edges.values():
            if e.tail not in self.vertices or e.head not in self.vertices:
                raise GraphError(f"edge '{e.name}' refers to an unknown vertex")
            if not (math.isfinite(e.length) and e.length > 0.0):
                raise GraphError(f"edge '{e.name}' has length {e.length}; lengths must be positive")
            if e.tail == e.head:
                raise GraphError(f"edge '{e.name}' is homoclinic; it must be subdivided")
        if self.allow_disconnected:
            return
        comps = self.components()
        if len(comps) > 1:
            isolated = [c[0] for c in comps if not self._incident[c[0]]]
            parts = "; ".join("{" + ", ".join(c[:8]) + (", ..." if len(c) > 8 else "") + "}"
                              for c in comps[:6])
            hint = (f" (vertex {', '.join(repr(v) for v in isolated[:6])} has no edge)"
                    if isolated else "")
            raise GraphError(f"the graph is disconnected: {len(comps)} components {parts}{hint}; "
                             "every vertex must be reachable from every other along edges")

    def edges_at(self, vertex: str) -> list[str]:
        """Names of the edges incident to ``vertex``, in the graph's edge order."""
        try:
            return list(self._incident[vertex])
        except KeyError:
            raise GraphError(f"unknown vertex '{vertex}'") from None

    def degree(self, vertex: str) -> int:
        """Number of edges incident to ``vertex``."""
        return len(self.edges_at(vertex))

    def other_end(self, edge_name: str, vertex: str) -> str:
        """The end of ``edge_name`` that is not ``vertex``."""
        e = self.edge(edge_name)
        if vertex == e.tail:
            return e.head
        if vertex == e.head:
            return e.tail
        raise GraphError(f"vertex '{vertex}' is not an end of edge '{edge_name}' "
                         f"(its ends are '{e.tail}' and '{e.head}')")

    def edge(self, name: str) -> Edge:
        """The `Edge` called ``name``; `GraphError` listing the known edges otherwise."""
        try:
            return self.edges[name]
        except KeyError:
            pass
        if name in self.subdivided:
            raise GraphError(f"edge '{name}' was homoclinic and is subdivided into "
                             f"{', '.join(self.subdivided[name])}")
        known = ", ".join(self.edge_names[:16])
        raise GraphError(f"unknown edge '{name}' (known edges: {known}"
                         f"{', ...' if len(self.edge_names) > 16 else ''})")

    def edge_index(self, names: str | Iterable[str] | np.ndarray) -> np.ndarray | int:
        """Integer index (position in `edge_names`) of one edge name or an array of names."""
        if isinstance(names, str):
            self.edge(names)
            return self._eidx[names]
        arr = np.asarray(names)
        if arr.dtype.kind in "iu":
            return arr
        flat = [self._eidx[n] if n in self._eidx else self.edge(str(n)) for n in arr.ravel()]
        return np.asarray(flat, dtype=int).reshape(arr.shape)

    def vertex_index(self, name: str) -> int:
        """Integer index (position in `vertex_names`) of a vertex."""
        try:
            return self._vidx[name]
        except KeyError:
            raise GraphError(f"unknown vertex '{name}'") from None

    def share_vertex(self, e: str, f: str) -> bool:
        """True when edges ``e`` and ``f`` have a common end (``e f`` is a legal block)."""
        a, b = self.edge(e), self.edge(f)
        return bool({a.tail, a.head} & {b.tail, b.head})

    def common_vertices(self, e: str, f: str) -> list[str]:
        """The vertices shared by edges ``e`` and ``f`` (0, 1 or 2 of them)."""
        a, b = self.edge(e), self.edge(f)
        return [v for v in (a.tail, a.head) if v in (b.tail, b.head)]

    def expand_edges(self, names: Sequence[str]) -> list[str]:
        """Replace each subdivided homoclinic edge name by its three pieces, tail to head."""
        out: list[str] = []
        for n in names:
            out.extend(self.subdivided.get(n, (n,)))
        return out

    # ------------------------------------------------------------------ positions
    def check_position(self, edge: str, dist: float, tol: float = VERTEX_TOL) -> tuple[str, float]:
        """Validate one position; returns ``(edge, dist)`` with ``dist`` clipped into the edge."""
        e = self.edge(edge)
        d = float(dist)
        if not math.isfinite(d) or d < -tol or d > e.length + tol:
            raise GraphError(f"distance {dist!r} is off edge '{edge}': it must lie in "
                             f"[0, {e.length:g}] (distance from tail '{e.tail}')")
        return edge, min(max(d, 0.0), e.length)

    def parse_position(self, text: str) -> tuple[str, float]:
        """Parse ``"EDGE:DIST"`` (distance from the edge's tail), ``"VERTEX"`` or ``"EDGE"``.

        A vertex is returned as its first incident edge at distance 0 (tail) or length (head);
        an edge name alone means its midpoint.
        """
        text = str(text).strip()
        if ":" in text:
            try:
                ename, dist = read_edge_dist(text, example=f"{self.edge_names[0]}:0.5")
            except ValueError as exc:
                raise GraphError(f"cannot read position {text!r}: {exc}") from None
            return self.check_position(ename, dist)
        if text in self.vertices:
            if not self._incident[text]:
                raise GraphError(f"cannot start at vertex '{text}': no edge touches it (the "
                                 "graph is disconnected); give a vertex or EDGE:DIST on an edge")
            en = self._incident[text][0]
            e = self.edges[en]
            return en, (0.0 if e.tail == text else e.length)
        if text in self.edges:
            return text, 0.5 * self.edges[text].length
        raise GraphError(f"cannot read position {text!r}: write EDGE:DIST (distance from the "
                         f"edge's tail, e.g. {self.edge_names[0]}:0.5) or a vertex name")

    def vertex_at(self, edge: str, dist: float, tol: float = VERTEX_TOL) -> str | None:
        """The vertex at position ``(edge, dist)``, or None in the edge's interior."""
        e = self.edge(edge)
        if dist <= tol:
            return e.tail
        if dist >= e.length - tol:
            return e.head
        return None

    def position_xy(self, edge: str | ArrayLike, dist: ArrayLike) -> np.ndarray:
        """Planar embedding of positions.

        Parameters
        ----------
        edge : str, int or array of them
            Edge names or indices.
        dist : float or array
            Distances from the edges' tails.

        Returns
        -------
        ndarray, shape ``broadcast(edge, dist).shape + (2,)``
        """
        ei = np.asarray(self.edge_index(edge))
        d = np.asarray(dist, dtype=float)
        ei, d = np.broadcast_arrays(ei, d)
        out = np.empty(ei.shape + (2,), dtype=float)
        for k in np.unique(ei):
            sel = ei == k
            poly, cum = self._poly[k], self._polycum[k]
            s = np.clip(d[sel] / self.lengths[k], 0.0, 1.0) * cum[-1]
            out[sel, 0] = np.interp(s, cum, poly[:, 0])
            out[sel, 1] = np.interp(s, cum, poly[:, 1])
        return out

    def vertex_distances(self) -> np.ndarray:
        """All-pairs shortest along-graph distances between vertices (inf across components)."""
        if self._vdist is None:
            from scipy.sparse.csgraph import shortest_path

            n = len(self.vertex_names)
            # Parallel edges: keep the shortest. Zero entries of a dense matrix mean "no edge".
            dense = np.full((n, n), np.inf)
            np.minimum.at(dense, (self.tail_index, self.head_index), self.lengths)
            np.minimum.at(dense, (self.head_index, self.tail_index), self.lengths)
            dense[~np.isfinite(dense)] = 0.0
            self._vdist = shortest_path(dense, method="D", directed=False)
        return self._vdist

    def distance(self, p: tuple[str | ArrayLike, ArrayLike], q: tuple[str | ArrayLike, ArrayLike]) -> np.ndarray | float:
        """Shortest along-graph distance between positions ``p = (edge, dist)`` and ``q``.

        Edges and distances may be arrays (broadcast); returns a float for scalar input.
        """
        ep, dp = p
        eq, dq = q
        ep = np.asarray(self.edge_index(ep))
        eq = np.asarray(self.edge_index(eq))
        dp = np.asarray(dp, dtype=float)
        dq = np.asarray(dq, dtype=float)
        ep, dp, eq, dq = np.broadcast_arrays(ep, dp, eq, dq)
        D = self.vertex_distances()
        lp, lq = self.lengths[ep], self.lengths[eq]
        ends_p = ((self.tail_index[ep], dp), (self.head_index[ep], lp - dp))
        ends_q = ((self.tail_index[eq], dq), (self.head_index[eq], lq - dq))
        best = np.where(ep == eq, np.abs(dp - dq), np.inf)
        for up, cp in ends_p:
            for uq, cq in ends_q:
                best = np.minimum(best, cp + D[up, uq] + cq)
        return float(best) if best.ndim == 0 else best

    # ------------------------------------------------------------------ export
    def to_dict(self) -> dict:
        """Plain description (the native YAML format, with subdivisions applied)."""
        out = {"vertices": {v: [x, y] for v, (x, y) in self.vertices.items()},
               "edges": [{"name": e.name, "tail": e.tail, "head": e.head, "length": e.length}
                         for e in self.edges.values()]}
        if self.name:
            out["name"] = self.name
        return out

    def __repr__(self) -> str:
        return (f"GuidePathGraph({self.name or 'unnamed'!r}, {len(self.vertices)} vertices, "
                f"{len(self.edges)} edges)")


def ygraph() -> GuidePathGraph:
    """The Y-graph: centre v0, leaves v1, v2, v3 at 120 degrees, edges e_i = (v0, v_i), length 1."""
    verts = {"v0": (0.0, 0.0)}
    for i in (1, 2, 3):
        ang = math.pi / 2.0 + (i - 1) * 2.0 * math.pi / 3.0
        verts[f"v{i}"] = (round(math.cos(ang), 15), round(math.sin(ang), 15))
    return GuidePathGraph(verts, [(f"e{i}", "v0", f"v{i}", 1.0) for i in (1, 2, 3)], name="Y")
