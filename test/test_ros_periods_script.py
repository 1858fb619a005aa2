"""benchmarks/ros_periods.py resumes: measured words are kept, none is started past the budget (no ROS here)."""

from __future__ import annotations

import json
import os
import sys

import pytest

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, os.path.join(os.path.dirname(HERE), "benchmarks"))

import ros_periods  # noqa: E402

PAGE = """# page

* **ours (ROS)**: the field. *ROS/sim* compares it with the simulated lap. Old note.

| word | T* | ours (sim) | ours (ROS) | ROS/T* | ROS/sim |
|---|---|---|---|---|---|
| `(x1)(y1)` | 5.2 | 5.2 | - | - | - |
| `(x1)(x3)(x2)` | 7.5 | 7.5 | - | - | - |

## Findings

* Over ROS, 0 of 2 words settled.
"""


def _row(word, lap, laps):
    return {"word": word, "t_star": 5.2, "ours_sim": 5.2, "ours_ros": lap, "ours_ros_settled": len(laps) + 1,
            "ours_ros_lap_times": laps, "ours_ros_min_separation": 0.06, "ours_ros_safety_ok": True,
            "load_before": 2.0, "load_after": 3.5, "date": "2026-12-15 10:00 UTC"}


def test_a_run_resumes_and_starts_no_word_past_its_budget(tmp_path, monkeypatch):
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    words = tmp_path / "words.txt"
    words.write_text("(x1)(y1)\n(x1)(x3)(x2)\n")
    out = tmp_path / "ros.json"
    ran, clock = [], [0.0]

    def fake(rows, tau, delta, duration, lookahead, realtime_priority):  # a run that takes 30 s
        assert (lookahead, realtime_priority) == (0.005, 0)  # --lookahead, --realtime-priority
        ran.append(rows[0]["word"])
        clock[0] += 30.0
        rows[0].update(ours_ros=5.3, ours_ros_lap_times=[5.3], ours_ros_settled=2)

    monkeypatch.setattr(ros_periods, "add_ros_periods", fake)
    monkeypatch.setattr(ros_periods.time, "monotonic", lambda: clock[0])
    args = ["--words", str(words), "--sim-from", str(page), "--out", str(out), "--duration", "10",
            "--lookahead", "0.005", "--realtime-priority", "0"]
    # a budget that fits one word (30 s run + 10 s deadline + start/stop > 40): one is measured and
    # written, and the script asks to be run again
    assert ros_periods.main([*args, "--budget", "40"]) == 3
    assert ran == ["(x1)(y1)"]
    doc = json.loads(out.read_text())
    assert [r["word"] for r in doc["rows"]] == ["(x1)(y1)"] and doc["duration"] == 10.0
    assert (doc["pattern_lookahead"], doc["realtime_priority"]) == (0.005, 0)
    assert "load_before" in doc["rows"][0] and "load_after" in doc["rows"][0]
    # resumed: only the word still missing runs
    assert ros_periods.main([*args, "--budget", "40"]) == 0
    assert ran == ["(x1)(y1)", "(x1)(x3)(x2)"]
    assert [r["word"] for r in json.loads(out.read_text())["rows"]] == ["(x1)(y1)", "(x1)(x3)(x2)"]
    # other settings are another measurement: nothing is kept
    assert ros_periods.load_previous(str(out), {"tau": 0.5, "separation": 0.1, "duration": 20.0}) == {}
    # a budget too small for any word starts none
    assert ros_periods.main([*args, "--budget", "30", "--fresh"]) == 3
    assert len(ran) == 2


def test_merge_writes_measured_cells_and_the_load(tmp_path):
    page = tmp_path / "page.md"
    page.write_text(PAGE)
    out = tmp_path / "ros.json"
    out.write_text(json.dumps({"command": "cmd", "date": "d", "duration": 60.0, "load_average_1min": 3.5,
                               "load_average_range": [2.0, 3.5], "realtime_priority": 0,
                               "rows": [_row("(x1)(y1)", 5.3, [5.3]), _row("(x1)(x3)(x2)", None, [])]}))
    assert ros_periods.main(["--merge-only", "--out", str(out), "--sim-from", str(page)]) == 0
    text = page.read_text()
    assert "| `(x1)(y1)` | 5.2 | 5.2 | 5.3 | 1.0192 | 1.0192 |" in text
    assert "| `(x1)(x3)(x2)` | 7.5 | 7.5 | - | - | - |" in text
    assert "load average 2.0 to 3.5" in text and "Old note" not in text
    assert "supervisor at normal priority (`realtime_priority` 0)" in text
    assert "* Over ROS, 1 of 2 words settled" in text


@pytest.mark.parametrize("path", ["missing.json", "bad.json"])
def test_no_previous_measurement(tmp_path, path):
    (tmp_path / "bad.json").write_text("{")
    assert ros_periods.load_previous(str(tmp_path / path), {"tau": 0.5}) == {}
