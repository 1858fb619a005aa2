"""The peer hub of a ``vehicles`` process (`nodes/peer_hub.py`), in-process, without spinning.

Three vehicle nodes share one hub: each reads every other AGV's newest state from it (one with a
``peers`` list only those), the process's own vehicles are fed by their ticks and not subscribed
to, a peer is subscribed once for the process, an older state never replaces a newer one, and a
vehicle on another graph keeps its own subscriptions.
"""

from __future__ import annotations

import pytest

rclpy = pytest.importorskip("rclpy")

from agv_graph_control.control.stamped_state import StampedState  # noqa: E402


def _vehicle(ctx, hub, agv_id, edge, graph="warehouse", peers=None):
    from rclpy.parameter import Parameter

    from agv_graph_control.nodes.vehicle import VehicleNode

    params = [Parameter("agv_id", value=agv_id), Parameter("graph", value=graph),
              Parameter("initial_edge", value=edge), Parameter("initial_position", value=0.0)]
    if peers:
        params.append(Parameter("peers", value=peers))
    return VehicleNode(context=ctx, parameter_overrides=params, peer_hub=hub)


def test_vehicles_of_one_process_read_their_peers_from_one_hub(ros_env):
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.peer_hub import PeerHub

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    nodes = []
    try:
        hub = PeerHub("vehicle_a0_peers", context=ctx)
        nodes.append(hub)
        g = load_graph("warehouse")
        edges = list(g.edges)
        a0 = _vehicle(ctx, hub, "a0", edges[0])
        a1 = _vehicle(ctx, hub, "a1", edges[3])
        a2 = _vehicle(ctx, hub, "a2", edges[6], peers=["a0", "a7"])
        nodes += [a0, a1, a2]
        assert hub.local == {"a0", "a1", "a2"}
        # a2's list: a7 subscribed once for the process; a0 is local (fed by its tick), not subscribed.
        assert set(hub._subs) == {"a7"} and a0._peer_subs == {} and a2._peer_subs == {}
        hub.watch("a7")
        hub.watch("a0")
        assert set(hub._subs) == {"a7"}
        for node in (a0, a1, a2):
            node.tick()
        now = a0.clock()
        hub.offer("a7", StampedState("a7", edges[9], 1.0, 0.5, now))
        hub.offer("a7", StampedState("a7", edges[9], 0.5, 0.5, now - 1.0))   # older: not taken
        assert hub.states["a7"].position == 1.0
        seen = {n.agv_id: dict(n.peers()) for n in (a0, a1, a2)}
        assert set(seen["a0"]) == {"a1", "a2", "a7"} and set(seen["a1"]) == {"a0", "a2", "a7"}
        assert set(seen["a2"]) == {"a0", "a7"}                   # its peers list only
        assert seen["a0"]["a1"].edge == a1.kin.edge              # from a1's own tick
        assert a2.status()["peers"] == ["a0", "a7"]
        # A vehicle on another graph is not served: it watches its peers itself.
        other = _vehicle(ctx, hub, "b0", "spur_w", graph="demo", peers=["b1"])
        nodes.append(other)
        assert other._hub is None and set(other._peer_subs) == {"b1"} and "b0" not in hub.local
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)
