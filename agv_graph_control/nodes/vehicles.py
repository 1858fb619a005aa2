"""The ``vehicles`` executable: several vehicle nodes in one process, on one executor.

For large fleets on few cores (``agv run --vehicles-per-process K``): each AGV is still its
own `VehicleNode` (its own name, parameters, topics, state file and protective stop),
but K of them share one Python process and one executor instead of K processes, and one
subscription per peer state topic (`agv_graph_control.nodes.peer_hub`, node ``<first NAME>_peers``):
each state message is received and parsed once per process, not once per vehicle node.

The executor is the one every node process spins (`common.make_executor`, ``AGV_EXECUTOR``:
rclpy's events executor by default, ``single`` the single-threaded one). It was rclpy's
``MultiThreadedExecutor``, which rebuilt its wait set of every entity of the K + 1 nodes in
Python on each wake-up and handed each callback to a thread pool: about half of the process's
CPU at 32 AGVs, 8 per process (docs/fleet.md), for no parallelism (one interpreter lock). The
callbacks of the process now run one at a time, as those of one vehicle process always did.

usage: python -m agv_graph_control.nodes.vehicles --nodes NAME[,NAME...] --ros-args --params-file FILE

Each NAME is a node name; its parameters are the section NAME of the params file (and
``/**``), exactly as for ``vehicle --ros-args -r __node:=NAME --params-file FILE``.

Stopping is as for one vehicle (`common.main_for`): Ctrl-C, SIGTERM or the runner's death brakes
every vehicle to rest, then the process exits 0. A lifecycle shutdown of one vehicle
(``ros2 lifecycle set /NAME shutdown``) brakes that one to rest and leaves it finalized (its
state still published, commands ignored) while the others run; the shutdown of the last one
ends the process, cleanly, as a standalone vehicle's does.
"""

from __future__ import annotations

import gc
import os
import sys

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.signals import SignalHandlerOptions

from agv_graph_control.nodes.common import (HaltRequest, _install_stop_signals, _spin_until, executor_kind,
                                            halt_node, make_executor, plain_args, restore_signals, shutdown_nodes,
                                            watch_runner)
from agv_graph_control.nodes.realtime import apply_for_nodes
from agv_graph_control.process_client import RUNNER_PID_ENV
from agv_graph_control.nodes.topics import check_agv_id


def _wait_for_callbacks(executor) -> None:
    """Wait for the callbacks still running on the executor's threads (a multi-threaded executor;
    the others run them in the spinning thread), before ``executor.shutdown()`` destroys its guard
    conditions and the nodes are destroyed.

    rclpy 7.1's ``Executor.shutdown`` does not wait for them (its wait is skipped once it has
    marked itself shut down), and a callback that then meets a destroyed entity leaves "The
    following exception was never retrieved: cannot use Destroyable because destruction was
    requested" at the end of the log.
    """
    pool = getattr(executor, "_executor", None)  # MultiThreadedExecutor's ThreadPoolExecutor
    if pool is not None:
        pool.shutdown(wait=True)


def main(args=None) -> int:
    """Entry point: exit 0 after a clean shutdown, 2 for bad arguments or a vehicle refusing to start."""
    from agv_graph_control.nodes.peer_hub import PeerHub
    from agv_graph_control.nodes.vehicle import VehicleNode

    argv = list(sys.argv if args is None else args)
    plain = plain_args(argv)
    if plain is None:
        return 2
    if any(a in ("-h", "--help") for a in plain):
        print(__doc__)
        return 0
    if len(plain) != 2 or plain[0] != "--nodes" or not plain[1]:
        print(f"vehicles: give --nodes NAME[,NAME...] before --ros-args, got {plain}", file=sys.stderr)
        return 2
    names = plain[1].split(",")
    try:
        for n in names:
            check_agv_id(n)
    except ValueError as exc:
        print(f"vehicles: node name: {exc}", file=sys.stderr)
        return 2
    try:
        kind = executor_kind()
    except ValueError as exc:
        print(f"vehicles: cannot start: {exc}", file=sys.stderr)
        return 2
    try:
        # No rclpy signal handlers: Ctrl-C is a stop request (every vehicle brakes), as in main_for.
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # malformed --ros-args
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    nodes = []
    executor = None
    hub = None
    saved = {}
    try:
        try:
            hub = PeerHub(f"{names[0]}_peers")
            for n in names:
                nodes.append(VehicleNode(cli_args=["--ros-args", "-r", f"__node:={n}"], peer_hub=hub))
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        except Exception as exc:  # a parameter refused (the message says which)
            print(f"vehicles: {names[len(nodes)]} refused to start: {exc}", file=sys.stderr)
            return 2
        gc.collect()
        gc.freeze()
        request = HaltRequest()
        finalized: set = set()

        def on_shutdown(node):
            def end(reason: str) -> None:  # a lifecycle shutdown (from the node's service callback)
                finalized.add(node.get_name())
                last = len(finalized) == len(nodes)
                node.halt(reason, exiting=last)  # it brakes to rest on the executor, finalized
                if last:
                    request.request(f"{reason}, the last vehicle of this process")
            return end

        for node in nodes:
            node.bind_exit(on_shutdown(node))
        saved = _install_stop_signals(request, os.environ.get(RUNNER_PID_ENV))
        watch_runner(request.request, nodes[0].get_logger().warning)
        executor = make_executor(kind=kind)
        executor.add_node(hub)
        for node in nodes:
            executor.add_node(node)
        apply_for_nodes(nodes)  # SCHED_FIFO at the highest realtime_priority of its vehicles, best effort
        try:
            _spin_until(executor, request.is_set, None)
            if request.reason is not None:
                nodes[0].get_logger().warning(f"stopping {len(nodes)} vehicles: {request.reason}")
                for node in nodes:  # all brake at once, on the executor
                    node.halt(request.reason)
                for node in nodes:
                    halt_node(node, executor, request.reason)
        except (KeyboardInterrupt, ExternalShutdownException):
            pass
    finally:
        restore_signals(saved)
        if executor is not None:
            _wait_for_callbacks(executor)
        shutdown_nodes(nodes + ([hub] if hub is not None else []), executor)
    return 0


if __name__ == "__main__":
    sys.exit(main())
