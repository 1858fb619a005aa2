"""config/pattern_fast_demo.yaml keeps its first word on the time-tuned lap, in the live loop without ROS.

The time-tuned lap reverses an AGV at full speed; a vehicle that needs its stopping distance s to
brake overshoots the reversal and falls behind the reference by about 3 s, which the tracking tube
(0.07 at delta 0.1 and min_separation 0.02) does not hold once s is much above 0.02. With the
vehicles' default deceleration (s = 1/16) the pair fell off the lap to the chord controller at the
first reversal (field time 2.85), which then brought the AGVs to min_separation next to v0, where the
vehicles' own protective stop fired (over ROS: vehicle stops and a least separation of 0.05,
with or without predictive commands). The config sets the deceleration and the routes of
`baselines.ros_period` (issue 13). Asserts behaviour in field time, never wall time.
"""

from __future__ import annotations

import math
from pathlib import Path

import yaml

from agv_graph_control.baselines.sampled_loop import run_loop
from agv_graph_control.control.movement_authority import DEFAULT_VALIDITY, default_deceleration
from agv_graph_control.grammar.cycles import debounce_events

CONFIG = Path(__file__).resolve().parents[1] / "config" / "pattern_fast_demo.yaml"


def _demo():
    doc = yaml.safe_load(CONFIG.read_text(encoding="utf-8"))
    return doc["/**"]["ros__parameters"], doc["supervisor"]["ros__parameters"], doc["scheduler"]["ros__parameters"]


def test_the_fast_demo_keeps_its_first_word_on_the_tuned_lap():
    common, sup, sched = _demo()
    speed, rate = float(common["max_speed"]), float(common["rate_hz"])
    decel = float(common.get("deceleration", 0.0)) or default_deceleration(speed)
    horizon = float(sup.get("authority_horizon", 0.0)) or DEFAULT_VALIDITY
    word = sched["jobs"][0].split("*")[0]
    extra = {k: sup[k] for k in ("pattern_lookahead", "pattern_swap") if k in sup}
    res = run_loop(word, float(sup["dwell"]), float(sup["pattern_separation"]), float(sup["min_separation"]),
                   duration=8.0, rate_hz=rate, time_scale=speed, offer_first=True, per_state=True,
                   horizon_periods=max(1, math.ceil(horizon * rate - 1e-9)),
                   stopping_distance=speed * speed / (2.0 * decel), extra={"dock_tol": sup["dock_tol"], **extra})
    assert res.fallbacks == [], f"the pair fell off the tuned lap to the chord controller at {res.fallbacks}"
    # the lap keeps delta; tracking stays well above the vehicles' own protective stop
    assert res.min_separation >= 0.5 * float(sup["pattern_separation"])
    # 8 time units: a spelling and a half of (x1)(y2)(x3y2), lap about 5.1
    assert len(debounce_events(res.events)) >= 5
