"""The dataset catalog: ``DATASET/catalog.sqlite``, one row per episode.

SQLite in WAL mode so that readers never block the writer and several writers (threads and
processes recording at once) take turns: every write is one ``BEGIN IMMEDIATE`` transaction and
waits up to ``busy_timeout`` for another one to finish. The catalog is an index, never the only
copy of anything but ``metrics``: ``Dataset.recover()`` rebuilds it from the episode files.

Besides the columns of DESIGN.md it keeps ``recording`` (1 while an episode's writer is live) and
the final file's size and mtime, so that recover() re-reads only files that changed.
"""

from __future__ import annotations

import json
import sqlite3
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ardemo.errors import DatasetError

from .schema import EpisodeMeta

BUSY_TIMEOUT_S = 30.0

_SCHEMA_SQL = """
CREATE TABLE IF NOT EXISTS episodes (
    id TEXT PRIMARY KEY,
    task TEXT NOT NULL,
    source TEXT NOT NULL,
    operator TEXT NOT NULL,
    n_samples INTEGER NOT NULL,
    duration_s REAL NOT NULL,
    complete INTEGER NOT NULL,
    parent TEXT,
    created TEXT NOT NULL,
    metrics TEXT NOT NULL DEFAULT '{}',
    recording INTEGER NOT NULL DEFAULT 0,
    file_size INTEGER,
    file_mtime_ns INTEGER,
    verdict TEXT,
    verdict_reason TEXT NOT NULL DEFAULT ''
);
CREATE INDEX IF NOT EXISTS episodes_order ON episodes (created, id);
CREATE INDEX IF NOT EXISTS episodes_task ON episodes (task, created, id);
"""

_COLS = "id, task, source, operator, n_samples, duration_s, complete, parent, created, metrics, recording, verdict, verdict_reason"

_ADDED_COLUMNS = {"verdict": "TEXT", "verdict_reason": "TEXT NOT NULL DEFAULT ''"}
"""Columns added after the first catalogs were written: added in place when an old catalog opens."""

UNREVIEWED = "unreviewed"
"""``verdict`` filter value for episodes without a verdict."""


@dataclass(frozen=True)
class CatalogRow:
    """One catalog row. ``duration_s`` in seconds; ``recording`` is True while a writer is live."""

    id: str
    task: str
    source: str
    operator: str
    n_samples: int
    duration_s: float
    complete: bool
    parent: str | None
    created: str
    metrics: dict[str, Any] = field(default_factory=dict)
    recording: bool = False
    verdict: str | None = None
    """``"accepted"``, ``"rejected"`` or None (unreviewed); mirrors the file's attribute."""
    verdict_reason: str = ""


@dataclass(frozen=True)
class FileStamp:
    """What the catalog remembers about a final file, to notice when it changed."""

    recording: bool
    size: int | None
    mtime_ns: int | None


def _row(r: tuple[Any, ...]) -> CatalogRow:
    return CatalogRow(
        id=r[0], task=r[1], source=r[2], operator=r[3], n_samples=int(r[4]), duration_s=float(r[5]),
        complete=bool(r[6]), parent=r[7], created=r[8], metrics=json.loads(r[9]), recording=bool(r[10]),
        verdict=r[11], verdict_reason=r[12] or "",
    )


def metrics_json(metrics: dict[str, Any]) -> str:
    """``metrics`` as JSON (numpy scalars and arrays become numbers and lists)."""

    def default(o: Any) -> Any:
        if isinstance(o, np.generic):
            return o.item()
        if isinstance(o, np.ndarray):
            return o.tolist()
        raise TypeError(f"{type(o).__name__} is not a JSON value")

    try:
        return json.dumps(metrics, default=default, sort_keys=True)
    except (TypeError, ValueError) as e:
        raise DatasetError(f"metrics must be JSON values: {e}") from None


class Catalog:
    """A connection to ``catalog.sqlite``, safe to share between threads of one process."""

    def __init__(self, path: Path) -> None:
        self.path = path
        self._lock = threading.RLock()
        try:
            self._db = sqlite3.connect(
                path, timeout=BUSY_TIMEOUT_S, isolation_level=None, check_same_thread=False
            )
            self._db.execute(f"PRAGMA busy_timeout = {int(BUSY_TIMEOUT_S * 1000)}")
            mode = self._db.execute("PRAGMA journal_mode = WAL").fetchone()[0]
            if str(mode).lower() != "wal":
                raise sqlite3.OperationalError(f"journal_mode is {mode}, not wal")
            self._db.execute("PRAGMA synchronous = NORMAL")
            with self.transaction() as db:
                for stmt in _SCHEMA_SQL.split(";"):
                    if stmt.strip():
                        db.execute(stmt)
                have = {r[1] for r in db.execute("PRAGMA table_info(episodes)").fetchall()}
                for col, decl in _ADDED_COLUMNS.items():
                    if col not in have:
                        db.execute(f"ALTER TABLE episodes ADD COLUMN {col} {decl}")
        except sqlite3.DatabaseError:
            self.close()
            raise

    @contextmanager
    def transaction(self) -> Iterator[sqlite3.Connection]:
        """One write transaction (BEGIN IMMEDIATE ... COMMIT), rolled back on error."""
        with self._lock:
            self._db.execute("BEGIN IMMEDIATE")
            try:
                yield self._db
            except BaseException:
                self._db.execute("ROLLBACK")
                raise
            else:
                self._db.execute("COMMIT")

    def _write(self, sql: str, params: tuple[Any, ...]) -> int:
        try:
            with self.transaction() as db:
                return db.execute(sql, params).rowcount
        except sqlite3.Error as e:
            raise DatasetError(f"could not update the catalog {self.path}: {e}") from None

    def _read(self, sql: str, params: tuple[Any, ...] = ()) -> list[tuple[Any, ...]]:
        try:
            with self._lock:
                return self._db.execute(sql, params).fetchall()
        except sqlite3.Error as e:
            raise DatasetError(f"could not read the catalog {self.path}: {e}") from None

    # ------------------------------------------------------------------ writes

    def begin(self, meta: EpisodeMeta) -> None:
        """Insert the row of an episode that starts recording (complete=0, recording=1)."""
        self._write(
            """INSERT INTO episodes (id, task, source, operator, n_samples, duration_s, complete,
                   parent, created, recording, verdict, verdict_reason)
                   VALUES (?, ?, ?, ?, 0, 0.0, 0, ?, ?, 1, ?, ?)
               ON CONFLICT(id) DO UPDATE SET task=excluded.task, source=excluded.source,
                   operator=excluded.operator, n_samples=0, duration_s=0.0, complete=0,
                   parent=excluded.parent, created=excluded.created, recording=1,
                   file_size=NULL, file_mtime_ns=NULL, verdict=excluded.verdict,
                   verdict_reason=excluded.verdict_reason""",
            (meta.id, meta.task, meta.source, meta.operator, meta.parent, meta.created, meta.verdict, meta.verdict_reason),
        )

    def put(self, meta: EpisodeMeta, n_samples: int, duration_s: float, size: int, mtime_ns: int) -> None:
        """Insert or update the row of a final episode file (metrics are kept)."""
        self._write(
            """INSERT INTO episodes (id, task, source, operator, n_samples, duration_s, complete,
                   parent, created, recording, file_size, file_mtime_ns, verdict, verdict_reason)
               VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, 0, ?, ?, ?, ?)
               ON CONFLICT(id) DO UPDATE SET task=excluded.task, source=excluded.source,
                   operator=excluded.operator, n_samples=excluded.n_samples,
                   duration_s=excluded.duration_s, complete=excluded.complete,
                   parent=excluded.parent, created=excluded.created, recording=0,
                   file_size=excluded.file_size, file_mtime_ns=excluded.file_mtime_ns,
                   verdict=excluded.verdict, verdict_reason=excluded.verdict_reason""",
            (meta.id, meta.task, meta.source, meta.operator, int(n_samples), float(duration_s),
             int(bool(meta.complete)), meta.parent, meta.created, int(size), int(mtime_ns),
             meta.verdict, meta.verdict_reason),
        )

    def delete(self, episode_id: str) -> None:
        """Remove a row (its files are gone)."""
        self._write("DELETE FROM episodes WHERE id = ?", (episode_id,))

    def merge_metrics(self, episode_id: str, metrics: dict[str, Any]) -> None:
        """Merge ``metrics`` into the row's metrics JSON (top-level keys replaced)."""
        new = json.loads(metrics_json(metrics))
        try:
            with self.transaction() as db:
                r = db.execute("SELECT metrics FROM episodes WHERE id = ?", (episode_id,)).fetchone()
                if r is None:
                    raise DatasetError(f"unknown episode id {episode_id!r} in {self.path.parent}")
                merged = {**json.loads(r[0]), **new}
                db.execute("UPDATE episodes SET metrics = ? WHERE id = ?", (metrics_json(merged), episode_id))
        except sqlite3.Error as e:
            raise DatasetError(f"could not update the catalog {self.path}: {e}") from None

    # ------------------------------------------------------------------ reads

    @staticmethod
    def _where(**filters: Any) -> tuple[str, tuple[Any, ...]]:
        """A WHERE clause (or "") and its parameters for the given column filters (None = any).

        ``verdict="unreviewed"`` matches rows without a verdict; booleans compare as 0/1.
        """
        where: list[str] = []
        params: list[Any] = []
        for col, value in filters.items():
            if value is None:
                continue
            if col == "verdict" and value == UNREVIEWED:
                where.append("verdict IS NULL")
                continue
            where.append(f"{col} = ?")
            params.append(int(value) if isinstance(value, bool) else value)
        return (" WHERE " + " AND ".join(where) if where else ""), tuple(params)

    def rows(self, task: str | None = None, complete: bool | None = None, recording: bool | None = False) -> list[CatalogRow]:
        """Rows ordered by created then id; by default only finished (not recording) episodes."""
        where, params = self._where(task=task, complete=complete, recording=recording)
        return [_row(r) for r in self._read(f"SELECT {_COLS} FROM episodes{where} ORDER BY created, id", params)]

    def ids(self, task: str | None = None, complete: bool | None = None, verdict: str | None = None) -> list[str]:
        """Ids of finished episodes, ordered by created then id.

        ``verdict``: ``"accepted"``, ``"rejected"``, ``"unreviewed"`` or None (any).
        """
        where, params = self._where(recording=False, task=task, complete=complete, verdict=verdict)
        return [r[0] for r in self._read(f"SELECT id FROM episodes{where} ORDER BY created, id", params)]

    def usage(self, task: str | None = None, source: str | None = None) -> list[tuple[str, bool, str | None]]:
        """(id, complete, verdict) of every finished episode, ordered by created then id."""
        where, params = self._where(recording=False, task=task, source=source)
        sql = f"SELECT id, complete, verdict FROM episodes{where} ORDER BY created, id"
        return [(r[0], bool(r[1]), r[2]) for r in self._read(sql, params)]

    def get(self, episode_id: str) -> CatalogRow | None:
        """The row of ``episode_id`` (recording or not), or None."""
        r = self._read(f"SELECT {_COLS} FROM episodes WHERE id = ?", (episode_id,))
        return _row(r[0]) if r else None

    def count(self) -> int:
        """Number of finished episodes."""
        return int(self._read("SELECT COUNT(*) FROM episodes WHERE recording = 0")[0][0])

    def stamps(self) -> dict[str, FileStamp]:
        """id -> what the catalog remembers of its file, for every row."""
        return {
            r[0]: FileStamp(bool(r[1]), r[2], r[3])
            for r in self._read("SELECT id, recording, file_size, file_mtime_ns FROM episodes")
        }

    def close(self) -> None:
        """Close the connection."""
        db = getattr(self, "_db", None)
        if db is not None:
            with self._lock:
                db.close()
            self._db = None  # type: ignore[assignment]
