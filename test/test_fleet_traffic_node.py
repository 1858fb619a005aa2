"""The traffic node in-process (no other process, no discovery): start, grants, status, markers."""

from __future__ import annotations

import json

import pytest

pytest.importorskip("rclpy")


def test_traffic_node_starts_docked_agvs_grants_authorities_and_draws_the_fleet(warehouse_traffic):
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.nodes.traffic import STAGE_COLORS

    node = warehouse_traffic
    assert node.fleet.method.staging   # one region: the field method of `agv simulate fleet`
    sent = []
    for i, pub in node.cmd_pubs.items():
        pub.publish = lambda msg, i=i: sent.append((i, msg))

    def state(i, edge, pos, t):
        m = JointState()
        m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
        m.name, m.position, m.velocity, m.effort = [edge], [pos], [0.0], [0.0]
        node.on_state(i, m)

    t = node.clock()
    state("a0", "spur0_1e", 1.0, t)      # a0 in mid-spur: not docked
    state("a1", "spur0_1w", 2.5, t)
    node.step()
    assert not node.fleet.started and "a0" in node.start_reason and not sent
    assert node.status()["started"] is False  # the status before the start (the method not reset)
    state("a0", "spur0_1e", 2.5, t + 0.05)  # docked at r0_1e
    node.on_assignments(String(data=json.dumps(
        {"seq": 1, "agvs": {"a0": {"order": "o1", "pick": "r1_1w", "drop": "dock2", "stage": "to_pick"},
                            "a1": None}})))
    node.step()
    assert node.fleet.started and node.start_reason is None
    assert {i for i, _ in sent} == {"a0", "a1"}
    msg = dict(sent)["a0"]
    assert msg.name[0] == "spur0_1e" and len(msg.effort) == 1 and msg.header.stamp.sec == int(t + 0.05)
    status = node.status()
    assert status["agvs"]["a0"]["order"] == "o1" and status["agvs"]["a0"]["goal"] == "r1_1w"
    from agv_graph_control.control.payloads import FLEET_STATUS  # the /fleet/status schema

    assert FLEET_STATUS.problems(json.loads(json.dumps(status))) == [], status
    from agv_graph_control.control.payloads import TRAFFIC_DIAGNOSTICS  # the /diagnostics values

    diag = node.diagnostics()
    assert TRAFFIC_DIAGNOSTICS.problems(diag) == [], diag
    assert diag["started"] is True and not {"agvs", "method", "owned", "commanding"} & set(diag)
    published = []
    node.diag_pub.publish = published.append
    node.publish_diagnostics()
    assert [kv.key for kv in published[0].status[0].values] == list(diag)
    assert status["agvs"]["a1"]["station"] == "r0_1w"
    arr = node.markers()
    by_ns = {}
    for m in arr.markers:
        by_ns.setdefault(m.ns, []).append(m)
    assert {"layout", "stations", "junction_regions", "agvs", "agv_labels", "authorities",
            "goals"} <= set(by_ns)
    assert len(by_ns["stations"][0].points) == len(node.fleet.layout.stations)
    colors = {round(m.color.b, 2) for m in by_ns["agvs"]}
    assert round(STAGE_COLORS["to_pick"][2], 2) in colors and round(STAGE_COLORS[None][2], 2) in colors
    assert len(by_ns["goals"][0].points) == 2  # a0 -> its pick station; a1 has no goal


def test_dispatcher_node_refuses_assigns_persists_and_reports(ros_env, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String
    from std_srvs.srv import Trigger

    from agv_graph_control.nodes.dispatcher import DispatcherNode

    path = str(tmp_path / "queue.json")
    params = [Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
              Parameter("queue_file", value=path)]
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = DispatcherNode(context=ctx, parameter_overrides=params)
        replies, tables = [], []
        node.reply_pub.publish = lambda m: replies.append(json.loads(m.data))
        node.assign_pub.publish = lambda m: tables.append(json.loads(m.data))
        node.on_orders(String(data=json.dumps([{"pick": "r0_1e", "drop": "dock1", "request_id": "r1"},
                                               {"pick": "r0_1e", "drop": "mars", "request_id": "r2"}])))
        node.on_orders(String(data="{not json"))
        assert [(r["request_id"], r["accepted"]) for r in replies] == [("r1", True), ("r2", False), (None, False)]
        assert "mars" in replies[1]["reason"] and "not JSON" in replies[2]["reason"]
        # The traffic supervisor reports a0 docked and idle: it gets the order.
        node.on_traffic(String(data=json.dumps({"started": True, "agvs": {
            "a0": {"order": None, "dwelling": False, "station": "r0_1w", "last_seen": node.clock()},
            "a1": {"order": None, "dwelling": False, "station": "dock5", "last_seen": node.clock()}}})))
        node.tick()
        assert tables[-1]["agvs"]["a0"]["order"] == "o1" and tables[-1]["agvs"]["a1"] is None
        node.on_progress(String(data=json.dumps({"agv": "a0", "order": "o1", "event": "arrived",
                                                 "stage": "picking"})))
        report = node.on_report(Trigger.Request(), Trigger.Response())
        data = json.loads(report.message)
        assert report.success and data["orders"][0]["state"] == "picking" and data["refused"] == 2
        from agv_graph_control.control.payloads import ASSIGNMENTS, ORDER_REPLY, ORDER_STATUS

        assert all(ORDER_REPLY.problems(r) == [] for r in replies), replies
        assert all(ASSIGNMENTS.problems(t) == [] for t in tables) and ORDER_STATUS.problems(data) == []
        from agv_graph_control.control.payloads import DISPATCHER_DIAGNOSTICS  # the /diagnostics values

        diag = node.diagnostics()
        assert DISPATCHER_DIAGNOSTICS.problems(diag) == [], diag
        assert set(diag) == {f.name for f in DISPATCHER_DIAGNOSTICS.fields}
        assert diag["picking"] == 1 and diag["refused"] == 2
        published = []
        node.diag_pub.publish = published.append
        node.publish_diagnostics()
        assert {kv.key: kv.value for kv in published[0].status[0].values} == {k: str(v) for k, v in diag.items()}
        node.destroy_node()
        # A restart loses nothing: the same order, state and AGV, published again.
        node = DispatcherNode(context=ctx, parameter_overrides=params)
        assert node.queue.resumed and node.queue.orders["o1"].state == "picking"
        assert node.queue.assignments()["a0"]["order"] == "o1"
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_the_dispatcher_assigns_by_a_started_regions_status_while_another_waits_to_join(ros_env, tmp_path):
    """With regions, the status of a region not started (coming up late) alternates with a
    started region's: it must not empty the dispatcher's table (it did, in step with the tick, and
    no order was assigned: found by test_a_region_started_late_joins_the_running_fleet)."""
    import rclpy
    from rclpy.parameter import Parameter
    from std_msgs.msg import String

    from agv_graph_control.nodes.dispatcher import DispatcherNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = DispatcherNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
            Parameter("queue_file", value=str(tmp_path / "queue.json"))])
        tables = []
        node.assign_pub.publish = lambda m: tables.append(json.loads(m.data))
        node.on_orders(String(data=json.dumps([{"pick": "r0_1e", "drop": "dock1"}])))
        idle = {"a0": {"order": None, "dwelling": False, "station": "r0_1w", "last_seen": node.clock()},
                "a1": {"order": None, "dwelling": False, "station": "dock5", "last_seen": node.clock()}}

        def status(region, started):
            return String(data=json.dumps({"region": region, "regions": 2, "started": started, "agvs": idle}))

        # Neither region started: nothing is assigned.
        for r in (0, 1):
            node.on_traffic(status(r, False))
        node.tick()
        assert not any(v for t in tables for v in t["agvs"].values())
        # Region 0 started, region 1's status (not started) arrives last: the order is assigned.
        node.on_traffic(status(0, True))
        node.on_traffic(status(1, False))
        node.on_traffic(String(data=json.dumps({"region": "r9", "started": False})))   # ignored
        node.tick()
        assert tables[-1]["agvs"]["a0"]["order"] == "o1", tables[-1]
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_restarted_traffic_node_resumes_from_its_snapshot_with_agvs_away_from_stations(ros_env, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from agv_graph_control.nodes.traffic import TrafficNode

    params = [Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
              Parameter("state_file", value=str(tmp_path / "traffic.json"))]
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        def make():
            n = TrafficNode(context=ctx, parameter_overrides=params)
            sent = []
            for i, pub in n.cmd_pubs.items():
                pub.publish = lambda msg, i=i: sent.append((i, msg))
            return n, sent

        def state(n, i, edge, pos, t):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            m.name, m.position, m.velocity, m.effort = [edge], [pos], [0.0], [0.0]
            n.on_state(i, m)

        node, sent = make()
        assert node.resume is None  # no snapshot yet: a fresh start, every AGV docked
        t = node.clock()
        state(node, "a0", "spur0_1e", 2.5, t)
        state(node, "a1", "spur0_1w", 2.5, t)
        node.step()
        assert node.fleet.started
        node.save_snapshot()
        node.destroy_node()
        # Restarted while a0 is in mid-spur: it resumes from the snapshot, not waiting for a dock.
        node, sent = make()
        assert node.resume is not None
        t = node.clock()
        state(node, "a0", "spur0_1e", 1.0, t)
        state(node, "a1", "spur0_1w", 2.5, t)
        node.step()
        assert node.resume is None and node.fleet.started and node.start_reason is None
        assert {i for i, _ in sent} == {"a0", "a1"}
        assert node.status()["started"] is True
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_region_whose_replica_disagrees_takes_the_lower_regions_replica(ros_env):
    """Two region nodes in-process: r1 told that r0 reserved a0's leg along another route asks r0
    (and only r0) for its replica and takes it; broken decisions and replicas are refused; r0 told
    the same by r1 asks r1 and keeps its own AGVs' decisions."""
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.fleet import replica
    from agv_graph_control.nodes.traffic import TrafficNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    nodes = []
    try:
        for r in (0, 1):
            nodes.append(TrafficNode(context=ctx, parameter_overrides=[
                Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
                Parameter("regions", value=2), Parameter("region", value=r)]))
        r0, r1 = nodes
        # Regions run the field method without staging (LiveSettings.staging: two regions could
        # stage their AGVs at one station).
        assert not r0.fleet.method.staging and not r1.fleet.method.staging
        out = {0: [], 1: []}
        for k, n in enumerate(nodes):
            n.replica_request_pub.publish = lambda m, k=k: out[k].append(("request", json.loads(m.data)))
            n.replica_pub.publish = lambda m, k=k: out[k].append(("replica", json.loads(m.data)))
            n.decisions_pub.publish = lambda m, k=k: out[k].append(("decisions", json.loads(m.data)))
            n.handover_pub.publish = lambda m: None
            for pub in n.cmd_pubs.values():
                pub.publish = lambda m: None
        t = r0.clock()
        assign = String(data=json.dumps({"seq": 1, "agvs": {
            "a0": {"order": "o1", "pick": "dock3", "drop": "dock2", "stage": "to_pick"}, "a1": None}}))
        # Each region has heard the other's status (not started): the fresh start may go ahead.
        for n, other in ((r0, r1), (r1, r0)):
            n.on_region_status(String(data=json.dumps(other.status())))
        for step in range(3):
            for n in nodes:
                for i, edge in (("a0", "spur0_1e"), ("a1", "spur0_1w")):
                    m = JointState()
                    tt = t + 0.1 * step
                    m.header.stamp.sec, m.header.stamp.nanosec = int(tt), int((tt % 1) * 1e9)
                    m.name, m.position, m.velocity, m.effort = [edge], [2.5], [0.0], [0.0]
                    n.on_state(i, m)
                n.on_assignments(assign)
                n.step()
        assert r0.fleet.started and r1.fleet.started
        # Markers: region 0 the whole fleet, region 1 only the authorities it granted.
        own1 = set(r1.region.side.owned)
        full = {m.ns: m for m in r0.markers().markers}
        assert {"layout", "agvs", "authorities_r0"} <= set(full)
        mine = r1.markers(authorities_only=True).markers
        assert [m.ns for m in mine] == ["authorities_r1"]
        # Both AGVs start in region 0: it drew their authorities; region 1 granted none.
        assert set(r0.region.side.owned) == {"a0", "a1"} and not own1
        assert full["authorities_r0"].points and not mine[0].points
        r0.publish_decisions()
        sent = out[0][-1][1]
        route = sent["decisions"]["legs"]["a0"]
        assert len(route) > 2 and r1.fleet.method.in_flight[0]
        # The same decisions: nothing to do.
        r1.on_decisions(String(data=json.dumps(sent)))
        assert r1.disagreements == 0 and not out[1]
        # Hostile or broken decisions: refused, nothing asked.
        for bad in ("{", json.dumps({"from": "r0", "decisions": {"legs": {"a0": [1, 10 ** 9]}, "waiting": {},
                                                                    "junctions": {}}}),
                    json.dumps({"from": "zz", "decisions": sent["decisions"]})):
            r1.on_decisions(String(data=bad))
        assert r1.decisions_refused == 3 and not out[1]
        # r0 reserved a0's leg along another route: r1 asks r0 for its replica.
        other = dict(sent, decisions=dict(sent["decisions"], legs={"a0": [route[0], route[-1]]}))
        r1.on_decisions(String(data=json.dumps(other)))
        assert r1.disagreements == 1 and "reserved along" in r1.status()["last_disagreement"]
        assert out[1] == [("request", {"from": "r1", "of": "r0"})]
        # r0 answers a request for its own replica only.
        r0.on_replica_request(String(data=json.dumps({"from": "r1", "of": "r2"})))
        assert not [x for x in out[0] if x[0] == "replica"]
        r0.on_replica_request(String(data=json.dumps({"from": "r1", "of": "r0"})))
        answer = [x[1] for x in out[0] if x[0] == "replica"][-1]
        assert answer["to"] == "r1" and answer["from"] == "r0"
        # A broken replica is refused (and r1 unchanged); r0's is taken.
        before = r1.fleet.snapshot()
        r1.on_replica(String(data=json.dumps(dict(answer, data=answer["data"].replace('"i8"', '"f8"', 1)))))
        assert r1.resync_refused == 1 and r1.resyncs == 0 and r1.fleet.snapshot() == before
        r1.last_resync = -float("inf")
        r1.on_decisions(String(data=json.dumps(other)))
        r1.on_replica(String(data=json.dumps(answer)))
        assert r1.resyncs == 1 and r1.resync is None
        assert replica.decisions(r1.fleet.method, r1.agv_ids) == replica.decisions(r0.fleet.method, r0.agv_ids)
        # r0 told that r1 has another route for a0 (r0's own AGV) asks r1 too, and takes r1's replica
        # keeping its own AGVs (fleet.replica.keep_own): its decisions about a0 and a1 stay its own.
        mine = replica.decisions(r0.fleet.method, r0.agv_ids)
        r1.publish_decisions()
        sent1 = out[1][-1][1]
        assert sent1["from"] == "r1"
        r0.on_decisions(String(data=json.dumps(dict(sent1, decisions=dict(sent1["decisions"],
                                                                          legs={"a0": [route[0], route[-1]]})))))
        assert r0.disagreements == 1 and out[0][-1] == ("request", {"from": "r0", "of": "r1"})
        r1.on_replica_request(String(data=json.dumps({"from": "r0", "of": "r1"})))
        answer1 = [x[1] for x in out[1] if x[0] == "replica"][-1]
        r0.on_replica(String(data=json.dumps(answer1)))
        assert r0.resyncs == 1 and replica.decisions(r0.fleet.method, r0.agv_ids) == mine
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_resuming_region_refuses_a_broken_replica_and_asks_again(ros_env, tmp_path):
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.nodes.traffic import TrafficNode

    state = tmp_path / "traffic_r1.json"
    state.write_text(json.dumps({"region": 1, "regions": 2, "owned": {"a1": 0}}))
    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = TrafficNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
            Parameter("regions", value=2), Parameter("region", value=1), Parameter("state_file", value=str(state))])
        asked = []
        node.replica_request_pub.publish = lambda m: asked.append(json.loads(m.data))
        assert node.resume is not None
        t = node.clock()
        for i, edge in (("a0", "spur0_1e"), ("a1", "spur0_1w")):
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            m.name, m.position, m.velocity, m.effort = [edge], [1.0], [0.0], [0.0]
            node.on_state(i, m)
        node.step()
        assert asked == [{"from": "r1"}]
        for bad in ('{"format": "agv_graph_control/fleet-replica", "version": 1, "layout": {}}', "\x80garbage"):
            node.on_replica(String(data=json.dumps({"to": "r1", "from": "r0", "data": bad})))
            node.step()
            assert not node.fleet.started and "refused the replica of region r0" in node.start_reason
            assert node.resume is not None and node.resume["replica"] is None
        node.resume["asked"] = None
        node.step()
        assert len(asked) == 2   # it asks again
        assert node.status()["resync_refused"] == 2
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_a_region_node_joins_a_running_fleet_and_refuses_where_a_region_lost_its_state(ros_env):
    """In-process: region 1 hears region 0's status (started) and joins from its replica; a
    region 1 that finds an AGV no region owns away from every station refuses, saying why."""
    import rclpy
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    from agv_graph_control.nodes.traffic import TrafficNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    nodes = []

    def region(r):
        n = TrafficNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse"),
            Parameter("regions", value=2), Parameter("region", value=r)])
        nodes.append(n)
        n.sent = []
        n.replica_request_pub.publish = lambda m: n.sent.append(("request", json.loads(m.data)))
        n.replica_pub.publish = lambda m: n.sent.append(("replica", json.loads(m.data)))
        n.decisions_pub.publish = n.handover_pub.publish = lambda m: None
        for pub in n.cmd_pubs.values():
            pub.publish = lambda m: None
        return n

    def states(n, where):
        t = n.clock()
        for i, (edge, pos) in where.items():
            m = JointState()
            m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
            m.name, m.position, m.velocity, m.effort = [edge], [pos], [0.0], [0.0]
            n.on_state(i, m)

    docked = {"a0": ("spur0_1e", 2.5), "a1": ("spur0_1w", 2.5)}
    try:
        r0, r1 = region(0), region(1)
        r0.on_region_status(String(data=json.dumps(r1.status())))   # region 1 up, not started
        states(r0, docked)
        r0.step()
        assert r0.fleet.started and r0.status()["started"]
        # Region 1 finds region 0 started: it joins (asks for a replica), never a fresh start.
        r1.on_region_status(String(data=json.dumps(r0.status())))
        states(r1, docked)
        r1.step()   # finds the fleet running
        r1.step()   # asks for a replica
        assert not r1.fleet.started and r1.resume and r1.resume.get("join"), r1.start_reason
        assert ("request", {"from": "r1"}) in r1.sent and "replica" in r1.start_reason
        r0.on_replica_request(String(data=json.dumps({"from": "r1"})))
        r1.on_replica(String(data=json.dumps([x for k, x in r0.sent if k == "replica"][-1])))
        r1.step()
        st = r1.status()
        assert st["started"] and st["joined"] and not st["resumed"], st["reason"]
        assert not set(st["owned"]) & set(r0.status()["owned"])     # both AGVs are region 0's
        # A region 1 coming up where no region owns a1 and a1 stands away from every station.
        lost = region(1)
        mine = r0.status()
        lost.on_region_status(String(data=json.dumps(dict(mine, owned={"a0": 0}))))
        states(lost, {"a0": docked["a0"], "a1": ("spur0_1w", 1.0)})
        lost.step()
        lost.step()
        assert not lost.status()["started"]
        assert "a1 owned by no region and not docked" in lost.start_reason and "state file" in lost.start_reason
        # The running region stops reporting a start (and no AGV holds a young authority): the
        # region waiting to join goes back to the fresh start instead of waiting for good.
        lost.on_region_status(String(data=json.dumps(dict(mine, owned={"a0": 0}, started=False))))
        lost.step()
        assert lost.resume is None and "no region runs the fleet" in lost.start_reason, lost.start_reason
        lost.step()
        assert "not docked" in lost.start_reason and not lost.status()["started"], lost.start_reason
    finally:
        for n in nodes:
            n.destroy_node()
        rclpy.try_shutdown(context=ctx)


@pytest.fixture
def warehouse_traffic(ros_env):
    """A traffic node for a0, a1 on the warehouse, in a context of its own."""
    import rclpy
    from rclpy.parameter import Parameter

    from agv_graph_control.nodes.traffic import TrafficNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = TrafficNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1"]), Parameter("graph", value="warehouse")])
        yield node
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)


def test_the_traffic_node_refuses_junk_on_its_inputs_and_keeps_running(warehouse_traffic):
    """One message nested too deep (a RecursionError) on /fleet/assignments ended the node; a
    state or an authority from the future is none of the AGVs'."""
    from sensor_msgs.msg import JointState
    from std_msgs.msg import String

    node = warehouse_traffic
    for junk in ("[" * 5000, '{"agvs":' * 5000, "true", '{"agvs": [1]}', '{"agvs": {"a0": 5}}'):
        node.on_assignments(String(data=junk))
    assert node.assignments in (None, {})
    m = JointState(name=["spur0_1e"], position=[1.0], velocity=[0.0], effort=[0.0])
    t = node.clock() + 1000.0
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
    node.on_state("a0", m)
    assert node.latest["a0"] is None and node.refused_states == 1
    m.name, m.position, m.velocity, m.effort = ["spur0_1e"], [0.5, 1.0], [0.0], [60.0]
    node.on_authority("a0", m)   # a route of the cmd layout, stamped 1000 s ahead: not recorded
    assert "a0" not in node.last_authority
    t = node.clock()
    m.header.stamp.sec, m.header.stamp.nanosec = int(t), int((t % 1) * 1e9)
    node.on_authority("a0", m)   # the same, stamped now: recorded
    assert "a0" in node.last_authority
    node.step()                  # still runs


def test_after_failed_steps_a_region_asks_each_other_region_in_turn_for_its_replica(ros_env):
    """Three regions on three hosts: r0 and r1 both failed their steps (their replicas older than an
    AGV's move) and each asked only the other (r0 asked r1, r1 asked r0), whose replica was no better:
    1,374 failed steps each, no order done, while r2's was good. Now each other region in turn."""
    import rclpy
    from rclpy.parameter import Parameter

    from agv_graph_control.nodes.traffic import TrafficNode

    ctx = rclpy.Context()
    rclpy.init(args=[], context=ctx)
    node = None
    try:
        node = TrafficNode(context=ctx, parameter_overrides=[
            Parameter("agv_ids", value=["a0", "a1", "a2"]), Parameter("graph", value="warehouse"),
            Parameter("regions", value=3), Parameter("region", value=1)])
        asked = []
        node.replica_request_pub.publish = lambda m: asked.append(json.loads(m.data))
        for _ in range(3):
            node._resync(None, "control step failed (FleetMethodError)")
            node._resync(None, "control step failed (FleetMethodError)")   # one request at a time
            node.resync, node.last_resync = None, -float("inf")            # the answer refused, the interval over
        assert asked == [{"from": "r1", "of": "r0"}, {"from": "r1", "of": "r2"}, {"from": "r1", "of": "r0"}]
    finally:
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown(context=ctx)
