"""The ``composed`` executable: the vehicles and the supervisor of a run as nodes of one process.

``agv run --compose`` (docs/ros.md, "Executors and composition"): every node keeps its own name,
parameters (its section of the params file), topics, lifecycle and protective stop, but all of
them share one Python process, one ROS context and one events executor, so a state and its
command pass between nodes of one participant instead of between processes (the round trip is
the shortest this package has: issue 17, "2 ms loops").

usage: python -m agv_graph_control.nodes.composed --nodes KIND:NAME[,KIND:NAME...] --ros-args [--params-file FILE] [-r __ns:=/NS]

KIND is ``vehicle`` or ``supervisor``. Ctrl-C (SIGINT), SIGTERM and the death of the runner end it
as `common.main_for` ends one node: every node makes its stop (each vehicle brakes to rest and
publishes its protective stop, the supervisor commands standstill), then the shutdown. An
exception in any node's callback (a bug) is logged with its traceback and makes the same stop
of every node, then exit 1: a vehicle still protects itself when the supervisor of its process
fails. What composition cannot survive is the end of the process itself (SIGKILL, a crash of the
interpreter): then every node of it is gone at once, which is why the runner keeps one process per
node by default.
"""

from __future__ import annotations

import gc
import os
import sys
import time
import traceback

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from agv_graph_control.nodes.common import (HALT_ACK_TIMEOUT, HALT_FLUSH, HALT_TIMEOUT, HaltRequest, _install_stop_signals,
                                            _wait_acked, executor_for, executor_kind, make_executor, plain_args,
                                            restore_signals, shutdown_nodes, watch_runner)
from agv_graph_control.nodes.realtime import apply_for_nodes
from agv_graph_control.process_client import RUNNER_PID_ENV

#: The node kinds one composed process hosts.
KINDS = ("vehicle", "supervisor")


def _node_class(kind: str):
    if kind == "vehicle":
        from agv_graph_control.nodes.vehicle import VehicleNode

        return VehicleNode
    from agv_graph_control.nodes.supervisor import SupervisorNode

    return SupervisorNode


def parse_nodes(text: str) -> list[tuple[str, str]]:
    """``[(kind, name)]`` of ``--nodes vehicle:vehicle_x,supervisor:supervisor``.

    Raises
    ------
    ValueError
        An entry that is not ``KIND:NAME`` with a kind of `KINDS`, or a name given twice.
    """
    out = []
    for entry in text.split(","):
        kind, sep, name = entry.strip().partition(":")
        if not sep or kind not in KINDS or not name:
            raise ValueError(f"--nodes entry {entry!r}: give KIND:NAME with KIND one of {', '.join(KINDS)} "
                             "(e.g. vehicle:vehicle_x)")
        out.append((kind, name))
    names = [n for _, n in out]
    if len(set(names)) != len(names):
        raise ValueError(f"--nodes {text!r}: every node name once")
    return out


def _spin_tolerant(executor, done, timeout: float, log) -> int:
    """Spin until ``done()`` or ``timeout`` s; a callback's exception is logged (the first one with
    its traceback), the spin goes on: the stop of the nodes that still work must not be cut short
    by the one that failed. Returns the number of callback errors."""
    end = time.monotonic() + timeout
    errors = 0
    while not done() and time.monotonic() < end:
        try:
            executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            break
        except Exception:  # noqa: BLE001 - a node's bug; the others stop regardless
            errors += 1
            if errors == 1:
                log("callback error during the stop (the stop goes on):\n" + traceback.format_exc())
    if errors > 1:
        log(f"{errors} callback errors during the stop")
    return errors


def halt_nodes(nodes, executor, reason: str) -> bool:
    """Every node's stop before the process exits (`common.halt_node` for several nodes at once).

    All nodes are told at once (``halt(reason)``), then spun until every one is ``halted()``
    (bounded by `HALT_TIMEOUT`), for `HALT_FLUSH` more, and their reliable messages acknowledged.
    Returns True if every node completed its stop.
    """
    log = nodes[0].get_logger().error if nodes else print
    for n in nodes:
        try:
            n.halt(reason)
        except Exception:  # noqa: BLE001 - one node's failed halt must not skip the others'
            log(f"{n.get_name()}: halt failed:\n" + traceback.format_exc())

    def all_halted():
        return all(n.halted() for n in nodes)

    _spin_tolerant(executor, all_halted, HALT_TIMEOUT, log)
    ok = all_halted()
    if not ok:
        late = [n.get_name() for n in nodes if not n.halted()]
        log(f"stop before exit not completed within {HALT_TIMEOUT:g} s by {', '.join(late)}; exiting")
    _spin_tolerant(executor, lambda: False, HALT_FLUSH, log)
    end = time.monotonic() + HALT_ACK_TIMEOUT
    for n in nodes:
        _wait_acked(n, max(0.0, end - time.monotonic()))
    return ok


def main(args=None) -> int:
    """Entry point: 0 after a clean shutdown, 1 after a callback error (every node stopped first),
    2 for bad arguments or a node refusing to start."""
    argv = list(sys.argv if args is None else args)
    plain = plain_args(argv)
    if plain is None:
        return 2
    if any(a in ("-h", "--help") for a in plain):
        print(__doc__)
        return 0
    if len(plain) != 2 or plain[0] != "--nodes":
        print(f"composed: give --nodes KIND:NAME[,KIND:NAME...] before --ros-args, got {plain}", file=sys.stderr)
        return 2
    try:
        specs = parse_nodes(plain[1])
        kind = executor_kind()
    except ValueError as exc:
        print(f"composed: {exc}", file=sys.stderr)
        return 2
    try:
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # malformed --ros-args
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    nodes, executor, saved, code = [], None, {}, 0
    try:
        for k, name in specs:
            try:
                nodes.append(_node_class(k)(cli_args=["--ros-args", "-r", f"__node:={name}"]))
            except (KeyboardInterrupt, ExternalShutdownException):
                return 0
            except Exception as exc:  # a parameter refused (the message says which)
                print(f"composed: {name} refused to start: {exc}", file=sys.stderr)
                return 2
        gc.collect()
        gc.freeze()  # as main_for: the start-up objects out of the collector's reach
        request = HaltRequest()
        # A lifecycle shutdown of one node finalizes that node only (`ManagedNode.on_shutdown`
        # without a bound exit), not the process of the others.
        saved = _install_stop_signals(request, os.environ.get(RUNNER_PID_ENV))
        watch_runner(request.request, nodes[0].get_logger().warning)
        kinds = {executor_for(n, kind) for n in nodes}
        executor = make_executor(kind="single" if "single" in kinds else kind)
        for n in nodes:
            executor.add_node(n)
        apply_for_nodes(nodes)  # SCHED_FIFO at the highest realtime_priority of its nodes, best effort
        nodes[0].get_logger().info(f"composed: {', '.join(n.get_name() for n in nodes)} in process "
                                   f"{os.getpid()}, one {kind} executor")
        try:
            while not request.is_set():
                executor.spin_once(timeout_sec=0.05)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
        except Exception:  # noqa: BLE001 - a node's bug: every node stops, then exit 1
            nodes[0].get_logger().error("callback error, stopping every node of this process:\n"
                                        + traceback.format_exc())
            request.request("callback error in a composed node")
            code = 1
        if request.reason is not None and rclpy.ok():
            nodes[0].get_logger().warning(f"stopping: {request.reason}")
            halt_nodes(nodes, executor, request.reason)
    finally:
        restore_signals(saved)
        shutdown_nodes(nodes, executor)  # the vehicle's close() saves its position, frees its state file
    return code


if __name__ == "__main__":
    sys.exit(main())
