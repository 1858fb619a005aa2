"""``agv simulate single``: JSON keys, exit codes, refusals."""

import json

import pytest

from agv_graph_control.cli.main import main


def _json(capsys, argv):
    code = main(argv)
    return code, json.loads(capsys.readouterr().out)


def test_demo_layout_json(capsys):
    code, out = _json(capsys, ["simulate", "single", "--graph", "demo", "--pattern",
                               "spur_n,top,right,spur_e,b,a", "--start", "spur_w:0.3", "--json"])
    assert code == 0
    assert out["match"] is True and out["edges"] == out["expected"]
    assert out["edges"][:4] == ["spur_w", "d", "b", "a"]
    assert out["levels"] == [["spur_n", "top", "right", "spur_e", "b", "a"],
                             ["c", "d", "diag"], ["bottom", "left", "spur_w"]]
    assert out["realizes"] is True and out["lyapunov_increases"] == 0
    assert len(out["visits"]) == len(out["edges"]) - 1
    assert out["unreachable"] == []


def test_y_graph_repeated_edge_block_from_a_vertex(capsys):
    code, out = _json(capsys, ["simulate", "single", "--pattern", "e1@0.9,e2@0.9,e1@0.9,e3@0.9",
                               "--start", "v2", "--letters", "9", "--json"])
    assert code == 0
    assert out["start"] == {"edge": "e2", "dist": 1.0}
    assert out["edges"] == ["e2", "e1", "e3", "e1", "e2", "e1", "e3", "e1", "e2"]
    # goals at 0.9, capture radius 0.5 * 0.1: the first visit comes from v2, the others from v0
    assert out["visits"][0]["dist"] == pytest.approx(0.95)
    assert all(v["dist"] == pytest.approx(0.85) for v in out["visits"][1:])


def test_open_rmf_graph(capsys):
    code, out = _json(capsys, ["simulate", "single", "--graph", "config/graphs/open_rmf_example.yaml",
                               "--pattern", "junction-pantry,pantry-office,office-L1_v2,junction-L1_v2",
                               "--start", "charger", "--json", "--samples", "0.5"])
    assert code == 0 and out["match"]
    assert out["edges"][:2] == ["junction-charger", "junction-pantry"]
    assert len(out["samples"]["t"]) == len(out["samples"]["x"]) > 10


@pytest.mark.parametrize("argv, message", [
    (["--pattern", "e1,e4"], "pattern refused: block letter 'e4': unknown edge 'e4'"),
    (["--graph", "demo", "--pattern", "a,top,spur_e"],
     "pattern refused: edges 'top' and 'spur_e' do not meet"),
    (["--graph", "demo", "--pattern", "a,top,right"],
     "its last edge 'right' and its first edge 'a' do not meet"),
    (["--pattern", "e1,e2", "--alpha", "2"], "alpha must lie strictly between 0 and 1"),
    (["--pattern", "e1,e2", "--start", "e3:7"], "start refused: distance 7.0 is off edge 'e3'"),
    (["--graph", "nope.yaml", "--pattern", "e1"], "graph refused: graph file 'nope.yaml' not found"),
    (["--pattern", "e1,e2", "--duration", "-1"], "--duration must be a positive finite number"),
    (["--pattern", "e1,e2", "--duration", "inf"], "--duration must be a positive finite number"),
])
def test_refusals_exit_2(capsys, argv, message):
    assert main(["simulate", "single", *argv]) == 2
    assert message in capsys.readouterr().err
    code, out = _json(capsys, ["simulate", "single", *argv, "--json"])
    assert code == 2 and set(out) == {"error"} and message in out["error"]


def test_unreachable_start_is_reported(tmp_path, capsys):
    p = tmp_path / "two.yaml"
    p.write_text("vertices: {A: [0, 0], B: [1, 0], C: [5, 0], D: [6, 0]}\n"
                 "edges: {ab: [A, B], cd: [C, D]}\n")
    assert main(["simulate", "single", "--graph", str(p), "--pattern", "ab"]) == 2
    assert "disconnected" in capsys.readouterr().err
    assert main(["simulate", "single", "--graph", str(p), "--allow-disconnected",
                 "--pattern", "ab", "--start", "cd:0.5"]) == 2
    assert "block cannot be reached (edges cd)" in capsys.readouterr().err
    code, out = _json(capsys, ["simulate", "single", "--graph", str(p), "--allow-disconnected",
                               "--pattern", "ab", "--start", "ab:0.1", "--json"])
    assert code == 0 and out["unreachable"] == ["cd"]


@pytest.mark.parametrize("letters", [1, 2, 3, 5])
def test_letters_is_the_number_of_observed_edges(letters, capsys):
    # --letters 1 and 2 both observed two edges.
    code = main(["simulate", "single", "--graph", "Y", "--pattern", "e1,e2", "--letters",
                 str(letters), "--json"])
    out = json.loads(capsys.readouterr().out)
    assert code == 0 and len(out["edges"]) == letters


def test_one_way_lanes_are_kept_or_the_block_and_the_start_refused(tmp_path, capsys):
    ring = tmp_path / "ring.yaml"
    ring.write_text("vertices: {A: [0, 0], B: [1, 0], C: [1, 1], D: [0, 1]}\n"
                    "edges: {ab: [A, B], bc: [B, C], cd: [C, D], da: [D, A]}\none_way: [ab, bc, cd, da]\n")
    assert main(["simulate", "single", "--graph", str(ring), "--pattern", "da,cd,bc,ab", "--start", "ab:0.5"]) == 2
    assert "pattern refused: the block drives edge da head to tail" in capsys.readouterr().err
    code, d = _json(capsys, ["simulate", "single", "--graph", str(ring), "--pattern", "ab,bc,cd,da", "--start",
                             "ab:0.9", "--json"])
    assert code == 0 and d["match"] and d["edges"][:5] == ["ab", "bc", "cd", "da", "ab"]
    assert all(v["speed_in"] > 0 and v["speed_out"] > 0 for v in d["vertices"])   # every edge tail to head
    spur = tmp_path / "spur.yaml"
    spur.write_text("vertices: {a: [0, 0], b: [1, 0], c: [0, 1], d: [-1, 0]}\n"
                    "edges: {ab: [a, b], bc: [b, c], ca: [c, a], s: [a, d]}\none_way: [ab, bc, ca, s]\n")
    assert main(["simulate", "single", "--graph", str(spur), "--pattern", "ab,bc,ca", "--start", "s:0.5"]) == 2
    err = capsys.readouterr().err
    assert "start refused: from s:0.5 the AGV would drive edge s head to tail" in err and "Traceback" not in err


def test_runs_are_bounded_and_a_disconnected_graph_names_the_option(tmp_path, capsys):
    assert main(["simulate", "single", "--graph", "demo", "--pattern", "a,c", "--duration", "1e7"]) == 2
    assert "--duration 1e+07: at most 100000" in capsys.readouterr().err
    assert main(["simulate", "single", "--graph", "demo", "--pattern", "a,c", "--letters", "1000000"]) == 2
    assert "--letters 1000000: at most 100000" in capsys.readouterr().err
    g = tmp_path / "two.yaml"
    g.write_text("vertices: {A: [0, 0], B: [1, 0], P: [5, 5], Q: [6, 5]}\nedges: {ab: [A, B], pq: [P, Q]}\n")
    assert main(["simulate", "single", "--graph", str(g), "--pattern", "ab"]) == 2
    assert "disconnected" in (err := capsys.readouterr().err) and "--allow-disconnected" in err
