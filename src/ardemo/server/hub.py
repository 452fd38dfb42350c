"""Server state: the dataset, the calibration, the connected headsets and consoles.

One :class:`ServerState` per server process. Each headset connection owns one
:class:`~ardemo.capture.session.CaptureSession` (its own IK warm start and its own take), so two
headsets record into one dataset at once without touching each other's state. A connection
awaits each frame's answer before it reads its next message, which keeps every session's frames
in order. Streamed frames run on the event loop by default (see :meth:`LocalSession.step` for
why); the cold first IK solve of a session, session construction and all take control (file
creation, finalization) run on a small thread pool so they never hold up other sessions. With
``ServeConfig.ik_processes`` the sessions live in worker processes instead (``workers.py``).
"""

from __future__ import annotations

import asyncio
import logging
import secrets
import time
from collections import deque
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..capture.session import CaptureSession, Feedback
from ..dataset import Dataset
from ..errors import ArdemoError
from ..hands.calibration import Calibration, default_headset_calibration
from ..hands.frame import HandFrame
from ..robot.fetch import ARM_JOINTS, HOME_JOINTS
from ..robot.urdf import GRIP_LINK
from . import protocol as P
from .config import ServeConfig
from .review_api import take_finished

log = logging.getLogger("ardemo.server")

WARN_IK_ERROR = 0.01
"""m: the headset shows a warning above this IK residual (the session's reason says why)."""


def load_calibration(config: ServeConfig) -> Calibration:
    """The calibration file of the config, or the documented default headset alignment."""
    if config.calibration is not None:
        return Calibration.load(config.calibration)
    return default_headset_calibration()


def scene_json(scene: dict[str, Any] | None) -> dict[str, Any]:
    """Scene arrays (base frame, m; block_quat w-first) as JSON lists; ``block_quat`` is sent
    x, y, z, w like every quaternion on the wire."""
    out: dict[str, Any] = {}
    for k, v in (scene or {}).items():
        a = np.asarray(v, dtype=np.float64)
        if k.endswith("quat") and a.shape == (4,):
            a = np.concatenate([a[1:], a[:1]])  # w, x, y, z -> x, y, z, w (wire order)
        out[k] = a.tolist()
    return out


class Connection:
    """A WebSocket with a send lock (the reply path and the console pushes share it)."""

    def __init__(self, websocket: Any) -> None:
        self.websocket = websocket
        self._lock = asyncio.Lock()
        self.closed = False

    async def send(self, obj: dict[str, Any]) -> bool:
        """Send one message; False if the socket is gone (never raises for a closed peer)."""
        if self.closed:
            return False
        try:
            async with self._lock:
                await self.websocket.send_text(P.dumps(obj))
            return True
        except Exception:  # the peer went away mid-send
            self.closed = True
            return False

    async def close(self, code: int, reason: str = "") -> None:
        if self.closed:
            return
        self.closed = True
        try:
            await self.websocket.close(code=code, reason=reason.encode()[:120].decode(errors="ignore"))
        except Exception:
            pass


class LocalSession:
    """A CaptureSession in this process, behind the same async interface as
    :class:`~ardemo.server.workers.RemoteSession` (a session in a worker process)."""

    def __init__(self, state: "ServerState", session: CaptureSession) -> None:
        self._state = state
        self.session = session

    @property
    def recording(self) -> bool:
        return self.session.recording

    @property
    def current_episode_id(self) -> str | None:
        return self.session.current_episode_id

    @property
    def calibration(self) -> Calibration:
        return self.session.calibration

    async def step(self, frame: HandFrame, first: bool = False) -> Feedback:
        """``ik_workers=0`` (default): on the event loop, except a session's first frame, whose
        IK solves from scratch (~0.1 s) and goes to the pool so other sessions are not held up.
        A streamed frame costs ~1 ms of pure-Python/numpy work, which threads cannot run in
        parallel (the GIL) and which costs ~0.5 ms more per frame through a pool (measured with
        ``bench/live_load.py``). ``ik_workers=N``: every frame on the N-thread pool."""
        if self._state.inline and not first:
            return self.session.step(frame)
        return await self._state.run(self.session.step, frame)

    async def start_recording(self) -> str:
        return await self._state.run(self.session.start_recording)

    async def stop_recording(self, complete: bool = True) -> str | None:
        return await self._state.run(self.session.stop_recording, complete)

    async def discard(self) -> str | None:
        return await self._state.run(self.session.discard)

    async def set_calibration(self, calibration: Calibration) -> None:
        await self._state.run(self.session.set_calibration, calibration)

    async def close(self) -> None:
        await self._state.run(self.session.close)


@dataclass
class HeadsetClient:
    """One connected headset: its session, its link and its live statistics."""

    id: str
    device: str
    app: str
    session: Any  # LocalSession | workers.RemoteSession
    conn: Connection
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


class ServerState:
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
        self.headsets: dict[str, HeadsetClient] = {}
        self.consoles: set[Connection] = set()
        self.ros_server: Any = None
        self.workers: Any = None
        """workers.SessionWorkers when ``ik_processes > 0`` (set by the runner)."""
        self.started = time.time()
        self.episodes_version = 0
        self.takes: list[str] = []
        self.closed = False
        self._counter = 0

    # -- helpers ---------------------------------------------------------------------------------
    def authorized(self, token: str | None) -> bool:
        """Is a request carrying ``token`` allowed (always, when the run has no token)?"""
        if self.token is None:
            return True
        return token is not None and secrets.compare_digest(str(token), self.token)

    async def run(self, fn: Callable[..., Any], *args: Any) -> Any:
        """Run blocking work (IK, file writes) on the pool, off the event loop."""
        return await asyncio.get_running_loop().run_in_executor(self.executor, fn, *args)

    def new_id(self, prefix: str) -> str:
        self._counter += 1
        return f"{prefix}{self._counter}-{secrets.token_hex(2)}"

    def session_kwargs(self, device: str, source: str = "webxr") -> dict[str, Any]:
        """CaptureSession arguments of a new client (the dataset is added where it is built)."""
        return dict(
            task=self.config.task,
            source=source,
            device=device,
            operator=self.config.operator,
            calibration=self.calibration,
            scene=self.scene or None,
        )

    async def open_session(self, client_id: str, device: str) -> Any:
        """A capture session for one headset: in a worker process when the server has them,
        else in this process (built on the pool: the IK model takes ~0.2 s)."""
        kwargs = self.session_kwargs(device)
        if self.workers is not None:
            from .workers import RemoteSession

            return await RemoteSession.open(self.workers, client_id, **kwargs)
        session = await self.run(lambda: CaptureSession(dataset=self.dataset, **kwargs))
        return LocalSession(self, session)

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
            "scene": scene_json(self.scene),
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
    def feedback_json(self, client: HeadsetClient, seq: int, fb: Feedback, server_ms: float) -> dict[str, Any]:
        return {
            "type": "feedback",
            "seq": seq,
            "t": fb.t,
            "joints": [float(x) for x in fb.joints],
            "target": P.pose_json(fb.target_pos, fb.target_quat),
            "achieved": P.pose_json(fb.achieved_pos, fb.achieved_quat),
            "gripper": int(fb.gripper),
            "pinch": P.finite_or_none(fb.pinch),
            "tracked": bool(fb.tracked),
            "reachable": bool(fb.reachable),
            "warning": bool(fb.reason),
            "reason": fb.reason,
            "pos_error": float(fb.pos_error),
            "rot_error": float(fb.rot_error),
            "at_limit": bool(fb.at_limit),
            "recording": bool(fb.recording),
            "sample": fb.sample_index,
            "episode": client.session.current_episode_id,
            "server_ms": round(server_ms, 3),
        }

    async def handle_frame(self, client: HeadsetClient, msg: P.FrameMsg, t_recv: float) -> dict[str, Any]:
        """Retarget + IK (+ record) one frame through the client's session; returns the reply."""
        client.frames += 1
        client.last_seq = msg.seq
        client.recv_times.append(time.monotonic())
        if msg.rtt_ms is not None:
            client.rtt_ms = msg.rtt_ms
        client.last_frame_tracked = msg.frame.tracked
        if msg.frame.tracked:
            client.last_tracked = msg.frame
        fb = await client.session.step(msg.frame, first=client.frames == 1)
        client.last_feedback = fb
        ms = (time.perf_counter() - t_recv) * 1000.0
        client.server_ms = ms
        client.server_ms_avg = ms if not np.isfinite(client.server_ms_avg) else 0.9 * client.server_ms_avg + 0.1 * ms
        client.replies += 1
        return self.feedback_json(client, msg.seq, fb, ms)

    # -- record control ----------------------------------------------------------------------------
    async def _record(self, client: HeadsetClient, action: str) -> dict[str, Any]:
        s = client.session
        if action == "start":
            if s.recording:
                raise ArdemoError(f"a take is already recording ({s.current_episode_id}); stop it first.")
            eid = await s.start_recording()
            return {"recording": True, "episode": eid, "last_episode": client.last_episode}
        if action == "stop":
            if not s.recording:
                raise ArdemoError("no take is recording.")
            eid = await s.stop_recording(complete=True)
            return {"recording": False, "episode": None, "last_episode": eid, "saved": eid is not None, "complete": True}
        if action == "discard":
            if not s.recording:
                raise ArdemoError("no take is recording.")
            eid = await s.discard()
            return {"recording": False, "episode": None, "last_episode": eid, "saved": eid is not None, "complete": False}
        raise ArdemoError(f"unknown record action {action!r}.")

    async def record(self, client: HeadsetClient, action: str, by: str) -> dict[str, Any]:
        """Start / stop / discard the client's take; tells the headset; returns ``record_state``."""
        res = await self._record(client, action)
        eid = res.get("last_episode")
        if action in ("stop", "discard") and eid:
            take_finished(self, eid)  # quality flags + pre-reject rules, on the pool (review_api)
            client.last_episode = eid
            client.takes.append(eid)
            self.takes.append(eid)
            self.episodes_version += 1
        elif action == "start":
            self.episodes_version += 1
        out = {"type": "record_state", "session": client.id, "action": action, "by": by, **res}
        await client.conn.send(out)
        return out

    # -- calibration -----------------------------------------------------------------------------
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
            try:
                new = Calibration.from_matrix(msg.matrix, method="manual")
                await client.session.set_calibration(new)
            except ArdemoError as exc:
                raise P.ProtocolError(str(exc), code="calibration_error") from None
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
        B = pts[idx]

        try:
            new = Calibration.from_points(H, B)
            await client.session.set_calibration(new)
        except ArdemoError as exc:
            raise P.ProtocolError(str(exc), code="calibration_error") from None
        client.calib_points = {}
        return {
            "type": "calibration",
            "state": "solved",
            "n_points": new.n_points,
            "residual_rms": new.residual_rms,
            "residual_max": new.residual_max,
            "residuals": new.residuals.tolist(),
            "matrix": P.matrix_json(new.T_base_headset),
        }

    # -- registry / console ------------------------------------------------------------------------
    def add_headset(self, client: HeadsetClient) -> None:
        self.headsets[client.id] = client

    def remove_headset(self, client: HeadsetClient) -> None:
        self.headsets.pop(client.id, None)

    def find_headset(self, session_id: str | None) -> HeadsetClient:
        """The headset ``session_id``, or the only connected one when None."""
        if session_id is None:
            if len(self.headsets) == 1:
                return next(iter(self.headsets.values()))
            if not self.headsets:
                raise ArdemoError("no headset is connected.")
            raise ArdemoError(f"{len(self.headsets)} headsets are connected; name the session to control.")
        client = self.headsets.get(session_id)
        if client is None:
            raise ArdemoError(f"no connected headset has session id {session_id!r}.")
        return client

    def _live(self, client: HeadsetClient) -> dict[str, Any] | None:
        fb = client.last_feedback
        if fb is None:
            return None
        cal = client.session.calibration
        hand = None
        if client.last_frame_tracked and client.last_tracked is not None:
            hand = np.round(cal.apply_points(client.last_tracked.positions), 4).tolist()
        return {
            "joints": [float(x) for x in fb.joints],
            "target": P.pose_json(fb.target_pos, fb.target_quat),
            "achieved": P.pose_json(fb.achieved_pos, fb.achieved_quat),
            "gripper": int(fb.gripper),
            "hand": hand,
        }

    def ros_clients(self) -> list[Any]:
        if self.ros_server is None:
            return []
        out = []
        for c in list(getattr(self.ros_server, "clients", []) or []):
            if hasattr(c, "to_json"):
                out.append(c.to_json())
            elif isinstance(c, (str, dict)):
                out.append(c)
            else:
                out.append({"peer": str(getattr(c, "peer", c))})
        return out

    def snapshot(self) -> dict[str, Any]:
        """Session state for the operator console and ``GET /api/state``."""
        now = time.monotonic()
        heads = []
        for c in list(self.headsets.values()):
            fb = c.last_feedback
            s = c.session
            heads.append(
                {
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
                    "rtt_ms": c.rtt_ms,
                    "pos_error": None if fb is None else float(fb.pos_error),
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
            )
        ros_port = getattr(self.ros_server, "port", None) if self.ros_server is not None else None
        return {
            "type": "state",
            "task": self.config.task,
            "operator": self.config.operator,
            "dataset": str(self.config.dataset),
            "uptime_s": round(time.time() - self.started, 1),
            "episodes_version": self.episodes_version,
            "headsets": heads,
            "consoles": len(self.consoles),
            "ros_port": ros_port,
            "ros_clients": self.ros_clients(),
            "scene": scene_json(self.scene),
            "robot": self.robot_json(),
        }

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
                    "duration_s": float(get("duration_s", 0.0) or 0.0),
                    "complete": bool(get("complete", False)),
                    "created": get("created", ""),
                    "recording": bool(get("recording", False)),
                }
            )
        out.sort(key=lambda e: (e["created"] or "", e["id"] or ""), reverse=True)
        return out

    async def end_session(self, client: HeadsetClient) -> str | None:
        """A headset left: keep its open take, finalized and marked incomplete; returns its id."""
        self.remove_headset(client)

        s = client.session
        eid = None
        try:
            if s.recording:
                eid = await s.stop_recording(complete=False)
            await s.close()
        except ArdemoError as exc:  # e.g. its worker died: the take is recovered from its journal
            log.warning("closing session %s: %s", client.id, exc)
        if eid:
            client.takes.append(eid)
            client.last_episode = eid
            self.takes.append(eid)
            self.episodes_version += 1
        return eid

    async def close_all(self) -> list[str]:
        """Finalize every open take (marked incomplete); returns the ids saved."""
        saved: list[str] = []
        for c in list(self.headsets.values()):
            eid = await self.end_session(c)
            if eid:
                saved.append(eid)
        self.closed = True
        return saved

    def shutdown_executor(self) -> None:
        self.executor.shutdown(wait=True)

