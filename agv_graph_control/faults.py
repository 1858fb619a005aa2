"""Fault models for tests and benchmarks (pure Python): faulty links, the fault catalogue, metrics.

Nothing on the product path imports this module. The ROS relay
(`agv_graph_control.nodes.fault_relay`) passes chosen topics through a `FaultyLink`;
the campaign (`agv_graph_control.nodes.fault_campaign`, ``make faults``, ``agv bench
faults``) applies every fault of `FAULTS` to every mode and summarizes each run with
`run_metrics`.
"""

from __future__ import annotations

import heapq
import math
import random
from dataclasses import dataclass, field, fields


class FaultError(ValueError):
    """A fault specification that cannot be used; the message says what would be right."""


@dataclass(frozen=True)
class LinkFault:
    """What a faulty link does to each message.

    Attributes
    ----------
    drop : float
        Probability that a message is lost, in [0, 1].
    delay : float
        Fixed delay of every message (s), >= 0.
    jitter : float
        Extra delay drawn uniformly from [0, jitter] per message (s), >= 0; messages
        can overtake each other (a reordering) when it exceeds their spacing.
    duplicate : float
        Probability that a message is delivered twice, in [0, 1].
    reorder : float
        Probability that a message is held back until after the next one, in [0, 1].
    freeze : bool
        Deliver nothing while set (the messages are lost).
    """

    drop: float = 0.0
    delay: float = 0.0
    jitter: float = 0.0
    duplicate: float = 0.0
    reorder: float = 0.0
    freeze: bool = False

    def __post_init__(self):
        for name in ("drop", "duplicate", "reorder"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not 0.0 <= v <= 1.0:
                raise FaultError(f"link fault {name} {v!r}: give a probability in [0, 1]")
        for name in ("delay", "jitter"):
            v = getattr(self, name)
            if isinstance(v, bool) or not isinstance(v, (int, float)) or not (math.isfinite(v) and 0 <= v <= 60):
                raise FaultError(f"link fault {name} {v!r}: give seconds in [0, 60]")
        if not isinstance(self.freeze, bool):
            raise FaultError(f"link fault freeze {self.freeze!r}: give true or false")

    @classmethod
    def from_dict(cls, d) -> "LinkFault":
        """Read a fault from a mapping such as ``{"drop": 0.3, "delay": 0.1}``; unknown keys refused."""
        if not isinstance(d, dict):
            raise FaultError(f"link fault {d!r}: give a JSON object, e.g. {{\"drop\": 0.3, \"delay\": 0.1}}")
        names = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - names)
        if unknown:
            raise FaultError(f"link fault: unknown key(s) {unknown}; known: {', '.join(sorted(names))}")
        return cls(**d)

    @property
    def passes_through(self) -> bool:
        """True when every message goes out at once, unchanged."""
        return self == LinkFault()


class FaultyLink:
    """A link that applies a `LinkFault` to a stream of messages.

    ``push(now, message)`` takes a message that arrived at time ``now`` (s);
    ``due(now)`` returns, in delivery order, the messages whose delivery time has come.

    Parameters
    ----------
    fault : LinkFault
    seed : int
        Seed of the link's own random generator (runs are reproducible).
    """

    def __init__(self, fault: LinkFault = LinkFault(), seed: int = 0):
        self.fault = fault
        self.rng = random.Random(seed)
        self._queue = []          # (delivery time, sequence, message)
        self._held = None         # a message held back for a reordering
        self._seq = 0
        self.received = self.delivered = self.dropped = self.duplicated = self.reordered = 0

    def set_fault(self, fault: LinkFault) -> None:
        """Change the fault; messages already queued keep their delivery times."""
        self.fault = fault

    def _schedule(self, now: float, message) -> None:
        f = self.fault
        t = now + f.delay + (self.rng.uniform(0.0, f.jitter) if f.jitter > 0 else 0.0)
        heapq.heappush(self._queue, (t, self._seq, message))
        self._seq += 1

    def push(self, now: float, message) -> None:
        """Take one message arriving at ``now``."""
        self.received += 1
        f = self.fault
        if f.freeze or (f.drop > 0 and self.rng.random() < f.drop):
            self.dropped += 1
            return
        copies = 2 if f.duplicate > 0 and self.rng.random() < f.duplicate else 1
        self.duplicated += copies - 1
        if self._held is not None:
            held, self._held = self._held, None
            for _ in range(copies):
                self._schedule(now, message)
            self._schedule(now, held)
            return
        if f.reorder > 0 and self.rng.random() < f.reorder:
            self.reordered += 1
            self._held = message
            return
        for _ in range(copies):
            self._schedule(now, message)

    def due(self, now: float) -> list:
        """Messages to deliver at ``now``, in order."""
        out = []
        while self._queue and self._queue[0][0] <= now:
            out.append(heapq.heappop(self._queue)[2])
        self.delivered += len(out)
        return out

    def next_due(self) -> float | None:
        """Delivery time of the next queued message, or None."""
        return self._queue[0][0] if self._queue else None

    def counts(self) -> dict:
        return {"received": self.received, "delivered": self.delivered, "dropped": self.dropped,
                "duplicated": self.duplicated, "reordered": self.reordered}


# ---------------------------------------------------------------------- the campaign's faults
@dataclass(frozen=True)
class Fault:
    """One fault of the campaign.

    Attributes
    ----------
    name : str
        Short name (a column of docs/reliability.md).
    kind : str
        ``none``, ``busy`` (``count`` busy-loop processes), ``link`` (the relay applies
        ``link`` to the command and state topics of every AGV), ``freeze`` (SIGSTOP of
        ``target``, SIGCONT after ``duration``), ``kill`` (SIGKILL of ``target``),
        ``flood`` (spoofed commands on /agv/x/cmd), ``perturb`` (x displaced onto y).
    duration : float
        How long the fault lasts (s); kills and perturbations are instants.
    """

    name: str
    kind: str
    description: str
    duration: float = 0.0
    count: int = 0
    link: LinkFault = field(default_factory=LinkFault)
    target: str = ""


#: Seconds a lasting fault is applied (busy loops, loss, delay, flood).
FAULT_SECONDS = 6.0
#: The freezes of the issue: 2 s.
FREEZE_SECONDS = 2.0

FAULTS = (
    Fault("none", "none", "no fault (the reference run)"),
    Fault("busy1", "busy", "1 busy-loop process", FAULT_SECONDS, count=1),
    Fault("busy2", "busy", "2 busy-loop processes", FAULT_SECONDS, count=2),
    Fault("loss30", "link", "30 % loss of commands and states", FAULT_SECONDS, link=LinkFault(drop=0.3)),
    Fault("loss80", "link", "80 % loss of commands and states", FAULT_SECONDS, link=LinkFault(drop=0.8)),
    Fault("delay100", "link", "100 ms + 0-30 ms jitter each way", FAULT_SECONDS,
          link=LinkFault(delay=0.1, jitter=0.03)),
    Fault("delay250", "link", "250 ms + 0-50 ms jitter each way", FAULT_SECONDS,
          link=LinkFault(delay=0.25, jitter=0.05)),
    Fault("freeze_sup", "freeze", "SIGSTOP of the supervisor for 2 s", FREEZE_SECONDS, target="supervisor"),
    Fault("freeze_veh", "freeze", "SIGSTOP of vehicle x for 2 s", FREEZE_SECONDS, target="vehicle_x"),
    Fault("kill_veh", "kill", "kill -9 of vehicle x", target="vehicle_x"),
    Fault("kill_sup", "kill", "kill -9 of the supervisor", target="supervisor"),
    Fault("kill_runner", "kill", "kill -9 of the runner (agv run)", target="runner"),
    Fault("flood", "flood", "spoofed valid commands at 250/s and NaN commands at 1000/s on /agv/x/cmd",
          FAULT_SECONDS),
    Fault("perturb", "perturb", "x displaced onto y's position"),
)
FAULTS_BY_NAME = {f.name: f for f in FAULTS}


def select(names, catalogue: dict, what: str) -> list:
    """The entries of ``catalogue`` named in the comma list ``names`` (all if empty), checked."""
    if not names:
        return list(catalogue.values())
    out = []
    for n in (s.strip() for s in str(names).split(",")):
        if not n:
            continue
        if n not in catalogue:
            raise FaultError(f"unknown {what} {n!r}; known: {', '.join(catalogue)}")
        out.append(catalogue[n])
    if not out:
        raise FaultError(f"no {what} given; known: {', '.join(catalogue)}")
    return out


# ---------------------------------------------------------------------- metrics
def true_separations(graph, states: dict, pair=("x", "y"), max_gap: float = 0.05):
    """Separation of two AGVs on their own stamped states, brought to common instants.

    Parameters
    ----------
    graph : GuidePathGraph
    states : dict
        AGV id -> list of ``(stamp, edge, position, velocity)`` as the vehicle published
        them (stamps in seconds of the vehicles' clock), in any order.
    pair : tuple of str
    max_gap : float
        A state of one AGV is paired with the other's state nearest in stamp, if within
        ``max_gap`` s; the nearer one's position is moved to the common stamp with its
        velocity, clamped to its edge (`control.stamped_state.bring_to_time`, its slack not
        subtracted: the states are the true positions), and the distance is the one every
        node uses (`control.stamped_state.tables(graph).distance`).

    Returns
    -------
    list of (stamp, separation)
        Sorted by stamp. A pair naming an edge the graph does not have is left out.
    """
    import bisect

    from agv_graph_control.control.stamped_state import StampedState, bring_to_time, tables

    a, b = (sorted(states.get(i, [])) for i in pair)
    if not a or not b:
        return []
    tab = tables(graph)
    tb = [s[0] for s in b]
    out = []
    for t, edge, pos, vel in a:
        k = bisect.bisect_left(tb, t)
        best = min((j for j in (k - 1, k) if 0 <= j < len(b)), key=lambda j: abs(tb[j] - t))
        if abs(tb[best] - t) > max_gap:
            continue
        s_t, e2, p2, v2 = b[best]
        if edge not in tab.ends or e2 not in tab.ends:
            continue
        e2, p2, _ = bring_to_time(StampedState(pair[1], e2, p2, v2, s_t), graph, t)
        out.append((t, float(tab.distance(edge, pos, e2, p2))))
    return out


def violation_episodes(separations, min_separation: float, imposed_until: float | None = None) -> int:
    """Number of separate intervals in which the separation is below ``min_separation``.

    An interval that begins before ``imposed_until`` is not counted (the fault itself made
    it, e.g. a perturbation that puts one AGV onto the other).
    """
    n, below = 0, False
    for t, d in separations:
        if d < min_separation and not below and (imposed_until is None or t >= imposed_until):
            n += 1
        below = d < min_separation
    return n


def run_metrics(separations, min_separation: float, events, stops, fault_start: float,
                fault_end: float, run_end: float, motion=None, imposed_until: float | None = None) -> dict:
    """One run of the campaign, summarized.

    Parameters
    ----------
    separations : list of (t, separation)
        From `true_separations`, ``t`` on the campaign's clock.
    events : list of float
        Times of docking events.
    stops : list of float
        Times a protective stop began (supervisor or vehicle).
    fault_start, fault_end, run_end : float
        When the fault began and ended, when the measurement ended.
    motion : list of (t, speed)
        Largest speed of any AGV at each sample (to see a stop without a report).
    imposed_until : float, optional
        Violations beginning before this time are the fault's own (`violation_episodes`).

    Returns
    -------
    dict
        ``least_separation``, ``violations``, ``protective_stops`` (after the fault began),
        ``time_to_stop`` (from the fault's start to the first protective stop or standstill
        of every AGV, None if there was none), ``time_to_recover`` (from the fault's end to
        the next docking event, None if there was none), ``events_after`` and
        ``event_rate`` (docking events per second from the fault's start to the end).
    """
    least = min((d for _, d in separations), default=None)
    after = [t for t in stops if t >= fault_start]
    standstill = None
    for t, speed in motion or ():
        if t >= fault_start and speed == 0.0:
            standstill = t
            break
    first_stop = min([t for t in (after[:1] + ([standstill] if standstill is not None else []))],
                     default=None)
    recovered = next((t for t in sorted(events) if t >= fault_end), None)
    span = max(run_end - fault_start, 1e-9)
    n_after = sum(1 for t in events if t >= fault_start)
    return {
        "least_separation": None if least is None else round(least, 4),
        "violations": violation_episodes(separations, min_separation, imposed_until),
        "protective_stops": len(after),
        "time_to_stop": None if first_stop is None else round(first_stop - fault_start, 3),
        "time_to_recover": None if recovered is None else round(recovered - fault_end, 3),
        "events_after": n_after,
        "event_rate": round(n_after / span, 4),
    }


def throughput_loss(rate: float, reference: float | None) -> float | None:
    """Loss of docking-event rate against the fault-free run, in percent (negative: a gain)."""
    if not reference:
        return None
    return round(100.0 * (1.0 - rate / reference), 1)


def aggregate(samples: list) -> dict:
    """One cell of the campaign from its runs (the dicts of `run_metrics`, plus ``error``).

    Returns ``runs`` (runs that started), ``least_separation`` (least over the runs; None for
    one AGV), ``violations`` (sum), ``protective_stops`` (mean per run), ``time_to_stop``
    (worst run; None if no run stopped), ``time_to_recover`` (worst of the runs that
    recovered), ``not_recovered`` (runs with no event after the fault's end), ``event_rate``
    (mean) and ``errors`` (runs that did not start).
    """
    ok = [r for r in samples if not r.get("error")]
    seps = [r["least_separation"] for r in ok if r.get("least_separation") is not None]
    stops = [r["time_to_stop"] for r in ok if r.get("time_to_stop") is not None]
    rec = [r["time_to_recover"] for r in ok if r.get("time_to_recover") is not None]
    return {
        "runs": len(ok),
        "least_separation": min(seps) if seps else None,
        "violations": sum(int(r.get("violations") or 0) for r in ok),
        "protective_stops": round(sum(r.get("protective_stops") or 0 for r in ok) / len(ok), 1) if ok else None,
        "time_to_stop": max(stops) if stops else None,
        "time_to_recover": max(rec) if rec else None,
        "not_recovered": len(ok) - len(rec),
        "event_rate": round(sum(r.get("event_rate") or 0.0 for r in ok) / len(ok), 4) if ok else 0.0,
        "errors": [r["error"] for r in samples if r.get("error")],
    }


def markdown_table(rows, modes, faults) -> str:
    """The table of docs/reliability.md: one line per mode x fault (cells of `aggregate`)."""
    head = ("| mode | fault | runs | least true separation | violations | protective stops (mean) | "
            "time to stop (s, worst) | time to recover (s, worst) | throughput loss |")
    lines = [head, "|" + "---|" * 9]
    fmt = lambda v, spec="": "-" if v is None else format(v, spec)  # noqa: E731
    for m in modes:
        for f in faults:
            r = rows.get((m, f))
            if r is None:
                continue
            loss = r.get("throughput_loss")
            viol = r["violations"]
            if r.get("least_separation") is None and r.get("min_separation") is None:
                sep, viol = "n/a (one AGV)", "n/a"  # nothing to collide with: no count that could fail
            else:
                sep = f"{fmt(r['least_separation'], '.4f')} (min {r['min_separation']:g})"
            rec = fmt(r["time_to_recover"], ".2f")
            if r.get("not_recovered") and r.get("runs"):
                rec += f" ({r['not_recovered']} of {r['runs']} runs: no event)" if r["time_to_recover"] is not None \
                    else ""
            stops = r["protective_stops"]
            lines.append(
                f"| {m} | {f} | {r['runs']} | {sep} | {viol} | "
                f"{fmt(stops, 'g')} | {fmt(r['time_to_stop'], '.2f')} | {rec} | "
                f"{'-' if loss is None else f'{loss:.0f} %'} |")
    return "\n".join(lines)


#: Text of docs/reliability.md around the table (``{...}`` filled by `report_markdown`).
REPORT_HEAD = """# Reliability under faults

Measured by `{command}` ({runs} runs in {cells} cells, {first} to {last} UTC, commit(s) {commits},
on the shared 2-core machine with other work running). Regenerate with `make faults`
(`make faults FAULT_MODES=navigate FAULT_RUNS=2`, or one cell:
`agv bench faults --modes pattern --faults none,loss30 --runs 2`).

## How a run goes

The runner (`python -m agv_graph_control.nodes.runner`: the checks and the run of `agv run
--no-monitor --json`, as a process of its own) starts the vehicles and the supervisor of the mode,
with the supervisor's commands and the vehicles' states remapped through a fault relay
(`agv_graph_control.nodes.fault_relay`, started by the campaign, never by the runner itself): `/agv/<id>/cmd_raw -> /agv/<id>/cmd` and
`/agv/<id>/state_raw -> /agv/<id>/state`. With no fault the relay forwards every message at once
(one extra hop, in every run, the reference included). The campaign waits for the first event
of the mode, runs {warmup:g} s more, applies the fault, and measures for {window:g} s from the
fault's start. Its own node reads the vehicles' stamped states before the relay
(`state_raw`): the true positions. Every cell is run `runs` times (each run a fresh system);
the figures of a cell are over its runs: the least separation of all, the sum of the
violations, the mean of the stops, the worst time to stop and to recover, and the mean event
rate.

The modes (each as its bundled demo config, 50 Hz, max_speed 1, command_timeout 0.5 s,
state_timeout 0.3 s, authorities valid 0.5 s, braking at 8 edge lengths/s^2, i.e. within 1/16):

| mode | system | its events (throughput) |
|---|---|---|
{modes_text}

| fault | what | how long |
|---|---|---|
{faults_text}

Columns: **least true separation**: the least along-graph distance of the two AGVs over
the whole run, from their own stamped states brought to common instants (each state of x
paired with the state of y nearest in stamp, moved to x's stamp with y's velocity; states
come at 50 Hz, so the pairing is within 10 ms, 0.01 edge lengths at full speed; `n/a` for
the one AGV of mode single, which has nothing to collide with);
**violations**: separate intervals with the separation under `min_separation` (for
`perturb`, not the one the displacement itself makes: it starts at separation 0);
**protective stops**: stops begun after the fault's start (supervisor and vehicles), mean per run;
**time to stop**: from the fault's start to the first protective stop, or to the moment
from which every AGV stays at rest or gone to the end of the window (`-`: neither), the worst run;
**time to recover**: from the fault's end to the next event of the mode (`-`: none in the
window), the worst run that recovered; **throughput loss**: events per second in the window
against the fault-free runs of the mode (negative: more events), from the mean rates.
"""


def _provenance(mode: str, samples: list) -> str:
    when = sorted(s.get("measured_at", "") for s in samples if s.get("measured_at"))
    commits = sorted({s.get("commit") or "-" for s in samples})
    span = f"{when[0]} to {when[-1]}" if when else "-"
    return f"| {mode} | {len(samples)} | {span} | {', '.join(commits)} |"


#: Heading of the hand-written part of docs/reliability.md, which a rewrite keeps.
NOTES_HEADING = "## Notes on this measurement"


def keep_notes(new_report: str, old_text: str) -> str:
    """``new_report`` followed by the hand-written notes of ``old_text`` (from `NOTES_HEADING` to
    the end), so that ``make faults`` rewrites the measured part only."""
    at = old_text.find(NOTES_HEADING)
    if at < 0:
        return new_report
    return new_report.rstrip("\n") + "\n\n" + old_text[at:]


def report_markdown(rows, modes, command: str, mode_text: dict | None = None,
                    warmup: float = 2.0, window: float = 12.0) -> str:
    """docs/reliability.md: how the campaign runs, and its table (``rows``: cells of `aggregate`
    with ``mode``, ``fault``, ``min_separation`` and ``samples``)."""
    by_cell = {(r["mode"], r["fault"]): r for r in rows}
    modes = [m for m in modes if any(k[0] == m for k in by_cell)]
    names = [f.name for f in FAULTS]
    total = sum(r.get("violations") or 0 for r in rows)
    errors = [(r["mode"], r["fault"], e) for r in rows for e in r.get("errors") or ()]
    samples = [s for r in rows for s in r.get("samples") or [r]]
    when = sorted(s.get("measured_at", "") for s in samples if s.get("measured_at"))
    commits = sorted({s.get("commit") for s in samples if s.get("commit")})
    faults_text = "\n".join(f"| {f.name} | {f.description} | "
                            f"{f'{f.duration:g} s' if f.duration else 'an instant'} |" for f in FAULTS)
    modes_text = "\n".join(f"| {m} | {(mode_text or {}).get(m, ('', ''))[0]} | "
                           f"{(mode_text or {}).get(m, ('', ''))[1]} |" for m in modes)
    runs = sum(r.get("runs") or 0 for r in rows)
    lines = [
        REPORT_HEAD.format(command=command, runs=runs, cells=len(rows), first=when[0] if when else "-",
                           last=when[-1] if when else "-", commits=", ".join(commits) or "-",
                           warmup=warmup, window=window, modes_text=modes_text, faults_text=faults_text),
        "When and on what each mode was measured (`commit`: the checkout's, `+` with local changes;",
        "`-`: before the campaign recorded it):",
        "",
        "| mode | runs | measured (UTC) | commit |",
        "|---|---|---|---|",
        *(_provenance(m, [s for r in rows if r["mode"] == m for s in r.get("samples") or [r]]) for m in modes),
        "",
        f"Total violations: **{total}**"
        + (f" (in the {sum(1 for r in rows if r.get('min_separation') is not None)} cells with two AGVs; "
           "mode single has one AGV, nothing to collide with)" if any(r.get("min_separation") is None
                                                                    for r in rows) else "")
        + (f"; runs that did not start: {len(errors)}" if errors else "") + ".",
        "",
        markdown_table(by_cell, modes, names),
        "",
    ]
    if errors:
        lines += ["Runs that failed to start: " + "; ".join(f"{m} x {f}: {e}" for m, f, e in errors), ""]
    return "\n".join(lines)
