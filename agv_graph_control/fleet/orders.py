"""Lifelong transport orders: a closed system with N orders in flight (docs/fleet_design.md section 2).

An order is a pair (pick station, drop station), with a dwell at each. Three sources:

* ``random:SEED``: uniform over ordered pairs of distinct stations, one new order released
  whenever one completes (N in flight);
* a YAML file ``orders: [[PICK, DROP], ...]``: released in file order, N in flight, until the
  list is exhausted;
* a YAML file ``agvs: [[S1, S2, S3, S4, ...], ...]``: one station sequence per AGV, read as
  the orders (S1, S2), (S3, S4), ... and repeated for ever.

Released orders are assigned to idle AGVs by `scipy.optimize.linear_sum_assignment` on the
along-graph distance from each AGV to each pick station.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .layout import FleetLayout, LayoutError


class OrderError(ValueError):
    """Malformed orders; the message says what is wrong and what would be right."""


@dataclass(frozen=True)
class OrderSpec:
    """Where orders come from.

    Attributes
    ----------
    kind : str
        ``"random"``, ``"pairs"`` or ``"sequences"``.
    seed : int
        Seed of the random stream (``kind == "random"``).
    pairs : tuple of (int, int)
        Station indices (into ``layout.stations``) of each order (``kind == "pairs"``).
    sequences : tuple of tuple of int
        Station indices per AGV (``kind == "sequences"``).
    """

    kind: str
    seed: int = 0
    pairs: tuple = ()
    sequences: tuple = ()


def parse_orders(text, layout: FleetLayout, agvs: int) -> OrderSpec:
    """Parse ``random:SEED`` or the path of an orders YAML file; `OrderError` if malformed."""
    text = str(text).strip()
    if text.startswith("random"):
        name, colon, seed = text.partition(":")
        if name == "random" and (not colon or seed.strip().isdigit()):
            return OrderSpec("random", seed=int(seed) if colon else 0)
        raise OrderError(f"cannot read orders {text!r}: write random:SEED with a non-negative "
                         "integer seed, e.g. random:3, or the path of an orders YAML file")
    import yaml

    from agv_graph_control.graph.guide_path import GraphError
    from agv_graph_control.graph.yaml_io import NameLoader

    path = Path(text)
    try:
        # Station names as written: YAML 1.1 read a station `yes` as True.
        data = yaml.load(path.read_text(encoding="utf-8"), Loader=NameLoader)
    except FileNotFoundError:
        raise OrderError(f"orders file '{text}' not found; give random:SEED or a YAML file "
                         "with 'orders: [[PICK, DROP], ...]' or 'agvs: [[S1, S2, ...], ...]'") from None
    except UnicodeDecodeError as exc:
        raise OrderError(f"orders file '{text}' is not UTF-8 text (byte {exc.start}: "
                         f"{exc.reason}); give a YAML file with 'orders: [[PICK, DROP], ...]' "
                         "or 'agvs: [[S1, S2, ...], ...]'") from None
    except (OSError, yaml.YAMLError, GraphError, RecursionError) as exc:
        raise OrderError(f"cannot read orders file '{text}': {str(exc)[:300]}") from None
    return orders_from_dict(data, layout, agvs, source=text)


def _station(layout: FleetLayout, name, where: str) -> int:
    if name is None or isinstance(name, bool):
        raise OrderError(f"{where}: a station reads as {'null' if name is None else 'a boolean'} in YAML "
                         "(an unquoted null, ~, true or false); quote the station name, e.g. \"null\" "
                         "or \"true\"")
    if not isinstance(name, (str, int)):
        raise OrderError(f"{where}: {name!r} is not a station name; give the name of a station, e.g. "
                         f"{layout.station_names[0]!r}")
    try:
        return layout.station_index(str(name))
    except LayoutError as exc:
        raise OrderError(f"{where}: {exc}") from None


def orders_from_dict(data, layout: FleetLayout, agvs: int, source: str = "orders") -> OrderSpec:
    """Build an `OrderSpec` from parsed YAML (``orders:`` pairs or ``agvs:`` sequences)."""
    if not isinstance(data, dict) or len(set(data) & {"orders", "agvs"}) != 1 or \
            set(data) - {"orders", "agvs", "description"}:
        raise OrderError(f"{source}: an orders file is a mapping with exactly one of 'orders' "
                         "(a list of [PICK, DROP]) or 'agvs' (one list of stations per AGV)")
    if "orders" in data:
        items = data["orders"]
        if not isinstance(items, list) or not items:
            raise OrderError(f"{source}: 'orders' must be a non-empty list of [PICK, DROP]")
        pairs = []
        for k, item in enumerate(items):
            if not isinstance(item, (list, tuple)) or len(item) != 2:
                raise OrderError(f"{source}: order {k} is {item!r}; write [PICK, DROP]")
            p = _station(layout, item[0], f"{source}: order {k}")
            d = _station(layout, item[1], f"{source}: order {k}")
            if p == d:
                raise OrderError(f"{source}: order {k} picks and drops at the same station "
                                 f"'{item[0]}'; pick and drop must differ")
            pairs.append((p, d))
        return OrderSpec("pairs", pairs=tuple(pairs))
    seqs = data["agvs"]
    if not isinstance(seqs, list) or len(seqs) != agvs:
        raise OrderError(f"{source}: 'agvs' must list one station sequence per AGV ({agvs} "
                         f"sequences for {agvs} AGVs), got "
                         f"{len(seqs) if isinstance(seqs, list) else type(seqs).__name__}")
    out = []
    for i, seq in enumerate(seqs):
        if not isinstance(seq, list) or len(seq) < 2 or len(seq) % 2:
            raise OrderError(f"{source}: the sequence of AGV {i} must be a list of an even "
                             "number (>= 2) of stations, read as orders (S1, S2), (S3, S4), ...")
        idx = tuple(_station(layout, s, f"{source}: AGV {i}") for s in seq)
        for k in range(0, len(idx), 2):
            if idx[k] == idx[k + 1]:
                raise OrderError(f"{source}: AGV {i} order {k // 2} picks and drops at the same "
                                 f"station '{seq[k]}'; pick and drop must differ")
        out.append(idx)
    return OrderSpec("sequences", sequences=tuple(out))


class OrderBook:
    """The orders of one run: release, assignment, progress and order times.

    Parameters
    ----------
    layout : FleetLayout
    spec : OrderSpec
    start_stations : ndarray of int
        Station index (into ``layout.stations``) where each AGV starts.

    Attributes
    ----------
    goal : ndarray of int, shape (N,)
        Vertex of each AGV's current goal station, -1 when it has no order.
    stage : ndarray of int, shape (N,)
        0: going to pick, 1: going to drop, -1: idle.
    """

    def __init__(self, layout: FleetLayout, spec: OrderSpec, start_stations: np.ndarray):
        self.layout = layout
        self.spec = spec
        self.n = len(start_stations)
        self.rng = np.random.default_rng(spec.seed)
        self.position = np.asarray(start_stations, dtype=int).copy()  # last station reached
        self.goal = np.full(self.n, -1, dtype=int)
        self.stage = np.full(self.n, -1, dtype=int)
        self.order_pick = np.full(self.n, -1, dtype=int)
        self.order_drop = np.full(self.n, -1, dtype=int)
        self.order_release = np.zeros(self.n)
        self.pending: list[tuple[int, int, float]] = []  # released, unassigned (pick, drop, t)
        self.next_pair = 0
        self.seq_pos = np.zeros(self.n, dtype=int)
        self.completed_times: list[float] = []
        self.order_times: list[float] = []
        self.completed_per_agv = np.zeros(self.n, dtype=int)
        if spec.kind == "sequences":
            for i in range(self.n):
                self._start_sequence_order(i, 0.0)
        else:
            for _ in range(self.n):
                self._release(0.0)
            self._assign()

    # ------------------------------------------------------------------ release/assign
    def _release(self, t: float) -> None:
        if self.spec.kind == "random":
            s = len(self.layout.stations)
            p = int(self.rng.integers(s))
            d = int(self.rng.integers(s - 1))
            self.pending.append((p, d + (d >= p), t))
        elif self.next_pair < len(self.spec.pairs):
            p, d = self.spec.pairs[self.next_pair]
            self.next_pair += 1
            self.pending.append((p, d, t))

    def _assign(self) -> None:
        idle = np.flatnonzero(self.stage < 0)
        if not self.pending or idle.size == 0:
            return
        from scipy.optimize import linear_sum_assignment

        st = self.layout.stations
        picks = np.array([p for p, _, _ in self.pending])
        cost = self.layout.distance[np.ix_(st[self.position[idle]], st[picks])]
        rows, cols = linear_sum_assignment(cost)
        taken = set()
        for r, c in zip(rows, cols):
            i = int(idle[r])
            p, d, t = self.pending[c]
            taken.add(c)
            self.order_pick[i], self.order_drop[i], self.order_release[i] = p, d, t
            self.stage[i] = 0
            self.goal[i] = st[p]
        self.pending = [o for k, o in enumerate(self.pending) if k not in taken]

    def _start_sequence_order(self, i: int, t: float) -> None:
        seq = self.spec.sequences[i]
        k = self.seq_pos[i] % len(seq)
        self.order_pick[i], self.order_drop[i] = seq[k], seq[k + 1]
        self.order_release[i] = t
        self.stage[i] = 0
        self.goal[i] = self.layout.stations[seq[k]]

    # ------------------------------------------------------------------ progress
    def visited(self, i: int, t: float) -> bool:
        """AGV ``i`` finished its dwell at its goal at time ``t``; returns True if an order completed."""
        st = self.layout.stations
        self.position[i] = self.layout.station_of_vertex[self.goal[i]]
        if self.stage[i] == 0:
            self.stage[i] = 1
            self.goal[i] = st[self.order_drop[i]]
            return False
        self.completed_times.append(t)
        self.order_times.append(t - self.order_release[i])
        self.completed_per_agv[i] += 1
        self.stage[i] = -1
        self.goal[i] = -1
        if self.spec.kind == "sequences":
            self.seq_pos[i] += 2
            self._start_sequence_order(i, t)
        else:
            self._release(t)
            self._assign()
        return True
