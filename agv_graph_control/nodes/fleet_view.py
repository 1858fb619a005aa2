"""``agv monitor --fleet CONFIG``: a live view of a running fleet (pure Python: the figures and the
line; the ROS side is `agv_graph_control.nodes.fleet_monitor.FleetMonitor`).

Every refresh it reads the monitor's snapshot and prints one line (or with ``--json`` one JSON
object): orders done and per hour since the view started, orders by state, AGVs waiting now (an
active order, standing, not dwelling) and the AGV-seconds waited so far, protective stops, the
least separation from the stamped states, and with regions the hand-overs, the replica
disagreements and resyncs, and the ownership checks (two commanders, no owner). ``--record FILE``
writes what it receives as a fleet recording (``agv plot run FILE`` draws it).
"""

from __future__ import annotations

import json
import sys
import time

from agv_graph_control.nodes.fleet_monitor import STATUS_FRESH

#: Below this speed (m/s) an AGV counts as standing.
STANDING = 1e-3


class FleetView:
    """The figures of the live view, from successive `FleetMonitor.snapshot` dicts."""

    def __init__(self, t0: float | None = None):
        self.t0 = time.monotonic() if t0 is None else float(t0)
        self.done0 = None
        self.waited = 0.0       # AGV-seconds waited (an active order, standing, not dwelling)
        self._last = None

    def update(self, snap: dict, states: dict, t: float | None = None) -> dict:
        """The view at time ``t`` (monotonic s; on simulated time the monitor's `FleetMonitor.now`,
        with ``t0`` 0) from a snapshot and the AGVs' latest states (agv -> StampedState)."""
        t = time.monotonic() if t is None else float(t)
        done = int(snap.get("orders_completed", 0))
        heard = bool(snap.get("orders_heard", True))
        if self.done0 is None and heard:
            # Counted from the dispatcher's first order status, which may already count orders of
            # before the view (a resumed queue): not from the 0 of a status not heard yet.
            self.done0, self.t_done0 = done, t
        tr = snap.get("traffic") or {}
        agvs = tr.get("agvs") or {}
        waiting = sorted(a for a, d in agvs.items()
                         if (d or {}).get("order") and not d.get("dwelling")
                         and a in states and abs(states[a].velocity) <= STANDING)
        if self._last is not None:   # those waiting at the last sample waited since then
            self.waited += self._last[1] * max(0.0, t - self._last[0])
        self._last = (t, len(waiting))
        elapsed = t - self.t0
        regions = tr.get("regions") or {}
        own = snap.get("ownership") or {}
        since = None if self.done0 is None else t - self.t_done0
        view = {"elapsed": round(elapsed, 1), "started": bool(tr.get("started")), "orders_heard": heard,
                "orders_done": done, "orders_per_hour": round(3600.0 * (done - self.done0) / since, 1)
                if since is not None and since > 1.0 else None,
                "orders": snap.get("orders", {}), "waiting": waiting, "waited_agv_s": round(self.waited, 1),
                "protective_stops": int(snap.get("protective_stops", 0)),
                "min_separation": snap.get("min_separation"), "agvs_seen": len(snap.get("agvs_seen", [])),
                "control_rate_hz": tr.get("control_rate_hz"),
                "traffic_status_age": snap.get("traffic_status_age")}
        if regions:
            view["regions"] = {r: {"owned": sorted((x.get("owned") or {})), "started": x.get("started")}
                               for r, x in regions.items()}
            view["handovers"] = sum(int(x.get("handovers_in", 0) or 0) for x in regions.values())
            view["replica_disagreements"] = sum(int(x.get("disagreements", 0) or 0) for x in regions.values())
            view["replica_resyncs"] = sum(int(x.get("resyncs", 0) or 0) for x in regions.values())
            view["two_commanders"] = len(own.get("two_commanders", []))
            view["no_owner"] = len(own.get("no_owner", []))
        return view


def render(view: dict) -> str:
    """One line of the live view."""
    ms = view["min_separation"]
    o = view["orders"] or {}
    active = ", ".join(f"{k} {v}" for k, v in o.items() if v and k not in ("done",))
    rate = "-" if view["orders_per_hour"] is None else f"{view['orders_per_hour']:.0f}/h"
    age = view.get("traffic_status_age")
    stale = age is not None and age > STATUS_FRESH
    state = (f"SUPERVISOR SILENT {age:.0f} s" if stale else "running " if view["started"] else "starting")
    line = (f"t={view['elapsed']:7.1f}{' sim' if view.get('clock') == 'simulated' else ''} {state} "
            f"done {view['orders_done']} ({rate})  [{active or 'no active order'}]  "
            f"waiting {len(view['waiting'])} ({view['waited_agv_s']:.0f} AGV-s)  stops {view['protective_stops']}  "
            f"least sep {'-' if ms is None else f'{ms:.3f} m'}  loop {view['control_rate_hz'] or 0} Hz")
    if "regions" in view:
        owned = " ".join(f"r{r}:{len(x['owned'])}" for r, x in sorted(view["regions"].items()))
        line += (f"  regions {owned} hand-overs {view['handovers']} replica disagreements "
                 f"{view['replica_disagreements']} ({view['replica_resyncs']} resynced)"
                 f"{'  TWO COMMANDERS %d' % view['two_commanders'] if view['two_commanders'] else ''}"
                 f"{'  NO OWNER %d' % view['no_owner'] if view['no_owner'] else ''}")
    return line


def run(args, out=sys.stdout) -> int:
    """``agv monitor --fleet CONFIG``: watch the fleet of CONFIG on this shell's ROS_DOMAIN_ID."""
    from agv_graph_control.graph import load_graph
    from agv_graph_control.nodes.fleet_config import FleetConfigError, read_fleet_config

    if args.refresh <= 0 or (args.duration is not None and args.duration <= 0):
        print("--refresh and --duration must be positive numbers of seconds", file=sys.stderr)
        return 2
    if getattr(args, "namespace", None):
        print("agv monitor --fleet: --namespace applies to the two-AGV view; a fleet runs on the global names "
              "(/fleet/..., /agv/<id>/...): watch a second fleet on its own ROS_DOMAIN_ID", file=sys.stderr)
        return 2
    try:
        spec = read_fleet_config(args.fleet)
    except FleetConfigError as exc:
        print(f"agv monitor --fleet: {exc}", file=sys.stderr)
        return 2
    try:
        from agv_graph_control.nodes.fleet_monitor import FleetMonitor
    except ImportError as exc:  # no rclpy in this Python
        print(f"agv monitor: error: needs ROS 2 (rclpy): {exc}; source ROS 2 Jazzy or use the project's .venv "
              "(make venv)", file=sys.stderr)
        return 2

    recorder = None
    if getattr(args, "record", None):
        from agv_graph_control.nodes.run_config import ConfigError, check_output_paths
        from agv_graph_control.recording import RunRecorder

        try:
            check_output_paths(args.record, None)
        except ConfigError as exc:
            print(f"agv monitor --fleet: {exc}", file=sys.stderr)
            return 2
        recorder = RunRecorder(args.record, {"source": "agv monitor", "fleet": True, "config": str(spec["config"]),
                                             "graph": str(spec["fleet"]["graph"]), "agv_ids": list(spec["ids"]),
                                             "min_separation": float(spec["fleet"]["min_separation"]),
                                             "separation": float(spec["fleet"]["separation"]),
                                             "regions": len(spec["fleet"].get("partition") or [None])})
    # Simulated time (`--use-sim-time`, by default when the config sets fleet.real_time_factor, as
    # `agv run` does): the view's times, orders per hour and --duration follow /clock, counted from
    # the monitor's first /clock; the refresh and the waits for the fleet and the clock stay wall seconds.
    sim = getattr(args, "use_sim_time", None)
    sim = spec["fleet"].get("real_time_factor") is not None if sim is None else bool(sim)
    monitor = FleetMonitor(spec["ids"], load_graph(str(spec["fleet"]["graph"])), node_name="agv_fleet_monitor",
                           recorder=recorder, sim_time=sim)
    view = FleetView(t0=0.0) if sim else FleetView()
    period = 1.0 / args.refresh
    wait = args.timeout if args.timeout else 10.0
    started = time.monotonic()
    end = None if args.duration is None or sim else started + args.duration
    timeout = started + wait
    clock_warned = False
    try:
        while True:
            if end is not None and time.monotonic() >= end:
                break
            time.sleep(period)
            snap = monitor.snapshot()
            t = monitor.now() if sim else None
            if sim and monitor.seconds() <= 0.0 and time.monotonic() > timeout and not clock_warned:
                clock_warned = True
                print(f"agv monitor --fleet: on simulated time and no /clock was heard within {wait:g} s: is the "
                      "fleet running on this ROS_DOMAIN_ID (its clock starts with it when the config sets "
                      "fleet.real_time_factor)? For a fleet on the wall clock give --no-use-sim-time",
                      file=sys.stderr, flush=True)
                if args.duration is not None and not args.once:
                    return 1
            v = view.update(snap, dict(monitor.states), t)
            v["clock"] = "simulated" if sim else "wall"  # what elapsed and orders_per_hour are in
            v["stamp"] = round(monitor.get_clock().now().nanoseconds * 1e-9, 3)  # the monitor's ROS clock
            done = sim and args.duration is not None and t >= args.duration
            running = v["started"] and v["orders_heard"] and v["agvs_seen"] > 0
            if args.once and not (running and v["agvs_seen"] == len(spec["ids"])):
                if running and time.monotonic() > timeout:
                    # A silent vehicle (stopped, crashed) is never heard by a monitor started after
                    # it went quiet: the fleet runs on, and the view says who is missing.
                    missing = sorted(set(spec["ids"]) - set(monitor.states))
                    v["agvs_not_heard"] = missing
                    print(f"agv monitor --fleet: not heard in {wait:g} s: {', '.join(missing)} (silent, or not "
                          "yet discovered); the view is of the others", file=sys.stderr)
                    out.write((json.dumps(v) if args.json else render(v)) + "\n")
                    out.flush()
                    return 0
                if time.monotonic() > timeout:
                    print(f"agv monitor --fleet: no running fleet heard in {wait:g} s "
                          f"({v['agvs_seen']} of {len(spec['ids'])} AGVs, supervisor "
                          f"{'started' if v['started'] else 'not started or not heard'}, dispatcher's order "
                          f"status {'heard' if v['orders_heard'] else 'not heard'}): is it running on "
                          "this ROS_DOMAIN_ID?", file=sys.stderr)
                    return 1
                continue
            out.write((json.dumps(v) if args.json else render(v)) + "\n")
            out.flush()
            if args.once or done:
                return 0
    except KeyboardInterrupt:
        pass
    finally:
        monitor.close()
    return 0
