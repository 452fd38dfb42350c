"""Verdicts and quality flags of a dataset's takes: what ``ardemo review``, the console's episode
view and the headset's Accept / Redo read and write.

Quality flags are stored twice: in the catalog row's metrics (``metrics["quality"]``, for fast
listing) and as the episode file's root attribute ``quality`` (JSON), because the file is the
truth: the catalog is an index that ``Dataset.recover()`` can rebuild, and a rebuilt catalog has
no metrics. :func:`quality_of` reads the catalog and falls back to the file attribute (putting it
back into the catalog). The attribute is written like a verdict: a copy of the file is edited,
fsynced and renamed over it; no sample is touched.

Every write of this module (quality attribute, verdicts, rule rejections) holds an exclusive
``flock`` on ``DATASET/.review.lock``, so the end-of-take assessment and a person's click that
arrive together (threads or processes) do not overwrite each other's copy of the file.
"""

from __future__ import annotations

import fcntl
import json
import os
from collections.abc import Callable, Iterable, Iterator
from contextlib import contextmanager
from dataclasses import dataclass
from typing import Any

import h5py

from ..dataset import UNREVIEWED, VERDICTS, Dataset
from ..dataset.episode_file import read_episode_header, rewrite_root_attrs
from ..errors import ArdemoError
from .errors import ReviewError
from .quality import QualityAssessor, QualityFlags
from .rules import AUTO_BY, QualityRules, load_rules

QUALITY_ATTR = "quality"
LOCK_FILE = ".review.lock"


@contextmanager
def review_lock(ds: Dataset) -> Iterator[None]:
    """Hold the dataset's review lock (an exclusive flock on ``DATASET/.review.lock``)."""
    fd = os.open(ds.path / LOCK_FILE, os.O_RDWR | os.O_CREAT | os.O_CLOEXEC, 0o644)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing drops the lock


def read_quality_attr(ds: Dataset, episode_id: str) -> dict[str, Any] | None:
    """The ``quality`` root attribute of an episode file (JSON), or None when it has none."""
    fp = ds.episode_path(episode_id)
    try:
        with h5py.File(fp, "r") as f:
            raw = f.attrs.get(QUALITY_ATTR)
    except OSError as e:
        raise ReviewError(f"could not read {fp}: {e}") from None
    if raw is None:
        return None
    try:
        d = json.loads(raw.decode() if isinstance(raw, bytes) else str(raw))
    except json.JSONDecodeError:
        raise ReviewError(f"{fp} has a quality attribute that is not JSON.") from None
    return d if isinstance(d, dict) else None


def _write_quality(ds: Dataset, episode_id: str, d: dict[str, Any]) -> Any:
    """Write the flags ``d`` into the file's ``quality`` attribute and the catalog's metrics;
    returns the episode's metadata as read just before (hold :func:`review_lock`)."""
    fp = ds.episode_path(episode_id)
    meta, _, _ = read_episode_header(fp)
    rewrite_root_attrs(fp, meta, (), extra={QUALITY_ATTR: json.dumps(d, sort_keys=True)})
    ds.set_metrics(episode_id, {QUALITY_ATTR: d})
    return meta


def quality_of(ds: Dataset, row: Any) -> dict[str, Any] | None:
    """The quality flags of a catalog row: its metrics, else the file's attribute (restored into
    the catalog), else None (never assessed)."""
    q = row.metrics.get(QUALITY_ATTR) if isinstance(row.metrics, dict) else None
    if q is not None:
        return q
    if row.recording:
        return None
    q = read_quality_attr(ds, row.id)
    if q is not None:
        ds.set_metrics(row.id, {QUALITY_ATTR: q})
    return q


@dataclass(frozen=True)
class TakeReview:
    """What :func:`assess_take` found: the flags, and the verdict the take has now."""

    episode: str
    quality: QualityFlags
    verdict: str | None
    verdict_reason: str
    auto_rejected: bool


def assess_take(
    ds: Dataset, episode_id: str, assessor: QualityAssessor | None = None, rules: QualityRules | None = None
) -> TakeReview:
    """Compute a finished take's quality flags, store them, and apply the pre-rejection rules
    (``rules``, default the dataset's :func:`~ardemo.review.rules.load_rules`) unless someone gave
    it a verdict already. Called where takes end (synthetic recording, the live server)."""
    rules = rules if rules is not None else load_rules(ds.path)
    ep = ds.load(episode_id)
    own = assessor is None
    assessor = assessor or QualityAssessor()
    try:
        q = assessor.assess(ep)
    finally:
        if own:
            assessor.close()
    d = q.to_json()
    auto = False
    with review_lock(ds):
        meta = _write_quality(ds, episode_id, d)  # read under the lock: a verdict may have come meanwhile
        broken = rules.violations(q)
        if meta.verdict is None and broken:
            meta = ds.set_verdict(episode_id, "rejected", reason="auto: " + "; ".join(broken), by=AUTO_BY)
            auto = True
    return TakeReview(episode_id, q, meta.verdict, meta.verdict_reason, auto)


def assess_missing(
    ds: Dataset, ids: Iterable[str] | None = None, *, force: bool = False, progress: Callable[[int], None] | None = None
) -> list[TakeReview]:
    """Assess the finished takes (``ids``, default all) that have no quality flags yet (all of
    them when ``force``); ``progress`` is called with 1 per episode looked at."""
    rules = load_rules(ds.path)
    rows = {r.id: r for r in ds.catalog()}
    todo = list(ids) if ids is not None else list(rows)
    out = []
    with QualityAssessor() as assessor:
        for eid in todo:
            row = rows.get(eid)
            if row is None:
                raise ReviewError(f"unknown episode id {eid!r} in {ds.path}.")
            if force or quality_of(ds, row) is None:
                out.append(assess_take(ds, eid, assessor, rules))
            if progress is not None:
                progress(1)
    return out


def set_verdicts(ds: Dataset, ids: Iterable[str], verdict: str | None, reason: str = "", by: str = "") -> list[str]:
    """Give every episode of ``ids`` the verdict ``verdict`` ("accepted", "rejected" or None to
    clear it); a rejection needs a reason. All ids are checked before any is changed."""
    ids = list(dict.fromkeys(ids))
    if not ids:
        raise ReviewError("name at least one episode id.")
    if verdict is not None and verdict not in VERDICTS:
        raise ReviewError(f"verdict must be one of {', '.join(VERDICTS)} or none, not {verdict!r}.")
    if verdict == "rejected" and not reason.strip():
        raise ReviewError("a rejection needs a reason (--reason TEXT).")
    known = set(ds.ids())
    missing = [i for i in ids if i not in known]
    if missing:
        raise ReviewError(f"unknown episode id(s) in {ds.path}: {', '.join(missing)}.")
    with review_lock(ds):
        for eid in ids:
            ds.set_verdict(eid, verdict, reason=reason.strip() if verdict else "", by=by)
    return ids


FILTERS = ("task", "operator", "source", "verdict")


def review_rows(ds: Dataset, **filters: str | None) -> list[dict[str, Any]]:
    """The finished episodes with verdicts and quality flags, oldest first, as JSON-ready dicts,
    filtered by ``task``, ``operator``, ``source`` and ``verdict`` (``accepted``, ``rejected``
    or ``unreviewed``); None or "" = any."""
    bad = sorted(set(filters) - set(FILTERS))
    if bad:
        raise ReviewError(f"unknown filter(s) {', '.join(bad)}; use {', '.join(FILTERS)}.")
    v = filters.get("verdict") or None
    if v is not None and v not in (*VERDICTS, UNREVIEWED):
        raise ReviewError(f"verdict must be one of {', '.join((*VERDICTS, UNREVIEWED))}, not {v!r}.")
    out = []
    for r in ds.catalog():
        if any(filters.get(k) and getattr(r, k) != filters[k] for k in ("task", "operator", "source")):
            continue
        if v is not None and (r.verdict or UNREVIEWED) != v:
            continue
        try:
            q = quality_of(ds, r)
        except ArdemoError:
            q = None
        out.append({
            "id": r.id, "task": r.task, "source": r.source, "operator": r.operator, "n_samples": r.n_samples,
            "duration_s": r.duration_s, "complete": r.complete, "created": r.created, "parent": r.parent,
            "verdict": r.verdict, "verdict_reason": r.verdict_reason, "quality": q,
        })
    return out
