"""`agv cspace` and `agv simulate circulating`."""

import json
import math

import pytest

from agv_graph_control.cli.main import main


def run(capsys, *argv):
    code = main(list(argv))
    out = capsys.readouterr()
    return code, out.out, out.err


@pytest.mark.parametrize("x, y, cell, r, theta", [
    ("e1:0.5", "e2:0.25", "D12", 0.5, 0.309098),
    ("e3:0.3", "e2:0.9", "D32", 0.9, 1.261698),
    ("v0", "e1:0.7", "D21", 0.7, math.pi),
    ("e2:0.6", "v0", "D23", 0.6, 4 * math.pi / 3),
    ("e1:1.0", "e3:0.4", "D13", 1.0, 6.029514),
])
def test_cspace_json(capsys, x, y, cell, r, theta):
    code, out, _ = run(capsys, "cspace", "--x", x, "--y", y, "--json")
    assert code == 0
    rep = json.loads(out)
    assert rep["cell"] == cell
    assert rep["r"] == pytest.approx(r, abs=1e-6) and rep["theta"] == pytest.approx(theta, abs=1e-6)
    assert 0 <= rep["theta"] < 2 * math.pi
    assert rep["phi"] == pytest.approx(1 - r)


def test_cspace_fin_and_symbol(capsys):
    code, out, _ = run(capsys, "cspace", "--x", "e2:0.3", "--y", "e2:0.6", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["cell"] == "fin2" and rep["separation"] == pytest.approx(0.3)
    assert rep["phi"] == pytest.approx(0.7) and rep["symbol"] is None and rep["r"] is None
    code, out, _ = run(capsys, "cspace", "--x", "e1:1", "--y", "e2:0.9995", "--json")
    assert json.loads(out)["symbol"] == "(x1y2)"
    code, out, _ = run(capsys, "cspace", "--x", "e3:1", "--y", "v0", "--json")
    assert json.loads(out)["symbol"] == "(x3)"


@pytest.mark.parametrize("x, y, words", [
    ("e4:0.2", "e1:0.3", "unknown edge"),
    ("e1:1.5", "e2:0.3", "outside [0, 1]"),
    ("e1:abc", "e2:0.3", "not a number"),
    ("e1", "e2:0.3", "EDGE:DIST"),
    ("v0", "v0", "collision"),
    ("e2:0.4", "e2:0.4", "collision"),
])
def test_cspace_refuses_bad_input(capsys, x, y, words):
    code, out, err = run(capsys, "cspace", "--x", x, "--y", y)
    assert code == 2 and words in err


def test_cspace_human_output(capsys):
    code, out, _ = run(capsys, "cspace", "--x", "e1:0.5", "--y", "e2:0.25")
    assert code == 0 and "D12" in out and "0.309098" in out


@pytest.mark.slow
def test_simulate_circulating_json(capsys):
    code, out, _ = run(capsys, "simulate", "circulating", "--starts", "30", "--seed", "2",
                       "--duration", "60", "--json")
    assert code == 0
    rep = json.loads(out)
    for key in ("runs", "collisions", "min_separation", "lyapunov_increases", "cycle", "period"):
        assert key in rep
    assert rep["runs"] == 30 and rep["collisions"] == 0 and rep["lyapunov_increases"] == 0
    assert rep["cycle"] == ["(x1)", "(x1y2)", "(y2)", "(x3y2)", "(x3)", "(x3y1)",
                            "(y1)", "(x2y1)", "(x2)", "(x2y3)", "(y3)", "(x1y3)"]
    assert rep["period"] == pytest.approx(12.0, abs=1e-3)


@pytest.mark.slow
def test_simulate_circulating_human_and_errors(capsys):
    code, out, _ = run(capsys, "simulate", "circulating", "--starts", "5", "--duration", "30")
    assert code == 0 and "collisions          0" in out and "(x1)(x1y2)" in out
    code, out, err = run(capsys, "simulate", "circulating", "--starts", "0")
    assert code == 2 and "--starts" in err
    code, out, err = run(capsys, "simulate", "circulating", "--duration", "-1", "--json")
    assert code == 2 and "duration" in json.loads(out)["error"]


@pytest.mark.slow
def test_simulate_pattern_time_tuned(capsys):
    code, out, _ = run(capsys, "simulate", "pattern", "--word", "(x1)(y1)", "--tuning", "time_optimal",
                       "--starts", "4", "--duration", "25", "--json")
    rep = json.loads(out)
    assert code == 0 and rep["matches_word"] and rep["collisions"] == 0 and rep["tuning"] == "time_optimal"
    assert rep["runs_without_cycle"] == 0  # all four starts on the lap (measured: by 18 time units)
    assert rep["period"] == pytest.approx(5.2, abs=1e-6)  # T* = 5.2 at full speed (no margin since issue 13)
    code, out, err = run(capsys, "simulate", "pattern", "--word", "(x1)(y1)", "--tuning", "time_optimal",
                         "--separation", "0.11", "--starts", "1")
    assert code == 2 and "multiple of 0.0125" in err


def test_cspace_snaps_a_point_next_to_v0_once_for_the_whole_report():
    # e1:1e-17 is v0 to the configuration space; the report called it cell D21 (x on e2) but
    # not on a branch line, from the raw distance.
    from agv_graph_control.cli.cspace import describe

    assert describe("e1:1e-17", "e1:0.4") == describe("v0", "e1:0.4")
    assert describe("v0", "e1:0.4")["on_branch_line"] is True


def test_with_json_stdout_holds_the_json_alone_whatever_writes_to_its_descriptor():
    # Fast DDS writes its transport errors to file descriptor 1, below Python; a child process
    # inherits it. With --json both go to stderr, so that stdout parses as the one JSON object.
    import subprocess
    import sys

    script = (
        "import os, subprocess, sys\n"
        "import agv_graph_control.cli.cspace as cspace\n"
        "from agv_graph_control.cli.main import main\n"
        "real = cspace.run\n"
        "def noisy(args):\n"
        "    os.write(1, b'RTPS_TRANSPORT_SHM Error Failed init_port\\n')\n"
        "    subprocess.run([sys.executable, '-c', 'print(\"child noise\")'], check=True)\n"
        "    return real(args)\n"
        "cspace.run = noisy\n"
        "sys.argv = ['agv'] + sys.argv[1:]\n"
        "sys.exit(main())\n")
    for argv, parses in ((["--json"], True), ([], False)):
        done = subprocess.run([sys.executable, "-c", script, "cspace", "--x", "e1:0.5", "--y", "e2:0.25",
                               *argv], capture_output=True, text=True, timeout=60)
        assert done.returncode == 0, done.stderr
        if parses:
            assert json.loads(done.stdout)["cell"] == "D12"
            assert "Failed init_port" in done.stderr and "child noise" in done.stderr
        else:  # without --json nothing is moved
            assert "Failed init_port" in done.stdout and "child noise" in done.stdout
