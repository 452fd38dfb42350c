"""The session host: every capture session of a server process and the one registry of its clients.

One :class:`SessionHost` per server process. The transports are thin: the WebXR WebSocket app
(``app.py``) and the Unity ROS-TCP endpoint (``rostcp/``) parse their wire format, then ask the
host to open a session, step a frame or goal, control a take, or calibrate, and encode the answer
(``protocol.py`` for the WebSocket). Sessions come from one :class:`~.sessions.SessionFactory`,
in this process (:class:`~.sessions.LocalSession`) or in worker processes
(:class:`~.workers.RemoteSession`), behind one async interface; take control and session
construction never run on the event loop. Each headset connection owns one session (its own IK
warm start and its own take), so several headsets and Unity clients record into one dataset at
once without touching each other's state.
"""

from __future__ import annotations

import asyncio
import contextlib
import logging
import os
import secrets
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..capture.session import Feedback
from ..dataset import Dataset
from ..errors import ArdemoError
from ..hands.calibration import Calibration, default_headset_calibration
from ..hands.frame import HandFrame
from ..robot.fetch import ARM_JOINTS, HOME_JOINTS
from ..robot.urdf import GRIP_LINK
from . import protocol as P
from .config import ServeConfig
from .errors import CalibrationRejected, NoSuchClient, RecordError
from .review_api import take_finished
from .sessions import LocalSession, SessionFactory, SessionSpec, trim_memory

log = logging.getLogger("ardemo.server")

WARN_IK_ERROR = 0.01
"""m: the headset shows a warning above this IK residual (the session's reason says why)."""
MAX_CALIBRATION_TRANSLATION_M = P.MAX_POSITION_M
"""m: a calibration that puts the headset origin farther than this from the robot is refused."""
INLINE_SESSIONS = 4
"""Automatic mode (``ik_processes=None``): up to this many sessions run in this process; the next
ones run in worker processes, one per core, started when the first session beyond it opens (it
waits for them, a few seconds, once per server), each new session in the least loaded worker.
This process also does every connection's WebSocket and JSON work (~0.1-0.2 ms a frame), so it
keeps few sessions of its own: with 16 headsets, 4 here and 6 in each of two workers. A frame in
a worker costs more CPU in all (pickling, two more socket writes and wake-ups: with 2 inline
sessions 4 headsets cost 1.2x the CPU per frame of 4 inline, measured), so up to 4 headsets stay
here. (8 inline sessions, the previous setting, left one core idle up to 8 headsets and, since a
burst of connections all counted zero sessions here, kept a whole lab's burst in one process.)"""
WORKER_START_WAIT_S = 60.0
"""s a session beyond INLINE_SESSIONS waits for the workers to come up before it runs here."""
TRIM_AFTER_S = 1.0
"""s: memory is handed back to the system at most this often, after clients leave."""


def load_calibration(config: ServeConfig) -> Calibration:
    """The calibration file of the config, or the documented default headset alignment."""
    cal = Calibration.load(config.calibration) if config.calibration is not None else default_headset_calibration()
    check_calibration(cal)
    return cal


def check_calibration(cal: Calibration) -> Calibration:
    """Refuse a calibration that is rigid but implausible (translation beyond 100 m)."""
    t = np.asarray(cal.T_base_headset)[:3, 3]
    if not np.all(np.isfinite(t)) or np.any(np.abs(t) > MAX_CALIBRATION_TRANSLATION_M):
        raise CalibrationRejected(
            f"the calibration puts the headset more than {MAX_CALIBRATION_TRANSLATION_M:g} m from the robot; it was not applied."
        )
    return cal


@dataclass
class HeadsetClient:
    """One connected headset: its session, its link and its live statistics."""

    id: str
    device: str
    app: str
    session: Any  # sessions.LocalSession | workers.RemoteSession
    conn: Any  # app.Connection
    peer: str = ""
    connected_at: float = field(default_factory=time.time)
    frames: int = 0
    replies: int = 0
    errors: int = 0
    last_seq: int = -1
    recv_times: deque = field(default_factory=lambda: deque(maxlen=240))
    server_ms: float = float("nan")
    server_ms_avg: float = float("nan")
    rtt_ms: float | None = None
    last_tracked: HandFrame | None = None
    last_frame_tracked: bool = False
    last_feedback: Feedback | None = None
    calib_points: dict[int, np.ndarray] = field(default_factory=dict)
    takes: list[str] = field(default_factory=list)
    last_episode: str | None = None

    def fps(self, now: float | None = None) -> float:
        """Frames received in the last second."""
        now = time.monotonic() if now is None else now
        return float(sum(1 for t in self.recv_times if now - t <= 1.0))


class SessionHost:
    """Everything one server process shares between its connections (no globals)."""

    def __init__(self, config: ServeConfig, dataset: Dataset | None = None) -> None:
        self.config = config
        self.dataset = dataset if dataset is not None else Dataset.open_or_create(config.dataset)
        self.calibration = load_calibration(config)
        self.scene = {k: np.asarray(v, dtype=np.float64) for k, v in (config.scene or {}).items()}
        pts = np.asarray(config.calibration_points, dtype=np.float64)
        if pts.ndim != 2 or pts.shape[1] != 3 or len(pts) < 3 or not np.all(np.isfinite(pts)):
            raise ArdemoError("calibration points must be at least 3 finite (x, y, z) robot-base positions.")
        self.calibration_points = pts
        if config.token is not None:
            self.token: str | None = config.token
        elif not config.loopback:
            self.token = secrets.token_urlsafe(16)
        else:
            self.token = None
        self.inline = int(config.ik_workers) <= 0
        self.executor = ThreadPoolExecutor(max(2, int(config.ik_workers)), thread_name_prefix="ardemo-work")
        self.factory = SessionFactory(self.dataset)
        self.headsets: dict[str, HeadsetClient] = {}
        self.consoles: set[Any] = set()
        self.ros_clients: dict[int, Any] = {}
        """ROS-TCP connections (``rostcp.RosTcpClient``), registered by the ROS-TCP transport."""
        self.ros_port: int | None = None
        self.workers: Any = None
        """workers.SessionWorkers once started (``ik_processes > 0`` at start, or automatically)."""
        self._workers_starting: asyncio.Task | None = None
        self._tasks: set[asyncio.Task] = set()
        self.started = time.time()
        self.episodes_version = 0
        self.takes: list[str] = []
        self.closed = False
        self._counter = 0
        self._last_trim = 0.0
        self._opening_local = 0
        """Sessions being built in this process (not yet registered): a burst of connections must
        see each other, or every one of them counts zero local sessions and all stay here."""

    # -- helpers ---------------------------------------------------------------------------------
    def authorized(self, token: str | None) -> bool:
        """Is a request carrying ``token`` allowed (always, when the run has no token)?"""
        if self.token is None:
            return True
        return token is not None and secrets.compare_digest(str(token), self.token)

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run blocking work (file reads and writes) on the pool, off the event loop."""
        return await asyncio.get_running_loop().run_in_executor(self.executor, fn, *args)

    def new_id(self, prefix: str) -> str:
        self._counter += 1
        return f"{prefix}{self._counter}-{secrets.token_hex(2)}"

    def spec(self, device: str, source: str = "webxr") -> SessionSpec:
        """What a new client's session records as."""
        return SessionSpec(
            task=self.config.task,
            source=source,
            device=device,
            operator=self.config.operator,
            calibration=self.calibration,
            scene=self.scene or None,
        )

    def _auto_processes(self) -> int:
        """Worker processes of the automatic mode: one per core (the event loop keeps the first
        ``INLINE_SESSIONS`` sessions and every connection's WebSocket/JSON work)."""
        return max(1, os.cpu_count() or 1)

    async def start_workers(self, n: int) -> None:
        """Start ``n`` capture worker processes and wait until they are ready."""
        from .workers import SessionWorkers

        workers = SessionWorkers(n, self.config.dataset)
        workers.on_death = self._worker_died
        await workers.start()
        self.workers = workers
        log.info("%d capture worker process(es) ready", n)

    def _want_workers(self) -> None:
        """Automatic mode: start the workers once INLINE_SESSIONS sessions run in this process."""
        if self.config.ik_processes is not None or self.workers is not None or self._workers_starting is not None or self.closed:
            return

        async def start() -> None:
            try:
                await self.start_workers(self._auto_processes())
            except ArdemoError as exc:
                log.warning("capture workers did not start (%s); sessions stay in this process", exc)

        self._workers_starting = asyncio.get_running_loop().create_task(start())

    async def stop_workers(self) -> None:
        if self._workers_starting is not None:  # let a start finish, so no process is left behind
            with contextlib.suppress(ArdemoError):
                await self._workers_starting
        if self.workers is not None:
            await self.workers.close()
            self.workers = None

    def _worker_died(self, lost: set[str], proc: Any) -> None:
        """A worker process died: close its headsets' connections and recover their takes."""
        if self.closed:
            return
        log.error("a capture worker died; %d session(s) lost", len(lost))
        loop = asyncio.get_running_loop()
        for sid in lost:
            client = self.headsets.get(sid)
            if client is not None:
                loop.create_task(client.conn.close(1011, "capture worker died"))

        async def recover() -> None:
            # Its journals are unlocked only once the process is gone: then turn them into episodes.
            await loop.run_in_executor(None, proc.join, 10.0)
            try:
                await self.run(self.dataset.recover)
                self.episodes_version += 1
            except ArdemoError as exc:
                log.error("recovering the lost takes: %s", exc)

        t = loop.create_task(recover())
        self._tasks.add(t)
        t.add_done_callback(self._tasks.discard)

    def _local_sessions(self) -> int:
        """Sessions in this process: registered clients' and those being opened."""
        clients = [*self.headsets.values(), *self.ros_clients.values()]
        return self._opening_local + sum(1 for c in clients if isinstance(c.session, LocalSession))

    async def open_session(self, client_id: str, device: str, source: str = "webxr") -> Any:
        """A capture session for one client (a headset, a ROS-TCP connection, a synthetic source),
        built off the loop: in a worker process when ``ik_processes > 0``, or in the automatic mode
        (``ik_processes=None``) once ``INLINE_SESSIONS`` sessions already run here and the workers
        are up; else in this process."""
        spec = self.spec(device, source)
        auto = self.config.ik_processes is None
        n_local = self._local_sessions()
        if auto and n_local >= INLINE_SESSIONS:
            self._want_workers()
        if auto and n_local >= INLINE_SESSIONS and self.workers is None and self._workers_starting is not None:
            # a burst of headsets: wait for the workers (seconds, once per server) rather than
            # overload the event loop for good
            await asyncio.wait([self._workers_starting], timeout=WORKER_START_WAIT_S)
        if self.workers is not None and self.workers.alive and (not auto or n_local >= INLINE_SESSIONS):
            from .workers import RemoteSession

            return await RemoteSession.open(self.workers, client_id, spec)
        # counted from now on: the caller registers the client right after this returns
        self._opening_local += 1
        try:
            return await LocalSession.open(self.factory, spec, self.executor, inline=self.inline)
        finally:
            self._opening_local -= 1

    async def close_session(self, session: Any) -> None:
        """Close a session (an open take is kept, marked incomplete) and return freed memory."""
        try:
            await session.close()
        finally:
            await self.trim()

    async def trim(self) -> None:
        """Hand the freed heap back to the system (at most every TRIM_AFTER_S), off the loop."""
        now = time.monotonic()
        if now - self._last_trim < TRIM_AFTER_S:
            return
        self._last_trim = now
        await self.run(trim_memory)

    def robot_json(self) -> dict[str, Any]:
        return {"urdf": "/robot/fetch.urdf", "joint_names": list(ARM_JOINTS), "home": HOME_JOINTS.tolist(), "grip_link": GRIP_LINK}

    def welcome(self, client_id: str, kind: str, session: Any = None) -> dict[str, Any]:
        cal = session.calibration if session is not None else self.calibration
        return {
            "type": "welcome",
            "protocol": P.PROTOCOL_VERSION,
            "session": client_id,
            "client": kind,
            "task": self.config.task,
            "operator": self.config.operator,
            "scene": P.scene_json(self.scene),
            "calibration": P.matrix_json(cal.T_base_headset),
            "calibration_method": cal.method,
            "calibration_points": self.calibration_points.tolist(),
            "robot": self.robot_json(),
            "warn_ik_error": WARN_IK_ERROR,
            "max_message_bytes": P.MAX_MESSAGE_BYTES,
            "recording": bool(session.recording) if session is not None else False,
            "episode": session.current_episode_id if session is not None else None,
        }

    # -- per-frame -------------------------------------------------------------------------------
    async def handle_frame(self, client: HeadsetClient, msg: P.FrameMsg, t_recv: float) -> dict[str, Any]:
        """Retarget + IK (+ record) one frame through the client's session; returns the reply.
        Raises CaptureFailed (answered ``capture_error``) when the solver fails."""
        client.frames += 1
        client.last_seq = msg.seq
        client.recv_times.append(time.monotonic())
        if msg.rtt_ms is not None:
            client.rtt_ms = msg.rtt_ms
        client.last_frame_tracked = msg.frame.tracked
        if msg.frame.tracked:
            client.last_tracked = msg.frame
        fb = await client.session.step(msg.frame)
        client.last_feedback = fb
        ms = (time.perf_counter() - t_recv) * 1000.0
        client.server_ms = ms
        client.server_ms_avg = ms if not np.isfinite(client.server_ms_avg) else 0.9 * client.server_ms_avg + 0.1 * ms
        client.replies += 1
        return P.feedback_json(fb, msg.seq, client.session.current_episode_id, ms)

    # -- record control ----------------------------------------------------------------------------
    async def _record(self, s: Any, action: str) -> dict[str, Any]:
        if action == "start":
            if s.recording:
                raise RecordError(f"a take is already recording ({s.current_episode_id}); stop it first.")
            eid = await s.start_recording()
            return {"recording": True, "episode": eid, "saved": False, "complete": False}
        if action == "stop":
            if not s.recording:
                raise RecordError("no take is recording.")
            eid = await s.stop_recording(complete=True)
            return {"recording": False, "episode": None, "last_episode": eid, "saved": eid is not None, "complete": eid is not None}
        if action == "discard":
            if not s.recording:
                raise RecordError("no take is recording.")
            eid = await s.discard()
            return {"recording": False, "episode": None, "last_episode": eid, "saved": eid is not None, "complete": False}
        raise RecordError(f"unknown record action {action!r}.")

    def _saved(self, client: Any, eid: str | None) -> None:
        if eid:
            take_finished(self, eid)  # quality flags + pre-reject rules, on the pool (review_api)
            client.last_episode = eid
            client.takes.append(eid)
            self.takes.append(eid)
        self.episodes_version += 1

    async def record_session(self, client: Any, action: str) -> dict[str, Any]:
        """Start / stop / discard the take of any client with ``session``, ``takes`` and
        ``last_episode`` (a headset or a ROS-TCP connection); returns the record_state fields."""
        res = await self._record(client.session, action)
        if action == "start":
            res["last_episode"] = client.last_episode
            self.episodes_version += 1
        else:
            self._saved(client, res.get("last_episode"))
        return res

    async def record(self, client: HeadsetClient, action: str, by: str) -> dict[str, Any]:
        """Start / stop / discard the headset's take; tells the headset; returns ``record_state``."""
        res = await self.record_session(client, action)
        out = {"type": "record_state", "session": client.id, "action": action, "by": by, **res}
        await client.conn.send(out)
        return out

    # -- calibration -----------------------------------------------------------------------------
    async def _apply_calibration(self, client: HeadsetClient, make: Callable[[], Calibration]) -> Calibration:
        try:
            new = check_calibration(make())
            await client.session.set_calibration(new)
        except ArdemoError as exc:
            raise P.ProtocolError(str(exc), code="calibration_error") from None
        return new

    async def calibrate(self, client: HeadsetClient, msg: P.CalibrationMsg) -> dict[str, Any]:
        """The calibration walk-through: begin, capture a pinched point, solve (and apply), cancel;
        or set a known matrix (the page re-applies its calibration after a reconnect)."""
        pts = self.calibration_points
        cal = client.session.calibration
        if msg.action == "begin":
            client.calib_points = {}
            predicted = cal.to_headset_points(pts)
            return {
                "type": "calibration",
                "state": "points",
                "min_points": 3,
                "points": [{"index": i, "base": pts[i].tolist(), "headset": predicted[i].tolist()} for i in range(len(pts))],
            }
        if msg.action == "set":
            new = await self._apply_calibration(client, lambda: Calibration.from_matrix(msg.matrix, method="manual"))
            return {"type": "calibration", "state": "set", "matrix": P.matrix_json(new.T_base_headset)}
        if msg.action == "cancel":
            client.calib_points = {}
            return {"type": "calibration", "state": "cancelled"}
        if msg.action == "capture":
            if msg.index is None or msg.index >= len(pts):
                raise P.ProtocolError(f"calibration.index {msg.index} is out of range 0..{len(pts) - 1}.", code="calibration_error", field="index")
            frame = client.last_tracked
            p = P.pinch_midpoint(frame) if (frame is not None and client.last_frame_tracked) else None
            if p is None:
                raise P.ProtocolError("the hand is not tracked; pinch the marker with a tracked right hand.", code="calibration_error")
            client.calib_points[msg.index] = p.copy()
            return {"type": "calibration", "state": "captured", "index": msg.index, "headset": p.tolist(), "captured": sorted(client.calib_points)}
        # solve
        idx = sorted(client.calib_points)
        if len(idx) < 3:
            raise P.ProtocolError(f"calibration needs at least 3 captured points, got {len(idx)}.", code="calibration_error")
        H = np.array([client.calib_points[i] for i in idx])
        new = await self._apply_calibration(client, lambda: Calibration.from_points(H, pts[idx]))
        client.calib_points = {}
        return {
            "type": "calibration",
            "state": "solved",
            "n_points": new.n_points,
            "residual_rms": P.finite_or_none(new.residual_rms),
            "residual_max": P.finite_or_none(new.residual_max),
            "residuals": new.residuals.tolist(),
            "matrix": P.matrix_json(new.T_base_headset),
        }

    # -- registry / console ------------------------------------------------------------------------
    def add_headset(self, client: HeadsetClient) -> None:
        self.headsets[client.id] = client

    def remove_headset(self, client: HeadsetClient) -> None:
        self.headsets.pop(client.id, None)

    def add_ros_client(self, client: Any) -> None:
        self.ros_clients[client.id] = client

    def remove_ros_client(self, client: Any) -> None:
        self.ros_clients.pop(client.id, None)

    def find_headset(self, session_id: str | None) -> HeadsetClient:
        """The headset ``session_id``, or the only connected one when None."""
        if session_id is None:
            if len(self.headsets) == 1:
                return next(iter(self.headsets.values()))
            if not self.headsets:
                raise NoSuchClient("no headset is connected.")
            raise NoSuchClient(f"{len(self.headsets)} headsets are connected; name the session to control.")
        client = self.headsets.get(session_id)
        if client is None:
            raise NoSuchClient(f"no connected headset has session id {session_id!r}.")
        return client

    def _live(self, client: HeadsetClient) -> dict[str, Any] | None:
        fb = client.last_feedback
        if fb is None:
            return None
        cal = client.session.calibration
        hand = None
        if client.last_frame_tracked and client.last_tracked is not None:
            hand = np.round(cal.apply_points(client.last_tracked.positions), 4).tolist()
        f = P.feedback_json(fb)
        return {"joints": f["joints"], "target": f["target"], "achieved": f["achieved"], "gripper": f["gripper"], "hand": hand}

    def _headset_json(self, c: HeadsetClient, now: float) -> dict[str, Any]:
        fb = c.last_feedback
        s = c.session
        return {
            "id": c.id,
            "device": c.device,
            "app": c.app,
            "peer": c.peer,
            "connected_s": round(time.time() - c.connected_at, 1),
            "frames": c.frames,
            "replies": c.replies,
            "errors": c.errors,
            "fps": c.fps(now),
            "server_ms": P.finite_or_none(c.server_ms_avg),
            "process": s.process,
            "rtt_ms": c.rtt_ms,
            "pos_error": None if fb is None else P.finite_or_none(fb.pos_error),
            "reason": "" if fb is None else fb.reason,
            "tracked": c.last_frame_tracked,
            "recording": bool(s.recording),
            "episode": s.current_episode_id,
            "samples": (fb.sample_index + 1) if (fb is not None and fb.recording and fb.sample_index is not None) else 0,
            "last_episode": c.last_episode,
            "takes": list(c.takes),
            "calibration": {"method": s.calibration.method, "residual_rms": P.finite_or_none(s.calibration.residual_rms)},
            "live": self._live(c),
        }

    def snapshot(self) -> dict[str, Any]:
        """Session state for the operator console and ``GET /api/state`` (JSON-safe: no NaN)."""
        now = time.monotonic()
        return P.jsonable(
            {
                "type": "state",
                "task": self.config.task,
                "operator": self.config.operator,
                "dataset": str(self.config.dataset),
                "uptime_s": round(time.time() - self.started, 1),
                "episodes_version": self.episodes_version,
                "headsets": [self._headset_json(c, now) for c in list(self.headsets.values())],
                "consoles": len(self.consoles),
                "ros_port": self.ros_port,
                "ros_clients": [c.to_json() for c in list(self.ros_clients.values())],
                "scene": P.scene_json(self.scene),
                "robot": self.robot_json(),
            }
        )

    def episodes(self) -> list[dict[str, Any]]:
        """The dataset's episode list (newest first): id, task, source, duration, completeness."""
        rows = self.dataset.catalog()
        out = []
        for r in rows:
            get = (lambda k, d=None: r.get(k, d)) if isinstance(r, dict) else (lambda k, d=None: getattr(r, k, d))
            out.append(
                {
                    "id": get("id"),
                    "task": get("task"),
                    "source": get("source"),
                    "operator": get("operator", ""),
                    "n_samples": int(get("n_samples", 0) or 0),
                    "duration_s": P.finite_or_none(float(get("duration_s", 0.0) or 0.0)),
                    "complete": bool(get("complete", False)),
                    "created": get("created", ""),
                    "recording": bool(get("recording", False)),
                }
            )
        out.sort(key=lambda e: (e["created"] or "", e["id"] or ""), reverse=True)
        return out

    async def end_client(self, client: Any) -> str | None:
        """A client (headset or ROS-TCP) left: keep its open take, finalized and marked incomplete;
        close its session; returns the take's id."""
        s = client.session
        eid = None
        if s is None:
            return None
        try:
            if s.recording:
                eid = await s.stop_recording(complete=False)
            await self.close_session(s)
        except ArdemoError as exc:  # e.g. its worker died: the take is recovered from its journal
            log.warning("closing session %s: %s", client.id, exc)
        if eid:
            self._saved(client, eid)
        return eid

    async def end_session(self, client: HeadsetClient) -> str | None:
        """A headset left (see :meth:`end_client`)."""
        self.remove_headset(client)
        return await self.end_client(client)

    async def close_all(self) -> list[str]:
        """Finalize every open headset take (marked incomplete); returns the ids saved."""
        saved: list[str] = []
        for c in list(self.headsets.values()):
            eid = await self.end_session(c)
            if eid:
                saved.append(eid)
        self.closed = True
        return saved

    def shutdown_executor(self) -> None:
        self.executor.shutdown(wait=True)


ServerState = SessionHost
"""The host's former name (kept for existing callers)."""
