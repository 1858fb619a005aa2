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
  restarted region resumes with the same ownership and never takes back an AGV it released.

Messages travel as JSON objects ``{"kind", "agv", "epoch", "sender", "to", "t"}`` (docs/ros.md).
"""

from __future__ import annotations

import json
import math
import os
from pathlib import Path

import numpy as np

from agv_graph_control.control.handover import Message, RegionSide
from agv_graph_control.control.regions import Partition, location_region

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
        self._written = None
        self.handovers_out = 0   # AGVs released to another region (acknowledged)
        self.handovers_in = 0    # AGVs taken from another region
        self.edge_index = {n: k for k, n in enumerate(layout.edge_names)}

    # ------------------------------------------------------------------ where an AGV is
    def location(self, state) -> int:
        """The region the AGV of ``state`` (a `StampedState`) is in."""
        return location_region(self.partition, self.layout, self.edge_index[state.edge], state.position)

    # ------------------------------------------------------------------ start, state file
    def load(self) -> bool:
        """Resume from the state file if there is one; True if it did.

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
        except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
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
        self.started = self.resumed = True
        self._written = self._text()
        return True

    def start(self, states) -> None:
        """A fresh start: take the AGVs located in this region (``states``: agv_id -> StampedState)."""
        for a in self.ids:
            if self.location(states[a]) == self.region:
                self.side.take_initial(a)
        self.started = True
        self.save()

    def _text(self) -> str:
        s = self.side
        return json.dumps({"region": self.region, "regions": self.partition.k, "owned": s.owned,
                           "start_at": s.start_at, "offering": s.offering, "releasing": s.releasing,
                           "tried": s.tried}, sort_keys=True)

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
        s = self.side
        return {"region": self.region, "regions": self.partition.k, "owned": dict(s.owned),
                "commanding": sorted(self.commanded(t)),
                "offering": {a: list(v) for a, v in s.offering.items()},
                "releasing": {a: [v[0], v[1]] for a, v in s.releasing.items()},
                "handovers_in": self.handovers_in, "handovers_out": self.handovers_out,
                "resumed": self.resumed}


def region_of_vertices(partition: Partition, layout) -> dict:
    """vertex name -> region index (for reports and markers)."""
    return {layout.vertex_names[v]: int(r) for v, r in enumerate(np.asarray(partition.vertex_region))}
