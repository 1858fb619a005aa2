"""Shared rclpy plumbing of the nodes: QoS profiles, parameters, ``main``."""

from __future__ import annotations

import sys

import rclpy
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def _profile(reliability, durability, depth):
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=reliability, durability=durability)


#: Named QoS profiles (see agv_graph_control.nodes.topics).
QOS = {
    "sensor": _profile(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 5),
    "command": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 1),
    "event": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 100),
    "latched": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1),
    "diagnostics": _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10),
}


def declare(node, name, default, description, *, lo=None, hi=None, read_only=True):
    """Declare a parameter with a descriptor (and a range for numbers); return its value.

    rclpy refuses an override outside the range with
    ``InvalidParameterValueException``, which `main` reports.
    """
    desc = ParameterDescriptor(description=description, read_only=read_only)
    if isinstance(default, float):
        # Accept an integer for a double parameter (rate_hz:=50), as users write it.
        from rclpy.parameter import Parameter

        given = node._parameter_overrides.get(name)
        if given is not None and given.type_ == Parameter.Type.INTEGER:
            node._parameter_overrides[name] = Parameter(name, Parameter.Type.DOUBLE, float(given.value))
    if lo is not None:
        if isinstance(default, bool):
            raise TypeError("no range for a bool parameter")
        if isinstance(default, int):
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=0)]
        else:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi),
                                                            step=0.0)]
    return node.declare_parameter(name, default, desc).value


def refuse_changes(node):
    """Refuse every run-time parameter change with a reason (all parameters are static)."""
    def check(params):
        names = ", ".join(p.name for p in params)
        return SetParametersResult(successful=False,
                                   reason=f"{names}: read at start-up only; restart the node "
                                   "with the new value (--ros-args -p NAME:=VALUE)")
    node.add_on_set_parameters_callback(check)


def stamp_seconds(stamp) -> float:
    """A builtin_interfaces/Time as float seconds."""
    return stamp.sec + stamp.nanosec * 1e-9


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


def main_for(node_class, description: str, argv=None) -> int:
    """Run one node: ``--help`` text, ROS arguments, clean Ctrl-C, clear start-up errors.

    Returns the exit code: 0 after a clean shutdown, 2 for a bad parameter or
    argument (the message says which and what is allowed).
    """
    from rclpy.exceptions import InvalidParameterTypeException, InvalidParameterValueException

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
        rclpy.init(args=argv)
    except Exception as exc:  # malformed --ros-args (bad params file, bad remap)
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    node = None
    code = 0
    try:
        node = node_class()
        # rclpy.experimental.EventsExecutor (Jazzy 7.1.6) would be cheaper per callback, but
        # it never ran these nodes' timers and spun at 50 % CPU here: the plain executor it is.
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ValueError, InvalidParameterValueException, InvalidParameterTypeException) as exc:
        hint = ""
        if "of type 'BOOL'" in str(exc) and "expecting type 'STRING'" in str(exc):
            hint = (" (YAML reads y, n, yes, no, on, off, true, false as booleans: quote the value, "
                    "e.g. -p agv_id:=\"'y'\")")
        print(f"{node_class.__name__}: refused to start: {exc}{hint}", file=sys.stderr)
        code = 2
    finally:
        if node is not None:
            close = getattr(node, "close", None)
            if close is not None:
                close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code
