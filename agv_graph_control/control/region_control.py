"""One region supervisor's ownership of AGVs: who it commands, hand-overs at the border, its state file.

The ``traffic`` node with ``regions`` = k > 1 runs one region of a partition of the layout
(`agv_graph_control.control.regions`): it runs the fleet method on every AGV's stamped state
(`agv_graph_control.control.fleet_live.LiveFleet`, a replica of the same method in every
region) but grants movement authorities only to the AGVs it *commands*. This module decides
which those are, with the offer/accept/release protocol of
`agv_graph_control.control.handover` (one `RegionSide` per region):

* at a fresh start every region takes the AGVs standing in it (`location_region`: the region of
  the nearer end of the AGV's edge); every region computes the same partition and sees the same
  docked AGVs, so each AGV is taken by exactly one;
* an owned AGV whose location is another region is offered to it, every step until answered (the
  message is lost, late or duplicated: the epochs sort it out), and the offer is aborted if the AGV
  comes back before an accept; a region accepts an AGV it has a state of, located in it;
* the state (owned AGVs and their epochs, offers, releases, the epochs tried) is written to the
  region's state file atomically *before* any message that depends on it is sent, so a killed and
  restarted region resumes with the same ownership and never takes back an AGV it released;
* its status (`RegionControl.status`) says at which time it was made (``stamp``), since when the
  region commands each AGV it commands and since when it has not owned each other AGV, so that a
  watcher holding the latest status of every region (made at different times, arrived in any
  order) counts two commanders, or no owner, only for intervals that truly overlap
  (`ownership_findings`).

Messages travel as JSON objects ``{"kind", "agv", "epoch", "sender", "to", "t"}`` (docs/ros.md).
"""

from __future__ import annotations

import itertools
import json
import math
import os
from pathlib import Path

import numpy as np

from agv_graph_control.control.handover import Message, RegionSide
from agv_graph_control.control.regions import Partition, location_region
from agv_graph_control.fleet.simulator import AT_VERTEX_TOL

#: Message kinds of the hand-over protocol.
KINDS = ("offer", "accept", "release", "ack", "abort")


class HandoverMessageError(ValueError):
    """A hand-over message that is not one (the message says what is wrong)."""


def region_name(r: int) -> str:
    return f"r{int(r)}"


def encode(to: str, m: Message) -> str:
    """The JSON text of message ``m`` addressed to region ``to``."""
    return json.dumps({"kind": m.kind, "agv": m.agv, "epoch": int(m.epoch), "sender": m.sender,
                       "to": to, "t": float(m.t)})


def decode(text: str) -> tuple[str, Message]:
    """``(to, Message)`` from the JSON text; `HandoverMessageError` saying what is wrong."""
    try:
        d = json.loads(text)
    except (ValueError, RecursionError) as exc:
        raise HandoverMessageError(f"not JSON: {exc}") from None
    if not isinstance(d, dict):
        raise HandoverMessageError("a hand-over message is a JSON object")
    missing = [k for k in ("kind", "agv", "epoch", "sender", "to") if k not in d]
    if missing:
        raise HandoverMessageError(f"missing {', '.join(missing)}")
    if d["kind"] not in KINDS:
        raise HandoverMessageError(f"kind {d['kind']!r}: one of {', '.join(KINDS)}")
    epoch, t = d["epoch"], d.get("t", 0.0)
    if isinstance(epoch, bool) or not isinstance(epoch, int) or epoch < 0:
        raise HandoverMessageError(f"epoch {epoch!r}: a whole number >= 0")
    if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
        raise HandoverMessageError(f"t {t!r}: a finite time (s)")
    return str(d["to"]), Message(str(d["kind"]), str(d["agv"]), epoch, str(d["sender"]), float(t))


class RegionControl:
    """The AGVs one region supervisor owns and commands, and its hand-overs.

    Parameters
    ----------
    layout : FleetLayout
    partition : Partition
    region : int
        This region's index, in ``[0, partition.k)``.
    agv_ids : sequence of str
    validity : float
        The movement authorities' validity (s).
    state_file : path, optional
        Where the ownership is kept (JSON, written atomically on every change); None: nowhere.
    wait_for_expiry : bool
        If True, the new owner commands an AGV only once the old owner's last authority has
        expired (the protocol's conservative default, `RegionSide`), at the cost of a stop at
        every hand-over. Default False: it commands from the release on, which is safe here
        because every region grants against the *envelopes* of the AGVs it does not command
        (`LiveFleet.claims`): an authority the old owner granted, still valid and even unknown
        to the new owner, keeps ``min_separation`` from everything the new owner grants its
        other AGVs, and the vehicle takes only the newest authority (the new owner's answer a
        newer state). Never two commanders either way: the old owner stops at the accept,
        before it sends the release.

    Raises
    ------
    ValueError
        ``region`` out of range.
    """

    def __init__(self, layout, partition: Partition, region: int, agv_ids, validity: float,
                 state_file=None, wait_for_expiry: bool = False):
        if not 0 <= int(region) < partition.k:
            raise ValueError(f"region {region!r}: give 0 to {partition.k - 1} ({partition.k} regions)")
        self.layout = layout
        self.partition = partition
        self.region = int(region)
        self.name = region_name(region)
        self.ids = list(agv_ids)
        # RegionSide's validity only sets when a new owner may start: t_last + validity.
        self.side = RegionSide(self.name, validity if wait_for_expiry else 0.0)
        self.path = Path(state_file) if state_file else None
        self.started = False
        self.resumed = False
        self.joined = False      # started by joining a fleet other regions had started (`join`)
        self.started_at = 0.0    # the time of the start (or resume): since when it owned no other AGV
        self._written = None
        self.handovers_out = 0   # AGVs released to another region (acknowledged)
        self.handovers_in = 0    # AGVs taken from another region
        self.edge_index = {n: k for k, n in enumerate(layout.edge_names)}

    # ------------------------------------------------------------------ where an AGV is
    def location(self, state) -> int:
        """The region the AGV of ``state`` (a `StampedState`) is in."""
        return location_region(self.partition, self.layout, self.edge_index[state.edge], state.position)

    # ------------------------------------------------------------------ start, state file
    def load(self, t: float = 0.0) -> bool:
        """Resume from the state file if there is one (at time ``t``); True if it did.

        Raises
        ------
        ValueError
            The file is unreadable or belongs to another region or partition (the message says
            to delete it or to run with the same regions).
        """
        if self.path is None or not self.path.exists():
            return False
        try:
            d = json.loads(self.path.read_text(encoding="utf-8"))
            region, k = int(d["region"]), int(d["regions"])
            owned = {str(a): int(e) for a, e in d["owned"].items()}
            start_at = {str(a): float(t) for a, t in d.get("start_at", {}).items()}
            offering = {str(a): (str(to), int(e)) for a, (to, e) in d.get("offering", {}).items()}
            releasing = {str(a): (str(to), int(e), float(tl)) for a, (to, e, tl) in d.get("releasing", {}).items()}
            tried = {str(a): int(e) for a, e in d.get("tried", {}).items()}
            since = {str(a): float(x) for a, x in d.get("since", {}).items()}
        except (OSError, ValueError, KeyError, TypeError, AttributeError, RecursionError) as exc:
            raise ValueError(f"region state file {self.path} is unreadable ({exc}): delete it to start "
                             "afresh (only when every AGV is docked)") from None
        if (region, k) != (self.region, self.partition.k):
            raise ValueError(f"region state file {self.path} is region {region} of {k}, this supervisor is "
                             f"region {self.region} of {self.partition.k}: give each region its own file, "
                             "or delete it")
        unknown = sorted(set(owned) - set(self.ids))
        if unknown:
            raise ValueError(f"region state file {self.path} owns unknown AGVs {', '.join(unknown)}: the "
                             "fleet changed; delete the file (with every AGV docked)")
        s = self.side
        s.owned, s.start_at, s.offering, s.releasing, s.tried = owned, start_at, offering, releasing, tried
        # A file written before `since` was kept: its roles hold from the resume on (later than the
        # truth: a watcher may miss an overlap from before the kill, never count a false one).
        s.since = {**{a: float(t) for a in owned}, **since}
        self.started_at = float(t)
        self.started = self.resumed = True
        self._written = self._text()
        return True

    def start(self, states, t: float = 0.0) -> None:
        """A fresh start at time ``t``: take the AGVs located in this region (``states``: agv_id ->
        StampedState)."""
        for a in self.ids:
            if self.location(states[a]) == self.region:
                self.side.take_initial(a, t)
        self.started_at = float(t)
        self.started = True
        self.save()

    def docked(self, state) -> bool:
        """True if the AGV of ``state`` (a `StampedState`) stands on a station vertex."""
        e = self.edge_index[state.edge]
        ln = float(self.layout.length[e])
        v = (self.layout.tail[e] if state.position <= AT_VERTEX_TOL else
             self.layout.head[e] if state.position >= ln - AT_VERTEX_TOL else -1)
        return v >= 0 and self.layout.station_of_vertex[v] >= 0

    def join_refusal(self, states, owned_elsewhere, t: float, commanded_within: float) -> str | None:
        """Why this region cannot yet join a fleet that other regions have started, or None.

        Parameters
        ----------
        states : dict
            agv_id -> (StampedState, held): ``held`` the stamp of the authority the vehicle holds.
        owned_elsewhere : set of str
            The AGVs the other regions report owning (their latest statuses).
        t : float
            Now, on the clock of the authorities' stamps.
        commanded_within : float
            An AGV whose authority is younger than this (s) is being commanded by someone.

        An AGV no region owns is docked where it was at the fleet's start (nobody has commanded
        it); one that is not was commanded by a region that lost its state (restarted without
        its state file): refused, saying what to do, as the join would take it at a stale epoch
        or not at all (one being handed over, located in another region). The refusal is
        checked again every step (statuses of different ages may both miss an AGV being handed
        over). An AGV located here that no region reports owning but that holds a young
        authority is commanded by a region whose status is older than its authority: wait until
        its authority is old (nobody commands it) or its owner's status names it.
        """
        lost = [a for a in self.ids if a not in owned_elsewhere and not self.docked(states[a][0])]
        if lost:
            return (f"joining: {', '.join(lost)} owned by no region and not docked at a station: a region that "
                    "commanded it lost its state (restarted without its state file?); restart that region "
                    "with its state file, or stop the fleet, dock every AGV and delete every region's state file")
        for a in self.ids:
            st, held = states[a]
            if a in owned_elsewhere or self.location(st) != self.region:
                continue
            if held > 0.0 and t - held < commanded_within:
                return (f"joining: {a} is in region {self.name} and holds an authority {t - held:.2f} s old "
                        "that no region's status accounts for; waiting for it to expire")
        return None

    def join(self, states, owned_elsewhere, t: float = 0.0, epochs=None) -> list[str]:
        """Join, at time ``t``, a fleet that other regions started: take the AGVs located in this
        region that no other region owns (``states``: agv_id -> StampedState). Those were docked
        here at the fleet's start and nobody has commanded them since (no region takes an AGV
        but at its start or by a hand-over, and this one answered none); the AGVs another region
        owns stay its own until it hands them over. Each is taken above the highest epoch the
        other regions report for it (``epochs``: agv_id -> epoch, their statuses' ``epochs``), so
        that its next hand-over is taken wherever it was offered before. Returns the AGVs taken."""
        epochs = epochs or {}
        taken = [a for a in self.ids if a not in owned_elsewhere and self.location(states[a]) == self.region]
        for a in taken:
            self.side.take_initial(a, t, epochs.get(a, -1) + 1)
        self.started_at = float(t)
        self.started = self.joined = True
        self.save()
        return taken

    def _text(self) -> str:
        s = self.side
        return json.dumps({"region": self.region, "regions": self.partition.k, "owned": s.owned,
                           "start_at": s.start_at, "offering": s.offering, "releasing": s.releasing,
                           "tried": s.tried, "since": s.since}, sort_keys=True)

    def save(self) -> None:
        """Write the state file if the state changed (atomically: write, then rename)."""
        text = self._text()
        if text == self._written or self.path is None:
            self._written = text
            return
        tmp = self.path.with_name(self.path.name + ".tmp")
        self.path.parent.mkdir(parents=True, exist_ok=True)
        with open(tmp, "w", encoding="utf-8") as f:
            f.write(text)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, self.path)
        self._written = text

    # ------------------------------------------------------------------ queries
    def commanded(self, t: float) -> set:
        """The AGVs this region grants authorities to at time ``t``."""
        return {a for a in self.ids if self.side.commands(a, t)}

    def commanding(self, t: float) -> dict:
        """The AGVs this region grants authorities to at time ``t``, each with the time since which
        it has commanded it without a break if it took it from another region (a release), else
        ``-inf`` (taken at the fresh start: no other region ever commanded it). What
        `LiveFleet.step` takes as ``commanded`` for the yield rule's hand-over guards."""
        s = self.side
        return {a: (s.commanding_since(a) if a in s.start_at else -math.inf) for a in self.commanded(t)}

    def owned(self) -> dict:
        """agv -> epoch of the AGVs this region holds (those being released included)."""
        return dict(self.side.owned)

    def note_commands(self, agvs, t: float) -> None:
        for a in agvs:
            self.side.note_command(a, t)

    # ------------------------------------------------------------------ protocol
    def plan(self, t: float, states) -> list[tuple[str, Message]]:
        """Start (or abort) hand-overs from ``states``; the messages to send this step.

        The state file is written before this returns: send the messages only after.
        """
        if not self.started:
            return []
        out = []
        s = self.side
        for a in self.ids:
            st = states.get(a)
            if st is None:
                continue
            where = self.location(st)
            if a in s.offering:
                to = s.offering[a][0]
                if where == self.region or region_name(where) != to:
                    # Back before an accept (keep it), or on into a third region (offer it there next).
                    out.append((to, s.abort(a)))
            elif s.owns(a) and where != self.region:
                s.offer(a, region_name(where))
        self.save()
        return out

    def receive(self, to: str, m: Message, t: float, states) -> list[tuple[str, Message]]:
        """Handle one message (addressed to ``to``); the answers to send after the state file is written."""
        if to != self.name or not self.started or m.agv not in self.ids:
            return []
        before = set(self.side.owned)

        def can_take(agv):
            st = states.get(agv)
            return st is not None and self.location(st) == self.region

        answers = self.side.receive(m, t, can_take)
        after = set(self.side.owned)
        self.handovers_in += len(after - before)
        self.handovers_out += len(before - after)
        self.save()
        return answers

    def outbox(self, t: float) -> list[tuple[str, Message]]:
        """The offers and releases to retransmit this step."""
        return self.side.outbox(t) if self.started else []

    def status(self, t: float) -> dict:
        """The ownership part of the region's status at time ``t`` (docs/ros.md, ``fleet_status``)."""
        s = self.side
        commanding = sorted(self.commanded(t))
        return {"region": self.region, "regions": self.partition.k, "owned": dict(s.owned),
                "commanding": commanding, "stamp": float(t),
                "commanding_since": {a: _finite(s.commanding_since(a), self.started_at) for a in commanding},
                "unowned_since": {a: s.since.get(a, self.started_at) for a in self.ids if a not in s.owned},
                "offering": {a: list(v) for a, v in s.offering.items()},
                "releasing": {a: [v[0], v[1]] for a, v in s.releasing.items()},
                "handovers_in": self.handovers_in, "handovers_out": self.handovers_out,
                "resumed": self.resumed, "joined": self.joined, "epochs": self.epochs()}

    def epochs(self) -> dict:
        """agv -> the highest epoch this region has held or offered it at (AGVs it has known only)."""
        s = self.side
        known = dict(s.tried)
        for a, e in s.owned.items():
            known[a] = max(e, known.get(a, -1))
        return known


def _finite(x: float, otherwise: float) -> float:
    return x if math.isfinite(x) else float(otherwise)


def _interval(d: dict, key: str, agv: str) -> tuple[float, float]:
    """``[since, stamp]`` of ``agv`` in status ``d`` under ``key``; a bound the status does not give
    is infinite (a status without them is taken to hold at every time)."""
    lo = (d.get(key) or {}).get(agv)
    hi = d.get("stamp")
    return (-math.inf if lo is None else float(lo), math.inf if hi is None else float(hi))


def ownership_findings(statuses: dict, agv_ids, clock_bound: float = 0.0) -> dict:
    """Check the ownership reported in the latest status of every region.

    Each region's status holds at its ``stamp``, and its roles since the times it gives: region R
    commanded AGV a throughout ``[commanding_since[a], stamp]`` and owned no a throughout
    ``[unowned_since[a], stamp]``. Statuses reach a watcher in any order and at different ages (a
    status of the old owner made before a hand-over beside the new owner's made after it), so
    two lists naming one AGV are not yet two commanders: two are counted only if their commanding
    intervals overlap by more than ``clock_bound`` (the bound on the difference between the
    regions' clocks, as the vehicles' ``clock_bound``), and no owner only if the intervals of
    every region's not owning the AGV do.

    Parameters
    ----------
    statuses : dict
        region -> its latest status (`RegionControl.status` fields).
    agv_ids : sequence of str
    clock_bound : float
        Bound (s) on the difference between the regions' clocks.

    Returns
    -------
    dict
        ``two_commanders``: ``[(agv, [regions], {region: [since, stamp]})]`` commanded by two for
        overlapping times; ``apparent``: the same for AGVs listed by two whose intervals are
        disjoint (reports of different ages); ``no_owner``: ``[(agv, {region: [since, stamp]})]``;
        ``apparent_no_owner``: the same for AGVs no status lists as owned whose intervals of not
        owning are disjoint; ``owners``: agv -> (epoch, region) holding it at the highest epoch.
    """
    bound = float(clock_bound)
    by: dict = {}
    best: dict = {}
    for r, d in statuses.items():
        for a in d.get("commanding", []):
            by.setdefault(a, {})[r] = _interval(d, "commanding_since", a)
        for a, e in (d.get("owned") or {}).items():
            if a not in best or e > best[a][0]:
                best[a] = (e, r)
    two, apparent = [], []
    for a, ivs in by.items():
        if len(ivs) < 2:
            continue
        both = sorted({r for p, q in itertools.combinations(sorted(ivs), 2)
                       if min(ivs[p][1], ivs[q][1]) - max(ivs[p][0], ivs[q][0]) > bound for r in (p, q)})
        table = {r: list(iv) for r, iv in sorted(ivs.items())}
        if both:
            two.append((a, both, table))
        else:
            apparent.append((a, sorted(ivs), table))
    none, unowned_apparent = [], []
    for a in agv_ids:
        if a in best or not statuses:
            continue
        ivs = {r: _interval(d, "unowned_since", a) for r, d in sorted(statuses.items())}
        table = {r: list(iv) for r, iv in ivs.items()}
        if min(iv[1] for iv in ivs.values()) - max(iv[0] for iv in ivs.values()) > bound:
            none.append((a, table))
        else:
            unowned_apparent.append((a, table))
    return {"two_commanders": two, "apparent": apparent, "no_owner": none,
            "apparent_no_owner": unowned_apparent, "owners": best}


def region_of_vertices(partition: Partition, layout) -> dict:
    """vertex name -> region index (for reports and markers)."""
    return {layout.vertex_names[v]: int(r) for v, r in enumerate(np.asarray(partition.vertex_region))}
