"""The vehicle's state file written in place (`kinematics.save_state`): the same promise, cheaper.

After the first write (a rename), each position overwrites the padded record with one ``pwrite``;
the file is always whole JSON with the last position, also when the writing process is killed at
random instants; a record that does not fit, a file removed or replaced, is written anew.
"""

from __future__ import annotations

import json
import os
import random
import signal
import subprocess
import sys
import time

from agv_graph_control.control import kinematics
from agv_graph_control.control.kinematics import load_state, release_state, save_state
from agv_graph_control.graph import load_graph


def test_writes_in_place_keep_one_whole_record(tmp_path):
    p = str(tmp_path / "x.json")
    save_state(p, "x", "e3", 0.25)
    ino, size = os.stat(p).st_ino, os.stat(p).st_size
    assert p in kinematics._IN_PLACE and size >= len(json.dumps({"agv_id": "x", "edge": "e3", "position": 0.25}))
    for k in range(50):
        save_state(p, "x", "e3", 0.25 + k / 70.0)
        assert (os.stat(p).st_ino, os.stat(p).st_size) == (ino, size)          # in place
        assert json.loads(open(p).read()) == {"agv_id": "x", "edge": "e3", "position": 0.25 + k / 70.0}
    assert load_state(p, load_graph("Y"), "x") == ("e3", 0.25 + 49 / 70.0)
    # A record that does not fit: written anew (a rename), larger, then in place again.
    save_state(p, "x", "e" * 200, 1.0)
    assert os.stat(p).st_ino != ino and os.stat(p).st_size > size
    assert json.loads(open(p).read())["edge"] == "e" * 200
    # Removed, or replaced by another file: the next write makes it again.
    os.remove(p)
    save_state(p, "x", "e3", 0.5)
    assert json.loads(open(p).read())["position"] == 0.5
    with open(p, "w") as f:
        f.write('{"agv_id": "x", "edge": "e1", "position": 0.1}')
    save_state(p, "x", "e3", 0.75)
    assert json.loads(open(p).read())["position"] == 0.75
    release_state(p)
    assert p not in kinematics._IN_PLACE
    release_state(p)   # nothing held: nothing to do
    save_state(p, "x", "e2", 0.125)
    assert load_state(p, load_graph("Y"), "x") == ("e2", 0.125)
    release_state(p)


_WRITER = """
import sys
from agv_graph_control.control.kinematics import save_state
path = sys.argv[1]
k = 0
print("ready", flush=True)
while True:
    k += 1
    save_state(path, "x", "e3" if k % 2 else "e10", (k % 1000) / 1000.0 * 0.9)
"""


def test_a_writer_killed_at_any_instant_leaves_a_whole_record(tmp_path):
    """SIGKILL at random instants of a process writing as fast as it can (with an edge name of two
    lengths, so that the padding matters): the file always loads."""
    p = str(tmp_path / "x.json")
    rng = random.Random(0)
    env = {**os.environ, "PYTHONPATH": os.pathsep.join(sys.path)}
    for _ in range(12):
        proc = subprocess.Popen([sys.executable, "-c", _WRITER, p], stdout=subprocess.PIPE, env=env)
        assert proc.stdout.readline().strip() == b"ready"
        time.sleep(rng.uniform(0.005, 0.05))
        proc.send_signal(signal.SIGKILL)
        proc.wait(timeout=30)
        data = json.loads(open(p).read())
        assert data["agv_id"] == "x" and data["edge"] in ("e3", "e10") and 0.0 <= data["position"] <= 0.9
    leftovers = [f for f in os.listdir(tmp_path) if f != "x.json"]
    assert all(".tmp" in f for f in leftovers)   # a rename cut short leaves only its temporary file
