"""The scheduling of a control process: a typed setting, its parsing and checks (pure Python).

A control process (a vehicle, the supervisor, a fleet traffic node, the composed process, a
vehicles process) runs under ``SCHED_FIFO`` at a real-time priority by default, as ros2_control's
controller_manager does: best effort, a process that is refused runs on at normal priority
(`agv_graph_control.nodes.realtime.apply_scheduling` applies it; docs/ros.md, "Real-time
scheduling"). The nodes' parameter is ``realtime_priority`` (an integer, 0 = normal scheduling,
`Scheduling.from_priority`); the benchmarks and people write ``fifo 40`` or ``other``
(`Scheduling.parse`).
"""

from __future__ import annotations

import enum
from dataclasses import dataclass


class SchedPolicy(enum.Enum):
    """The Linux scheduling policies a control process may run under."""

    #: ``SCHED_FIFO``: a real-time priority; the thread runs until it blocks or a higher one wakes.
    FIFO = "fifo"
    #: ``SCHED_OTHER``: the normal time-sharing scheduler (nice levels, no real-time priority).
    OTHER = "other"


#: The lowest and highest real-time priority a control process may ask for. 99 is left to the
#: kernel's own watchdog threads (``migration``, ``watchdog``), which must preempt everything.
MIN_PRIORITY = 1
MAX_PRIORITY = 98
#: The real-time priority of a control process when none is given: below 50, the priority of the
#: kernel's threaded interrupt handlers on a PREEMPT_RT kernel (the network and the timers must
#: still be served), and below ros2_control's controller_manager (50), which is the hard loop of a
#: robot where it runs beside these nodes.
DEFAULT_PRIORITY = 40


@dataclass(frozen=True)
class Scheduling:
    """How a process is scheduled: a policy and, for ``SCHED_FIFO``, a priority.

    Attributes
    ----------
    policy : SchedPolicy
    priority : int
        `MIN_PRIORITY`..`MAX_PRIORITY` for `SchedPolicy.FIFO`; 0 for `SchedPolicy.OTHER`.

    Raises
    ------
    ValueError
        A priority outside its policy's range (the message says which range), or a policy that
        is not a `SchedPolicy`.
    """

    policy: SchedPolicy = SchedPolicy.FIFO
    priority: int = DEFAULT_PRIORITY

    def __post_init__(self):
        if not isinstance(self.policy, SchedPolicy):
            raise ValueError(f"scheduling policy {self.policy!r}: give one of "
                             f"{', '.join(p.value for p in SchedPolicy)}")
        if isinstance(self.priority, bool) or not isinstance(self.priority, int):
            raise ValueError(f"scheduling priority {self.priority!r}: give an integer")
        if self.policy is SchedPolicy.FIFO and not MIN_PRIORITY <= self.priority <= MAX_PRIORITY:
            raise ValueError(f"SCHED_FIFO priority {self.priority}: give {MIN_PRIORITY} to {MAX_PRIORITY} "
                             f"(99 is the kernel's own; 0 asks for normal scheduling)")
        if self.policy is SchedPolicy.OTHER and self.priority != 0:
            raise ValueError(f"SCHED_OTHER has no priority, got {self.priority}: give 0 (normal scheduling), "
                             f"or fifo with {MIN_PRIORITY} to {MAX_PRIORITY}")

    @property
    def realtime(self) -> bool:
        """True for a real-time policy (`SchedPolicy.FIFO`)."""
        return self.policy is SchedPolicy.FIFO

    @property
    def text(self) -> str:
        """``fifo 40`` or ``other`` (what `parse` reads back)."""
        return f"fifo {self.priority}" if self.realtime else "other"

    @classmethod
    def from_priority(cls, priority: int) -> "Scheduling":
        """The scheduling of a node's ``realtime_priority`` parameter: 0 is `NORMAL`, 1..98 ``SCHED_FIFO``.

        Raises
        ------
        ValueError
            Anything else (the message gives the range).
        """
        if isinstance(priority, bool) or not isinstance(priority, int):
            raise ValueError(f"realtime_priority {priority!r}: give an integer, 0 (normal scheduling) or "
                             f"{MIN_PRIORITY} to {MAX_PRIORITY} (SCHED_FIFO)")
        if priority == 0:
            return NORMAL
        if not MIN_PRIORITY <= priority <= MAX_PRIORITY:
            raise ValueError(f"realtime_priority {priority}: give 0 (normal scheduling) or {MIN_PRIORITY} to "
                             f"{MAX_PRIORITY} (SCHED_FIFO; 99 is the kernel's own)")
        return cls(SchedPolicy.FIFO, priority)

    @classmethod
    def parse(cls, text: str) -> "Scheduling":
        """``fifo 40``, ``fifo:40``, ``fifo`` (`DEFAULT_PRIORITY`), ``other`` (also ``normal``, ``off``)
        or a bare priority (``40``; ``0`` is normal scheduling); case and spaces do not matter.

        Raises
        ------
        ValueError
            Text of another form, or a priority out of range (the message says what is accepted).
        """
        words = str(text).strip().lower().replace(":", " ").split()
        usage = (f"scheduling {text!r}: give 'fifo PRIORITY' (PRIORITY {MIN_PRIORITY} to {MAX_PRIORITY}), "
                 f"'fifo' (priority {DEFAULT_PRIORITY}) or 'other' (normal scheduling)")
        if len(words) == 1 and words[0] in ("other", "normal", "off"):
            return NORMAL
        if len(words) == 1 and words[0].lstrip("-").isdigit():
            return cls.from_priority(int(words[0]))
        if words[:1] == ["fifo"] and len(words) <= 2:
            if len(words) == 1:
                return DEFAULT
            if not words[1].lstrip("-").isdigit():
                raise ValueError(usage)
            return cls(SchedPolicy.FIFO, int(words[1]))
        raise ValueError(usage)


#: Normal (time-sharing) scheduling.
NORMAL = Scheduling(SchedPolicy.OTHER, 0)
#: The scheduling of a control process when none is given.
DEFAULT = Scheduling(SchedPolicy.FIFO, DEFAULT_PRIORITY)


def strongest(schedulings) -> Scheduling | None:
    """The scheduling of a process hosting nodes that ask for ``schedulings``: the highest real-time
    priority any of them asks for (normal only if all ask for it); None for none."""
    schedulings = list(schedulings)
    if not schedulings:
        return None
    return max(schedulings, key=lambda s: s.priority if s.realtime else -1)
