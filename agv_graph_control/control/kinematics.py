"""Vehicle kinematics on a guide-path graph, command validation and the state file.

Pure Python (no rclpy): the vehicle node is a thin adapter over this module.

A vehicle is at ``(edge, position)``, the distance from the edge's tail, and
moves with a commanded `Motion`: a signed speed along one edge (positive
towards the head) and, optionally, the edge to continue on when it reaches the
vertex it is heading for, with the speed to leave that vertex at.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Sequence
from dataclasses import dataclass
from typing import TYPE_CHECKING

# Motion and its reading live below this module (movement_authority needs them too); re-exported.
from agv_graph_control.control.motion import CommandError, Motion, motion_from_lists  # noqa: F401

if TYPE_CHECKING:
    from agv_graph_control.control.movement_authority import MovementAuthority

#: Positions this close to an end of an edge count as "at the vertex".
AT_VERTEX_TOL = 1e-9
#: Rounding of a stamp read as seconds (``sec + nanosec * 1e-9`` against a clock's nanoseconds * 1e-9,
#: up to 1e-7 s apart at 1e9 s): an authority is from the future only beyond it.
STAMP_TOL = 1e-6


class VehicleKinematics:
    """One AGV moving along the edges of a guide-path graph.

    Parameters
    ----------
    graph : agv_graph_control.graph.GuidePathGraph
        The guide-path graph.
    edge : str
        Initial edge.
    position : float
        Initial distance from the edge's tail, in ``[0, length]``.
    max_speed : float
        Speed limit (> 0); commanded speeds are saturated at it.
    """

    def __init__(self, graph, edge: str, position: float, max_speed: float):
        self.graph = graph
        edge, position = graph.check_position(edge, position)
        self.edge = edge
        self.position = float(position)
        self.max_speed = float(max_speed)
        self.velocity = 0.0
        #: The edge the vehicle was on before it last crossed a vertex.
        self.previous_edge: str | None = None
        self.motion: Motion | None = None
        #: Movement authority the vehicle holds (see `accept`, `follow`), its speed per route
        #: edge and the vehicle's speed along the route (negative: moving against it).
        self.authority = None
        self.route_speeds: list[float] = []
        self.route_speed = 0.0
        #: A newer authority could not be taken: brake until one is.
        self.brake_request = False

    # ------------------------------------------------------------------ geometry
    def displace(self, edge: str, position: float) -> None:
        """Put the vehicle at (edge, position) at once (a perturbation: pushed, towed, slipped).

        The current motion is dropped (the vehicle waits for a command that fits
        where it now is). Raises ValueError naming what is wrong with the position.
        """
        edge, position = self.graph.check_position(edge, float(position))
        self.edge, self.position = edge, float(position)
        self.previous_edge = None
        self.stop()
        self.authority, self.route_speed = None, 0.0

    def vertex(self) -> str | None:
        """The vertex the vehicle is at, None in the interior of its edge."""
        e = self.graph.edge(self.edge)
        if self.position <= AT_VERTEX_TOL:
            return e.tail
        if self.position >= e.length - AT_VERTEX_TOL:
            return e.head
        return None

    def _heading_vertex(self, edge: str, speed: float) -> str | None:
        e = self.graph.edge(edge)
        if speed < 0.0:
            return e.tail
        if speed > 0.0:
            return e.head
        return None

    def _check_leaves(self, edge: str, speed: float, vertex: str, what: str) -> None:
        e = self.graph.edge(edge)
        if vertex not in (e.tail, e.head):
            raise CommandError(f"{what} '{edge}' cannot be reached: it does not touch vertex "
                               f"'{vertex}' (edges at '{vertex}': "
                               f"{', '.join(self.graph.edges_at(vertex))})")
        if e.tail == vertex and speed < 0.0 or e.head == vertex and speed > 0.0:
            sign = "positive" if e.tail == vertex else "negative"
            raise CommandError(f"{what} '{edge}' leaves vertex '{vertex}' only with a {sign} "
                               f"speed (positive is towards the head '{e.head}'), got {speed:g}")

    # ------------------------------------------------------------------ commands
    def validate(self, motion: Motion) -> Motion:
        """Check that the vehicle can carry out ``motion`` from where it is.

        A command computed just before the vehicle crossed a vertex names the
        edge it has left and, as next edge, the one it is on: its continuation
        is returned in that case.

        Raises
        ------
        CommandError
            Unknown edge, an edge the vehicle cannot reach, a next edge that does
            not leave the vertex the motion heads for, or a speed that does not
            leave its vertex.
        """
        for name in (motion.edge, motion.next_edge):
            if name is not None and name not in self.graph.edges:
                raise CommandError(f"unknown edge '{name}' (edges of this graph: "
                                   f"{', '.join(self.graph.edge_names)})")
        if (motion.edge != self.edge and motion.edge == self.previous_edge
                and motion.next_edge == self.edge):
            motion = Motion(motion.next_edge, motion.next_speed)
        if motion.edge != self.edge:
            here = self.vertex()
            if here is None:
                raise CommandError(f"edge '{motion.edge}' cannot be reached: the vehicle is inside "
                                   f"edge '{self.edge}' at {self.position:.6g}, not at a vertex")
            self._check_leaves(motion.edge, motion.speed, here, "edge")
        if motion.next_edge is not None:
            e = self.graph.edge(motion.edge)
            ahead = self._heading_vertex(motion.edge, motion.speed)
            if ahead is None:
                # Standing still: a next edge is fine if it leaves either end.
                ends = (e.tail, e.head)
                if not any(motion.next_edge in self.graph.edges_at(v) for v in ends):
                    raise CommandError(f"next edge '{motion.next_edge}' touches neither end of "
                                       f"'{motion.edge}' ({e.tail}, {e.head})")
            else:
                self._check_leaves(motion.next_edge, motion.next_speed, ahead, "next edge")
        return motion

    def command(self, motion: Motion) -> Motion:
        """Validate ``motion`` and make it the current motion (see `validate`)."""
        self.motion = self.validate(motion)
        return self.motion

    def stop(self) -> None:
        """Drop the current motion (a protective stop)."""
        self.motion = None
        self.velocity = 0.0

    # ------------------------------------------------------------------ integration
    def _clip(self, v: float) -> float:
        return max(-self.max_speed, min(self.max_speed, v))

    def step(self, dt: float) -> str | None:
        """Advance by ``dt`` seconds with the current motion, saturated at ``max_speed``.

        Returns
        -------
        str or None
            The vertex crossed during the step (onto the next edge), if any.
        """
        m = self.motion
        if m is None or dt <= 0.0:
            self.velocity = 0.0
            return None
        if m.edge != self.edge:
            # Leaving the vertex we are at onto another edge (validated).
            here = self.vertex()
            e = self.graph.edge(m.edge)
            self.previous_edge, self.edge = self.edge, m.edge
            self.position = 0.0 if here == e.tail else e.length
        length = self.graph.edge(self.edge).length
        v = self._clip(m.speed)
        target = self.position + v * dt
        if 0.0 <= target <= length:
            self.position = target
            self.velocity = v
            return None
        # The vertex ahead is reached within the step.
        end = 0.0 if target < 0.0 else length
        t_hit = abs(end - self.position) / abs(v)
        self.position = end
        vertex = self.vertex()
        if m.next_edge is None:
            self.velocity = 0.0
            return None
        e2 = self.graph.edge(m.next_edge)
        v2 = self._clip(m.next_speed)
        start = 0.0 if vertex == e2.tail else e2.length
        self.previous_edge, self.edge = self.edge, m.next_edge
        self.position = min(max(start + v2 * (dt - t_hit), 0.0), e2.length)
        self.velocity = v2
        self.motion = Motion(m.next_edge, m.next_speed)
        return vertex


    # ------------------------------------------------------------------ movement authority
    def _speed_along(self, authority, s: float) -> float:
        k, _, _ = authority.point_at(s)
        seg = authority.segments[k]
        if seg.edge == self.edge:
            return self.velocity * seg.direction
        return abs(self.velocity)  # at the vertex where the route leaves this edge

    def accept(self, authority, speeds, deceleration: float) -> None:
        """Hold ``authority`` with the signed ``speeds`` per route edge (the command's velocities).

        Raises
        ------
        AuthorityError
            The vehicle is not on the route, cannot stop within it at ``deceleration`` from
            its speed, or a speed points against its route edge.
        """
        from agv_graph_control.control.movement_authority import TOL, AuthorityError, stopping_distance

        if len(speeds) != len(authority.segments):
            raise AuthorityError(f"a command needs one speed per route edge: {len(authority.segments)} "
                                 f"edges, {len(speeds)} speeds")
        for seg, v in zip(authority.segments, speeds):
            if v * seg.direction < 0.0 or (seg.direction == 0 and v != 0.0):
                raise AuthorityError(f"speed {v:g} on '{seg.edge}' points against its route "
                                     f"({seg.start:.6g} -> {seg.end:.6g})")
        s = authority.locate(self.graph, self.edge, self.position)
        if s is None:
            route = ", ".join(f"{g.edge}:{g.start:.4g}->{g.end:.4g}" for g in authority.segments)
            raise AuthorityError(f"the route {route} does not cover the vehicle at "
                                 f"{self.edge}:{self.position:.6g}")
        w = self._speed_along(authority, s)
        stop = stopping_distance(abs(w), deceleration)
        if (w > 0.0 and s + stop > authority.length + TOL) or (w < 0.0 and s - stop < -TOL):
            raise AuthorityError(f"the vehicle cannot stop within the route: {stop:.4g} to stop at speed "
                                 f"{abs(w):.4g}, route ends {authority.length - s if w > 0 else s:.4g} away")
        self.authority = authority
        self.route_speeds = [abs(float(v)) for v in speeds]
        self.route_speed = w

    @property
    def held_stamp(self) -> float:
        """Stamp of the authority held (0 for none): reported in every state."""
        return 0.0 if self.authority is None else self.authority.stamp

    def offer(self, authority: MovementAuthority, speeds: Sequence[float], now: float, deceleration: float,
              clock_bound: float = 0.0) -> str | None:
        """Consider a received authority at time ``now`` (the vehicle's clock).

        Returns None when it is taken; otherwise why not: ``"future"`` (stamped after ``now
        + clock_bound``: an authority answers a state the vehicle published, so its stamp is
        one of the vehicle's own and never ahead of its clock; taken, such a stamp would
        make every true authority after it read as outdated), ``"outdated"`` (not newer than
        the held one: a duplicate or a reordered message), ``"expired"``, or the reason
        `accept` gives, in which case the vehicle brakes until a newer authority is taken
        (the supervisor's latest intent does not fit where the vehicle is).
        """
        from agv_graph_control.control.movement_authority import AuthorityError

        if authority.stamp > now + clock_bound + STAMP_TOL:
            return "future"
        if self.authority is not None and authority.stamp <= self.authority.stamp:
            return "outdated"
        if now >= authority.expiry:
            return "expired"
        try:
            self.accept(authority, speeds, deceleration)
        except AuthorityError as exc:
            self.brake_request = True
            return str(exc)
        self.brake_request = False
        return None

    def authority_valid(self, now: float) -> bool:
        """True while an authority is held, unexpired at ``now``, and no brake is requested."""
        return self.authority is not None and now < self.authority.expiry and not self.brake_request

    def held_at_rest(self) -> bool:
        """True when the vehicle is at rest and its authority keeps it there: its limit is where
        the vehicle stands, or the commanded speed of the route edge it is on is 0."""
        a = self.authority
        if a is None or self.velocity != 0.0:
            return False
        s = a.locate(self.graph, self.edge, self.position)
        if s is None:
            return False
        k, _, _ = a.point_at(s)
        return a.length - s <= TOL_ROUTE or min(self.route_speeds[k], self.max_speed) <= 0.0

    def follow(self, dt: float, deceleration: float, go: bool = True) -> str | None:
        """Advance ``dt`` seconds along the held authority's route.

        With ``go`` the vehicle runs at its route edge's commanded speed (saturated at
        max_speed), capped so that it can always stop at ``deceleration`` before the limit;
        without ``go`` (authority expired, no command, protective stop) it brakes. It slows
        down at ``deceleration`` at most, speeds up at once, and never leaves the route.
        The step is exact in continuous time (`_advance`): within the tick the vehicle
        cruises, then brakes at ``deceleration`` where it must, so that reaching the limit
        costs the braking itself (``v / (2 deceleration)`` against an instant stop), not a
        tick-sized safety slack.

        Returns
        -------
        str or None
            The vertex crossed onto the next route edge, if any.
        """
        a = self.authority
        if a is None or dt <= 0.0:
            if a is None:
                self.velocity = self.route_speed = 0.0
            return None
        s = a.locate(self.graph, self.edge, self.position)
        if s is None:  # put elsewhere (a displacement): nothing to follow
            self.authority, self.velocity, self.route_speed = None, 0.0, 0.0
            return None
        w = self.route_speed
        k, _, _ = a.point_at(s)
        target = min(self.route_speeds[k], self.max_speed) if go else 0.0
        remaining = a.length - s
        if w < 0.0:
            travel, w_new = _brake(w, deceleration, dt)
        else:
            travel, w_new = _advance(w, target, remaining, deceleration, dt)
        s_new = s + travel
        if s_new >= a.length - TOL_ROUTE or s_new <= 0.0:
            s_new = min(max(s_new, 0.0), a.length)
            if s_new >= a.length - TOL_ROUTE or w_new < 0.0:
                w_new = 0.0
        k2, edge, d = a.point_at(s_new)
        crossed = None
        if edge != self.edge:
            crossed = self.graph.vertex_at(edge, d)
            self.previous_edge = self.edge
        self.edge, self.position = edge, d
        self.velocity = w_new * a.segments[k2].direction
        self.route_speed = w_new
        return crossed


#: Route positions this close to the limit count as having reached it (edge length units).
TOL_ROUTE = 1e-12


def _brake(w: float, deceleration: float, dt: float) -> tuple[float, float]:
    """(signed travel, end speed) of ``dt`` seconds of braking at ``deceleration`` from speed ``w``."""
    if math.isinf(deceleration) or abs(w) <= deceleration * dt:
        return (0.0 if math.isinf(deceleration) else math.copysign(w * w / (2.0 * deceleration), w)), 0.0
    sign = 1.0 if w > 0.0 else -1.0
    v = abs(w)
    return sign * (v * dt - 0.5 * deceleration * dt * dt), sign * (v - deceleration * dt)


def _advance(w: float, target: float, remaining: float, deceleration: float, dt: float) -> tuple[float, float]:
    """(travel, end speed) of ``dt`` seconds towards a limit ``remaining`` ahead, in continuous time.

    The vehicle goes from speed ``w >= 0`` to ``target >= 0`` (at once when faster, braking at
    ``deceleration`` when slower), cruises, and brakes at ``deceleration`` to stop exactly at
    the limit when it must: at every instant its speed v obeys v**2 <= 2 deceleration
    (distance left), so it never passes the limit and never brakes harder than
    ``deceleration``. A vehicle already too fast to stop in time (it cannot happen on an
    accepted authority) brakes at ``deceleration`` and is stopped at the limit.
    """
    remaining = max(0.0, remaining)
    if math.isinf(deceleration):
        if target * dt >= remaining:
            return remaining, 0.0
        return target * dt, target
    a = deceleration
    if w * w > 2.0 * a * remaining * (1.0 + 1e-12) + 1e-15:
        travel, v = _brake(w, a, dt)
        return (remaining, 0.0) if travel >= remaining else (travel, v)
    x, t, v = 0.0, 0.0, w
    if target < v:
        # Slowing down to the target: below the braking envelope, which it cannot meet while slowing.
        t1 = min((v - target) / a, dt)
        x += v * t1 - 0.5 * a * t1 * t1
        v -= a * t1
        t += t1
        if t >= dt:
            return min(x, remaining), max(v, 0.0)
    else:
        v = min(target, math.sqrt(2.0 * a * remaining))
    # Cruise at v up to the point from which braking at a stops at the limit.
    x_brake = remaining - v * v / (2.0 * a)
    if x_brake > x:
        if v <= 0.0:
            return x, 0.0
        t2 = (x_brake - x) / v
        if t + t2 >= dt:
            return x + v * (dt - t), v
        x, t = x_brake, t + t2
    t3 = dt - t
    if v <= a * t3:
        return remaining, 0.0
    return min(x + v * t3 - 0.5 * a * t3 * t3, remaining), v - a * t3


# ---------------------------------------------------------------------- state file
#: Longest record `save_state` writes in place (one page: written whole or not at all).
IN_PLACE_MAX = 4096
#: State files `save_state` keeps open for writing in place: path -> (fd, inode, record size).
_IN_PLACE: dict = {}


def save_state(path: str, agv_id: str, edge: str, position: float) -> None:
    """Write the vehicle's position to ``path`` so that it survives the death of the process at any
    instant (not a power loss: no fsync).

    The first write (and any write that does not fit) goes to a temporary file renamed over
    ``path``: the file is there whole or not at all. The record is padded with spaces (still JSON)
    to a size with room for longer positions and edge names, and the file is kept open: the next
    writes overwrite the record in place with one ``pwrite`` of at most one page, which the death
    of the process cannot cut in half (the kernel copies a page into the page cache whole before it
    acts on a kill). That is a few microseconds instead of a create, a write and a rename (60-90 us
    of CPU and 0.15-1.3 ms of wall time per write on this machine's ext4), which a vehicle pays up to
    20 times a second. A file removed or replaced meanwhile (another inode at ``path``) is written
    anew by the rename, and so is one of another size. `release_state` closes it (the vehicle's shutdown); only the process that
    holds the state file's lock (`lock_state_file`) writes it, so no reader meets a write half done.
    """
    data = json.dumps({"agv_id": agv_id, "edge": edge, "position": position}).encode("utf-8")
    held = _IN_PLACE.get(path)
    if held is not None:
        fd, ino, size = held
        try:
            st = os.stat(path)
            same = st.st_ino == ino and st.st_size == size
        except OSError:
            same = False
        if same and len(data) <= size and os.pwrite(fd, data.ljust(size), 0) == size:
            return
        release_state(path)
    size = -(-(len(data) + 64) // 64) * 64     # room for a longer position or edge name
    record = data.ljust(size) if size <= IN_PLACE_MAX else data
    tmp = f"{path}.tmp{os.getpid()}"
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, 0o666)   # as open(tmp, "w")
    try:
        view = memoryview(record)
        while view:
            view = view[os.write(fd, view):]
    finally:
        os.close(fd)
    os.replace(tmp, path)
    if size <= IN_PLACE_MAX:
        fd = os.open(path, os.O_WRONLY)
        _IN_PLACE[path] = (fd, os.fstat(fd).st_ino, size)


def release_state(path: str) -> None:
    """Close the state file `save_state` keeps open for ``path`` (nothing if none)."""
    held = _IN_PLACE.pop(path, None)
    if held is not None:
        os.close(held[0])


def lock_state_file(path: str, agv_id: str):
    """Hold ``path + '.lock'`` exclusively for as long as the returned file is open.

    Two vehicles given one state file would resume at one position (a collision made by
    software): the second one is refused. The lock ends with the process, however it ends.

    Raises
    ------
    ValueError
        When another process holds the lock (the message names it).
    """
    import fcntl

    lock_path = f"{path}.lock"
    f = open(lock_path, "a+", encoding="utf-8")
    try:
        fcntl.flock(f, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        f.seek(0)
        holder = f.read().strip() or "another process"
        f.close()
        raise ValueError(f"state_file {path} is in use by {holder}: give each vehicle its own "
                         "state_file") from None
    f.seek(0)
    f.truncate()
    f.write(f"vehicle {agv_id} (pid {os.getpid()})")
    f.flush()
    return f


def check_state_file(path: str) -> None:
    """Check that `save_state` can write ``path`` (its folder exists and is writable).

    Raises
    ------
    ValueError
        Saying what is wrong: a missing folder, a folder that is not writable, a path
        that is a folder.
    """
    if not path:
        return
    folder = os.path.dirname(os.path.abspath(path))
    if os.path.isdir(path):
        raise ValueError(f"state_file {path}: is a folder; give a file path, e.g. {os.path.join(path, 'x.json')}")
    if not os.path.isdir(folder):
        raise ValueError(f"state_file {path}: folder {folder} does not exist; create it or give a "
                         "path in an existing folder ('' for no state file)")
    tmp = f"{path}.tmp{os.getpid()}"
    try:
        with open(tmp, "w", encoding="utf-8"):
            pass
        os.remove(tmp)
    except OSError as exc:
        raise ValueError(f"state_file {path}: cannot write in folder {folder} ({exc.strerror or exc}); "
                         "give a writable path ('' for no state file)") from None


def load_state(path: str, graph, agv_id: str | None = None) -> tuple[str, float] | None:
    """Read a position saved by `save_state`; None when the file does not exist.

    Raises
    ------
    ValueError
        When the file is unreadable, names a position off the graph or, given ``agv_id``,
        was written by another AGV.
    """
    if not path or not os.path.exists(path):
        return None
    try:
        with open(path, encoding="utf-8") as f:
            data = json.load(f)
        edge, position = str(data["edge"]), float(data["position"])
        owner = data.get("agv_id")
    except (OSError, ValueError, KeyError, TypeError, AttributeError) as exc:
        raise ValueError(f"state file {path} is unreadable ({exc}); delete it to start from "
                         "initial_edge/initial_position") from None
    if agv_id is not None and owner != agv_id:
        raise ValueError(f"state file {path} belongs to AGV {owner!r}, not to {agv_id!r}: give each "
                         "vehicle its own state_file (or delete this one to start from "
                         "initial_edge/initial_position)")
    try:
        return graph.check_position(edge, position)
    except ValueError as exc:
        raise ValueError(f"state file {path} holds a position off the graph: {exc}; delete it "
                         "or give the graph it was written for") from None
