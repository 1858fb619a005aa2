"""The ``scheduler`` node: a queue of word jobs for the supervisor's ``pattern`` mode."""

from __future__ import annotations

import json

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import String

from agv_graph_control.control.payloads import EVENT, GOAL_ECHO, event_symbol
from agv_graph_control.control.settings import SchedulerSettings, help_text
from agv_graph_control.grammar.jobs import JobError, JobQueue, split_jobs
from agv_graph_control.grammar.words import WordError
from agv_graph_control.nodes import topics
from agv_graph_control.nodes.common import QOS, LogThrottle, main_for
from agv_graph_control.nodes.managed import ManagedNode

_EVENT_SYMBOL = EVENT.key("symbol")
_ECHO_GOAL, _ECHO_REFUSAL = GOAL_ECHO.key("goal"), GOAL_ECHO.key("last_refusal")
_ECHO_ACCEPTED = GOAL_ECHO.key("goals_accepted")

DESCRIPTION = """scheduler: the grammar scheduler (agv_graph_control).

Keeps a queue of jobs, each a realizable word and a number of repetitions, from its
parameters and at run time from /agv/scheduler/jobs. Publishes the current word
goal on /agv/word_goal (latched) for the supervisor's pattern mode, follows the
supervisor's docking events on /agv/events, counts completed repetitions,
advances the queue and publishes its progress on /agv/scheduler/status (latched
JSON). A bad job is refused there with the grammar's message; the running job
continues and nothing queued is lost. When the queue runs out the last word stays
the goal and the status says idle. The supervisor subscribes to the word goal
volatile (so that a plain `ros2 topic pub` reaches it too): the scheduler watches
its goal echo /agv/supervisor/goal and sends the goal again while the supervisor
has not accepted (nor refused) it, e.g. a supervisor started after the scheduler.
Topic names are relative: a node namespace applies.

usage: scheduler [--help] --ros-args [-p NAME:=VALUE ...] [--params-file FILE]

%s

a job (parameter entry or message on /agv/scheduler/jobs): 'WORD', 'WORD*N', 'N*WORD'
or JSON {"word": "(x1)(y1)", "repetitions": 3}; one message may hold several jobs
separated by ';' or new lines (at most 64 jobs and 16384 characters per message, 1100
per job, 1000 jobs waiting: beyond that the message or job is refused with the reason).
"""


#: Reliable and volatile: compatible with the supervisor's transient-local event
#: publisher, but a late-joining scheduler gets no history it would miscount.
EVENTS_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


#: Seconds after sending a goal before an echo without it makes the scheduler send it again.
RESEND_GRACE = 0.5


class SchedulerNode(ManagedNode):
    """Thin ROS adapter over `agv_graph_control.grammar.jobs.JobQueue`.

    A managed node (`agv_graph_control.nodes.managed`): its parameters (the initial jobs) are read
    at configure; inactive, it queues jobs and publishes its status, but sends no word goal and
    counts no docking event; activate sends the current goal.
    """

    def __init__(self, **kwargs):
        # Every parameter: control.settings.SchedulerSettings (default, range, unit, meaning).
        super().__init__("scheduler", SchedulerSettings, **kwargs)

    def configure(self) -> None:
        """Read the parameters and queue the initial jobs (lifecycle configure)."""
        st = self.settings
        jobs, reps, period = list(st.jobs), st.default_repetitions, st.status_period
        self.queue = JobQueue(reps)
        self.last_refusal = None
        self.last_event = None
        self.refused_events = 0
        self._due = LogThrottle()
        now = self.seconds()  # the node clock (simulated with use_sim_time: 0 until the first /clock)
        self.started = now if now > 0.0 else None
        for text in jobs:
            try:
                self.queue.submit(text)
            except (WordError, JobError) as exc:
                raise ValueError(f"parameter jobs: {exc}") from None
        rel = topics.relative  # relative names: a node namespace applies
        self.goal_pub = self.create_publisher(String, rel(topics.WORD_GOAL), QOS["latched"])
        self.status_pub = self.create_publisher(String, rel(topics.SCHEDULER_STATUS), QOS["latched"])
        self.create_subscription(String, rel(topics.EVENTS), self.on_event, EVENTS_QOS)
        # Volatile: `ros2 topic pub` (volatile by default) matches it.
        self.create_subscription(String, rel(topics.SCHEDULER_JOBS), self.on_jobs, QOS["input_queue"])
        #: The supervisor's goal echo (latched): what it accepted last, and its last refusal.
        self.supervisor_goal = None
        self.goal_resends = 0
        self._sent_at = -float("inf")
        self._taken_as = None  # the supervisor's goals_accepted when its echo first showed our goal
        self.create_subscription(String, rel(topics.SUPERVISOR_GOAL), self.on_supervisor_goal, QOS["latched"])
        self.create_timer(period, self.on_timer)
        self.published_goal = None
        self.publish_status()

    def activate(self) -> None:
        """Lifecycle activate: send the current word goal (again: the supervisor may have another)."""
        self.published_goal = None
        self.active = True  # publish_goal sends only while active
        self.publish_goal()
        self.publish_status()
        if self.queue.goal is None:
            self.get_logger().info(f"no jobs yet; send one on {topics.SCHEDULER_JOBS}, e.g. '(x1)(y1)*2'")

    def deactivate(self) -> None:
        """Lifecycle deactivate: no more goals sent, docking events not counted (the supervisor keeps
        the goal it has)."""
        self.publish_status()

    def on_supervisor_goal(self, msg: String) -> None:
        try:
            echo = json.loads(msg.data)
            if not isinstance(echo, dict):
                raise TypeError("not a JSON object")
        except (ValueError, TypeError, RecursionError) as exc:
            self.get_logger().warning(f"ignoring malformed goal echo {msg.data[:80]!r}: {exc}")
            return
        self.supervisor_goal = echo
        if self.published_goal is not None and echo.get(_ECHO_GOAL) == self.published_goal \
                and self._taken_as is None:
            self._taken_as = echo.get(_ECHO_ACCEPTED)
        self.resend_goal()

    def resend_goal(self) -> bool:
        """Send the goal again if the supervisor's echo shows it neither accepted nor refused it.

        The supervisor's goal subscription is volatile: a goal published before it started
        (or before discovery matched the two) never reached it. Returns True if sent.
        """
        echo, goal = self.supervisor_goal, self.published_goal
        if not self.active or echo is None or goal is None or echo.get(_ECHO_GOAL) == goal:
            return False
        if self.seconds() - self._sent_at < RESEND_GRACE:
            return False  # just sent: the echo may predate it
        refusal = echo.get(_ECHO_REFUSAL)
        if isinstance(refusal, dict) and refusal.get("goal") == goal:
            return False  # refused: the supervisor's reason is on its echo and /diagnostics
        taken, count = self._taken_as, echo.get(_ECHO_ACCEPTED)
        if isinstance(taken, int) and isinstance(count, int) and count > taken:
            # Taken, then another goal taken after it (a user's word goal straight to the
            # supervisor): an override to respect, not a lost message. A restarted supervisor
            # counts from 0 again (count <= taken) and is sent the goal again.
            return False
        self.goal_pub.publish(String(data=goal))
        self._sent_at = self.seconds()
        self.goal_resends += 1
        if self.goal_resends == 1 or self.goal_resends % 10 == 0:
            self.get_logger().info(f"the supervisor has not taken the word goal {goal} yet (its goal: "
                                   f"{echo.get(_ECHO_GOAL) or 'none'}): sent it again (#{self.goal_resends})")
        return True

    def on_timer(self) -> None:
        self.resend_goal()
        self.publish_status()

    def publish_goal(self) -> None:
        goal = self.queue.goal
        if not self.active or goal is None or goal.text == self.published_goal:
            return
        self.goal_pub.publish(String(data=goal.text))
        self._sent_at = self.seconds()
        self.published_goal = goal.text
        self._taken_as = None
        job = self.queue.current
        self.get_logger().info(f"word goal {goal.text} (job {job.id}, {job.repetitions} repetitions)")

    def publish_status(self) -> None:
        st = self.queue.status()
        st["goal"] = self.published_goal
        st["last_refusal"] = self.last_refusal
        st["last_event"] = self.last_event
        st["refused_events"] = self.refused_events
        now = self.seconds()
        if self.started is None and now > 0.0:
            self.started = now
        st["uptime"] = round(now - self.started, 3) if self.started is not None else 0.0
        st["supervisor_goal"] = None if self.supervisor_goal is None else self.supervisor_goal.get(_ECHO_GOAL)
        st["goal_resends"] = self.goal_resends
        st["lifecycle"] = self.lifecycle_state
        self.status_pub.publish(String(data=json.dumps(st)))

    def _refuse(self, text: str, exc: Exception) -> None:
        self.last_refusal = {"job": text if len(text) <= 80 else text[:77] + "...", "error": str(exc),
                             "suggestions": list(getattr(exc, "suggestions", []))}
        self.get_logger().warning(f"refused job {self.last_refusal['job']!r}: {exc}",
                                  throttle_duration_sec=1.0)

    def on_jobs(self, msg: String) -> None:
        try:
            texts = split_jobs(msg.data)
        except JobError as exc:
            self.queue.refused += 1
            self._refuse(msg.data, exc)
            self.publish_status()
            return
        for text in texts:
            try:
                job = self.queue.submit(text)
            except (WordError, JobError) as exc:
                self._refuse(text, exc)
            else:
                self.get_logger().info(f"queued job {job.id}: {job.word.text} x{job.repetitions}")
        self.publish_goal()
        self.publish_status()

    def on_event(self, msg: String) -> None:
        if not self.active:
            return  # inactive: the word is not followed (its repetitions are not counted)
        event, why = EVENT.parse(msg.data, required=(_EVENT_SYMBOL,))
        if event is None:
            self.refused_events += 1
            if self._due("event", 1.0):
                self.get_logger().warning(f"ignoring malformed docking event {msg.data[:80]!r}: {why}")
            return
        symbol = event[_EVENT_SYMBOL]
        try:
            changes = self.queue.on_event(event_symbol(event))
        except (ValueError, TypeError) as exc:
            self.refused_events += 1
            if self._due("event", 1.0):
                self.get_logger().warning(f"ignoring docking event {msg.data[:80]!r}: {exc}")
            return
        self.last_event = symbol
        if changes:
            if "repetition" in changes:
                self.get_logger().info(self.progress_text(changes))
            if "next_job" in changes:
                self.publish_goal()
            self.publish_status()

    def progress_text(self, changes) -> str:
        """A completed repetition in words, e.g. 'job 1 (x1)(y2): repetition 2 of 2 done; job
        complete, next job 2: (x1y2)(x2y1) x2'."""
        if "next_job" in changes:
            done = self.queue.finished[-1]
        else:
            done = self.queue.current
        text = f"job {done.id} {done.word.text}: repetition {done.done} of {done.repetitions} done"
        if "job_done" in changes:
            text += "; job complete"
            nxt = self.queue.current
            if "next_job" in changes:
                text += f", next job {nxt.id}: {nxt.word.text} x{nxt.repetitions}"
            else:
                text += f"; no job waiting: {done.word.text} stays the goal"
        return text


def main(args=None) -> int:
    return main_for(SchedulerNode, DESCRIPTION % help_text(SchedulerSettings), args)


if __name__ == "__main__":
    raise SystemExit(main())
