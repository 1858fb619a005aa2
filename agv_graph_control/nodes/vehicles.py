"""The ``vehicles`` executable: several vehicle nodes in one process, on a multi-threaded executor.

For large fleets on few cores (``agv run --vehicles-per-process K``): each AGV is still its
own `VehicleNode` (its own name, parameters, topics, state file and protective stop),
but K of them share one Python process and one executor instead of K processes.

usage: python -m agv_graph_control.nodes.vehicles --nodes NAME[,NAME...] --ros-args --params-file FILE

Each NAME is a node name; its parameters are the section NAME of the params file (and
``/**``), exactly as for ``vehicle --ros-args -r __node:=NAME --params-file FILE``.
"""

from __future__ import annotations

import gc
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, MultiThreadedExecutor

from agv_graph_control.nodes.common import plain_args, shutdown_nodes, spin_nodes, watch_runner
from agv_graph_control.nodes.topics import check_agv_id


def main(args=None) -> int:
    """Entry point: exit 0 after a clean shutdown, 2 for bad arguments or a vehicle refusing to start."""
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
        rclpy.init(args=argv)
    except Exception as exc:  # malformed --ros-args
        print(f"cannot start: {exc}", file=sys.stderr)
        return 2
    nodes = []
    executor = None
    try:
        try:
            for n in names:
                nodes.append(VehicleNode(cli_args=["--ros-args", "-r", f"__node:={n}"]))
        except (KeyboardInterrupt, ExternalShutdownException):
            return 0
        except Exception as exc:  # a parameter refused (the message says which)
            print(f"vehicles: {names[len(nodes)]} refused to start: {exc}", file=sys.stderr)
            return 2
        gc.collect()
        gc.freeze()
        watch_runner(nodes[0].get_logger().warning)
        executor = MultiThreadedExecutor(num_threads=min(4, max(2, len(nodes))))
        spin_nodes(executor, nodes)
    finally:
        shutdown_nodes(nodes, executor)
    return 0


if __name__ == "__main__":
    sys.exit(main())
