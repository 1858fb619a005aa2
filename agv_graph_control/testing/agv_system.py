"""``AgvSystem``: one run config started as separate node processes, for integration tests.

The system is what ``agv run CONFIG`` starts (every node of the config its own process,
``python -m agv_graph_control.nodes.<kind> --params-file ...``), on a fresh ROS domain with
loopback-only discovery, with a `SystemProbe` in this process instead of the runner's
monitor. `AgvSystem.stop` (also on leaving a ``with`` block, on an exception, on
KeyboardInterrupt and at interpreter exit) ends every process it started by its PID.
"""

from __future__ import annotations

import atexit
import contextlib
import json
import os
import shutil
import signal
import sys
import tempfile
import weakref
from pathlib import Path
from typing import Mapping

from agv_graph_control.nodes.run_config import ConfigError, check_run, find_config, read_config
from agv_graph_control.process_client import NodeProcess, ProcessGroup, STOP_TIMEOUT

#: Seconds `AgvSystem.start` waits for every vehicle's state, the supervisor's cspace and a
#: judged separation (`SystemProbe.wait_ready`).
READY_TIMEOUT = 60.0
_RUNNING: "weakref.WeakSet[AgvSystem]" = weakref.WeakSet()


@atexit.register
def _stop_every_system() -> None:
    for system in list(_RUNNING):
        system.stop()


def merge_overrides(nodes, common: dict, overrides: Mapping | None) -> dict:
    """The params-file document of a run config with ``overrides`` applied.

    Parameters
    ----------
    nodes : list of (name, kind, params)
        From `agv_graph_control.nodes.run_config.read_config`.
    common : dict
        The config's ``/**`` parameters.
    overrides : mapping node name -> {parameter: value}, optional
        ``"/**"`` overrides the parameters of every node.

    Raises
    ------
    ValueError
        For a node name the config does not have (naming those it has), or parameters
        that are not a mapping. Parameter names and values are not checked here: `AgvSystem`
        checks the merged document as ``agv run`` does
        (`agv_graph_control.nodes.run_config.check_run`).
    """
    doc = {"/**": {"ros__parameters": dict(common)}} if common else {}
    for name, _, params in nodes:
        doc[name] = {"ros__parameters": dict(params)}
    for name, params in (overrides or {}).items():
        name = str(name)
        if name != "/**" and name not in doc:
            raise ValueError(f"overrides: the config has no node {name!r}; its nodes: "
                             f"{', '.join(n for n, _, _ in nodes)} (or '/**' for every node)")
        if not isinstance(params, Mapping):
            raise ValueError(f"overrides[{name!r}]: give a mapping of parameter names to values, "
                             f"e.g. {{'min_separation': 0.2}}; got {params!r}")
        doc.setdefault(name, {"ros__parameters": {}})["ros__parameters"].update(params)
    return doc


class AgvSystem:
    """A run config running as separate node processes on its own ROS domain.

    Parameters
    ----------
    config : str or path
        A bundled config name (``circulating``, ``pattern_demo``, ...; see ``agv run --help``)
        or the path of a ROS params file in the runner's format.
    overrides : mapping, optional
        Parameters per node name, e.g. ``{"supervisor": {"min_separation": 0.2}}``
        (``"/**"`` for every node). The config with them is checked as ``agv run`` checks a
        config (`agv_graph_control.nodes.run_config.check_run`): a parameter no node declares
        (``min_seperation``: "did you mean 'min_separation'?") or a value the runner would
        refuse raises `ConfigError` before any process starts.
    log_dir : path, optional
        Where the node logs and the merged params file go. Default: a new temporary folder,
        removed by `stop` unless the system failed (then kept, and its path printed).
    ready_timeout : float
        Seconds `start` waits for every vehicle's state, ``/agv/cspace`` and (two AGVs or
        more) a judged separation (`SystemProbe.wait_ready`).
    domain_id : int, optional
        The ROS domain to run on (0-101 or 215-232, the ones free of port clashes on Linux);
        default: a free one taken from ``domain_coordinator`` (a given one is yours to keep
        free of other systems).

    Attributes
    ----------
    probe : agv_graph_control.testing.SystemProbe
        Watches and drives the system (after `start`).
    config : pathlib.Path
        The config as found.
    params_file : pathlib.Path
        The merged params file every node reads.
    domain_id : int
        The ROS domain (after `start`).
    settings : dict
        ``agv_ids``, ``graph``, ``min_separation`` of the supervisor.

    Examples
    --------
    >>> with AgvSystem("circulating") as system:             # doctest: +SKIP
    ...     symbols = system.probe.wait_for_events(6, timeout=60)
    ...     assert system.probe.wait_for_separation(timeout=30) >= 0.1
    """

    def __init__(self, config: str | os.PathLike = "circulating", overrides: Mapping | None = None, *,
                 log_dir: str | os.PathLike | None = None, ready_timeout: float = READY_TIMEOUT,
                 domain_id: int | None = None):
        if domain_id is not None and (isinstance(domain_id, bool) or not isinstance(domain_id, int)
                                      or not 0 <= domain_id <= 232):
            # 102-214 are allowed, as agv run allows them, although on Linux their ports can meet the
            # ephemeral ones (ROS 2 docs, "The ROS_DOMAIN_ID"): 0-101 and 215-232 are the safe ranges.
            raise ValueError(f"domain_id {domain_id!r}: give a ROS domain in 0-232 (0-101 and 215-232 "
                             "never meet the ephemeral ports), or None for a free one")
        self._domain_wanted = domain_id
        self.config = find_config(str(config))
        from agv_graph_control.nodes.fleet_config import is_fleet_config

        if is_fleet_config(self.config):
            raise ConfigError(f"{self.config} is a fleet config (a top-level 'fleet:' section), and AgvSystem "
                              "starts run configs (one section per node, as config/circulating.yaml); for a "
                              "fleet in a test: agv_graph_control.nodes.fleet_runner.run_fleet(read_fleet_config"
                              "(PATH), DURATION, show=False) returns agv run's summary (docs/testing.md)")
        self._nodes, common = read_config(self.config)
        self.document = merge_overrides(self._nodes, common, overrides)
        self._own_log_dir = log_dir is None
        self.log_dir = Path(tempfile.mkdtemp(prefix="agv-system-") if log_dir is None else log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.params_file = self.log_dir / "params.yaml"
        self.params_file.write_text(json.dumps(self.document, indent=1) + "\n", encoding="utf-8")
        try:
            # The merged file passes every check of `agv run` (`check_run`: the values the runner
            # reads, parameter names no node declares - "did you mean ...?" - in a node's section
            # and in '/**', the vehicles against the supervisor), before any process starts.
            checked = check_run(self.params_file)
        except ConfigError as exc:
            if self._own_log_dir:
                shutil.rmtree(self.log_dir, ignore_errors=True)
            label = f"{self.config} with overrides {dict(overrides)}" if overrides else str(self.config)
            raise ConfigError(str(exc).replace(str(self.params_file), label)) from None
        self.nodes, merged_common, self.settings = checked.nodes, checked.common, checked.settings
        # What the nodes read is what agv run writes: the checked config, with the vehicles'
        # peers filled in (`run_config.with_peers`) and strings YAML would read as booleans quoted.
        self.params_file.write_text(checked.node_params(), encoding="utf-8")
        sup = next(p for _, k, p in self.nodes if k == "supervisor")
        self.mode = str(sup.get("mode", merged_common.get("mode", "circulating")))
        self.ready_timeout = float(ready_timeout)
        self.probe = None
        self.processes: ProcessGroup | None = None
        self.domain_id: int | None = None
        self.broker = None   # the loopback MQTT broker of a config with VDA 5050 AGVs
        self._commands: dict[str, list] = {}   # the VDA 5050 processes' command lines, by name
        self._expected_exit: set[str] = set()
        self._stack = contextlib.ExitStack()
        self._failed = False
        self._stopped = False

    # ------------------------------------------------------------------ start
    def start(self) -> "AgvSystem":
        """Take a free domain, start every node and the probe, wait until the system is up.

        Raises
        ------
        RuntimeError
            A node exited during start-up (its log tail is in the message).
        TimeoutError
            The system did not come up within ``ready_timeout``.
        """
        if self.processes is not None:
            raise RuntimeError("this AgvSystem was started already; make a new one")
        _RUNNING.add(self)
        try:
            self._start()
        except BaseException:
            self._failed = True
            self.stop()
            raise
        return self

    def _start(self) -> None:
        from domain_coordinator import domain_id

        from agv_graph_control.nodes.system_probe import SystemProbe

        self.domain_id = (int(self._domain_wanted) if self._domain_wanted is not None
                          else int(self._stack.enter_context(domain_id())))
        env = dict(os.environ, ROS_DOMAIN_ID=str(self.domain_id), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                   ROS_LOG_DIR=str(self.log_dir / "ros"))
        self.processes = ProcessGroup(self.log_dir, env=env)
        with _environment(ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"):
            self.probe = SystemProbe(self.settings["agv_ids"], self.settings["graph"], self.mode,
                                     domain_id=self.domain_id)
        self.probe.check = self.check
        vda = [n for n in self.nodes if n[1] == "vda5050agv"]
        if vda:
            # As agv run starts them (`runner.start_vda5050`): a loopback broker, the simulated
            # VDA 5050 AGVs and the bridge that stands in for their vehicle nodes.
            from agv_graph_control.nodes.runner import vda5050_commands
            from agv_graph_control.vda5050.broker import Broker

            self.broker = Broker(self.log_dir / "mosquitto").start()
            for name, _kind, args in vda5050_commands(vda, str(self.settings["graph"]), self.broker.port):
                self._commands[name] = args
                self.processes.start(args, name)
        for name, kind, _ in self.nodes:
            if kind != "vda5050agv":
                self.processes.node(kind, name, params_file=self.params_file)
        self.probe.wait_ready(self.ready_timeout)

    # ------------------------------------------------------------------ nodes
    @property
    def pids(self) -> dict[str, int]:
        """PID of each node process started (the latest one per name)."""
        return {p.name: p.pid for p in (self.processes.processes if self.processes else [])}

    @property
    def logs(self) -> dict[str, Path]:
        """Log file of each node (the latest one per name)."""
        return {p.name: p.log_path for p in (self.processes.processes if self.processes else [])}

    def node(self, name: str) -> NodeProcess:
        """The process of node ``name``."""
        if self.processes is None:
            raise RuntimeError("the system is not started")
        return self.processes.by_name(name)

    def log(self, name: str) -> str:
        """What node ``name`` has logged so far."""
        return self.node(name).log()

    def check(self) -> None:
        """Raise RuntimeError if a node exited that was not ended on purpose (`stop_node`)."""
        if self.processes is None:
            return
        dead = [p for p in self.processes.dead() if p.name not in self._expected_exit
                and p is self.processes.by_name(p.name)]
        if dead:
            self._failed = True
            raise RuntimeError("node " + "; node ".join(p.describe() for p in dead))

    def stop_node(self, name: str, sig: int = signal.SIGINT, timeout: float = STOP_TIMEOUT) -> int:
        """End node ``name`` on purpose (``sig``, then SIGKILL after ``timeout``); its exit code."""
        self._expected_exit.add(name)
        return self.node(name).stop(sig, timeout)

    def restart_node(self, name: str) -> NodeProcess:
        """Start node ``name`` again with the same parameters (after `stop_node`)."""
        kind = next((k for n, k, _ in self.nodes if n == name), "vda5050_bridge" if name in self._commands else None)
        if kind is None:
            raise KeyError(f"the config has no node {name!r}; its nodes: {', '.join(n for n, _, _ in self.nodes)}")
        if self.node(name).alive():
            raise RuntimeError(f"node {name} is running; stop_node({name!r}) first")
        self._expected_exit.discard(name)
        if name in self._commands:   # a simulated VDA 5050 AGV or the bridge: no params file of its own
            return self.processes.start(self._commands[name], name)
        return self.processes.node(kind, name, params_file=self.params_file)

    def describe(self) -> str:
        """Every node's process state, one per line."""
        return "\n".join(p.describe() for p in (self.processes.processes if self.processes else []))

    # ------------------------------------------------------------------ stop
    def stop(self, timeout: float = STOP_TIMEOUT) -> None:
        """Close the probe, end every process by PID, release the domain (idempotent)."""
        if self._stopped:
            return
        self._stopped = True
        try:
            if self.probe is not None:
                self.probe.close()
        finally:
            if self.processes is not None:
                failed = [p for p in self.processes.dead() if p.name not in self._expected_exit
                          and p.returncode not in (0, -signal.SIGINT)]
                self._failed = self._failed or bool(failed)
                self.processes.stop_all(timeout)
            if self.broker is not None:
                self.broker.stop()
            self._stack.close()
            _RUNNING.discard(self)
            if self._own_log_dir:
                if self._failed:
                    print(f"agv_graph_control.testing: the system of {self.config} failed; its logs "
                          f"are kept in {self.log_dir}", file=sys.stderr)
                else:
                    shutil.rmtree(self.log_dir, ignore_errors=True)

    def __enter__(self) -> "AgvSystem":
        return self.start() if self.processes is None else self

    def __exit__(self, exc_type, exc, tb) -> None:
        if exc_type is not None:
            self._failed = True
        self.stop()


@contextlib.contextmanager
def _environment(**values):
    saved = {k: os.environ.get(k) for k in values}
    os.environ.update(values)
    try:
        yield
    finally:
        for k, v in saved.items():
            if v is None:
                os.environ.pop(k, None)
            else:
                os.environ[k] = v
