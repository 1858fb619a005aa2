"""A Mosquitto broker on a loopback port, with its own config file, ended by its PID.

Used by the tests, ``agv vda5050 broker`` and the runner (a config with VDA 5050 AGVs).
Debian's broker: ``apt-get install -y mosquitto`` (``.ci/run`` does it when it is missing).
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import time
from pathlib import Path

from agv_graph_control.process_client import NodeProcess, wait_until

INSTALL_HINT = "apt-get update && apt-get install -y mosquitto"


def find_mosquitto() -> str | None:
    """Path of the mosquitto binary (PATH, then /usr/sbin), or None."""
    return shutil.which("mosquitto") or next((p for p in ("/usr/sbin/mosquitto", "/usr/local/sbin/mosquitto")
                                              if os.access(p, os.X_OK)), None)


def free_port() -> int:
    """A TCP port free on 127.0.0.1 now."""
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def port_open(host: str, port: int) -> bool:
    try:
        with socket.create_connection((host, port), timeout=0.2):
            return True
    except OSError:
        return False


class Broker:
    """``mosquitto -c <folder>/mosquitto.conf`` listening on ``127.0.0.1:port`` only.

    Parameters
    ----------
    folder : path
        Holds the config file and the broker's log.
    port : int, optional
        Default: a free port. Kept across `stop` / `start` (a restart on the same port).
    """

    def __init__(self, folder, port: int | None = None):
        self.binary = find_mosquitto()
        if self.binary is None:
            raise FileNotFoundError(f"the MQTT broker mosquitto is not installed: {INSTALL_HINT}")
        self.folder = Path(folder)
        self.folder.mkdir(parents=True, exist_ok=True)
        self.port = int(port) if port else free_port()
        self.config = self.folder / "mosquitto.conf"
        # `user`: the user it runs as already. Started as root, mosquitto would drop to user
        # mosquitto, and that change of credentials clears the parent-death signal (`start`).
        import getpass

        try:
            user = f"user {getpass.getuser()}\n"
        except (KeyError, OSError):   # no name for this uid: mosquitto's own default then
            user = ""
        self.config.write_text(f"listener {self.port} 127.0.0.1\nallow_anonymous true\npersistence false\n"
                               f"{user}"
                               "log_dest stdout\nlog_type error\nlog_type warning\nlog_type notice\n",
                               encoding="utf-8")
        self.proc: NodeProcess | None = None
        self.starts = 0

    def start(self, timeout: float = 30.0) -> "Broker":
        self.starts += 1
        # mosquitto is no node of ours (no `watch_runner`): a parent-death signal (util-linux's
        # setpriv, no preexec_fn in a process with threads) ends it with the process that started
        # it, even a SIGKILLed one, instead of leaving it to PID 1.
        setpriv = shutil.which("setpriv")
        wrap = [setpriv, "--pdeathsig", "TERM"] if setpriv else []
        self.proc = NodeProcess(f"mosquitto-{self.starts}", [*wrap, self.binary, "-c", str(self.config)],
                                self.folder / f"mosquitto-{self.starts}.log")

        def check():
            if self.proc.poll() is not None:
                raise RuntimeError(f"mosquitto ended at start: {self.proc.describe()}")

        wait_until(lambda: port_open("127.0.0.1", self.port), timeout, f"mosquitto on port {self.port}",
                   check=check)
        return self

    def stop(self, timeout: float = 10.0, sig: int = signal.SIGTERM) -> None:
        """End the broker (``sig``: SIGTERM, a clean shutdown; SIGKILL, a crash: no will is published,
        every client sees its connection drop) and wait until its port is closed."""
        if self.proc is not None:
            self.proc.stop(sig, timeout)
            self.proc = None
        deadline = time.monotonic() + timeout
        while port_open("127.0.0.1", self.port) and time.monotonic() < deadline:
            time.sleep(0.05)

    def __enter__(self) -> "Broker":
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
