"""A ROS-TCP endpoint (Unity ROS-TCP-Endpoint 0.7) for the paper's HoloLens app, over the session host.

Modules: ``framing`` (the wire frames), ``messages`` (ROS1 (de)serialization with rosbags),
``topics`` (topic names and goal frames), ``allow`` (the exact address allow-list),
``client`` (one connection as the registry sees it), ``connection`` (reading, commands, goals),
``server`` (the listener and its session backends). Goal-frame conversion lives in
:mod:`ardemo.robot.frames`.
"""

from ...robot.frames import GoalConverter
from .allow import exposure_warning, is_allowed, parse_allow
from .client import RosTcpClient
from .framing import DEFAULT_PORT, PROTOCOL_VERSION, encode_command, encode_frame, handshake_frame, read_frame
from .server import FactoryBackend, HostBackend, RosTcpServer, capture_session_factory
from .topics import RosTcpTopics

__all__ = [
    "DEFAULT_PORT",
    "PROTOCOL_VERSION",
    "FactoryBackend",
    "GoalConverter",
    "HostBackend",
    "RosTcpClient",
    "RosTcpServer",
    "RosTcpTopics",
    "capture_session_factory",
    "encode_command",
    "encode_frame",
    "exposure_warning",
    "handshake_frame",
    "is_allowed",
    "parse_allow",
    "read_frame",
]
