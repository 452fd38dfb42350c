"""What ``ardemo serve`` runs with: one frozen value, built by the CLI or a test."""

from __future__ import annotations

import ipaddress
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

DEFAULT_PORT = 8443
DEFAULT_ROS_TCP_PORT = 10000

DEFAULT_CALIBRATION_POINTS = np.array(
    [
        [0.45, -0.25, 0.40],
        [0.45, 0.25, 0.40],
        [0.80, 0.25, 0.40],
        [0.80, -0.25, 0.40],
    ]
)
"""Robot-base positions (m) of the four table markers the calibration mode asks the user to
pinch: the corners of a 35 x 50 cm rectangle on the stock Fetch table top (z = 0.40 m), in front
of the robot. Put stickers there (measure from ``base_link``) or pass your own points."""


def is_loopback(host: str) -> bool:
    """True for 127.0.0.0/8, ::1 and ``localhost``: addresses only this machine can reach."""
    if host in ("localhost", "localhost.localdomain"):
        return True
    try:
        return ipaddress.ip_address(host).is_loopback
    except ValueError:
        return False


@dataclass(frozen=True)
class ServeConfig:
    """Configuration of one live-capture server process.

    Attributes:
        dataset: dataset folder the takes are recorded into (created if missing).
        task: task name of every take (``reach3``, ``push``, ``pick_place``, ...).
        host: address the HTTP/WebSocket server binds; loopback by default. A non-loopback host
            turns on HTTPS/WSS with a self-signed certificate and a pairing token.
        port: HTTP(S) port; 0 picks a free one (tests).
        ros_tcp_port: ROS-TCP endpoint port (0 = a free one, None = no ROS-TCP listener).
        ros_host: address of the ROS-TCP listener; None = ``host``.
        ros_allow: client addresses allowed on ROS-TCP beyond loopback.
        calibration: a calibration JSON file (``ardemo.calibration/1``); None = the documented
            default headset alignment (``hands.calibration.default_headset_calibration``).
        operator: recorded as every take's ``operator``.
        token: pairing token; None = generated per run when the host is not loopback, and not
            required on loopback. An explicit token is required on any host.
        tls: serve HTTPS/WSS; None = only when the host is not loopback.
        cert_dir: where the self-signed certificate is kept (None = ``~/.config/ardemo/tls``).
        scene: task scene (schema ``/scene`` keys, robot base frame) shown in the headset and
            stored with each take; None = none.
        calibration_points: (N >= 3, 3) robot-base positions (m) of the calibration markers.
        ik_workers: 0 (default) = retarget + IK run on the event loop (a session's first, cold
            IK solve and all file work on a small pool); N > 0 = every frame on an N-thread pool.
            Either way each session's frames are answered in order.
        ik_processes: P > 0 = every capture session lives in one of P worker processes (retarget +
            IK on P more cores, see ``server/workers.py``); 0 = all in this process; None
            (default) = automatic: the first ``host.INLINE_SESSIONS`` (4) sessions in this process,
            the others in one worker process per core, started when the 5th session opens.
        console_hz: rate of the operator console's live state updates.
        hello_timeout_s: a connection that sends no hello within this is closed (1008).
    """

    dataset: Path
    task: str
    host: str = "127.0.0.1"
    port: int = DEFAULT_PORT
    ros_tcp_port: int | None = DEFAULT_ROS_TCP_PORT
    ros_host: str | None = None
    ros_allow: tuple[str, ...] = ()
    calibration: Path | None = None
    operator: str = ""
    token: str | None = None
    tls: bool | None = None
    cert_dir: Path | None = None
    scene: dict[str, Any] | None = None
    calibration_points: np.ndarray = field(default_factory=lambda: DEFAULT_CALIBRATION_POINTS.copy())
    ik_workers: int = 0
    ik_processes: int | None = None
    console_hz: float = 10.0
    hello_timeout_s: float = 10.0

    @property
    def loopback(self) -> bool:
        return is_loopback(self.host)

    @property
    def use_tls(self) -> bool:
        return (not self.loopback) if self.tls is None else bool(self.tls)
