"""Loading guide-path graphs: the built-in Y-graph, YAML files, and each kind of refusal."""

import math

import pytest

from agv_graph_control.graph import GraphError, GuidePathGraph, load_graph, ygraph


def _write(tmp_path, text, name="g.yaml"):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_builtin_y_graph():
    g = load_graph("Y")
    assert set(g.vertices) == {"v0", "v1", "v2", "v3"}
    assert g.vertices["v0"] == (0.0, 0.0)
    for i in (1, 2, 3):
        e = g.edges[f"e{i}"]
        assert (e.tail, e.head, e.length) == ("v0", f"v{i}", 1.0)
        assert math.isclose(math.hypot(*g.vertices[f"v{i}"]), 1.0)
    assert g.edges_at("v0") == ["e1", "e2", "e3"]
    assert g.other_end("e2", "v0") == "v2" and g.other_end("e2", "v2") == "v0"
    assert g.degree("v0") == 3 and g.degree("v3") == 1


def test_y_yaml_equals_builtin():
    a, b = ygraph(), load_graph("config/graphs/y.yaml")
    assert a.edges == b.edges
    for v in a.vertices:
        assert a.vertices[v] == pytest.approx(b.vertices[v], abs=1e-12)


def test_demo_layout_has_loops_dead_ends_and_high_degree():
    g = load_graph("demo")
    degrees = {v: g.degree(v) for v in g.vertices}
    assert max(degrees.values()) >= 4
    assert sum(1 for d in degrees.values() if d == 1) >= 2
    # cycle rank = E - V + components > 0 means the layout has loops
    assert len(g.edges) - len(g.vertices) + 1 >= 2


def test_native_yaml_formats_and_default_length(tmp_path):
    p = _write(tmp_path, """
name: t
vertices: {A: [0, 0], B: [3, 4], C: [3, 0]}
edges:
  ab: [A, B]
  bc: [B, C, 7.5]
  ca: {tail: C, head: A, points: [[1.5, -2.0]]}
""")
    g = load_graph(str(p))
    assert g.name == "t"
    assert g.edges["ab"].length == pytest.approx(5.0)
    assert g.edges["bc"].length == 7.5
    assert g.edges["ca"].length == pytest.approx(2 * 2.5)
    assert g.to_dict()["edges"][1] == {"name": "bc", "tail": "B", "head": "C", "length": 7.5}


def test_homoclinic_edge_is_subdivided():
    g = GuidePathGraph({"A": (0, 0), "B": (2, 0)},
                       [("ab", "A", "B"), {"name": "L", "tail": "B", "head": "B", "length": 3.0}])
    assert "L" not in g.edges
    assert g.subdivided["L"] == ("L.1", "L.2", "L.3")
    chain = [(g.edges[n].tail, g.edges[n].head) for n in g.subdivided["L"]]
    assert chain == [("B", "L.a"), ("L.a", "L.b"), ("L.b", "B")]
    assert all(g.edges[n].length == pytest.approx(1.0) for n in g.subdivided["L"])
    assert g.expand_edges(["ab", "L"]) == ["ab", "L.1", "L.2", "L.3"]
    # the loop is drawn as a closed curve through B
    assert g.position_xy("L.1", 0.0) == pytest.approx([2, 0])
    assert g.position_xy("L.3", 1.0) == pytest.approx([2, 0])
    with pytest.raises(GraphError, match="subdivided into L.1, L.2, L.3"):
        g.edge("L")


@pytest.mark.parametrize("text, message", [
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, X]}\n",
     r"edge 'ab' refers to unknown vertex 'X' \(known vertices: A, B\)"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, -1.0]}\n",
     r"edge 'ab' has length -1.0; a length must be a positive"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, 0]}\n",
     r"edge 'ab' has length 0.0"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, .nan]}\n",
     r"edge 'ab' has length nan"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, long]}\n",
     r"edge 'ab' has length 'long'"),
    ("vertices: {A: [0, 0], B: [0, 0]}\nedges: {ab: [A, B]}\n",
     r"edge 'ab' has length 0 \(its ends 'A' and 'B' are at the same point\)"),
    ("vertices: {A: [0, 0], B: [1, 0], C: [2, 0], D: [3, 0]}\nedges: {ab: [A, B], cd: [C, D]}\n",
     r"the graph is disconnected: 2 components \{A, B\}; \{C, D\}"),
    ("vertices: {A: [0, 0], B: [1, 0], C: [2, 2]}\nedges: {ab: [A, B]}\n",
     r"disconnected.*vertex 'C' has no edge"),
    ("vertices: {A: [0, 0], B: [1]}\nedges: {ab: [A, B]}\n",
     r"coordinates of vertex 'B' must be a pair of numbers"),
    ("vertices: {A: [0, 0], B: [true, 0]}\nedges: {ab: [A, B]}\n",
     r"coordinates of vertex 'B' must be a pair of numbers"),
    ("vertices: {A: [0, 0], B: [1, '3']}\nedges: {ab: [A, B]}\n",
     r"coordinates of vertex 'B' must be a pair of numbers"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, true]}\n",
     r"edge 'ab' has length True; a length must be a positive number"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, '7']}\n",
     r"edge 'ab' has length '7'; a length must be a positive number"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B], ab: [B, A]}\n",
     r"name 'ab' appears twice"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: [{name: ab, tail: A, head: B}, {name: ab, tail: B, head: A}]\n",
     r"edge name 'ab' is used twice"),
    # A vertex and an edge of one name: a position given by name ('--start A') would be ambiguous.
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {A: [A, B]}\n",
     r"edge name 'A' is also a vertex name: a position written 'A' \(e.g. --start A\) would mean either"),
    ("vertices: {A: [0, 0], B: [1, 0], L.a: [5, 5]}\nedges: {ab: [A, B], L: [A, A, 2.0], x: [A, L.a]}\n",
     r"cannot subdivide homoclinic edge 'L': name 'L.a' is taken by a vertex; rename it"),
    ("vertices: {A: [0, 0], B: [1, 0], L.1: [5, 5]}\nedges: {ab: [A, B], x: [A, L.1], L: [A, A, 2.0]}\n",
     r"cannot subdivide homoclinic edge 'L': name 'L.1' is taken by a vertex; rename it"),
    ("vertices: {A: [0, 0], B: [1, 0], C: [2, 0]}\nedges: {ab: [A, B], bc: [B, C]}\n"
     "stations: [A, C, A]\n", r"'stations' lists the vertex 'A' more than once; list each once"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B]}\nstations: []\n",
     r"'stations' is an empty list; list the station vertices, or leave the key out"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B]}\none_way: [ba]\n",
     r"'one_way' names unknown edge 'ba'; every entry must be the name of an edge of the graph"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {}\n", r"needs at least one edge"),
    ("vertices: {A: [0, 0], B: [1, 0]}\n", r"has no 'edges'"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B]}\nlanes: []\n",
     r"unknown top-level keys \['lanes'\]"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: {tail: A, head: B, speed: 2}}\n",
     r"edge 'ab' has unknown keys \['speed'\]"),
    ("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: A}\n", r"edge 'ab': write \[TAIL, HEAD\]"),
    ("[1, 2, 3]\n", r"must be a mapping"),
    ("vertices: {A: [0, 0]\n", r"is not valid YAML"),
])
def test_bad_graph_refused_with_message(tmp_path, text, message):
    p = _write(tmp_path, text)
    with pytest.raises(GraphError, match=message) as info:
        load_graph(str(p))
    assert str(p) in str(info.value)
    assert isinstance(info.value, ValueError)


def test_missing_file_refused():
    with pytest.raises(GraphError, match="graph file 'no/such.yaml' not found; give 'Y'"):
        load_graph("no/such.yaml")


def test_disconnected_allowed_on_request(tmp_path):
    p = _write(tmp_path, "vertices: {A: [0, 0], B: [1, 0], C: [2, 0], D: [3, 0]}\n"
                         "edges: {ab: [A, B], cd: [C, D]}\n")
    g = load_graph(str(p), allow_disconnected=True)
    assert g.components() == [["A", "B"], ["C", "D"]]
    assert math.isinf(g.distance(("ab", 0.5), ("cd", 0.5)))


def test_positions_parse_and_refuse():
    g = ygraph()
    assert g.parse_position("e2:0.4") == ("e2", 0.4)
    assert g.parse_position("v0") == ("e1", 0.0)
    assert g.parse_position("v3") == ("e3", 1.0)
    with pytest.raises(GraphError, match=r"distance 1.5 is off edge 'e2': it must lie in \[0, 1\]"):
        g.parse_position("e2:1.5")
    with pytest.raises(GraphError, match=r"unknown edge 'e9' \(known edges: e1, e2, e3\)"):
        g.parse_position("e9:0.1")
    with pytest.raises(GraphError, match=r"the distance 'x' is not a number"):
        g.parse_position("e1:x")
    with pytest.raises(GraphError, match=r"write EDGE:DIST"):
        g.parse_position("nowhere")
    with pytest.raises(GraphError, match=r"vertex 'v2' is not an end of edge 'e1'"):
        g.other_end("e1", "v2")


def test_a_level_on_a_native_graph_is_refused():
    with pytest.raises(GraphError, match=r"warehouse.yaml: a level \('L1'\) was chosen, but "
                                         r"the graph is a native graph, which has no levels"):
        load_graph("warehouse", level="L1")
    with pytest.raises(GraphError, match=r"'Y' is the built-in Y-graph, which has no levels"):
        load_graph("Y", level="L1")


def test_names_are_read_as_written_and_a_name_that_is_no_name_is_refused(tmp_path):
    """YAML 1.1 read vertices `yes`, `no`, `on` as booleans (stations 'True', 'False'), and `1`
    and `yes` as one name ('True' appears twice)."""
    p = tmp_path / "g.yaml"
    p.write_text("vertices: {hub: [0, 0], 1: [5, 0], yes: [0, 5], no: [-5, 0], on: [0, -5]}\n"
                 "edges: {e1: [hub, 1], e2: [hub, yes], e3: [hub, no], e4: [hub, on]}\n")
    g = load_graph(str(p))
    assert sorted(g.vertices) == sorted(["hub", "1", "yes", "no", "on"])
    assert g.edges["e2"].head == "yes" and g.edges["e4"].head == "on"
    p.write_text("vertices:\n  hub: [0, 0]\n  1: [5, 0]\n  1.0: [3, 3]\nedges: {e1: [hub, 1]}\n")
    with pytest.raises(GraphError, match=r"names '1' \(line 3\) and '1.0' \(line 4\) are one key in YAML.*quote"):
        load_graph(str(p))
    p.write_text("vertices: {hub: [0, 0], true: [5, 0]}\nedges: {e1: [hub, 'true']}\n")
    with pytest.raises(GraphError, match=r"name 'true' \(line 1\) reads as a boolean in YAML; quote it"):
        load_graph(str(p))
    p.write_text("vertices:\n  hub: [0, 0]\n  ~: [5, 0]\nedges: {e1: [hub, x]}\n")
    with pytest.raises(GraphError, match=r"name '~' \(line 3\) reads as null in YAML; quote it"):
        load_graph(str(p))


def test_an_orders_file_names_stations_as_written(tmp_path):
    from agv_graph_control.fleet import FleetLayout
    from agv_graph_control.fleet.orders import OrderError, parse_orders

    g = tmp_path / "g.yaml"
    g.write_text("vertices: {hub: [0, 0], yes: [5, 0], no: [0, 5], d: [-5, 0]}\n"
                 "edges: {e1: [hub, yes], e2: [hub, no], e3: [hub, d]}\n")
    layout = FleetLayout(load_graph(str(g)))
    o = tmp_path / "o.yaml"
    o.write_text("orders: [[yes, no], [no, d]]\n")
    spec = parse_orders(str(o), layout, 1)
    assert [[layout.station_names[k] for k in pair] for pair in spec.pairs] == [["yes", "no"], ["no", "d"]]
    o.write_text("orders: [[yes, no]]\norders: [[no, d]]\n")
    with pytest.raises(OrderError, match="appears twice"):
        parse_orders(str(o), layout, 1)


def test_a_number_yaml_reads_as_text_is_refused_saying_how_to_write_it(tmp_path):
    from agv_graph_control.graph import GraphError, load_graph

    f = tmp_path / "sci.yaml"
    f.write_text("vertices: {a: [0, 0], b: [1e3, 0]}\nedges: {ab: [a, b, 1.0e12]}\n")
    with pytest.raises(GraphError, match=r"'1e3' is text: quoted, or a number YAML 1.1 does not read.*write 1000.0 or 1.0e\+3"):
        load_graph(f)
    f.write_text("vertices: {a: [0, 0], b: [1000, 0]}\nedges: {ab: [a, b, 1.0e12]}\n")
    with pytest.raises(GraphError, match=r"length '1.0e12'.*write 1000000000000.0 or 1.0e\+12"):
        load_graph(f)
    f.write_text("vertices: {a: [0, 0], b: [1000, 0]}\nedges: {ab: [a, b, 1.0e+12]}\n")
    assert load_graph(f).edges["ab"].length == 1e12


def test_a_quoted_number_is_refused_saying_to_drop_the_quotes(tmp_path):
    from agv_graph_control.graph import GraphError, load_graph

    f = tmp_path / "quoted.yaml"
    f.write_text("vertices: {a: [0, 0], b: [1, 0]}\nedges: {ab: [a, b, \"1000\"]}\n")
    with pytest.raises(GraphError, match=r"'1000' is text: it is quoted; write it without the quotes"):
        load_graph(f)
