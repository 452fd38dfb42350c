"""The ROS-TCP listener: Unity's ROS-TCP-Endpoint 0.7 protocol, answered by ardemo's IK.

The paper's HoloLens app (Unity, ROS-TCP-Connector v0.7.0) talks to a ROS machine through Unity's
ROS-TCP-Endpoint and to relaxed_ik_ros1 behind it. :class:`RosTcpServer` stands in for both, so
the app connects unchanged and needs no ROS install: it sends the ``__handshake`` first, answers
the system commands, reads ``/relaxed_ik/ee_pose_goals`` (the pose of ``gripper_link`` in
``torso_lift_link``, converted at the boundary by :class:`~ardemo.robot.frames.GoalConverter`)
and answers every goal with ``/relaxed_ik/joint_angle_solutions`` (``sensor_msgs/JointState``) or
a named ``__error``. Extra topics: ``/ardemo/gripper`` and ``/ardemo/record`` (``std_msgs/Bool``).

It is a thin transport over a session backend: :class:`HostBackend` (the server's
:class:`~ardemo.server.host.SessionHost`: one registry of clients, takes listed with the headsets')
or, standalone, a factory such as :func:`capture_session_factory`. Connections are accepted only
from an exact allow-list of addresses (default: loopback); see :func:`~.allow.exposure_warning`.
"""

from __future__ import annotations

import asyncio
import dataclasses
import inspect
import logging
import time
from collections.abc import Awaitable, Callable, Sequence
from typing import TYPE_CHECKING, Any

from ...errors import ArdemoError
from ...robot.frames import GoalConverter
from ..errors import RecordError
from ..sessions import LocalSession, SessionFactory, SessionSpec
from .allow import exposure_warning, is_allowed, parse_allow
from .client import RosTcpClient
from .connection import _Close, _Connection
from .framing import DEFAULT_IDLE_TIMEOUT, DEFAULT_PORT, MAX_DEST_BYTES, MAX_PAYLOAD_BYTES, handshake_frame
from .messages import RosMessages
from .topics import RosTcpTopics

if TYPE_CHECKING:  # pragma: no cover
    from ...dataset import Dataset
    from ...hands.calibration import Calibration
    from ..host import SessionHost

log = logging.getLogger("ardemo.server.rostcp")

SessionMaker = Callable[[RosTcpClient], Any]
"""Called on the event loop with a connection's :class:`RosTcpClient` when it first needs a
session; returns the session (the async interface of ``server/sessions.py``) or an awaitable of it."""


class FactoryBackend:
    """Sessions from a plain factory (standalone endpoint, tests): no shared registry."""

    def __init__(self, make: SessionMaker) -> None:
        self.make = make

    def register(self, client: RosTcpClient) -> None:
        pass

    def unregister(self, client: RosTcpClient) -> None:
        pass

    async def open(self, client: RosTcpClient) -> Any:
        made = self.make(client)
        return await made if inspect.isawaitable(made) else made

    async def record(self, client: RosTcpClient, action: str) -> dict[str, Any]:
        s = client.session
        if action == "start":
            return {"episode": await s.start_recording()}
        if action == "stop":
            eid = await s.stop_recording(complete=True)
            if eid:
                client.takes.append(eid)
                client.last_episode = eid
            return {"last_episode": eid}
        raise RecordError(f"unknown record action {action!r}.")

    async def end(self, client: RosTcpClient) -> None:
        s = client.session
        if s is not None:
            if s.recording:
                eid = await s.stop_recording(complete=False)
                if eid:
                    client.takes.append(eid)
            await s.close()


class HostBackend:
    """Sessions from the server's SessionHost: ROS-TCP clients share its registry and take list."""

    def __init__(self, host: "SessionHost", device: str = "unity-ros-tcp") -> None:
        self.host = host
        self.device = device

    def register(self, client: RosTcpClient) -> None:
        self.host.add_ros_client(client)

    def unregister(self, client: RosTcpClient) -> None:
        self.host.remove_ros_client(client)

    async def open(self, client: RosTcpClient) -> Any:
        return await self.host.open_session(f"r{client.id}", f"{self.device} {client.host}", source="ros-tcp")

    async def record(self, client: RosTcpClient, action: str) -> dict[str, Any]:
        return await self.host.record_session(client, action)

    async def end(self, client: RosTcpClient) -> None:
        await self.host.end_client(client)


def capture_session_factory(
    task: str,
    dataset: "Dataset | None" = None,
    operator: str = "",
    calibration: "Calibration | None" = None,
    scene: dict | None = None,
    device: str = "unity-ros-tcp",
) -> SessionMaker:
    """A standalone factory: one capture session (``source="ros-tcp"``) per connection, through one
    :class:`~ardemo.server.sessions.SessionFactory` (pooled IK, built off the loop). ``device``
    is recorded as ``"<device> <peer host>"``."""
    factory = SessionFactory(dataset)

    async def make(client: RosTcpClient) -> LocalSession:
        spec = SessionSpec(task=task, source="ros-tcp", device=f"{device} {client.host}", operator=operator, calibration=calibration, scene=scene)
        return await LocalSession.open(factory, spec, None)

    return make


class RosTcpServer:
    """The ROS-TCP listener. One :class:`CaptureSession`-like session per connection.

    Args:
        host: address to bind (``127.0.0.1``; ``0.0.0.0`` for a HoloLens on the LAN, with ``allow``).
        port: TCP port; 0 picks a free one (read :attr:`port` after :meth:`start`).
        session_factory: makes each connection's session (see :data:`SessionMaker`,
            :func:`capture_session_factory`); or pass ``session_host``.
        allow: allowed client addresses/networks (see :func:`parse_allow`); None = loopback only.
            Other peers are closed at once, before the handshake, and logged.
        topics: topic names and goal frames.
        max_dest_bytes, max_payload_bytes: frame sanity limits; beyond them a frame is malformed.
        idle_timeout: s without any frame before a connection is closed (None = never).
        session_host: the server's SessionHost: sessions, registry and takes go through it.
    """

    def __init__(
        self,
        host: str = "127.0.0.1",
        port: int = DEFAULT_PORT,
        session_factory: SessionMaker | None = None,
        allow: Sequence[str] | None = None,
        topics: RosTcpTopics = RosTcpTopics(),
        *,
        max_dest_bytes: int = MAX_DEST_BYTES,
        max_payload_bytes: int = MAX_PAYLOAD_BYTES,
        idle_timeout: float | None = DEFAULT_IDLE_TIMEOUT,
        session_host: "SessionHost | None" = None,
    ) -> None:
        if session_host is not None:
            self.backend: FactoryBackend | HostBackend = HostBackend(session_host)
        elif session_factory is not None:
            self.backend = FactoryBackend(session_factory)
        else:
            raise ArdemoError("RosTcpServer needs a session_host or a session_factory (e.g. capture_session_factory(task, dataset)).")
        self.host = host
        self._port = int(port)
        self.allow = list(allow) if allow is not None else None
        self.networks = parse_allow(allow)
        self.topics = topics
        self.max_dest_bytes = int(max_dest_bytes)
        self.max_payload_bytes = int(max_payload_bytes)
        self.idle_timeout = idle_timeout
        self.messages = RosMessages()
        self.converter = GoalConverter(topics.goal_frame, topics.goal_link)
        self.refused: list[tuple[float, str]] = []
        """(Unix time, peer) of connections refused by the allow-list (most recent 100)."""
        self._server: asyncio.base_events.Server | None = None
        self._conns: dict[int, _Connection] = {}
        self._tasks: set[asyncio.Task] = set()
        self._next_id = 1
        self._stopped: asyncio.Event | None = None

    # -- properties ------------------------------------------------------------------------------
    @property
    def port(self) -> int:
        """The bound port (the ephemeral one when constructed with 0)."""
        return self._port

    @property
    def serving(self) -> bool:
        return self._server is not None and self._server.is_serving()

    @property
    def clients(self) -> list[RosTcpClient]:
        """Snapshots of the open connections, oldest first (``session`` is the live session).
        Read it on the server's event loop (the connections change there)."""
        return [
            dataclasses.replace(
                c.info,
                subscriptions=dict(c.info.subscriptions),
                publications=dict(c.info.publications),
                services=dict(c.info.services),
            )
            for c in self._conns.values()
        ]

    def client(self, client_id: int) -> RosTcpClient:
        """Snapshot of one connection; raises :class:`ArdemoError` if it is gone."""
        for c in self.clients:
            if c.id == client_id:
                return c
        raise ArdemoError(f"no ROS-TCP client {client_id} is connected.")

    def warning(self) -> str | None:
        """:func:`exposure_warning` for this server's address and allow-list."""
        return exposure_warning(self.host, self._port, self.allow)

    # -- lifecycle -------------------------------------------------------------------------------
    async def start(self) -> None:
        """Bind and start accepting (returns at once). Raises ArdemoError if the port is taken."""
        if self._server is not None:
            return
        try:
            self._server = await asyncio.start_server(self._accept, self.host, self._port)
        except OSError as exc:
            raise ArdemoError(f"cannot listen for ROS-TCP on {self.host}:{self._port} ({exc.strerror or exc}).") from None
        self._port = int(self._server.sockets[0].getsockname()[1])
        self._stopped = asyncio.Event()
        log.info("ROS-TCP endpoint listening on %s:%d (allow %s)", self.host, self._port, [str(n) for n in self.networks])

    async def stop(self) -> None:
        """Stop listening, close every connection (each session's open take is finalized
        incomplete by its ``close``) and wait for them."""
        srv, self._server = self._server, None
        if srv is not None:
            srv.close()
        for t in list(self._tasks):
            t.cancel()
        if self._tasks:
            await asyncio.gather(*self._tasks, return_exceptions=True)
        if srv is not None:
            try:
                await asyncio.wait_for(srv.wait_closed(), 5.0)
            except asyncio.TimeoutError:  # pragma: no cover
                pass
        if self._stopped is not None:
            self._stopped.set()

    async def disconnect(self, client_id: int) -> bool:
        """Close one connection (its session is closed); False if it was not connected."""
        conn = self._conns.get(client_id)
        if conn is None or conn.task is None:
            return False
        conn.task.cancel()
        await asyncio.gather(conn.task, return_exceptions=True)
        return True

    async def serve_forever(self) -> None:
        """:meth:`start`, then wait until :meth:`stop` (or cancellation)."""
        await self.start()
        assert self._stopped is not None
        try:
            await self._stopped.wait()
        finally:
            await self.stop()

    def run_forever(self) -> None:
        """Blocking standalone use: serve until Ctrl-C, then close every session."""
        try:
            asyncio.run(self.serve_forever())
        except KeyboardInterrupt:
            pass

    # -- connections -----------------------------------------------------------------------------
    async def _accept(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        task = asyncio.current_task()
        peer = writer.get_extra_info("peername") or ("?", 0)
        host, port = str(peer[0]), int(peer[1])
        if not is_allowed(host, self.networks):
            self.refused.append((time.time(), f"{host}:{port}"))
            del self.refused[:-100]
            log.warning("ROS-TCP: refused a connection from %s:%d (not in the allow-list %s)", host, port, [str(n) for n in self.networks])
            writer.transport.abort()
            return
        if task is not None:
            self._tasks.add(task)
            task.set_name(f"rostcp-{self._next_id}")
        info = RosTcpClient(id=self._next_id, host=host, port=port, connected_since=time.time())
        self._next_id += 1
        conn = _Connection(self, info, reader, writer)
        conn.task = task
        self._conns[info.id] = conn
        log.info("ROS-TCP: client %d connected from %s", info.id, info.peer)
        reason = "disconnected"
        self.backend.register(info)
        try:
            await conn.send(handshake_frame())
            conn.worker = asyncio.create_task(conn.work(), name=f"rostcp-{info.id}-ik")
            conn.reader_task = asyncio.create_task(conn.run(), name=f"rostcp-{info.id}-read")
            pair = (conn.reader_task, conn.worker)
            done, _ = await asyncio.wait(pair, return_when=asyncio.FIRST_COMPLETED)
            for t in pair:
                if t not in done:
                    t.cancel()
            await asyncio.gather(*pair, return_exceptions=True)
            for t in done:
                exc = t.exception()
                if exc is not None:
                    raise exc
        except _Close as c:
            reason = c.reason
            await conn.close_with_error(c.reason)
        except (asyncio.IncompleteReadError, ConnectionError):
            reason = "disconnected"
        except asyncio.CancelledError:
            reason = "closed by the server"
        except Exception as exc:  # a bug: end this connection with a named error, keep serving the others
            log.exception("ROS-TCP: client %d failed", info.id)
            reason = f"internal error ({type(exc).__name__}: {exc})"
            await conn.close_with_error(f"ardemo endpoint {reason}; closing the connection.")
        finally:
            self._conns.pop(info.id, None)
            self.backend.unregister(info)
            tasks = [t for t in (conn.reader_task, conn.worker) if t is not None]
            for t in tasks:
                t.cancel()
            if tasks:  # also retrieves the exception of a task that ended with one
                await asyncio.gather(*tasks, return_exceptions=True)
            try:
                await self.backend.end(info)  # an open take is finalized complete=False: nothing lost
            except ArdemoError as exc:
                log.warning("ROS-TCP: closing the session of client %d: %s", info.id, exc)
            writer.close()
            try:
                await asyncio.wait_for(writer.wait_closed(), 1.0)
            except (OSError, asyncio.TimeoutError):
                pass
            log.info("ROS-TCP: client %d (%s) %s", info.id, info.peer, reason)
            if task is not None:
                self._tasks.discard(task)
            info.session = None
