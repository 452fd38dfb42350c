"""Recording one episode incrementally, crash-safely: :class:`EpisodeWriter`.

Why not just append to the episode's HDF5 file? HDF5 is not crash-safe: a writer killed in the
middle of a metadata update can leave a file that no longer opens, and the samples in it are lost.
So an episode being recorded lives in three files in ``episodes/``:

``.<id>.journal`` — the durable record (see :mod:`ardemo.dataset.journal`)
    Append-only, CRC-checked records: the metadata first, then one record of samples per flush.
    The writer holds an exclusive ``flock`` on it for as long as it lives; the kernel drops that
    lock when the process dies (SIGKILL included), which is how ``recover()`` tells a dead
    writer's journal from a live one, in this process or another. It is fsynced on every flush.
``.<id>.h5.partial`` — a live view
    An HDF5 file in SWMR mode (``libver='latest'``) with chunked, resizable datasets that get the
    same chunks right after the journal, so a dashboard can read the episode while it is recorded
    (``h5py.File(p, 'r', swmr=True)``). It is also recover()'s fallback if a journal is unusable.
``<id>.h5`` — the final file
    Written by ``finalize()`` from the journal to a hidden temporary name, fsynced and
    ``os.replace``d onto its final name (then the directory is fsynced), so a final file is
    either absent or whole. Only then are the journal and live view deleted.

Samples are buffered in memory (``append`` only copies values into preallocated arrays; no file
is touched). The periodic flush runs on the writer's own flusher thread, never in the caller's:
``flush_interval_s`` (1 s) after the previous flush it cuts the buffer off (a swap of buffers
under the writer's lock, microseconds) and then writes it to the journal, fsyncs it and updates
the live view without holding that lock, so an ``append`` on a server's event loop never waits
for the disk (the flush with its fsync takes several milliseconds). A full buffer is cut off by
``append`` and handed to the same thread; only when the disk falls several buffers behind does
``append`` write them itself (back-pressure). ``flush()``, ``extend()`` and ``finalize()`` write
synchronously: when they return, everything appended before is durable. Chunks reach the journal
in the order they were appended (one I/O lock; a chunk is cut while holding the writer's lock and
written in cut order). A writer killed at any moment therefore loses at most about the last
``flush_interval_s`` of samples (plus the few milliseconds a flush takes); ``Dataset.recover()``
(run by ``Dataset.open``) turns its journal into ``<id>.h5`` marked ``complete=False``.
``finalize()`` first appends an END record (with the ``complete`` it was asked for), so a writer
killed while finalizing is recovered with every sample and the completeness it asked for.

The live view costs most of a flush (~2.7 ms of CPU for nine resizes, writes and an HDF5 flush,
against ~0.5 ms for the journal record): ``live_view_interval_s`` (default: the flush interval)
lets the periodic flushes update it less often than the journal; ``flush()``, ``extend()`` and
``finalize()`` always bring it up to date. ``math.inf`` writes no live view at all, which is what
the live server does: h5py holds the GIL through HDF5's writes, so a write that waits for the disk
stalls every headset of the process (16 headsets, 30 s runs: 85-261 frames skipped with the live
view every 2 s, none without). Such a take is read while it is recorded from its journal
(``Dataset.read_recording``), which is never more than ``flush_interval_s`` behind.
"""

from __future__ import annotations

import collections
import fcntl
import math
import os
import threading
import time as _time
from collections.abc import Callable
from pathlib import Path
from typing import Any

import h5py
import numpy as np

from ardemo.errors import DatasetError

from . import journal as jr
from .catalog import Catalog
from .episode_file import (
    _cast,
    check_episode,
    check_scene,
    fsync_dir,
    meta_from_json,
    meta_to_attrs,
    meta_to_json,
    write_checked_episode_file,
)
from .schema import HAND_WIDTH, SAMPLE_ARRAYS, SCHEMA, Episode, EpisodeMeta

JOURNAL_SUFFIX = ".journal"
INIT_SUFFIX = ".journal.init"
PARTIAL_SUFFIX = ".h5.partial"
_BUFFER_ROWS = 512
_MAX_PENDING = 4  # cut-off buffers waiting for the flusher before append() writes them itself


def final_path(episodes_dir: Path, episode_id: str) -> Path:
    """``episodes/<id>.h5``."""
    return episodes_dir / f"{episode_id}.h5"


def journal_path(episodes_dir: Path, episode_id: str) -> Path:
    """``episodes/.<id>.journal``."""
    return episodes_dir / f".{episode_id}{JOURNAL_SUFFIX}"


def init_path(episodes_dir: Path, episode_id: str) -> Path:
    """``episodes/.<id>.journal.init``: a journal before its first record is durable."""
    return episodes_dir / f".{episode_id}{INIT_SUFFIX}"


def partial_path(episodes_dir: Path, episode_id: str) -> Path:
    """``episodes/.<id>.h5.partial``: the SWMR live view."""
    return episodes_dir / f".{episode_id}{PARTIAL_SUFFIX}"


def _chunk_rows(shape: tuple[int, ...], dtype: np.dtype) -> int:
    row = dtype.itemsize * int(np.prod(shape, dtype=np.int64))
    return max(64, min(4096, (1 << 16) // max(row, 1)))


class EpisodeWriter:
    """Appends the samples of one episode as they are recorded. Made by ``Dataset.begin_episode``.

    Not for use from several threads at once for the same episode beyond what a lock makes safe
    (every method takes the writer's lock); different writers are independent.

    Locks: ``_lock`` guards the buffer and the writer's state and is held only briefly by
    ``append``; ``_io_lock`` serialises the journal and live-view writes. Order: ``_lock`` may be
    held while taking ``_io_lock`` (synchronous flushes), never the other way round (the flusher
    thread writes holding ``_io_lock`` only).
    """

    def __init__(
        self,
        episodes_dir: Path,
        catalog: Catalog,
        meta: EpisodeMeta,
        hand_joints: int | None = None,
        scene: dict[str, np.ndarray] | None = None,
        flush_interval_s: float = 1.0,
        on_close: Callable[[EpisodeWriter], None] | None = None,
        live_view_interval_s: float | None = None,
    ) -> None:
        self.id: str = meta.id
        self.meta = EpisodeMeta(**{**meta.__dict__})
        self.hand_joints = hand_joints
        self.flush_interval_s = float(flush_interval_s)
        self.live_view_interval_s = self.flush_interval_s if live_view_interval_s is None else float(live_view_interval_s)
        """s: the periodic flushes update the live view at most this often (the journal every time);
        ``math.inf``: no live view file at all (readers use ``Dataset.read_recording``)."""
        self.live_view_error: str | None = None
        """Why the SWMR live view was dropped (recording goes on from the journal), or None."""
        self._dir = episodes_dir
        self._catalog = catalog
        self._on_close = on_close
        self._lock = threading.RLock()
        self._cond = threading.Condition(self._lock)
        self._io_lock = threading.Lock()
        self._state = "open"  # open -> finalizing -> closed
        self._bg_error: BaseException | None = None
        self._last_t = -math.inf
        self._n_flushed = 0  # samples in the journal (durable once _needs_sync is False)
        self._needs_sync = False  # a journal record was written but its fsync failed
        self._n_total = 0  # samples appended (journal + cut-off chunks + buffer)
        self._n_buf = 0
        self._last_flush = _time.monotonic()  # when the buffer was last cut off
        # cut-off chunks waiting to be written, in order: (arrays, rows, buffer to reuse or None)
        self._pending: collections.deque[tuple[dict[str, np.ndarray], int, dict[str, np.ndarray] | None]] = collections.deque()
        self._free: list[dict[str, np.ndarray]] = []
        self._live_behind: list[dict[str, np.ndarray]] = []  # chunks in the journal, not yet in the live view
        self._live_at = _time.monotonic()  # when the live view was last written
        self._truth: dict[str, np.ndarray] = {}
        specs = dict(SAMPLE_ARRAYS)
        if hand_joints is not None:
            specs["hand"] = (np.dtype(np.float32), (int(hand_joints), HAND_WIDTH))
        self._specs = specs
        self._buf = self._new_buffer()
        self._nan_hand = (
            np.full((int(hand_joints), HAND_WIDTH), np.nan, dtype=np.float32) if hand_joints is not None else None
        )
        self._jpath = journal_path(episodes_dir, self.id)
        self._ppath = partial_path(episodes_dir, self.id)
        self._journal = self._create_journal(scene or {})
        self._h5: h5py.File | None = None
        try:
            if math.isfinite(self.live_view_interval_s):
                self._h5 = self._create_live_view()
            catalog.begin(self.meta)
        except BaseException:
            self._close_h5()
            self._ppath.unlink(missing_ok=True)
            self._jpath.unlink(missing_ok=True)
            self._journal.close()
            raise
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._autoflush, name=f"ardemo-flush-{self.id}", daemon=True)
        self._thread.start()

    # ------------------------------------------------------------------ set-up

    def _new_buffer(self) -> dict[str, np.ndarray]:
        return {k: np.empty((_BUFFER_ROWS, *shape), dtype=dt) for k, (dt, shape) in self._specs.items()}

    def _create_journal(self, scene: dict[str, np.ndarray]) -> jr.JournalWriter:
        init = init_path(self._dir, self.id)
        try:
            fd = os.open(init, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_CLOEXEC, 0o644)
        except FileExistsError:
            raise DatasetError(f"episode {self.id} is already being recorded in {self._dir.parent}") from None
        except OSError as e:
            raise DatasetError(f"could not create {init}: {e.strerror or e}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            w = jr.JournalWriter(fd, self._jpath)
            w.append(jr.KIND_BEGIN, {"meta": meta_to_json(self.meta), "hand_joints": self.hand_joints, "schema": SCHEMA}, {})
            if scene:
                w.append(jr.KIND_SCENE, {}, scene)
            w.sync()
            # Publish under the final journal name only now that it is locked and holds its
            # metadata; link() (unlike rename) refuses to replace an existing journal.
            os.link(init, self._jpath)
            os.unlink(init)
            fsync_dir(self._dir)
        except FileExistsError:
            os.close(fd)
            init.unlink(missing_ok=True)
            raise DatasetError(f"episode {self.id} is already being recorded in {self._dir.parent}") from None
        except BaseException:
            os.close(fd)
            init.unlink(missing_ok=True)
            raise
        return w

    def _create_live_view(self) -> h5py.File:
        try:
            f = h5py.File(self._ppath, "w", libver="latest")
            for k, (dt, shape) in self._specs.items():
                f.create_dataset(k, shape=(0, *shape), maxshape=(None, *shape), chunks=(_chunk_rows(shape, dt), *shape), dtype=dt)
            live = EpisodeMeta(**{**self.meta.__dict__})
            live.complete = False
            for k, v in meta_to_attrs(live).items():
                f.attrs[k] = v
            f.swmr_mode = True
            return f
        except Exception as e:
            raise DatasetError(f"could not create {self._ppath}: {e}") from None

    # ------------------------------------------------------------------ recording

    @property
    def n_samples(self) -> int:
        """Samples appended so far (flushed or still buffered)."""
        return self._n_total

    def append(
        self,
        t: float,
        ee_pos: Any,
        ee_quat: Any,
        joints: Any,
        gripper: int,
        pinch: float,
        tracked: bool,
        ik_error: float,
        hand: Any = None,
    ) -> None:
        """Add one sample. ``t``: seconds since the episode start, > the previous sample's;
        ``ee_pos`` (3,) m and ``ee_quat`` (4,) w,x,y,z in the robot base frame; ``joints`` (7,) rad;
        ``gripper`` 1 closed / 0 open; ``pinch`` m (NaN if unknown); ``ik_error`` m; ``hand`` (J,7)
        headset-frame joints or None (stored as NaN when the episode has a /hand)."""
        with self._lock:
            self._check_open()
            t = float(t)
            if not t > self._last_t:
                raise DatasetError(
                    f"episode {self.id}: sample time {t!r} s is not after the previous sample's {self._last_t!r} s"
                )
            if not math.isfinite(t):
                raise DatasetError(f"episode {self.id}: sample time {t!r} is not finite")
            g = int(gripper)
            if g not in (0, 1) or g != gripper:
                raise DatasetError(f"episode {self.id}: gripper must be 0 (open) or 1 (closed), got {gripper!r}")
            try:
                pinch_v, ik_v = float(pinch), float(ik_error)
            except (TypeError, ValueError):
                raise DatasetError(f"episode {self.id}: pinch and ik_error must be numbers (metres)") from None
            i = self._n_buf
            b = self._buf
            b["ee_pos"][i] = self._vec(ee_pos, (3,), "ee_pos")
            b["ee_quat"][i] = self._vec(ee_quat, (4,), "ee_quat")
            b["joints"][i] = self._vec(joints, b["joints"].shape[1:], "joints")
            if self._nan_hand is not None:
                b["hand"][i] = self._nan_hand if hand is None else self._vec(hand, self._nan_hand.shape, "hand")
            elif hand is not None:
                raise DatasetError(
                    f"episode {self.id}: a hand sample was given but the episode was begun without hand_joints"
                )
            b["time"][i] = t
            b["gripper"][i] = g
            b["pinch"][i] = pinch_v
            b["tracked"][i] = bool(tracked)
            b["ik_error"][i] = ik_v
            self._last_t = t
            self._n_buf = i + 1
            self._n_total += 1
            if self._n_buf == _BUFFER_ROWS:
                self._cut_locked()
                if len(self._pending) > _MAX_PENDING:  # the disk is behind: write them here
                    self._drain()
                else:
                    self._cond.notify_all()
            elif not self._thread.is_alive() and _time.monotonic() - self._last_flush >= self.flush_interval_s:
                self._flush_locked()  # no flusher thread (it cannot start, or died): flush here

    def _vec(self, v: Any, shape: tuple[int, ...], name: str) -> np.ndarray:
        try:
            a = np.asarray(v, dtype=np.float64 if name != "hand" else np.float32)
        except (TypeError, ValueError):
            raise DatasetError(f"episode {self.id}: {name} is not an array of numbers") from None
        if a.shape != shape:
            raise DatasetError(f"episode {self.id}: {name} has shape {a.shape}; expected {shape}")
        return a

    def extend(self, **arrays: Any) -> None:
        """Add many samples at once: the keyword names of :meth:`append` (``t`` or ``time``), each
        with leading axis N. Validated as a whole before anything is written."""
        with self._lock:
            self._check_open()
            if "t" in arrays:
                if "time" in arrays:
                    raise DatasetError(f"episode {self.id}: give t or time to extend(), not both")
                arrays["time"] = arrays.pop("t")
            unknown = set(arrays) - set(SAMPLE_ARRAYS) - {"hand"}
            if unknown:
                raise DatasetError(f"episode {self.id}: extend() got unknown arrays {', '.join(sorted(unknown))}")
            missing = set(SAMPLE_ARRAYS) - set(arrays)
            if missing:
                raise DatasetError(f"episode {self.id}: extend() is missing {', '.join(sorted(missing))}")
            if "hand" in arrays and arrays["hand"] is not None and self._nan_hand is None:
                raise DatasetError(f"episode {self.id}: hand samples were given but the episode was begun without hand_joints")
            tt = np.asarray(arrays["time"])
            if tt.ndim != 1:
                raise DatasetError(f"episode {self.id}: time must be 1-D, got shape {tt.shape}")
            n = tt.shape[0]
            if n == 0:
                return
            out: dict[str, np.ndarray] = {}
            for k, (dt, shape) in self._specs.items():
                if k == "hand" and arrays.get("hand") is None:
                    out[k] = np.full((n, *shape), np.nan, dtype=dt)
                    continue
                a = np.asarray(arrays[k])
                if a.shape != (n, *shape):
                    raise DatasetError(f"episode {self.id}: {k} has shape {a.shape}; expected {(n, *shape)}")
                out[k] = _cast(a, dt, f"episode {self.id}: {k}")
            t = out["time"]
            if not np.all(np.isfinite(t)) or not t[0] > self._last_t or (n > 1 and not np.all(np.diff(t) > 0)):
                raise DatasetError(f"episode {self.id}: time must be finite, strictly increasing and after {self._last_t!r} s")
            if np.any(out["gripper"] > 1):
                raise DatasetError(f"episode {self.id}: gripper must be 0 (open) or 1 (closed)")
            self._cut_locked()
            self._pending.append((out, n, None))
            self._n_total += n
            self._last_t = float(t[-1])
            self._drain()

    def set_truth(self, ee_pos: Any = None, event_time: Any = None, event_kind: Any = None) -> None:
        """Ground truth of a synthetic episode: ``ee_pos`` (N,3) m, noise-free EE path at the sample
        times; ``event_time`` (E,) s and ``event_kind`` (E,) uint8 of the true key events. Arguments
        left None keep earlier values."""
        with self._lock:
            self._check_open()
            new: dict[str, np.ndarray] = {}
            where = f"episode {self.id}: truth"
            if ee_pos is not None:
                a = _cast(np.asarray(ee_pos), np.dtype(np.float64), f"{where} ee_pos")
                if a.ndim != 2 or a.shape[1] != 3:
                    raise DatasetError(f"{where} ee_pos has shape {a.shape}; expected (N, 3)")
                new["ee_pos"] = a
            if event_time is not None:
                new["event_time"] = _cast(np.asarray(event_time).reshape(-1), np.dtype(np.float64), f"{where} event_time")
            if event_kind is not None:
                new["event_kind"] = _cast(np.asarray(event_kind).reshape(-1), np.dtype(np.uint8), f"{where} event_kind")
            if "event_time" in new and "event_kind" in new and new["event_time"].shape != new["event_kind"].shape:
                raise DatasetError(f"{where} event_time and event_kind differ in length")
            if new:
                with self._io_lock:
                    self._journal.append(jr.KIND_TRUTH, {}, new)
                    self._journal.sync()
                self._truth.update(new)

    def set_scene(self, scene: dict[str, Any]) -> None:
        """Add or replace /scene entries (block_pos, block_quat, goal_pos, waypoints; robot base frame)."""
        with self._lock:
            self._check_open()
            checked = check_scene(scene, f"episode {self.id}")
            if checked:
                with self._io_lock:
                    self._journal.append(jr.KIND_SCENE, {}, checked)
                    self._journal.sync()

    def flush(self) -> None:
        """Write the buffered samples to the journal (fsynced) and the live view now."""
        with self._lock:
            self._check_open()
            self._flush_locked()

    # ------------------------------------------------------------------ finishing

    def finalize(self, complete: bool = True) -> str:
        """Write ``episodes/<id>.h5`` atomically, update the catalog, drop the journal; return the id.

        ``complete=False`` keeps the data but marks the episode incomplete (an aborted take).
        """
        with self._lock:
            self._check_open()
            self._flush_locked()
            self._check_truth()
            self._state = "finalizing"
            self._stop.set()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join()
        with self._lock, self._io_lock:
            try:
                self._close_h5()
                # From here on a crash still ends as the episode asked for: recover() sees the
                # END record and keeps ``complete`` (all samples are already in the journal).
                self._journal.append(jr.KIND_END, {"complete": bool(complete)}, {})
                self._journal.sync()
                records, _ = jr.read_journal(self._jpath)
                ep = episode_from_records(records, str(self._jpath))
                if len(ep) != self._n_flushed:
                    raise DatasetError(f"{self._jpath} holds {len(ep)} samples, expected {self._n_flushed}")
                fp = final_path(self._dir, self.id)
                write_checked_episode_file(fp, check_episode(ep, str(fp)))
                st = fp.stat()
                self._catalog.put(ep.meta, len(ep), ep.duration, st.st_size, st.st_mtime_ns)
                self._ppath.unlink(missing_ok=True)
                self._jpath.unlink(missing_ok=True)
                fsync_dir(self._dir)
            finally:
                self._release()
        return self.id

    def _check_truth(self) -> None:
        n = self._n_flushed
        tp = self._truth.get("ee_pos")
        if tp is not None and tp.shape[0] != n:
            raise DatasetError(f"episode {self.id}: truth ee_pos has {tp.shape[0]} rows but the episode has {n} samples")
        if ("event_time" in self._truth) != ("event_kind" in self._truth) or (
            "event_time" in self._truth and self._truth["event_time"].shape != self._truth["event_kind"].shape
        ):
            raise DatasetError(f"episode {self.id}: truth event_time and event_kind must be set together with the same length")

    def abandon(self) -> None:
        """Stop recording without writing the final file: the journal stays and the next
        ``recover()`` turns it into an incomplete episode."""
        with self._lock:
            if self._state == "closed":
                return
            try:
                self._flush_locked()
            except DatasetError:
                pass
            self._state = "finalizing"
            self._stop.set()
            self._cond.notify_all()
        if threading.current_thread() is not self._thread:
            self._thread.join()
        with self._lock, self._io_lock:
            self._release()

    def _release(self) -> None:
        self._close_h5()
        self._journal.close()  # releases the journal lock
        self._state = "closed"
        if self._on_close is not None:
            self._on_close(self)

    def __enter__(self) -> EpisodeWriter:
        return self

    def __exit__(self, exc_type: Any, exc: Any, tb: Any) -> None:
        """Normal exit: finalize(complete=True). Exception: finalize(complete=False), re-raise."""
        if self._state == "closed":
            return
        try:
            self.finalize(complete=exc_type is None)
        except Exception:
            self.abandon()
            if exc_type is None:
                raise

    # ------------------------------------------------------------------ internals

    def _check_open(self) -> None:
        if self._bg_error is not None:
            e, self._bg_error = self._bg_error, None
            raise DatasetError(f"episode {self.id}: a background flush failed: {e}")
        if self._state != "open":
            raise DatasetError(f"episode {self.id} was already finalized")

    def _cut_locked(self) -> None:
        """Hand the buffered samples to the write queue and start an empty buffer (holding _lock)."""
        n = self._n_buf
        if n:
            full = self._buf
            self._pending.append(({k: b[:n] for k, b in full.items()}, n, full))
            self._buf = self._free.pop() if self._free else self._new_buffer()
            self._n_buf = 0
        self._last_flush = _time.monotonic()

    def _flush_locked(self) -> None:
        """Everything appended so far into the journal (fsynced) before returning (holding _lock)."""
        self._cut_locked()
        self._drain()

    def _drain(self, live_view_due: bool = True) -> None:
        """Write the queued chunks in order: one journal record and one fsync for all of them,
        then the live view (with ``live_view_due=False``, the flusher's periodic drains, only once
        ``live_view_interval_s`` has passed since its last update). A chunk leaves the queue once
        its record is in the journal; a failed fsync is retried first thing by the next drain (the
        record is not written twice)."""
        with self._io_lock:
            if self._needs_sync:
                self._journal.sync()
                self._needs_sync = False
            k = len(self._pending)
            if k == 0:
                return
            chunks = [self._pending[i] for i in range(k)]
            n = sum(c[1] for c in chunks)
            arrays = chunks[0][0] if k == 1 else {name: np.concatenate([c[0][name] for c in chunks]) for name in chunks[0][0]}
            self._journal.append(jr.KIND_SAMPLES, {"n": n}, arrays)  # on failure nothing is written
            self._n_flushed += n
            self._needs_sync = True
            if self._h5 is not None:
                if k == 1:  # a view of a buffer that is reused below: the live view may need it later
                    arrays = {name: a.copy() for name, a in arrays.items()} if not live_view_due else arrays
                self._live_behind.append(arrays)
                if live_view_due or _time.monotonic() - self._live_at >= self.live_view_interval_s:
                    self._update_live_view()
            for _ in range(k):
                _, _, buf = self._pending.popleft()
                if buf is not None and len(self._free) < 2:
                    self._free.append(buf)
            self._journal.sync()
            self._needs_sync = False

    def _update_live_view(self) -> None:
        """Write the chunks the live view is behind by (holding _io_lock)."""
        chunks, self._live_behind = self._live_behind, []
        self._live_at = _time.monotonic()
        if chunks:
            arrays = chunks[0] if len(chunks) == 1 else {name: np.concatenate([c[name] for c in chunks]) for name in chunks[0]}
            self._write_live_view(arrays, len(next(iter(arrays.values()))))

    def _write_live_view(self, arrays: dict[str, np.ndarray], n: int) -> None:
        if self._h5 is not None:
            try:
                for k, a in arrays.items():
                    ds = self._h5[k]
                    old = ds.shape[0]
                    ds.resize(old + n, axis=0)
                    ds[old:] = a
                self._h5.flush()
            except Exception as e:  # the journal has the data; drop the live view, keep recording
                self.live_view_error = f"{self._ppath}: {e}"
                self._close_h5()
                self._ppath.unlink(missing_ok=True)

    def _close_h5(self) -> None:
        if self._h5 is not None:
            try:
                self._h5.close()
            except Exception:
                pass
            self._h5 = None

    def _autoflush(self) -> None:
        """The flusher thread: ``flush_interval_s`` after the last cut, cut the buffer off (holding
        _lock briefly) and write the queue (holding only _io_lock); also writes buffers that
        ``append`` cut off when full. A failed write is reported by the next call and retried."""
        while True:
            with self._lock:
                while True:
                    if self._state != "open" or self._stop.is_set():
                        return
                    wait = self._last_flush + self.flush_interval_s - _time.monotonic()
                    if self._pending or (self._n_buf and wait <= 0):
                        break
                    self._cond.wait(wait if self._n_buf else self.flush_interval_s)
                if self._n_buf and wait <= 0:
                    self._cut_locked()
            try:
                self._drain(live_view_due=False)
            except BaseException as e:  # kept queued; the next append/flush/finalize raises it
                self._bg_error = e
                self._stop.wait(min(self.flush_interval_s, 1.0))


# ---------------------------------------------------------------------------- recovery helpers


def episode_from_records(records: list[jr.Record], where: str, lenient: bool = False) -> Episode:
    """Assemble an Episode from journal records; ``meta.complete`` is what an END record asked for,
    else False. ``lenient`` (recovery): truth that does not fit the recovered samples is cut to
    them or dropped instead of raising."""
    if not records or records[0].kind != jr.KIND_BEGIN or "meta" not in records[0].info:
        raise DatasetError(f"{where} does not start with an episode header")
    head = records[0].info
    try:
        meta = meta_from_json(head["meta"])
    except (KeyError, TypeError, ValueError):
        raise DatasetError(f"{where} has an unreadable episode header") from None
    specs = dict(SAMPLE_ARRAYS)
    if head.get("hand_joints") is not None:
        specs["hand"] = (np.dtype(np.float32), (int(head["hand_joints"]), HAND_WIDTH))
    chunks: dict[str, list[np.ndarray]] = {k: [] for k in specs}
    truth: dict[str, np.ndarray] = {}
    scene: dict[str, np.ndarray] = {}
    complete = False  # without an END record the episode was cut short
    for r in records[1:]:
        if r.kind == jr.KIND_SAMPLES:
            if set(r.arrays) != set(specs):
                raise DatasetError(f"{where} has a sample record with arrays {sorted(r.arrays)}")
            for k in specs:
                chunks[k].append(r.arrays[k])
        elif r.kind == jr.KIND_TRUTH:
            truth.update(r.arrays)
        elif r.kind == jr.KIND_SCENE:
            scene.update(r.arrays)
        elif r.kind == jr.KIND_END:
            complete = bool(r.info.get("complete", False))
    meta.complete = complete
    arrays = {
        k: (np.concatenate(chunks[k]) if chunks[k] else np.empty((0, *shape), dtype=dt)).astype(dt, copy=False)
        for k, (dt, shape) in specs.items()
    }
    n = arrays["time"].shape[0]
    tp, te, tk = truth.get("ee_pos"), truth.get("event_time"), truth.get("event_kind")
    if lenient:
        if tp is not None and tp.shape[0] != n:
            tp = tp[:n] if tp.shape[0] > n else None
        if te is None or tk is None or te.shape != tk.shape:
            te = tk = None
    return Episode(
        meta=meta,
        time=arrays["time"],
        ee_pos=arrays["ee_pos"],
        ee_quat=arrays["ee_quat"],
        joints=arrays["joints"],
        gripper=arrays["gripper"],
        pinch=arrays["pinch"],
        tracked=arrays["tracked"],
        ik_error=arrays["ik_error"],
        hand=arrays.get("hand"),
        truth_ee_pos=tp,
        truth_event_time=te,
        truth_event_kind=tk,
        scene=scene,
    )


def read_live_view(path: Path) -> Episode:
    """Read a (possibly abandoned) SWMR live-view file, cutting every array to the shortest one
    (a writer killed between two datasets' resizes). DatasetError if it cannot be read."""
    from .episode_file import _read_meta

    try:
        with h5py.File(path, "r", libver="latest", swmr=True) as f:
            meta = _read_meta(f, path)
            names = list(SAMPLE_ARRAYS) + (["hand"] if "hand" in f else [])
            data = {k: f[k][()] for k in names}
    except DatasetError:
        raise
    except Exception:
        raise DatasetError(f"{path} is truncated or not a readable live-view file") from None
    n = min(a.shape[0] for a in data.values())
    data = {k: a[:n] for k, a in data.items()}
    return Episode(meta=meta, **data)
