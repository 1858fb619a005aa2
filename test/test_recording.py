"""Round trip and refusal tests of agv_graph_control.recording."""

import math

import numpy as np
import pytest

from agv_graph_control.recording import (
    RecordingError,
    RunRecorder,
    parse_lines,
    read_recording,
    read_recording_so_far,
)


def _write_sample(path):
    with RunRecorder(path, {"graph": "y_graph", "field": "circulating", "agvs": ["agv1", "agv2"]}) as rec:
        rec.write("vehicle_state", 0.0, {"agv_id": "agv1", "edge": "e1", "position": 0.5, "velocity": 0.1})
        rec.write("vehicle_state", 0.0, {"agv_id": "agv2", "edge": "e2", "position": 0.25, "velocity": -0.2})
        rec.write("cspace", 0.0, {"cell": "D12", "r": 0.5, "theta": np.float64(0.3), "phi": 0.7,
                                  "separation": 0.75, "symbol": -1})
        rec.write("protective_stop", 0.05, {"reason": "separation below 0.1", "active": True})
        rec.write("vehicle_state", 0.1, {"agv_id": "agv1", "edge": "e1", "position": np.float32(0.51),
                                         "velocity": 0.0})
        rec.write("event", 0.1, {"symbol": "(x1)"})
        rec.write("event", 0.15, {"text": "supervisor started"})
        rec.write("cspace", 0.1, {"cell": "D12", "r": 0.5, "theta": 0.31, "phi": float("nan"),
                                  "separation": 0.76, "symbol": 0})
        rec.write("protective_stop", 0.2, {"reason": "separation below 0.1", "active": False})
        rec.write("my_kind", 0.3, {"anything": [1, 2, 3]})
        assert rec.count == 10
    assert rec.closed


def test_round_trip(tmp_path):
    path = tmp_path / "run.jsonl"
    _write_sample(path)
    lines = path.read_text().splitlines()
    assert len(lines) == 11
    rec = read_recording(path)
    assert rec.header["kind"] == "header" and rec.header["version"] == 1
    assert rec.header["agvs"] == ["agv1", "agv2"]
    assert [r["kind"] for r in rec.records] == [
        "vehicle_state", "vehicle_state", "cspace", "protective_stop", "vehicle_state",
        "event", "event", "cspace", "protective_stop", "my_kind"]
    assert rec.kinds == {"vehicle_state": 3, "cspace": 2, "protective_stop": 2, "event": 2, "my_kind": 1}
    assert rec.duration == pytest.approx(0.3)
    assert rec.agv_ids() == ["agv1", "agv2"]

    vs = rec.vehicle_series()
    np.testing.assert_allclose(vs["agv1"]["t"], [0.0, 0.1])
    np.testing.assert_allclose(vs["agv1"]["position"], [0.5, 0.51], rtol=1e-6)
    assert vs["agv2"]["edge"] == ["e2"]
    np.testing.assert_allclose(vs["agv2"]["velocity"], [-0.2])

    cs = rec.cspace_series()
    np.testing.assert_allclose(cs["theta"], [0.3, 0.31])
    assert cs["phi"][0] == 0.7 and math.isnan(cs["phi"][1])  # NaN is written as null
    assert cs["cell"] == ["D12", "D12"] and cs["symbol"] == [-1, 0]

    assert rec.events() == [(0.1, "(x1)"), (0.15, "supervisor started")]
    assert rec.protective_stops() == [(0.05, 0.2, "separation below 0.1")]
    assert rec.of_kind("my_kind")[0]["anything"] == [1, 2, 3]


def test_open_stop_closes_at_last_record(tmp_path):
    path = tmp_path / "run.jsonl"
    with RunRecorder(path, {}) as rec:
        rec.write("protective_stop", 1.0, {"reason": "lost agv2", "active": True})
        rec.write("event", 2.5, {"text": "shutdown"})
    assert read_recording(path).protective_stops() == [(1.0, 2.5, "lost agv2")]


def test_truncated_run_is_readable(tmp_path):
    # Lines are flushed as written: a reader sees them before close().
    path = tmp_path / "run.jsonl"
    rec = RunRecorder(path, {"graph": "y"})
    rec.write("event", 0.0, {"text": "start"})
    assert len(read_recording(path).records) == 1
    rec.close()
    rec.close()


def test_a_recording_being_written_reads_up_to_its_last_complete_line(tmp_path):
    path = tmp_path / "run.jsonl"
    assert read_recording_so_far(path) is None  # not there yet
    path.write_bytes(b'{"kind": "header", "ver')
    assert read_recording_so_far(path) is None  # its header is being written
    path.write_text('{"kind": "header", "version": 1}\n{"kind": "event", "t": 0.5, "symbol": "(x1)"}\n'
                    '{"kind": "event", "t": 0.6, "sym')
    rec = read_recording_so_far(path)
    assert [r["symbol"] for r in rec.of_kind("event")] == ["(x1)"]
    with open(path, "a") as f:
        f.write('bol": "(x2)"}\n')
    assert [r["symbol"] for r in read_recording_so_far(path).of_kind("event")] == ["(x1)", "(x2)"]
    path.write_text('{"kind": "header", "version": 1}\n[1]\n')
    with pytest.raises(RecordingError, match="line 2: expected a JSON object"):
        read_recording_so_far(path)  # a complete line that is not a record is an error, not "later"


@pytest.mark.parametrize(
    "text, fragment",
    [
        ("", "empty file"),
        ('{"kind": "event", "t": 0}\n', "line 1: the first line must be the header"),
        ('{"kind": "header", "version": 7}\n', "line 1: recording version 7"),
        ('{"kind": "header", "version": 1}\n{"kind": "event", "t": 0\n', "line 2: not valid JSON"),
        ('{"kind": "header", "version": 1}\n\n[1, 2]\n', "line 3: expected a JSON object"),
        ('{"kind": "header", "version": 1}\n{"kind": "event"}\n', "line 2: record 'event' needs a finite number 't'"),
        ('{"kind": "header", "version": 1}\n{"kind": "event", "t": "soon"}\n', "needs a finite number 't'"),
        ('{"kind": "header", "version": 1}\n{"t": 1.0}\n', "line 2: a record needs a string 'kind'"),
        ('{"kind": "header", "version": 1}\n{"kind": "vehicle_state", "t": 1, "agv_id": "a"}\n',
         "line 2: record 'vehicle_state' lacks field(s) edge, position, velocity"),
        ('{"kind": "header", "version": 1}\n{"kind": "cspace", "t": 1, "cell": "D12", "r": "a", '
         '"theta": 0, "phi": 0, "separation": 1, "symbol": null}\n',
         "line 2: record 'cspace' needs a number (or null) as 'r', got 'a'"),
        ('{"kind": "header", "version": 1}\n{"kind": "vehicle_state", "t": 1, "agv_id": "a", '
         '"edge": "e1", "position": true, "velocity": 0}\n',
         "line 2: record 'vehicle_state' needs a number (or null) as 'position', got True"),
    ],
)
def test_malformed_is_refused_naming_the_line(text, fragment):
    with pytest.raises(RecordingError) as info:
        parse_lines(text.splitlines(True), source="f.jsonl")
    assert fragment in str(info.value)
    assert "f.jsonl" in str(info.value)


def test_writer_refuses_bad_records(tmp_path):
    with pytest.raises(ValueError, match="may not set 'version'"):
        RunRecorder(tmp_path / "a.jsonl", {"version": 3})
    with RunRecorder(tmp_path / "b.jsonl", {}) as rec:
        with pytest.raises(ValueError, match="kind must be"):
            rec.write("header", 0.0, {})
        with pytest.raises(ValueError, match="finite"):
            rec.write("event", float("inf"), {})
        with pytest.raises(ValueError, match="may not set 't'"):
            rec.write("event", 0.0, {"t": 1})
    with pytest.raises(ValueError, match="closed"):
        rec.write("event", 0.0, {})
