"""Real-time scheduling of a control process: apply a `control.realtime.Scheduling`, best effort.

`apply_scheduling` puts every thread of this process (Linux: every TID of ``/proc/self/task``,
Fast DDS's and the events executor's threads included) under the asked policy; threads created
later inherit it from their creator (glibc's ``pthread_create`` inherits the policy by default).
A refusal (EPERM: no ``CAP_SYS_NICE`` and ``RLIMIT_RTPRIO`` below the priority, a container or a
cgroup without real-time runtime; or a system without ``sched_setscheduler``) is one warning
saying what was refused, why and how to allow it, and the process runs on at normal priority:
never fatal. Memory is not locked (no ``mlockall``).

`apply_for_nodes` is what the node processes call once their nodes are made (`common.main_for`,
`nodes.composed`, `nodes.vehicles`): the strongest ``realtime_priority`` their nodes' settings ask
for (`control.realtime.strongest`), none for a process whose nodes have no such parameter (the
monitor, scheduler, dispatcher, VDA 5050 bridge and the probes stay as they were started).
`process_status` is the outcome the nodes report in ``/diagnostics`` (``realtime``);
`observed` reads what a process (by PID) runs under, for the runners' summaries.
"""

from __future__ import annotations

import errno
import os
from dataclasses import dataclass

from agv_graph_control.control.realtime import NORMAL, SchedPolicy, Scheduling, strongest

_POLICY = {SchedPolicy.FIFO: "SCHED_FIFO", SchedPolicy.OTHER: "SCHED_OTHER"}


@dataclass(frozen=True)
class Outcome:
    """What `apply_scheduling` did.

    Attributes
    ----------
    asked : Scheduling
    granted : bool
        Every thread of the process runs under ``asked``.
    threads : int
        Threads set.
    refusal : str or None
        Why it was refused (None when granted): what, why, how to allow it.
    """

    asked: Scheduling
    granted: bool
    threads: int
    refusal: str | None = None

    @property
    def text(self) -> str:
        """``fifo 40``, ``other``, or ``other (fifo 40 refused: ...)`` (the ``/diagnostics`` value)."""
        if self.granted:
            return self.asked.text
        return f"other ({self.asked.text} refused: {self.refusal})"


#: The outcome of this process's last `apply_scheduling` (None before one).
_current: Outcome | None = None


def process_status() -> str:
    """This process's scheduling as its nodes report it (``/diagnostics`` value ``realtime``)."""
    if _current is None:
        return "other (not set: not a control process)"
    return _current.text


def _tids() -> list[int]:
    try:
        return sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError:  # no /proc: the calling thread only
        return [0]


def _how_to_allow(asked: Scheduling) -> str:
    try:
        import resource

        soft, hard = resource.getrlimit(resource.RLIMIT_RTPRIO)
        limit = f"RLIMIT_RTPRIO is {soft} (hard {hard}), below {asked.priority}, and the process lacks CAP_SYS_NICE"
    except (ImportError, AttributeError, OSError, ValueError):
        limit = "no CAP_SYS_NICE and no real-time priority limit"
    return (f"{limit}, or its cgroup has no real-time runtime (a container). To allow it: `ulimit -r "
            f"{asked.priority}` (or more) in the shell that starts the nodes, or a line `USER - rtprio "
            f"{asked.priority}` in /etc/security/limits.conf (log in again), or CAP_SYS_NICE (a container: "
            f"`docker run --cap-add=SYS_NICE --ulimit rtprio={asked.priority}`); realtime_priority 0 asks for "
            "normal scheduling and silences this")


def _set(tid: int, asked: Scheduling) -> None:
    policy = os.SCHED_FIFO if asked.realtime else os.SCHED_OTHER
    os.sched_setscheduler(tid, policy, os.sched_param(asked.priority))


def _runs_under(tid: int, asked: Scheduling) -> bool:
    policy = os.SCHED_FIFO if asked.realtime else os.SCHED_OTHER
    return os.sched_getscheduler(tid) == policy and os.sched_getparam(tid).sched_priority == asked.priority


def apply_scheduling(asked: Scheduling, log=None) -> Outcome:
    """Put every thread of this process under ``asked``; never raises for a refusal.

    ``log``, optional, is ``log(level, text)`` with level ``info`` or ``warning``: one line, the
    warning for a refusal (what, why, how to allow it; the process then runs on as it was, at
    normal priority). Threads created during the call are found by listing again until every
    thread is set. Returns the `Outcome` (also kept for `process_status`).
    """
    global _current

    def say(level, text):
        if log is not None:
            log(level, text)

    what = f"{_POLICY[asked.policy]}" + (f" priority {asked.priority}" if asked.realtime else "")
    if not hasattr(os, "sched_setscheduler"):
        out = Outcome(asked, False, 0, "this system has no sched_setscheduler (not Linux)")
    else:
        done: set[int] = set()
        refusal = None
        for _ in range(10):  # threads started meanwhile: list again until none is new
            todo = [t for t in _tids() if t not in done]
            if not todo:
                break
            for tid in todo:
                try:
                    _set(tid, asked)
                    done.add(tid)
                except ProcessLookupError:  # the thread ended meanwhile
                    done.add(tid)
                except PermissionError:
                    refusal = f"EPERM: {_how_to_allow(asked)}"
                    break
                except OSError as exc:
                    refusal = f"{errno.errorcode.get(exc.errno, exc.errno)}: {exc.strerror}"
                    break
            if refusal is not None:
                break
        if refusal is None:
            alive = [t for t in _tids() if t != 0]
            stray = []
            for t in alive:
                try:
                    if not _runs_under(t, asked):
                        stray.append(t)
                except ProcessLookupError:
                    pass
            if stray:
                refusal = f"threads {stray} do not run under it after setting every thread"
        if refusal is not None and asked.realtime:
            # What was set already goes back: a process half real-time is harder to reason about.
            for tid in done:
                try:
                    _set(tid, NORMAL)
                except OSError:
                    pass
        out = Outcome(asked, refusal is None, len(done) if refusal is None else 0, refusal)
    _current = out
    if out.granted:
        say("info", f"scheduling: {what} on {out.threads} threads (realtime_priority; new threads inherit it)")
    else:
        say("warning", f"real-time scheduling refused: {what} was not permitted ({out.refusal}); this process "
                       "runs on at normal priority")
    return out


def asked_by(nodes) -> Scheduling | None:
    """The scheduling a process hosting ``nodes`` asks for: the strongest of their ``realtime_priority``
    settings (`control.realtime.strongest`); None if no node has such a setting."""
    asks = []
    for node in nodes:
        priority = getattr(getattr(node, "settings", None), "realtime_priority", None)
        if priority is not None:
            asks.append(Scheduling.from_priority(int(priority)))
    return strongest(asks)


def apply_for_nodes(nodes) -> Outcome | None:
    """`apply_scheduling` for a node process once its ``nodes`` are made (logged by the first node);
    nothing for a process none of whose nodes has a ``realtime_priority``. Returns the outcome or None."""
    asked = asked_by(nodes)
    if asked is None:
        return None
    logger = nodes[0].get_logger()
    return apply_scheduling(asked, lambda level, text: getattr(logger, level)(text))


def observed(pid: int) -> str:
    """What process ``pid`` runs under, from all its threads: ``fifo 40``, ``other``, ``fifo 40 on 3 of
    12 threads`` (mixed), or ``unknown (...)`` when it cannot be read (an ended process)."""
    try:
        tids = sorted(int(t) for t in os.listdir(f"/proc/{pid}/task"))
    except OSError:
        tids = [pid]
    seen = {}
    for tid in tids:
        try:
            policy = os.sched_getscheduler(tid)
            prio = os.sched_getparam(tid).sched_priority
        except (OSError, AttributeError) as exc:
            if tid == pid:
                return f"unknown ({exc})"
            continue  # a thread that ended meanwhile
        seen[tid] = (f"fifo {prio}" if policy == os.SCHED_FIFO else
                     f"rr {prio}" if policy == getattr(os, "SCHED_RR", -1) else "other")
    if not seen:
        return "unknown (no threads)"
    texts = list(seen.values())
    main = seen.get(pid, max(set(texts), key=texts.count))
    same = texts.count(main)
    return main if same == len(texts) else f"{main} on {same} of {len(texts)} threads"


#: The processes that carry a control loop, by kind (a runner child's ``kind``, else the part of its
#: name before the first ``_``): the runners report their scheduling (`report`).
CONTROL_KINDS = ("vehicle", "supervisor", "composed", "traffic", "vehicles")
#: The start of the warning `apply_scheduling` logs for a refusal (`report` quotes its reason).
REFUSED = "real-time scheduling refused: "


def _refusal_in_log(path) -> str | None:
    try:
        with open(path, encoding="utf-8", errors="replace") as f:
            for line in f:
                if REFUSED in line:
                    why = line.split(" was not permitted (", 1)[-1]
                    return why.split(" To allow it:", 1)[0].rstrip(" .);\n")
    except (OSError, TypeError):
        return None
    return None


def report(children) -> dict:
    """``{process name: scheduling}`` of the control processes among a runner's ``children``
    (`process_client.NodeProcess`) that are still running: what each runs under (`observed`), and
    for one at ``other`` whose log holds a refusal, why (``other (refused: EPERM: ...)``)."""
    out = {}
    for c in children:
        kind = getattr(c, "kind", None) or c.name.split("_")[0]
        if kind not in CONTROL_KINDS or c.proc.poll() is not None:
            continue
        seen = observed(c.proc.pid)
        if seen == "other":
            why = _refusal_in_log(getattr(c, "log_path", None))
            if why:
                seen = f"other (refused: {why})"
        out[c.name] = seen
    return out


_permitted: dict = {}


def rt_permitted(priority: int = 1) -> bool:
    """True if a child process of this one may take SCHED_FIFO at ``priority`` (tried once in a short
    child process, then remembered: capabilities, ``RLIMIT_RTPRIO`` and the cgroup all decide).
    For tests and benchmarks that expect real-time scheduling only where the machine permits it."""
    if priority not in _permitted:
        import subprocess
        import sys

        if not hasattr(os, "sched_setscheduler"):
            _permitted[priority] = False
        else:
            code = f"import os; os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param({int(priority)}))"
            res = subprocess.run([sys.executable, "-c", code], capture_output=True, timeout=60)
            _permitted[priority] = res.returncode == 0
    return _permitted[priority]
