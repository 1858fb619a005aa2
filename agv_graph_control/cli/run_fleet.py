"""``agv run FLEET_CONFIG``: the fleet over ROS 2 (a config with a top-level ``fleet:`` section).

The config format, its reader and checks are `agv_graph_control.nodes.fleet_config` (shared with
``launch/fleet_launch.py``; its names are re-exported here); the runner writes the params file
the nodes read (`agv_graph_control.nodes.fleet_runner.plan`). This module prints the summary.
"""

from __future__ import annotations

from pathlib import Path

from agv_graph_control.cli._common import RUN_PROG, check_output_paths, fail, run_and_print, safety_text
from agv_graph_control.nodes.fleet_config import (  # noqa: F401  (re-exported)
    FLEET_DEFAULTS, ORDER_DEFAULTS, RUN_DEFAULTS, FleetConfigError, is_fleet_config, read_fleet_config)


def print_summary(s: dict, out) -> None:
    out.write("\n== agv run summary (fleet)\n")
    out.write(f"  config            {s['config']}\n")
    out.write(f"  fleet             {s['agvs']} AGVs on {s['layout']}, method {s['method']}, "
              f"{s['vehicles_per_process']} vehicle(s) per process, {s.get('regions', 1)} region(s)"
              f"{'' if s.get('regions', 1) == 1 else ', %d hand-overs' % s.get('handovers', 0)}"
              f"{'' if s.get('regions', 1) == 1 else ', %d replica disagreements (%d resynchronised)' % (s.get('replica_disagreements', 0), s.get('replica_resyncs', 0))}\n")
    out.write(f"  duration          {s['duration']:.1f} s (ended by {s['ended_by']})\n")
    out.write(f"  orders            done {s['orders_completed']}, failed {s['orders_failed']}, refused "
              f"{s['orders_refused']}; throughput {s['throughput']:.4f} /s ({3600 * s['throughput']:.0f} /h)\n")
    ms = s["min_separation"]
    out.write(f"  least separation  {'-' if ms is None else f'{ms:.3f}'} m (authorities keep "
              f"{s['min_separation_allowed']:g}, the fleet controller {s['separation']:g})\n")
    out.write(f"  protective stops  {s['protective_stops']}\n")
    if s.get("window"):
        out.write(f"  liveness          {liveness_text(s)}\n")
    if s.get("realtime"):
        out.write(f"  scheduling        {', '.join(f'{k} {v}' for k, v in s['realtime'].items())}\n")
    loop = s.get("control_loop") or {}
    out.write(f"  control loop      {loop.get('control_rate_hz') or 0:.1f} Hz, step p99 "
              f"{loop.get('step_ms_p99')} ms, state->command p99 {loop.get('state_to_command_ms_p99')} ms\n")
    out.write(f"  logs              {s['logs'] or 'removed (the run ended well; --log-dir DIR keeps them)'} "
              f"(ROS_DOMAIN_ID {s['domain_id']})\n")
    if s["failure"]:
        out.write(f"  FAILURE: {s['failure']}\n")
    out.write(f"  safety            {safety_text(s['safety_violated'], ms, s['agvs'])}\n")


def liveness_text(s: dict) -> str:
    """The summary's liveness line: a deadlock or livelock and who, or that there was none, or that
    the run was too short to tell (both are "no progress for W", as in ``agv simulate fleet``)."""
    from agv_graph_control.nodes.fleet_runner import stalled_text

    who, longest = s.get("longest_standstill") or (None, 0.0)
    still = f"; longest standstill with an order {longest:.0f} s ({who})" if who else ""
    found = [w for w in ("deadlock", "livelock") if s.get(w)]
    if found:
        return (f"{' and '.join(found).upper()}: no progress for the window W = {s['window']:.0f} s"
                f"{' (' + stalled_text(s['stalled']) + ')' if s.get('stalled') else ''}{still}")
    if not s.get("liveness_judged"):
        return (f"not judged: the run was shorter than the window W = {s['window']:.0f} s (no progress for W "
                f"is a deadlock){still}")
    return f"no deadlock, no livelock (window W = {s['window']:.0f} s){still}"


def handle(args, config: Path) -> int:
    """``agv run`` for a fleet config: check, run, print; exit 0, 1 (violation, failure, deadlock,
    livelock) or 2."""
    from agv_graph_control.nodes.fleet_runner import check_parameters, run_fleet
    from agv_graph_control.nodes.runner import exit_code, refusal_message

    k = getattr(args, "vehicles_per_process", None)
    try:
        spec = read_fleet_config(config, {"vehicles_per_process": k})
        check_parameters(spec)  # what the nodes would refuse at start-up, before anything starts
        check_output_paths(getattr(args, "record", None), args.log_dir)
    except (FleetConfigError, ValueError) as exc:
        return fail(str(exc), prog=RUN_PROG)
    duration = args.duration if args.duration is not None else spec["run"]["duration"]
    summary = run_and_print(lambda: run_fleet(spec, duration, show=not args.no_monitor and not args.json,
                                              log_dir=args.log_dir, record=getattr(args, "record", None)),
                            args.json, print_summary)
    if summary is None:
        return 2
    code = exit_code(summary)
    if code == 0 and (summary.get("deadlock") or summary.get("livelock")):
        code = 1   # as agv simulate fleet: the run was safe, not live
    if code == 2:  # a node refused to start: the same error as for a run config (cli.run)
        fail(refusal_message(summary), prog=RUN_PROG)
    return code
