"""A test session cut short by SIGTERM (``timeout``, a cancelled CI job) still ends what it started.

Each test runs a small pytest session in a subprocess with this directory's ``conftest.py`` as a
plugin: its test starts a long-running process through the ``processes`` fixture (or makes network
namespaces through ``netns.network_hosts``), writes what it made to a file, and sleeps. The outer
test waits for the file, sends the session SIGTERM, and checks, with bounded waits, that the session
ended and that the process is gone (the namespaces deleted). Before conftest's SIGTERM handler,
Python died at once on the signal: the process (in its own process group, so the signal did not
reach it) and the namespaces stayed behind.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from agv_graph_control.process_client import wait_until

HERE = Path(__file__).resolve().parent

INNER_PROCESSES = '''
import json, os, sys, time
from pathlib import Path

def test_sleeps_with_a_child(processes):
    p = processes.start([sys.executable, "-c", "import time; time.sleep(600)"], "sleeper")
    Path(os.environ["AGV_SIGTERM_OUT"]).write_text(json.dumps({"pid": p.proc.pid}))
    time.sleep(600)
'''

INNER_NETNS = '''
import json, os, time
from pathlib import Path

import pytest
from netns import network_hosts

@pytest.fixture
def two_hosts():
    with network_hosts(2) as hosts:
        yield hosts

def test_sleeps_with_namespaces(two_hosts):
    Path(os.environ["AGV_SIGTERM_OUT"]).write_text(json.dumps({"namespaces": [h.name for h in two_hosts]}))
    time.sleep(600)
'''


def _alive(pid: int) -> bool:
    """True while ``pid`` runs (a zombie, exited but not yet reaped, counts as gone)."""
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as f:
            return f.read().rsplit(")", 1)[1].split()[0] != "Z"
    except (FileNotFoundError, ProcessLookupError, IndexError):
        return False


def _session(tmp_path: Path, source: str) -> tuple[subprocess.Popen, Path, Path]:
    """Start a pytest session running ``source`` (its own process group); (process, out file, log)."""
    test = tmp_path / "inner" / "test_inner.py"
    test.parent.mkdir()
    test.write_text(source)
    out, log = tmp_path / "out.json", tmp_path / "inner.log"
    env = dict(os.environ, AGV_SIGTERM_OUT=str(out),
               PYTHONPATH=os.pathsep.join([str(HERE), os.environ.get("PYTHONPATH", "")]).rstrip(os.pathsep))
    with open(log, "w") as f:
        proc = subprocess.Popen([sys.executable, "-m", "pytest", "-q", "-s", "-p", "conftest", "-p", "no:cacheprovider",
                                 "--rootdir", str(test.parent), "-c", os.devnull, str(test)],
                                cwd=test.parent, env=env, stdout=f, stderr=subprocess.STDOUT,
                                stdin=subprocess.DEVNULL, start_new_session=True)
    return proc, out, log


def _terminate(proc: subprocess.Popen, out: Path, log: Path) -> dict:
    """Wait for the inner test's file, SIGTERM the session, wait for its end; the file's content."""
    def tail() -> str:
        return log.read_text(errors="replace")[-3000:]

    def check():
        if proc.poll() is not None:
            raise AssertionError(f"the inner session ended early ({proc.returncode}):\n{tail()}")

    wait_until(lambda: out.exists() and out.read_text().strip(), 60.0, "the inner test to start", tail, check=check)
    made = json.loads(out.read_text())
    os.kill(proc.pid, signal.SIGTERM)
    try:
        proc.wait(60.0)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(10.0)
        raise AssertionError(f"the inner session did not end within 60 s of SIGTERM:\n{tail()}") from None
    made["log"] = tail()
    made["returncode"] = proc.returncode
    return made


def test_a_session_ended_by_sigterm_ends_the_processes_it_started(tmp_path):
    proc, out, log = _session(tmp_path, INNER_PROCESSES)
    pid = None
    try:
        made = _terminate(proc, out, log)
        pid = made["pid"]
        wait_until(lambda: not _alive(pid), 30.0, "the started process to be gone", lambda: made["log"])
        assert made["returncode"] == 128 + signal.SIGTERM, made["log"]
        assert "SIGTERM" in made["log"], made["log"]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
        if pid is not None and _alive(pid):
            os.kill(pid, signal.SIGKILL)   # ours: do not leave it, whatever the test found


def test_a_session_ended_by_sigterm_deletes_its_network_namespaces(tmp_path):
    from netns import ip, require

    require()   # skips, saying why, where namespaces cannot be made (not root, no ip)
    probe = ip("netns", "add", f"agvprobe{os.getpid() % 100000}", check=False)
    if probe.returncode != 0:
        pytest.skip(f"ip netns is unavailable here: {probe.stderr.strip()}")
    ip("netns", "del", f"agvprobe{os.getpid() % 100000}", check=False)
    proc, out, log = _session(tmp_path, INNER_NETNS)
    names = []
    try:
        made = _terminate(proc, out, log)
        names = made["namespaces"]
        assert len(names) == 2

        def left():
            listed = ip("netns", "list", check=False).stdout.split()
            return [n for n in names if n in listed]

        wait_until(lambda: not left(), 30.0, "the namespaces to be deleted", lambda: f"{left()}\n{made['log']}")
        assert made["returncode"] == 128 + signal.SIGTERM, made["log"]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait(10.0)
        for n in names:
            ip("netns", "del", n, check=False)
