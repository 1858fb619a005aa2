"""``agv vda5050 {agv,bridge,broker}``: a simulated VDA 5050 AGV, the bridge node, a loopback broker.

docs/vda5050.md: the mapping between movement authorities and VDA 5050 orders, and how to
connect a real AGV.
"""

from __future__ import annotations

import sys


def _agv(args) -> int:
    from agv_graph_control.nodes.vda5050_agv import run

    return run(args)


def _bridge(args) -> int:
    try:
        from agv_graph_control.nodes.vda5050_bridge import main
    except ImportError as exc:
        print(f"agv vda5050 bridge: error: needs ROS 2 (rclpy): {exc}; use the project's .venv (make venv)",
              file=sys.stderr)
        return 2
    from agv_graph_control.process_client import ros_parameter

    twice = sorted({a for a in args.agv_ids if args.agv_ids.count(a) > 1})
    if twice:
        print(f"agv vda5050 bridge: error: --agv-ids names {', '.join(twice)} twice: give each AGV once",
              file=sys.stderr)
        return 2
    if args.serial_numbers and len(set(args.serial_numbers)) != len(args.serial_numbers):
        print("agv vda5050 bridge: error: --serial-numbers repeats a serial number: two AGVs cannot share one",
              file=sys.stderr)
        return 2
    from agv_graph_control.vda5050.protocol import topic_name

    try:
        for serial in args.serial_numbers or args.agv_ids:
            topic_name(args.interface, args.manufacturer, serial, "state")
    except ValueError as exc:
        print(f"agv vda5050 bridge: error: {exc}", file=sys.stderr)
        return 2
    params = {"agv_ids": list(args.agv_ids), "broker_host": args.host, "broker_port": args.port,
              "graph": args.graph, "manufacturer": args.manufacturer, "interface_name": args.interface,
              "lead_time": args.lead_time, "map_id": args.map_id, "max_speed": args.max_speed,
              "deceleration": args.deceleration, "rate_hz": args.rate_hz, "autostart": args.autostart}
    if args.serial_numbers:
        params["serial_numbers"] = list(args.serial_numbers)
    argv = ["vda5050_bridge", "--ros-args"]
    for k, v in params.items():
        argv += ["-p", f"{k}:={ros_parameter(v)}"]
    return main(argv)


def _broker(args) -> int:
    import signal
    import tempfile
    import time

    from agv_graph_control.vda5050.broker import Broker

    try:
        broker = Broker(args.folder or tempfile.mkdtemp(prefix="agv-mosquitto-"), args.port).start()
    except (FileNotFoundError, RuntimeError, TimeoutError) as exc:
        print(f"agv vda5050 broker: error: {exc}", file=sys.stderr)
        return 2
    print(f"mosquitto on 127.0.0.1:{broker.port} (config {broker.config}); Ctrl-C ends it", flush=True)
    stop = {"now": False}
    old = signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    try:
        while not stop["now"] and broker.proc.alive():
            time.sleep(0.2)
    except KeyboardInterrupt:
        pass
    finally:
        broker.stop()
        signal.signal(signal.SIGTERM, old)
    return 0


def _common(p) -> None:
    from agv_graph_control.nodes.vda5050_agv import add_common_arguments

    add_common_arguments(p)


def register(subparsers) -> None:
    parser = subparsers.add_parser(
        "vda5050", help="VDA 5050 (2.x): a simulated AGV, the bridge to the supervisor, a loopback broker",
        description="Drive VDA 5050 AGVs with the traffic controller: `agv vda5050 broker` starts mosquitto "
        "on a loopback port, `agv vda5050 agv` a simulated AGV (the package's vehicle kinematics behind "
        "MQTT), `agv vda5050 bridge` the ROS node that makes VDA 5050 AGVs look like vehicle nodes to the "
        "supervisor. See docs/vda5050.md.")
    sub = parser.add_subparsers(dest="vda_command", metavar="WHAT", required=True)
    agv = sub.add_parser("agv", help="run a simulated VDA 5050 AGV until Ctrl-C")
    from agv_graph_control.nodes.vda5050_agv import add_arguments

    add_arguments(agv)
    agv.set_defaults(func=_agv)
    bridge = sub.add_parser("bridge", help="run the vda5050_bridge ROS node until Ctrl-C")
    from agv_graph_control.vda5050.settings import Vda5050BridgeSettings as B

    bridge.add_argument("--agv-ids", dest="agv_ids", nargs="+", default=list(B.agv_ids),
                        help=f"the supervisor's AGV ids (default {' '.join(B.agv_ids)})")
    bridge.add_argument("--serial-numbers", dest="serial_numbers", nargs="+", default=None,
                        help="serialNumber per AGV id (default: the ids)")
    bridge.add_argument("--lead-time", dest="lead_time", type=float, default=B.lead_time,
                        help="seconds of travel released ahead of the AGV (default %(default)s)")
    bridge.add_argument("--map-id", dest="map_id", default=B.map_id,
                        help="mapId of the order nodes and of the AGVs' positions (default: the graph's name)")
    bridge.add_argument("--max-speed", dest="max_speed", type=float, default=B.max_speed,
                        help="the AGVs' speed limit, sizing the default deceleration (default %(default)s)")
    bridge.add_argument("--deceleration", type=float, default=B.deceleration,
                        help="braking deceleration until the factsheet gives decelerationMax (default "
                        "%(default)s: the one that stops from --max-speed within 1/16)")
    bridge.add_argument("--rate-hz", dest="rate_hz", type=float, default=B.rate_hz,
                        help="authority-expiry watchdog rate (default %(default)s)")
    bridge.add_argument("--no-autostart", dest="autostart", action="store_false",
                        help="start unconfigured (lifecycle) and wait for `ros2 lifecycle set`")
    _common(bridge)
    bridge.set_defaults(func=_bridge)
    broker = sub.add_parser("broker", help="run mosquitto on a loopback port until Ctrl-C")
    broker.add_argument("--port", type=int, default=B.broker_port, help="port (default %(default)s; 0: a free one)")
    broker.add_argument("--folder", default=None, help="folder for its config and log (default: a temp folder)")
    broker.set_defaults(func=_broker)
