"""A ROS master (and optionally sim-fetch) on loopback, for tests, benchmarks and trying things out.

:class:`LocalRos` starts Debian's ``rosmaster --core`` on 127.0.0.1 at a free port with a private
``ROS_HOME``, gives the environment a node needs (``ROS_MASTER_URI``, ``ROS_IP=127.0.0.1``,
``ROS_HOME``), can start ``ardemo robot sim-fetch`` against it, and stops everything it started by
PID (SIGINT, then SIGKILL after a grace period). Nothing listens beyond loopback.
"""

from __future__ import annotations

import os
import shutil
import signal
import socket
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from .errors import RosError, RosMissingError


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def stop_process(proc: subprocess.Popen, grace: float = 5.0) -> int | None:
    """SIGINT ``proc`` (by its PID), wait ``grace`` s, then SIGKILL; returns its exit code."""
    if proc.poll() is None:
        try:
            os.kill(proc.pid, signal.SIGINT)
            return proc.wait(grace)
        except subprocess.TimeoutExpired:
            os.kill(proc.pid, signal.SIGKILL)
            return proc.wait(grace)
    return proc.returncode


class LocalRos:
    """``with LocalRos() as ros: ros.env ...`` — a rosmaster on loopback (see the module docstring)."""

    def __init__(self, workdir: str | Path | None = None) -> None:
        self.port = free_port()
        self.uri = f"http://127.0.0.1:{self.port}"
        self._tmp = None if workdir is not None else tempfile.mkdtemp(prefix="ardemo-ros-")
        self.dir = Path(workdir or self._tmp)
        self.home = self.dir / "ros_home"
        self.home.mkdir(parents=True, exist_ok=True)
        self.env = {**os.environ, "ROS_MASTER_URI": self.uri, "ROS_IP": "127.0.0.1", "ROS_HOME": str(self.home)}
        self.env.pop("ROS_HOSTNAME", None)
        self.master: subprocess.Popen | None = None
        self.processes: list[subprocess.Popen] = []

    def start(self, timeout: float = 20.0) -> "LocalRos":
        exe = shutil.which("rosmaster")
        if exe is None:
            raise RosMissingError("rosmaster is not installed: run `bash scripts/install_ros.sh`.")
        log = open(self.dir / "rosmaster.log", "w")
        self.master = subprocess.Popen([exe, "--core", "-p", str(self.port), "-w", "2"], env=self.env, stdout=log, stderr=subprocess.STDOUT)
        import xmlrpc.client

        deadline = time.monotonic() + timeout
        while True:
            try:
                xmlrpc.client.ServerProxy(self.uri).getPid("/ardemo_local")
                return self
            except OSError:
                if self.master.poll() is not None or time.monotonic() > deadline:
                    self.stop()
                    raise RosError(f"rosmaster did not come up at {self.uri} (see {self.dir / 'rosmaster.log'}).") from None
                time.sleep(0.1)

    def spawn(self, args: list[str], log_name: str) -> subprocess.Popen:
        """Start ``args`` with this master's environment, output to ``<dir>/<log_name>``."""
        log = open(self.dir / log_name, "w")
        proc = subprocess.Popen(args, env=self.env, stdout=log, stderr=subprocess.STDOUT)
        self.processes.append(proc)
        return proc

    def start_sim_fetch(self, *extra: str, timeout: float = 60.0) -> subprocess.Popen:
        """``ardemo robot sim-fetch`` against this master; returns once its arm action server is up."""
        proc = self.spawn([sys.executable, "-m", "ardemo", "robot", "sim-fetch", *extra], "sim_fetch.log")
        import xmlrpc.client

        deadline = time.monotonic() + timeout
        while True:
            code, _, topics = xmlrpc.client.ServerProxy(self.uri).getPublishedTopics("/ardemo_local", "")
            names = {t for t, _ in topics} if code == 1 else set()
            if "/arm_controller/follow_joint_trajectory/status" in names and "/gripper_controller/gripper_action/status" in names:
                return proc
            if proc.poll() is not None or time.monotonic() > deadline:
                raise RosError(f"sim-fetch did not start (see {self.dir / 'sim_fetch.log'}).")
            time.sleep(0.1)

    def stop(self) -> None:
        for proc in reversed(self.processes):
            stop_process(proc)
        self.processes.clear()
        if self.master is not None:
            stop_process(self.master)
            self.master = None
        if self._tmp is not None:
            shutil.rmtree(self._tmp, ignore_errors=True)

    def __enter__(self) -> "LocalRos":
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
