"""The zone layout is checked by one function (control.blocking_zones.check_zone_layout), for the
controller and for the supervisor's mode blocking_zones, which names the parameters."""

import pytest

from agv_graph_control.control.blocking_zones import BlockingZoneController, check_zone_layout
from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.graph import ygraph


@pytest.mark.parametrize("kw, message", [
    (dict(separation=0.1, junction_radius=0.05, gate=0.05, dock_tol=1e-3),
     r"junction radius 0.05 is below separation 0.1, the separation the zone layout is designed for: .*"
     r"set junction radius >= 0.1 \(or lower separation\)"),
    (dict(separation=0.1, junction_radius=0.96, gate=0.05, dock_tol=1e-3),
     r"junction radius 0.96 leaves no room for the gate 0.05: it must lie between docking tolerance 0.001 and "
     r"the edge length beyond the junction zone, 0.04; set junction radius below 0.95"),
    (dict(separation=0.1, junction_radius=0.2, gate=0.05, dock_tol=0.06),
     r"junction radius 0.2 leaves no room for the gate 0.05: .*; lower docking tolerance"),
])
def test_the_controller_refuses_a_bad_layout_with_the_shared_check(kw, message):
    with pytest.raises(ValueError, match=message):
        check_zone_layout(**kw)
    with pytest.raises(ValueError, match=message):
        BlockingZoneController("(x1)(y1)", **kw)
    check_zone_layout(0.1, 0.1, 0.05, 1e-3)  # the radius may equal the separation


@pytest.mark.parametrize("params, message", [
    ({"junction_radius": 0.05, "min_separation": 0.1}, r"junction_radius 0.05 is below min_separation 0.1"),
    ({"junction_radius": 0.06, "zone_separation": 0.08},
     r"junction_radius 0.06 is below zone_separation 0.08, .*\(or lower zone_separation\)"),
    ({"junction_radius": 0.96}, r"junction_radius 0.96 leaves no room for the zone gate 0.05: it must lie between "
                                r"dock_tol 0.001 and .*; set junction_radius below 0.95"),
])
def test_the_mode_names_the_parameters(params, message):
    with pytest.raises(ModeError, match=message):
        make_controller("blocking_zones", {"graph": ygraph(), "dock_tol": 1e-3, **params})
