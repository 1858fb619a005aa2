"""``agv graph show``: listing and refusals (exit 2, message on stderr or in the JSON)."""

import json

from agv_graph_control.cli.main import main


def test_show_demo_json(capsys):
    assert main(["graph", "show", "demo", "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert "error" not in info
    assert {v["name"]: v["degree"] for v in info["vertices"]}["hub"] == 5
    assert {e["name"]: e["length"] for e in info["edges"]}["spur_w"] == 2.0
    assert len(info["components"]) == 1


def test_show_text(capsys):
    assert main(["graph", "show", "Y"]) == 0
    out = capsys.readouterr().out
    assert "4 vertices, 3 edges" in out and "e2  v0 -> v2  length 1" in out


def test_show_marks_one_way_edges_and_lists_the_stations(tmp_path, capsys):
    f = tmp_path / "ow.yaml"
    f.write_text("vertices: {A: [0, 0], B: [4, 0], C: [8, 0]}\nedges: {ab: [A, B], bc: [B, C]}\n"
                 "one_way: [ab]\nstations: [A, C]\n")
    assert main(["graph", "show", str(f)]) == 0
    out = capsys.readouterr().out
    assert "ab  A -> B  length 4  one-way (tail to head only)" in out
    assert "bc  B -> C  length 4\n" in out and "stations: A, C" in out
    assert main(["graph", "show", str(f), "--json"]) == 0
    info = json.loads(capsys.readouterr().out)
    assert [e["one_way"] for e in info["edges"]] == [True, False] and info["stations"] == ["A", "C"]


def test_refusal_exit_2(tmp_path, capsys):
    p = tmp_path / "bad.yaml"
    p.write_text("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B, -2]}\n")
    assert main(["graph", "show", str(p)]) == 2
    err = capsys.readouterr().err
    assert "edge 'ab' has length -2.0" in err
    assert main(["graph", "show", str(p), "--json"]) == 2
    got = json.loads(capsys.readouterr().out)
    assert set(got) == {"error"} and "edge 'ab' has length -2.0" in got["error"]


def test_show_counts_in_the_singular(tmp_path, capsys):
    p = tmp_path / "one.yaml"
    p.write_text("vertices: {A: [0, 0], B: [1, 0]}\nedges: {ab: [A, B]}\n")
    assert main(["graph", "show", str(p)]) == 0
    assert "2 vertices, 1 edge, total length 1" in capsys.readouterr().out


def test_a_graph_not_found_lists_the_bundled_layouts(capsys):
    assert main(["graph", "show", "no_such_layout"]) == 2
    err = capsys.readouterr().err
    assert "graph file 'no_such_layout' not found" in err
    assert "demo" in err and "warehouse" in err and "loop_spurs" in err


def test_output_into_a_closed_pipe_ends_without_a_traceback():
    import subprocess
    import sys

    p = subprocess.Popen([sys.executable, "-m", "agv_graph_control.cli.main", "graph", "show", "demo"],
                         stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    p.stdout.close()  # the reader is gone before the command writes (as `agv graph show demo | true`)
    err = p.stderr.read().decode()
    assert p.wait(timeout=60) == 141, err
    assert "Traceback" not in err and "BrokenPipeError" not in err
