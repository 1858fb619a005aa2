"""A fleet method's state as validated JSON: the replicas region supervisors exchange.

A region supervisor (`agv_graph_control.nodes.traffic`) that restarts, or whose copy of the
fleet method disagrees with another region's, takes another region's *replica* of the method.
It arrives over the network, so it is hostile input: it is never unpickled. It is a JSON object
of plain values and of arrays (``{"dtype": "i8" | "f8" | "b1", "shape": [...], "data": base64 of
the little-endian bytes}``, which keeps every float bit for bit, so that two replicas computing
from one state decide alike), and `load_method_state` checks every field against a declared
specification before anything is changed: its kind, dtype and shape, that every index lies in
its table (an AGV, a vertex, an edge, an arc), that floats are finite where they must be, then the
method's own invariants (the reserved lanes recounted from the routes in flight, the routes'
arcs joining their vertices, `FieldMethod.invariant_violations`). A replica that fails any check
is refused whole (`ReplicaError`, saying what is wrong); nothing is half loaded.

Only the *dynamic* state travels (reservations, routes, junction admissions, counters); what
`reset` derives from the layout and the settings (arc tables, the circulation, the junction
reach) the receiving side computes itself, from its own layout, which must be the sender's (a
fingerprint is compared). Methods with a specification here can be replicated: ``field`` (the
default of the ROS fleet). Others cannot (`replicable`).
"""

from __future__ import annotations

import base64
import binascii
import json
import math
import zlib

import numpy as np

#: The ``format`` field of a replica, and its version.
FORMAT = "agv_graph_control/fleet-replica"
VERSION = 1
#: Largest replica accepted (bytes of JSON text).
MAX_BYTES = 4_000_000
#: The array dtypes a replica may carry (always little-endian on the wire).
DTYPES = {"i8": np.dtype("<i8"), "f8": np.dtype("<f8"), "b1": np.dtype("|b1")}
#: Largest column count of a route table (routes are simple paths of the layout, plus look-ahead).
MAX_COLS_FACTOR = 4
#: Largest counter value accepted (a version, a statistic).
MAX_COUNT = 2 ** 53


class ReplicaError(ValueError):
    """A replica that is refused (the message says which field is wrong and what is right)."""


# ---------------------------------------------------------------------- arrays
def encode_array(a) -> dict:
    """``{"dtype", "shape", "data"}`` of an int, float or bool array."""
    a = np.asarray(a)
    if a.dtype.kind == "b":
        code = "b1"
    elif a.dtype.kind in "iu":
        code = "i8"
    elif a.dtype.kind == "f":
        code = "f8"
    else:
        raise TypeError(f"array of dtype {a.dtype}: only int, float and bool arrays travel")
    raw = np.ascontiguousarray(a, dtype=DTYPES[code]).tobytes()
    return {"dtype": code, "shape": list(a.shape), "data": base64.b64encode(raw).decode("ascii")}


def decode_array(d, name: str, dtype: str, ndim: int, max_size: int) -> np.ndarray:
    """The array of ``d`` (from `encode_array`), checked: dtype ``dtype``, ``ndim`` dimensions,
    at most ``max_size`` elements, exactly as many bytes as the shape says."""
    if not isinstance(d, dict) or set(d) != {"dtype", "shape", "data"}:
        raise ReplicaError(f"{name}: an array is an object with dtype, shape and data")
    if d["dtype"] != dtype:
        raise ReplicaError(f"{name}: dtype {d['dtype']!r}, expected {dtype!r}")
    shape = d["shape"]
    if (not isinstance(shape, list) or len(shape) != ndim
            or not all(isinstance(s, int) and not isinstance(s, bool) and 0 <= s <= max_size for s in shape)):
        raise ReplicaError(f"{name}: shape {shape!r}, expected {ndim} sizes of at most {max_size}")
    size = int(np.prod(shape)) if shape else 1
    if size > max_size:
        raise ReplicaError(f"{name}: {size} elements, at most {max_size}")
    if not isinstance(d["data"], str):
        raise ReplicaError(f"{name}: data is base64 text")
    try:
        raw = base64.b64decode(d["data"].encode("ascii"), validate=True)
    except (binascii.Error, ValueError, UnicodeEncodeError):
        raise ReplicaError(f"{name}: data is not base64") from None
    dt = DTYPES[dtype]
    if len(raw) != size * dt.itemsize:
        raise ReplicaError(f"{name}: {len(raw)} bytes for shape {shape} of {dtype}")
    out = np.frombuffer(raw, dtype=dt).reshape(shape)
    native = {"i8": np.int64, "f8": np.float64, "b1": np.bool_}[dtype]
    return out.astype(native)  # a writable copy in the native byte order


# ---------------------------------------------------------------------- the field method
#: The field method's dynamic state: name -> (dtype, shape in table sizes, value range).
#: Sizes: n AGVs, nv vertices, ne edges, na = 2 ne arcs, c the route tables' columns. A range
#: (lo, hi) is lo <= x < hi; "finite" / "finite_or_inf" for floats.
FIELD_ARRAYS = {
    "route_e": ("i8", ("n", "c"), (-1, "ne")),
    "route_a": ("i8", ("n", "c"), (-1, "na")),
    "route_v": ("i8", ("n", "c+1"), (-1, "nv")),
    "route_cum": ("f8", ("n", "c+1"), "finite"),
    "route_len": ("i8", ("n",), (0, "c")),
    "k": ("i8", ("n",), (0, "c")),
    "forward": ("b1", ("n",), None),
    "in_flight": ("b1", ("n",), None),
    "arc_count": ("i8", ("na",), (0, "n+1")),
    "holder": ("i8", ("nv",), (-1, "n")),
    "docked_at": ("i8", ("n",), (-1, "nv")),
    "override": ("i8", ("n",), (-1, "nv")),
    "leg_goal": ("i8", ("n",), (-1, "nv")),
    "leg_time": ("f8", ("n",), "finite"),
    "tried_version": ("i8", ("n",), (-1, MAX_COUNT)),
    "grant_time": ("f8", ("n",), "finite"),
    "regions.first": ("i8", ("nv",), (-1, "n")),
    "regions.second": ("i8", ("nv",), (-1, "n")),
    "regions.ahead": ("i8", ("n",), (-1, "nv")),
    "regions.behind": ("i8", ("n",), (-1, "nv")),
    "regions.overtaken": ("b1", ("n",), None),
    "regions.request_time": ("f8", ("n",), "finite_or_inf"),
    "regions.request_vertex": ("i8", ("n",), (-1, "nv")),
}
#: The field method's counters (whole numbers >= 0) and flags.
FIELD_COUNTS = ("version", "regions.decisions", "regions.y_decisions")
FIELD_FLAGS = ("_frozen",)
#: Methods that can be replicated.
SPECS = {"field": (FIELD_ARRAYS, FIELD_COUNTS, FIELD_FLAGS)}


def _not_replicable(method) -> str | None:
    """Why ``method`` has no replica format, or None if it has one."""
    name = getattr(method, "name", None)
    if name not in SPECS:
        return (f"method {getattr(method, 'name', method)!r} has no replica format "
                f"(replicable: {', '.join(SPECS)})")
    if getattr(method, "hold", False):
        return ("the field method with holding (hold=True, docs/fleet_design.md 4.7) has no replica "
                "format: its claims are not in it; use FieldMethod(hold=False)")
    return None


def replicable(method) -> bool:
    """Whether ``method`` (a `FleetMethod`) has a replica format (not the field method with
    holding, docs/fleet_design.md 4.7: its claims are not in the format)."""
    return _not_replicable(method) is None


def _get(obj, dotted: str):
    for part in dotted.split("."):
        obj = getattr(obj, part)
    return obj


def _set(obj, dotted: str, value) -> None:
    *head, last = dotted.split(".")
    for part in head:
        obj = getattr(obj, part)
    setattr(obj, last, value)


def layout_fingerprint(layout) -> dict:
    """What must match between the sender's layout and the receiver's."""
    names = "\n".join(layout.edge_names) + "\0" + "\n".join(layout.vertex_names)
    return {"name": str(layout.name), "n_edges": int(layout.n_edges), "n_vertices": int(layout.n_vertices),
            "crc": zlib.crc32(names.encode()) & 0xFFFFFFFF}


def method_state(method) -> dict:
    """The dynamic state of a reset ``method`` as plain JSON values (`ReplicaError` if the
    method has no replica format)."""
    why = _not_replicable(method)
    if why is not None:
        raise ReplicaError(why)
    arrays, counts, flags = SPECS[method.name]
    out = {"arrays": {k: encode_array(_get(method, k)) for k in arrays},
           "counts": {k: int(_get(method, k)) for k in counts},
           "flags": {k: bool(getattr(method, k, False)) for k in flags},
           "stats": {str(k): int(v) for k, v in method.stats.items()}}
    if method.name == "field":
        out["route_arcs"] = [encode_array(np.asarray(a, dtype=np.int64)) for a in method.route_arcs_store]
    return out


def _check_range(name, a, rng, sizes) -> None:
    if rng is None:
        return
    if rng == "finite":
        if not np.all(np.isfinite(a)):
            raise ReplicaError(f"{name}: every value must be finite")
        return
    if rng == "finite_or_inf":
        if np.any(np.isnan(a) | (a == -np.inf)):
            raise ReplicaError(f"{name}: every value must be finite or +inf")
        return
    lo, hi = (sizes[b] if isinstance(b, str) else b for b in rng)
    if a.size and (a.min() < lo or a.max() >= hi):
        raise ReplicaError(f"{name}: values from {int(a.min())} to {int(a.max())}, expected {lo} to {hi - 1}")


def load_method_state(method, d, n: int) -> None:
    """Put the state ``d`` (from `method_state`) into ``method``, a method of the same name
    already reset on this side's layout for ``n`` AGVs; every field is checked first.

    Raises
    ------
    ReplicaError
        A field is missing, of the wrong kind, size or range, or the routes and reservations
        are inconsistent (the method is then unchanged).
    """
    if not replicable(method):
        raise ReplicaError(f"method {getattr(method, 'name', method)!r} has no replica format")
    arrays, counts, flags = SPECS[method.name]
    if not isinstance(d, dict) or not {"arrays", "counts", "flags", "stats"} <= set(d):
        raise ReplicaError("the method state is an object with arrays, counts, flags and stats")
    lay = method.layout
    nv, ne = int(lay.n_vertices), int(lay.n_edges)
    max_cols = MAX_COLS_FACTOR * (nv + ne) + 64
    given = d["arrays"]
    if not isinstance(given, dict) or set(given) != set(arrays):
        raise ReplicaError(f"arrays: expected exactly {', '.join(arrays)}")
    # The route tables' width first (it sizes the others).
    re_ = decode_array(given["route_e"], "route_e", "i8", 2, n * (max_cols + 1))
    cols = int(re_.shape[1])
    if cols < 1 or cols > max_cols:
        raise ReplicaError(f"route_e: {cols} columns, expected 1 to {max_cols}")
    sizes = {"n": n, "nv": nv, "ne": ne, "na": 2 * ne, "c": cols, "c+1": cols + 1, "n+1": n + 1}
    new = {}
    for name, (dtype, shape, rng) in arrays.items():
        a = re_ if name == "route_e" else decode_array(given[name], name, dtype, len(shape),
                                                         max(sizes.values()) * (max_cols + 1))
        want = tuple(sizes[s] for s in shape)
        if a.shape != want:
            raise ReplicaError(f"{name}: shape {list(a.shape)}, expected {list(want)}")
        _check_range(name, a, rng, sizes)
        new[name] = a
    cnt = {}
    for name in counts:
        v = d["counts"].get(name) if isinstance(d["counts"], dict) else None
        if isinstance(v, bool) or not isinstance(v, int) or not 0 <= v < MAX_COUNT:
            raise ReplicaError(f"counts.{name}: {v!r}, expected a whole number >= 0")
        cnt[name] = v
    flg = {}
    for name in flags:
        v = d["flags"].get(name) if isinstance(d["flags"], dict) else None
        if not isinstance(v, bool):
            raise ReplicaError(f"flags.{name}: {v!r}, expected true or false")
        flg[name] = v
    stats = d["stats"]
    if not isinstance(stats, dict) or set(stats) != set(method.stats) or not all(
            isinstance(v, int) and not isinstance(v, bool) and 0 <= v < MAX_COUNT for v in stats.values()):
        raise ReplicaError(f"stats: expected whole numbers >= 0 for exactly {', '.join(method.stats)}")
    arcs = d.get("route_arcs")
    if not isinstance(arcs, list) or len(arcs) != n:
        raise ReplicaError(f"route_arcs: expected a list of {n} arrays")
    route_arcs = []
    for i, x in enumerate(arcs):
        a = decode_array(x, f"route_arcs[{i}]", "i8", 1, cols)
        _check_range(f"route_arcs[{i}]", a, (0, "na"), sizes)
        route_arcs.append(a)
    _check_field_consistency(lay, new, route_arcs, n)
    # Every check passed: load it all.
    for name, a in new.items():
        _set(method, name, a)
    for name, v in cnt.items():
        _set(method, name, v)
    for name, v in flg.items():
        setattr(method, name, v)
    method.stats = {k: int(stats[k]) for k in method.stats}
    method.route_arcs_store = route_arcs
    why = method.invariant_violations() if hasattr(method, "invariant_violations") else []
    if why:
        raise ReplicaError("the replica breaks the method's invariants: " + "; ".join(why))


def _check_field_consistency(lay, s, route_arcs, n: int) -> None:
    """The routes in flight join their vertices by their arcs, sit within their tables, and the
    reserved lanes are exactly the arcs still ahead of the AGVs in flight."""
    arc, src, dst, _ = lay.arcs()
    a_src = np.full(2 * lay.n_edges, -1, dtype=np.int64)
    a_dst = np.full(2 * lay.n_edges, -1, dtype=np.int64)
    a_src[arc], a_dst[arc] = src, dst
    count = np.zeros(2 * lay.n_edges, dtype=np.int64)
    cols = s["route_e"].shape[1]
    for i in np.flatnonzero(s["in_flight"]):
        m, k = int(s["route_len"][i]), int(s["k"][i])
        ra = route_arcs[i]
        if not (1 <= m < cols and 0 <= k < m and ra.size == m):
            raise ReplicaError(f"AGV slot {i}: a route of {m} arcs at index {k} ({ra.size} arcs stored, "
                               f"{cols} columns)")
        verts = s["route_v"][i, :m + 1]
        if (np.any(a_src[ra] != verts[:-1]) or np.any(a_dst[ra] != verts[1:])
                or np.any(s["route_a"][i, :m] != ra) or np.any(s["route_e"][i, :m] != ra // 2)):
            raise ReplicaError(f"AGV slot {i}: its route's arcs do not join its vertices")
        if not np.allclose(np.diff(s["route_cum"][i, :m + 1]), lay.length[ra // 2], rtol=1e-9, atol=1e-9):
            raise ReplicaError(f"AGV slot {i}: its route's distances are not its edges' lengths")
        np.add.at(count, ra[k:m], 1)
    if np.any(count != s["arc_count"]):
        raise ReplicaError("arc_count: the reserved lanes are not the arcs ahead of the AGVs in flight")


# ---------------------------------------------------------------------- text
def dumps(obj: dict) -> str:
    """Compact JSON text (no NaN or infinity: those travel inside arrays only)."""
    return json.dumps(obj, separators=(",", ":"), allow_nan=False)


def loads(text) -> dict:
    """The JSON object of ``text`` (str or bytes), refused if too large, not JSON, nested too
    deep, carrying NaN/Infinity literals, or of another format or version."""
    if isinstance(text, (bytes, bytearray)):
        if len(text) > MAX_BYTES:
            raise ReplicaError(f"a replica of {len(text)} bytes: at most {MAX_BYTES}")
        try:
            text = bytes(text).decode("utf-8")
        except UnicodeDecodeError:
            raise ReplicaError("a replica is UTF-8 JSON text") from None
    if not isinstance(text, str):
        raise ReplicaError("a replica is JSON text")
    if len(text) > MAX_BYTES:
        raise ReplicaError(f"a replica of {len(text)} characters: at most {MAX_BYTES}")

    def no_constant(c):
        raise ReplicaError(f"{c} is not a JSON number")

    try:
        d = json.loads(text, parse_constant=no_constant)
    except ReplicaError:
        raise
    except (ValueError, RecursionError) as exc:
        raise ReplicaError(f"not JSON ({type(exc).__name__}: {str(exc)[:80]})") from None
    if not isinstance(d, dict):
        raise ReplicaError("a replica is a JSON object")
    if d.get("format") != FORMAT or d.get("version") != VERSION:
        raise ReplicaError(f"format {d.get('format')!r} version {d.get('version')!r}: expected {FORMAT!r} "
                           f"version {VERSION}")
    return d


def finite(name: str, v) -> float:
    """``v`` as a finite float, else `ReplicaError` naming ``name``."""
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v):
        raise ReplicaError(f"{name}: {v!r}, expected a finite number")
    return float(v)


# ---------------------------------------------------------------------- disagreeing replicas
#: Seconds one replica may have an AGV in flight on a leg that another still has waiting for
#: it (docked at the leg's start, wanting its goal) before that counts as a disagreement (a
#: replica one step behind, or a reservation attempt put off one step, is not one).
ASYMMETRY_GRACE = 2.0
#: Longest route accepted in a decisions message (vertices).
MAX_ROUTE = 10_000


def decisions(method, ids) -> dict:
    """The decisions of a ``field`` method that every region's replica must share.

    ``legs``: agv -> the vertices of its reserved route (AGVs in flight); ``waiting``: agv ->
    [vertex docked at, vertex wanted] (docked, wanting a route); ``junctions``: vertex -> [first,
    second] (junctions with two AGVs admitted, in passage order). JSON values, for
    `/fleet/decisions`.
    """
    legs, waiting, junctions = {}, {}, {}
    target = np.where(method.override >= 0, method.override, method.leg_goal)
    for i, a in enumerate(ids):
        if method.in_flight[i]:
            m = int(method.route_len[i])
            legs[a] = [int(v) for v in method.route_v[i, :m + 1]]
        elif target[i] >= 0 and target[i] != method.docked_at[i]:
            waiting[a] = [int(method.docked_at[i]), int(target[i])]
    reg = method.regions
    for v in np.flatnonzero((reg.first >= 0) & (reg.second >= 0)):
        junctions[str(int(v))] = [ids[int(reg.first[v])], ids[int(reg.second[v])]]
    return {"legs": legs, "waiting": waiting, "junctions": junctions}


def parse_decisions(d, ids, n_vertices: int) -> dict:
    """Check a decisions object received from another region (`decisions`); `ReplicaError`
    saying what is wrong. Returns it with tuples for routes and pairs."""
    known = set(ids)

    def vertex(x, where):
        if isinstance(x, bool) or not isinstance(x, int) or not 0 <= x < n_vertices:
            raise ReplicaError(f"{where}: {x!r} is not a vertex index (0 to {n_vertices - 1})")
        return x

    if not isinstance(d, dict) or set(d) != {"legs", "waiting", "junctions"}:
        raise ReplicaError("decisions: an object with legs, waiting and junctions")
    out = {"legs": {}, "waiting": {}, "junctions": {}}
    for key in out:
        if not isinstance(d[key], dict):
            raise ReplicaError(f"decisions.{key}: an object")
    for a, route in d["legs"].items():
        if a not in known or not isinstance(route, list) or not 2 <= len(route) <= MAX_ROUTE:
            raise ReplicaError(f"decisions.legs[{a[:40]!r}]: an AGV of the fleet and a route of 2 or more vertices")
        out["legs"][a] = tuple(vertex(v, f"decisions.legs[{a!r}]") for v in route)
    for a, pair in d["waiting"].items():
        if a not in known or not isinstance(pair, list) or len(pair) != 2:
            raise ReplicaError(f"decisions.waiting[{a[:40]!r}]: an AGV of the fleet and [docked, wanted]")
        out["waiting"][a] = tuple(vertex(v, f"decisions.waiting[{a!r}]") for v in pair)
    for v, pair in d["junctions"].items():
        if not (isinstance(v, str) and v.isdigit()) or not isinstance(pair, list) or len(pair) != 2 \
                or not set(pair) <= known or pair[0] == pair[1]:
            raise ReplicaError(f"decisions.junctions[{str(v)[:20]!r}]: a vertex and two distinct AGVs")
        out["junctions"][vertex(int(v), "decisions.junctions")] = tuple(pair)
    return out


class ReplicaWatch:
    """Finds where two regions' replicas of the fleet method have decided differently.

    Compared, each time another region's `decisions` arrive, with this region's own:

    * the same leg (start and goal) reserved along different routes (the replicas reserved
      from different states: one of them commands its AGV along a route the other does not know);
    * the same two AGVs admitted to a junction in the opposite passage order;
    * an AGV in flight on a leg in one replica and still waiting for that leg in the other,
      for longer than ``grace`` seconds.

    The first two cannot come from one replica being a step behind the other (a leg is reserved
    once; a pair is admitted once), so they count at once.
    """

    def __init__(self, grace: float = ASYMMETRY_GRACE):
        self.grace = float(grace)
        self._since: dict = {}

    def compare(self, t: float, other: str, mine: dict, theirs: dict) -> list[str]:
        """The disagreements with region ``other`` at time ``t`` (empty: none), as sentences."""
        out = []
        for a, route in theirs["legs"].items():
            own = mine["legs"].get(a)
            if own is not None and tuple(own) != route and (own[0], own[-1]) == (route[0], route[-1]):
                out.append(f"{a}'s leg {route[0]}->{route[-1]} is reserved along {list(own)} here and "
                           f"{list(route)} in {other}")
        for v, pair in theirs["junctions"].items():
            own = mine["junctions"].get(v, mine["junctions"].get(str(v)))
            if own is not None and tuple(own) == pair[::-1]:
                out.append(f"junction {v}: {own[0]} passes first here, {pair[0]} in {other}")
        live = set()
        for a, here, there in ([(a, r, theirs["waiting"].get(a)) for a, r in mine["legs"].items()]
                               + [(a, r, tuple(mine["waiting"].get(a, ())) or None)
                                  for a, r in theirs["legs"].items()]):
            if there is None or (here[0], here[-1]) != tuple(there):
                continue
            key = (other, a, here[0], here[-1])
            live.add(key)
            since = self._since.setdefault(key, t)
            if t - since > self.grace:
                out.append(f"{a}'s leg {here[0]}->{here[-1]} has been in flight in one replica and waiting "
                           f"in the other ({other}) for {t - since:.1f} s")
        for key in [k for k in self._since if k[0] == other and k not in live]:
            del self._since[key]
        return out


# ---------------------------------------------------------------------- a resync that keeps one's own
#: Per-AGV rows of the field method (2-D route tables, then per-AGV values).
_ROUTE_TABLES = (("route_e", -1), ("route_a", -1), ("route_v", -1), ("route_cum", 0.0))
_PER_AGV = ("route_len", "k", "forward", "in_flight", "docked_at", "override", "leg_goal", "leg_time",
            "tried_version", "grant_time", "regions.ahead", "regions.behind", "regions.overtaken",
            "regions.request_time", "regions.request_vertex")


def keep_own(new, old, slots, own_decides: bool = False) -> None:
    """In ``new`` (a field method just loaded from another region's replica), put back what ``old``
    (this region's own replica) says of the AGVs in ``slots`` (the ones this region commands).

    The owner's decisions about its own AGVs are the ones they are carrying out (their routes,
    their admissions): a replica taken whole could hold another route for one of them, and the
    next step would fail on it (`FieldMethod._progress`). So the route tables and per-AGV values
    of those AGVs come from ``old``, those of every other AGV from ``new``; then the reserved
    lanes and the station holders are recounted from every AGV's route.

    Junctions (`junction_pairs`): the admitted AGVs of a junction are this region's own ones as
    ``old`` has them and the others as ``new`` has them (at most two: the others first, an own AGV
    without a place asks again). Their passage order is decided by one replica, the same one in
    both regions of a pair, so that two regions merging each other's replicas end with the same
    order: both own, ``old``; neither own, ``new``; one own and one not (the pair of AGVs of two
    regions), the replica of the *lower* region, ``old`` if ``own_decides`` (this region is the
    lower one) else ``new``. (Without that rule each region kept its own order of such a pair and
    took the other's for the other AGV: two regions resynchronising swapped their orders and kept
    disagreeing at every step.) The union of two regions' views may break the method's invariants,
    which only costs progress: safety is the authorities' and envelopes' (docs/ros.md, "Regions").
    """
    slots = [int(i) for i in slots]
    if not slots:
        return
    from .field_method import HOPS

    cap = max(new.route_e.shape[1], old.route_e.shape[1])
    if new.route_e.shape[1] < cap:
        new._grow(cap - HOPS - 3)
    reg, oreg = new.regions, old.regions
    own = set(slots)
    touched = np.flatnonzero(np.isin(reg.first, slots) | np.isin(reg.second, slots)
                             | np.isin(oreg.first, slots) | np.isin(oreg.second, slots))
    pairs = {int(v): junction_pairs(old, new, v, own, own_decides) for v in touched}
    for i in slots:
        for name, fill in _ROUTE_TABLES:
            row = getattr(new, name)[i]
            src = getattr(old, name)[i]
            row[:] = fill
            row[:src.shape[0]] = src
        for name in _PER_AGV:
            _get(new, name)[i] = _get(old, name)[i]
        new.route_arcs_store[i] = np.array(old.route_arcs_store[i], dtype=np.int64)
    for v, (admitted, dropped) in pairs.items():
        reg.first[v] = admitted[0] if admitted else -1
        reg.second[v] = admitted[1] if len(admitted) > 1 else -1
        for i in dropped:   # no place: it asks again
            if reg.ahead[i] == v:
                reg.ahead[i] = -1
            if reg.behind[i] == v:
                reg.behind[i] = -1
    # Reserved lanes and station holders, recounted from every AGV's route.
    count = np.zeros_like(new.arc_count)
    holder = np.full_like(new.holder, -1)
    for j in range(new.n):
        if new.in_flight[j]:
            m, k = int(new.route_len[j]), int(new.k[j])
            np.add.at(count, np.asarray(new.route_arcs_store[j][k:m], dtype=np.int64), 1)
            holder[new.route_v[j, m]] = j
            if k == 0:
                holder[new.route_v[j, 0]] = j
        elif new.docked_at[j] >= 0:
            holder[new.docked_at[j]] = j
    new.arc_count[:] = count
    new.holder[:] = holder
    new.version += 1


def junction_pairs(old, new, v: int, own, own_decides: bool) -> tuple[list, list]:
    """The admitted AGVs of junction ``v`` after `keep_own`, in passage order, and the own AGVs
    left without a place: ``(admitted, dropped)``.

    ``own``: this region's AGVs (slots). The members are the own AGVs ``old`` admits and the
    others ``new`` admits, the others first when there are more than two. Each pair is ordered by
    its deciding replica (``old`` for own pairs, ``new`` for the others' pairs, for a mixed pair
    ``old`` if ``own_decides`` else ``new``), an AGV absent from it after the ones present, ties
    by the other replica.
    """
    pn = [int(a) for a in (new.regions.first[v], new.regions.second[v]) if a >= 0]
    po = [int(a) for a in (old.regions.first[v], old.regions.second[v]) if a >= 0]
    others = [a for a in pn if a not in own]
    mine = [a for a in po if a in own]
    members = (others + mine)[:2]
    dropped = [a for a in mine if a not in members]
    kinds = {a in own for a in members}
    decide_old = kinds == {True} or (kinds == {True, False} and own_decides)
    first, second = (po, pn) if decide_old else (pn, po)

    def rank(a, pair):
        return pair.index(a) if a in pair else 2

    members.sort(key=lambda a: (rank(a, first), rank(a, second)))
    return members, dropped
