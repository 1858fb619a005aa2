"""A word goal is parsed once per process on its way from the scheduler to the commands (issue 12).

In process, no ROS: the scheduler's queue (`grammar.jobs.JobQueue`, what the ``scheduler`` node
runs) parses the job and publishes ``goal.text``; the supervisor node's goal path
(`SupervisorNode._set_goal`, run on a stand-in for the node) parses that text once with the
mode's `parse_goal` and hands the `Word` to the controller, whose field is built from it. Every
call of `grammar.words.parse_word` on a string (each parser goes through it) is counted, in the
worker thread of a background build too.
"""

from __future__ import annotations

import collections
import sys
import threading
import types

import pytest

from agv_graph_control.control.modes import make_controller
from agv_graph_control.grammar import words
from agv_graph_control.grammar.jobs import JobQueue
from agv_graph_control.graph import ygraph


class TextParses:
    """Counts `parse_word` calls whose argument is text, by caller, in every thread."""

    def __init__(self):
        self.by_caller = collections.Counter()
        self._code = words.parse_word.__code__

    def _profile(self, frame, event, arg):
        if event == "call" and frame.f_code is self._code and isinstance(frame.f_locals.get("text"), str):
            self.by_caller[frame.f_back.f_code.co_name] += 1

    def __enter__(self):
        self.by_caller.clear()
        sys.setprofile(self._profile)
        threading.setprofile(self._profile)
        return self

    def __exit__(self, *exc):
        sys.setprofile(None)
        threading.setprofile(None)

    @property
    def total(self) -> int:
        return sum(self.by_caller.values())


def supervisor_stand_in(controller):
    """The attributes `SupervisorNode._set_goal` uses, without a ROS node."""
    log = types.SimpleNamespace(info=lambda *_: None, error=lambda *_: None)
    refusals = []
    node = types.SimpleNamespace(controller=controller, last_goal_error=None, accepted_goal=None,
                                 _accepted_spelling=None, goals_accepted=0, get_logger=lambda: log,
                                 publish_goal_status=lambda: None,
                                 _refused=lambda text, reason: refusals.append((text, reason)))
    return node, refusals


@pytest.mark.parametrize("mode, tuning, job", [
    ("pattern", "chords", "(x1)(y2)(x3y2)*2"),
    ("pattern", "time_optimal", "(x1)(y2)(x3y2)*2"),   # built in a worker thread
    ("pattern", "chords", "(x1)(y2)(y1)(x3)"),         # not monotone: the fin controller
    ("blocking_zones", "chords", "(x1)(y2)(x3y2)"),
])
def test_a_word_goal_is_parsed_once_in_the_scheduler_and_once_in_the_supervisor(mode, tuning, job):
    supervisor = pytest.importorskip("agv_graph_control.nodes.supervisor")
    controller = make_controller(mode, {"graph": ygraph(), "tuning": tuning})
    queue = JobQueue()
    with TextParses() as scheduler_parses:
        queue.submit(job)
        sent = queue.goal.text  # what the scheduler node publishes on the word-goal topic
    assert scheduler_parses.total == 1, scheduler_parses.by_caller

    node, refusals = supervisor_stand_in(controller)
    with TextParses() as supervisor_parses:
        supervisor.SupervisorNode._set_goal(node, sent)
        controller._swap(wait=True)  # a background build finishes here (a no-op otherwise)
        out = controller.step(0.0, [("e1", 0.5), ("e2", 0.25)])
    assert refusals == [] and node.accepted_goal == sent and node.goals_accepted == 1
    assert out.waiting is None and controller.field is not None
    assert controller.status([("e1", 0.5), ("e2", 0.25)]).get("word", sent) == sent
    assert supervisor_parses.total == 1, supervisor_parses.by_caller
    assert set(supervisor_parses.by_caller) <= {"parse_realizable", "_parse_plain_word"}


def test_set_goal_still_takes_text_and_parses_it_once():
    controller = make_controller("pattern", {"graph": ygraph()})
    with TextParses() as parses:
        controller.set_goal("x1 y2 x3y2")
    assert parses.total == 1
    assert controller.field.text == "(x1)(y2)(x3y2)"


def test_a_refused_word_is_refused_by_parse_goal_with_the_text_as_sent():
    controller = make_controller("pattern", {"graph": ygraph()})
    node, refusals = supervisor_stand_in(controller)
    supervisor = pytest.importorskip("agv_graph_control.nodes.supervisor")
    supervisor.SupervisorNode._set_goal(node, "(x1)(x1)")
    assert node.accepted_goal is None and node.goals_accepted == 0
    [(text, reason)] = refusals
    assert text == "(x1)(x1)" and reason.startswith("word '(x1)(x1)' refused by mode pattern")
