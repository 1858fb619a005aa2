"""A fleet run's recording (``agv run FLEET --record``) drawn by ``agv plot run``: paths, the least
separation over time, protective stops and orders done (pure: a recording written here)."""

from __future__ import annotations

import pytest

pytest.importorskip("matplotlib")


def _recording(path):
    from agv_graph_control.recording import RunRecorder

    with RunRecorder(path, {"source": "agv run", "fleet": True, "graph": "warehouse", "agv_ids": ["a0", "a1", "a2"],
                            "min_separation": 0.8, "separation": 1.0, "regions": 2}) as rec:
        for k in range(21):
            t = 0.1 * k
            rec.write("vehicle_state", t, {"agv_id": "a0", "edge": "aisle1_1", "position": 0.5 + 0.1 * k,
                                           "velocity": 1.0, "stamp": 100 + t})
            rec.write("vehicle_state", t + 0.01, {"agv_id": "a1", "edge": "aisle1_1", "position": 4.0,
                                                  "velocity": 0.0, "stamp": 100 + t})
            rec.write("vehicle_state", t + 0.02, {"agv_id": "a2", "edge": "spur0_1e", "position": 2.5,
                                                  "velocity": 0.0, "stamp": 100 + t})
        rec.write("protective_stop", 0.5, {"agv_id": "a1", "reason": "movement authority expired", "active": True})
        rec.write("protective_stop", 1.2, {"agv_id": "a1", "reason": "", "active": False})
        rec.write("protective_stop", 1.8, {"agv_id": "a2", "reason": "no valid command", "active": True})
        rec.write("order_event", 1.5, {"agv": "a0", "order": "o1", "event": "done", "stage": None, "station": "x"})


def test_a_fleet_recording_is_drawn_with_paths_separation_stops_and_orders(tmp_path):
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.plot.fleet_plot import plot_fleet_recording
    from agv_graph_control.recording import read_recording

    path = tmp_path / "run.jsonl"
    _recording(path)
    g = plot_fleet_recording(read_recording(path)).agv_fleet_run
    assert sorted(g["paths"]) == ["a0", "a1", "a2"] and len(g["paths"]["a0"]) == 21
    # Sampled every 0.5 s once two AGVs were heard: a0 closes in on a1 along aisle1_1, from 3 m at
    # t = 0.5 to 1.5 m at t = 2 (a2 is farther).
    assert g["least"][0] == pytest.approx(3.0, abs=1e-6) and g["least"][-1] == pytest.approx(1.5, abs=1e-6)
    assert g["stops"]["a1"] == [(0.5, 1.2, "movement authority expired")]
    assert g["stops"]["a2"][0][:2] == (1.8, pytest.approx(2.02))   # still stopped at the end
    assert g["done"] == [1.5]


@pytest.mark.slow
def test_agv_plot_run_draws_a_fleet_recording(tmp_path):
    from agv_graph_control.cli.main import main

    path = tmp_path / "run.jsonl"
    _recording(path)
    out = tmp_path / "run.png"
    assert main(["plot", "run", str(path), "--out", str(out)]) == 0
    assert out.stat().st_size > 10_000


def test_a_single_agv_recording_on_its_own_layout_is_drawn_on_that_layout(tmp_path):
    """Not the Y-graph's configuration space (it used to draw an empty disc for mode single)."""
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.cli.plot import _on_the_y_graph
    from agv_graph_control.recording import RunRecorder, read_recording

    graph = tmp_path / "mine.yaml"
    graph.write_text("vertices: {A: [0, 0], B: [2, 0], C: [2, 2]}\nedges: {ab: [A, B], bc: [B, C]}\n")
    path = tmp_path / "single.jsonl"
    with RunRecorder(path, {"source": "agv run", "config": "mine_single.yaml", "graph": str(graph),
                            "agv_ids": ["x"], "min_separation": 0.05}) as rec:
        for k in range(20):
            rec.write("vehicle_state", 0.1 * k, {"agv_id": "x", "edge": "ab", "position": 0.1 * k, "velocity": 1.0,
                                                 "stamp": 100 + 0.1 * k})
    header = read_recording(path).header
    assert not _on_the_y_graph(header) and _on_the_y_graph({"graph": "Y"})
    from agv_graph_control.cli.main import main

    out = tmp_path / "single.png"
    assert main(["plot", "run", str(path), "--out", str(out)]) == 0
    from agv_graph_control.plot.fleet_plot import plot_fleet_recording

    fig = plot_fleet_recording(read_recording(path))
    assert len(fig.agv_fleet_run["paths"]["x"]) == 20
    assert "Recorded run on" in fig.axes[0].get_title() and "fleet" not in fig.axes[0].get_title()


def test_agv_plot_run_draws_a_recording_cut_off_mid_line_with_a_warning(tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.cli.main import main

    path = tmp_path / "run.jsonl"
    _recording(path)
    text = path.read_text()
    cut = tmp_path / "cut.jsonl"
    cut.write_text(text[: len(text) - 40])   # the last line half written, as by a killed run
    assert main(["plot", "run", str(cut), "--out", str(tmp_path / "cut.png")]) == 0
    assert "its last line is incomplete" in capsys.readouterr().err
    bad = tmp_path / "bad.jsonl"
    lines = text.splitlines(keepends=True)
    bad.write_text("".join(lines[:5]) + "{not json\n" + "".join(lines[5:]))   # broken inside: refused
    assert main(["plot", "run", str(bad), "--out", str(tmp_path / "bad.png")]) == 2


def test_the_braking_at_the_runs_end_is_no_protective_stop_in_the_picture(tmp_path):
    from agv_graph_control.plot.fleet_plot import fleet_recording_series
    from agv_graph_control.recording import RunRecorder, read_recording
    from agv_graph_control.graph import load_graph

    path = tmp_path / "run.jsonl"
    with RunRecorder(path, {"source": "agv run", "fleet": True, "graph": "warehouse", "agv_ids": ["a0"],
                            "min_separation": 0.8, "separation": 1.0}) as rec:
        rec.write("vehicle_state", 0.0, {"agv_id": "a0", "edge": "aisle1_1", "position": 0.5, "velocity": 0.0,
                                         "stamp": 100.0})
        rec.write("protective_stop", 5.0, {"agv_id": "a0", "reason": "SIGINT received: braking to rest before exit",
                                           "active": True, "stop_kind": "halt"})
        rec.write("vehicle_state", 5.5, {"agv_id": "a0", "edge": "aisle1_1", "position": 0.5, "velocity": 0.0,
                                         "stamp": 105.5})
    g = fleet_recording_series(read_recording(path), load_graph("warehouse"))
    assert g["stops"] == {}


def test_a_header_only_recording_is_drawn_with_a_warning_and_a_disconnected_graph_with_the_option(tmp_path, capsys):
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.cli.main import main
    from agv_graph_control.recording import RunRecorder

    path = tmp_path / "empty.jsonl"
    with RunRecorder(path, {"source": "agv run", "fleet": True, "graph": "warehouse", "agv_ids": ["a0"],
                            "min_separation": 0.8, "separation": 1.0}):
        pass
    assert main(["plot", "run", str(path), "--out", str(tmp_path / "e.png")]) == 0
    assert "has its header and no record" in capsys.readouterr().err
    g = tmp_path / "two.yaml"
    g.write_text("vertices: {A: [0, 0], B: [1, 0], P: [5, 5], Q: [6, 5]}\nedges: {ab: [A, B], pq: [P, Q]}\n")
    assert main(["plot", "graph", "--graph", str(g), "--out", str(tmp_path / "g")]) == 2
    assert main(["plot", "graph", "--graph", str(g), "--allow-disconnected", "--out", str(tmp_path / "g")]) == 0


def test_the_fleet_picture_draws_one_way_lanes_in_their_colour_with_their_direction():
    import matplotlib

    matplotlib.use("Agg")
    from agv_graph_control.fleet.layout import FleetLayout
    from agv_graph_control.fleet.simulator import docked_positions, start_stations
    from agv_graph_control.plot.fleet_plot import plot_fleet_frame
    from agv_graph_control.plot.graph_plot import ONE_WAY_COLOR
    from test_fleet_layout import ring_with_spurs

    lay = FleetLayout(ring_with_spurs(one_way=["ab", "bc", "cd", "da"]))
    edge, dist = docked_positions(lay, start_stations(lay, 2, 0))
    import numpy as np

    fig = plot_fleet_frame(lay, edge, dist, np.full(2, -1))
    ax = fig.axes[0]
    lanes = [ln for ln in ax.lines if matplotlib.colors.same_color(ln.get_color(), ONE_WAY_COLOR) and len(ln.get_xdata()) > 2]
    arrows = [t for t in ax.texts if getattr(t, "arrow_patch", None) is not None]
    assert len(lanes) == 4 and len(arrows) == 4
    assert "one-way lane (arrow: its direction)" in [t.get_text() for t in ax.get_legend().get_texts()]
