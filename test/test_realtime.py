"""Real-time scheduling of the control processes (issues 13 and 17): the setting and its application.

`control.realtime.Scheduling` is the typed setting (parsed and checked here); `nodes.realtime.
apply_scheduling` puts every thread of a process under it, best effort. Here it is applied in child
processes (never in pytest's own): where the machine permits SCHED_FIFO every thread, those started
before and after, runs at it; where it is refused (a child without CAP_SYS_NICE and with
RLIMIT_RTPRIO 0, or ``sched_setscheduler`` made to raise EPERM) one warning says what, why and how
to allow it, and the process goes on at normal priority. No rclpy: the ROS side is
test_ros_realtime.
"""

from __future__ import annotations

import errno
import os
import subprocess
import sys
import types

import pytest

from agv_graph_control.control.realtime import (DEFAULT, DEFAULT_PRIORITY, NORMAL, SchedPolicy, Scheduling,
                                                strongest)
from agv_graph_control.nodes import realtime

pytestmark = pytest.mark.skipif(not hasattr(os, "sched_setscheduler"), reason="Linux scheduling calls")

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))

#: A child that applies the scheduling of argv[1] with threads started before and after, then waits
#: for a line on stdin (the test reads its threads' policies meanwhile).
CHILD = r"""
import os, resource, sys, threading
from agv_graph_control.control.realtime import Scheduling
from agv_graph_control.nodes.realtime import apply_scheduling, process_status
if sys.argv[2] == "drop":  # no CAP_SYS_NICE, no real-time priority allowed: a normal user's default
    resource.setrlimit(resource.RLIMIT_RTPRIO, (0, 0))
    if os.getuid() == 0:  # as nobody (after the imports: root's interpreter may be unreadable to it)
        os.setgroups([])
        os.setgid(65534)
        os.setuid(65534)
stop = threading.Event()
for _ in range(3):
    threading.Thread(target=stop.wait, daemon=True).start()
out = apply_scheduling(Scheduling.parse(sys.argv[1]), lambda level, text: print(level.upper(), text, flush=True))
threading.Thread(target=stop.wait, daemon=True).start()  # started after: inherits it
print("GRANTED" if out.granted else "REFUSED", process_status(), flush=True)
sys.stdin.readline()
print("WENT ON", flush=True)
"""


def _permitted() -> bool:
    from agv_graph_control.nodes.realtime import rt_permitted

    return rt_permitted(98)


def _threads(pid: int) -> dict[int, tuple[int, int]]:
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        tid = int(t)
        out[tid] = (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
    return out


def _run_child(scheduling: str, drop: bool = False):
    """Start `CHILD`; return ``(process, lines up to its GRANTED/REFUSED line)``."""
    env = dict(os.environ, PYTHONPATH=REPO + os.pathsep + os.environ.get("PYTHONPATH", ""))
    p = subprocess.Popen([sys.executable, "-c", CHILD, scheduling, "drop" if drop else "keep"], cwd="/",
                         stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                         env=env)
    lines = []
    for line in p.stdout:
        lines.append(line.rstrip("\n"))
        if line.startswith(("GRANTED", "REFUSED")):
            break
    return p, lines


def _finish(p) -> str:
    out, _ = p.communicate("\n", timeout=60)
    return out


# ---------------------------------------------------------------------------- the setting
def test_the_setting_parses_what_people_write():
    assert Scheduling.parse("fifo 40") == Scheduling(SchedPolicy.FIFO, 40)
    assert Scheduling.parse(" FIFO:7 ") == Scheduling(SchedPolicy.FIFO, 7)
    assert Scheduling.parse("fifo") == DEFAULT == Scheduling() == Scheduling(SchedPolicy.FIFO, DEFAULT_PRIORITY)
    for text in ("other", "normal", "Off", "0"):
        assert Scheduling.parse(text) == NORMAL
    assert Scheduling.parse("98").text == "fifo 98" and NORMAL.text == "other" and not NORMAL.realtime
    assert Scheduling.from_priority(0) == NORMAL and Scheduling.from_priority(12).text == "fifo 12"
    assert Scheduling.parse(Scheduling.parse("fifo 3").text) == Scheduling.parse("fifo 3")


@pytest.mark.parametrize("text, words", [
    ("fifo 99", "give 1 to 98"), ("fifo 0", "give 1 to 98"), ("fifo -3", "give 1 to 98"),
    ("rr 10", "give 'fifo PRIORITY'"), ("fifo high", "give 'fifo PRIORITY'"), ("", "give 'fifo PRIORITY'"),
    ("fifo 10 20", "give 'fifo PRIORITY'"), ("100", "give 0 (normal scheduling) or 1 to 98"),
])
def test_bad_text_is_refused_saying_what_is_accepted(text, words):
    with pytest.raises(ValueError, match=words.replace("(", r"\(").replace(")", r"\)")):
        Scheduling.parse(text)


def test_bad_values_are_refused_saying_what_would_be_right():
    with pytest.raises(ValueError, match="SCHED_OTHER has no priority, got 5: give 0"):
        Scheduling(SchedPolicy.OTHER, 5)
    with pytest.raises(ValueError, match="give one of fifo, other"):
        Scheduling("fifo", 40)
    with pytest.raises(ValueError, match="give an integer"):
        Scheduling(SchedPolicy.FIFO, 4.5)
    for bad in (-1, 99, True, "40"):
        with pytest.raises(ValueError, match="realtime_priority"):
            Scheduling.from_priority(bad)


def test_a_process_of_several_nodes_takes_the_strongest():
    assert strongest([]) is None
    assert strongest([NORMAL, Scheduling.parse("fifo 10"), Scheduling.parse("fifo 30")]).text == "fifo 30"
    assert strongest([NORMAL, NORMAL]) == NORMAL
    node = types.SimpleNamespace
    assert realtime.asked_by([node(settings=node(realtime_priority=0)),
                              node(settings=node(realtime_priority=20))]).text == "fifo 20"
    assert realtime.asked_by([node(settings=node(jobs=()))]) is None  # a node without the parameter


def test_the_nodes_parameter_is_the_setting_with_its_range():
    from agv_graph_control.control.settings import SupervisorSettings, TrafficSettings, VehicleSettings

    for cls in (VehicleSettings, SupervisorSettings, TrafficSettings):
        spec = next(s for s in cls.specs() if s.name == "realtime_priority")
        assert (spec.default, spec.lo, spec.hi) == (DEFAULT_PRIORITY, 0, 98)
        with pytest.raises(ValueError, match=r"realtime_priority out of range: 99 is not in \[0, 98\]"):
            cls(realtime_priority=99)


# ---------------------------------------------------------------------------- applying it
def test_every_thread_of_a_child_runs_fifo_where_permitted():
    if not _permitted():
        pytest.skip("this machine refuses SCHED_FIFO to a child process (no CAP_SYS_NICE, RLIMIT_RTPRIO 0)")
    p, lines = _run_child("fifo 7")
    try:
        assert lines and lines[-1] == "GRANTED fifo 7", lines
        threads = _threads(p.pid)
        assert len(threads) >= 5, threads  # the main thread, 3 before, 1 after
        assert set(threads.values()) == {(os.SCHED_FIFO, 7)}, threads
        assert realtime.observed(p.pid) == "fifo 7"
        assert any(line.startswith("INFO scheduling: SCHED_FIFO priority 7 on") for line in lines), lines
        # The runners' summary of it (a runner child's kind, else its name's first token).
        child = types.SimpleNamespace(name="vehicle_x", proc=p)
        assert realtime.report([child, types.SimpleNamespace(name="scheduler", proc=p)]) == {"vehicle_x": "fifo 7"}
    finally:
        assert "WENT ON" in _finish(p)
    # ... and back to normal when asked (a child of a real-time parent).
    p, lines = _run_child("other")
    try:
        assert lines[-1] == "GRANTED other", lines
        assert set(_threads(p.pid).values()) == {(os.SCHED_OTHER, 0)}
    finally:
        _finish(p)


def test_a_refused_child_warns_once_and_goes_on_at_normal_priority():
    if os.getuid() != 0 and _permitted():
        pytest.skip("CAP_SYS_NICE without root: the child cannot drop it here")
    p, lines = _run_child("fifo 20", drop=True)
    try:
        assert lines and lines[-1].startswith("REFUSED other (fifo 20 refused: EPERM"), lines
        warnings = [line for line in lines if line.startswith("WARNING")]
        assert len(warnings) == 1, lines
        w = warnings[0]
        assert w.startswith("WARNING real-time scheduling refused: SCHED_FIFO priority 20 was not permitted"), w
        for words in ("RLIMIT_RTPRIO is 0", "CAP_SYS_NICE", "ulimit -r 20", "/etc/security/limits.conf",
                      "rtprio 20", "--cap-add=SYS_NICE", "runs on at normal priority"):
            assert words in w, (words, w)
        assert set(_threads(p.pid).values()) == {(os.SCHED_OTHER, 0)}
        child = types.SimpleNamespace(name="supervisor", proc=p, log_path=None)
        assert realtime.report([child]) == {"supervisor": "other"}
    finally:
        assert "WENT ON" in _finish(p)
    assert p.returncode == 0


def test_an_eperm_from_the_system_call_is_a_warning_not_an_error(monkeypatch, tmp_path):
    calls = []

    def refuse(tid, policy, param):
        calls.append((tid, policy, param.sched_priority))
        raise PermissionError(errno.EPERM, "Operation not permitted")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(realtime, "_current", None)
    logged = []
    out = realtime.apply_scheduling(Scheduling.parse("fifo 30"), lambda level, text: logged.append((level, text)))
    assert not out.granted and out.threads == 0 and out.refusal.startswith("EPERM: RLIMIT_RTPRIO is")
    assert calls[0][1:] == (os.SCHED_FIFO, 30)
    assert [lv for lv, _ in logged] == ["warning"] and "ulimit -r 30" in logged[0][1]
    assert realtime.process_status().startswith("other (fifo 30 refused: EPERM")
    # The runners quote the reason from the node's log.
    log = tmp_path / "vehicle_x.log"
    log.write_text(f"[WARN] [vehicle_x]: {logged[0][1]}\n")
    child = types.SimpleNamespace(name="vehicle_x", kind="vehicle", log_path=log,
                                  proc=types.SimpleNamespace(pid=os.getpid(), poll=lambda: None))
    monkeypatch.setattr(realtime, "observed", lambda pid: "other")
    seen = realtime.report([child])["vehicle_x"]
    assert seen.startswith("other (refused: EPERM: RLIMIT_RTPRIO is") and "To allow" not in seen, seen


def test_another_refusal_is_named_by_its_errno(monkeypatch):
    def refuse(tid, policy, param):
        raise OSError(errno.EINVAL, "Invalid argument")

    monkeypatch.setattr(realtime.os, "sched_setscheduler", refuse)
    monkeypatch.setattr(realtime, "_current", None)
    out = realtime.apply_scheduling(Scheduling.parse("fifo 5"))
    assert not out.granted and out.refusal == "EINVAL: Invalid argument"
    assert out.text == "other (fifo 5 refused: EINVAL: Invalid argument)"


def test_a_process_that_set_nothing_says_so(monkeypatch):
    monkeypatch.setattr(realtime, "_current", None)
    assert realtime.process_status() == "other (not set: not a control process)"
    assert realtime.observed(os.getpid()) in ("other", "other on 1 of 1 threads") or \
        realtime.observed(os.getpid()).startswith("other")
