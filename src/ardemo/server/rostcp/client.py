"""One ROS-TCP connection as the registry and the console see it."""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

from ..protocol import feedback_json


@dataclass
class RosTcpClient:
    """One connection, as :attr:`RosTcpServer.clients` reports it (a snapshot).

    Attributes:
        id: connection number, unique per server.
        host, port: the peer's address.
        connected_since: Unix time (s) the connection was accepted.
        messages_in / messages_out: frames received (keepalives excluded) / sent.
        keepalives: keepalive frames received.
        goals: goal messages received; ``goals_dropped``: older goals skipped because the client
            sent faster than the IK answered (beyond the publisher's ``queue_size``).
        subscriptions / publications: topic -> ROS1 type registered by the client.
        services: service topic -> ``"ros"`` or ``"unity"`` registrations.
        gripper: last ``/ardemo/gripper`` state (1 closed, 0 open), None before any.
        last_feedback: the session's answer to the last goal.
        last_error: the last error sent to the client ("" if none); ``errors``: how many were sent.
        takes, last_episode: episode ids this connection recorded.
        session: the connection's session (built at its first goal or record; None before).
    """

    id: int
    host: str
    port: int
    connected_since: float
    messages_in: int = 0
    messages_out: int = 0
    keepalives: int = 0
    goals: int = 0
    goals_dropped: int = 0
    subscriptions: dict[str, str] = field(default_factory=dict)
    publications: dict[str, str] = field(default_factory=dict)
    services: dict[str, str] = field(default_factory=dict)
    gripper: int | None = None
    last_feedback: Any = None
    last_error: str = ""
    errors: int = 0
    takes: list[str] = field(default_factory=list)
    last_episode: str | None = None
    session: Any = field(default=None, repr=False, compare=False)

    @property
    def peer(self) -> str:
        """``host:port`` (IPv6 hosts in brackets)."""
        return f"[{self.host}]:{self.port}" if ":" in self.host else f"{self.host}:{self.port}"

    @property
    def topics(self) -> list[str]:
        """Every topic the client subscribed to or publishes on, sorted."""
        return sorted(set(self.subscriptions) | set(self.publications))

    @property
    def recording(self) -> bool:
        return bool(self.session is not None and getattr(self.session, "recording", False))

    def to_json(self) -> dict[str, Any]:
        """JSON-able summary for a web console (no session object)."""
        fb = self.last_feedback
        return {
            "id": self.id,
            "peer": self.peer,
            "connected_since": self.connected_since,
            "messages_in": self.messages_in,
            "messages_out": self.messages_out,
            "keepalives": self.keepalives,
            "goals": self.goals,
            "goals_dropped": self.goals_dropped,
            "subscriptions": dict(self.subscriptions),
            "publications": dict(self.publications),
            "services": dict(self.services),
            "topics": self.topics,
            "gripper": self.gripper,
            "recording": self.recording,
            "last_error": self.last_error,
            "errors": self.errors,
            "takes": list(self.takes),
            "last_episode": self.last_episode,
            "episode": self.session.current_episode_id if self.session is not None else None,
            "last_feedback": None if fb is None else feedback_json(fb),
        }
