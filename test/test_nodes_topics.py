"""nodes/topics.py against docs/ros.md: the topic table in the code is the one in the docs."""

from __future__ import annotations

import os
import re

from agv_graph_control.nodes import topics

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


def _doc_rows() -> dict:
    """topic -> its row of a table of docs/ros.md (``| `/topic` | type | ...``)."""
    doc = open(os.path.join(REPO, "docs", "ros.md"), encoding="utf-8").read()
    return {m.group(1): m.group(0) for m in re.finditer(r"^\| `(/[^`]+)` \|.*$", doc, re.M)}


def _tables() -> list:
    return [row for name, table in vars(topics).items() if name.endswith("TOPIC_TABLE") for row in table]


def test_every_row_of_the_topic_table_is_documented_with_its_type():
    rows = _doc_rows()
    assert topics.TOPIC_TABLE
    for topic, msg_type, *_ in topics.TOPIC_TABLE:
        assert topic in rows, f"{topic} is in nodes/topics but not in docs/ros.md's topic table"
        assert f"`{msg_type}`" in rows[topic], (topic, msg_type, rows[topic])


def test_every_topic_name_of_the_module_is_in_a_topic_table():
    named = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str) and v.startswith("/")}
    named |= {f("<id>") for f in (topics.state_topic, topics.command_topic, topics.displace_topic,
                                  topics.status_topic)}
    listed = {row[0] for row in _tables()}
    assert named <= listed, sorted(named - listed)


def test_every_goal_kind_has_its_topic():
    from agv_graph_control.control.controller import GoalKind

    assert {topics.goal_topic(k) for k in GoalKind} == {topics.NAV_GOAL, topics.WORD_GOAL, topics.PATTERN}
    assert topics.goal_topic(None) is None
