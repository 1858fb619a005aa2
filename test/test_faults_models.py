"""The fault models of the relay and the campaign's metrics (pure Python)."""

from __future__ import annotations

import pytest

from agv_graph_control.faults import (FAULTS, FaultError, FaultyLink, LinkFault, aggregate, markdown_table,
                                      keep_notes, report_markdown,
                                      run_metrics, select, throughput_loss, true_separations,
                                      violation_episodes)
from agv_graph_control.graph import load_graph


def _stream(link, n=1000, spacing=0.01):
    out = []
    for k in range(n):
        link.push(k * spacing, k)
        out += [(k * spacing, m) for m in link.due(k * spacing)]
    out += [(1e9, m) for m in link.due(1e9)]
    return out


def test_no_fault_passes_every_message_at_once_in_order():
    link = FaultyLink()
    assert LinkFault().passes_through
    assert [m for _, m in _stream(link, 100)] == list(range(100))


def test_drop_loses_about_the_given_share():
    link = FaultyLink(LinkFault(drop=0.3), seed=1)
    got = _stream(link)
    assert 250 < 1000 - len(got) < 350 and link.dropped == 1000 - len(got)


def test_delay_holds_every_message_and_jitter_reorders():
    link = FaultyLink(LinkFault(delay=0.1), seed=2)
    for k in range(10):
        link.push(k * 0.01, k)
    assert link.due(0.099) == []
    assert link.due(0.1) == [0] and link.due(0.1501) == [1, 2, 3, 4, 5]
    link = FaultyLink(LinkFault(delay=0.1, jitter=0.05), seed=3)
    got = [m for _, m in _stream(link, 200)]
    assert sorted(got) == list(range(200)) and got != list(range(200))


def test_duplicate_reorder_and_freeze():
    got = [m for _, m in _stream(FaultyLink(LinkFault(duplicate=0.5), seed=4), 200)]
    assert len(got) > 250 and set(got) == set(range(200))
    link = FaultyLink(LinkFault(reorder=0.3), seed=5)
    got = [m for _, m in _stream(link, 200)]
    assert link.reordered > 30 and got != sorted(got) and len(set(got)) >= 199
    link = FaultyLink(LinkFault(freeze=True))
    assert _stream(link, 50) == [] and link.dropped == 50


@pytest.mark.parametrize("d, words", [({"drop": 1.5}, "probability"), ({"delay": -1}, "seconds"),
                                      ({"dealy": 0.1}, "unknown key"), ([1], "JSON object"),
                                      ({"freeze": 1}, "true or false")])
def test_bad_link_faults_are_refused(d, words):
    with pytest.raises(FaultError, match=words):
        LinkFault.from_dict(d)


def test_the_catalogue_holds_the_faults_of_the_issue():
    names = [f.name for f in FAULTS]
    assert names == ["none", "busy1", "busy2", "loss30", "loss80", "delay100", "delay250", "freeze_sup",
                     "freeze_veh", "kill_veh", "kill_sup", "kill_runner", "flood", "perturb"]
    assert [f.name for f in select("loss30, none", {f.name: f for f in FAULTS}, "fault")] == ["loss30", "none"]
    with pytest.raises(FaultError, match="unknown fault 'los30'"):
        select("los30", {f.name: f for f in FAULTS}, "fault")


def test_true_separation_brings_the_states_to_common_instants():
    g = load_graph("Y")
    # y moves towards the head of e1 at speed 1; its state 5 ms before x's is moved forward
    states = {"x": [(1.0, "e1", 0.5, 0.0)], "y": [(0.995, "e1", 0.6, 1.0), (1.1, "e1", 0.7, 1.0)]}
    (t, d), = true_separations(g, states)
    assert t == 1.0 and d == pytest.approx(0.105)
    assert true_separations(g, {"x": [(1.0, "e1", 0.5, 0.0)], "y": [(2.0, "e1", 0.6, 0.0)]}) == []


def test_metrics_of_a_run():
    seps = [(0.0, 0.5), (1.0, 0.04), (1.1, 0.03), (1.2, 0.2), (2.0, 0.01), (3.0, 0.3)]
    assert violation_episodes(seps, 0.05) == 2 and violation_episodes(seps, 0.05, imposed_until=1.05) == 1
    m = run_metrics(seps, 0.05, events=[0.5, 4.0, 5.0], stops=[0.2, 1.5], fault_start=1.0, fault_end=3.0,
                    run_end=6.0, motion=[(1.4, 0.0)])
    assert m == {"least_separation": 0.01, "violations": 2, "protective_stops": 1, "time_to_stop": 0.4,
                 "time_to_recover": 1.0, "events_after": 2, "event_rate": 0.4}
    assert throughput_loss(0.3, 0.4) == 25.0 and throughput_loss(0.3, None) is None


def test_a_cell_summarizes_its_runs():
    runs = [{"least_separation": 0.2, "violations": 0, "protective_stops": 2, "time_to_stop": 0.3,
             "time_to_recover": 1.0, "event_rate": 0.5},
            {"least_separation": 0.1, "violations": 1, "protective_stops": 1, "time_to_stop": 0.5,
             "time_to_recover": None, "event_rate": 0.3},
            {"error": "no docking event within 90 s of the start"}]
    cell = aggregate(runs)
    assert cell == {"runs": 2, "least_separation": 0.1, "violations": 1, "protective_stops": 1.5,
                    "time_to_stop": 0.5, "time_to_recover": 1.0, "not_recovered": 1, "event_rate": 0.4,
                    "errors": ["no docking event within 90 s of the start"]}
    one_agv = aggregate([{"least_separation": None, "violations": 0, "protective_stops": 0,
                          "time_to_stop": None, "time_to_recover": None, "event_rate": 0.2}])
    assert one_agv["least_separation"] is None and one_agv["not_recovered"] == 1


def test_the_report_has_one_line_per_cell():
    row = {"mode": "pattern", "fault": "none", "runs": 2, "least_separation": 0.2, "min_separation": 0.05,
           "violations": 0, "protective_stops": 0.5, "time_to_stop": None, "time_to_recover": 0.4,
           "not_recovered": 1, "throughput_loss": 0.0,
           "samples": [{"measured_at": "2026-12-15T08:00:00Z", "commit": "abc1234"}]}
    single = {"mode": "single", "fault": "none", "runs": 1, "least_separation": None, "min_separation": None,
              "violations": 0, "protective_stops": 0, "time_to_stop": None, "time_to_recover": 2.0,
              "not_recovered": 0, "throughput_loss": 0.0, "samples": []}
    table = markdown_table({("pattern", "none"): row, ("single", "none"): single}, ["pattern", "single"],
                           ["none"])
    assert table.splitlines()[2] == ("| pattern | none | 2 | 0.2000 (min 0.05) | 0 | 0.5 | - | "
                                     "0.40 (1 of 2 runs: no event) | 0 % |")
    assert table.splitlines()[3] == "| single | none | 1 | n/a (one AGV) | n/a | 0 | - | 2.00 | 0 % |"
    doc = report_markdown([row, single], ["pattern", "single"], "make faults",
                          {"pattern": ("two AGVs", "docking events")})
    assert "Total violations: **0**" in doc and "commit(s) abc1234" in doc
    assert "| pattern | two AGVs | docking events |" in doc


def test_a_rewritten_report_keeps_the_hand_written_notes():
    old = "# Reliability\n\n| old table |\n\n## Notes on this measurement\n\n- written by hand\n"
    new = keep_notes("# Reliability\n\n| new table |\n", old)
    assert new == "# Reliability\n\n| new table |\n\n## Notes on this measurement\n\n- written by hand\n"
    assert keep_notes("# only measured\n", "# no notes here\n") == "# only measured\n"
