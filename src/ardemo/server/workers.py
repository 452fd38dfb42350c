"""Capture sessions in worker processes, so retarget + IK of many headsets use more than one core.

A streamed frame costs ~1 ms of pure-Python/numpy work (mink IK, retargeting), which threads
cannot run in parallel (the GIL). With ``ServeConfig.ik_processes = P > 0`` the server starts P
worker processes (``spawn``), each with its own :class:`~ardemo.dataset.Dataset` handle on the
same folder (the store is multi-process safe: each writer owns its files, the catalog is SQLite
in WAL mode). Every headset session lives in one worker (the least loaded when it connects);
the event loop sends it the parsed frames and gets :class:`~ardemo.capture.session.Feedback`
back. A worker handles each session's requests one at a time, in order, so every session's
frames stay in order; the slow ones (a take's start, stop or finalize, building or closing a
session) run on background threads so that they do not hold the other sessions' frames.

Wire between the event loop and a worker: a socket pair carrying ``multiprocessing.Connection``
frames (4-byte big-endian length + pickle). The worker uses the blocking ``Connection`` API; the
event loop reads and writes the same framing through asyncio streams, so it never blocks on a
busy worker.
"""

from __future__ import annotations

import asyncio
import collections
import itertools
import logging
import multiprocessing as mp
import os
import pickle
import socket
import struct
import threading
from concurrent.futures import ThreadPoolExecutor
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..capture.session import Feedback
from ..errors import ArdemoError
from .errors import CaptureFailed, ServerError, SessionLost
from .sessions import SessionSpec, freeze_heap, trim_memory

log = logging.getLogger("ardemo.server")

_HEADER = struct.Struct("!i")
READY = -1


@dataclass(frozen=True)
class SessionStatus:
    """What the event loop mirrors of a remote session after every call."""

    recording: bool
    episode: str | None
    calibration: Any  # hands.calibration.Calibration


WorkerDied = SessionLost
"""A worker process exited; its sessions are gone (their takes are recovered as incomplete)."""


def pack_feedback(fb: Feedback) -> tuple:
    """A Feedback as one bytes of its 25 numbers plus its flags: ~5x cheaper to pickle and
    unpickle than the dataclass with five arrays (~50 us a frame over both ends before)."""
    nums = np.concatenate(([fb.t, fb.pinch, fb.pos_error, fb.rot_error], fb.joints, fb.target_pos, fb.target_quat, fb.achieved_pos, fb.achieved_quat))
    return (nums.tobytes(), len(fb.joints), fb.gripper, fb.tracked, fb.reachable, fb.at_limit, fb.recording, fb.sample_index, fb.reason)


def unpack_feedback(packed: tuple) -> Feedback:
    """The Feedback :func:`pack_feedback` packed (its arrays are views of one float64 array)."""
    raw, nj, gripper, tracked, reachable, at_limit, recording, sample_index, reason = packed
    a = np.frombuffer(raw, dtype=np.float64).copy()
    j = 4 + nj
    return Feedback(
        t=float(a[0]), pinch=float(a[1]), pos_error=float(a[2]), rot_error=float(a[3]),
        joints=a[4:j], target_pos=a[j : j + 3], target_quat=a[j + 3 : j + 7], achieved_pos=a[j + 7 : j + 10], achieved_quat=a[j + 10 : j + 14],
        gripper=gripper, tracked=tracked, reachable=reachable, at_limit=at_limit, recording=recording, sample_index=sample_index, reason=reason,
    )


def _status(session: Any) -> SessionStatus:
    return SessionStatus(bool(session.recording), session.current_episode_id, session.calibration)


def _portable(exc: BaseException) -> BaseException:
    """The exception itself when it survives pickling (every ardemo error does), else a
    CaptureFailed naming it: the event loop re-raises the same type the worker raised."""
    if isinstance(exc, ArdemoError):
        try:
            pickle.loads(pickle.dumps(exc))
            return exc
        except Exception:  # noqa: BLE001 - an unpicklable attribute: keep class name and message
            pass
    return CaptureFailed(f"a capture worker failed: {type(exc).__name__}: {exc}")


SLOW_OPS = frozenset({"create", "start", "stop", "discard", "close"})
"""Worker operations that touch files or build models (a take's finalize reads its journal and
writes the episode file: ~0.2-0.4 s for a 10-minute take with hand joints; building a session
loads the robot model). They run on a background thread, so the other sessions of the worker go
on stepping meanwhile: run in the request loop, six takes stopped together held every other
headset of their worker for 1.4 s."""


class _Lanes:
    """Per-session order in a worker: a session's requests run one at a time and in order;
    its slow ones (:data:`SLOW_OPS`) and whatever that session sends after them run on a
    background thread (one lane per session while it is busy), the others' frames in the
    request loop. Replies are matched to requests by id, so they may leave out of order."""

    def __init__(self, execute: Any, threads: int = 2) -> None:
        self._execute = execute
        self._lock = threading.Lock()
        self._busy: dict[str, Any] = {}  # sid -> deque of requests still to run (the first one running)
        self._pool = ThreadPoolExecutor(max_workers=threads, thread_name_prefix="ardemo-take")

    def submit(self, msg: tuple) -> None:
        sid, op = msg[1], msg[2]
        with self._lock:
            queue = self._busy.get(sid)
            if queue is not None:  # behind the session's slow request
                queue.append(msg)
                return
            if op in SLOW_OPS:
                self._busy[sid] = collections.deque([msg])
                self._pool.submit(self._drain, sid)
                return
        self._execute(*msg)

    def _drain(self, sid: str) -> None:
        while True:
            with self._lock:
                msg = self._busy[sid][0]
            self._execute(*msg)
            with self._lock:
                queue = self._busy[sid]
                queue.popleft()
                if not queue:
                    del self._busy[sid]
                    return

    def close(self) -> None:
        """Wait for every lane to finish."""
        self._pool.shutdown(wait=True)


def worker_main(conn: Any, dataset: str) -> None:  # pragma: no cover - runs in a child process
    """The worker loop: build sessions, step frames and goals, control takes; answers each request
    with ``(req, True, result)`` or ``(req, False, exception)`` (the exception keeps its type).
    Slow requests run on background lanes (:class:`_Lanes`), so one take's finalize does not
    stall the other headsets of this worker."""
    from ..dataset import Dataset
    from .sessions import SessionFactory, guarded

    ds = Dataset.open_or_create(Path(dataset))
    factory = SessionFactory(ds)
    sessions: dict[str, Any] = {}
    send_lock = threading.Lock()

    def reply(req: int, ok: bool, out: Any) -> None:
        with send_lock:
            conn.send((req, ok, out))

    def execute(req: int, sid: str, op: str, args: tuple) -> None:
        try:
            if op == "create":
                s = factory.build(args[0])
                sessions[sid] = s
                out: Any = _status(s)
            else:
                s = sessions[sid]
                # A step changes neither the take nor the calibration: no status comes back
                # (pickling the Calibration cost ~0.1-0.3 ms a frame on both ends).
                if op == "step":
                    out = (pack_feedback(guarded(s.step, args[0])), None)
                elif op == "step_ee":
                    out = (pack_feedback(guarded(s.step_ee, *args)), None)
                elif op == "start":
                    out = (guarded(s.start_recording), _status(s))
                elif op == "stop":
                    out = (guarded(s.stop_recording, args[0]), _status(s))
                elif op == "discard":
                    out = (guarded(s.discard), _status(s))
                elif op == "set_calibration":
                    guarded(s.set_calibration, args[0])
                    out = (None, _status(s))
                elif op == "close":
                    sessions.pop(sid, None)
                    factory.release(s)
                    trim_memory()
                    out = (None, None)
                else:
                    raise ServerError(f"unknown worker operation {op!r}.")
        except Exception as exc:  # noqa: BLE001 - sent to the caller with its type; the worker goes on
            reply(req, False, _portable(exc))
            return
        reply(req, True, out)

    lanes = _Lanes(execute)
    freeze_heap()
    conn.send((READY, True, os.getpid()))
    try:
        while True:
            try:
                msg = conn.recv()
            except (EOFError, OSError):
                break
            if msg is None:
                break
            lanes.submit(msg)
    finally:
        lanes.close()
        for s in list(sessions.values()):
            try:
                s.close()  # an open take is kept, marked incomplete
            except Exception:  # noqa: BLE001
                pass
        ds.close()


class _Worker:
    def __init__(self, index: int, proc: Any, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self.index = index
        self.proc = proc
        self.reader = reader
        self.writer = writer
        self.sessions: set[str] = set()
        self.pending: dict[int, asyncio.Future] = {}
        self.task: asyncio.Task | None = None
        self.alive = True


class SessionWorkers:
    """P worker processes hosting capture sessions (see the module docstring)."""

    def __init__(self, n: int, dataset: Path) -> None:
        if n < 1:
            raise ServerError("SessionWorkers needs at least one process.")
        self.n = int(n)
        self.dataset = Path(dataset)
        self.workers: list[_Worker] = []
        self._ids = itertools.count()
        self.on_death: Any = None
        """Called with (lost session ids, the dead process) when a worker dies (on the event loop)."""

    async def start(self, timeout: float = 120.0) -> None:
        """Spawn the workers and wait until each has imported ardemo and opened the dataset."""
        ctx = mp.get_context("spawn")
        for i in range(self.n):
            parent, child = ctx.Pipe(duplex=True)
            proc = ctx.Process(target=worker_main, args=(child, str(self.dataset)), name=f"ardemo-capture-{i}", daemon=True)
            proc.start()
            child.close()
            sock = socket.socket(fileno=os.dup(parent.fileno()))
            parent.close()
            reader, writer = await asyncio.open_connection(sock=sock)
            self.workers.append(_Worker(i, proc, reader, writer))
        try:
            for w in self.workers:
                req, ok, _pid = await asyncio.wait_for(self._read(w), timeout)
                if req != READY or not ok:
                    raise ArdemoError(f"capture worker {w.index} did not start.")
        except asyncio.TimeoutError:
            await self.close()
            raise ArdemoError(f"the capture workers did not start within {timeout:g} s.") from None
        for w in self.workers:
            w.task = asyncio.create_task(self._reply_loop(w))

    async def _read(self, w: _Worker) -> Any:
        (n,) = _HEADER.unpack(await w.reader.readexactly(4))
        return pickle.loads(await w.reader.readexactly(n))

    async def _reply_loop(self, w: _Worker) -> None:
        try:
            while True:
                req, ok, payload = await self._read(w)
                fut = w.pending.pop(req, None)
                if fut is None or fut.done():
                    continue
                if ok:
                    fut.set_result(payload)
                else:
                    fut.set_exception(payload)
        except (asyncio.IncompleteReadError, ConnectionError, OSError):
            pass
        except asyncio.CancelledError:
            raise
        finally:
            self._dead(w)

    def _dead(self, w: _Worker) -> None:
        if not w.alive:
            return
        w.alive = False
        for fut in w.pending.values():
            if not fut.done():
                fut.set_exception(WorkerDied(f"capture worker {w.index} exited; its sessions were lost (takes are recovered as incomplete)."))
        w.pending.clear()
        lost = set(w.sessions)
        w.sessions.clear()
        if self.on_death is not None:
            self.on_death(lost, w.proc)

    @property
    def alive(self) -> bool:
        """Whether any worker is running."""
        return any(w.alive for w in self.workers)

    def assign(self) -> _Worker:
        """The live worker with the fewest sessions."""
        live = [w for w in self.workers if w.alive]
        if not live:
            raise WorkerDied("no capture worker is running.")
        return min(live, key=lambda w: len(w.sessions))

    async def call(self, w: _Worker, sid: str, op: str, *args: Any) -> Any:
        if not w.alive:
            raise WorkerDied(f"capture worker {w.index} is not running.")
        req = next(self._ids)
        fut = asyncio.get_running_loop().create_future()
        w.pending[req] = fut
        data = pickle.dumps((req, sid, op, args), protocol=pickle.HIGHEST_PROTOCOL)
        w.writer.write(_HEADER.pack(len(data)) + data)
        return await fut

    async def close(self, timeout: float = 20.0) -> None:
        """Ask each worker to finish (its sessions' open takes are finalized incomplete) and wait."""
        for w in self.workers:
            if w.alive:
                try:
                    data = pickle.dumps(None)
                    w.writer.write(_HEADER.pack(len(data)) + data)
                    await w.writer.drain()
                except (ConnectionError, OSError):
                    pass
        loop = asyncio.get_running_loop()
        for w in self.workers:
            await loop.run_in_executor(None, w.proc.join, timeout)
            if w.proc.is_alive():
                w.proc.terminate()
            if w.task is not None:
                w.task.cancel()
            try:
                w.writer.close()
            except Exception:  # noqa: BLE001
                pass
        self.workers.clear()


class RemoteSession:
    """A capture session living in a worker process, as the server's connections see it."""

    def __init__(self, workers: SessionWorkers, worker: _Worker, sid: str, status: SessionStatus) -> None:
        self._workers = workers
        self._worker = worker
        self.sid = sid
        self._status = status

    @classmethod
    async def open(cls, workers: SessionWorkers, sid: str, spec: SessionSpec) -> "RemoteSession":
        w = workers.assign()
        w.sessions.add(sid)  # before the await: a burst of connections spreads over the workers
        try:
            status = await workers.call(w, sid, "create", spec)
        except BaseException:
            w.sessions.discard(sid)
            raise
        return cls(workers, w, sid, status)

    @property
    def process(self) -> str:
        """Where the session's retarget + IK run: ``"worker N"`` (capture worker process N)."""
        return f"worker {self._worker.index}"

    @property
    def recording(self) -> bool:
        return self._status.recording

    @property
    def current_episode_id(self) -> str | None:
        return self._status.episode

    @property
    def calibration(self) -> Any:
        return self._status.calibration

    @property
    def worker_index(self) -> int:
        return self._worker.index

    async def _call(self, op: str, *args: Any) -> Any:
        out, status = await self._workers.call(self._worker, self.sid, op, *args)
        if status is not None:
            self._status = status
        return out

    async def step(self, frame: Any) -> Feedback:
        return unpack_feedback(await self._call("step", frame))

    async def step_ee(self, t: float, pos: Any, quat: Any, gripper: int | None = None) -> Feedback:
        return unpack_feedback(await self._call("step_ee", t, pos, quat, gripper, True))

    async def start_recording(self) -> str:
        return await self._call("start")

    async def stop_recording(self, complete: bool = True) -> str | None:
        return await self._call("stop", complete)

    async def discard(self) -> str | None:
        return await self._call("discard")

    async def set_calibration(self, calibration: Any) -> None:
        await self._call("set_calibration", calibration)

    async def close(self) -> None:
        if not self._worker.alive:
            return
        try:
            await self._call("close")
        finally:
            self._worker.sessions.discard(self.sid)
