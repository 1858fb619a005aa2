"""Recording round trip through ROS: `agv run --record` writes a run that reads back whole and plots.

Starts the circulating demo (every node its own process) on a private ROS_DOMAIN_ID with
localhost-only discovery, for a few seconds, then reads the recording back.
"""

import importlib.util
import json
import os
import signal
import subprocess
import sys

import pytest

pytest.importorskip("matplotlib")
if importlib.util.find_spec("rclpy") is None:
    pytest.skip("rclpy is not installed in this interpreter (use the .venv: make test)",
                allow_module_level=True)

from agv_graph_control.plot.run_plot import plot_run  # noqa: E402
from agv_graph_control.plot._mpl import save_figure  # noqa: E402
from agv_graph_control.recording import read_recording  # noqa: E402

RUN_SECONDS = 14.0


def test_recorded_ros_run_reads_back_and_plots(tmp_path):
    record = tmp_path / "run.jsonl"
    env = dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 70), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
               ROS_LOG_DIR=str(tmp_path / "roslog"), ROS_HOME=str(tmp_path / "roshome"), MPLBACKEND="Agg")
    cmd = [sys.executable, "-m", "agv_graph_control.cli.main", "run", "--duration", str(RUN_SECONDS),
           "--record", str(record), "--json", "--log-dir", str(tmp_path / "logs")]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    try:
        out, err = proc.communicate(timeout=RUN_SECONDS + 40)
    finally:
        if proc.poll() is None:
            os.killpg(proc.pid, signal.SIGKILL)
            proc.wait(timeout=10)
    assert proc.returncode == 0, err[-2000:]
    summary = json.loads(out.strip().splitlines()[-1])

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
    d_cells = {"D12", "D32", "D31", "D21", "D23", "D13"}
    assert cells <= d_cells | {"fin1", "fin2", "fin3"} and len(cells & d_cells) >= 3

    fig = plot_run(rec)
    assert [k for _, k in fig.agv_run["docks"]] == [r["index"] for r in rec.of_kind("event")]
    png, svg = save_figure(fig, tmp_path / "run")
    assert os.path.getsize(png) > 10_000 and os.path.getsize(svg) > 10_000
