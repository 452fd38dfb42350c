"""Evaluate a trained policy in closed loop on fresh random scenes of ardemo's gymnasium envs.

Each evaluation episode draws a scene with the task's own sampler from a seed derived from the
evaluation ``seed`` and the episode index; a draw that coincides (within 1 mm) with one of the
run's training scenes is redrawn, so the scenes are never ones the policy was trained on. The
arm starts at ``HOME_JOINTS`` with the gripper open (the demonstrations' start), the env is the
registered ``ardemo/FetchJoint*-v0`` one (25 Hz, joint-delta actions) and the policy observes it
through the run's :class:`~ardemo.learn.spec.Spec`.

Success (the task's criteria, :class:`ardemo.sim.criteria.Tracker`):

* reach3: all three waypoints reached in order (2 cm); the episode ends there.
* push: the block within 5 cm of the goal, held for :data:`HOLD_STEPS` steps (0.4 s, so a block
  that is merely pushed through the goal does not count); or within 5 cm at the time limit.
* pick_place: the block released (a grasp, then the gripper opened) within 5 cm of the goal and
  still there, held for :data:`HOLD_STEPS` steps; or so at the time limit. A block still held at
  the goal does not count (the stock env would count it).

An episode also ends (unsuccessful unless the criterion holds at that moment) when the policy
has stalled: its commanded joint target moved less than :data:`STALL_RAD` over the last 2 s and
the gripper command did not change (a deterministic policy at a fixed point of the closed loop
stays there; this only saves the time until the limit).

The time limit is ``1.5 x`` the longest training demonstration (in control steps), at most the
env's 500 steps (20 s). ``final_distance``: block to goal (push, pick_place) or the worst
closest approach of a waypoint (reach3), metres, as the replay judge reports it.

Rollouts can be saved as episodes in the standard schema (``source = "policy"``): ``/joints`` is
the commanded joint target at every step (as recorded demonstrations hold the IK's commands),
``/ee_pos``/``/ee_quat`` FK of it, ``/gripper`` the command, ``/scene`` the scene; so replaying a
saved rollout with :func:`ardemo.sim.replay_episode` repeats it, and it can be judged like a demo.
"""

from __future__ import annotations

import os
from collections.abc import Callable
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset, Episode, EpisodeMeta, new_episode_id
from ..robot.fetch import ARM_JOINTS, FIXED_JOINTS, HOME_JOINTS
from ..robot.kinematics import FetchKinematics
from ..sim.criteria import sample_scene
from ..sim.env import MAX_EPISODE_STEPS, FetchJointEnv
from ..sim.scene import check_task
from .errors import LearnError, require_torch
from .policy import Normalization, PolicyConfig, PolicyRunner, input_dim, make_network
from .spec import GRIPPER_ACTION, Spec, spec_for
from .train import RUN_FORMAT, read_config

HOLD_STEPS = 10
"""Control steps (0.4 s) a push/pick_place success must hold before the episode ends early."""
HORIZON_FACTOR = 1.5
STALL_STEPS = 50
STALL_RAD = 1e-3
"""An episode whose commanded target moved less than this (rad, any joint) over the last
:data:`STALL_STEPS` steps (2 s) with the gripper command unchanged has stalled and ends there."""
SCENE_CLASH_M = 1e-3
EVAL_SALT = 0xE7A1


@dataclass
class EvalRow:
    """One evaluation episode: ``{run, task, episode, success, final_distance, steps}`` + its seed."""

    run: str
    task: str
    episode: int
    success: bool
    final_distance: float
    steps: int
    scene_seed: int
    rollout: str = ""

    def to_dict(self) -> dict[str, Any]:
        return asdict(self)


@dataclass
class LoadedPolicy:
    """A run's policy for one task, ready to act."""

    run: Path
    task: str
    spec: Spec
    runner: PolicyRunner
    max_steps: int
    train_scenes: list[dict[str, Any]]


def load_policy(run: str | os.PathLike[str], task: str) -> LoadedPolicy:
    """Load ``run``'s policy for ``task``; LearnError for a run of another format, policy or spec
    version, or a task it was not trained on."""
    torch = require_torch()
    run = Path(run)
    check_task(task)
    cfg = read_config(run)
    tasks = list(cfg.get("tasks", []))
    if task not in tasks:
        raise LearnError(f"the run {run} was trained on {', '.join(tasks) or 'nothing'}, not on {task}.")
    path = run / f"{task}.pt"
    try:
        ckpt = torch.load(path, map_location="cpu", weights_only=True)
    except FileNotFoundError:
        raise LearnError(f"the run {run} has no {path.name}; retrain it.") from None
    except Exception:  # torch raises many types for a damaged file  # noqa: BLE001
        raise LearnError(f"{path} is not a readable checkpoint; retrain the run.") from None
    if not isinstance(ckpt, dict) or ckpt.get("format") != RUN_FORMAT:
        raise LearnError(f"{path} is a checkpoint of another format ({ckpt.get('format') if isinstance(ckpt, dict) else '?'}); retrain the run.")
    spec = spec_for(task, float(ckpt["spec"].get("control_dt", 0.04)))
    spec.check_same(ckpt["spec"], where=f"the run {run}")
    policy = PolicyConfig.from_dict(ckpt["policy"])
    net = make_network(policy, input_dim(policy, spec))
    try:
        net.load_state_dict(ckpt["state_dict"])
    except (RuntimeError, KeyError):
        raise LearnError(f"the weights in {path} do not fit a {policy.kind} network; retrain the run.") from None
    net.eval()
    runner = PolicyRunner(net=net, cfg=policy, norm=Normalization.from_dict(ckpt["norm"]), spec=spec)
    return LoadedPolicy(run=run, task=task, spec=spec, runner=runner, max_steps=int(ckpt["max_steps"]),
                        train_scenes=list(ckpt.get("train_scenes", [])))


def _scene_key(scene: dict[str, Any]) -> np.ndarray:
    keys = ("waypoints",) if "waypoints" in scene else ("block_pos", "goal_pos")
    return np.concatenate([np.asarray(scene[k], dtype=np.float64).reshape(-1) for k in keys])


def eval_scenes(task: str, n: int, seed: int, avoid: list[dict[str, Any]] = ()) -> list[tuple[int, dict[str, np.ndarray]]]:
    """``n`` (seed, scene) pairs of ``task`` from the evaluation ``seed``; scenes within 1 mm of
    one in ``avoid`` (the training scenes) are redrawn."""
    avoid_keys = [_scene_key(s) for s in avoid]
    task_salt = sum((i + 1) * ord(c) for i, c in enumerate(task))
    out = []
    for i in range(n):
        for attempt in range(100):
            s = int(np.random.SeedSequence([EVAL_SALT, seed, task_salt, i, attempt]).generate_state(1)[0])
            scene = sample_scene(task, np.random.default_rng(s))
            k = _scene_key(scene)
            if not any(k.shape == a.shape and np.max(np.abs(k - a)) < SCENE_CLASH_M for a in avoid_keys):
                out.append((s, scene))
                break
        else:  # pragma: no cover - 100 clashes in a row cannot happen with continuous draws
            raise LearnError("could not draw an evaluation scene unlike the training scenes.")
    return out


@dataclass
class Rollout:
    """One closed-loop episode: the verdict and what was commanded."""

    success: bool
    final_distance: float
    steps: int
    targets: np.ndarray
    gripper: np.ndarray


def _placed(tr: Any, grasped_once: bool, closed: bool) -> bool:
    """pick_place: grasped, released, and the task's verdict on the release holds."""
    return grasped_once and not closed and tr.release_distance is not None and tr.episode_success()


def rollout(pol: LoadedPolicy, env: FetchJointEnv, scene: dict[str, np.ndarray], max_steps: int) -> Rollout:
    """Run the policy from ``HOME_JOINTS`` in ``scene`` until success (see the module docstring)
    or ``max_steps``."""
    spec, runner, task = pol.spec, pol.runner, pol.task
    env.reset(options={"scene": scene, "joints": HOME_JOINTS})
    runner.reset()
    tr = env.tracker
    targets = [env.sim.target.copy()]
    grip = [0]
    closed = grasped_once = False
    held = 0
    success = False
    steps = 0
    for steps in range(1, max_steps + 1):
        a = runner.act(spec.observe(env.sim, tr.n_reached), env.sim.target)
        env.step(a)
        closed = bool(a[GRIPPER_ACTION] > 0)
        grasped_once |= closed
        targets.append(env.sim.target.copy())
        grip.append(int(closed))
        ok = _placed(tr, grasped_once, closed) if task == "pick_place" else tr.success_now()
        held = held + 1 if ok else 0
        if ok and (task == "reach3" or held >= HOLD_STEPS):
            success = True
            break
        if steps > STALL_STEPS and len(set(grip[-STALL_STEPS - 1:])) == 1 and np.max(np.abs(targets[-1] - targets[-STALL_STEPS - 1])) < STALL_RAD:
            break  # stalled: a deterministic policy at a fixed point of the loop stays there
    if not success:
        success = _placed(tr, grasped_once, closed) if task == "pick_place" else tr.success_now()
    return Rollout(success=bool(success), final_distance=float(tr.episode_distance()), steps=steps,
                   targets=np.array(targets), gripper=np.array(grip, dtype=np.uint8))


def rollout_episode(pol: LoadedPolicy, ro: Rollout, scene: dict[str, np.ndarray], kin: FetchKinematics) -> Episode:
    """A rollout as an episode of the standard schema (``source = "policy"``)."""
    n = len(ro.targets)
    ee_pos, ee_quat = kin.fk_many(ro.targets)
    meta = EpisodeMeta(
        id=new_episode_id(pol.task), task=pol.task, joint_names=list(ARM_JOINTS), source="policy", device=f"policy:{pol.runner.cfg.kind}",
        operator=str(pol.run), fixed_joints=dict(FIXED_JOINTS), complete=True,
    )
    return Episode(
        meta=meta, time=np.arange(n) * pol.spec.control_dt, ee_pos=ee_pos, ee_quat=ee_quat, joints=ro.targets,
        gripper=ro.gripper, pinch=np.full(n, np.nan, dtype=np.float32), tracked=np.ones(n, dtype=bool),
        ik_error=np.zeros(n, dtype=np.float32), scene={k: np.asarray(v, dtype=np.float64).copy() for k, v in scene.items()},
    )


_WORKER_POLICIES: dict[tuple[int, str, str], tuple[LoadedPolicy, FetchJointEnv]] = {}
"""(pid, run, task) -> the policy and env a worker process evaluates with (loaded once per
process; many episodes run per worker)."""


@dataclass(frozen=True)
class EvalJob:
    """One item of :func:`evaluate` over an ``ardemo.run`` executor: roll the run's ``task``
    policy out in one ``(index, seed, scene)``. Picklable; returns the :class:`Rollout`."""

    run: str
    task: str
    horizon: int

    def __call__(self, item: tuple[int, int, dict[str, np.ndarray]]) -> Rollout:
        torch = require_torch()
        key = (os.getpid(), self.run, self.task)
        if key not in _WORKER_POLICIES:
            pol = load_policy(self.run, self.task)
            _WORKER_POLICIES[key] = (pol, FetchJointEnv(self.task, control_dt=pol.spec.control_dt))
        pol, env = _WORKER_POLICIES[key]
        threads = torch.get_num_threads()
        torch.set_num_threads(1)
        try:
            return rollout(pol, env, item[2], self.horizon)
        finally:
            torch.set_num_threads(threads)


def evaluate(
    run: str | os.PathLike[str], task: str, episodes: int = 50, seed: int = 0, *,
    save_rollouts: str | os.PathLike[str] | None = None, video_dir: str | os.PathLike[str] | None = None,
    videos: int = 3, max_steps: int | None = None, progress: Callable[[int], None] | None = None,
    executor: Any = None,
) -> list[EvalRow]:
    """``ardemo eval``: ``episodes`` closed-loop episodes of ``run``'s ``task`` policy on fresh
    scenes (see the module docstring); rows in episode order. ``save_rollouts``: a dataset
    folder (created or appended to) that receives every rollout; ``video_dir``: MP4s of the first
    ``videos`` rollouts. ``executor``: an ``ardemo.run`` executor to fan the episodes out on
    (local processes, Ray); None: one after another in this process."""
    from ..run import InlineExecutor

    if episodes < 1:
        raise LearnError("evaluate at least one episode.")
    pol = load_policy(run, task)
    horizon = max_steps or min(MAX_EPISODE_STEPS, int(np.ceil(HORIZON_FACTOR * pol.max_steps)))
    scenes = eval_scenes(task, episodes, seed, pol.train_scenes)
    out_ds = Dataset.open_or_create(Path(save_rollouts), name="policy-rollouts") if save_rollouts is not None else None
    job = EvalJob(str(run), task, horizon)
    items = [(i, s, scene) for i, (s, scene) in enumerate(scenes)]
    ex = executor or InlineExecutor()
    try:
        outcomes = ex.map(job, items, progress=None if progress is None else (lambda done, total: progress(1)))
    finally:
        if executor is None:
            ex.close()
        for k in [k for k in _WORKER_POLICIES if k[0] == os.getpid()]:
            _WORKER_POLICIES.pop(k)[1].close()
    kin = FetchKinematics()
    rows: list[EvalRow] = []
    for o in outcomes:
        i, s, scene = o.item
        if not o.ok:
            raise LearnError(f"evaluation episode {i} of {task} failed: {o.error}")
        ro: Rollout = o.value
        rid = ""
        if out_ds is not None or (video_dir is not None and i < videos):
            ep = rollout_episode(pol, ro, scene, kin)
            if out_ds is not None:
                rid = out_ds.write_episode(ep)
            if video_dir is not None and i < videos:
                from ..sim.video import render_episode_video

                render_episode_video(ep, Path(video_dir) / f"{task}-{i:03d}-{'success' if ro.success else 'failure'}.mp4")
        rows.append(EvalRow(run=str(run), task=task, episode=i, success=ro.success, final_distance=ro.final_distance,
                            steps=ro.steps, scene_seed=s, rollout=rid))
    return rows


def success_rate(rows: list[EvalRow]) -> float:
    """Fraction of successful rows (0 for none)."""
    return float(np.mean([r.success for r in rows])) if rows else 0.0
