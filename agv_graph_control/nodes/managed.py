"""Managed (lifecycle) nodes: the shared state machine of the vehicle and the supervisor.

A `ManagedNode` is an ``rclpy.lifecycle.LifecycleNode`` (REP 2002 / design article "Managed
nodes"): it offers the standard services ``/NODE/change_state``, ``/NODE/get_state``,
``/NODE/get_available_states``, ``/NODE/get_available_transitions`` and the topic
``/NODE/transition_event``, so ``ros2 lifecycle set NODE configure`` drives it like any managed
node of ROS 2. Its life:

* construction declares the parameters (descriptors and ranges) and nothing else;
* **configure** reads them (`read_settings`) and builds everything (the subclass's
  ``configure()``: graph, publishers, subscriptions, timers); a bad value is a FAILURE with the
  reason in the log, the node stays unconfigured, and its parameters can be changed and the
  transition tried again (parameters change only while unconfigured);
* **activate** / **deactivate**: ``activate()`` / ``deactivate()`` of the subclass (a vehicle
  takes commands / brakes to rest and ignores them; the supervisor controls / commands every
  vehicle to stand still);
* **cleanup**: ``release()``, then every publisher, subscription and timer made since
  configure is destroyed: back to unconfigured;
* **shutdown** (from any state): the node asks its process to end; `common.main_for` then
  makes its usual stop before exit (a vehicle brakes to rest).

With the parameter ``autostart`` (default true) the node configures and activates itself at
start (a node whose activation waits for something, `ManagedNode.activates_at_start` false,
activates itself once it has it), as before it was managed (the runner and the launch files rely on it); a configure error
then refuses the start (exit 2, the reason on stderr). With ``autostart: false`` it waits
unconfigured for ``ros2 lifecycle set`` or a manager.
"""

from __future__ import annotations

import traceback

from rclpy.exceptions import ParameterUninitializedException
from rclpy.lifecycle import LifecycleNode, LifecycleState, TransitionCallbackReturn

from agv_graph_control.nodes.common import declare_settings, node_seconds, refuse_changes


def read_settings(node, settings_class):
    """The typed settings from the node's current parameter values (at configure).

    A double changed (while unconfigured) to an integer is taken as a double; anything else
    that is not a number raises ValueError, as do values outside a range (the settings' own checks).
    """
    values = {}
    for spec in settings_class.specs():
        try:
            v = node.get_parameter(spec.name).value
        except ParameterUninitializedException:  # a string[] declared by type and never set
            v = ()
        if spec.type_name == "double":
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise ValueError(f"parameter {spec.name}: expecting a number (double), got {v!r}")
            v = float(v)
        values[spec.name] = v
    return settings_class.from_values(values)


class ManagedNode(LifecycleNode):
    """Base of the managed nodes: ``settings_class`` names the parameters (with ``autostart``).

    Subclasses implement ``configure()`` (read ``self.settings``, build everything; raise
    ValueError, TypeError or OSError to refuse), and may implement ``activate()`` (return a
    reason to refuse, or None), ``deactivate()`` and ``release()`` (free what ``configure()``
    took beside ROS entities, e.g. a file lock).
    """

    #: With ``autostart``: activate right after the configure at start. False: the subclass
    #: activates itself (``trigger_activate``) once it has what activation needs (the VDA 5050
    #: bridge: its broker, reached asynchronously), staying inactive until then.
    activates_at_start = True

    def __init__(self, node_name: str, settings_class, **kwargs):
        super().__init__(node_name, **kwargs)
        self.settings_class = settings_class
        self.settings = declare_settings(self, settings_class)
        self.configured = False
        self.active = False
        self._exit = None           # set by main_for: asks the process to end (lifecycle shutdown)
        self._configure_error = None
        self._autostarting = bool(self.settings.autostart)
        refuse_changes(self, open_while=lambda: not self.configured)
        if self._autostarting:
            if self.trigger_configure() != TransitionCallbackReturn.SUCCESS:
                raise self._configure_error or ValueError("configure failed")
            if self.activates_at_start and self.trigger_activate() != TransitionCallbackReturn.SUCCESS:
                raise ValueError("activate failed: " + str(self._configure_error))
            self._autostarting = False

    @property
    def lifecycle_state(self) -> str:
        """The label of the current lifecycle state (``unconfigured``, ``inactive``, ``active``...)."""
        return self._state_machine.current_state[1]

    def seconds(self) -> float:
        """Now for the node's logic (durations, watchdogs, integration), in seconds: the node clock
        while it runs on simulated time (``use_sim_time`` and a ``/clock``), else the monotonic clock
        (the system clock, which stamps the messages, may jump)."""
        return node_seconds(self)

    def bind_exit(self, request) -> None:
        """``request(reason)`` ends the process (`common.main_for` binds its stop request)."""
        self._exit = request

    # ---------------------------------------------------------------- subclass hooks
    def activate(self) -> str | None:
        return None

    def deactivate(self) -> None:
        return None

    def release(self) -> None:
        return None

    # ---------------------------------------------------------------- transitions
    def _entities(self) -> set:
        return {*self.publishers, *self.subscriptions, *self.timers}

    def on_configure(self, state: LifecycleState) -> TransitionCallbackReturn:
        self._before = self._entities()
        try:
            self.settings = read_settings(self, self.settings_class)
            self.configure()
        except Exception as exc:  # noqa: BLE001 - rclpy would turn it into a silent ERROR transition
            self._configure_error = exc
            if self._autostarting and isinstance(exc, (ValueError, TypeError, OSError, RecursionError)):
                pass  # main_for reports it: refused to start
            elif isinstance(exc, (ValueError, TypeError, OSError, RecursionError)):
                self.get_logger().error(f"configure failed: {exc}; still unconfigured (fix the parameter "
                                        "with ros2 param set, then configure again)")
            else:  # a bug, not a refusal: the traceback
                self.get_logger().error("configure failed:\n" + traceback.format_exc())
            self._destroy_new()
            try:
                self.release()
            except Exception:  # noqa: BLE001 - a release after a partial configure
                pass
            return TransitionCallbackReturn.FAILURE
        self._configure_error = None
        self.configured = True
        if not self._autostarting:
            self.get_logger().info("configured (inactive): activate to run")
        return TransitionCallbackReturn.SUCCESS

    def on_activate(self, state: LifecycleState) -> TransitionCallbackReturn:
        why = self.activate()
        if why:
            self._configure_error = why
            self.get_logger().error(f"activate refused: {why}")
            return TransitionCallbackReturn.FAILURE
        self.active = True
        if not self._autostarting:
            self.get_logger().info("active")
        return super().on_activate(state)

    def on_deactivate(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.active = False
        self.deactivate()
        self.get_logger().info("inactive")
        return super().on_deactivate(state)

    def on_cleanup(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.release()
        self._destroy_new()
        self.configured = False
        self.get_logger().info("cleaned up (unconfigured)")
        return TransitionCallbackReturn.SUCCESS

    def on_shutdown(self, state: LifecycleState) -> TransitionCallbackReturn:
        self.get_logger().info(f"shutdown from {state.label}")
        if self._exit is not None:
            self._exit(f"lifecycle shutdown (from {state.label})")
        elif self.active:  # no process to end (several nodes in one): finalized, it holds still
            self.active = False
            self.deactivate()
        return TransitionCallbackReturn.SUCCESS

    def _destroy_new(self) -> None:
        before = getattr(self, "_before", set())
        for e in self._entities() - before:
            if e in set(self.publishers):
                self.destroy_publisher(e)
            elif e in set(self.subscriptions):
                self.destroy_subscription(e)
            else:
                self.destroy_timer(e)
