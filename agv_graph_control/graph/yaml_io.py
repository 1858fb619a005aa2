"""Loading guide-path graphs: the built-in Y-graph, the native YAML format, Open-RMF nav graphs.

Native format (documented in ``docs/single.md``)::

    name: demo                 # optional
    vertices:                  # NAME: [x, y]
      A: [0.0, 0.0]
      B: [2.0, 0.0]
    edges:                     # NAME: [TAIL, HEAD] | [TAIL, HEAD, LENGTH] | {tail, head, length, points}
      ab: [A, B]
      loop: {tail: B, head: B, length: 3.0}
    stations: [A]              # optional: declared stations (default: the leaves)
    one_way: [ab]              # optional: edges travelled only from tail to head

Lengths default to the planar length of the edge's polyline (tail, ``points``..., head).
"""

from __future__ import annotations

import os
import re
import sys
from pathlib import Path
from typing import Mapping

import yaml

from .guide_path import GraphError, GuidePathGraph, ygraph
from .open_rmf import from_open_rmf, is_open_rmf


class NameLoader(yaml.SafeLoader):
    """SafeLoader for files of names (graphs, orders): a repeated key is refused (PyYAML keeps
    the last silently), ``yes``, ``no``, ``on`` and ``off`` are text (YAML 1.1 made them booleans:
    a vertex ``yes`` became ``True``), and a key that is still no name (``true``, ``null``) is
    refused with the line and the fix."""


_BOOL_1_2 = re.compile(r"^(?:true|True|TRUE|false|False|FALSE)$")
NameLoader.yaml_implicit_resolvers = {
    first: [(tag, _BOOL_1_2 if tag == "tag:yaml.org,2002:bool" else rx) for tag, rx in resolvers]
    for first, resolvers in yaml.SafeLoader.yaml_implicit_resolvers.items()}


def _construct_mapping(loader, node, deep=False):
    seen = {}
    for key_node, _ in node.value:
        key = loader.construct_object(key_node, deep=deep)
        line = key_node.start_mark.line + 1
        text = getattr(key_node, "value", key)
        if key is None or isinstance(key, bool):
            raise GraphError(f"name {text or 'null'!r} (line {line}) reads as "
                             f"{'a boolean' if isinstance(key, bool) else 'null'} in YAML; quote it "
                             f"(\"{text}\") to use it as a name")
        if key in seen:
            first, at = seen[key]
            if first == text:
                raise GraphError(f"name '{key}' appears twice in one mapping (line {line}); names must be unique")
            raise GraphError(f"names '{first}' (line {at}) and '{text}' (line {line}) are one key in YAML "
                             f"(the number {key!r}); quote them (\"{first}\", \"{text}\") to keep both")
        try:
            seen[key] = (text, line)
        except TypeError:   # a key that is no scalar (a list, a mapping): construct_mapping says so
            break
    return yaml.SafeLoader.construct_mapping(loader, node, deep=deep)


NameLoader.add_constructor(yaml.resolver.BaseResolver.DEFAULT_MAPPING_TAG, _construct_mapping)


def _edge_items(edges) -> list:
    if isinstance(edges, Mapping):
        items = []
        for name, spec in edges.items():
            if isinstance(spec, Mapping):
                if "name" in spec and str(spec["name"]) != str(name):
                    raise GraphError(f"edge '{name}' also carries name '{spec['name']}'; drop one")
                items.append({"name": name, **spec})
            elif isinstance(spec, (list, tuple)) and len(spec) in (2, 3):
                items.append((name, *spec))
            else:
                raise GraphError(f"edge '{name}': write [TAIL, HEAD], [TAIL, HEAD, LENGTH] or "
                                 f"{{tail: ..., head: ..., length: ...}}, got {spec!r}")
        return items
    if isinstance(edges, list):
        return edges
    raise GraphError("'edges' must be a mapping NAME: [TAIL, HEAD(, LENGTH)] or a list of "
                     "{name, tail, head(, length)}")


def graph_from_dict(data: Mapping, allow_disconnected: bool = False, level: str | None = None,
                    source: str = "") -> GuidePathGraph:
    """Build a graph from parsed YAML (native or Open-RMF)."""
    where = f" in {source}" if source else ""
    if not isinstance(data, Mapping):
        raise GraphError(f"a graph file must be a mapping with 'vertices' and 'edges' (or an "
                         f"Open-RMF 'levels' nav graph){where}, got {type(data).__name__}")
    if is_open_rmf(data):
        return from_open_rmf(data, level=level, allow_disconnected=allow_disconnected)
    _refuse_level(level, f"the graph{where} is a native graph")
    unknown = set(data) - {"name", "vertices", "edges", "description", "stations", "one_way"}
    if unknown:
        names = sorted(map(str, unknown))
        shown = str([k[:40] for k in names[:5]]) + (f" and {len(names) - 5} more" if len(names) > 5 else "")
        raise GraphError(f"unknown top-level keys {shown}{where}; a native graph has "
                         "name, description, vertices, edges, stations, one_way (an Open-RMF nav "
                         "graph has levels)")
    for key in ("vertices", "edges"):
        if key not in data:
            raise GraphError(f"the graph{where} has no '{key}'; a native graph needs "
                             "'vertices' (NAME: [x, y]) and 'edges' (NAME: [TAIL, HEAD])")
    graph = GuidePathGraph(data["vertices"], _edge_items(data["edges"]),
                           name=data.get("name", ""), allow_disconnected=allow_disconnected)
    if data.get("stations", None) == []:
        # Silently reading an empty list as "the leaves" would surprise; refuse and say both ways.
        raise GraphError(f"'stations'{where} is an empty list; list the station vertices, or "
                         "leave the key out to use the graph's leaves (vertices of degree 1)")
    graph.stations = _name_list(data.get("stations"), "stations", "vertex", graph.vertices, where)
    # A homoclinic edge is three pieces NAME.1-3 (`GuidePathGraph`): one_way may name it whole.
    names = {**{e: (e,) for e in graph.edges}, **graph.subdivided}
    one_way = _name_list(data.get("one_way"), "one_way", "edge", names, where)
    graph.one_way = frozenset(piece for e in one_way for piece in names[e])
    return graph


def _refuse_level(level: str | None, what: str) -> None:
    """Only an Open-RMF nav graph has levels; a chosen one is refused for any other graph."""
    if level is not None:
        raise GraphError(f"a level ('{level}') was chosen, but {what}, which has no levels (an "
                         "Open-RMF nav graph has): leave --level out")


def _name_list(value, key: str, kind: str, known, where: str) -> tuple[str, ...]:
    """A list of known vertex or edge names (the ``stations`` and ``one_way`` keys)."""
    if value is None:
        return ()
    if not isinstance(value, list) or not all(isinstance(v, (str, int)) for v in value):
        raise GraphError(f"'{key}'{where} must be a list of {kind} names, got {value!r}"[:200])
    names = tuple(str(v) for v in value)
    for n in names:
        if n not in known:
            article = "an" if kind[0] in "aeiou" else "a"
            raise GraphError(f"'{key}'{where} names unknown {kind} '{n}'; every entry must be "
                             f"the name of {article} {kind} of the graph")
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise GraphError(f"'{key}'{where} lists the {kind} '{twice[0]}' more than once; list "
                         "each once")
    return names


def bundled_graph_dirs() -> list[Path]:
    """Folders searched for a graph given by bare name (``demo`` -> ``demo.yaml``)."""
    here = Path(__file__).resolve().parents[2] / "config" / "graphs"
    share = Path(sys.prefix) / "share" / "agv_graph_control" / "config" / "graphs"
    return [d for d in (here, share) if d.is_dir()]


def read_graph_file(path: str | os.PathLike, allow_disconnected: bool = False,
                    level: str | None = None) -> GuidePathGraph:
    """Load a graph from a YAML file (native or Open-RMF, detected from its keys)."""
    p = Path(path)
    try:
        text = p.read_text(encoding="utf-8")
    except FileNotFoundError:
        names = sorted({f.stem for d in bundled_graph_dirs() for f in d.glob("*.yaml")})
        raise GraphError(f"graph file '{path}' not found; give 'Y' for the built-in Y-graph, a "
                         "YAML path, or the name of a bundled layout"
                         + (f" ({', '.join(names)})" if names else "")) from None
    except UnicodeDecodeError as exc:
        raise GraphError(f"graph file '{path}' is not UTF-8 text (byte {exc.start}: {exc.reason}); give "
                         "a YAML graph file (native or Open-RMF) or 'Y'") from None
    except IsADirectoryError:
        raise GraphError(f"graph file '{path}' is a folder; give a YAML graph file or 'Y'") from None
    except OSError as exc:
        raise GraphError(f"cannot read graph file '{path}': {exc.strerror}") from None
    try:
        data = yaml.load(text, Loader=NameLoader)
    except GraphError as exc:
        raise GraphError(f"{path}: {exc}") from None
    except yaml.YAMLError as exc:
        raise GraphError(f"{path} is not valid YAML: {exc}") from None
    except RecursionError:
        raise GraphError(f"{path}: nested too deeply to read; a graph file is a mapping with "
                         "'vertices' and 'edges' (see docs/single.md)") from None
    try:
        graph = graph_from_dict(data, allow_disconnected=allow_disconnected, level=level)
    except GraphError as exc:
        raise GraphError(f"{path}: {exc}") from None
    if not graph.name:
        graph.name = p.stem
    return graph


def load_graph(spec: str | os.PathLike | Mapping | GuidePathGraph, allow_disconnected: bool = False, level: str | None = None) -> GuidePathGraph:
    """Load a guide-path graph.

    Parameters
    ----------
    spec : str, path, mapping or GuidePathGraph
        ``"Y"`` for the built-in Y-graph; a YAML path (native format or an Open-RMF nav graph,
        detected from its ``levels`` key); the bare name of a layout in ``config/graphs``;
        an already parsed mapping; or a graph (returned as is).
    allow_disconnected : bool
        Accept a disconnected graph instead of refusing it.
    level : str, optional
        Open-RMF level to import when the file has several.

    Raises
    ------
    GraphError
        With a message naming the offending item.
    """
    if isinstance(spec, GuidePathGraph):
        return spec
    if isinstance(spec, Mapping):
        return graph_from_dict(spec, allow_disconnected=allow_disconnected, level=level)
    text = os.fspath(spec)
    if text.strip().upper() == "Y":
        _refuse_level(level, "'Y' is the built-in Y-graph")
        return ygraph()
    p = Path(text)
    if not p.exists() and p.suffix == "" and os.sep not in text:
        for d in bundled_graph_dirs():
            cand = d / f"{text}.yaml"
            if cand.is_file():
                p = cand
                break
    return read_graph_file(p, allow_disconnected=allow_disconnected, level=level)
