"""The simulated VDA 5050 AGV as a process: `agv vda5050 agv`, and what `agv run` starts for a
``vda5050agv_<id>`` section (``python -m agv_graph_control.nodes.vda5050_agv ...``).

Not a ROS node: the package's vehicle kinematics behind MQTT (`vda5050.agv`, `vda5050.mqtt`). It
lives beside the runner that starts it, so that nothing below the CLI starts the CLI.
"""

from __future__ import annotations

import argparse
import os
import sys


def add_common_arguments(p) -> None:
    """Broker, graph and topic options shared with `agv vda5050 bridge` (defaults: the bridge's settings)."""
    from agv_graph_control.vda5050.settings import Vda5050BridgeSettings as B

    p.add_argument("--host", default=B.broker_host, help="MQTT broker host (default %(default)s)")
    p.add_argument("--port", type=int, default=B.broker_port, help="MQTT broker port (default %(default)s)")
    p.add_argument("--graph", default=B.graph, help="'Y' or a graph YAML path (default %(default)s)")
    p.add_argument("--manufacturer", default=B.manufacturer, help="VDA 5050 manufacturer (default %(default)s)")
    p.add_argument("--interface", default=B.interface_name, help="first topic level (default %(default)s)")


def add_arguments(agv) -> None:
    """The options of `agv vda5050 agv` (defaults: `vda5050.settings.Vda5050AgvSettings`)."""
    from agv_graph_control.vda5050.settings import Vda5050AgvSettings as A

    agv.add_argument("--serial", required=True, help="serialNumber (use the supervisor's AGV id, e.g. x)")
    agv.add_argument("--edge", default=A.initial_edge, help="start edge (default %(default)s)")
    agv.add_argument("--position", type=float, default=A.initial_position,
                     help="start distance from the edge's tail (default %(default)s)")
    agv.add_argument("--max-speed", dest="max_speed", type=float, default=A.max_speed,
                     help="speed limit (default %(default)s)")
    agv.add_argument("--deceleration", type=float, default=A.deceleration,
                     help="braking deceleration (default %(default)s: stop from max speed within 1/16)")
    agv.add_argument("--rate-hz", dest="rate_hz", type=float, default=A.rate_hz,
                     help="state rate (default %(default)s)")
    agv.add_argument("--map-id", dest="map_id", default="", help="mapId (default: the graph's name)")
    agv.add_argument("--duration", type=float, default=None, help="seconds to run (default: until Ctrl-C)")
    add_common_arguments(agv)


def run(args) -> int:
    """Run the simulated AGV until Ctrl-C, ``--duration`` or the runner's end; 2 on bad options."""
    from agv_graph_control.control.movement_authority import default_deceleration
    from agv_graph_control.graph import load_graph
    from agv_graph_control.vda5050.agv import SimulatedAgv
    from agv_graph_control.vda5050.mqtt import run_agv
    from agv_graph_control.vda5050.protocol import topic_name

    from agv_graph_control.vda5050.settings import Vda5050AgvSettings, Vda5050BridgeSettings

    # The ranges of its settings (docs/vda5050.md), as the nodes' parameters are checked: a NaN or a
    # negative deceleration made an AGV that never moved, or moved to NaN, under a run that said ok.
    # The AGV's own ranges; only the broker's port is the bridge's setting (the AGV's win where both have one).
    ranges = {sp.name: sp for sp in (*Vda5050BridgeSettings.specs(), *Vda5050AgvSettings.specs())}
    options = {"max_speed": ("--max-speed", args.max_speed), "deceleration": ("--deceleration", args.deceleration),
               "rate_hz": ("--rate-hz", args.rate_hz), "initial_position": ("--position", args.position),
               "broker_port": ("--port", args.port)}
    for name, (flag, v) in options.items():
        try:
            ranges[name].check(v)
        except ValueError as exc:
            print(f"agv vda5050 agv: error: {flag} {v:g}: {exc}", file=sys.stderr)
            return 2
    try:
        graph = load_graph(args.graph)
        edge, position = graph.check_position(args.edge, args.position)
        topic_name(args.interface, args.manufacturer, args.serial, "state")
    except (OSError, ValueError) as exc:
        print(f"agv vda5050 agv: error: {exc}", file=sys.stderr)
        return 2
    decel = args.deceleration or default_deceleration(args.max_speed)
    if os.environ.get("AGV_RUNNER_PID"):  # started by `agv run`: end with it, however it ends
        from agv_graph_control.nodes.common import watch_runner

        watch_runner(lambda text: print(text, flush=True))
    try:
        agv = SimulatedAgv(graph, args.manufacturer, args.serial, edge, position, args.max_speed, decel,
                           args.map_id or graph.name or "graph")
    except ValueError as exc:
        print(f"agv vda5050 agv: error: {exc}", file=sys.stderr)
        return 2
    return run_agv(agv, args.host, args.port, args.rate_hz, args.interface, duration=args.duration,
                   log=lambda text: print(text, flush=True))


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(prog="agv vda5050 agv", description="a simulated VDA 5050 AGV")
    add_arguments(parser)
    return run(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
