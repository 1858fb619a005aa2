"""``agv graph show FILE [--json]``: what a guide-path graph file contains, or why it is refused."""

from __future__ import annotations

import json
import sys

from agv_graph_control.cli._common import fail


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "graph", help="inspect guide-path graph files",
        description="Inspect guide-path graphs (native YAML, Open-RMF nav graphs, or 'Y').")
    sub = parser.add_subparsers(dest="graph_command", metavar="ACTION")
    show = sub.add_parser(
        "show", help="list vertices, edges, lengths and degrees",
        description="Load a graph and list its vertices (coordinates, degree) and edges "
        "(tail, head, length). A refused graph exits 2 with the reason.")
    show.add_argument("file", metavar="FILE",
                      help="'Y', a YAML file (native or Open-RMF), or a bundled layout name")
    show.add_argument("--level", default=None, help="Open-RMF level to import")
    show.add_argument("--allow-disconnected", action="store_true",
                      help="accept a disconnected graph and list its components")
    show.add_argument("--json", action="store_true", help="print JSON")
    show.set_defaults(func=_show)
    parser.set_defaults(func=lambda args: (parser.print_help(), 2)[1])


def describe(graph) -> dict:
    """JSON-ready description of a loaded graph."""
    one_way = getattr(graph, "one_way", frozenset())
    return {
        "name": graph.name,
        "vertices": [{"name": v, "x": x, "y": y, "degree": graph.degree(v)}
                     for v, (x, y) in graph.vertices.items()],
        "edges": [{"name": e.name, "tail": e.tail, "head": e.head, "length": e.length,
                   "one_way": e.name in one_way}
                  for e in graph.edges.values()],
        "stations": list(getattr(graph, "stations", ()) or ()),
        "subdivided": {k: list(v) for k, v in graph.subdivided.items()},
        "components": graph.components(),
        "total_length": float(sum(e.length for e in graph.edges.values())),
        "max_degree": max(graph.degree(v) for v in graph.vertices),
    }


def _show(args) -> int:
    from agv_graph_control.graph import GraphError, load_graph

    try:
        graph = load_graph(args.file, allow_disconnected=args.allow_disconnected,
                           level=args.level)
    except GraphError as exc:
        return fail(f"refused: {exc}", args.json)
    info = describe(graph)
    if args.json:
        print(json.dumps(info, indent=2))
        return 0
    nv, ne = len(info['vertices']), len(info['edges'])
    print(f"graph {info['name'] or '(unnamed)'}: {nv} vert{'ex' if nv == 1 else 'ices'}, "
          f"{ne} edge{'' if ne == 1 else 's'}, total length {info['total_length']:g}")
    print("vertices:")
    w = max(len(v["name"]) for v in info["vertices"])
    for v in info["vertices"]:
        print(f"  {v['name']:<{w}}  ({v['x']:g}, {v['y']:g})  degree {v['degree']}")
    print("edges:")
    w = max(len(e["name"]) for e in info["edges"])
    for e in info["edges"]:
        way = "  one-way (tail to head only)" if e["one_way"] else ""
        print(f"  {e['name']:<{w}}  {e['tail']} -> {e['head']}  length {e['length']:g}{way}")
    if info["stations"]:
        print(f"stations: {', '.join(info['stations'])}")
    for orig, pieces in info["subdivided"].items():
        print(f"homoclinic edge {orig} subdivided into {', '.join(pieces)}")
    if len(info["components"]) > 1:
        print(f"{len(info['components'])} components: "
              + "; ".join("{" + ", ".join(c) + "}" for c in info["components"]))
    return 0
