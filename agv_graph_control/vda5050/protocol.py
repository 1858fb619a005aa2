"""VDA 5050 framing: topic names, headers, timestamps, decoding and headerId sequencing (pure Python).

A message travels on ``<interfaceName>/<majorVersion>/<manufacturer>/<serialNumber>/<topic>``
(e.g. ``uagv/v2/agv_graph_control/x/order``) as a JSON object whose header is ``headerId``
(per topic and sender, incremented with each message sent), ``timestamp`` (ISO 8601, UTC),
``version`` (``2.0.0``), ``manufacturer`` and ``serialNumber``. `decode` refuses, with the
reason, anything that is not such a message: not JSON, a schema violation, a bad timestamp,
another major version, or a message addressed to another AGV. `Sequencer` refuses a message
whose headerId does not follow the last one accepted on its topic.
"""

from __future__ import annotations

import datetime as _dt
import json
import math
import re
from dataclasses import dataclass

from agv_graph_control.vda5050.schemas import TOPICS, schema_errors

#: The protocol version this package speaks.
VERSION = "2.0.0"
MAJOR = "v2"
DEFAULT_INTERFACE = "uagv"
DEFAULT_MANUFACTURER = "agv_graph_control"
#: A topic level must not contain MQTT wildcards or separators.
_LEVEL = re.compile(r"^[^/#+\s]+$")


class MessageError(ValueError):
    """A VDA 5050 message that is refused; the message says what is wrong."""


def topic_name(interface: str, manufacturer: str, serial: str, topic: str, major: str = MAJOR) -> str:
    """``<interface>/<major>/<manufacturer>/<serial>/<topic>``; ValueError on an unusable level."""
    if topic not in TOPICS:
        raise ValueError(f"unknown VDA 5050 topic {topic!r}; topics: {', '.join(TOPICS)}")
    for what, level in (("interface name", interface), ("major version", major),
                        ("manufacturer", manufacturer), ("serial number", serial)):
        if not _LEVEL.match(str(level)):
            raise ValueError(f"{what} {level!r} cannot be an MQTT topic level: give a non-empty name "
                             "without '/', '+', '#' or spaces")
    return f"{interface}/{major}/{manufacturer}/{serial}/{topic}"


def parse_topic(name: str) -> tuple[str, str, str, str, str]:
    """(interface, major, manufacturer, serial, topic) of a topic name; MessageError if not one."""
    parts = name.split("/")
    if len(parts) != 5 or parts[4] not in TOPICS:
        raise MessageError(f"topic {name!r} is not <interface>/<major>/<manufacturer>/<serial>/<topic> "
                           f"with a topic in {', '.join(TOPICS)}")
    return tuple(parts)


def format_timestamp(t: float) -> str:
    """ISO 8601 UTC with microseconds, e.g. ``2026-12-15T10:22:11.123456Z``."""
    return _dt.datetime.fromtimestamp(float(t), tz=_dt.timezone.utc).strftime("%Y-%m-%dT%H:%M:%S.%fZ")


_TS = re.compile(r"^\d{4}-\d{2}-\d{2}T\d{2}:\d{2}:\d{2}(\.\d+)?(Z|[+-]\d{2}:\d{2})$")


def parse_timestamp(text) -> float:
    """Seconds since the epoch of an ISO 8601 timestamp; MessageError saying the expected form."""
    if not isinstance(text, str) or not _TS.match(text):
        raise MessageError(f"timestamp {text!r}: give ISO 8601 UTC, YYYY-MM-DDTHH:mm:ss.ssZ")
    s = text[:-1] + "+00:00" if text.endswith("Z") else text
    head, _, frac = s.partition(".")
    if frac:  # Python's parser takes at most 6 fractional digits
        digits = re.match(r"\d+", frac).group(0)
        s = f"{head}.{(digits + '000000')[:6]}{frac[len(digits):]}"
    try:
        return _dt.datetime.fromisoformat(s).timestamp()
    except ValueError as exc:
        raise MessageError(f"timestamp {text!r}: {exc}") from None


class Header:
    """The header of the messages one sender publishes: a headerId counter per topic."""

    def __init__(self, manufacturer: str, serial: str):
        self.manufacturer, self.serial = manufacturer, serial
        self.counters: dict = {}

    def make(self, topic: str, now: float) -> dict:
        n = self.counters.get(topic, -1) + 1
        self.counters[topic] = n
        return {"headerId": n, "timestamp": format_timestamp(now), "version": VERSION,
                "manufacturer": self.manufacturer, "serialNumber": self.serial}


def encode(message: dict) -> bytes:
    return json.dumps(message, separators=(",", ":")).encode("utf-8")


def decode(topic: str, payload, manufacturer: str | None = None, serial: str | None = None) -> dict:
    """The message of ``topic`` in ``payload`` (bytes or str), checked; MessageError otherwise.

    Checks: JSON object, the schema of ``topic``, the timestamp, major version 2 and, when given,
    the AGV it is addressed to (``manufacturer``, ``serial``).
    """
    try:
        msg = json.loads(payload)
    except (ValueError, TypeError, RecursionError) as exc:
        raise MessageError(f"{topic}: not JSON ({exc})") from None
    if not isinstance(msg, dict):
        raise MessageError(f"{topic}: a VDA 5050 message is a JSON object, got {type(msg).__name__}")
    errors = schema_errors(topic, msg)
    if errors:
        more = f" (and {len(errors) - 3} more)" if len(errors) > 3 else ""
        raise MessageError(f"{topic}: schema violation: {'; '.join(errors[:3])}{more}")
    if "timestamp" in msg:
        msg["_t"] = parse_timestamp(msg["timestamp"])
    if "version" in msg and not str(msg["version"]).startswith("2."):
        raise MessageError(f"{topic}: version {msg['version']!r}: this endpoint speaks VDA 5050 {VERSION} "
                           "(major version 2)")
    for key, want in (("manufacturer", manufacturer), ("serialNumber", serial)):
        if want is not None and key in msg and msg[key] != want:
            raise MessageError(f"{topic}: {key} {msg[key]!r} is not this AGV's ({want!r})")
    for v in _numbers(msg):
        if not math.isfinite(v):
            raise MessageError(f"{topic}: a number is {v}: VDA 5050 numbers are finite")
    return msg


def _numbers(obj):
    if isinstance(obj, float):
        yield obj
    elif isinstance(obj, dict):
        for v in obj.values():
            yield from _numbers(v)
    elif isinstance(obj, list):
        for v in obj:
            yield from _numbers(v)


@dataclass
class _Last:
    header_id: int
    stamp: float


class Sequencer:
    """The headerId sequence of the messages received from one sender, per topic.

    A message is taken when its headerId is greater than the last one taken on its topic
    (gaps are allowed: messages may be lost). A headerId of 0 or 1 with a later timestamp
    starts a new sequence (the sender restarted). Anything else (a duplicate, a reordered
    or replayed message) is refused with the reason.
    """

    def __init__(self):
        self.last: dict = {}

    def check(self, topic: str, msg: dict) -> str | None:
        """None if ``msg`` is next on ``topic`` (and record it), else why it is refused."""
        hid, t = int(msg.get("headerId", -1)), float(msg.get("_t", 0.0))
        last = self.last.get(topic)
        if last is not None and hid <= last.header_id:
            if not (hid <= 1 and t > last.stamp):
                kind = "a duplicate" if hid == last.header_id else "out of order"
                return (f"{topic}: headerId {hid} is {kind}: the last one taken was {last.header_id} "
                        "(headerIds increase per topic; a restarted sender starts again at 0 with a "
                        "later timestamp)")
        self.last[topic] = _Last(hid, t)
        return None

    def reset(self) -> None:
        self.last.clear()
