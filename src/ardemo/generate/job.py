"""Generate demonstrations from few: one item = one new scene for one source episode.

``generate_dataset`` picks the source episodes (the verdict rules of ``Dataset.select``: rejected
and incomplete takes are never used), makes ``n`` items per source and runs them on an
``ardemo.run`` executor (None: in this process). Each item, wherever it runs:

1. samples a new scene as the task samples them (reachable; the same plan structure as the
   source, e.g. the same number of push legs), from ``(seed, source number, item number)``;
2. moves the source into it (:mod:`.transfer`) and solves joints with the capture's IK;
3. validates it (:mod:`.validate`) and writes it into the output dataset as a normal episode:
   ``source="generated"``, ``parent`` = the source id, the new ``/scene``, ``/keys`` at its key
   points, the ``generation`` attribute (method, parameters, segments, validation) and a verdict:
   ``accepted`` when valid, else ``rejected`` with the reason (kept, never dropped). The catalog
   row gets the validation as metrics (``metrics["generation"]``).
"""

from __future__ import annotations

import os
import time as _time
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from ..dataset.schema import KEY_ENDPOINT, KEY_GRASP, KEY_RELEASE, KEY_TURN_DENSE, Episode, EpisodeMeta, new_episode_id, now_iso
from ..errors import ArdemoError
from ..robot.ik import FetchIK
from ..sim import JudgeKit
from ..tasks import get_task
from ..tasks.base import KIND_GRASP, KIND_RELEASE
from .errors import GenerationError
from .segments import Segmentation, plan_structure, segment_episode
from .transfer import solve_joints, transfer
from .validate import DTW_MAX_RMS, Validation, validate

METHOD = "object-centric segments v1"
"""The ``generation.method`` of episodes made here (bump when the algorithm changes)."""
VERDICT_BY = "ardemo generate (sim replay in both judges + DTW)"
MAX_SCENE_TRIES = 200
"""New scenes drawn per item before giving up on one with the source's plan structure."""


@dataclass(frozen=True)
class GenItem:
    """One generated demonstration to make: the ``index``-th new scene for source ``source_id``
    (the ``source_no``-th source of the job)."""

    source_id: str
    source_no: int
    index: int


@dataclass(frozen=True)
class GenResult:
    """What one item made (small: it crosses process boundaries)."""

    id: str
    source_id: str
    task: str
    valid: bool
    reason: str
    validation: dict[str, Any]
    segments: tuple[str, ...]
    generate_s: float
    validate_s: float


class _Worker:
    """What one process keeps between items: IK, judges, task objects, segmented sources."""

    def __init__(self) -> None:
        self.ik = FetchIK()
        self.kit = JudgeKit()
        self.tasks: dict[str, Any] = {}
        self.sources: dict[tuple[str, str], tuple[Episode, Segmentation]] = {}

    def task(self, name: str) -> Any:
        if name not in self.tasks:
            self.tasks[name] = get_task(name)
        return self.tasks[name]

    def source(self, ds: Any, eid: str) -> tuple[Episode, Segmentation]:
        key = (str(ds.path), eid)
        if key not in self.sources:
            ep = ds.load(eid)
            self.sources[key] = (ep, segment_episode(ep))
        return self.sources[key]

    def close(self) -> None:
        self.kit.close()


_WORKERS: dict[int, _Worker] = {}
"""pid -> this worker process's :class:`_Worker` (never used by the process that starts a job)."""


def _worker() -> _Worker:
    w = _WORKERS.get(os.getpid())
    if w is None:
        w = _WORKERS[os.getpid()] = _Worker()
    return w


def new_scene(task: Any, structure: tuple[str, ...], rng: np.random.Generator) -> dict[str, np.ndarray]:
    """A scene sampled as the task samples them whose plan has ``structure``."""
    for _ in range(MAX_SCENE_TRIES):
        scene = task.sample_scene(rng)
        if plan_structure(task.plan(scene)) == structure:
            return scene
    raise GenerationError(f"no {task.name} scene with the source's plan ({len(structure)} keyframes) in {MAX_SCENE_TRIES} draws")


def generate_episode(
    src: Episode, seg: Segmentation, scene: dict[str, np.ndarray], *, noise: float = 0.0, rng: np.random.Generator | None = None, ik: FetchIK | None = None,
) -> tuple[Episode, Any]:
    """The source moved into ``scene`` (unvalidated) and the transferred target path."""
    task = get_task(src.task)
    plan = task.plan(scene)
    path = transfer(np.asarray(src.time), np.asarray(src.ee_pos), np.asarray(src.ee_quat), np.asarray(src.gripper), seg, plan, noise=noise, rng=rng)
    joints, err, ee_pos, ee_quat = solve_joints(path, np.asarray(src.joints[0]), ik=ik)
    n = len(path.time)
    key_idx = np.clip(np.searchsorted(path.time, path.key_times - 1e-9), 0, n - 1)
    kinds = [KEY_GRASP if kf.kind == KIND_GRASP else KEY_RELEASE if kf.kind == KIND_RELEASE else KEY_TURN_DENSE for kf in plan]
    kinds[0] = KEY_ENDPOINT
    k_all = {0: KEY_ENDPOINT, n - 1: KEY_ENDPOINT}
    for i, kind in zip(key_idx.tolist(), kinds):
        if i not in k_all or kind in (KEY_GRASP, KEY_RELEASE):
            k_all[i] = kind
    order = sorted(k_all)
    meta = EpisodeMeta(
        id=new_episode_id(src.task), task=src.task, robot=src.meta.robot, joint_names=list(src.meta.joint_names), source="generated",
        device="ardemo.generate", operator=src.meta.operator, calibration=np.asarray(src.meta.calibration), fixed_joints=dict(src.meta.fixed_joints),
        complete=True, parent=src.id,
    )
    ep = Episode(
        meta=meta, time=path.time, ee_pos=ee_pos, ee_quat=ee_quat, joints=joints, gripper=path.gripper,
        pinch=np.full(n, np.nan, dtype=np.float32), tracked=np.ones(n, dtype=bool), ik_error=err,
        keys=np.asarray(order, dtype=np.int64), key_kind=np.asarray([k_all[i] for i in order], dtype=np.uint8),
        scene={k: np.asarray(v, dtype=np.float64).copy() for k, v in scene.items()},
    )
    return ep, path


@dataclass(frozen=True)
class GenerateJob:
    """The picklable job function: make, validate and write one :class:`GenItem`."""

    src: str
    out: str
    seed: int = 0
    noise: float = 0.0
    max_dtw: float = DTW_MAX_RMS

    def __call__(self, item: GenItem, worker: _Worker | None = None, src_ds: Any = None, out_ds: Any = None) -> GenResult:
        from ..dataset.worker import dataset_in_worker

        w = worker or _worker()
        src_ds = src_ds or dataset_in_worker(self.src)
        out_ds = out_ds or dataset_in_worker(self.out, create=True, robot=src_ds.robot)
        t0 = _time.perf_counter()
        src, seg = w.source(src_ds, item.source_id)
        rng = np.random.default_rng([self.seed, item.source_no, item.index])
        scene = new_scene(w.task(src.task), seg.structure, rng)
        ep, path = generate_episode(src, seg, scene, noise=self.noise, rng=rng, ik=w.ik)
        t1 = _time.perf_counter()
        v: Validation = validate(ep, path.time, path.pos, w.kit, self.max_dtw)
        t2 = _time.perf_counter()
        ep.meta.verdict = "accepted" if v.valid else "rejected"
        ep.meta.verdict_reason = v.reason
        ep.meta.verdict_by = VERDICT_BY
        ep.meta.verdict_at = now_iso()
        ep.meta.generation = {
            "method": METHOD, "source": src.id, "seed": self.seed, "source_no": item.source_no, "index": item.index,
            "noise_m": self.noise, "dtw_max_rms_m": self.max_dtw, "keyframes": list(seg.names), "source_keys": seg.keys.tolist(),
            "snapped_to_algorithm1": seg.snapped, "segments": list(path.kinds), "duration_scale": [round(s, 4) for s in path.duration_scale],
            "validation": v.to_dict(),
        }
        new_id = out_ds.write_episode(ep)
        out_ds.set_metrics(new_id, {"generation": {**v.to_dict(), "source": src.id, "generate_s": t1 - t0, "validate_s": t2 - t1}})
        return GenResult(new_id, src.id, src.task, v.valid, v.reason, v.to_dict(), path.kinds, t1 - t0, t2 - t1)


@dataclass
class GenerateReport:
    """What a generate job did: results in item order, items that failed outright, the selection."""

    results: list[GenResult] = field(default_factory=list)
    failures: list[tuple[GenItem, str]] = field(default_factory=list)
    sources: list[str] = field(default_factory=list)
    skipped: str = ""

    def summary_rows(self) -> list[dict[str, Any]]:
        """Per task: generated, valid in each judge, DTW-valid, valid overall, failed outright."""
        rows: dict[str, dict[str, Any]] = {}
        for r in self.results:
            row = rows.setdefault(r.task, {"task": r.task, "generated": 0, "ardemo": 0, "gymnasium": 0, "dtw": 0, "valid": 0, "dtw_rms": []})
            row["generated"] += 1
            row["ardemo"] += int(r.validation["ardemo_success"])
            row["gymnasium"] += int(r.validation["gymnasium_success"])
            row["dtw"] += int(r.validation["dtw_rms"] <= r.validation.get("max_dtw", DTW_MAX_RMS))
            row["valid"] += int(r.valid)
            row["dtw_rms"].append(r.validation["dtw_rms"])
        for row in rows.values():
            row["dtw_rms_median"] = float(np.median(row.pop("dtw_rms")))
        return [rows[k] for k in sorted(rows)]


def plan_items(source_ids: list[str], n: int) -> list[GenItem]:
    """``n`` items per source, interleaved (so a cancelled job has some of every source)."""
    return [GenItem(sid, s, i) for i in range(n) for s, sid in enumerate(source_ids)]


def generate_dataset(
    src: Any,
    out: Any,
    n: int,
    *,
    task: str | None = None,
    episodes: Iterable[str] | None = None,
    seed: int = 0,
    noise: float = 0.0,
    accepted_only: bool = False,
    max_dtw: float = DTW_MAX_RMS,
    executor: Any = None,
    progress: Callable[[int, int], None] | None = None,
) -> GenerateReport:
    """Make ``n`` demonstrations per source episode of ``src`` into ``out`` (both Datasets).

    Sources: ``episodes`` if given, else the human (non-generated) episodes that
    ``src.select(task, accepted_only=...)`` uses. Raises GenerationError when there are none.
    """
    if n < 1:
        raise GenerationError(f"--n must be a positive number of demonstrations per source, got {n}")
    if not max_dtw > 0:
        raise GenerationError(f"the DTW threshold must be positive, got {max_dtw}")
    if noise < 0:
        raise GenerationError(f"--noise must be >= 0 m, got {noise}")
    report = GenerateReport()
    if episodes:
        ids = list(dict.fromkeys(episodes))
        known = set(src.ids())
        missing = [e for e in ids if e not in known]
        if missing:
            raise GenerationError(f"{src.path} has no finished episode {missing[0]!r}")
        if task is not None:
            ids = [e for e in ids if src.load(e).task == task]
    else:
        sel = src.select(task, accepted_only=accepted_only)
        report.skipped = sel.summary()
        rows = {r.id: r for r in src.catalog(task)}
        ids = [e for e in sel.ids if rows[e].source != "generated"]
    if not ids:
        raise GenerationError(f"{src.path} has no usable source episode{' of ' + task if task else ''} to generate from")
    for e in ids:  # segment every source here first: a bad source is one sentence, before any work
        segment_episode(src.load(e))
    report.sources = ids
    job = GenerateJob(str(src.path), str(out.path), seed=seed, noise=noise, max_dtw=max_dtw)
    items = plan_items(ids, n)
    if executor is None:
        w = _Worker()
        try:
            for k, item in enumerate(items):
                try:
                    report.results.append(job(item, worker=w, src_ds=src, out_ds=out))
                except ArdemoError as e:
                    report.failures.append((item, str(e)))
                if progress is not None:
                    progress(k + 1, len(items))
        finally:
            w.close()
    else:
        for o in executor.map(job, items, progress=progress):
            if o.ok:
                report.results.append(o.value)
            else:
                report.failures.append((o.item, o.error))
    return report
