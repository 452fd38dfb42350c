"""The episode store: a dataset folder of HDF5 episodes with a SQLite catalog (DESIGN.md).

::

    DATASET/dataset.json        {"name", "robot", "schema": "ardemo.dataset/1"}
    DATASET/catalog.sqlite      one row per episode (an index; rebuilt from the files if lost)
    DATASET/episodes/<id>.h5    finished episodes (whole files, replaced atomically)
    DATASET/episodes/.<id>.*    episodes being recorded (journal + live view, see writer.py)
    DATASET/quarantine/         what recover() could not turn into an episode, kept, never deleted

Crash safety in short: an episode being recorded is an append-only, CRC-checked journal that is
fsynced at every flush (at least once a second) and locked by its live writer; final files appear
only through an fsynced ``os.replace``; ``Dataset.open`` runs :meth:`Dataset.recover`, which turns
the journals of dead writers into readable episodes marked ``complete=False`` and brings the
catalog back in line with the files. Several writers (threads or processes) can record into one
dataset at once: each owns its files, and the catalog is SQLite in WAL mode.
"""

from __future__ import annotations

import fcntl
import json
import os
import sqlite3
import time as _time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ardemo.errors import DatasetError

from .catalog import UNREVIEWED, Catalog, CatalogRow
from .episode_file import (
    TMP_SUFFIX,
    VERDICT_ATTRS,
    rewrite_root_attrs,
    check_episode,
    check_meta,
    check_scene,
    fsync_dir,
    is_safe_id,
    read_episode,
    read_episode_header,
    write_checked_episode_file,
)
from .journal import read_journal
from .schema import DATASET_SCHEMA, VERDICTS, Episode, EpisodeMeta, now_iso
from .writer import (
    INIT_SUFFIX,
    JOURNAL_SUFFIX,
    PARTIAL_SUFFIX,
    EpisodeWriter,
    episode_from_records,
    final_path,
    init_path,
    journal_path,
    partial_path,
    read_live_view,
)

INFO_FILE = "dataset.json"
CATALOG_FILE = "catalog.sqlite"
EPISODES_DIR = "episodes"
QUARANTINE_DIR = "quarantine"
_STALE_INIT_S = 60.0
TRUST_FOLDER_MIN = 10_000
"""Episodes from which an unchanged folder is not re-listed at open (see ``Dataset.recover``)."""
_RACY_S = 2.0
"""s: a folder changed more recently than this at a check may change again within the same
mtime tick, so that check is not trusted later."""
_CLEAN_KEY = "clean_episodes_dir"



@dataclass(frozen=True)
class Selection:
    """The episodes a command uses (``ids``, in catalog order) and how many it left out, and why.

    Rejected takes are never used; unreviewed ones are used unless the caller asked for accepted
    ones only; incomplete takes (a crash or a disconnect ended them) are never used.
    """

    ids: list[str] = field(default_factory=list)
    skipped_rejected: int = 0
    skipped_unreviewed: int = 0
    skipped_incomplete: int = 0

    def summary(self) -> str:
        """``"skipped 2 rejected, 3 unreviewed, 1 incomplete"``, or ``""`` when nothing was skipped."""
        parts = [
            f"{n} {what}"
            for n, what in (
                (self.skipped_rejected, "rejected"),
                (self.skipped_unreviewed, "unreviewed"),
                (self.skipped_incomplete, "incomplete"),
            )
            if n
        ]
        return "skipped " + ", ".join(parts) if parts else ""


class Dataset:
    """A dataset folder. Make one with :meth:`create`, :meth:`open` or :meth:`open_or_create`."""

    def __init__(self, path: Path, name: str, robot: str, catalog: Catalog) -> None:
        self.path = path
        self.name = name
        self.robot = robot
        self.problems: list[str] = []
        """One sentence per thing recover() found but could not fix (corrupt files, lost journals)."""
        self._catalog = catalog
        self._writers: set[EpisodeWriter] = set()

    # ------------------------------------------------------------------ opening

    @classmethod
    def create(cls, path: str | os.PathLike[str], name: str | None = None, robot: str = "fetch") -> Dataset:
        """Make a new dataset at ``path`` (an absent path or an empty folder)."""
        path = Path(path)
        if path.exists() and not path.is_dir():
            raise DatasetError(f"{path} is a file, not a dataset folder")
        if (path / INFO_FILE).exists():
            raise DatasetError(f"{path} is already a dataset; open it instead")
        if path.is_dir() and any(path.iterdir()):
            raise DatasetError(f"{path} is a non-empty folder that is not an ardemo dataset")
        info = {"name": name or path.resolve().name, "robot": robot, "schema": DATASET_SCHEMA}
        try:
            path.mkdir(parents=True, exist_ok=True)
            tmp = path / f".{INFO_FILE}.{os.getpid()}{TMP_SUFFIX}"
            tmp.write_text(json.dumps(info, indent=2) + "\n")
            os.replace(tmp, path / INFO_FILE)
            fsync_dir(path)
        except OSError as e:
            raise DatasetError(f"could not create the dataset {path}: {e.strerror or e}") from None
        return cls.open(path)

    @classmethod
    def open(cls, path: str | os.PathLike[str], *, full_check: bool = False) -> Dataset:
        """Open an existing dataset and run :meth:`recover` on it (``full_check``: on every file,
        even in a large unchanged folder)."""
        path = Path(path)
        info = _read_info(path)
        try:
            (path / EPISODES_DIR).mkdir(exist_ok=True)
        except OSError as e:
            raise DatasetError(f"could not use {path / EPISODES_DIR}: {e.strerror or e}") from None
        problems: list[str] = []
        ds = cls(path, info["name"], info["robot"], _open_catalog(path / CATALOG_FILE, problems))
        ds.problems.extend(problems)
        try:
            ds.recover(full=full_check)
        except BaseException:
            ds.close()
            raise
        return ds

    @classmethod
    def open_or_create(cls, path: str | os.PathLike[str], name: str | None = None, robot: str = "fetch") -> Dataset:
        """Open the dataset at ``path``, or create it there (``name`` and ``robot`` only apply then)."""
        path = Path(path)
        if (path / INFO_FILE).exists():
            return cls.open(path)
        try:
            return cls.create(path, name=name, robot=robot)
        except DatasetError:
            if (path / INFO_FILE).exists():  # another process created it meanwhile
                return cls.open(path)
            raise

    # ------------------------------------------------------------------ writing

    @property
    def episodes_dir(self) -> Path:
        """``DATASET/episodes``."""
        return self.path / EPISODES_DIR

    def episode_path(self, episode_id: str) -> Path:
        """Where the final file of ``episode_id`` is (or will be)."""
        return final_path(self.episodes_dir, episode_id)

    def begin_episode(
        self,
        meta: EpisodeMeta,
        hand_joints: int | None = None,
        scene: dict[str, Any] | None = None,
        *,
        flush_interval_s: float = 1.0,
        live_view_interval_s: float | None = None,
    ) -> EpisodeWriter:
        """Start recording an episode; returns its writer (a row with complete=0 appears now).

        ``hand_joints``: J for a (N,J,7) ``/hand`` dataset, or None for none. ``scene``: /scene
        entries (robot base frame). ``flush_interval_s``: the longest time samples wait in memory.
        ``live_view_interval_s``: how often the periodic flushes update the SWMR live view
        (None: at every flush; see ``writer.py``).
        """
        self._check_usable()
        where = str(self.path)
        check_meta(meta, where)
        if meta.robot != self.robot:
            raise DatasetError(f"episode {meta.id} is for robot {meta.robot!r} but {self.path} holds {self.robot!r} episodes")
        if hand_joints is not None and (int(hand_joints) != hand_joints or hand_joints < 1):
            raise DatasetError(f"hand_joints must be a positive number of joints, got {hand_joints!r}")
        if not flush_interval_s > 0:
            raise DatasetError(f"flush_interval_s must be > 0, got {flush_interval_s!r}")
        checked_scene = check_scene(scene or {}, where)
        if self.episode_path(meta.id).exists() or journal_path(self.episodes_dir, meta.id).exists():
            raise DatasetError(f"episode {meta.id} already exists in {self.path}")
        w = EpisodeWriter(
            self.episodes_dir, self._catalog, meta,
            hand_joints=None if hand_joints is None else int(hand_joints),
            scene=checked_scene, flush_interval_s=flush_interval_s, on_close=self._writers.discard,
            live_view_interval_s=live_view_interval_s,
        )
        self._writers.add(w)
        return w

    def write_episode(self, ep: Episode, *, overwrite: bool = False) -> str:
        """Store a whole episode at once (processed or imported episodes), atomically; its id.

        An existing episode of that id is an error unless ``overwrite``.
        """
        self._check_usable()
        checked = check_episode(ep, str(self.path))
        fp = self.episode_path(checked.id)
        if checked.meta.robot != self.robot:
            raise DatasetError(
                f"episode {ep.id} is for robot {checked.meta.robot!r} but {self.path} holds {self.robot!r} episodes"
            )
        if journal_path(self.episodes_dir, ep.id).exists():
            raise DatasetError(f"episode {ep.id} is being recorded in {self.path}")
        if fp.exists() and not overwrite:
            raise DatasetError(f"episode {ep.id} already exists in {self.path}")
        write_checked_episode_file(fp, checked)
        st = fp.stat()
        self._catalog.put(checked.meta, len(checked), checked.duration, st.st_size, st.st_mtime_ns)
        return checked.id

    def set_metrics(self, episode_id: str, metrics: dict[str, Any]) -> None:
        """Merge ``metrics`` (JSON values; top-level keys replaced) into the episode's catalog row.

        Metrics live only in the catalog: they are derived values that processing can recompute.
        """
        self._check_usable()
        self._catalog.merge_metrics(episode_id, metrics)

    def set_verdict(self, episode_id: str, verdict: str | None, reason: str = "", by: str = "") -> EpisodeMeta:
        """Accept (``"accepted"``), reject (``"rejected"``, with a reason) or clear (None) a take.

        The verdict is written into the episode file's root attributes (the file is the truth, so a
        catalog rebuild keeps it), then into the catalog. The file is never edited in place: a copy
        is edited, fsynced and renamed over it, so a crash leaves the old or the new file whole.
        No sample is changed or deleted. Returns the episode's new metadata.
        """
        self._check_usable()
        if verdict is not None and verdict not in VERDICTS:
            raise DatasetError(f"verdict must be one of {', '.join(VERDICTS)} (or none to clear it), not {verdict!r}")
        fp = self.episode_path(episode_id) if is_safe_id(str(episode_id)) else None
        if fp is None or not fp.exists():
            if fp is not None and journal_path(self.episodes_dir, episode_id).exists():
                raise DatasetError(f"episode {episode_id} in {self.path} is still being recorded; judge it once it ends")
            raise DatasetError(f"unknown episode id {episode_id!r} in {self.path}")
        meta, n, duration = read_episode_header(fp)
        meta.verdict = verdict
        meta.verdict_reason = str(reason) if verdict is not None else ""
        meta.verdict_by = str(by) if verdict is not None else ""
        meta.verdict_at = now_iso() if verdict is not None else ""
        rewrite_root_attrs(fp, meta, VERDICT_ATTRS)
        st = fp.stat()
        self._catalog.put(meta, n, duration, st.st_size, st.st_mtime_ns)
        return meta

    def drop_empty(self, episode_id: str) -> bool:
        """Remove a finished episode that holds **no samples** (an empty take: nothing was
        recorded), file and catalog row; returns whether it was removed. An episode with samples is
        never touched (recorded data is never deleted): False."""
        self._check_usable()
        fp = self.episode_path(episode_id) if is_safe_id(str(episode_id)) else None
        if fp is None or not fp.exists():
            return False
        if len(read_episode(fp)) != 0:
            return False
        fp.unlink()
        self._catalog.delete(episode_id)
        return True

    # ------------------------------------------------------------------ reading

    def load(self, episode_id: str) -> Episode:
        """Read one finished episode. DatasetError for an unknown id or a corrupt file."""
        self._check_usable()
        fp = self.episode_path(episode_id) if is_safe_id(str(episode_id)) else None
        if fp is None or not fp.exists():
            if fp is not None and journal_path(self.episodes_dir, episode_id).exists():
                raise DatasetError(f"episode {episode_id} in {self.path} is still being recorded")
            raise DatasetError(f"unknown episode id {episode_id!r} in {self.path}")
        ep = read_episode(fp)
        if ep.id != episode_id:
            raise DatasetError(f"{fp} holds episode {ep.id!r}, not {episode_id!r}")
        return ep

    def read_recording(self, episode_id: str) -> Episode:
        """A take still being recorded (by this process or another), as far as its journal goes:
        every sample flushed so far (at most the writer's ``flush_interval_s`` behind), marked
        incomplete. Reads only; the writer is not disturbed. DatasetError when the episode is not
        being recorded (finished: use :meth:`load`)."""
        self._check_usable()
        if not is_safe_id(str(episode_id)):
            raise DatasetError(f"no episode {episode_id!r} is being recorded in {self.path}")
        jp = journal_path(self.episodes_dir, episode_id)
        if not jp.exists():
            if self.episode_path(episode_id).exists():
                raise DatasetError(f"episode {episode_id} in {self.path} is finished, not being recorded: load it")
            raise DatasetError(f"no episode {episode_id!r} is being recorded in {self.path}")
        try:
            records, _ = read_journal(jp)
        except DatasetError:
            if not jp.exists():  # finalized between the check and the read
                raise DatasetError(f"episode {episode_id} in {self.path} was just finished: load it") from None
            raise
        return episode_from_records(records, str(jp), lenient=True)

    def ids(self, task: str | None = None, complete: bool | None = None, verdict: str | None = None) -> list[str]:
        """Ids of finished episodes, ordered by created then id.

        ``verdict``: ``"accepted"``, ``"rejected"``, ``"unreviewed"`` or None (any).
        """
        self._check_usable()
        if verdict is not None and verdict not in (*VERDICTS, UNREVIEWED):
            raise DatasetError(f"verdict must be one of {', '.join((*VERDICTS, UNREVIEWED))}, not {verdict!r}")
        return self._catalog.ids(task=task, complete=complete, verdict=verdict)

    def select(self, task: str | None = None, *, accepted_only: bool = False, source: str | None = None) -> Selection:
        """The episodes that processing, export, training and generation use (see :class:`Selection`)."""
        self._check_usable()
        ids: list[str] = []
        rejected = unreviewed = incomplete = 0
        for eid, complete, verdict in self._catalog.usage(task=task, source=source):
            if verdict == "rejected":
                rejected += 1
            elif not complete:
                incomplete += 1
            elif verdict is None and accepted_only:
                unreviewed += 1
            else:
                ids.append(eid)
        return Selection(ids, rejected, unreviewed, incomplete)

    def catalog(
        self, task: str | None = None, *, recording: bool | None = False, limit: int | None = None, verdict: str | None = None,
    ) -> list[CatalogRow]:
        """Catalog rows ordered by created then id; ``recording=None`` includes live episodes;
        ``verdict``: "accepted", "rejected", "unreviewed" or None (any); ``limit``: the first that many."""
        self._check_usable()
        if verdict is not None and verdict not in (*VERDICTS, UNREVIEWED):
            raise DatasetError(f"verdict must be one of {', '.join((*VERDICTS, UNREVIEWED))}, not {verdict!r}")
        return self._catalog.rows(task=task, recording=recording, limit=limit, verdict=verdict)

    def summary(self) -> list[dict[str, Any]]:
        """Per (task, source): episode counts by completeness and verdict, and the generation
        validation counts (see :meth:`Catalog.summary`); one aggregate query."""
        self._check_usable()
        return self._catalog.summary()

    def __len__(self) -> int:
        self._check_usable()
        return self._catalog.count()

    def __contains__(self, episode_id: object) -> bool:
        return isinstance(episode_id, str) and is_safe_id(episode_id) and self.episode_path(episode_id).exists()

    # ------------------------------------------------------------------ recovery

    def recover(self, full: bool = False) -> list[str]:
        """Bring the folder back to a consistent state after crashes; returns the ids touched.

        Journals of dead writers become ``<id>.h5`` with complete=False (every sample that reached
        the journal); leftovers of a finalize that got as far as its atomic rename are removed;
        what cannot be recovered moves to ``quarantine/`` with a sentence in :attr:`problems`;
        catalog rows are added, refreshed or removed to match the final files (files whose size
        or mtime changed are re-read). Live writers (their journals are locked) are left alone.

        At scale (:data:`TRUST_FOLDER_MIN` episodes or more) a folder that has not changed since
        the last clean check (same mtime and inode of ``episodes/``, nothing being recorded then,
        that check's mtime over :data:`_RACY_S` old) is not listed again: ardemo only ever adds,
        replaces and removes episode files by rename, which changes the folder's mtime. ``full``
        checks every file regardless (``ardemo info --check``), e.g. after editing files in place.
        """
        self._check_usable()
        d = self.episodes_dir
        if not full and self._folder_unchanged():
            return []
        touched: list[str] = []
        finals: dict[str, Path | os.DirEntry[str]] = {}
        journals: dict[str, Path] = {}
        partials: dict[str, Path] = {}
        tmps: list[Path] = []
        inits: list[Path] = []
        try:
            entries = list(os.scandir(d))
        except OSError as e:
            raise DatasetError(f"could not list {d}: {e.strerror or e}") from None
        for entry in entries:
            name = entry.name
            if not entry.is_file(follow_symlinks=False):
                continue
            if name.startswith("."):
                if name.endswith(TMP_SUFFIX):
                    tmps.append(Path(entry.path))
                elif name.endswith(INIT_SUFFIX):
                    inits.append(Path(entry.path))
                elif name.endswith(JOURNAL_SUFFIX):
                    journals[name[1 : -len(JOURNAL_SUFFIX)]] = Path(entry.path)
                elif name.endswith(PARTIAL_SUFFIX):
                    partials[name[1 : -len(PARTIAL_SUFFIX)]] = Path(entry.path)
            elif name.endswith(".h5"):
                finals[name[:-3]] = entry  # a DirEntry: its stat needs no path parsing (10^5 files)

        # 1. journals whose writer is dead
        for eid, jp in sorted(journals.items()):
            fd = _try_lock(jp)
            if fd is None:
                continue  # a live writer holds it (or it just went away)
            try:
                fp, pp = final_path(d, eid), partial_path(d, eid)
                if fp.exists():  # finalize() got past its atomic rename: the journal is leftover
                    pp.unlink(missing_ok=True)
                    jp.unlink(missing_ok=True)
                    finals[eid] = fp
                    touched.append(eid)
                    continue
                if self._recover_one(eid, jp, pp):
                    finals[eid] = fp
                touched.append(eid)
            finally:
                os.close(fd)

        # 2. live views whose journal is gone (lost or deleted by hand)
        for eid, pp in sorted(partials.items()):
            if eid in journals or journal_path(d, eid).exists() or init_path(d, eid).exists() or not pp.exists():
                continue
            fp = final_path(d, eid)
            if fp.exists():
                pp.unlink(missing_ok=True)
            elif self._recover_one(eid, None, pp):
                finals[eid] = fp
            touched.append(eid)

        # 3. temporary files of dead processes, stale journal stubs
        for t in tmps:
            pid = _tmp_pid(t.name)
            if pid is not None and not _pid_alive(pid):
                t.unlink(missing_ok=True)
        for i in inits:
            fd = _try_lock(i)
            if fd is not None:
                try:
                    # The lock is free, so no writer holds the stub. A writer writes into its stub
                    # only once it has locked it, so a stub with content belongs to a dead writer
                    # (killed while writing or fsyncing the header, or between publishing the
                    # journal, a hard link of the stub, and unlinking the stub): it goes now. An
                    # empty one may be a live writer between creating and locking it, so it waits
                    # until it is stale.
                    eid = i.name[1 : -len(INIT_SUFFIX)]
                    published = journal_path(d, eid).exists() or final_path(d, eid).exists()
                    st = i.stat()
                    if published or st.st_size > 0 or _time.time() - st.st_mtime > _STALE_INIT_S:
                        i.unlink(missing_ok=True)
                except FileNotFoundError:
                    pass
                finally:
                    os.close(fd)

        # 4. the catalog follows the final files
        stamps = self._catalog.stamps()
        for eid, entry in sorted(finals.items()):
            try:
                st = entry.stat() if isinstance(entry, os.DirEntry) else os.stat(entry)
            except FileNotFoundError:
                continue
            s = stamps.get(eid)
            if s is not None and not s.recording and s.size == st.st_size and s.mtime_ns == st.st_mtime_ns:
                continue
            fp = Path(entry.path if isinstance(entry, os.DirEntry) else entry)
            try:
                meta, n, dur = read_episode_header(fp)
                if meta.id != eid:
                    raise DatasetError(f"{fp} holds episode {meta.id!r}, not {eid!r}; it is left out of the catalog")
            except DatasetError as e:
                self.problems.append(str(e))
                if s is not None:
                    self._catalog.delete(eid)
                    touched.append(eid)
                continue
            self._catalog.put(meta, n, dur, st.st_size, st.st_mtime_ns)
            touched.append(eid)
        for eid in stamps:
            if eid in finals or final_path(d, eid).exists():
                continue
            if journal_path(d, eid).exists() or init_path(d, eid).exists():
                continue  # being recorded (or a journal that appeared after the scan: next time)
            self._catalog.delete(eid)
            touched.append(eid)
        self._remember_folder(clean=not (journals or partials or tmps or inits or self.problems))
        return list(dict.fromkeys(touched))

    def _folder_stamp(self) -> tuple[str, int] | None:
        try:
            st = os.stat(self.episodes_dir)
        except OSError:
            return None
        return f"{st.st_mtime_ns}:{st.st_ino}", st.st_mtime_ns

    def _folder_unchanged(self) -> bool:
        """The folder is as the last clean full check left it (see :meth:`recover`)."""
        stamp = self._folder_stamp()
        return stamp is not None and self._catalog.get_state(_CLEAN_KEY) == stamp[0] and self._catalog.count() >= TRUST_FOLDER_MIN

    def _remember_folder(self, clean: bool) -> None:
        stamp = self._folder_stamp()
        ok = clean and stamp is not None and _time.time_ns() - stamp[1] > _RACY_S * 1e9 and self._catalog.count() >= TRUST_FOLDER_MIN
        if ok or self._catalog.get_state(_CLEAN_KEY) is not None:
            self._catalog.set_state(_CLEAN_KEY, stamp[0] if ok else None)

    def _recover_one(self, eid: str, jp: Path | None, pp: Path) -> bool:
        """Turn the journal (or else the live view) of ``eid`` into an incomplete final file."""
        fp = final_path(self.episodes_dir, eid)
        reasons = []
        ep = None
        if jp is not None:
            try:
                records, _ = read_journal(jp)
                ep = episode_from_records(records, str(jp), lenient=True)
            except DatasetError as e:
                reasons.append(str(e))
        if ep is None and pp.exists():
            try:
                ep = read_live_view(pp)
            except DatasetError as e:
                reasons.append(str(e))
        if ep is not None:  # complete=False unless the journal ends with finalize()'s END record
            try:
                write_checked_episode_file(fp, check_episode(ep, str(fp)))
            except DatasetError as e:
                reasons.append(str(e))
                ep = None
        if ep is None:
            self._quarantine([p for p in (jp, pp) if p is not None and p.exists()])
            self.problems.append(
                f"episode {eid} could not be recovered ({'; '.join(reasons) or 'nothing readable'}); "
                f"its files were moved to {self.path / QUARANTINE_DIR}"
            )
            return False
        pp.unlink(missing_ok=True)
        if jp is not None:
            jp.unlink(missing_ok=True)
        fsync_dir(self.episodes_dir)
        return True

    def _quarantine(self, paths: list[Path]) -> None:
        q = self.path / QUARANTINE_DIR
        q.mkdir(exist_ok=True)
        for p in paths:
            os.replace(p, q / p.name.lstrip("."))

    # ------------------------------------------------------------------ closing

    def close(self) -> None:
        """Finalize writers still open as incomplete (their data is kept) and close the catalog."""
        for w in list(self._writers):
            try:
                w.finalize(complete=False)
            except Exception:
                w.abandon()
        self._catalog.close()

    def _check_usable(self) -> None:
        if getattr(self._catalog, "_db", None) is None:
            raise DatasetError(f"the dataset {self.path} was closed")

    def __enter__(self) -> Dataset:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def __repr__(self) -> str:
        return f"Dataset({str(self.path)!r}, name={self.name!r}, robot={self.robot!r})"


# ---------------------------------------------------------------------------- helpers


def _read_info(path: Path) -> dict[str, str]:
    if not path.exists():
        raise DatasetError(f"{path} does not exist")
    if not path.is_dir():
        raise DatasetError(f"{path} is a file, not a dataset folder")
    f = path / INFO_FILE
    if not f.is_file():
        raise DatasetError(f"{path} is not an ardemo dataset (it has no {INFO_FILE})")
    try:
        info = json.loads(f.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError):
        raise DatasetError(f"{f} is not valid JSON") from None
    if not isinstance(info, dict) or "schema" not in info:
        raise DatasetError(f"{f} is not an ardemo dataset description (no schema)")
    if info["schema"] != DATASET_SCHEMA:
        raise DatasetError(f"{path} has schema {info['schema']!r}; this ardemo reads {DATASET_SCHEMA!r}")
    if not isinstance(info.get("robot"), str) or not info["robot"]:
        raise DatasetError(f"{f} does not name the robot")
    return {"name": str(info.get("name") or path.name), "robot": info["robot"]}


def _open_catalog(path: Path, problems: list[str]) -> Catalog:
    """Open (or make) the catalog; a corrupt one is moved aside and rebuilt by recover()."""
    try:
        return Catalog(path)
    except sqlite3.DatabaseError as e:
        if "not a database" not in str(e) and "malformed" not in str(e):
            raise DatasetError(f"could not open the catalog {path}: {e}") from None
    aside = path.with_name(f"{path.name}.corrupt-{_time.strftime('%Y%m%dT%H%M%S')}")
    for suffix in ("", "-wal", "-shm"):
        p = Path(str(path) + suffix)
        if p.exists():
            os.replace(p, Path(str(aside) + suffix))
    problems.append(
        f"the catalog {path} was corrupt; it was moved to {aside.name} and rebuilt from the episode files "
        "(metrics were lost)"
    )
    try:
        return Catalog(path)
    except sqlite3.DatabaseError as e:
        raise DatasetError(f"could not create the catalog {path}: {e}") from None


def _try_lock(path: Path) -> int | None:
    """An fd holding an exclusive flock on ``path``, or None if a live process holds it (or it
    vanished). The kernel drops a dead process's flock, so this tells dead writers from live ones."""
    try:
        fd = os.open(path, os.O_RDONLY | os.O_CLOEXEC)
    except FileNotFoundError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        if os.stat(path).st_ino != os.fstat(fd).st_ino:
            raise FileNotFoundError(path)
    except (BlockingIOError, FileNotFoundError):
        os.close(fd)
        return None
    return fd


def _tmp_pid(name: str) -> int | None:
    parts = name.split(".")
    try:
        return int(parts[-3])
    except (IndexError, ValueError):
        return None


def _pid_alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True

