"""Recording round trip through ROS: `agv run --record` writes a run that reads back whole and plots.

Starts the circulating demo (every node its own process) on the session's ROS_DOMAIN_ID
(``ros_env``) with localhost-only discovery until a probe has seen three docking events,
ends it with SIGINT, then reads the recording back.
"""

import importlib.util
import json
import os
import signal
import sys

import pytest

pytest.importorskip("matplotlib")
if importlib.util.find_spec("rclpy") is None:
    pytest.skip("rclpy is not installed in this interpreter (use the .venv: make test)",
                allow_module_level=True)

from agv_graph_control.plot.run_plot import plot_run  # noqa: E402
from agv_graph_control.plot._mpl import save_figure  # noqa: E402
from agv_graph_control.recording import read_recording, read_recording_so_far  # noqa: E402


def test_recorded_ros_run_reads_back_and_plots(ros_probe, processes, tmp_path, monkeypatch):
    monkeypatch.setenv("MPLBACKEND", "Agg")
    record = tmp_path / "run.jsonl"
    runner = processes.start([sys.executable, "-m", "agv_graph_control.cli.main", "run", "--record",
                              str(record), "--json", "--log-dir", str(tmp_path / "logs")], "agv_run")
    d_cells = {"D12", "D32", "D31", "D21", "D23", "D13"}

    def recorded():
        # What the assertions below read, in the recording as it grows: the runner's recorder is
        # a subscriber of its own, which may match and receive later than the probe.
        rec = read_recording_so_far(record)
        if rec is None:
            return False
        kinds = rec.kinds
        return (len(rec.of_kind("event")) >= 2 and kinds.get("vehicle_state", 0) > 50 and kinds.get("cspace", 0) > 50
                and set(rec.vehicle_series()) == {"x", "y"} and len(set(rec.cspace_series()["cell"]) & d_cells) >= 2)

    # Until three docking events and enough states at the probe and in the recording (not a fixed
    # duration), then Ctrl-C.
    ros_probe.wait_for(lambda: len(ros_probe.events()) >= 3 and len(ros_probe.get("/agv/x/state")) > 60
                       and len(ros_probe.get("/agv/cspace")) > 60 and recorded(), 120.0,
                       "three docking events, 60 states of x and 60 configuration-space states, and in the "
                       "recording 2 events, the states of x and y, 50 cspace states in 2 disc cells")
    assert processes.end(runner, signal.SIGINT, timeout=30.0) == 0, processes.log(runner)
    out = processes.log(runner)
    summary = json.loads([line for line in out.splitlines() if line.startswith("{")][-1])

    rec = read_recording(record)
    assert rec.header["source"] == "agv run" and rec.header["agv_ids"] == ["x", "y"]
    kinds = rec.kinds
    assert kinds.get("vehicle_state", 0) > 50 and kinds.get("cspace", 0) > 50
    # Every docking event the monitor counted is in the file, in order.
    symbols = [r["symbol"] for r in rec.of_kind("event")]
    assert len(symbols) == summary["docking_events"] >= 2
    assert "".join(symbols) == summary["word"]
    vs = rec.vehicle_series()
    assert set(vs) == {"x", "y"}
    for s in vs.values():
        assert ((s["position"] >= 0) & (s["position"] <= 1 + 1e-9)).all()
    cells = set(rec.cspace_series()["cell"])
    # Three docking events of the dance pass through at least two disc cells (the recording may
    # start after the probe's first event on a busy machine: not three).
    assert cells <= d_cells | {"fin1", "fin2", "fin3"} and len(cells & d_cells) >= 2

    fig = plot_run(rec)
    assert [k for _, k in fig.agv_run["docks"]] == [r["index"] for r in rec.of_kind("event")]
    png, svg = save_figure(fig, tmp_path / "run")
    assert os.path.getsize(png) > 10_000 and os.path.getsize(svg) > 10_000
