"""Run recordings: one JSON object per line.

A recording is a text file whose first line is a header object
``{"kind": "header", "version": 1, ...}`` carrying the run configuration, and
whose every further line is a record ``{"kind": KIND, "t": SECONDS, ...data}``.
The kinds the monitor writes are

* ``vehicle_state``: ``agv_id``, ``edge``, ``position``, ``velocity`` (and, since the
  stamped states of issue 10, ``stamp``: the state's ``header.stamp`` in seconds);
* ``cspace``: ``cell``, ``r``, ``theta``, ``phi``, ``separation``, ``symbol``;
* ``event``: ``symbol`` and/or ``text``;
* ``protective_stop``: ``reason``, ``active``.

Other kinds are allowed and kept as they are, so users may add their own.
Pure Python: no rclpy, no matplotlib.
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import dataclass, field
from typing import Any, Iterable

import numpy as np

#: Format version written in the header line.
RECORDING_VERSION = 1

#: Field names each known record kind must carry (besides ``kind`` and ``t``).
KNOWN_KINDS = {
    "vehicle_state": ("agv_id", "edge", "position", "velocity"),
    "cspace": ("cell", "r", "theta", "phi", "separation", "symbol"),
    "event": (),
    "protective_stop": ("reason", "active"),
}

_RESERVED = ("kind", "t")
#: Fields that hold a number (null where the writer had none: r and theta in a fin, say).
_NUMERIC = {"vehicle_state": ("position", "velocity"), "cspace": ("r", "theta", "phi", "separation")}


class RecordingError(ValueError):
    """A recording file that cannot be read, with the offending line named."""


def _jsonable(value: Any) -> Any:
    """Turn numpy scalars/arrays and non-finite floats into JSON-safe values."""
    if isinstance(value, dict):
        return {str(k): _jsonable(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [_jsonable(v) for v in value]
    if isinstance(value, np.ndarray):
        return _jsonable(value.tolist())
    if isinstance(value, np.generic):
        return _jsonable(value.item())
    if isinstance(value, float) and not math.isfinite(value):
        # JSON has no NaN/inf; null keeps the line valid for every reader.
        return None
    return value


class RunRecorder:
    """Write a run recording, one JSON object per line.

    Parameters
    ----------
    path : str or os.PathLike
        File to create (truncated if it exists).
    header : dict
        Run configuration (graph, field, word, parameters...). Must not use the
        keys ``kind`` or ``version``.

    Notes
    -----
    Every line is flushed when written, so a run that is killed leaves a file
    readable up to its last record. Use as a context manager or call
    :meth:`close`.
    """

    def __init__(self, path: str | os.PathLike, header: dict | None = None):
        header = dict(header or {})
        for key in ("kind", "version"):
            if key in header:
                raise ValueError(
                    f"recording header may not set {key!r}: it is written by the recorder "
                    "(rename that key, e.g. 'config_version')"
                )
        self.path = os.fspath(path)
        self._file = open(self.path, "w", encoding="utf-8")
        self.count = 0
        self._emit({"kind": "header", "version": RECORDING_VERSION, **header})

    def _emit(self, obj: dict) -> None:
        if self._file is None:
            raise ValueError(f"recording {self.path} is closed")
        self._file.write(json.dumps(_jsonable(obj), allow_nan=False) + "\n")
        self._file.flush()

    def write(self, kind: str, t: float, data: dict | None = None) -> None:
        """Append one record.

        Parameters
        ----------
        kind : str
            Record kind, e.g. ``"vehicle_state"``; not ``"header"``.
        t : float
            Time stamp in seconds (finite).
        data : dict, optional
            Record fields; may not use the keys ``kind`` or ``t``.
        """
        if not isinstance(kind, str) or not kind or kind == "header":
            raise ValueError(f"record kind must be a non-empty string other than 'header', got {kind!r}")
        t = float(t)
        if not math.isfinite(t):
            raise ValueError(f"record time must be finite, got {t}")
        data = dict(data or {})
        for key in _RESERVED:
            if key in data:
                raise ValueError(f"record data may not set {key!r} (it is the record's own field)")
        self._emit({"kind": kind, "t": t, **data})
        self.count += 1

    def close(self) -> None:
        """Close the file (idempotent)."""
        if self._file is not None:
            self._file.close()
            self._file = None

    @property
    def closed(self) -> bool:
        return self._file is None

    def __enter__(self) -> "RunRecorder":
        return self

    def __exit__(self, *exc) -> None:
        self.close()


@dataclass
class Recording:
    """A recording read back: the header and the records in file order."""

    header: dict
    records: list = field(default_factory=list)
    path: str | None = None

    def of_kind(self, kind: str) -> list:
        """Records of one kind, in file order."""
        return [r for r in self.records if r["kind"] == kind]

    @property
    def kinds(self) -> dict:
        """Number of records of each kind."""
        out: dict = {}
        for r in self.records:
            out[r["kind"]] = out.get(r["kind"], 0) + 1
        return out

    @property
    def duration(self) -> float:
        """Time from the first to the last record (0 if fewer than two)."""
        if len(self.records) < 2:
            return 0.0
        ts = [r["t"] for r in self.records]
        return float(max(ts) - min(ts))

    def agv_ids(self) -> list:
        """The vehicle ids seen in ``vehicle_state`` records, in first-seen order."""
        seen: list = []
        for r in self.of_kind("vehicle_state"):
            if r["agv_id"] not in seen:
                seen.append(r["agv_id"])
        return seen

    def vehicle_series(self) -> dict:
        """Per vehicle: time, edge, position and velocity series.

        Returns
        -------
        dict
            ``{agv_id: {"t": float array, "edge": list, "position": float array,
            "velocity": float array}}``; a missing number is NaN.
        """
        out: dict = {}
        for r in self.of_kind("vehicle_state"):
            s = out.setdefault(r["agv_id"], {"t": [], "edge": [], "position": [], "velocity": []})
            s["t"].append(r["t"])
            s["edge"].append(r["edge"])
            s["position"].append(_num(r["position"]))
            s["velocity"].append(_num(r["velocity"]))
        for s in out.values():
            for key in ("t", "position", "velocity"):
                s[key] = np.asarray(s[key], dtype=float)
        return out

    def least_separation(self, graph) -> float | None:
        """Least separation of the AGVs from the stamped ``vehicle_state`` records.

        Each state is compared at its own stamp with the other AGVs' states nearest in
        time (`agv_graph_control.control.stamped_state.SeparationWatch`, the function the
        supervisor, the monitor and the runner's summary use). None when the records carry
        no stamps or name fewer than two AGVs.
        """
        from agv_graph_control.control.stamped_state import SeparationWatch, StampedState

        watch = SeparationWatch(graph)
        for r in self.of_kind("vehicle_state"):
            stamp = r.get("stamp")
            if stamp is None or r["edge"] not in graph.edges or not math.isfinite(_num(r["position"])):
                continue
            watch.add(StampedState(str(r["agv_id"]), r["edge"], _num(r["position"]),
                                   0.0 if math.isnan(_num(r["velocity"])) else _num(r["velocity"]), float(stamp)))
        watch.settle()  # the record is whole: an AGV it hears no more of stood where it was last
        return None if math.isinf(watch.least) else float(watch.least)

    def cspace_series(self) -> dict:
        """Configuration-space series from the ``cspace`` records.

        Returns
        -------
        dict
            ``t``, ``r``, ``theta``, ``phi``, ``separation`` as float arrays
            (NaN where missing), ``cell`` and ``symbol`` as lists.
        """
        recs = self.of_kind("cspace")
        out = {key: np.asarray([_num(r[key]) for r in recs], dtype=float)
               for key in ("t", "r", "theta", "phi", "separation")}
        out["cell"] = [r["cell"] for r in recs]
        out["symbol"] = [r["symbol"] for r in recs]
        return out

    def events(self) -> list:
        """``(t, label)`` of every ``event`` record; label = symbol, else text."""
        out = []
        for r in self.of_kind("event"):
            label = r.get("symbol")
            if label in (None, "", -1):
                label = r.get("text", "")
            out.append((float(r["t"]), str(label)))
        return out

    def protective_stops(self) -> list:
        """Protective-stop intervals ``(t_start, t_end, reason)``.

        A stop opens at a record with ``active`` true and closes at the next
        record with ``active`` false; one still open at the end closes at the
        last record time.
        """
        out = []
        open_at = None
        reason = ""
        for r in self.of_kind("protective_stop"):
            if r["active"] and open_at is None:
                open_at, reason = float(r["t"]), str(r["reason"])
            elif not r["active"] and open_at is not None:
                out.append((open_at, float(r["t"]), reason))
                open_at = None
        if open_at is not None:
            end = max(float(r["t"]) for r in self.records)
            out.append((open_at, end, reason))
        return out


def _num(v: Any) -> float:
    return math.nan if v is None else float(v)


def read_recording(path: str | os.PathLike) -> Recording:
    """Read a recording written by :class:`RunRecorder`.

    Parameters
    ----------
    path : str or os.PathLike

    Returns
    -------
    Recording

    Raises
    ------
    RecordingError
        If the file is empty, lacks the header line, has a line that is not a
        JSON object, a record without a finite ``t`` or a known kind without
        its fields; the message names the file and line.
    """
    path = os.fspath(path)
    with open(path, encoding="utf-8") as fh:
        try:
            return parse_lines(fh, source=path)
        except UnicodeDecodeError:
            raise RecordingError(f"{path}: not a UTF-8 text file; a recording is JSON lines as written "
                                 "by 'agv monitor --record FILE'") from None


def read_recording_so_far(path: str | os.PathLike) -> Recording | None:
    """The complete lines of a recording still being written (`agv run --record` while it runs).

    A test that asserts on a recording waits on the recording itself, read as it grows: the
    runner's recorder is a subscriber of its own, which may match and receive later than the
    test's probe. The last line is left out while it has no newline (being written).

    Returns
    -------
    Recording or None
        None while the file or its header line is not there yet.

    Raises
    ------
    RecordingError
        As `read_recording`, for a complete line that is not a record.
    """
    path = os.fspath(path)
    try:
        with open(path, "rb") as fh:
            data = fh.read()
    except FileNotFoundError:
        return None
    data = data[:data.rfind(b"\n") + 1]  # up to the last complete line
    try:
        lines = data.decode("utf-8").splitlines()
    except UnicodeDecodeError:
        raise RecordingError(f"{path}: not a UTF-8 text file; a recording is JSON lines as written "
                             "by 'agv monitor --record FILE'") from None
    if not any(line.strip() for line in lines):
        return None
    return parse_lines(lines, source=path)


def parse_lines(lines: Iterable[str], source: str = "<recording>") -> Recording:
    """Parse recording lines (see :func:`read_recording`). Blank lines are skipped."""
    header = None
    records = []
    for lineno, raw in enumerate(lines, start=1):
        text = raw.strip()
        if not text:
            continue
        where = f"{source}, line {lineno}"
        try:
            obj = json.loads(text)
        except json.JSONDecodeError as exc:
            raise RecordingError(f"{where}: not valid JSON ({exc.msg} at column {exc.colno})") from None
        except RecursionError:
            raise RecordingError(f"{where}: nested too deeply to read; a record is a flat JSON object "
                                 "such as {\"kind\": \"event\", \"t\": 1.0, ...}") from None
        if not isinstance(obj, dict):
            raise RecordingError(f"{where}: expected a JSON object, got {type(obj).__name__}")
        kind = obj.get("kind")
        if header is None:
            if kind != "header":
                raise RecordingError(
                    f"{where}: the first line must be the header "
                    f'{{"kind": "header", "version": {RECORDING_VERSION}, ...}}, got kind {kind!r}'
                )
            if obj.get("version") != RECORDING_VERSION:
                raise RecordingError(
                    f"{where}: recording version {obj.get('version')!r} is not supported "
                    f"(this reader reads version {RECORDING_VERSION})"
                )
            header = obj
            continue
        if not isinstance(kind, str) or not kind or kind == "header":
            raise RecordingError(f"{where}: a record needs a string 'kind' other than 'header', got {kind!r}")
        t = obj.get("t")
        if isinstance(t, bool) or not isinstance(t, (int, float)) or not math.isfinite(t):
            raise RecordingError(f"{where}: record {kind!r} needs a finite number 't', got {t!r}")
        missing = [k for k in KNOWN_KINDS.get(kind, ()) if k not in obj]
        if missing:
            raise RecordingError(f"{where}: record {kind!r} lacks field(s) {', '.join(missing)}")
        for key in _NUMERIC.get(kind, ()):
            v = obj[key]
            if v is not None and (isinstance(v, bool) or not isinstance(v, (int, float))):
                raise RecordingError(f"{where}: record {kind!r} needs a number (or null) as "
                                     f"{key!r}, got {v!r}"[:300])
        obj["t"] = float(t)
        records.append(obj)
    if header is None:
        raise RecordingError(f"{source}: empty file, expected a header line first")
    return Recording(header=header, records=records, path=source)
