"""`agv plot ...` runs headless (Agg) and writes non-empty PNG and SVG; bad input exits 2."""

import os

import pytest

pytest.importorskip("matplotlib")

from agv_graph_control.cli.main import main  # noqa: E402

PNG_MAGIC = b"\x89PNG\r\n\x1a\n"


@pytest.fixture(autouse=True)
def _headless(monkeypatch):
    monkeypatch.delenv("DISPLAY", raising=False)
    monkeypatch.delenv("WAYLAND_DISPLAY", raising=False)
    monkeypatch.setenv("MPLBACKEND", "Agg")


def _check_images(stem):
    png, svg = f"{stem}.png", f"{stem}.svg"
    with open(png, "rb") as fh:
        head = fh.read(8)
    assert head == PNG_MAGIC and os.path.getsize(png) > 10_000
    with open(svg, encoding="utf-8") as fh:
        text = fh.read()
    assert "<svg" in text and len(text) > 10_000


@pytest.mark.slow
@pytest.mark.parametrize("argv, stem", [
    (["graph"], "graph"),
    (["cspace"], "cspace"),
    (["cells"], "cells"),
    (["field", "circulating", "--duration", "14", "--start", "x=e1:0.3,y=e2:0.2"], "circ"),
    (["field", "navigate", "x=e1:0.6,y=e3:0.3", "--duration", "10", "--start", "x=e2:0.3,y=e2:0.6"], "nav"),
])
def test_each_picture_is_written(tmp_path, capsys, argv, stem):
    out = str(tmp_path / stem)
    assert main(["plot", *argv, "--out", out]) == 0
    _check_images(out)
    assert f"wrote {out}.png and {out}.svg" in capsys.readouterr().out


@pytest.mark.slow
def test_graph_from_a_yaml_file(tmp_path):
    path = tmp_path / "h.yaml"
    path.write_text("name: H\nvertices: {a: [0, 0], b: [1, 0], c: [0, 1], d: [1, 1], e: [0.5, 0.5]}\n"
                    "edges:\n  - {name: ea, tail: e, head: a}\n  - {name: eb, tail: e, head: b}\n"
                    "  - {name: ec, tail: e, head: c}\n  - {name: ed, tail: e, head: d}\n")
    out = str(tmp_path / "h")
    assert main(["plot", "graph", "--graph", str(path), "--out", out + ".png"]) == 0
    _check_images(out)


@pytest.mark.parametrize("argv, fragment", [
    (["field", "navigate"], "'navigate' needs a goal"),
    (["field", "pattern"], "'pattern' needs a word"),
    (["field", "navigate", "x=e1:0.3,y=e1:0.3"], "collision"),
    (["field", "circulating", "extra"], "'circulating' takes no argument"),
    (["field", "swirl"], "unknown field kind 'swirl'"),
    (["field", "circulating", "--start", "x=e1:2,y=e2:0.1"], "outside [0, 1]"),
    (["field", "circulating", "--start", "x=e1:0.5"], "both x and y are needed"),
    (["field", "circulating", "--start", "x=v0,y=v0"], "is a collision"),
    (["field", "circulating", "--duration", "-1"], "--duration -1.0"),
    (["graph", "--graph", "no_such_layout"], "not found"),
    (["cells", "--out", "x.jpg"], "ending in .png or .svg"),
    (["cells", "--out", "pictures/"], "output 'pictures/' is a folder; give a file name in it"),
    (["cells", "--out", "."], "output '.' is a folder"),
    (["cspace", "--elev", "nan"], "--elev must be a finite angle in degrees"),
    (["cells", "--show"], "--show needs a display"),
    (["run", "/nonexistent/run.jsonl"], "cannot read /nonexistent/run.jsonl"),
])
def test_bad_input_exits_2_with_a_reason(tmp_path, monkeypatch, capsys, argv, fragment):
    monkeypatch.chdir(tmp_path)
    assert main(["plot", *argv]) == 2
    err = capsys.readouterr().err
    # the one prefix, argparse's form: agv <command>: error: (README, CLI conventions)
    assert err.startswith(f"agv plot {argv[0]}: error: ") and fragment in err
    assert not any(p.suffix == ".png" for p in tmp_path.iterdir())


@pytest.mark.slow
def test_pattern_field_is_drawn(tmp_path):
    out = str(tmp_path / "pattern")
    assert main(["plot", "field", "pattern", "(x1)(y2)(x3)", "--duration", "20",
                 "--start", "x=e1:0.3,y=e2:0.2", "--out", out]) == 0
    _check_images(out)


@pytest.mark.parametrize("word, fragment", [
    ("(x1)(x1)", "twice in a row"),
    ("(x9)", "(x9)"),
])
def test_bad_pattern_word_exits_2(tmp_path, capsys, word, fragment):
    assert main(["plot", "field", "pattern", word, "--out", str(tmp_path / "p")]) == 2
    err = capsys.readouterr().err
    assert err.startswith("agv plot field: error: ") and fragment in err


def test_characters_the_font_lacks_are_said_once_not_in_matplotlib_warnings(tmp_path):
    """A layout named 倉庫 printed four matplotlib UserWarnings with their source lines (helper,
    session 22); now one line says which characters are drawn as boxes and what to install."""
    import subprocess
    import sys

    graph = tmp_path / "uni.yaml"
    graph.write_text("name: 倉庫\nvertices:\n  k: [0, 0]\n  d1: [4, 0]\n  d2: [0, 4]\n  d3: [-4, 0]\n"
                     "edges:\n  e1: [k, d1]\n  e2: [k, d2]\n  e3: [k, d3]\n", encoding="utf-8")
    res = subprocess.run([sys.executable, "-m", "agv_graph_control.cli.main", "plot", "fleet", "--graph",
                          str(graph), "--agvs", "2", "--duration", "20", "--out", str(tmp_path / "p")],
                         capture_output=True, text=True, timeout=300)
    assert res.returncode == 0, res.stderr
    assert "UserWarning" not in res.stderr and "missing from font" not in res.stderr, res.stderr
    warned = [ln for ln in res.stderr.splitlines() if "no glyph" in ln]
    # None where the machine has a font with them (fonts-noto-cjk).
    assert len(warned) <= 1 and all("倉" in w and "庫" in w for w in warned), res.stderr
    assert (tmp_path / "p.png").exists()
