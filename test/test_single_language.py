"""Excursions and blocks: parsing, the refusals of bad blocks, "realizes"."""

import pytest

from agv_graph_control.graph import GuidePathGraph, load_graph, ygraph
from agv_graph_control.single import (BlockError, block_tail_start, is_excursion, parse_block,
                                      realizes)


def path_graph():
    # E15: path 0-1-2-3 with edges a, b, c
    return GuidePathGraph({"0": (0, 0), "1": (1, 0), "2": (2, 0), "3": (3, 0)},
                          [("a", "0", "1"), ("b", "1", "2"), ("c", "2", "3")])


def test_open_block_refused_naming_the_two_edges_and_a_closed_walk():
    with pytest.raises(BlockError) as info:
        parse_block(path_graph(), "a,b,c")
    msg = str(info.value)
    assert "its last edge 'c' and its first edge 'a' do not meet" in msg
    assert "'c' joins 2-3" in msg and "'a' joins 0-1" in msg
    assert "close it, e.g. a,b,c,b" in msg
    assert parse_block(path_graph(), "a,b,c,b") == (("a", "b", "c", "b"), (None,) * 4)


def test_consecutive_edges_that_do_not_meet_are_named():
    with pytest.raises(BlockError, match=r"edges 'a' and 'c' do not meet \('a' joins 0-1, 'c' joins 2-3\)"):
        parse_block(path_graph(), ["a", "c", "b"])


@pytest.mark.parametrize("spec, message", [
    ("", r"the block is empty"),
    (" , ", r"the block is empty"),
    ("e1,e9", r"block letter 'e9': unknown edge 'e9' \(known edges: e1, e2, e3\)"),
    ("e1,e1,e2", r"edge 'e1' follows itself at positions 1 and 2"),
    ("e1,e2,e1", r"edge 'e1' follows itself at the last and the first position"),
    ("e1@1.0,e2", r"block letter 'e1@1.0': the goal must lie strictly inside the edge, 0 < DIST < 1"),
    ("e1@x,e2", r"goal 'x' is not a number"),
])
def test_bad_blocks_refused(spec, message):
    with pytest.raises(BlockError, match=message):
        parse_block(ygraph(), spec)


def test_goals_and_single_letter_block():
    edges, goals = parse_block(ygraph(), "e1@0.9, e2 ,e1@0.2,e3")
    assert edges == ("e1", "e2", "e1", "e3") and goals == (0.9, None, 0.2, None)
    assert parse_block(ygraph(), "e2") == (("e2",), (None,))


def test_homoclinic_letter_expands():
    g = GuidePathGraph({"A": (0, 0), "B": (1, 0)}, [("ab", "A", "B"), ("L", "B", "B", 3.0)])
    assert parse_block(g, "ab,L")[0] == ("ab", "L.1", "L.2", "L.3")


def test_excursions_and_realizes():
    g = load_graph("demo")
    assert is_excursion(g, ["spur_w", "d", "b", "a", "spur_n"])
    assert not is_excursion(g, ["spur_w", "b"])
    block = ["a", "b", "c"]
    assert block_tail_start(["d", "c", "a", "b", "c", "a"], block) == 1
    assert realizes(["d", "b", "c", "a"], block)
    assert not realizes(["d", "b", "c"], block)
    assert not realizes(["a", "b", "c", "b"], block)
    assert realizes(["e1", "e2", "e1", "e3", "e1"], ["e1", "e2", "e1", "e3"])
