"""From recorded episodes to learning data: replay each in the MuJoCo Fetch, observe, keep successes.

Recorded episodes hold the robot's side (joints, EE pose, gripper) and the scene's *initial*
state; a policy also needs the block over time. :func:`build_learning_data` therefore replays
every episode with :func:`ardemo.sim.replay_episode` -- exactly the delta-joint replay the
``ardemo`` judge runs (same env, same settle time, same verdict) -- and reads the state on the
way. Only episodes whose replay succeeds become training data; every other one is listed as a
:class:`Drop` with its reason (incomplete, too short, the replay failed and by how much, ...).

Non-uniform episodes and the control rate
    The replay commands a piecewise-linear joint-target path in time: from sample ``i-1`` to
    sample ``i`` the target moves linearly over ``t[i] - t[i-1]``. That holds for raw episodes
    (about 60 Hz, with jitter) and for processed ones (key-preserving downsampling keeps the
    kept samples' timestamps, so intervals are irregular and long between key points) alike:
    processing changes the path's shape, never its timing. The policy acts at a fixed rate,
    ``spec.control_dt`` (25 Hz), so the builder samples that path on a uniform grid
    ``t_k = k * control_dt`` from the first sample to the end of the settle period:

    * observation ``k`` = :meth:`Spec.observe` of the simulator at the first physics step
      (2 ms) at or after ``t_k`` during the replay (the block is read here);
    * action ``k`` = ``target(t_{k+1}) - target(t_k)`` (the commanded joint target, clipped to the
      joint limits as the simulator does) and the gripper command the replay gives at the middle
      of the step (+1 closed, -1 open); during the settle period the target is held (delta 0).

    So stepping the env with the actions reproduces the replay's command path (sampled at 25 Hz;
    corners between grid times are cut by at most one step), and raw and processed demos of the
    same motion give the same kind of data -- they differ only in the path they demonstrate.

Fixed-rate consumers (LeRobot's ``fps``)
    Either build at that rate (``control_dt = 1 / fps``; the replay is repeated) or
    :func:`resample` built data: observations interpolated per field (linear; quaternions
    renormalised; flags held), the joint target path interpolated and re-differenced, the
    gripper command held. Formats with per-sample times (ROS bags) use the recorded samples.
"""

from __future__ import annotations

import os
from collections.abc import Callable, Iterable
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..dataset import Dataset, Episode
from ..errors import ArdemoError
from ..robot.fetch import joint_limits_array
from ..robot.kinematics import FetchKinematics
from ..sim.env import CONTROL_DT, FetchJointEnv
from ..sim.replay import SETTLE, ReplayResult, is_processed, replay_episode
from ..sim.scene import FetchSim
from .errors import LearnError
from .spec import ACTION_DIM, GRIPPER_ACTION, INTERP_HOLD, INTERP_QUAT, Spec, spec_for


@dataclass
class LearningEpisode:
    """One successful replay as fixed-rate learning data (see the module docstring).

    Attributes:
        id, task: the source episode's id and task.
        spec: the observation/action spec the arrays follow.
        time: (T,) seconds since the episode's first sample, ``k * spec.control_dt``.
        obs: (T, spec.obs_dim) observations.
        actions: (T, 8) actions: joint-target deltas (rad) and gripper command (+1/-1).
        targets: (T + 1, 7) the commanded joint target at ``time`` and one step after the last
            (rad): ``actions[:, :7] == diff(targets)``; lets consumers resample or use absolute
            targets.
        states: (T, S) the simulator's full physics state at each observation
            (``mujoco.mjSTATE_FULLPHYSICS``: time, qpos, qvel, act, ...) for consumers that
            restore states (robomimic's ``states``); None where not recorded.
        source: the episode's ``source`` (``synthetic``, ``webxr``, ...).
        processed: the episode is a processed (downsampled) one.
        parent: the raw episode it was derived from ("" for raw ones).
        n_samples: recorded samples in the source episode.
        replay: the judge's verdict on the replay (:class:`~ardemo.sim.ReplayResult` as a dict).
    """

    id: str
    task: str
    spec: Spec
    time: NDArray[np.float64]
    obs: NDArray[np.float64]
    actions: NDArray[np.float64]
    targets: NDArray[np.float64]
    states: NDArray[np.float64] | None = None
    source: str = "synthetic"
    processed: bool = False
    parent: str = ""
    n_samples: int = 0
    replay: dict[str, Any] = field(default_factory=dict)

    def __len__(self) -> int:
        return int(self.time.shape[0])


@dataclass(frozen=True)
class Drop:
    """An episode that did not become learning data, and why (one sentence)."""

    id: str
    task: str
    reason: str


def _replay_failure(r: ReplayResult) -> str:
    if r.task == "reach3":
        missed = [i + 1 for i, ok in enumerate(r.waypoint_success) if not ok]
        which = f"waypoint {missed[0]}" if missed else "a waypoint"
        return f"the replay missed {which} (worst closest approach {100 * r.final_distance:.1f} cm; 2 cm needed)."
    return f"the replay left the block {100 * r.final_distance:.1f} cm from the goal (under 5 cm needed)."


class _Recorder:
    """Samples the replay's state on the control grid (called after every physics step)."""

    def __init__(self, env: FetchJointEnv, spec: Spec) -> None:
        self.env, self.spec = env, spec
        self.obs: list[NDArray[np.float64]] = []
        self.states: list[NDArray[np.float64]] = []
        self._half_step = 0.5 * env.sim.model.opt.timestep

    def __call__(self, sim: FetchSim) -> None:
        # the first physics step at or after t_k (2 ms steps; rounding-proof by half a step)
        if sim.time + self._half_step >= len(self.obs) * self.spec.control_dt:
            self.obs.append(self.spec.observe(sim, self.env.tracker.n_reached))
            self.states.append(physics_state(sim))


def physics_state(sim: FetchSim) -> NDArray[np.float64]:
    """The simulator's full physics state (``mjSTATE_FULLPHYSICS``: time, qpos, qvel, act, ...)."""
    what = mujoco.mjtState.mjSTATE_FULLPHYSICS
    out = np.empty(mujoco.mj_stateSize(sim.model, what))
    mujoco.mj_getState(sim.model, sim.data, out, what)
    return out


def target_path(ep: Episode, times: NDArray[np.float64]) -> NDArray[np.float64]:
    """The joint target the replay commands at ``times`` (s since the first sample): linear
    between samples, held after the last, clipped to the joint limits (rad, (len(times), 7))."""
    t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
    q = np.stack([np.interp(times, t, ep.joints[:, j]) for j in range(ep.joints.shape[1])], axis=1)
    lo, hi = joint_limits_array()
    return np.clip(q, lo, hi)


def gripper_commands(ep: Episode, times: NDArray[np.float64]) -> NDArray[np.float64]:
    """The replay's gripper command at ``times`` (+1 closed, -1 open): the interval
    ``(t[i-1], t[i]]`` is commanded ``/gripper[i]``; before the first sample open, after the last
    the last sample's."""
    t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
    closed = np.asarray(ep.gripper).astype(bool)
    i = np.clip(np.searchsorted(t, times, side="left"), 1, len(t) - 1)
    cmd = np.where(closed[i], 1.0, -1.0)
    cmd[times <= 0] = -1.0
    return cmd


def episode_learning_data(
    ep: Episode, spec: Spec, env: FetchJointEnv | None = None, kinematics: FetchKinematics | None = None,
    settle: float = SETTLE,
) -> tuple[LearningEpisode | None, ReplayResult]:
    """Replay one episode and sample it on the control grid; ``(None, result)`` when the replay
    fails. ArdemoError for an episode that cannot be replayed at all."""
    if ep.task != spec.task:
        raise LearnError(f"episode {ep.id} is a {ep.task} episode; the spec is for {spec.task}.")
    env = env or FetchJointEnv(ep.task)
    rec = _Recorder(env, spec)
    result = replay_episode(ep, env=env, settle=settle, on_physics_step=rec, kinematics=kinematics)
    if not result.success:
        return None, result
    obs = np.array(rec.obs, dtype=np.float64)
    n = len(obs)
    dt = spec.control_dt
    times = np.arange(n) * dt
    targets = target_path(ep, np.arange(n + 1) * dt)
    actions = np.empty((n, ACTION_DIM))
    actions[:, :GRIPPER_ACTION] = np.diff(targets, axis=0)
    actions[:, GRIPPER_ACTION] = gripper_commands(ep, times + 0.5 * dt)
    return LearningEpisode(
        id=ep.id, task=ep.task, spec=spec, time=times, obs=obs, actions=actions, targets=targets,
        states=np.array(rec.states),
        source=ep.meta.source, processed=is_processed(ep), parent=ep.meta.parent or "", n_samples=len(ep),
        replay=result.to_dict(),
    ), result


def build_learning_data(
    ds: Dataset | str | os.PathLike[str],
    ids: Iterable[str] | None = None,
    spec: Spec | None = None,
    *,
    control_dt: float | None = None,
    task: str | None = None,
    settle: float = SETTLE,
    progress: Callable[[int], None] | None = None,
) -> tuple[list[LearningEpisode], list[Drop]]:
    """Learning data from the episodes ``ids`` of ``ds`` (default: every complete episode, or
    those of ``task``): ``(episodes, drops)`` in episode order.

    ``spec``: one task's spec (every episode must be of that task, else LearnError); ``None``:
    :func:`spec_for` of each episode's task at ``control_dt`` (default 0.04 s; ignored when
    ``spec`` is given). Each episode is
    replayed by the ``ardemo`` judge's replay; failures, incomplete and unreplayable episodes
    are dropped with a reason. ``progress`` is called with 1 after each episode.
    """
    if isinstance(ds, (str, os.PathLike)):
        ds = Dataset.open(Path(ds))
    episode_ids = list(ids) if ids is not None else list(ds.ids(task=task, complete=True))
    dt = float(control_dt) if control_dt is not None else CONTROL_DT
    kin = FetchKinematics()
    envs: dict[str, FetchJointEnv] = {}
    specs: dict[str, Spec] = {}
    out: list[LearningEpisode] = []
    drops: list[Drop] = []
    try:
        for eid in episode_ids:
            try:
                ep = ds.load(eid)
            except ArdemoError as exc:
                drops.append(Drop(eid, "?", f"it could not be read: {exc}"))
                if progress is not None:
                    progress(1)
                continue
            if spec is not None and ep.task != spec.task:
                raise LearnError(f"episode {eid} is a {ep.task} episode; the spec is for {spec.task}.")
            if not ep.meta.complete:
                drops.append(Drop(eid, ep.task, "the recording is incomplete (interrupted take)."))
            else:
                s = spec or specs.get(ep.task) or specs.setdefault(ep.task, spec_for(ep.task, dt))
                env = envs.get(ep.task) or envs.setdefault(ep.task, FetchJointEnv(ep.task, control_dt=s.control_dt))
                try:
                    le, result = episode_learning_data(ep, s, env=env, kinematics=kin, settle=settle)
                except LearnError:
                    raise
                except ArdemoError as exc:
                    drops.append(Drop(eid, ep.task, f"it cannot be replayed: {exc}"))
                else:
                    if le is None:
                        drops.append(Drop(eid, ep.task, _replay_failure(result)))
                    else:
                        out.append(le)
            if progress is not None:
                progress(1)
    finally:
        for e in envs.values():
            e.close()
    return out, drops


def resample(le: LearningEpisode, control_dt: float) -> LearningEpisode:
    """``le`` on a grid of ``control_dt`` seconds (e.g. ``1 / fps`` for LeRobot), same span.

    Observations are interpolated per field of the spec (linear; quaternions renormalised;
    ``hold`` fields take the previous step's value); the joint-target path is interpolated and
    re-differenced into the joint deltas; the gripper command is the one in force at the new
    step's start; physics states (if recorded) are the previous step's. The spec of the result
    carries the new ``control_dt``.
    """
    if not control_dt > 0:
        raise LearnError("the control period must be positive.")
    old_dt = le.spec.control_dt
    span = le.time[-1]
    n = int(np.floor(span / control_dt + 1e-9)) + 1
    t_new = np.arange(n) * control_dt
    t_old = le.time
    prev = np.clip(np.searchsorted(t_old, t_new + 1e-9, side="right") - 1, 0, len(t_old) - 1)
    obs = np.empty((n, le.obs.shape[1]))
    for f, sl in zip(le.spec.obs_fields, le.spec.obs_slices().values()):
        block = le.obs[:, sl]
        if f.interp == INTERP_HOLD:
            obs[:, sl] = block[prev]
            continue
        v = np.stack([np.interp(t_new, t_old, block[:, c]) for c in range(block.shape[1])], axis=1)
        if f.interp == INTERP_QUAT:
            v /= np.linalg.norm(v, axis=1, keepdims=True)
        obs[:, sl] = v
    t_tgt_old = np.arange(len(le.targets)) * old_dt
    t_tgt_new = np.arange(n + 1) * control_dt
    targets = np.stack([np.interp(t_tgt_new, t_tgt_old, le.targets[:, j]) for j in range(le.targets.shape[1])], axis=1)
    actions = np.empty((n, ACTION_DIM))
    actions[:, :GRIPPER_ACTION] = np.diff(targets, axis=0)
    actions[:, GRIPPER_ACTION] = le.actions[prev, GRIPPER_ACTION]
    spec = spec_for(le.task, control_dt)
    return LearningEpisode(
        id=le.id, task=le.task, spec=spec, time=t_new, obs=obs, actions=actions, targets=targets, source=le.source,
        states=None if le.states is None else le.states[prev],
        processed=le.processed, parent=le.parent, n_samples=le.n_samples, replay=dict(le.replay),
    )


def describe_drops(drops: Iterable[Drop]) -> list[str]:
    """One line per dropped episode: ``<id> (<task>): <reason>``."""
    return [f"{d.id} ({d.task}): {d.reason}" for d in drops]
