"""`agv plot run`: a recording (here written from a simulated circulating-flow run) is drawn."""

import math

import numpy as np
import pytest

pytest.importorskip("matplotlib")

from agv_graph_control.cli.main import main  # noqa: E402
from agv_graph_control.grammar.symbols import SYMBOLS, docked_symbol  # noqa: E402
from agv_graph_control.plot.field_plot import simulate_orbits  # noqa: E402
from agv_graph_control.plot.run_plot import plot_run, run_geometry  # noqa: E402
from agv_graph_control.recording import RunRecorder, read_recording  # noqa: E402
from agv_graph_control.ygraph.circulating_flow import CirculatingFlow  # noqa: E402
from agv_graph_control.ygraph.configuration import cell_name, classify, separation  # noqa: E402


def _record_simulated_run(path, duration=16.0):
    """Write what the monitor writes, from a simulated run (fin start), every 2nd sample."""
    field = CirculatingFlow()
    o = simulate_orbits(field, [(2, 0.3, 2, 0.6)], duration)[0]
    written = []
    with RunRecorder(path, {"field": "circulating", "graph": "Y", "source": "simulation"}) as rec:
        last = -1
        for i in range(0, len(o["t"]), 2):
            t, ix, a, iy, b = float(o["t"][i]), int(o["ix"][i]), o["a"][i], int(o["iy"][i]), o["b"][i]
            for agv, e, d in (("agv1", ix, a), ("agv2", iy, b)):
                rec.write("vehicle_state", t, {"agv_id": agv, "edge": f"e{e}" if e else "v0",
                                               "position": float(d), "velocity": 0.0})
            sym = int(docked_symbol(ix, a, iy, b))
            rec.write("cspace", t, {"cell": cell_name(classify(ix, a, iy, b)), "r": o["r"][i],
                                    "theta": o["theta"][i], "phi": float(field.lyapunov(ix, a, iy, b)),
                                    "separation": float(separation(ix, a, iy, b)), "symbol": sym})
            if sym >= 0 and sym != last:
                rec.write("event", t, {"symbol": SYMBOLS[sym]})
                written.append((t, sym))
            last = sym
        rec.write("protective_stop", 3.0, {"reason": "separation below 0.2", "active": True})
        rec.write("protective_stop", 4.5, {"reason": "separation below 0.2", "active": False})
        rec.write("event", 5.0, {"text": "operator note"})
    return o, written


@pytest.mark.slow
def test_run_picture_geometry(tmp_path):
    path = tmp_path / "run.jsonl"
    orbit, docks = _record_simulated_run(path)
    rec = read_recording(path)
    g = run_geometry(rec)
    assert g["docks"] == docks and len(docks) >= 6
    assert all((k2 - k1) % 12 in (1, 2) for (_, k1), (_, k2) in zip(docks, docks[1:]))
    assert g["other_events"] == [(5.0, "operator note")]
    assert g["stops"] == [(3.0, 4.5, "separation below 0.2")]
    cs = g["cspace"]
    assert cs["fin"][0] and not cs["fin"][-1]  # starts on fin2, leaves it
    assert np.all(np.isnan(cs["X"][cs["fin"]]))
    on_d = ~cs["fin"]
    np.testing.assert_allclose(np.hypot(cs["X"][on_d], cs["Y"][on_d]), cs["r"][on_d])
    np.testing.assert_allclose(np.arctan2(cs["Y"][on_d], cs["X"][on_d]) % (2 * math.pi),
                               cs["theta"][on_d] % (2 * math.pi), atol=1e-9)
    assert set(g["vehicles"]) == {"agv1", "agv2"}
    fig = plot_run(rec)
    assert fig.agv_run["docks"] == docks


@pytest.mark.slow
def test_agv_plot_run_writes_images(tmp_path, capsys):
    path = tmp_path / "run.jsonl"
    _record_simulated_run(path, duration=8.0)
    out = str(tmp_path / "run")
    assert main(["plot", "run", str(path), "--out", out]) == 0
    assert (tmp_path / "run.png").stat().st_size > 10_000
    assert (tmp_path / "run.svg").stat().st_size > 10_000


def test_header_only_recording_still_plots(tmp_path):
    path = tmp_path / "empty.jsonl"
    with RunRecorder(path, {"field": "circulating"}):
        pass
    fig = plot_run(path)
    assert fig.agv_run["docks"] == [] and fig.agv_run["stops"] == []


def test_malformed_recording_is_refused_with_the_line(tmp_path, capsys):
    path = tmp_path / "bad.jsonl"
    path.write_text('{"kind": "header", "version": 1}\n{"kind": "cspace", "t": 0.0, "cell": "D12"}\n')
    assert main(["plot", "run", str(path), "--out", str(tmp_path / "x")]) == 2
    err = capsys.readouterr().err
    assert "line 2" in err and "lacks field(s) r, theta, phi, separation, symbol" in err
