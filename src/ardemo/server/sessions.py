"""The one way the server builds capture sessions, and the async interface every transport uses.

:class:`SessionFactory` builds a :class:`~ardemo.capture.session.CaptureSession` for any source
(a WebXR headset, a Unity ROS-TCP client, the synthetic demonstrator) in this process or in a
worker process (``workers.py`` runs the same factory there). It keeps a small pool of idle IK
solvers: building one costs ~0.2 s and ~5 MiB of MuJoCo/mink state, and a server that builds and
drops one per connection leaves that memory to the C allocator's free lists (glibc keeps it:
RSS grew by ~5-18 MiB per closed connection). With the pool, a long-running server holds at most
``peak concurrent sessions + POOL_SIZE`` solvers; :func:`trim_memory` hands freed heap back to
the system after clients leave.

:class:`LocalSession` is the async interface (``step``, ``step_ee``, ``start_recording``,
``stop_recording``, ``discard``, ``set_calibration``, ``close``; ``recording``,
``current_episode_id``, ``calibration``); :class:`~ardemo.server.workers.RemoteSession` has the same
one for a session in a worker process. Whatever a capture step raises that is not an
:class:`~ardemo.errors.ArdemoError` (e.g. mink's ``NoSolutionFound``) becomes
:class:`~ardemo.server.errors.CaptureFailed`, which the transports answer as a documented error.
"""

from __future__ import annotations

import asyncio
import ctypes
import ctypes.util
import gc
import logging
import math
import threading
from collections.abc import Callable
from concurrent.futures import Executor
from dataclasses import dataclass
from typing import Any

import numpy as np

from ..capture.session import CaptureSession, Feedback
from ..dataset import Dataset
from ..errors import ArdemoError
from ..hands.calibration import Calibration
from ..hands.frame import HandFrame
from ..robot.ik import FetchIK
from .errors import CaptureFailed
from .stalls import watch_stalls

log = logging.getLogger("ardemo.server")

POOL_SIZE = 8
"""Idle IK solvers kept for the next session (each ~5 MiB)."""
LIVE_FLUSH_INTERVAL_S = 0.4
"""s: live takes flush (and fsync) their journal at least this often, so a crash or SIGKILL of
the server loses at most this much of a take (plus one flush, a few ms); see docs/protocol.md.
A flush costs CPU in the server process (~0.2 ms per frame more at 0.2 s than at the store's
default 1 s, measured at 60 Hz): 0.4 s keeps the loss well under 1 s at about half that cost."""
LIVE_VIEW_INTERVAL_S = math.inf
"""Live takes write no SWMR live view (``.h5.partial``): h5py holds the GIL through HDF5's
writes, and one that waits for the disk stalls every headset of the process. Measured with
``bench/live_load.py`` (16 headsets, 30 s runs, interleaved, the same machine): a live view every
2 s skipped 85-261 frames a run (p99 37-56 ms), none without (p99 11-15 ms). A dashboard reads a
take while it is recorded from its journal (``Dataset.read_recording``), which is at most
LIVE_FLUSH_INTERVAL_S behind."""


@dataclass(frozen=True)
class SessionSpec:
    """What a new session records as (picklable: it crosses to worker processes)."""

    task: str
    source: str  # webxr | ros-tcp | synthetic | import
    device: str = ""
    operator: str = ""
    calibration: Calibration | None = None
    scene: dict[str, Any] | None = None


def guarded(fn: Callable[..., Any], *args: Any) -> Any:
    """Call a capture method; a non-ardemo exception (a solver failure, a bug) becomes
    :class:`CaptureFailed` naming it, so a frame gets an error reply, never a dropped socket."""
    try:
        return fn(*args)
    except ArdemoError:
        raise
    except Exception as exc:  # noqa: BLE001 - converted to a typed error, logged with its traceback
        log.warning("capture step failed: %s: %s", type(exc).__name__, exc, exc_info=log.isEnabledFor(logging.DEBUG))
        raise CaptureFailed(f"the frame could not be processed ({type(exc).__name__}: {exc}).") from exc


class SessionFactory:
    """Builds capture sessions for one dataset, reusing idle IK solvers (thread-safe)."""

    def __init__(self, dataset: Dataset | None, flush_interval_s: float = LIVE_FLUSH_INTERVAL_S, pool_size: int = POOL_SIZE) -> None:
        self.dataset = dataset
        self.flush_interval_s = float(flush_interval_s)
        self.pool_size = int(pool_size)
        self._idle: list[FetchIK] = []
        self._lock = threading.Lock()
        self.built = 0
        """IK solvers built so far (the pool's misses)."""

    def _ik(self) -> FetchIK:
        with self._lock:
            if self._idle:
                ik = self._idle.pop()
                ik.reset()
                return ik
            self.built += 1
        return FetchIK()

    def build(self, spec: SessionSpec) -> CaptureSession:
        """A new CaptureSession (blocking: ~0.2 s when no idle solver is pooled)."""
        return CaptureSession(
            task=spec.task,
            source=spec.source,
            device=spec.device,
            operator=spec.operator,
            dataset=self.dataset,
            calibration=spec.calibration,
            scene=spec.scene,
            ik=self._ik(),
            flush_interval_s=self.flush_interval_s,
            live_view_interval_s=LIVE_VIEW_INTERVAL_S,
        )

    def release(self, session: CaptureSession) -> None:
        """Close a session (an open take is kept, marked incomplete) and pool its IK solver."""
        try:
            session.close()
        finally:
            with self._lock:
                if len(self._idle) < self.pool_size:
                    self._idle.append(session.ik)
            session.ik = None  # type: ignore[assignment]

    @property
    def idle(self) -> int:
        return len(self._idle)


def freeze_heap() -> None:
    """Move every object alive now (imported modules, MuJoCo models, the app) out of the cyclic
    garbage collector's reach (``gc.freeze``): a full collection of a server process scans ~10^5
    such objects, tens of milliseconds of a stalled event loop (measured 0.1-0.8 s on a loaded
    2-core machine), a frame-latency spike far above the 20 ms p99 goal. Called once a process
    is set up; objects created later are collected as usual."""
    gc.collect()
    gc.freeze()
    watch_stalls()


_libc: Any = None


def trim_memory() -> bool:
    """Return the C heap's free memory to the system (glibc ``malloc_trim``); False elsewhere."""
    global _libc
    if _libc is None:
        name = ctypes.util.find_library("c")
        try:
            lib = ctypes.CDLL(name) if name else None
            _libc = lib if lib is not None and hasattr(lib, "malloc_trim") else False
        except OSError:
            _libc = False
    if not _libc:
        return False
    _libc.malloc_trim(0)
    return True


class LocalSession:
    """A CaptureSession in this process behind the async interface every transport uses.

    ``inline=True``: streamed frames run on the event loop (a frame costs ~1 ms of Python/numpy
    that threads cannot run in parallel; a pool adds ~0.5 ms); the first frame (a cold IK solve,
    ~0.1 s) and all take control (file creation, finalization) run on ``executor``.
    ``inline=False``: everything on ``executor``. Each session's calls are answered in order.
    """

    def __init__(self, factory: SessionFactory, session: CaptureSession, executor: Executor | None, inline: bool = True) -> None:
        self._factory = factory
        self.session = session
        self._executor = executor
        self._inline = inline
        self._steps = 0

    @classmethod
    async def open(cls, factory: SessionFactory, spec: SessionSpec, executor: Executor | None, inline: bool = True) -> "LocalSession":
        s = await asyncio.get_running_loop().run_in_executor(executor, factory.build, spec)
        return cls(factory, s, executor, inline)

    async def _run(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._executor, guarded, fn, *args)

    @property
    def process(self) -> str:
        """Where the session's retarget + IK run: ``"server"`` (this process)."""
        return "server"

    @property
    def recording(self) -> bool:
        return self.session.recording

    @property
    def current_episode_id(self) -> str | None:
        return self.session.current_episode_id

    @property
    def calibration(self) -> Calibration:
        return self.session.calibration

    async def _step(self, fn: Callable[..., Feedback], *args: Any) -> Feedback:
        self._steps += 1
        if self._inline and self._steps > 1:
            return guarded(fn, *args)
        return await self._run(fn, *args)

    async def step(self, frame: HandFrame) -> Feedback:
        """Retarget + IK (+ record) one hand frame."""
        return await self._step(self.session.step, frame)

    async def step_ee(self, t: float, pos: np.ndarray, quat: np.ndarray, gripper: int | None = None) -> Feedback:
        """IK (+ record) one end-effector goal (grip site in base_link, w-first quaternion)."""
        return await self._step(self.session.step_ee, t, pos, quat, gripper, True)

    async def start_recording(self) -> str:
        return await self._run(self.session.start_recording)

    async def stop_recording(self, complete: bool = True) -> str | None:
        return await self._run(self.session.stop_recording, complete)

    async def discard(self) -> str | None:
        return await self._run(self.session.discard)

    async def set_calibration(self, calibration: Calibration) -> None:
        await self._run(self.session.set_calibration, calibration)

    async def close(self) -> None:
        """End the session (an open take is kept, marked incomplete); its IK goes to the pool."""
        if self.session.ik is None:
            return
        await asyncio.get_running_loop().run_in_executor(self._executor, self._factory.release, self.session)
