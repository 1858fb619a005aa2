"""Typed node settings (control/settings.py): written once, and everything else follows them."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys

import pytest

from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.control.settings import (BUILTIN_PARAMETERS, CONTROL_SETTINGS, SupervisorSettings,
                                                TrafficSettings, VehicleSettings, help_text, markdown_table)
from agv_graph_control.graph import load_graph
from agv_graph_control.nodes.parameters import NODE_SETTINGS, known_parameters

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
#: Where each executable's parameter table is (docs/ros.md unless named here).
DOC_OF = {"vda5050_bridge": "vda5050.md", "vda5050agv": "vda5050.md"}
#: The executables with a ``--help`` of their own (python -m agv_graph_control.nodes.NAME).
EXECUTABLES = ["vehicle", "supervisor", "scheduler", "traffic", "dispatcher", "fault_relay", "vda5050_bridge",
               "clock"]


@pytest.mark.parametrize("kind", sorted(NODE_SETTINGS))
def test_docs_table_is_the_generated_one(kind):
    doc = DOC_OF.get(kind, "ros.md")
    text = open(os.path.join(REPO, "docs", doc), encoding="utf-8").read()
    found = re.findall(rf"<!-- parameters: {kind} [^\n]*-->\n(.*?)\n<!-- /parameters -->", text, re.S)
    assert len(found) == 1, f"docs/{doc} has {len(found)} generated parameter tables for {kind}, not one"
    assert found[0] == markdown_table(NODE_SETTINGS[kind]), (
        f"docs/{doc}'s table differs from the settings; regenerate it with "
        f"markdown_table(NODE_SETTINGS[{kind!r}]) (control.settings.markdown_table, nodes.parameters.NODE_SETTINGS)")


def test_every_executable_has_its_settings():
    assert set(EXECUTABLES) | {"monitor", "vda5050agv"} == set(NODE_SETTINGS)
    assert all(NODE_SETTINGS[k] is v for k, v in CONTROL_SETTINGS.items())


@pytest.mark.parametrize("kind", sorted(NODE_SETTINGS))
def test_every_parameter_has_a_description_and_a_range_when_it_is_a_number(kind):
    cls = NODE_SETTINGS[kind]
    assert dataclasses.is_dataclass(cls) and cls.__dataclass_params__.frozen
    for spec in cls.specs():
        assert len(spec.description) > 10, spec.name
        if spec.type_name in ("integer", "double"):
            assert spec.lo is not None and spec.lo <= spec.default <= spec.hi, spec.name
    assert known_parameters(kind) == cls.names() | BUILTIN_PARAMETERS


def test_out_of_range_values_are_refused_naming_the_range():
    with pytest.raises(ValueError, match=r"parameter rate_hz out of range: 0 is not in \[1, 2000\] Hz"):
        SupervisorSettings(rate_hz=0.0)
    with pytest.raises(ValueError, match=r"max_speed out of range"):
        VehicleSettings.from_values({"max_speed": 1000})
    s = VehicleSettings.from_values({"rate_hz": 200, "peers": ["y"]})
    assert s.rate_hz == 200.0 and isinstance(s.rate_hz, float) and s.peers == ("y",)
    with pytest.raises(dataclasses.FrozenInstanceError):
        s.rate_hz = 1.0


@pytest.mark.parametrize("kind", EXECUTABLES)
def test_help_of_the_executable_lists_every_parameter(kind):
    """`--help` (generated from the settings) names all of them, with defaults and ranges."""
    res = subprocess.run([sys.executable, "-m", f"agv_graph_control.nodes.{kind}", "--help"],
                         capture_output=True, text=True, timeout=120)
    assert res.returncode == 0, res.stderr
    assert help_text(NODE_SETTINGS[kind]) in res.stdout
    for spec in NODE_SETTINGS[kind].specs():
        assert re.search(rf"^  {spec.name} \({re.escape(spec.type_name)}, default ", res.stdout, re.M), spec.name


def _word_params(**kw):
    return {"graph": load_graph("Y"), "dock_tol": 1e-3, **kw}


def test_modes_take_their_missing_defaults_from_the_settings():
    d = SupervisorSettings()
    c = make_controller("blocking_zones", _word_params())
    # dock_min_hold negative by default: half the dwell in the word modes, 0.05 in circulating
    assert d.dock_min_hold < 0 and c.detector.min_hold == 0.5 * d.dwell
    c.set_goal("(x1)(y1)")
    assert c.field.dwell == d.dwell and c.field.separation == d.zone_separation
    assert make_controller("pattern", _word_params()).detector.min_hold == 0.5 * d.dwell
    assert make_controller("pattern", _word_params(dwell=0.2)).detector.min_hold == pytest.approx(0.1)
    assert make_controller("pattern", _word_params(dock_min_hold=0.05)).detector.min_hold == 0.05
    assert make_controller("circulating", _word_params()).detector.min_hold == 0.05


def test_blocking_zones_design_separation_is_apart_from_the_safety_threshold():
    # the safety threshold alone no longer sets the zone layout's separation
    c = make_controller("blocking_zones", _word_params(min_separation=0.02, zone_separation=0.08,
                                                       junction_radius=0.08))
    c.set_goal("(x1)(y1)")
    assert c.field.separation == 0.08
    with pytest.raises(ModeError, match=r"junction_radius 0.06 is below zone_separation 0.08"):
        make_controller("blocking_zones", _word_params(min_separation=0.02, zone_separation=0.08,
                                                       junction_radius=0.06))
    with pytest.raises(ModeError, match=r"junction_radius 0.05 is below min_separation 0.1"):
        make_controller("blocking_zones", _word_params(min_separation=0.1, junction_radius=0.05))


def test_agv_run_checks_names_with_the_settings(tmp_path):
    from agv_graph_control.cli import run
    from agv_graph_control.cli._common import ConfigError

    assert run.known_parameters("supervisor") == known_parameters("supervisor")
    assert run.known_parameters("vda5050agv") == NODE_SETTINGS["vda5050agv"].names() | BUILTIN_PARAMETERS
    cfg = tmp_path / "c.yaml"
    cfg.write_text("supervisor:\n  ros__parameters: {agv_ids: [x]}\n"
                   "vda5050agv_x:\n  ros__parameters: {agv_id: x, max_sped: 1.0}\n")
    nodes, common = run.read_config(cfg)
    with pytest.raises(ConfigError, match=r"node 'vda5050agv_x': unknown parameter 'max_sped'; did you mean "
                       r"'max_speed'\?"):
        run.check_parameters(nodes, common, cfg)


def test_fleet_config_defaults_are_the_nodes_defaults():
    """A fleet config's keys that are traffic or dispatcher parameters default to the node's default."""
    from agv_graph_control.cli.run_fleet import FLEET_DEFAULTS, ORDER_DEFAULTS
    from agv_graph_control.control.settings import DispatcherSettings

    t, d = TrafficSettings(), DispatcherSettings()
    shared = set(FLEET_DEFAULTS) & t.names()
    assert shared >= {"separation", "min_separation", "max_speed", "control_rate", "validity", "state_timeout"}
    assert all(FLEET_DEFAULTS[k] == getattr(t, k) for k in shared)
    assert all(ORDER_DEFAULTS[k] == getattr(d, k) for k in set(ORDER_DEFAULTS) & d.names())
    assert FLEET_DEFAULTS["command_timeout"] == VehicleSettings().command_timeout
    # the traffic node's defaults are the live fleet's and the simulator's
    from agv_graph_control.control.fleet_live import live_settings

    live = live_settings(separation=t.separation, max_speed=t.max_speed, max_acceleration=t.max_acceleration,
                         dwell=t.dwell, time_step=1.0 / t.control_rate, min_separation=t.min_separation,
                         validity=t.validity, deceleration=t.deceleration, state_timeout=t.state_timeout,
                         method=t.method)
    from agv_graph_control.control.fleet_live import LiveSettings

    assert live == LiveSettings().validated()
