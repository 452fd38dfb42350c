"""Train BC policies on a dataset: select episodes -> learning data -> one policy per task -> a run.

A **run directory** holds:

* ``config.json``: everything that made the run (dataset, the exact episode ids, training and
  policy settings, spec version, versions of ardemo/torch/numpy, the dropped episodes and why).
  ``ardemo train --config RUN/config.json --out RUN2`` (:func:`train_from_config`) repeats it and,
  on the same machine, gives the same weights bit for bit (seeded init and shuffling, one thread).
* ``<task>.pt``: per task, the network weights with the normalisation statistics, the spec, the
  policy settings, the training scenes (evaluation avoids them) and the longest demonstration.
* ``train_log.json``: the mean loss per epoch per task, samples, wall time.

Training is supervised learning on the fixed-rate data of :mod:`ardemo.learn.data`: Adam,
cosine-decayed learning rate, mini-batches; loss = MSE of the normalised joint targets (relative
to the measured joints, see :mod:`.policy`; or grip-point targets relative to the measured grip
point with ``action_space="ee"``) + binary cross-entropy of the gripper command, over every step
of the chunk (``bc-gmm``: the mixture's loss, :mod:`.gmm`). The data are augmented with copies whose arm joints are perturbed
(observations recomputed with FK), labelled with the same targets: corrective labels for free. With
``TrainConfig.symmetry`` every sample and copy also comes as its images under the y -> -y mirror or
the square's symmetry group (:mod:`.symmetry`; ``bc-gmm``'s default is D4). Small MLPs on
low-dimensional data: seconds to a minute per task on one CPU thread.
"""

from __future__ import annotations

import datetime as _dt
import json
import os
import shlex
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from ..dataset import Dataset
from .data import Drop, LearningEpisode, build_learning_data, describe_drops
from . import gmm
from .errors import LearnError, SymmetryError, require_torch
from .phase import phase_features
from .policy import GRIPPER_ACTION, Normalization, PolicyConfig, input_columns, input_dim, make_network
from .spec import MIRROR_Y_JOINTS, SPEC_VERSION, Spec
from .symmetry import NORM_ON, augment, check_symmetry, group

RUN_FORMAT = "ardemo.learn.run/1"
"""Version of the run directory layout and checkpoint contents."""
CONFIG_FILE = "config.json"
IDLE_KEEP_NEAR_GRIPPER_S = 0.4
"""s: idle steps this soon after a gripper command change are kept (the fingers are moving)."""
LOG_FILE = "train_log.json"


@dataclass(frozen=True)
class TrainConfig:
    """Optimisation settings (stored in ``config.json``).

    Attributes:
        epochs: passes over the training samples.
        seed: seeds weight init and shuffling.
        batch_size: samples per gradient step.
        lr: Adam's initial learning rate (cosine-decayed to 0 over the run).
        weight_decay: Adam's L2 penalty.
        joint_noise: rad, std of the joint perturbation of the extra copies of the data (0: none).
        noise_copies: perturbed copies of every sample; each epoch every sample is drawn from the
            data or one of its copies at random. The labels of a copy are the same next joint
            targets, now relative to the perturbed joints: they say how to get back onto the
            demonstrated path, which plain BC never sees (its errors compound).
        idle_threshold: rad per step; steps whose commanded target moves less are left out of
            training (except just after gripper changes and the final hold; 0: keep all), see
            :func:`active_steps`.
        gripper_lead: the gripper label of step ``k`` is the command of step ``k + lead``: the
            policy closes and opens that many steps (0.12 s) before the demonstrator did, so a
            resting state just before a grasp is labelled with the grasp, not with the wait.
        threads: torch threads (1 keeps runs bit-reproducible and the 2-core machine shared).
        mirror: also train on the mirror image (y -> -y, :meth:`Spec.mirror_y`) of every sample
            and its copies, labels mirrored too: twice the demonstrations for tasks whose scenes
            and plans are symmetric in y (each epoch draws a sample's original or mirror copy).
            The same as ``symmetry="mirror"`` (either sets the other; kept so that runs saved
            with ``mirror=True`` load and mean what they meant).
        symmetry: ``none``, ``mirror``, ``c4`` or ``d4`` (:mod:`.symmetry`): train on the images
            of every sample and its perturbed copies under that group acting on the horizontal
            plane (D4: the 8 symmetries of the square; C4: its 4 rotations), inputs and
            grip-point labels transformed alike. ``c4`` and ``d4`` need ``inputs="relative"``
            and ``action_space="ee"`` (SymmetryError otherwise). Each epoch draws, per sample,
            one of its (image, perturbed copy) pairs at random: the same number of gradient
            steps as without, each sample seen in every image about epochs / 8 times.
        symmetry_norm: ``augmented`` (normalisation statistics of the data and all its images:
            the mean of every horizontal vector is 0 and its x and y share a scale, so the
            normalised inputs transform like the raw ones) or ``data`` (of the data alone).
        task_overrides: task -> settings (field -> value) that differ for that task's policy
            (:meth:`for_task`; ``bc-gmm``'s defaults train push 200 epochs and reach3 without
            symmetry images: :data:`GMM_TRAIN_DEFAULTS`).
    """

    epochs: int = 100
    seed: int = 0
    batch_size: int = 256
    lr: float = 1e-3
    weight_decay: float = 0.0
    joint_noise: float = 0.01
    noise_copies: int = 4
    idle_threshold: float = 0.015
    gripper_lead: int = 6
    threads: int = 1
    mirror: bool = False
    symmetry: str = "none"
    symmetry_norm: str = "augmented"
    task_overrides: dict[str, dict[str, Any]] = field(default_factory=dict)

    def __post_init__(self) -> None:
        if self.mirror and self.symmetry not in ("none", "mirror"):
            raise SymmetryError(f"mirror copies and the {self.symmetry} symmetry exclude each other; give symmetry alone.")
        group(self.symmetry)  # SymmetryError for an unknown name
        if self.symmetry_norm not in NORM_ON:
            raise SymmetryError(f"unknown symmetry normalisation {self.symmetry_norm!r}; use {' or '.join(NORM_ON)}.")
        if self.mirror or self.symmetry == "mirror":
            object.__setattr__(self, "mirror", True)
            object.__setattr__(self, "symmetry", "mirror")
        if not isinstance(self.task_overrides, dict) or not all(isinstance(v, dict) for v in self.task_overrides.values()):
            raise LearnError("per-task training settings must map a task to its settings.")
        object.__setattr__(self, "task_overrides", {str(k): dict(v) for k, v in self.task_overrides.items()})
        for task, ov in self.task_overrides.items():
            bad = set(ov) - {f for f in self.__dataclass_fields__ if f != "task_overrides"}
            if bad:
                raise LearnError(f"{', '.join(sorted(bad))} is not a training setting (per-task settings of {task}).")
            self.for_task(task)  # the same checks for the task's settings
        if self.epochs < 1 or self.batch_size < 1 or not self.lr > 0 or self.threads < 1 or self.joint_noise < 0 or self.noise_copies < 0:
            raise LearnError("epochs, batch size, learning rate and threads must be positive (and the noise not negative).")

    @classmethod
    def for_policy(cls, policy: PolicyConfig, **kwargs: Any) -> TrainConfig:
        """The training defaults for ``policy``: :data:`GMM_TRAIN_DEFAULTS` for a ``bc-gmm`` policy
        with relative inputs and grip-point targets (its own defaults), the dataclass defaults
        otherwise; ``kwargs`` override them for every task (``epochs=None`` or ``symmetry=None``:
        the default)."""
        kwargs = {k: v for k, v in kwargs.items() if v is not None}
        given = set(kwargs)  # a setting given explicitly holds for every task
        if given & {"mirror", "symmetry"}:
            given |= {"mirror", "symmetry"}
        if policy.kind == "bc-gmm" and policy.inputs == "relative" and policy.action_space == "ee":
            for k, v in GMM_TRAIN_DEFAULTS.items():
                kwargs.setdefault(k, v)
        if "task_overrides" not in given:
            kept = {t: {k: v for k, v in ov.items() if k not in given} for t, ov in kwargs.get("task_overrides", {}).items()}
            kwargs["task_overrides"] = {t: ov for t, ov in kept.items() if ov}
        return cls(**kwargs)

    def for_task(self, task: str) -> TrainConfig:
        """The settings ``task``'s policy trains with: these with :attr:`task_overrides`' entry applied."""
        ov = self.task_overrides.get(task)
        if not ov:
            return self
        base = {k: v for k, v in asdict(self).items() if k != "task_overrides"}
        if "mirror" in ov or "symmetry" in ov:  # one setting: the task's own decides
            base.pop("mirror")
            base.pop("symmetry")
        return TrainConfig(**{**base, **ov})


GMM_TRAIN_DEFAULTS: dict[str, Any] = {"symmetry": "d4", "task_overrides": {"push": {"epochs": 200}, "reach3": {"symmetry": "none"}}}
"""Training defaults of ``bc-gmm`` with its default inputs and targets (:meth:`TrainConfig.for_policy`;
``ardemo train``): the images under the square's symmetry group, 100 epochs; push 200 epochs;
reach3 without images (D4 cost it 4 and 6 points on two demonstration sets, D4 with 200 epochs
19). Issue 10's fourth round, docs/learning.md "Symmetry augmentation". The dataclass defaults
(no symmetry, 100 epochs for every task) are what runs saved before stored."""


@dataclass
class TaskReport:
    """How one task's policy trained."""

    task: str
    episodes: int
    samples: int
    epochs: int
    first_loss: float
    final_loss: float
    seconds: float
    losses: list[float] = field(default_factory=list)
    cpu_seconds: float = 0.0
    """CPU time of the training loop (this process): comparable on a loaded machine, unlike ``seconds``."""


@dataclass
class TrainReport:
    """What :func:`train_run` did: per-task reports, the dropped episodes, where things went."""

    run: Path
    tasks: list[TaskReport]
    drops: list[Drop]
    selection_summary: str = ""
    files: list[Path] = field(default_factory=list)
    build_seconds: float = 0.0


ProgressFn = Callable[[str, int, int, float], None]
"""``progress(task, epoch_done, epochs, mean_loss_of_that_epoch)``."""


def select_ids(ds: Dataset, accepted_only: bool = False, task: str | None = None) -> tuple[list[str], str]:
    """The episodes a command uses (complete; rejected never; unreviewed unless
    ``accepted_only``) and the selection's summary line (``Dataset.select``)."""
    sel = ds.select(task=task, accepted_only=accepted_only)
    return list(sel.ids), sel.summary()


def _chunk_labels(ep: LearningEpisode, chunk: int, lead: int = 0) -> tuple[np.ndarray, np.ndarray]:
    """Per step ``k``: the commanded joint targets of steps ``k+1 .. k+chunk`` (T, chunk, 7; past
    the end the last target, i.e. hold) and the gripper commands of steps ``k+lead ..
    k+lead+chunk-1`` (T, chunk; past the end the last)."""
    n = len(ep)
    idx = np.arange(n)[:, None] + np.arange(chunk)[None, :]
    targets = ep.targets[np.minimum(idx + 1, n)]
    grip = ep.actions[np.minimum(idx + lead, n - 1), GRIPPER_ACTION]
    return targets, grip


def key_steps(ep: LearningEpisode) -> np.ndarray:
    """Steps at which the demonstration reaches a key pose: gripper command changes and, for
    reach3, the steps where another waypoint counts as reached (``progress`` changes)."""
    keys = set((np.flatnonzero(np.diff(ep.actions[:, GRIPPER_ACTION]) != 0) + 1).tolist())
    if "progress" in ep.spec.obs_slices():
        prog = ep.spec.obs_field(ep.obs, "progress").sum(axis=1)
        keys |= set((np.flatnonzero(np.diff(prog) > 0) + 1).tolist())
    return np.array(sorted(keys), dtype=int)


def approach_targets(ep: LearningEpisode, chunk: int, speed: float) -> np.ndarray:
    """Chunk labels (T, chunk, 7) like :func:`_chunk_labels`' joint targets, except that before
    each key pose (:func:`key_steps`) the labels move along the demonstrated target path towards
    the key pose at ``speed`` rad per step at least (the demonstrated speed where faster), then
    hold it until the key step; after the key step the demonstrated targets.

    Why: people (and the minimum-jerk demonstrator) decelerate into a grasp or a waypoint, so
    the last centimetres are labelled with near-zero moves and the closed loop comes to rest
    just short of the pose (pick_place: 0.7-3 cm from the block with the fingers open). These
    labels point at the key pose at a minimum speed instead."""
    n = len(ep)
    idx = np.arange(n)[:, None] + np.arange(chunk)[None, :]
    out = ep.targets[np.minimum(idx + 1, n)].copy()
    prev = 0
    for c in key_steps(ep):
        path = ep.targets[prev:c + 1]  # the target path from the previous key to this one
        ds = np.linalg.norm(np.diff(path, axis=0), axis=1)
        arc = np.concatenate([[0.0], np.cumsum(ds)])
        for k in range(prev, c):
            j = k - prev
            m = min(chunk, c - k)  # label steps k+1 .. k+m lie before or at the key step
            step = np.maximum(ds[j:j + m], speed)
            s = np.minimum(arc[j] + np.cumsum(step), arc[-1])
            out[k, :m] = np.stack([np.interp(s, arc, path[:, q]) for q in range(path.shape[1])], axis=1)
        prev = c
    return out


def active_steps(ep: LearningEpisode, idle_threshold: float, lead: int = 0, near_gripper_s: float = IDLE_KEEP_NEAR_GRIPPER_S) -> np.ndarray:
    """Mask (T,) of the steps training uses: every step where the commanded joint target moves
    by at least ``idle_threshold`` rad (L2 over the arm), the ``lead`` steps before a gripper
    command change (their labels are already the new command, see ``TrainConfig.gripper_lead``),
    the change and the ``near_gripper_s`` after it (the fingers are moving), and the hold after
    the last move.

    Why: a person dwells at waypoints, before starting and before pinching, so the demos hold
    many steps where the arm rests in a state from which it later moves on or grasps; their
    labels contradict each other (rest or go?) and a BC policy learns a standstill there. Such
    idle steps are dropped, as OpenVLA and others drop no-op actions; what is left at a resting
    state is the move (or the gripper change) that followed the rest."""
    if idle_threshold <= 0:
        return np.ones(len(ep), dtype=bool)
    speed = np.linalg.norm(ep.actions[:, :GRIPPER_ACTION], axis=1)
    keep = speed >= idle_threshold
    change = np.flatnonzero(np.diff(ep.actions[:, GRIPPER_ACTION]) != 0) + 1
    near = int(round(near_gripper_s / ep.spec.control_dt))
    for c in change:
        keep[max(0, c - lead):c + near + 1] = True
    moving = np.flatnonzero(speed >= idle_threshold)
    if moving.size:
        keep[moving[-1]:] = True
    return keep


def _training_arrays(episodes: list[LearningEpisode], policy: PolicyConfig, train: TrainConfig) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Observations (C, M, D), joint targets (M, H, 7), gripper labels (M, H) and joints (C, M, 7)
    of the training samples; copy 0 is the data, copies 1.. have the arm's joints perturbed
    (Gaussian, ``train.joint_noise`` rad) with FK-consistent observations, so that the labels
    (next targets relative to the measured joints) point back to the demonstrated path."""
    from ..robot.kinematics import FetchKinematics

    spec = episodes[0].spec
    masks = [active_steps(e, train.idle_threshold, train.gripper_lead) for e in episodes]
    obs = np.concatenate([e.obs[m] for e, m in zip(episodes, masks)])
    labels = [_chunk_labels(e, policy.chunk, train.gripper_lead) for e in episodes]
    if policy.approach_speed > 0:
        labels = [(approach_targets(e, policy.chunk, policy.approach_speed), g) for e, (_, g) in zip(episodes, labels)]
    targets = np.concatenate([t[m] for (t, _), m in zip(labels, masks)])
    grip = np.concatenate([g[m] for (_, g), m in zip(labels, masks)])
    joints = spec.obs_field(obs, "joints")
    obs_c, joints_c = [obs], [joints]
    if train.joint_noise > 0 and train.noise_copies > 0:
        rng = np.random.default_rng(train.seed)
        kin = FetchKinematics()
        for _ in range(train.noise_copies):
            q = joints + rng.normal(0.0, train.joint_noise, size=joints.shape)
            ee_pos, ee_quat = kin.fk_many(q)
            obs_c.append(spec.with_arm(obs, q, ee_pos, ee_quat))
            joints_c.append(q)
    if policy.phase:  # latched flags of each episode's own history; the same for every copy
        ph = np.concatenate([phase_features(spec, e.obs, e.actions[:, GRIPPER_ACTION], policy.lift_flag_m)[m] for e, m in zip(episodes, masks)])
        obs_c = [np.concatenate([o, ph], axis=1) for o in obs_c]
    return np.stack(obs_c), targets, grip, np.stack(joints_c)


def _relative_targets(spec: Spec, policy: PolicyConfig, obs_c: np.ndarray, targets: np.ndarray, joints_c: np.ndarray) -> np.ndarray:
    """The regression labels (C, M, H, J) of :func:`_training_arrays`' samples: the next joint
    targets relative to each copy's measured joints (rad, J = 7), or with ``action_space="ee"``
    the grip point at those targets (FK) relative to each copy's measured grip point (m, base
    frame, J = 3; a perturbed copy's grip point is its own FK, :meth:`Spec.with_arm`)."""
    if policy.action_space == "joints":
        return targets[None] - joints_c[:, :, None, :]
    from ..robot.kinematics import FetchKinematics

    m, h = targets.shape[:2]
    pos = FetchKinematics().fk_many(targets.reshape(-1, targets.shape[-1]))[0].reshape(m, h, 3)
    ee = obs_c[..., spec.obs_slices()["ee_pos"]]  # (C, M, 3)
    return pos[None] - ee[:, :, None, :]


def train_policy(
    episodes: list[LearningEpisode], policy: PolicyConfig, train: TrainConfig, progress: ProgressFn | None = None,
) -> tuple[dict[str, Any], TaskReport]:
    """Train one policy on one task's learning data; returns (checkpoint dict, report)."""
    torch = require_torch()
    if not episodes:
        raise LearnError("there are no successful demonstrations to train on.")
    tasks = {e.task for e in episodes}
    if len(tasks) != 1:
        raise LearnError(f"one policy is trained per task; got {', '.join(sorted(tasks))}.")
    task = episodes[0].task
    spec: Spec = episodes[0].spec
    train = train.for_task(task)
    check_symmetry(train.symmetry, policy.inputs, policy.action_space)
    obs_c, targets, grip, joints_c = _training_arrays(episodes, policy, train)
    rel = _relative_targets(spec, policy, obs_c, targets, joints_c)  # (C, M, H, J)
    j = rel.shape[-1]
    n_data = obs_c.shape[0]  # the data and its perturbed copies, before any images
    if train.mirror:  # the mirror image of every copy: copies C .. 2C-1
        flip = MIRROR_Y_JOINTS if policy.action_space == "joints" else np.array([1.0, -1.0, 1.0])
        obs_c = np.concatenate([obs_c, spec.mirror_y(obs_c)])
        rel = np.concatenate([rel, rel * flip])
    elif train.symmetry in ("c4", "d4"):  # copies k*C .. k*C+C-1: the images under element k
        obs_c, rel = augment(spec, obs_c, rel, train.symmetry)
    fit = slice(None) if train.symmetry_norm == "augmented" else slice(0, n_data)
    fit_obs = obs_c[fit][::n_data, :, :spec.obs_dim].reshape(-1, spec.obs_dim)  # the data (not the perturbed copies), each image
    norm = Normalization.fit(fit_obs, rel[fit, :, 0, :].reshape(-1, j), spec)
    extra = obs_c.shape[2] - spec.obs_dim  # phase flags (0/1): not scaled
    norm.obs_mean = np.concatenate([norm.obs_mean, np.zeros(extra)])
    norm.obs_std = np.concatenate([norm.obs_std, np.ones(extra)])
    x = ((obs_c - norm.obs_mean) / norm.obs_std)[..., input_columns(policy, spec)]
    y = np.empty(rel.shape[:3] + (j + 1,))
    y[..., :j] = (rel - norm.act_mean) / norm.act_std
    y[..., j] = (grip > 0)[None].astype(np.float64)

    threads = torch.get_num_threads()
    torch.set_num_threads(train.threads)
    t0, c0 = time.perf_counter(), time.process_time()
    try:
        torch.manual_seed(train.seed)
        gen = torch.Generator().manual_seed(train.seed)
        net = make_network(policy, input_dim(policy, spec))
        X = torch.as_tensor(x, dtype=torch.float32)
        Y = torch.as_tensor(y, dtype=torch.float32)
        copies, m = X.shape[0], X.shape[1]
        steps_per_epoch = max(1, int(np.ceil(m / train.batch_size)))
        opt = torch.optim.Adam(net.parameters(), lr=train.lr, weight_decay=train.weight_decay)
        sched = torch.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=train.epochs * steps_per_epoch)
        bce = torch.nn.BCEWithLogitsLoss()
        losses: list[float] = []
        for epoch in range(train.epochs):
            perm = torch.randperm(m, generator=gen)
            which = torch.randint(0, copies, (m,), generator=gen)
            total = 0.0
            for b in range(steps_per_epoch):
                idx = perm[b * train.batch_size:(b + 1) * train.batch_size]
                c = which[idx]
                xb, yb = X[c, idx], Y[c, idx]
                if policy.kind == "bc-gmm":
                    loss = (gmm.wta if policy.loss == "wta" else gmm.nll)(net(xb), yb[..., :j], yb[..., j], policy.modes, policy.chunk,
                                                                          shared_gripper=policy.shared_gripper, width=j)
                else:
                    out = net(xb).reshape(len(idx), policy.chunk, j + 1)
                    loss = torch.mean((out[..., :j] - yb[..., :j]) ** 2) + bce(out[..., j], yb[..., j])
                opt.zero_grad()
                loss.backward()
                opt.step()
                sched.step()
                total += float(loss.detach()) * len(idx)
            losses.append(total / m)
            if progress is not None:
                progress(task, epoch + 1, train.epochs, losses[-1])
    finally:
        torch.set_num_threads(threads)
    seconds, cpu = time.perf_counter() - t0, time.process_time() - c0
    ckpt = {
        "format": RUN_FORMAT, "task": task, "spec": spec.to_dict(), "policy": policy.to_dict(), "train": asdict(train),
        "norm": norm.to_dict(), "state_dict": net.state_dict(), "max_steps": int(max(len(e) for e in episodes)),
        "train_scenes": [{k: np.asarray(v).tolist() for k, v in e.scene.items()} for e in episodes],
        "episodes": [e.id for e in episodes],
    }
    report = TaskReport(task=task, episodes=len(episodes), samples=m, epochs=train.epochs, first_loss=losses[0],
                        final_loss=losses[-1], seconds=seconds, losses=losses, cpu_seconds=cpu)
    return ckpt, report


def _prepare_out(out: Path) -> Path:
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise LearnError(f"{out} exists and is not a folder.")
    if out.is_dir() and any(out.iterdir()) and not (out / CONFIG_FILE).exists():
        raise LearnError(f"{out} is a non-empty folder that is not a training run; pick another --out.")
    out.mkdir(parents=True, exist_ok=True)
    return out


def _versions() -> dict[str, str]:
    from importlib.metadata import PackageNotFoundError, version

    out = {}
    for pkg in ("ardemo", "torch", "numpy", "mujoco"):
        try:
            out[pkg] = version(pkg)
        except PackageNotFoundError:  # pragma: no cover
            out[pkg] = "?"
    return out


def train_episodes(
    episodes: list[LearningEpisode], out: str | os.PathLike[str], policy: PolicyConfig, train: TrainConfig,
    config: dict[str, Any] | None = None, progress: ProgressFn | None = None,
) -> list[TaskReport]:
    """Train one policy per task of ``episodes`` and write the run to ``out`` (checkpoints, log,
    ``config.json`` = ``config`` plus the settings)."""
    torch = require_torch()
    out = _prepare_out(Path(out))
    reports = []
    by_task: dict[str, list[LearningEpisode]] = {}
    for e in episodes:
        by_task.setdefault(e.task, []).append(e)
    for task in sorted(by_task):
        ckpt, rep = train_policy(by_task[task], policy, train, progress)
        torch.save(ckpt, out / f"{task}.pt")
        reports.append(rep)
    cfg = {
        "format": RUN_FORMAT, "spec_version": SPEC_VERSION, "created": _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds"),
        **(config or {}), "tasks": sorted(by_task), "policy": policy.to_dict(), "train": asdict(train), "versions": _versions(),
    }
    (out / CONFIG_FILE).write_text(json.dumps(cfg, indent=2))
    (out / LOG_FILE).write_text(json.dumps([asdict(r) for r in reports], indent=2))
    return reports


def train_run(
    dataset: str | os.PathLike[str], out: str | os.PathLike[str], policy: PolicyConfig | None = None,
    train: TrainConfig | None = None, *, accepted_only: bool = False, task: str | None = None,
    ids: list[str] | None = None, progress: ProgressFn | None = None, build_progress: Callable[[int], None] | None = None,
    on_selected: Callable[[int], None] | None = None,
) -> TrainReport:
    """``ardemo train``: select the dataset's episodes (or use ``ids``), build learning data,
    train one policy per task into the run directory ``out``.

    LearnError for an empty dataset, a dataset none of whose episodes replays successfully, or
    an unusable ``out``. ``on_selected(n)`` is called with the number of episodes selected
    (before the replays, e.g. to size a progress bar).
    """
    require_torch()  # before minutes of replays, not after
    policy = policy or PolicyConfig()
    train = train or TrainConfig()
    for t in [None, *train.task_overrides]:
        check_symmetry((train if t is None else train.for_task(t)).symmetry, policy.inputs, policy.action_space)
    out = _prepare_out(Path(out))
    ds = Dataset.open(Path(dataset))
    summary = ""
    if ids is None:
        ids, summary = select_ids(ds, accepted_only=accepted_only, task=task)
    if not ids:
        what = f" {task}" if task else ""
        raise LearnError(f"{ds.path} has no complete{what} episodes to train on{'; ' + summary if summary else ''}.")
    if on_selected is not None:
        on_selected(len(ids))
    t0 = time.perf_counter()
    episodes, drops = build_learning_data(ds, ids, progress=build_progress)
    build_s = time.perf_counter() - t0
    if not episodes:
        first = describe_drops(drops[:1])[0]
        raise LearnError(f"none of the {len(ids)} episodes of {ds.path} replays successfully, so there is nothing to train on (e.g. {first}).")
    config = {
        "command": shlex.join(["ardemo", "train", str(ds.path), "--out", str(out), "--policy", policy.kind]
                              + _flag("--epochs", train.epochs, train, ("epochs",)) + _flag("--symmetry", train.symmetry, train, ("symmetry", "mirror"))
                              + ["--seed", str(train.seed), "--action-space", policy.action_space, "--inputs", policy.inputs]
                              + (["--accepted-only"] if accepted_only else [])),
        "dataset": str(Path(ds.path).resolve()), "accepted_only": accepted_only, "task": task, "ids": list(ids),
        "drops": [asdict(d) for d in drops], "selection": summary,
    }
    reports = train_episodes(episodes, out, policy, train, config=config, progress=progress)
    files = [out / CONFIG_FILE, out / LOG_FILE] + [out / f"{r.task}.pt" for r in reports]
    return TrainReport(run=out, tasks=reports, drops=drops, selection_summary=summary, files=files, build_seconds=build_s)


def _flag(flag: str, value: Any, train: TrainConfig, fields: tuple[str, ...]) -> list[str]:
    """``[flag, value]`` for the run's command line, or nothing where a task's own setting of
    ``fields`` differs (``ardemo train`` then uses the policy's per-task defaults)."""
    per_task = any(f in ov for ov in train.task_overrides.values() for f in fields)
    return [] if per_task else [flag, str(value)]


def read_config(path: str | os.PathLike[str]) -> dict[str, Any]:
    """A run's ``config.json`` (``path``: the file or its run directory); LearnError if it is not one."""
    p = Path(path)
    if p.is_dir():
        p = p / CONFIG_FILE
    try:
        cfg = json.loads(p.read_text())
    except FileNotFoundError:
        raise LearnError(f"{p} does not exist; give a training run's folder or its {CONFIG_FILE}.") from None
    except (OSError, ValueError):
        raise LearnError(f"{p} is not a readable training-run config.") from None
    if not isinstance(cfg, dict) or cfg.get("format") != RUN_FORMAT:
        found = cfg.get("format") if isinstance(cfg, dict) else None
        raise LearnError(f"{p} is a run of format {found!r}, not {RUN_FORMAT!r}; retrain it with this ardemo.")
    if cfg.get("spec_version") != SPEC_VERSION:
        raise LearnError(f"{p} was trained with observation/action spec {cfg.get('spec_version')!r}; this ardemo uses {SPEC_VERSION!r}, so retrain it.")
    return cfg


def train_from_config(
    config: str | os.PathLike[str], out: str | os.PathLike[str], progress: ProgressFn | None = None,
    build_progress: Callable[[int], None] | None = None,
) -> TrainReport:
    """Repeat the run that ``config`` (a ``config.json``) describes into ``out``."""
    cfg = read_config(config)
    try:
        policy = PolicyConfig.from_dict(cfg["policy"])
        train = TrainConfig(**cfg["train"])
        dataset, ids = cfg["dataset"], list(cfg["ids"])
    except (KeyError, TypeError) as exc:
        raise LearnError(f"{config} lacks the run setting {exc}; it cannot be repeated.") from None
    return train_run(dataset, out, policy, train, accepted_only=bool(cfg.get("accepted_only")), task=cfg.get("task"),
                     ids=ids, progress=progress, build_progress=build_progress)
