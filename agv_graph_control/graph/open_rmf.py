"""Import of an Open-RMF navigation graph as a guide-path graph.

The nav-graph YAML that Open-RMF fleet adapters read::

    building_name: office
    levels:
      L1:
        vertices:                      # [x, y, {name: ..., is_charger: ..., ...}]
          - [0.0, 0.0, {name: dock}]
          - [4.0, 0.0, {name: ''}]
        lanes:                         # [i, j, {...}]: a directed lane from vertex i to j
          - [0, 1, {speed_limit: 0.0}]
          - [1, 0, {speed_limit: 0.0}]

Lanes are directed; a guide-path edge is undirected, so the lanes between one pair of vertices
(either direction) become one edge, its tail the first lane's start. The edge length is the
planar distance. Vertex names: the ``name`` attribute, or ``LEVEL_vINDEX`` when it is empty
(a repeated name is refused: waypoint names must be unique). Edge names: ``TAIL-HEAD``. The other vertex
attributes are kept in ``graph.vertex_info``. A pair of vertices joined by a lane in one
direction only is a one-way edge (``graph.one_way``, travelled from tail to head).
"""

from __future__ import annotations

import math
from typing import Mapping

from .guide_path import GraphError, GuidePathGraph, real_number


def is_open_rmf(data: object) -> bool:
    """True when ``data`` looks like an Open-RMF nav graph (a ``levels`` mapping, no ``edges``)."""
    return (isinstance(data, Mapping) and "levels" in data and "edges" not in data
            and isinstance(data["levels"], Mapping))


def from_open_rmf(data: Mapping, level: str | None = None,
                  allow_disconnected: bool = False) -> GuidePathGraph:
    """Build a `GuidePathGraph` from a parsed Open-RMF nav graph.

    Parameters
    ----------
    data : mapping
        The parsed YAML.
    level : str, optional
        The level to import; required when the file has more than one.
    allow_disconnected : bool
        Accept a disconnected lane graph.
    """
    levels = data["levels"]
    if not levels:
        raise GraphError("the Open-RMF nav graph has no levels")
    names = [str(k) for k in levels]
    if level is None:
        if len(names) > 1:
            raise GraphError(f"the Open-RMF nav graph has levels {', '.join(names)}; choose one "
                             "with --level (lanes do not join levels)")
        level = names[0]
    if level not in levels:
        raise GraphError(f"the Open-RMF nav graph has no level '{level}' "
                         f"(levels: {', '.join(names)})")
    lev = levels[level]
    if not isinstance(lev, Mapping) or "vertices" not in lev or "lanes" not in lev:
        raise GraphError(f"level '{level}' of the Open-RMF nav graph needs 'vertices' and 'lanes'")
    verts = lev["vertices"] or []
    lanes = lev["lanes"] or []
    vnames: list[str] = []
    coords: dict[str, tuple[float, float]] = {}
    info: dict[str, dict] = {}
    for k, v in enumerate(verts):
        if not isinstance(v, (list, tuple)) or len(v) < 2:
            raise GraphError(f"vertex {k} of level '{level}' must be [x, y, {{name: ...}}], "
                             f"got {v!r}")
        attrs = v[2] if len(v) > 2 else {}
        if isinstance(attrs, str):
            attrs = {"name": attrs}
        if not isinstance(attrs, Mapping):
            attrs = {}
        given = str(attrs.get("name") or "").strip()
        name = given or f"{level}_v{k}"
        if name in coords:
            if given:
                first = info[name]["index"]
                raise GraphError(f"vertices {first} and {k} of level '{level}' are both named "
                                 f"'{given}'; waypoint names must be unique (Open-RMF refuses a "
                                 f"duplicated waypoint name too): rename one, or leave it unnamed")
            name = f"{name}#{k}"
        try:
            xy = (real_number(v[0]), real_number(v[1]))
        except (TypeError, ValueError):
            raise GraphError(f"vertex {k} ('{name}') of level '{level}' has non-numeric "
                             f"coordinates {v[:2]!r}") from None
        vnames.append(name)
        coords[name] = xy
        info[name] = {"index": k, **{str(a): b for a, b in attrs.items() if a != "name"}}
    edges: dict[frozenset, tuple[str, str, str]] = {}
    directions: dict[frozenset, set] = {}
    names_used: set[str] = set()
    for k, lane in enumerate(lanes):
        if not isinstance(lane, (list, tuple)) or len(lane) < 2:
            raise GraphError(f"lane {k} of level '{level}' must be [i, j, {{...}}], got {lane!r}")
        try:
            # A float, "2" or true is a typo that int() would quietly turn into another lane.
            if not all(isinstance(x, int) and not isinstance(x, bool) for x in lane[:2]):
                raise TypeError(lane[:2])
            i, j = int(lane[0]), int(lane[1])
        except (TypeError, ValueError):
            raise GraphError(f"lane {k} of level '{level}' has non-integer vertex indices "
                             f"{lane[:2]!r}") from None
        for end in (i, j):
            if not 0 <= end < len(vnames):
                raise GraphError(f"lane {k} of level '{level}' refers to unknown vertex {end} "
                                 f"(the level has vertices 0..{len(vnames) - 1})")
        if i == j:
            raise GraphError(f"lane {k} of level '{level}' starts and ends at vertex {i} "
                             f"('{vnames[i]}'); a lane must join two vertices")
        a, b = vnames[i], vnames[j]
        length = math.dist(coords[a], coords[b])
        if length <= 0.0:
            raise GraphError(f"lane {k} of level '{level}' has length 0: vertices {i} ('{a}') and "
                             f"{j} ('{b}') are at the same point")
        key = frozenset((i, j))
        directions.setdefault(key, set()).add((i, j))
        if key not in edges:
            ename = f"{a}-{b}"
            if ename in names_used:
                # Waypoint names with '-' can spell one name twice ('a'-'b-c', 'a-b'-'c').
                ename = f"{ename}#{k}"
            names_used.add(ename)
            edges[key] = (ename, a, b)
    if not edges:
        raise GraphError(f"level '{level}' of the Open-RMF nav graph has no lanes")
    used = {v for _, a, b in edges.values() for v in (a, b)}
    # Waypoints that no lane touches (labels, spare points) are not part of the lane graph.
    kept = {n: coords[n] for n in vnames if n in used}
    graph = GuidePathGraph(kept, [(n, a, b) for n, a, b in edges.values()],
                           name=str(data.get("building_name") or level),
                           allow_disconnected=allow_disconnected)
    graph.vertex_info = {n: info[n] for n in kept}
    graph.stations = ()
    graph.one_way = frozenset(edges[k][0] for k, d in directions.items() if len(d) == 1)
    graph.source_level = level
    return graph
