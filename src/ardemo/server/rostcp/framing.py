"""ROS-TCP framing (Unity ROS-TCP-Endpoint 0.7, both directions, little-endian, no padding)::

    u32 dest_len | dest (UTF-8) | u32 payload_len | payload

``dest == ""``: keepalive; ``dest`` starting with ``__``: a system command with a UTF-8 JSON
payload; otherwise a topic with a ROS1-serialized message. See ``docs/ros-tcp.md``.
"""

from __future__ import annotations

import asyncio
import json
import struct
from typing import Any

from ...errors import ProtocolError

PROTOCOL_VERSION = "v0.7.0"
"""The ROS-TCP-Endpoint version announced in the handshake (Unity checks the ``v0.7.`` prefix)."""
DEFAULT_PORT = 10000
"""ROS-TCP-Endpoint's default port (what the Unity app's ROS settings point at)."""
MAX_DEST_BYTES = 1024
"""Sanity limit on a frame's destination length (bytes); longer = malformed frame."""
MAX_PAYLOAD_BYTES = 16 * 1024 * 1024
"""Sanity limit on a frame's payload length (bytes); longer = malformed frame."""
DEFAULT_IDLE_TIMEOUT = 30.0
"""s without any frame (Unity sends a keepalive after 1 s of silence) before a connection is closed."""

_U32 = struct.Struct("<I")

def encode_frame(dest: str, payload: bytes = b"") -> bytes:
    """One ROS-TCP frame: ``u32 len | dest | u32 len | payload`` (little-endian)."""
    d = dest.encode("utf-8")
    return b"".join((_U32.pack(len(d)), d, _U32.pack(len(payload)), bytes(payload)))


def encode_command(command: str, body: dict[str, Any]) -> bytes:
    """A system-command frame (``__log``, ``__error``, ``__topic_list``, ...) with a JSON payload."""
    return encode_frame(command, json.dumps(body, separators=(",", ":")).encode("utf-8"))


def handshake_frame(version: str = PROTOCOL_VERSION) -> bytes:
    """The endpoint's first frame: ``__handshake`` with version and metadata (a JSON *string*)."""
    return encode_command("__handshake", {"version": version, "metadata": json.dumps({"protocol": "ROS1"})})


async def read_frame(
    reader: asyncio.StreamReader, max_dest: int = MAX_DEST_BYTES, max_payload: int = MAX_PAYLOAD_BYTES
) -> tuple[str, bytes]:
    """Read one frame -> ``(dest, payload)``.

    Raises:
        ProtocolError: a length beyond the limits or a destination that is not UTF-8.
        asyncio.IncompleteReadError: the peer closed the connection (possibly mid-frame).
    """
    (n,) = _U32.unpack(await reader.readexactly(4))
    if n > max_dest:
        raise ProtocolError(f"frame destination length {n} bytes exceeds the limit of {max_dest} bytes.")
    raw = await reader.readexactly(n) if n else b""
    try:
        # Unity in ROS2 mode appends a NUL; strip trailing NULs in every mode.
        dest = raw.decode("utf-8").rstrip("\x00")
    except UnicodeDecodeError:
        raise ProtocolError("frame destination is not valid UTF-8.") from None
    (m,) = _U32.unpack(await reader.readexactly(4))
    if m > max_payload:
        raise ProtocolError(f"frame payload length {m} bytes for '{dest[:80]}' exceeds the limit of {max_payload} bytes.")
    payload = await reader.readexactly(m) if m else b""
    return dest, payload
