"""Record synthetic demonstrations: the demonstrator as one more source of a CaptureSession.

This is the embedded default: the synthetic person emits exactly the frames a headset emits, and
they take the live code path (retarget -> IK -> sample -> episode store). The demonstrator feeds
the capture pipeline like any other source; ``capture/`` knows nothing of it.
"""

from __future__ import annotations

from collections.abc import Callable

import numpy as np

from ..capture.session import CaptureSession
from ..dataset import Dataset, Episode
from ..errors import ArdemoError
from ..hands.calibration import Calibration
from ..robot.ik import FetchIK
from ..tasks import Task, get_task
from .config import DemonstratorConfig
from .errors import DemonstratorError
from .reaim import Observe, ReaimConfig, ReaimResult, synthesize_reaiming
from .synth import SyntheticDemo, sample_and_synthesize, scene_stream


def episode_seed(task: str, seed: int, index: int) -> int:
    """The demonstrator seed of the ``index``-th episode of ``task`` in a run seeded ``seed``
    (distinct per task, so one dataset can hold several tasks with the same run seed)."""
    task_salt = sum((i + 1) * ord(c) for i, c in enumerate(task))
    return int(np.random.SeedSequence([seed, task_salt, index]).generate_state(1)[0])


def record_demo(
    demo: SyntheticDemo,
    dataset: Dataset | None = None,
    operator: str = "synthetic",
    ik: FetchIK | None = None,
) -> Episode | str:
    """Record one synthesized demonstration through a CaptureSession (the live path).

    Returns the episode id when ``dataset`` is given (the episode is on disk), else the Episode.
    The ground truth (noise-free EE path, key events) is stored in ``/truth``.
    """
    session = CaptureSession(
        task=demo.task,
        source="synthetic",
        device=demo.device,
        operator=operator,
        dataset=dataset,
        calibration=Calibration(T_base_headset=np.asarray(demo.calibration), method="manual"),
        scene=demo.scene,
        ik=ik,
    )
    session.start_recording()
    for frame in demo.frames:
        session.step(frame)
    t0 = demo.frames[0].t
    session.set_truth(
        ee_pos=np.asarray(demo.truth_ee_pos, dtype=np.float64),
        event_time=np.asarray(demo.event_time, dtype=np.float64) - t0,
        event_kind=np.asarray(demo.event_kind, dtype=np.uint8),
    )
    episode_id = session.stop_recording(complete=True)
    if dataset is not None:
        return episode_id
    assert session.last_episode is not None
    return session.last_episode


def record_synthetic_episode(
    task: str | Task,
    seed: int,
    config: DemonstratorConfig | None = None,
    dataset: Dataset | None = None,
    operator: str = "synthetic",
    ik: FetchIK | None = None,
    reaim: ReaimConfig | None = None,
    observe: Observe | None = None,
    on_reaim: Callable[[ReaimResult], object] | None = None,
) -> Episode | str:
    """Synthesize one demonstration and record it through a CaptureSession.

    Returns the episode id when ``dataset`` is given (the episode is on disk), else the Episode.
    The ground truth (noise-free EE path, key events) is stored in ``/truth``. ``task``: a name
    or a configured Task (e.g. ``PushTask(push_style="line")``); the episode records its name.

    ``reaim`` (push only, opt-in): the closed-loop demonstrator of :mod:`.reaim`, which watches
    the block through ``observe`` (e.g. ``ardemo.sim.observe.BlockObserver()``) and re-aims after
    every leg; ``on_reaim`` receives its :class:`~.reaim.ReaimResult`. Without ``reaim`` the
    frames are exactly the open-loop demonstrator's.
    """
    cfg = config or DemonstratorConfig()
    if reaim is None:
        return record_demo(sample_and_synthesize(task, seed, cfg), dataset, operator, ik)
    if observe is None:
        raise DemonstratorError("The re-aiming demonstrator needs an observer of the block (e.g. ardemo.sim.observe.BlockObserver).")
    task_obj = get_task(task) if isinstance(task, str) else task
    ik = ik or FetchIK()

    def in_memory(demo: SyntheticDemo) -> Episode:
        ik.reset()
        ep = record_demo(demo, None, operator, ik)
        assert isinstance(ep, Episode)
        return ep

    scene = task_obj.sample_scene(scene_stream(seed))
    result = synthesize_reaiming(task_obj, scene, seed, observe, in_memory, cfg, reaim)
    if on_reaim is not None:
        on_reaim(result)
    if dataset is None:
        return result.episode
    ik.reset()
    return record_demo(result.demo, dataset, operator, ik)


def synthesize_dataset(
    dataset: Dataset,
    task: str | Task,
    n: int,
    seed: int = 0,
    config: DemonstratorConfig | None = None,
    start_index: int = 0,
    progress: Callable[[int], None] | None = None,
    on_take: Callable[[str], object] | None = None,
    reaim: ReaimConfig | None = None,
    observe: Observe | None = None,
    on_reaim: Callable[[ReaimResult], object] | None = None,
) -> list[str]:
    """Record ``n`` synthetic episodes of ``task`` into ``dataset``; returns their ids.

    ``progress`` is called with 1 after each episode (for a progress bar). ``on_take`` is called
    with each episode id once its take has ended (e.g. the review room's quality assessment,
    which capture may not import: it replays in sim). ``task``: a name or a configured Task
    (episode seeds derive from its name either way). ``reaim`` / ``observe`` / ``on_reaim``:
    the closed-loop push demonstrator (see :func:`record_synthetic_episode`).
    """
    if n <= 0:
        raise ArdemoError(f"the number of episodes must be positive, got {n}.")
    ik = FetchIK()
    name = task if isinstance(task, str) else task.name
    ids = []
    for i in range(start_index, start_index + n):
        ids.append(record_synthetic_episode(task, episode_seed(name, seed, i), config, dataset=dataset, ik=ik, reaim=reaim, observe=observe, on_reaim=on_reaim))
        ik.reset()
        if on_take is not None:
            on_take(ids[-1])
        if progress is not None:
            progress(1)
    return ids
