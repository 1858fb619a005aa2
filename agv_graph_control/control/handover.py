"""Hand-over of an AGV between two region supervisors: offer, accept, release (pure Python).

The region supervisors (`agv_graph_control.control.region_control`) run it. Messages may be lost, duplicated or reordered; each side retransmits its last
message every step until the answer arrives, and every message carries the hand-over's
*epoch* (above the owner's), so stale messages are recognised and dropped.

1. The owner O (epoch e) sends ``offer(agv, e')``, e' > e and above every epoch it offered
   before, repeatedly, while it still commands the AGV.
   It may ``abort`` (keep the AGV) as long as no ``accept`` has arrived.
2. The next region N answers every ``offer(e')`` it can take with ``accept(e')``.
3. O, on ``accept(e')``, stops commanding the AGV at once and sends ``release(e', t)``
   repeatedly, t the time of its last command; from then on it cannot take the AGV back.
4. N, on ``release(e', t)``, owns the AGV at epoch e', answers ``ack(e')``, and commands
   it only from ``t + validity`` on, when every authority O granted has expired.

So at most one supervisor commands the AGV at any time, and at every time it has exactly one
owner: O until N has the release (O's last authority lets the AGV stop safely meanwhile), N
after. Invariants checked by ``test/test_fleet_live.py`` under random loss, duplication and
reordering.

Each side also notes *since when* its role for an AGV holds (``since``: the time it took the
AGV, began releasing it, or gave it up), so that a watcher combining the sides' reports made at
different times can tell two commanding intervals that overlap from two reports of different
ages (`agv_graph_control.control.region_control.ownership_findings`).
"""

from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Message:
    """``kind`` is offer, accept, release, ack or abort; ``t`` the release's last command time."""

    kind: str
    agv: str
    epoch: int
    sender: str
    t: float = 0.0


class RegionSide:
    """One region supervisor's side of the hand-overs of the AGVs it owns or takes.

    Parameters
    ----------
    name : str
    validity : float
        The movement authorities' validity (s): the new owner commands from ``t + validity``
        on, ``t`` the old owner's last command. 0: from the release on (safe when the new owner
        grants against envelopes, `agv_graph_control.control.region_control`).
    """

    def __init__(self, name: str, validity: float):
        self.name = name
        self.validity = float(validity)
        self.owned: dict[str, int] = {}        # agv -> epoch
        self.start_at: dict[str, float] = {}   # agv -> time from which it may command it
        self.offering: dict[str, tuple] = {}   # agv -> (to, epoch)
        self.releasing: dict[str, tuple] = {}  # agv -> (to, epoch, t_last)
        self.accepting: dict[str, tuple] = {}  # agv -> (from, epoch)
        self.last_command: dict[str, float] = {}
        self.tried: dict[str, int] = {}        # agv -> epoch of its last offer
        # agv -> time of the last change of this side's role for it: took it (initially or on a
        # release), began releasing it (the accept: it stops commanding), gave it up (the ack).
        self.since: dict[str, float] = {}

    # ------------------------------------------------------------------ queries
    def commands(self, agv: str, t: float) -> bool:
        """May this side command ``agv`` at time ``t``?"""
        return (agv in self.owned and agv not in self.releasing
                and t >= self.start_at.get(agv, -float("inf")))

    def owns(self, agv: str) -> bool:
        """Owned here and not being released (this side's own view)."""
        return agv in self.owned and agv not in self.releasing

    def note_command(self, agv: str, t: float) -> None:
        self.last_command[agv] = t

    def commanding_since(self, agv: str) -> float:
        """Since when this side commands ``agv`` without a break (call while `commands` is true):
        the time it took it, or the ``start_at`` after it, whichever is later."""
        return max(self.since.get(agv, -float("inf")), self.start_at.get(agv, -float("inf")))

    # ------------------------------------------------------------------ actions
    def take_initial(self, agv: str, t: float = 0.0, epoch: int = 0) -> None:
        """Own ``agv`` at ``epoch`` from time ``t`` on (0: the fresh start of the fleet; a region
        joining a running fleet takes it above every epoch the other regions report)."""
        self.owned[agv] = int(epoch)
        self.since[agv] = float(t)

    def offer(self, agv: str, to: str) -> None:
        """Start handing ``agv`` over to region ``to`` (it must be owned, no hand-over under way)."""
        if agv not in self.owned or agv in self.offering or agv in self.releasing:
            raise ValueError(f"{self.name}: cannot offer {agv}: not owned or a hand-over is under way")
        # A fresh epoch for every offer: an answer to an aborted offer never counts for a new one.
        e = max(self.owned[agv], self.tried.get(agv, -1)) + 1
        self.tried[agv] = e
        self.offering[agv] = (to, e)

    def abort(self, agv: str) -> Message | None:
        """Give up an offer not yet accepted (keep the AGV); the abort message, or None."""
        if agv not in self.offering:
            return None
        to, e = self.offering.pop(agv)
        return Message("abort", agv, e, self.name)

    def outbox(self, t: float) -> list[tuple[str, Message]]:
        """The messages to (re)send this step: ``[(to, message)]``."""
        out = [(to, Message("offer", a, e, self.name)) for a, (to, e) in self.offering.items()]
        out += [(to, Message("release", a, e, self.name, tl)) for a, (to, e, tl) in self.releasing.items()]
        return out

    def receive(self, m: Message, t: float, can_take=lambda agv: True) -> list[tuple[str, Message]]:
        """Handle one message at time ``t``; the answers ``[(to, message)]``."""
        a = m.agv
        if m.kind == "offer":
            if self.owned.get(a, -1) >= m.epoch:
                return [(m.sender, Message("ack", a, m.epoch, self.name))]  # already taken
            if can_take(a):
                self.accepting[a] = (m.sender, m.epoch)
                return [(m.sender, Message("accept", a, m.epoch, self.name))]
            return []
        if m.kind == "abort":
            if self.accepting.get(a, (None, None))[1] == m.epoch:
                del self.accepting[a]
            return []
        if m.kind == "accept":
            if a in self.offering and self.offering[a][1] == m.epoch:
                to, e = self.offering.pop(a)
                self.releasing[a] = (to, e, self.last_command.get(a, t))
                self.since[a] = t   # no longer commanding it
                return [(to, Message("release", a, e, self.name, self.releasing[a][2]))]
            return []
        if m.kind == "release":
            # Taken only above every epoch this side held or offered: a late copy of a release
            # for an AGV this side has since handed on (at a higher epoch) is acknowledged only.
            if self.owned.get(a, -1) < m.epoch and self.tried.get(a, -1) < m.epoch:
                self.owned[a] = m.epoch
                self.start_at[a] = m.t + self.validity
                self.since[a] = t
                self.accepting.pop(a, None)
                # A hand-over of its own still unacknowledged (the AGV came back before the ack):
                # superseded by this higher epoch.
                self.releasing.pop(a, None)
                self.offering.pop(a, None)
            return [(m.sender, Message("ack", a, m.epoch, self.name))]
        if m.kind == "ack":
            r = self.releasing.get(a)
            if r is not None and r[1] == m.epoch:
                del self.releasing[a]
                if self.owned.get(a, -1) < m.epoch:
                    del self.owned[a]
                    self.start_at.pop(a, None)
                    self.since[a] = t   # given up
            return []
        raise ValueError(f"unknown message kind {m.kind!r}")


def owner(agv: str, sides) -> str | None:
    """The region that holds ``agv``: the side with its highest epoch (None if no side knows it).

    The release carries an epoch above the owner's, so the token is with O until N has the release, and
    with N from then on: exactly one owner at every instant, whatever is lost or late.
    """
    best = None
    for s in sides:
        e = s.owned.get(agv)
        if e is not None and (best is None or e > best[0]):
            best = (e, s.name)
    return None if best is None else best[1]
