"""The learning data behind the robomimic and LeRobot exports (one task per export).

Both formats hold observations and actions of the learning spec (:mod:`ardemo.learn.spec`), built
by :func:`ardemo.learn.build_learning_data`: every selected episode is replayed in the MuJoCo
Fetch (the ``ardemo`` judge's delta-joint replay) and sampled on a uniform grid of ``control_dt``
seconds, so raw (~60 Hz, jittered) and processed (key-preserving downsampled, irregular) episodes
both come out at one fixed rate; the block pose per step is read from that replay. Episodes whose
replay fails are dropped with the reason.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..dataset import Dataset
from ..learn import LearningEpisode, Spec, build_learning_data, spec_for
from ..sim.criteria import Tracker
from .common import select_episodes
from .errors import ExportError


@dataclass
class LearningExport:
    """What a learning-format exporter writes: one task's spec, its episodes and what was left out."""

    task: str
    spec: Spec
    episodes: list[LearningEpisode]
    dropped: dict[str, str]
    skipped: str
    description: str


def task_of_selection(ds: Dataset, ids: list[str], task: str | None) -> tuple[str, list[str]]:
    """The one task of the export and its ids (``task`` picks one of several)."""
    tasks = {r.id: r.task for r in ds.catalog()}
    present = sorted({tasks[i] for i in ids if i in tasks})
    if task is not None:
        chosen = [i for i in ids if tasks.get(i) == task]
        if not chosen:
            raise ExportError(f"{ds.path} has no {task} episodes to export (it has {', '.join(present) or 'none'})")
        return task, chosen
    if len(present) > 1:
        raise ExportError(
            f"{ds.path} holds {', '.join(present)} episodes, whose observations differ; export one task at a time with --task"
        )
    return present[0], ids


def build_export_data(
    ds: Dataset, *, accepted_only: bool = False, task: str | None = None, control_dt: float | None = None,
    progress: Callable[[int, int], None] | None = None,
) -> LearningExport:
    """Select, replay and sample the episodes of one task (ExportError if none succeed)."""
    ids, skipped = select_episodes(ds, accepted_only, task)
    task, ids = task_of_selection(ds, ids, task)
    spec = spec_for(task) if control_dt is None else spec_for(task, control_dt)
    done = 0

    def tick(k: int) -> None:
        nonlocal done
        done += k
        if progress is not None:
            progress(done, len(ids))

    episodes, drops = build_learning_data(ds, ids, spec, progress=tick)
    dropped = {d.id: d.reason for d in drops}
    if not episodes:
        first = drops[0].reason if drops else "no data"
        raise ExportError(
            f"none of the {len(ids)} {task} episodes of {ds.path} became learning data, so there is nothing to export "
            f"(episode {drops[0].id if drops else '?'}: {first.rstrip('.')})"
        )
    return LearningExport(task, spec, episodes, dropped, skipped, Tracker(task).definition.description)


def step_rewards(spec: Spec, obs: NDArray[np.float64]) -> NDArray[np.float64]:
    """Sparse reward per step: 1 where the task's success criterion holds on the observation.

    push / pick_place: the block within the task's threshold (5 cm) of the goal
    (``goal_from_block``); reach3: every waypoint reached (``progress``).
    """
    sl = spec.obs_slices()
    if "progress" in sl:
        return np.all(obs[:, sl["progress"]] > 0.5, axis=1).astype(np.float64)
    radius = Tracker(spec.task).radius
    return (np.linalg.norm(obs[:, sl["goal_from_block"]], axis=1) <= radius).astype(np.float64)
