"""Issue 17 (Build 2): the node clock everywhere in the nodes' logic, so that ``use_sim_time``
and a ``/clock`` run every timer, stamp, watchdog and duration on simulated time.

`test_ros_sim_time.py` checks the behaviour (states on the simulated time; a stopped clock stops
the system); this checks the source of the product nodes: no wall clock (``time.monotonic``,
``time.time``, ``time.sleep`` and their ``_ns`` forms) outside the places docs/ros.md "clock"
lists as wall time on purpose, each named here with why. ``time.perf_counter`` (CPU timings:
``step_ms``, latencies) is allowed anywhere.
"""

from __future__ import annotations

import ast
from pathlib import Path

REPO = Path(__file__).resolve().parents[1]
NODES = REPO / "agv_graph_control" / "nodes"

#: The product nodes and the node-side helpers they run on (not the runner, the monitors, the
#: probe or the test-only fault nodes, which time processes and runs on the wall clock).
PRODUCT = ("vehicle", "vehicles", "supervisor", "scheduler", "traffic", "dispatcher", "managed", "vda5050_bridge",
           "peer_hub", "clock", "composed")
WALL = {"monotonic", "time", "sleep", "monotonic_ns", "time_ns"}
#: (module, function) -> why it is on the wall clock (docs/ros.md "clock": about the machine, not the system).
ALLOWED = {
    ("vehicle", "VehicleNode._save"): "the state file's write period (disk writes per wall second)",
    ("composed", "_spin_tolerant"): "a process stop deadline",
    ("composed", "halt_nodes"): "a process stop deadline",
}


def _wall_clock_uses(path: Path) -> list[tuple[str, str, int]]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    found = []
    stack: list[str] = []

    class Visitor(ast.NodeVisitor):
        def _scoped(self, node):
            stack.append(node.name)
            self.generic_visit(node)
            stack.pop()

        visit_FunctionDef = visit_AsyncFunctionDef = visit_ClassDef = _scoped

        def visit_Attribute(self, node):
            if isinstance(node.value, ast.Name) and node.value.id == "time" and node.attr in WALL:
                found.append((".".join(stack), f"time.{node.attr}", node.lineno))
            self.generic_visit(node)

        def visit_ImportFrom(self, node):
            if node.module == "time":
                found.extend((".".join(stack), f"from time import {a.name}", node.lineno)
                             for a in node.names if a.name in WALL)

    Visitor().visit(tree)
    return found


def test_the_product_nodes_take_their_time_from_the_node_clock():
    bad = []
    for name in PRODUCT:
        for where, what, line in _wall_clock_uses(NODES / f"{name}.py"):
            if (name, where) not in ALLOWED:
                bad.append(f"nodes/{name}.py:{line} {where or '<module>'}: {what}")
    assert not bad, ("wall clock in node logic (use ManagedNode.seconds / common.node_seconds, the node clock, "
                     "or add the place with its reason to ALLOWED and docs/ros.md 'clock'): " + "; ".join(bad))


def test_the_scan_finds_a_wall_clock_and_every_allowed_place_still_exists(tmp_path):
    sample = tmp_path / "sample.py"
    sample.write_text("import time\nfrom time import sleep\n\nclass A:\n    def f(self):\n"
                      "        return time.monotonic() + time.perf_counter()\n", encoding="utf-8")
    assert [(w, what) for w, what, _ in _wall_clock_uses(sample)] == [("", "from time import sleep"),
                                                                      ("A.f", "time.monotonic")]
    for (name, where) in ALLOWED:
        assert where in {w for w, _, _ in _wall_clock_uses(NODES / f"{name}.py")}, (name, where)
