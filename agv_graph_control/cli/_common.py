"""Helpers shared by the ``agv`` subcommands: errors, JSON output, progress bars."""

from __future__ import annotations

import contextvars
import json
import sys
import time

import numpy as np

from agv_graph_control.nodes.run_config import ConfigError, check_output_paths  # noqa: F401  (re-exported)


#: The running subcommand (its argparse ``prog``, e.g. ``"agv simulate single"``): set by
#: `agv_graph_control.cli.main.main` before the handler runs, so that every error names it.
COMMAND = contextvars.ContextVar("agv_command", default="agv")


def error(message: str, prog: str | None = None) -> None:
    """Print a user error the one way: ``agv <command>: error: MESSAGE`` on stderr (argparse's form).

    ``prog`` names the command where its handler may run without `cli.main` (default: `COMMAND`).
    """
    print(f"{prog or COMMAND.get()}: error: {message}", file=sys.stderr)


def json_error(message: str, **payload) -> None:
    """Print the one JSON error object, ``{"error": MESSAGE, ...}``, on stdout."""
    print(json.dumps({"error": message, **payload}, default=_jsonable))


def fail(message: str, as_json: bool = False, prog: str | None = None, **payload) -> int:
    """Report a user error (stderr, and as JSON on stdout when JSON was asked) and return 2."""
    if as_json:
        json_error(message, **payload)
    error(message, prog)
    return 2


#: ``agv run``'s name in its errors: for a run config (`cli.run`) and a fleet config
#: (`cli.run_fleet`) alike, also when a test calls the handler directly.
RUN_PROG = "agv run"


def run_and_print(start, as_json: bool, print_summary, prog: str = RUN_PROG) -> dict | None:
    """Run a ROS system on an isolated domain and print its summary (``agv run``, both kinds).

    Parameters
    ----------
    start : callable
        ``start()`` runs the system and returns its summary dict (`nodes.runner.run_checked`,
        `nodes.fleet_runner.run_fleet`); it runs inside `nodes.runner.ros_environment`.
    as_json : bool
        Print the summary as one JSON line, else with ``print_summary(summary, sys.stdout)``.

    Returns
    -------
    dict or None
        The summary; None after printing, as ``prog``'s error, a ValueError or OSError that
        the config checks could not see (e.g. the monitor refusing the graph): exit 2.
    """
    from agv_graph_control.nodes.runner import ros_environment

    try:
        with ros_environment():
            summary = start()
    except (ValueError, OSError) as exc:
        error(str(exc), prog)
        return None
    if as_json:
        print(json.dumps(summary))
    else:
        print_summary(summary, sys.stdout)
    return summary


def _jsonable(value):
    if isinstance(value, (np.integer,)):
        return int(value)
    if isinstance(value, (np.floating,)):
        return float(value)
    if isinstance(value, np.ndarray):
        return value.tolist()
    raise TypeError(f"not JSON serializable: {type(value).__name__}")


def print_json(obj) -> None:
    """Print one JSON object (numpy scalars and arrays allowed)."""
    print(json.dumps(obj, default=_jsonable, indent=2))


class ProgressBar:
    """A one-line progress bar on stderr, shown only for a terminal and for runs longer than a second."""

    def __init__(self, label: str, enabled: bool = True, stream=None):
        self.label = label
        self.stream = stream or sys.stderr
        self.enabled = enabled and self.stream.isatty()
        self.start = time.monotonic()
        self.shown = False

    def __call__(self, fraction: float) -> None:
        if not self.enabled or time.monotonic() - self.start < 1.0:
            return
        width = 30
        filled = int(round(width * min(max(fraction, 0.0), 1.0)))
        self.stream.write(f"\r{self.label} [{'#' * filled}{'.' * (width - filled)}] {100 * fraction:5.1f}%")
        self.stream.flush()
        self.shown = True

    def close(self) -> None:
        if self.shown:
            self.stream.write("\r" + " " * (len(self.label) + 42) + "\r")
            self.stream.flush()


def add_batch_arguments(parser, starts: int = 100, duration: float = 60.0) -> None:
    """The options every batch simulation shares: --starts, --seed, --duration, --json."""
    parser.add_argument("--starts", type=int, default=starts, metavar="N",
                        help=f"number of random initial conditions, a third on the fins (default {starts})")
    parser.add_argument("--seed", type=int, default=0, metavar="S", help="random seed (default 0)")
    parser.add_argument("--duration", type=float, default=duration, metavar="T",
                        help=f"simulated time per run (default {duration:g})")
    parser.add_argument("--json", action="store_true", help="print one JSON object")


#: Bounds of a batch simulation's work: the runs are integrated side by side, so memory grows
#: with --starts and time with --starts x --duration / --max-step.
MAX_STARTS, MAX_BATCH_DURATION, MIN_MAX_STEP = 100_000, 100_000.0, 1e-5


def check_batch_arguments(args) -> str | None:
    """A message if --starts/--seed/--duration (and --max-step, where the command has it) are out
    of range."""
    if not 1 <= args.starts <= MAX_STARTS:
        return f"--starts must be from 1 to {MAX_STARTS} (got {args.starts})"
    if args.seed < 0:
        return f"--seed must be a non-negative integer (got {args.seed})"
    if not np.isfinite(args.duration) or not 0 < args.duration <= MAX_BATCH_DURATION:
        return (f"--duration must be a positive number of time units, at most "
                f"{MAX_BATCH_DURATION:g} (got {args.duration})")
    step = getattr(args, "max_step", None)
    if step is not None and not (MIN_MAX_STEP <= step <= 0.5):
        return f"--max-step must be in [{MIN_MAX_STEP:g}, 0.5] (got {step})"
    return None


def run_batch(field, args, post=None):
    """Simulate ``field`` from ``args.starts`` random starts (seed ``args.seed``) for ``args.duration``.

    Shows a progress bar unless JSON was asked. ``post``, if given, maps the
    SimulationResult before it is summarized. Returns (result, summary, wall seconds).
    """
    from agv_graph_control.sim.batch import random_starts, summarize
    from agv_graph_control.sim.semiflow import simulate

    ix, a, iy, b = random_starts(args.starts, args.seed)
    bar = ProgressBar("simulating", enabled=not args.json)
    start = time.monotonic()
    try:
        result = simulate(field, ix, a, iy, b, args.duration, max_step=getattr(args, "max_step", 0.02),
                          progress=bar)
    finally:
        bar.close()
    if post is not None:
        result = post(result)
    summary = summarize(result, {"field": getattr(field, "name", "field"), "duration": args.duration,
                                 "seed": args.seed})
    return result, summary, time.monotonic() - start


def print_summary(title: str, summary: dict, elapsed: float | None = None) -> None:
    """The human-readable summary of a batch simulation."""
    print(title)
    print(f"  runs                {summary['runs']}")
    print(f"  collisions          {summary['collisions']}")
    print(f"  min separation      {summary['min_separation']:.6g}")
    print(f"  Lyapunov increases  {summary['lyapunov_increases']}")
    if summary.get("cycle"):
        print(f"  last lap            {''.join(summary['cycle'])}")
        print(f"                      ({summary['runs_with_cycle']} of {summary['runs']} runs; "
              f"{summary['runs_without_cycle']} not yet periodic)")
        print(f"  period              {summary['period']:.9g}  (spread {summary['period_spread']:.3g})")
    else:
        print("  last lap            none: no run has settled into a repeating docking cycle")
    if elapsed is not None:
        print(f"  wall time           {elapsed:.2f} s")


def safety_text(violated: bool, least, agvs: int) -> str:
    """The summary's safety line: VIOLATED, ok, or not judged (two AGVs or more and no separation
    measured: no states arrived to judge, e.g. every state refused; "ok" would claim what nobody saw)."""
    if violated:
        return "VIOLATED"
    if least is None and agvs >= 2:
        return "not judged: no separation was measured (no states of two AGVs arrived to judge)"
    return "ok"
