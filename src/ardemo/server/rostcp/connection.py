"""One accepted ROS-TCP connection: reads frames, answers system commands, queues goals and
answers each one (a JointState to a subscriber, or a named ``__error``)."""

from __future__ import annotations

import asyncio
import collections
import json
import logging
import time
from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import numpy as np
from numpy.typing import NDArray

from ...errors import ArdemoError, ProtocolError
from ...robot.fetch import ARM_JOINTS
from ..protocol import MAX_POSITION_M
from .client import RosTcpClient
from .framing import encode_command, encode_frame, handshake_frame, read_frame
from .messages import JOINT_STATE, EEPoseGoalsMsg, ros1_name, rosbags_name

if TYPE_CHECKING:  # pragma: no cover
    from .server import RosTcpServer

log = logging.getLogger("ardemo.server.rostcp")


class _Close(Exception):
    """Internal: end this connection after sending ``reason`` as ``__error``."""

    def __init__(self, reason: str) -> None:
        super().__init__(reason)
        self.reason = reason


@dataclass
class _Goal:
    t: float
    pos: NDArray[np.float64]
    quat: NDArray[np.float64]
    number: int = 0


def goal_problem(pos: NDArray[np.float64], quat: NDArray[np.float64]) -> str:
    """Why a goal pose cannot be solved ("" when it can): non-finite values, a zero quaternion,
    or a position farther than 100 m (no arm reaches it; the IK would only chase it)."""
    if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
        return "has a non-finite position or orientation"
    if not np.linalg.norm(quat) > 1e-6:
        return "has a zero quaternion"
    if np.any(np.abs(pos) > MAX_POSITION_M):
        return f"is more than {MAX_POSITION_M:g} m from the goal frame"
    return ""


class _Connection:
    """State and tasks of one accepted connection."""

    def __init__(self, server: "RosTcpServer", info: RosTcpClient, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.server = server
        self.info = info
        self.reader = reader
        self.writer = writer
        self.inbox: collections.deque[tuple[str, Any]] = collections.deque()
        self.wake = asyncio.Event()
        self.queue_size = 10
        self.seq = 0
        self.warned: set[str] = set()
        self.dropped: list[int] = []
        """Numbers of goals dropped from a full queue, not yet reported."""
        self.worker: asyncio.Task | None = None
        self.reader_task: asyncio.Task | None = None
        self.task: asyncio.Task | None = None
        """The connection's handler task (cancelled by :meth:`RosTcpServer.disconnect`)."""

    # -- sending ---------------------------------------------------------------------------------
    async def send(self, frame: bytes) -> None:
        if self.writer.is_closing():
            return
        self.writer.write(frame)
        self.info.messages_out += 1
        timeout = self.server.idle_timeout
        if timeout is None:
            await self.writer.drain()
        else:
            try:
                async with asyncio.timeout(timeout):
                    await self.writer.drain()
            except TimeoutError:
                raise _Close(f"the client read nothing for {timeout:g} s; closing the connection.") from None

    async def send_error(self, text: str) -> None:
        self.info.last_error = text
        self.info.errors += 1
        log.warning("ROS-TCP %s: %s", self.info.peer, text)
        await self.send(encode_command("__error", {"text": text}))

    async def close_with_error(self, text: str) -> None:
        """Send ``__error``, half-close, and discard what the peer still sends (up to 0.5 s), so
        the error arrives before the close instead of being lost to a TCP reset."""
        try:
            await asyncio.wait_for(self.send_error(text), 1.0)
            if self.writer.can_write_eof():
                self.writer.write_eof()
            end = asyncio.get_running_loop().time() + 0.5
            while (left := end - asyncio.get_running_loop().time()) > 0:
                if not await asyncio.wait_for(self.reader.read(65536), left):
                    break
        except Exception:
            pass

    async def send_warn_once(self, key: str, text: str) -> None:
        if key not in self.warned:
            self.warned.add(key)
            await self.send(encode_command("__warn", {"text": text}))

    async def send_log(self, text: str) -> None:
        await self.send(encode_command("__log", {"text": text}))

    # -- reading -----------------------------------------------------------------------------------
    async def read(self) -> tuple[str, bytes]:
        s = self.server
        coro = read_frame(self.reader, s.max_dest_bytes, s.max_payload_bytes)
        try:
            if s.idle_timeout is None:
                return await coro
            # asyncio.timeout (not wait_for): no task per frame, and frames already buffered are
            # parsed without yielding, so a burst reaches the goal queue (and its drop policy) at once.
            async with asyncio.timeout(s.idle_timeout):
                return await coro
        except TimeoutError:
            raise _Close(f"no frame (not even a keepalive) for {s.idle_timeout:g} s; closing the connection.") from None
        except ProtocolError as exc:
            raise _Close(f"malformed frame: {exc} Closing the connection.") from None

    async def run(self) -> None:
        """Read frames until the peer leaves or breaks the protocol."""
        while True:
            dest, payload = await self.read()
            if dest == "":
                self.info.keepalives += 1  # keepalive: nothing to do (payload, if any, ignored)
                continue
            self.info.messages_in += 1
            if dest.startswith("__"):
                await self.command(dest, payload)
            else:
                await self.topic(dest, payload)

    def _json(self, command: str, payload: bytes) -> dict[str, Any]:
        try:
            body = json.loads(payload.decode("utf-8")) if payload else {}
        except (UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise _Close(f"malformed {command} command: the payload is not UTF-8 JSON ({exc}). Closing the connection.") from None
        if not isinstance(body, dict):
            raise _Close(f"malformed {command} command: the payload is not a JSON object. Closing the connection.")
        return body

    @staticmethod
    def _field(command: str, body: dict[str, Any], key: str) -> str:
        v = body.get(key)
        if not isinstance(v, str) or not v:
            raise _Close(f"malformed {command} command: '{key}' is missing or not a string. Closing the connection.")
        return v

    async def command(self, command: str, payload: bytes) -> None:
        info, topics = self.info, self.server.topics
        body = self._json(command, payload)
        if command in ("__subscribe", "__publish") and not _valid_type(body.get("message_name")):
            self._field(command, body, "topic")
            await self.send_error(f"{command}: '{str(body.get('message_name'))[:80]}' is not a ROS message type (package/Type); ignored.")
            return
        if command == "__subscribe":
            topic, mtype = self._field(command, body, "topic"), self._field(command, body, "message_name")
            want = topics.advertised().get(topic)
            if topic == topics.solutions and not _same_type(mtype, JOINT_STATE):
                await self.send_error(f"'{topic}' carries {JOINT_STATE}, not {mtype}; subscription refused.")
                return
            info.subscriptions[topic] = ros1_name(mtype) if want is None else want
        elif command == "__publish":
            topic, mtype = self._field(command, body, "topic"), self._field(command, body, "message_name")
            want = topics.consumed().get(topic)
            if want is not None and not _same_type(mtype, want):
                await self.send_error(f"'{topic}' takes {want}, not {mtype}; publisher not registered.")
                return
            info.publications[topic] = want or ros1_name(mtype)
            if topic == topics.goals:
                qs = body.get("queue_size", 10)
                self.queue_size = max(1, int(qs)) if isinstance(qs, (int, float)) and not isinstance(qs, bool) and qs >= 1 else 10
        elif command == "__topic_list":
            table = dict(topics.advertised())
            for t, ty in {**info.subscriptions, **info.publications}.items():
                table.setdefault(t, ty)
            names = sorted(table)
            await self.send(encode_command("__topic_list", {"topics": names, "types": [table[t] for t in names]}))
        elif command in ("__ros_service", "__unity_service"):
            topic = self._field(command, body, "topic")
            self._field(command, body, "message_name")
            info.services[topic] = "ros" if command == "__ros_service" else "unity"
        elif command == "__remove_subscriber":
            info.subscriptions.pop(self._field(command, body, "topic"), None)
        elif command == "__remove_publisher":
            info.publications.pop(self._field(command, body, "topic"), None)
        elif command == "__remove_ros_service":
            t = self._field(command, body, "topic")
            if info.services.get(t) == "ros":
                del info.services[t]
        elif command == "__remove_unity_service":
            t = self._field(command, body, "topic")
            if info.services.get(t) == "unity":
                del info.services[t]
        elif command == "__request":
            # The next frame is a request for a ROS service; ardemo offers none. Consume it so the
            # framing stays in step, and say so.
            srv_id = body.get("srv_id")
            dest, _ = await self.read()
            info.messages_in += 1
            await self.send_error(f"no ROS service '{dest}' on this endpoint (ardemo offers none); request {srv_id} not answered.")
        elif command == "__response":
            # The next frame would answer a request to a Unity service; ardemo never sends one.
            dest, _ = await self.read()
            info.messages_in += 1
            await self.send_warn_once("response", f"unexpected service response on '{dest}' ignored (ardemo sends no requests).")
        elif command == "__handshake":
            await self.send(handshake_frame())  # a client asking who we are: say it again
        else:
            await self.send_error(f"unknown system command '{command[:80]}'; ignored.")

    async def topic(self, topic: str, payload: bytes) -> None:
        info, topics, msgs = self.info, self.server.topics, self.server.messages
        if topic not in info.publications:
            await self.send_error(
                f"Not registered to publish topic '{topic[:200]}'! Valid publish topics are: {sorted(info.publications)}"
            )
            return
        if topic == topics.goals:
            try:
                goal: EEPoseGoalsMsg = msgs.decode_ee_pose_goals(payload)
            except ProtocolError as exc:
                raise _Close(f"malformed message on '{topic}': {exc} Closing the connection.") from None
            t = time.monotonic()
            info.goals += 1
            if not goal.poses:
                await self.send_error(f"goal {info.goals} on '{topic}' has no poses (ee_poses is empty); nothing to solve.")
                return
            if len(goal.poses) > 1:
                await self.send_warn_once("many", f"EEPoseGoals with {len(goal.poses)} poses: the Fetch has one arm, only the first is used.")
            p = goal.poses[0]
            problem = goal_problem(p.pos, p.quat)
            if problem:
                await self.send_error(f"goal {info.goals} on '{topic}' {problem}; not solved.")
                return
            pos, quat = self.server.converter.to_base(p.pos, p.quat / np.linalg.norm(p.quat))
            self._push("goal", _Goal(t, pos, quat, info.goals))
        elif topic == topics.gripper or topic == topics.record:
            try:
                value = msgs.decode_bool(payload)
            except ProtocolError as exc:
                raise _Close(f"malformed message on '{topic}': {exc} Closing the connection.") from None
            self._push("gripper" if topic == topics.gripper else "record", value)
        # other registered topics: published into ardemo's (absent) ROS graph, i.e. dropped.

    def _push(self, kind: str, item: Any) -> None:
        self.inbox.append((kind, item))
        if kind == "goal":
            n = sum(1 for k, _ in self.inbox if k == "goal")
            while n > self.queue_size:  # like a ROS publisher queue: drop the oldest goal
                for i, (k, g) in enumerate(self.inbox):
                    if k == "goal":
                        del self.inbox[i]
                        self.dropped.append(g.number)
                        break
                self.info.goals_dropped += 1
                n -= 1
        self.wake.set()

    async def report_dropped(self) -> None:
        """Name the goals dropped since the last report (one ``__warn`` per burst, not per goal)."""
        if not self.dropped:
            return
        nums, self.dropped = self.dropped, []
        which = f"goal {nums[0]}" if len(nums) == 1 else f"{len(nums)} goals ({nums[0]}..{nums[-1]})"
        await self.send(encode_command("__warn", {"text": (
            f"{which} dropped unanswered: goals arrived faster than the IK answers and the queue holds "
            f"{self.queue_size} (the publisher's queue_size); the newest goals are answered."
        )}))

    # -- the IK worker ------------------------------------------------------------------------------
    async def work(self) -> None:
        """Answer queued goals in order (and apply gripper/record changes between them)."""
        while True:
            while not self.inbox:
                self.wake.clear()
                await self.wake.wait()
            kind, item = self.inbox.popleft()
            try:
                if kind == "goal":
                    await self.solve(item)
                elif kind == "gripper":
                    self.info.gripper = 1 if item else 0
                elif kind == "record":
                    await self.record(bool(item))
            except ArdemoError as exc:  # e.g. CaptureFailed: the solver raised on this goal
                what = f"goal {item.number}" if kind == "goal" else f"{kind} message"
                await self.send_error(f"{what} failed: {exc}")
            await self.report_dropped()
            await asyncio.sleep(0)  # one item at a time: let the other connections and the web app run

    async def session(self) -> Any:
        """The connection's capture session, built at its first goal or record (a connection that
        only reads the handshake, or only keeps alive, costs no IK model)."""
        if self.info.session is None:
            self.info.session = await self.server.backend.open(self.info)
        return self.info.session

    async def solve(self, goal: _Goal) -> None:
        session = await self.session()
        fb = await session.step_ee(goal.t, goal.pos, goal.quat, self.info.gripper)
        self.info.last_feedback = fb
        if self.server.topics.solutions in self.info.subscriptions:
            self.seq += 1
            raw = self.server.messages.encode_joint_state(ARM_JOINTS, fb.joints, seq=self.seq, stamp=time.time())
            await self.send(encode_frame(self.server.topics.solutions, raw))

    async def record(self, start: bool) -> None:
        session = await self.session()
        if start:
            if session.recording:
                await self.send_warn_once("recording", "a take is already recording; start ignored.")
                return
            res = await self.server.backend.record(self.info, "start")
            await self.send_log(f"ardemo: recording episode {res['episode']}")
        else:
            if not session.recording:
                await self.send_log("ardemo: nothing was recording")
                return
            res = await self.server.backend.record(self.info, "stop")
            eid = res.get("last_episode")
            await self.send_log(f"ardemo: saved episode {eid}" if eid else "ardemo: the take was empty; nothing saved")


def _valid_type(name: object) -> bool:
    if not isinstance(name, str):
        return False
    try:
        rosbags_name(name)
    except ProtocolError:
        return False
    return True


def _same_type(a: str, b: str) -> bool:
    try:
        return rosbags_name(a) == rosbags_name(b)
    except ProtocolError:
        return False
