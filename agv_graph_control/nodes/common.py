"""Shared rclpy plumbing of the nodes: QoS profiles, parameters, ``main``."""

from __future__ import annotations

import ctypes
import gc
import os
import signal
import sys
import threading
import time

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


#: Set by the runner (`agv_graph_control.nodes.runner`, and every `process_client.ProcessGroup`)
#: in the environment of every node it starts: its process id, and the read end of a pipe whose
#: only writer is the runner.
from agv_graph_control.process_client import RUNNER_PID_ENV, RUNNER_PIPE_ENV  # noqa: E402
from agv_graph_control.nodes.realtime import apply_for_nodes  # noqa: E402
_PR_SET_PDEATHSIG = 1
#: The parent-death signal of a node the runner started (`watch_runner`). Not SIGTERM: Linux
#: sends it when the runner's *thread* that started the node exits, and while a SIGKILLed
#: runner's other threads are still being torn down the node is briefly re-parented to one of
#: them, so ``getppid()`` cannot tell a lost runner from a SIGTERM sent by someone else.
PARENT_DEATH_SIGNAL = signal.SIGUSR1


#: Longest time a node takes for its stop before it exits (`main_for`): a vehicle brakes to
#: rest (1/8 s from full speed at the default deceleration) and publishes it.
HALT_TIMEOUT = 2.0
#: Time a node keeps spinning after its stop, so that its last messages leave the process.
HALT_FLUSH = 0.2
#: Longest time a node then waits for every subscriber to acknowledge its last messages on
#: the reliable topics (a fixed flush alone may end first on a busy machine).
HALT_ACK_TIMEOUT = 2.0


class HaltRequest:
    """Why a running node must stop and exit (the first reason wins); set from any thread.

    `main_for` polls it between callbacks, so the node's ROS context stays valid for its
    protective stop: a signal never shuts the context down under the executor.
    """

    def __init__(self):
        self.reason = None
        self._event = threading.Event()

    def request(self, reason: str) -> bool:
        """Ask for the stop; True if this is the first request (its reason is kept)."""
        if self._event.is_set():
            return False
        self.reason = reason
        self._event.set()
        return True

    def is_set(self) -> bool:
        return self._event.is_set()


def watch_runner(request, log=None) -> int | None:
    """Ask for this node's stop (``request(reason)``) when the runner that started it dies.

    Three independent ways, since a SIGKILLed runner cannot end its children itself:
    a parent-death signal (Linux ``prctl(PR_SET_PDEATHSIG, PARENT_DEATH_SIGNAL)``, which
    `main_for` turns into a request naming the lost runner; its handler must be in place
    before this is called), a check that the runner did not die
    before that was set, and a thread that waits for the end of the runner's pipe. The
    node then makes its protective stop and exits cleanly (`main_for`). Does nothing
    outside the runner (no `RUNNER_PID_ENV`). Returns the runner's pid if it watches, else None.
    """
    pid = os.environ.pop(RUNNER_PID_ENV, None)
    fd = os.environ.pop(RUNNER_PIPE_ENV, None)
    if pid is None:
        return None
    pid = int(pid)

    def end(why: str) -> None:
        if request(why) and log is not None:
            log(f"{why}: protective stop, then exit")

    try:
        libc = ctypes.CDLL(None, use_errno=True)
        libc.prctl(_PR_SET_PDEATHSIG, int(PARENT_DEATH_SIGNAL), 0, 0, 0)
    except (OSError, AttributeError):  # not Linux: the pipe still works
        pass
    if os.getppid() != pid:
        end(f"runner lost: the runner (pid {pid}) ended before this node started")
        return pid
    if fd is not None:
        def wait_for_eof(fd=int(fd)):
            try:
                while os.read(fd, 1):
                    pass
            except OSError:
                pass
            end(f"runner lost: the runner (pid {pid}) is gone")

        threading.Thread(target=wait_for_eof, name="runner-watch", daemon=True).start()
    return pid


# The runner's side of `watch_runner`, shared by `agv run` (`nodes.runner`) and the fleet
# runner (`nodes.fleet_runner`).
def runner_child_env(parent_pipe: int | None = None) -> tuple[dict, dict]:
    """The environment and `subprocess.Popen` keywords of a process a runner starts.

    The child then ends itself when this process dies, even by SIGKILL (`watch_runner`: a
    parent-death signal, and the end of the pipe ``parent_pipe`` whose only writer is this
    process). Returns ``(env, popen)``; ``popen`` passes the pipe's read end (empty without one).
    """
    env = dict(os.environ, **{RUNNER_PID_ENV: str(os.getpid())})
    popen: dict = {}
    if parent_pipe is not None:
        env[RUNNER_PIPE_ENV] = str(parent_pipe)
        popen["pass_fds"] = (parent_pipe,)
    return env, popen


def dead_child(children, elapsed: float) -> tuple[object, str] | None:
    """The first of a runner's ``children`` (`process_client.NodeProcess`) that has exited and
    the failure to report for it, or None while all run (``elapsed``: seconds since the start)."""
    for c in children:
        if c.proc.poll() is not None:
            return c, (f"node {c.name} exited with code {c.proc.returncode} after {elapsed:.1f} s; "
                       f"its log ({c.log_path}) ends:\n{c.log_tail()}")
    return None


def catch_stop_signals() -> tuple[dict, dict]:
    """Make SIGINT and SIGTERM set ``stop["signal"]`` instead of ending this process (a runner
    then ends its children in order). Returns ``(stop, previous)``; `restore_signals(previous)`
    puts the previous handlers back."""
    stop: dict = {"signal": None}

    def on_signal(signum, _frame):
        stop["signal"] = signum

    return stop, {s: signal.signal(s, on_signal) for s in (signal.SIGINT, signal.SIGTERM)}


def restore_signals(previous: dict) -> None:
    """Put back the signal handlers `catch_stop_signals` replaced."""
    for s, h in previous.items():
        signal.signal(s, h)


def _profile(reliability, durability, depth):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


#: Named QoS profiles (see agv_graph_control.nodes.topics).
QOS = {
    "sensor": _profile(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 5),
    # The judges of a run (the monitors, the system probe, the supervisor's judgement) read the
    # states deep: starved of CPU for a while they still hear every state late instead of a hole
    # in the trajectory, which `SeparationWatch` could only take as an AGV standing where it was
    # before the hole.
    "sensor_record": _profile(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 250),
    "command": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1),
    # The vehicle's side of /agv/<id>/cmd: a deep queue, so that a flood of bad commands
    # cannot push the supervisor's out before the vehicle reads them (it drops the bad ones).
    "command_queue": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 100),
    "event": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 100),
    "latched": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1),
    "diagnostics": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10),
    # User inputs (goals, jobs): volatile, so that `ros2 topic pub` (volatile by default) matches;
    # a transient-local publisher (the scheduler's word goal) matches it as well.
    "input": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10),
    # Jobs for the scheduler: every message counts (a burst of 30 kept 10 of them at depth 10).
    # A publisher's own depth bounds a burst as well: DDS drops what it overwrites unread.
    "input_queue": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1000),
    # Between region supervisors (hand-overs, replicas): reliable, volatile (a restarted region
    # is not replayed stale messages; the protocol retransmits what still matters), deep.
    "handover": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 100),
    # /clock (the clock node): reliable matches rclpy's best-effort time source and a reliable
    # `ros2 topic echo` alike; only the latest time matters.
    "clock": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1),
}


class LogThrottle:
    """``throttle(key, period)`` is True at most every ``period`` seconds per ``key``.

    rclpy's own ``throttle_duration_sec`` inspects the caller's frame on every call (about a
    millisecond): too slow for a path a flood of messages takes.
    """

    def __init__(self):
        self._last = {}

    def __call__(self, key: str, period: float) -> bool:
        now = time.monotonic()
        if now - self._last.get(key, float("-inf")) < period:
            return False
        self._last[key] = now
        return True

    def mark(self, key: str) -> None:
        """Count ``key`` as logged now (a message logged unthrottled starts its period)."""
        self._last[key] = time.monotonic()


def diagnostic_values(values: dict) -> list:
    """``diagnostic_msgs/KeyValue`` list of a status: a missing value (None) reads ``n/a``, never ``None``."""
    from diagnostic_msgs.msg import KeyValue

    return [KeyValue(key=str(k), value="n/a" if v is None else str(v)) for k, v in values.items()]


def declare(node, name, default, description, *, lo=None, hi=None):
    """Declare a parameter with a descriptor (and a range for numbers); return its value.

    rclpy refuses an override outside the range with
    ``InvalidParameterValueException``, which `main_for` reports. A double parameter
    also accepts an integer (``rate_hz:=50``, as users write it): it is stored as a double.
    The parameters are not read-only in the descriptor, so that a run-time change
    reaches the node's own on-set callback, which says why it is refused
    (see `refuse_changes`).
    """
    from rclpy.parameter import Parameter

    desc = ParameterDescriptor(description=description)
    if lo is not None:
        if isinstance(default, bool):
            raise TypeError("no range for a bool parameter")
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                            step=0.0)]
    if not isinstance(default, float):
        return node.declare_parameter(name, default, desc).value
    # A double: typed dynamically so that an integer override is accepted (rclpy checks the
    # range of a double override itself), then checked here and stored as a double.
    desc.dynamic_typing = True
    value = node.declare_parameter(name, default, desc).value
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"parameter {name}: expecting a number (double), got {value!r}")
    value = float(value)
    if lo is not None and not float(lo) <= value <= float(hi):
        raise ValueError(f"parameter {name} out of range: {value:g} is not in [{float(lo):g}, "
                         f"{float(hi):g}]")
    result = node.set_parameters([Parameter(name, Parameter.Type.DOUBLE, value)])[0]
    if not result.successful:
        raise ValueError(f"parameter {name}: {result.reason}")
    return value


def declare_settings(node, settings_class):
    """Declare every parameter of ``settings_class`` (`agv_graph_control.control.settings`) on
    ``node`` with its descriptor and range (`declare`); return the typed settings.

    A ``string[]`` parameter whose default is empty is declared by type (rclpy cannot infer
    the type of an empty list); its value is then an empty tuple when unset.
    """
    from rclpy.parameter import Parameter

    values = {}
    for spec in settings_class.specs():
        text = spec.description.replace("`", "") + (f" ({spec.unit})" if spec.unit else "")
        if spec.type_name == "string[]" and not spec.default:
            values[spec.name] = node.declare_parameter(
                spec.name, Parameter.Type.STRING_ARRAY, ParameterDescriptor(description=text)).value or ()
        else:
            default = list(spec.default) if isinstance(spec.default, tuple) else spec.default
            values[spec.name] = declare(node, spec.name, default, text, lo=spec.lo, hi=spec.hi)
    return settings_class.from_values(values)


def refuse_changes(node, apply=None, open_while=None):
    """Refuse run-time parameter changes with a reason (the parameters are read at start-up).

    Register it after the last `declare`. ``apply``, optional, maps a parameter name to
    ``f(value) -> str | None`` for the few parameters a node can change safely at run time:
    it applies the value and returns None, or returns the reason for refusing it.
    ``open_while``, optional: while ``open_while()`` is true every change is accepted (a
    managed node while unconfigured: it reads its parameters at configure, `nodes.managed`).
    """
    apply = dict(apply or {})

    def check(params):
        if open_while is not None and open_while():
            return SetParametersResult(successful=True)
        static = [p.name for p in params if p.name not in apply]
        if static:
            return SetParametersResult(
                successful=False,
                reason=f"{', '.join(static)}: read at start-up only; restart the node with the "
                "new value (--ros-args -p NAME:=VALUE)" + (
                    "" if open_while is None else ", or set it while the node is unconfigured "
                    "(ros2 lifecycle set NODE deactivate, then cleanup; configure reads it)"))
        for p in params:
            why = apply[p.name](p.value)
            if why:
                return SetParametersResult(successful=False, reason=f"{p.name}: {why}")
        return SetParametersResult(successful=True)

    node.add_on_set_parameters_callback(check)


def shutdown(node=None, executor=None, context=None) -> None:
    """End a node's ROS session: the executor, the node (its ``close()`` first), the context.

    Every argument is optional; the shared teardown of `main_for`, the monitor and the runner.
    """
    shutdown_nodes(() if node is None else (node,), executor, context)


def shutdown_nodes(nodes, executor=None, context=None) -> None:
    """`shutdown` of several nodes on one executor (the ``vehicles`` executable, the ROS benchmark):
    the executor, every node (its ``close()`` first), then the context."""
    if executor is not None:
        executor.shutdown()
    for node in nodes:
        close = getattr(node, "close", None)
        if close is not None:
            close()
        node.destroy_node()
    rclpy.try_shutdown(context=context)


def spin_nodes(executor, nodes) -> None:
    """Add ``nodes`` to ``executor`` and spin it until Ctrl-C or an external shutdown."""
    for node in nodes:
        executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass


def node_seconds(node) -> float:
    """Now for a node's logic (durations, watchdogs, timeouts, the runner's ``--duration``), in
    seconds: the node's ROS clock while it runs on simulated time (``use_sim_time`` true; 0.0
    until the first ``/clock`` arrives), else the monotonic clock (the system clock, which stamps
    the messages, may jump). Use `node_simulated` to tell which."""
    clock = node.get_clock()
    if clock.ros_time_is_active:
        return clock.now().nanoseconds * 1e-9
    return time.monotonic()


def node_simulated(node) -> bool:
    """True while ``node`` runs on simulated time (its ``use_sim_time`` parameter true)."""
    return bool(node.get_clock().ros_time_is_active)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


def state_from_message(agv_id: str, msg, graph=None):
    """The `StampedState` of a ``/agv/<id>/state`` message (``sensor_msgs/JointState``): the one parser
    of the state layout, used by every node and observer.

    With ``graph`` the state is checked (`control.stamped_state.state_from_fields`: one edge of the
    graph, a position on it, at most one velocity, a finite speed, a positive stamp; and a
    ``header.frame_id``, if any, that is ``agv_id``). Without, only
    its layout (one edge name and one position; a missing velocity reads 0), for observers that
    keep what they see (the probe, the monitors of a run): nothing in its values is checked.

    Raises
    ------
    control.stamped_state.StateError
        The message is not such a state (and with ``graph``: why not).
    """
    from agv_graph_control.control.stamped_state import StampedState, StateError, state_from_fields

    if graph is not None:
        frame = msg.header.frame_id
        if frame and frame != agv_id:
            raise StateError(f"a state on the topic of {agv_id} says it is {frame!r} (header.frame_id): a "
                             f"vehicle stamps its own id, {agv_id!r}")
        return state_from_fields(agv_id, msg.name, msg.position, msg.velocity, stamp_seconds(msg.header.stamp),
                                 graph)
    if len(msg.name) != 1 or len(msg.position) != 1:
        raise StateError(f"a state names 1 edge and 1 position; got names {list(msg.name)}, positions "
                         f"{list(msg.position)}")
    return StampedState(agv_id, msg.name[0], float(msg.position[0]),
                        float(msg.velocity[0]) if msg.velocity else 0.0, stamp_seconds(msg.header.stamp))


def held_authority(msg) -> float:
    """The stamp of the movement authority a vehicle's state says it holds (``effort[0]``; 0 for none
    or for anything else than one finite number)."""
    import math

    return float(msg.effort[0]) if len(msg.effort) == 1 and math.isfinite(msg.effort[0]) else 0.0


def plain_args(argv):
    """The arguments outside ``--ros-args ... [--]`` (without argv[0]); None if the ROS ones are bad.

    A bad ROS argument is reported on stderr with what is accepted there.
    """
    from rclpy.utilities import remove_ros_args

    try:
        return remove_ros_args(args=argv)[1:]
    except Exception as exc:  # rclpy raises its own UnknownROSArgsError / RCLError
        print(f"bad ROS argument(s) {exc}: after --ros-args give -p NAME:=VALUE, --params-file FILE, "
              "-r FROM:=TO or --log-level LEVEL (end them with -- before other options)",
              file=sys.stderr)
        return None


#: The environment variable that picks the executor of every node process (`make_executor`).
EXECUTOR_ENV = "AGV_EXECUTOR"
#: `EXECUTOR_ENV` values: rclpy's ``SingleThreadedExecutor`` (a wait set rebuilt in Python on every
#: wake-up) and ``rclpy.experimental.EventsExecutor`` (rmw event callbacks queued in C++).
EXECUTORS = ("events", "single")
#: The executor of a node process when `EXECUTOR_ENV` is unset (docs/ros.md, "Executors").
DEFAULT_EXECUTOR = "events"


def executor_kind(environ=None) -> str:
    """The executor `EXECUTOR_ENV` names (`DEFAULT_EXECUTOR` when unset or empty).

    Raises
    ------
    ValueError
        A value that is not one of `EXECUTORS` (the message names the accepted ones).
    """
    value = (os.environ if environ is None else environ).get(EXECUTOR_ENV, "").strip().lower()
    if not value:
        return DEFAULT_EXECUTOR
    if value not in EXECUTORS:
        raise ValueError(f"{EXECUTOR_ENV}={value!r}: give one of {', '.join(EXECUTORS)} "
                         f"(unset: {DEFAULT_EXECUTOR})")
    return value


def make_executor(context=None, kind: str | None = None):
    """A single-threaded executor for one node process (``kind`` None: `executor_kind`).

    Both kinds run the callbacks one at a time in the spinning thread, so a node's callbacks never
    overlap; `_spin_until` drives them with ``spin_once`` either way (``spin()`` is not used: the
    events executor's does not return on a shutdown from another thread).
    """
    kind = executor_kind() if kind is None else kind
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        # Its constructor enables faulthandler on sys.stderr, which needs a file descriptor: a
        # node run in a process whose sys.stderr is replaced (pytest's capture) reports crashes
        # on the process's own stderr instead.
        saved = sys.stderr
        try:
            try:
                saved.fileno()
            except (AttributeError, ValueError, OSError):
                if sys.__stderr__ is None:
                    kind = "single"
                else:
                    sys.stderr = sys.__stderr__
            if kind == "events":
                return EventsExecutor(context=context)
        finally:
            sys.stderr = saved
    if kind == "single":
        from rclpy.executors import SingleThreadedExecutor

        return SingleThreadedExecutor(context=context)
    raise ValueError(f"executor {kind!r}: give one of {', '.join(EXECUTORS)}")


def executor_for(node, kind: str) -> str:
    """The executor kind ``node`` runs with when ``kind`` is asked: ``single`` for a node with a guard
    condition (the VDA 5050 bridge's wake-up), which rclpy's events executor cannot wait on (it
    raises "Guard conditions not supported"); said once in the node's log."""
    if kind == "events" and list(node.guards):
        node.get_logger().info(f"{EXECUTOR_ENV}: the single-threaded executor (this node waits on a guard "
                               "condition, which the events executor does not support)")
        return "single"
    return kind


def _spin_until(executor, done, timeout: float | None) -> None:
    """Spin ``executor`` until ``done()`` or ``timeout`` seconds (None: no limit)."""
    end = None if timeout is None else time.monotonic() + timeout
    while not done() and (end is None or time.monotonic() < end):
        executor.spin_once(timeout_sec=0.05)


def halt_node(node, executor, reason: str) -> None:
    """A node's stop before it exits: ``node.halt(reason)``, then spin until ``node.halted()``.

    A node without ``halt`` just exits. The vehicle brakes to rest and publishes its
    protective stop; the supervisor commands standstill and publishes its stop reason.
    Bounded by `HALT_TIMEOUT`, then `HALT_FLUSH` more for the last messages.
    """
    halt = getattr(node, "halt", None)
    if halt is None:
        return
    halt(reason)
    halted = getattr(node, "halted", lambda: True)
    _spin_until(executor, halted, HALT_TIMEOUT)
    if not halted():
        node.get_logger().error(f"stop before exit not completed within {HALT_TIMEOUT:g} s; exiting")
    flush_end = time.monotonic() + HALT_FLUSH
    _spin_until(executor, lambda: time.monotonic() >= flush_end, None)
    _wait_acked(node, HALT_ACK_TIMEOUT)


def _wait_acked(node, timeout: float) -> None:
    """Wait (at most ``timeout`` s in all) until the subscribers have acknowledged every message
    of the node's reliable publishers (best-effort ones return at once)."""
    from rclpy.duration import Duration

    end = time.monotonic() + timeout
    for pub in list(getattr(node, "publishers", ())):
        left = end - time.monotonic()
        if left <= 0.0:
            return
        try:
            pub.wait_for_all_acked(Duration(nanoseconds=int(left * 1e9)))
        except Exception:  # a publisher already destroyed, or a middleware without acknowledgements
            continue


def _install_stop_signals(request, runner_pid):
    """SIGINT and SIGTERM ask for a stop (`HaltRequest`) instead of shutting rclpy down.

    rclpy's own handlers shut the context down from the signal, under a running executor:
    the executor then fails building its wait set (``RCLError: ... context is not valid``,
    a Traceback) and the node cannot publish its stop. `PARENT_DEATH_SIGNAL` asks for the
    stop naming the lost runner (``runner_pid``). Returns the previous handlers (empty
    outside the main thread, where handlers cannot be set).
    """
    if threading.current_thread() is not threading.main_thread():
        return {}

    def on_signal(signum, _frame):
        if signum == PARENT_DEATH_SIGNAL:
            request.request(f"runner lost: the runner (pid {runner_pid}) is gone (parent-death signal)")
        else:
            request.request(f"{signal.Signals(signum).name} received")

    sigs = (signal.SIGINT, signal.SIGTERM) + ((PARENT_DEATH_SIGNAL,) if runner_pid is not None else ())
    return {s: signal.signal(s, on_signal) for s in sigs}


def main_for(node_class, description: str, argv=None) -> int:
    """Run one node: ``--help`` text, ROS arguments, clean stop and exit, clear start-up errors.

    Ctrl-C (SIGINT), SIGTERM and the death of the runner that started the node all end it
    the same way: the node's stop (`halt_node`: a vehicle brakes to rest and reports a
    protective stop with the reason), then the ordered shutdown (executor, node, context).
    Returns the exit code: 0 after a clean shutdown, 2 for a bad parameter or
    argument (the message says which and what is allowed).
    """
    from rclpy.exceptions import (InvalidParameterTypeException, InvalidParameterValueException,
                                  ParameterException)
    from rclpy.signals import SignalHandlerOptions

    argv = list(sys.argv if argv is None else argv)
    plain = plain_args(argv)
    if plain is None:
        return 2
    if any(a in ("-h", "--help") for a in plain):
        print(description)
        return 0
    if plain:
        print(f"unexpected argument(s) {' '.join(plain)}; give parameters as "
              "--ros-args -p NAME:=VALUE or --ros-args --params-file FILE (see --help)",
              file=sys.stderr)
        return 2
    try:
        kind = executor_kind()
    except ValueError as exc:
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    try:
        # No rclpy signal handlers: Ctrl-C before the node runs is a KeyboardInterrupt, after
        # it a stop request (`_install_stop_signals`).
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # malformed --ros-args (bad params file, bad remap)
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    node = None
    executor = None
    saved = {}
    code = 0
    try:
        try:
            node = node_class()
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        except (ValueError, TypeError, OSError, RecursionError, InvalidParameterValueException,
                InvalidParameterTypeException, ParameterException) as exc:
            hint = ""
            if "of type 'BOOL'" in str(exc) and "expecting type 'STRING'" in str(exc):
                hint = (" (YAML reads y, n, yes, no, on, off, true, false as booleans: quote the "
                        "value, e.g. -p agv_id:=\"'y'\")")
            print(f"{node_class.__name__}: refused to start: {exc}{hint}", file=sys.stderr)
            return 2
        # Started: from here on an exception is a bug of a callback, reported as such (the
        # nodes turn the errors they expect into refusals or protective stops themselves).
        # The objects built so far live as long as the process: moving them out of the
        # collector's reach keeps its pauses (a latency spike in a control loop) short.
        gc.collect()
        gc.freeze()
        request = HaltRequest()
        if hasattr(node, "bind_exit"):  # a managed node: its lifecycle shutdown ends the process
            node.bind_exit(request.request)
        saved = _install_stop_signals(request, os.environ.get(RUNNER_PID_ENV))
        watch_runner(request.request, node.get_logger().warning)
        executor = make_executor(kind=executor_for(node, kind))
        executor.add_node(node)
        # A control node's process runs SCHED_FIFO from here on, best effort (`nodes.realtime`).
        apply_for_nodes([node])
        try:
            _spin_until(executor, request.is_set, None)
            if request.reason is not None:
                node.get_logger().warning(f"stopping: {request.reason}")
                halt_node(node, executor, request.reason)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    finally:
        for s, h in saved.items():
            signal.signal(s, h)
        shutdown(node, executor)
    return code
