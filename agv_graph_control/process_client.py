"""The one process client of the ROS system: start node processes, wait with deadlines, stop by PID.

Everything that runs the system as separate OS processes uses this module: the runner of
``agv run`` (`agv_graph_control.nodes.runner`), the public testing API
(`agv_graph_control.testing`), the package's own tests and the ROS benchmarks. It imports
neither rclpy nor the nodes (a node process is ``python -m agv_graph_control.nodes.<kind>``),
so that every layer may use it.

Guarantees: every process gets its own session (a terminal's Ctrl-C reaches only the
parent, which ends its children in order) and a log file; every wait has a deadline and
raises `TimeoutError` saying what was seen instead; `NodeProcess.stop` and
`ProcessGroup.stop_all` end processes by their PID only (SIGINT, then SIGKILL after a
deadline), never by name.
"""

from __future__ import annotations

import contextlib
import os
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Callable, Iterable, Mapping, Sequence

#: Seconds a process gets between SIGINT and SIGKILL.
STOP_TIMEOUT = 5.0
#: Poll period of `wait_until` (seconds).
POLL_PERIOD = 0.02


def ros_parameter(value) -> str:
    """``value`` written for ``--ros-args -p name:=VALUE`` so that rcl reads it as given.

    Strings are quoted (YAML would read ``Y``, ``y`` or ``1x`` as another type), booleans
    are lower case and lists are written element by element.
    """
    if isinstance(value, bool):
        return str(value).lower()
    if isinstance(value, str):
        return "'" + value.replace("'", "''") + "'"
    if isinstance(value, (list, tuple)):
        return "[" + ",".join(ros_parameter(v) for v in value) + "]"
    return repr(float(value)) if isinstance(value, float) else str(value)


def node_command(kind: str, name: str, *, params_file: str | os.PathLike | None = None,
                 params: Mapping | None = None, python: str | None = None) -> list[str]:
    """The command line of one node: ``python -m agv_graph_control.nodes.<kind> --ros-args ...``.

    Parameters
    ----------
    kind : str
        The executable (``vehicle``, ``supervisor``, ``scheduler``, ``monitor``).
    name : str
        The node name (``-r __node:=NAME``), which selects its section of a params file.
    params_file : path, optional
        A ROS params file (``--params-file``).
    params : mapping, optional
        Single parameters (``-p name:=value``), after the params file (they win).
    python : str, optional
        The interpreter (default: this one).
    """
    args = [python or sys.executable, "-m", f"agv_graph_control.nodes.{kind}", "--ros-args",
            "-r", f"__node:={name}"]
    if params_file is not None:
        args += ["--params-file", str(params_file)]
    for key, value in (params or {}).items():
        args += ["-p", f"{key}:={ros_parameter(value)}"]
    return args


def wait_until(predicate: Callable[[], object], timeout: float, what: str,
               seen: Callable[[], str] | None = None, *, check: Callable[[], None] | None = None):
    """Poll ``predicate()`` until it returns a truthy value and return that value.

    Parameters
    ----------
    predicate : callable
        Called every `POLL_PERIOD` seconds.
    timeout : float
        Deadline in seconds from now.
    what : str
        What is waited for, for the error message.
    seen : callable, optional
        Returns a description of what was seen instead, for the error message.
    check : callable, optional
        Called on every poll; may raise to end the wait early (e.g. a process died).

    Raises
    ------
    TimeoutError
        ``timed out after T s waiting for WHAT; seen: ...``.
    """
    deadline = time.monotonic() + float(timeout)
    while True:
        if check is not None:
            check()
        value = predicate()
        if value:
            return value
        if time.monotonic() >= deadline:
            text = f"timed out after {float(timeout):g} s waiting for {what}"
            if seen is not None:
                text += f"; seen: {seen()}"
            raise TimeoutError(text)
        time.sleep(POLL_PERIOD)


#: The environment names through which a starter tells the nodes it starts to end with it
#: (`agv_graph_control.nodes.common.watch_runner`): its process id, and the read end of a pipe
#: whose only writer is the starter (EOF when it is gone, however it ended).
RUNNER_PID_ENV = "AGV_RUNNER_PID"
RUNNER_PIPE_ENV = "AGV_RUNNER_PIPE"


class NodeProcess:
    """One OS process (usually a ROS node) with its log file, ended by its PID.

    Parameters
    ----------
    name : str
        A name for messages and the log file.
    args : sequence of str
        The command line.
    log_path : path
        Where stdout and stderr go (created, truncated).
    env : mapping, optional
        The environment (default: this process's).
    **popen
        More `subprocess.Popen` arguments.

    Attributes
    ----------
    proc : subprocess.Popen
    log_path : pathlib.Path
    """

    def __init__(self, name: str, args: Sequence[str], log_path: str | os.PathLike,
                 env: Mapping | None = None, **popen):
        self.name = name
        self.args = list(args)
        self.log_path = Path(log_path)
        self._log = open(self.log_path, "w", encoding="utf-8")
        try:
            self.proc = subprocess.Popen(self.args, stdout=self._log, stderr=subprocess.STDOUT,
                                         stdin=subprocess.DEVNULL, start_new_session=True,
                                         env=None if env is None else dict(env), **popen)
        except BaseException:
            self._log.close()
            raise

    @classmethod
    def node(cls, kind: str, name: str, log_dir: str | os.PathLike, *, params_file=None,
             params: Mapping | None = None, env: Mapping | None = None, **popen) -> "NodeProcess":
        """Start node ``name`` of executable ``kind``; its log is ``log_dir/<name>.log``."""
        return cls(name, node_command(kind, name, params_file=params_file, params=params),
                   Path(log_dir) / f"{name}.log", env=env, **popen)

    # ------------------------------------------------------------------ state
    @property
    def pid(self) -> int:
        return self.proc.pid

    @property
    def returncode(self) -> int | None:
        return self.proc.returncode

    def poll(self) -> int | None:
        """The exit code, or None while it runs."""
        return self.proc.poll()

    def alive(self) -> bool:
        return self.proc.poll() is None

    def wait(self, timeout: float | None = None) -> int:
        """Wait for the exit (`subprocess.TimeoutExpired` after ``timeout``); return the code."""
        return self.proc.wait(timeout=timeout)

    def log(self) -> str:
        """Everything the process has written so far."""
        with contextlib.suppress(ValueError):
            self._log.flush()
        try:
            return self.log_path.read_text(encoding="utf-8", errors="replace")
        except OSError:
            return ""

    def log_tail(self, n: int = 5) -> str:
        """The last ``n`` lines of the log."""
        return "\n".join(self.log().splitlines()[-n:])

    def describe(self) -> str:
        """``name (pid N): running`` or ``... exited with code C; its log (PATH) ends: ...``."""
        code = self.poll()
        if code is None:
            return f"{self.name} (pid {self.pid}): running"
        return (f"{self.name} (pid {self.pid}) exited with code {code}; its log ({self.log_path}) "
                f"ends:\n{self.log_tail()}")

    # ------------------------------------------------------------------ waits
    def wait_for_log(self, text: str, timeout: float) -> None:
        """Wait until ``text`` is in the log; TimeoutError (or RuntimeError if it exits) otherwise."""
        def check():
            if self.poll() is not None and text not in self.log():
                raise RuntimeError(f"waiting for {text!r} in the log of {self.describe()}")

        wait_until(lambda: text in self.log(), timeout, f"{text!r} in the log of {self.name}",
                   lambda: f"its log ends:\n{self.log_tail()}", check=check)

    # ------------------------------------------------------------------ ending
    def send_signal(self, sig: int) -> None:
        """Send ``sig`` to this process (by PID) if it still runs."""
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.send_signal(sig)

    def stop(self, sig: int = signal.SIGINT, timeout: float = STOP_TIMEOUT) -> int:
        """Send ``sig``, wait up to ``timeout`` s, then SIGKILL; return the exit code."""
        self.send_signal(sig)
        return self._reap(time.monotonic() + timeout)

    def _reap(self, deadline: float) -> int:
        with contextlib.suppress(subprocess.TimeoutExpired):
            self.proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        if self.proc.poll() is None:
            with contextlib.suppress(ProcessLookupError):
                self.proc.kill()
            self.proc.wait(timeout=STOP_TIMEOUT)
        self.close()
        return self.proc.returncode

    def close(self) -> None:
        """Close the log file (the process is not touched)."""
        self._log.close()


def stop_all(processes: Iterable[NodeProcess], timeout: float = STOP_TIMEOUT) -> None:
    """SIGINT every process, wait up to ``timeout`` s in all, then SIGKILL what is left (by PID)."""
    processes = list(processes)
    for p in processes:
        p.send_signal(signal.SIGINT)
    deadline = time.monotonic() + timeout
    for p in processes:
        p._reap(deadline)


class ProcessGroup:
    """The processes one caller started; `stop_all` (or leaving a ``with`` block) ends them all.

    Every process gets the watch environment (`RUNNER_PID_ENV`, `RUNNER_PIPE_ENV`): the
    package's nodes end with their protective stop when this process is gone, even SIGKILLed.
    Linux sends the parent-death signal when the *thread* that started a node exits, so start
    the nodes from a thread that lives as long as they should (the main thread, usually).

    Parameters
    ----------
    log_dir : path
        Where the logs go (``<name>.log``; a repeated name gets ``<name>.<k>.log``).
    env : mapping, optional
        The environment of every process (default: this process's at each start).
    """

    def __init__(self, log_dir: str | os.PathLike, env: Mapping | None = None):
        self.log_dir = Path(log_dir)
        self.log_dir.mkdir(parents=True, exist_ok=True)
        self.env = None if env is None else dict(env)
        self.processes: list[NodeProcess] = []
        self._watch: tuple[int, int] | None = None  # (read end, write end) of the watch pipe

    def _watched(self, popen: dict) -> dict:
        """``popen`` with the watch environment: a node started so ends with this process even if
        it is SIGKILLed (parent-death signal and the pipe's EOF; `nodes.common.watch_runner`),
        instead of running on as an orphan on a ROS domain that the next user then shares."""
        if self._watch is None:
            self._watch = os.pipe()
        read = self._watch[0]
        env = dict(os.environ if popen.get("env") is None else popen["env"])
        env[RUNNER_PID_ENV], env[RUNNER_PIPE_ENV] = str(os.getpid()), str(read)
        return dict(popen, env=env, pass_fds=tuple(popen.get("pass_fds", ())) + (read,))

    def _log_path(self, name: str) -> Path:
        k = sum(1 for p in self.processes if p.name == name)
        return self.log_dir / (f"{name}.log" if k == 0 else f"{name}.{k}.log")

    def start(self, args: Sequence[str], name: str, **popen) -> NodeProcess:
        """Start any command as process ``name``."""
        popen.setdefault("env", self.env)
        p = NodeProcess(name, args, self._log_path(name), **self._watched(popen))
        self.processes.append(p)
        return p

    def node(self, kind: str, name: str, params: Mapping | None = None, *,
             params_file=None, **popen) -> NodeProcess:
        """Start node ``name`` of executable ``kind`` with a params file and/or ``-p`` parameters."""
        return self.start(node_command(kind, name, params_file=params_file, params=params), name, **popen)

    def by_name(self, name: str) -> NodeProcess:
        """The latest process started as ``name``; KeyError naming the known ones otherwise."""
        for p in reversed(self.processes):
            if p.name == name:
                return p
        raise KeyError(f"no process {name!r}; started: {', '.join(p.name for p in self.processes) or 'none'}")

    def dead(self) -> list[NodeProcess]:
        """The processes that have exited."""
        return [p for p in self.processes if p.poll() is not None]

    def stop_all(self, timeout: float = STOP_TIMEOUT) -> None:
        """End every process of the group by PID (SIGINT, then SIGKILL after ``timeout``)."""
        stop_all(self.processes, timeout)
        if self._watch is not None and not any(p.alive() for p in self.processes):
            for fd in self._watch:
                os.close(fd)
            self._watch = None

    def __enter__(self) -> "ProcessGroup":
        return self

    def __exit__(self, *exc) -> None:
        self.stop_all()
