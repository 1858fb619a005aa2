"""Import of Open-RMF nav graphs (the bundled example and hand-written refusals)."""

import pytest

from agv_graph_control.graph import GraphError, load_graph


def test_example_loads_with_vertices_lanes_lengths():
    g = load_graph("config/graphs/open_rmf_example.yaml")
    assert g.name == "small_office"
    assert g.vertices == {"lobby": (0.0, 0.0), "junction": (4.0, 0.0), "L1_v2": (8.0, 0.0),
                          "pantry": (4.0, 3.0), "office": (8.0, 3.0), "charger": (4.0, -2.5)}
    # 12 directed lanes, pairwise reverse: 6 undirected edges
    got = {(e.tail, e.head): e.length for e in g.edges.values()}
    assert got == pytest.approx({("lobby", "junction"): 4.0, ("junction", "L1_v2"): 4.0,
                                 ("junction", "pantry"): 3.0, ("pantry", "office"): 4.0,
                                 ("office", "L1_v2"): 3.0, ("junction", "charger"): 2.5})
    assert set(g.edges) == {"lobby-junction", "junction-L1_v2", "junction-pantry",
                            "pantry-office", "office-L1_v2", "junction-charger"}
    assert g.degree("junction") == 4
    assert g.vertex_info["charger"]["is_charger"] is True
    assert g.vertex_info["pantry"] == {"index": 3, "is_holding_point": True}
    # loop junction - L1_v2 - office - pantry - junction has length 14: opposite points at 7
    assert g.distance(("junction-L1_v2", 2.0), ("pantry-office", 2.0)) == pytest.approx(7.0)


def _rmf(tmp_path, body):
    p = tmp_path / "nav.yaml"
    p.write_text(body)
    return str(p)


HEAD = "building_name: b\nlevels:\n  L1:\n    vertices:\n      - [0, 0, {name: a}]\n      - [3, 4, {name: ''}]\n"


def test_one_directional_lane_and_unnamed_vertex(tmp_path):
    g = load_graph(_rmf(tmp_path, HEAD + "    lanes:\n      - [1, 0, {}]\n"))
    assert list(g.edges) == ["L1_v1-a"]
    assert g.edges["L1_v1-a"].length == pytest.approx(5.0)


@pytest.mark.parametrize("lanes, message", [
    ("      - [0, 2, {}]\n", r"lane 0 of level 'L1' refers to unknown vertex 2 \(the level has vertices 0..1\)"),
    ("      - [0, 1, {}]\n      - [1, 1, {}]\n", r"lane 1 of level 'L1' starts and ends at vertex 1"),
    ("      - [0, x, {}]\n", r"lane 0 of level 'L1' has non-integer vertex indices"),
    ("      - [0.9, 1, {}]\n", r"lane 0 of level 'L1' has non-integer vertex indices \[0.9, 1\]"),
    ("      - [true, 1, {}]\n", r"lane 0 of level 'L1' has non-integer vertex indices"),
    ("      - ['0', 1, {}]\n", r"lane 0 of level 'L1' has non-integer vertex indices"),
    ("      []\n", r"level 'L1' of the Open-RMF nav graph has no lanes"),
])
def test_bad_lanes_refused(tmp_path, lanes, message):
    with pytest.raises(GraphError, match=message):
        load_graph(_rmf(tmp_path, HEAD + "    lanes:\n" + lanes))


def test_coincident_vertices_refused(tmp_path):
    body = ("levels:\n  L1:\n    vertices:\n      - [1, 1, {name: p}]\n      - [1, 1, {name: q}]\n"
            "    lanes:\n      - [0, 1, {}]\n")
    with pytest.raises(GraphError, match=r"lane 0 of level 'L1' has length 0: vertices 0 \('p'\) and 1 \('q'\)"):
        load_graph(_rmf(tmp_path, body))


def test_disconnected_lanes_refused(tmp_path):
    body = ("levels:\n  L1:\n    vertices:\n" + "".join(f"      - [{k}, 0, {{name: n{k}}}]\n" for k in range(4))
            + "    lanes:\n      - [0, 1, {}]\n      - [2, 3, {}]\n")
    with pytest.raises(GraphError, match=r"disconnected: 2 components \{n0, n1\}; \{n2, n3\}"):
        load_graph(_rmf(tmp_path, body))


def test_several_levels_need_a_choice(tmp_path):
    lvl = "    vertices:\n      - [0, 0, {name: a}]\n      - [1, 0, {name: b}]\n    lanes:\n      - [0, 1, {}]\n"
    path = _rmf(tmp_path, "levels:\n  L1:\n" + lvl + "  L2:\n" + lvl)
    with pytest.raises(GraphError, match=r"has levels L1, L2; choose one with --level"):
        load_graph(path)
    assert load_graph(path, level="L2").source_level == "L2"
    with pytest.raises(GraphError, match=r"has no level 'L3' \(levels: L1, L2\)"):
        load_graph(path, level="L3")


def test_duplicated_waypoint_name_refused(tmp_path):
    # Open-RMF's own parser refuses it; renaming one silently would send orders for 'dock' to
    # whichever came first.
    body = ("levels:\n  L1:\n    vertices:\n      - [0, 0, {name: dock}]\n      - [3, 0, {name: b}]\n"
            "      - [6, 0, {name: dock}]\n    lanes:\n      - [0, 1, {}]\n      - [1, 2, {}]\n")
    with pytest.raises(GraphError, match=r"vertices 0 and 2 of level 'L1' are both named 'dock'; "
                                         r"waypoint names must be unique"):
        load_graph(_rmf(tmp_path, body))


def test_unnamed_vertices_get_distinct_names(tmp_path):
    body = ("levels:\n  L1:\n    vertices:\n      - [0, 0, {name: L1_v2}]\n      - [3, 0]\n"
            "      - [6, 0, {name: ''}]\n    lanes:\n      - [0, 1, {}]\n      - [1, 2, {}]\n")
    g = load_graph(_rmf(tmp_path, body))
    assert set(g.vertices) == {"L1_v2", "L1_v1", "L1_v2#2"}


def test_generated_lane_names_are_unique(tmp_path):
    # 'a' to 'b-c' and 'a-b' to 'c' both spell 'a-b-c'; Open-RMF lanes have no names to fix.
    body = ("levels:\n  L1:\n    vertices:\n      - [0, 0, {name: a}]\n      - [5, 0, {name: b-c}]\n"
            "      - [10, 0, {name: a-b}]\n      - [15, 0, {name: c}]\n"
            "    lanes:\n      - [0, 1, {}]\n      - [1, 2, {}]\n      - [2, 3, {}]\n")
    g = load_graph(_rmf(tmp_path, body))
    assert set(g.edges) == {"a-b-c", "b-c-a-b", "a-b-c#2"}
    assert (g.edges["a-b-c#2"].tail, g.edges["a-b-c#2"].head) == ("a-b", "c")
