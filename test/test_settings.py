"""Typed node settings (control/settings.py): written once, and everything else follows them."""

from __future__ import annotations

import dataclasses
import os
import re
import subprocess
import sys

import pytest

from agv_graph_control.control.modes import ModeError, make_controller
from agv_graph_control.control.settings import (BUILTIN_PARAMETERS, NODE_SETTINGS, SupervisorSettings,
                                                VehicleSettings, help_text, known_parameters, markdown_table)
from agv_graph_control.graph import load_graph

REPO = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))


@pytest.mark.parametrize("kind", sorted(NODE_SETTINGS))
def test_docs_table_is_the_generated_one(kind):
    text = open(os.path.join(REPO, "docs", "ros.md"), encoding="utf-8").read()
    m = re.search(rf"<!-- parameters: {kind} [^\n]*-->\n(.*?)\n<!-- /parameters -->", text, re.S)
    assert m, f"docs/ros.md has no generated parameter table for {kind}"
    assert m.group(1) == markdown_table(NODE_SETTINGS[kind]), (
        "docs/ros.md's table differs from control.settings; regenerate it with "
        f"markdown_table(NODE_SETTINGS[{kind!r}])")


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


@pytest.mark.parametrize("kind", ["vehicle", "supervisor", "scheduler"])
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
    assert c.detector.min_hold == d.dock_min_hold
    c.set_goal("(x1)(y1)")
    assert c.field.dwell == d.dwell and c.field.separation == d.zone_separation
    assert make_controller("pattern", _word_params()).detector.min_hold == d.dock_min_hold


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


def test_agv_run_checks_names_with_the_settings():
    from agv_graph_control.cli import run

    assert run.known_parameters("supervisor") == known_parameters("supervisor")
    assert run._BUILTIN_PARAMETERS == BUILTIN_PARAMETERS  # written twice until cli/run.py settles
