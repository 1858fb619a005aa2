"""Typed stop kinds (control/stops.py): waiting is told from a protective stop by kind, not wording."""

import pytest

from agv_graph_control.control.stops import StopKind


@pytest.mark.parametrize("kind, reason, protective", [
    (None, None, False),                                        # running
    ("waiting", "waiting for the state of x", False),
    ("waiting for goal", "waiting for a word goal", False),
    ("stale", "state of x stale", True),
    ("separation", "separation 0.01 below min_separation 0.05", True),
    ("mode", "collision: both AGVs are at v0", True),
    ("controller error", "controller error (ValueError): ...", True),
    # A reason that merely starts with "waiting" is no longer taken for waiting.
    ("controller error", "waiting ... (a message of a controller)", True),
    (None, "a stop without a kind (an unknown publisher)", True),  # fail safe
    ("bogus", "a kind this version does not know", True),
])
def test_protective_or_waiting(kind, reason, protective):
    assert StopKind.is_protective(kind, reason) is protective


def test_values_are_the_published_kinds():
    assert {k.value for k in StopKind if k.waiting} == {"waiting", "waiting for goal", "inactive"}
    assert StopKind("stale") is StopKind.STALE and StopKind.STALE == "stale"


def test_vehicle_states_and_stops_are_the_published_strings():
    from agv_graph_control.control.stops import VehicleState, VehicleStop

    # The vehicle status JSON carries these values: they stay stable.
    assert [s.value for s in VehicleState] == ["waiting", "moving", "protective_stop", "inactive"]
    assert [k.value for k in VehicleStop] == ["peer", "command timeout", "authority expired", "halt"]
    assert VehicleStop("peer") is VehicleStop.PEER and VehicleState.PROTECTIVE_STOP == "protective_stop"
