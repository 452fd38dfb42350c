"""Replay a whole dataset (in this process or fanned out on an ``ardemo.run`` executor), each
episode with one or both judges and optionally its video. Above :mod:`~ardemo.sim.replay` and
:mod:`~ardemo.sim.video` in the room's order (it needs both)."""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..dataset import Dataset
from ..dataset.worker import dataset_in_worker
from ..errors import ArdemoError
from .replay import JUDGES, JudgeKit, ReplayResult
from .video import render_episode_video


def _open_dataset(ds: Any) -> Any:
    if isinstance(ds, (str, os.PathLike)):
        return Dataset.open(Path(ds))
    return ds


_WORKER_KIT: dict[int, JudgeKit] = {}
"""pid -> the JudgeKit of a worker process (jobs run many items per worker; building the sims
costs more than judging one episode). Never used in the process that starts a job."""


def worker_judge_kit() -> JudgeKit:
    """This worker process's :class:`JudgeKit` (made once per process)."""
    kit = _WORKER_KIT.get(os.getpid())
    if kit is None:
        kit = _WORKER_KIT[os.getpid()] = JudgeKit()
    return kit


@dataclass(frozen=True)
class ReplayJob:
    """One item of ``replay_dataset`` over an executor: replay the episode ``eid`` of the dataset
    at ``dataset`` with ``judges`` (and render its video into ``video_dir``). Picklable."""

    dataset: str
    judges: tuple[str, ...]
    video_dir: str | None = None

    def __call__(self, eid: str, kit: JudgeKit | None = None, ds: Any = None) -> list[ReplayResult]:
        ep = (ds or dataset_in_worker(self.dataset)).load(eid)
        results = (kit or worker_judge_kit()).judge(ep, self.judges)
        if self.video_dir is not None:
            render_episode_video(ep, Path(self.video_dir) / f"{ep.id}.mp4")
        return results


@dataclass
class ReplayFailure:
    """An episode that could not be replayed (its error, one sentence); the job went on."""

    episode: str
    error: str


def replay_dataset(
    ds: Any,
    judge: str = "both",
    video_dir: str | os.PathLike[str] | None = None,
    progress: Callable[[int], None] | None = None,
    ids: Iterable[str] | None = None,
    task: str | None = None,
    executor: Any = None,
    failures: list[ReplayFailure] | None = None,
) -> list[ReplayResult]:
    """Replay every episode of a dataset (or ``ids``, or those of ``task``) with ``judge``
    (``ardemo``, ``gymnasium`` or ``both``); optionally write one MP4 per episode to
    ``video_dir`` (``<episode id>.mp4``). ``progress`` is called with 1 after each episode.

    ``executor``: an ``ardemo.run`` executor to fan the episodes out on (None: this process).
    ``failures``: a list that collects the episodes that could not be replayed while the job
    goes on; without it the first such episode raises (an ``ArdemoError``).

    Results come in episode order, ours before the stock env's for each episode.
    """
    judges = JUDGES if judge == "both" else (judge,)
    for j in judges:
        if j not in JUDGES:
            raise ArdemoError(f"unknown judge {judge!r}; use ardemo, gymnasium or both.")
    ds = _open_dataset(ds)
    episode_ids = list(ids) if ids is not None else list(ds.ids(task=task))
    job = ReplayJob(str(ds.path), tuple(judges), None if video_dir is None else str(video_dir))
    results: list[ReplayResult] = []
    lost: list[ReplayFailure] = []
    if executor is None:
        kit = JudgeKit()
        try:
            for eid in episode_ids:
                try:
                    results.extend(job(eid, kit=kit, ds=ds))
                except ArdemoError as e:
                    if failures is None:
                        raise
                    lost.append(ReplayFailure(eid, str(e)))
                if progress is not None:
                    progress(1)
        finally:
            kit.close()
    else:
        outcomes = executor.map(job, episode_ids, progress=None if progress is None else (lambda done, total: progress(1)))
        for o in outcomes:
            if o.ok:
                results.extend(o.value)
            else:
                lost.append(ReplayFailure(o.item, o.error))
        if lost and failures is None:
            raise ArdemoError(f"episode {lost[0].episode} could not be replayed: {lost[0].error}")
    if failures is not None:
        failures.extend(lost)
    return results
