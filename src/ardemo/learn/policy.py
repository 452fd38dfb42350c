"""Behaviour-cloning policies: ``bc`` (an MLP on the current observation) and ``bc-chunk``.

Both map a normalised observation (:class:`~ardemo.learn.spec.Spec`, scaled with the training
data's statistics) to, per action step, the next joint target **relative to the measured joints**
(7, normalised) and one gripper logit (> 0 closes). The runner turns that into the spec's action,
the change of the commanded target: ``a = (q_measured + prediction) - q*_current``. Predicting
targets against the measured joints (not deltas of the previous command) lets training add
perturbed-joint copies of the data with exact corrective labels (:mod:`.train`), and keeps one
step's error from being integrated into the next.

* ``bc``: one action per observation (a chunk of 1), executed every control step.
* ``bc-chunk``: a chunk of ``chunk`` future actions per observation (as ACT and diffusion policy
  predict action sequences; here with a plain MLP and an L2 loss). Executed either with
  **temporal ensembling** (ACT, Zhao et al. 2023): every step a new chunk is predicted and the
  action applied at step ``t`` is the weighted mean of every stored chunk's prediction for ``t``,
  weights ``exp(-m * i)`` with ``i = 0`` the oldest prediction; or with a **receding horizon**:
  predict, apply the first ``receding_steps`` actions open-loop, predict again.
* ``bc-gmm``: the chunk as a **mixture of ``modes`` Gaussians** (:mod:`.gmm`) over the whole
  chunk, trained by relaxed winner-takes-all (or likelihood); at run time the most probable
  component's chunk is committed (never a mean of two components) and executed like
  ``bc-chunk``'s, temporal ensembling by default (successive predictions mostly commit to the
  same component; measured better than a receding horizon). Its input adds the phase flags of :mod:`.phase` (gripper closed so far, released, block moved, lifted) for push and
  pick_place, so "before the grasp" and "after it" are different inputs.

Two options change what every kind sees and predicts (``bc-gmm`` uses both by default since
issue 10's third round; ``bc`` and ``bc-chunk`` do not):

* ``inputs="relative"``: the network sees only translation-invariant features (:data:`RELATIVE_FIELDS`:
  block from the grip point, goal from the block and from the grip point, the grip point's height,
  the finger opening, both orientations, reach3's progress, the phase flags), not the absolute
  joints, grip-point, block or goal positions. Push and pick_place on a table are (almost)
  invariant to where the block is; these inputs let 25 demonstrations cover the workspace.
* ``action_space="ee"``: the network predicts the grip point's next target positions (m, base
  frame) **relative to the measured grip point** instead of joint targets, plus the gripper. The
  runner turns the (ensembled) Cartesian target into a joint target with ardemo's own IK
  (:class:`ardemo.robot.ik.FetchIK`, the stream tracker capture uses, warm-started from the
  measured joints, joint limits and the velocity box of one control step kept; the orientation
  held top-down, ``TOP_DOWN_QUAT``, as every recorded plan and the position-only capture hold
  it) and emits the spec's action (joint delta of the commanded target), so evaluation,
  rollouts and exports are unchanged. The network then need not learn the arm's kinematics.

Needs PyTorch (the ``learn`` extra); :func:`~ardemo.learn.errors.require_torch` says what to
install when it is missing.
"""

from __future__ import annotations

from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

from . import gmm
from .errors import LearnError, require_torch
from .phase import LIFTED_M, PhaseTracker, phase_dim
from .spec import ACTION_DIM, GRIPPER_ACTION, Spec

POLICIES: tuple[str, ...] = ("bc", "bc-chunk", "bc-gmm")
GMM_LOSSES: tuple[str, ...] = ("nll", "wta")
EXECUTIONS: tuple[str, ...] = ("ensemble", "receding")
INPUTS: tuple[str, ...] = ("all", "relative")
ACTION_SPACES: tuple[str, ...] = ("joints", "ee")
RELATIVE_FIELDS: tuple[str, ...] = ("gripper", "ee_quat", "block_quat", "goal_from_ee", "block_from_ee", "goal_from_block", "progress")
"""Spec fields an ``inputs="relative"`` network sees (those the task has), plus the grip point's
height (``ee_pos.z``) and the phase flags."""
EE_TARGET_DIM = 3
"""Target columns of an ``action_space="ee"`` policy: the grip point's x, y, z (m)."""
OBS_STD_FLOOR = 1e-2
"""Smallest standard deviation an observation column is divided by (constant columns, e.g. an
unrotated block's quaternion, would otherwise blow up)."""
ACTION_STD_FLOOR = 1e-4
"""rad: smallest standard deviation of a joint-target column."""


@dataclass(frozen=True)
class PolicyConfig:
    """What network and how it acts (stored with every checkpoint).

    Attributes:
        kind: ``bc``, ``bc-chunk`` or ``bc-gmm``.
        hidden: widths of the hidden layers (ReLU).
        chunk: actions predicted per observation (1 for ``bc``).
        execution: ``bc-chunk``, ``bc-gmm``: ``ensemble`` (temporal ensembling) or ``receding``.
        ensemble_decay: ``m`` of the ensembling weights ``exp(-m * i)``.
        receding_steps: ``receding``: actions applied before predicting again.
        modes: ``bc-gmm``: mixture components over the chunk (1 for the others).
        phase: the input adds the phase flags of :mod:`.phase` (``bc-gmm``'s default).
        approach_speed: rad per step; ``bc-gmm`` training labels the steps before a gripper
            change with a move towards the pose of the change at this speed at least
            (:func:`ardemo.learn.train.approach_targets`; 0: the demonstrated labels).
        shared_gripper: ``bc-gmm``: one gripper logit per chunk step for all components
            instead of one per component (:mod:`.gmm`).
        lift_flag_m: m; with phase inputs, the block height above its start that sets the
            ``lifted`` flag (:mod:`.phase`).
        loss: ``bc-gmm``: ``nll`` (the mixture's likelihood, :func:`ardemo.learn.gmm.nll`) or
            ``wta`` (relaxed winner-takes-all, :func:`ardemo.learn.gmm.wta`).
        inputs: ``all`` (the whole observation) or ``relative`` (:data:`RELATIVE_FIELDS`, see
            the module notes).
        action_space: ``joints`` (joint targets relative to the measured joints, rad) or ``ee``
            (grip-point targets relative to the measured grip point, m, turned into joint
            targets by IK in the runner).
    """

    kind: str = "bc"
    hidden: tuple[int, ...] = (256, 256)
    chunk: int = 1
    execution: str = "ensemble"
    ensemble_decay: float = 0.1
    receding_steps: int = 4
    modes: int = 1
    phase: bool = False
    approach_speed: float = 0.0
    loss: str = "nll"
    lift_flag_m: float = LIFTED_M
    shared_gripper: bool = False
    inputs: str = "all"
    action_space: str = "joints"

    def __post_init__(self) -> None:
        if self.kind not in POLICIES:
            raise LearnError(f"unknown policy {self.kind!r}; use {' or '.join(POLICIES)}.")
        if self.execution not in EXECUTIONS:
            raise LearnError(f"unknown chunk execution {self.execution!r}; use {' or '.join(EXECUTIONS)}.")
        if self.kind == "bc" and self.chunk != 1:
            raise LearnError("a bc policy predicts one action per observation (chunk 1); use bc-chunk for chunks.")
        if self.kind == "bc-chunk" and (self.chunk < 2 or not 1 <= self.receding_steps <= self.chunk):
            raise LearnError("a bc-chunk policy needs a chunk of at least 2 actions and 1 <= receding steps <= chunk.")
        if self.kind == "bc-gmm" and (self.modes < 1 or not 1 <= self.receding_steps <= self.chunk):
            raise LearnError("a bc-gmm policy needs at least 1 mode and 1 <= receding steps <= chunk.")
        if self.kind != "bc-gmm" and (self.modes != 1 or self.phase or self.approach_speed):
            raise LearnError("modes, phase inputs and approach labels belong to bc-gmm policies.")
        if self.loss not in GMM_LOSSES:
            raise LearnError(f"unknown mixture loss {self.loss!r}; use {' or '.join(GMM_LOSSES)}.")
        if self.approach_speed < 0:
            raise LearnError("the approach speed must not be negative.")
        if self.kind != "bc-gmm" and (self.lift_flag_m != LIFTED_M or self.shared_gripper):
            raise LearnError("the lift flag's height and a shared gripper belong to bc-gmm policies.")
        if not self.lift_flag_m > 0:
            raise LearnError("the lift flag's height must be positive.")
        if self.inputs not in INPUTS:
            raise LearnError(f"unknown policy inputs {self.inputs!r}; use {' or '.join(INPUTS)}.")
        if self.action_space not in ACTION_SPACES:
            raise LearnError(f"unknown action space {self.action_space!r}; use {' or '.join(ACTION_SPACES)}.")
        object.__setattr__(self, "hidden", tuple(int(h) for h in self.hidden))

    @classmethod
    def for_kind(cls, kind: str, **kwargs: Any) -> PolicyConfig:
        """The default config of ``kind`` (``bc-chunk``: a chunk of 8 = 0.32 s at 25 Hz;
        ``bc-gmm``: :data:`GMM_DEFAULTS`, a chunk of 16 as 5 modes, temporal ensembling of the
        committed chunks, phase inputs (lift flag at 5 cm), approach labels at 0.005 rad/step,
        winner-takes-all loss, one gripper logit per step shared by the modes, grip-point targets
        with IK in the runner and translation-invariant inputs)."""
        if kind == "bc-gmm":
            for k, v in GMM_DEFAULTS.items():
                kwargs.setdefault(k, v)
        if kind == "bc-chunk":
            kwargs.setdefault("chunk", 8)
        return cls(kind=kind, **kwargs)

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        d["hidden"] = list(self.hidden)
        return d

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> PolicyConfig:
        try:
            return cls(**{**d, "hidden": tuple(d["hidden"])})
        except (KeyError, TypeError):
            raise LearnError("the run's policy settings are malformed; retrain it.") from None


GMM_DEFAULTS: dict[str, Any] = {"chunk": 16, "modes": 5, "phase": True, "execution": "ensemble", "receding_steps": 8, "approach_speed": 0.005, "loss": "wta",
                                "shared_gripper": True, "lift_flag_m": 0.05, "action_space": "ee", "inputs": "relative"}
"""``bc-gmm``'s defaults (:meth:`PolicyConfig.for_kind`), chosen on the first 30 evaluation scenes
of the bench, training seed 0, and measured on all 50 with 3 seeds (docs/learning.md). A run
stores its settings, so runs trained before ``shared_gripper`` and ``lift_flag_m``, or before
``action_space`` and ``inputs`` were defaults, load with what they were trained with (the
dataclass defaults: per-component gripper logits, lift flag at 2 cm; joint targets, every
observation column)."""


@dataclass
class Normalization:
    """Scaling of observations and joint deltas (the gripper command is not scaled)."""

    obs_mean: NDArray[np.float64]
    obs_std: NDArray[np.float64]
    act_mean: NDArray[np.float64]
    act_std: NDArray[np.float64]

    @classmethod
    def fit(cls, obs: NDArray[np.float64], actions: NDArray[np.float64], spec: Spec) -> Normalization:
        """From training observations (M, D) and targets (M, J: 7 joint targets or 3 grip-point
        coordinates; further columns are ignored). Observations: per-column mean, but one scale
        per spec field (the root mean square of its columns' standard deviations), so a column
        that barely moved in the demonstrations (a roll joint, a quaternion component) is not
        blown up and small closed-loop deviations in it stay small."""
        std = obs.std(axis=0)
        scale = np.empty_like(std)
        for sl in spec.obs_slices().values():
            scale[sl] = np.sqrt(np.mean(std[sl] ** 2))
        targets = actions[:, :GRIPPER_ACTION]
        return cls(
            obs_mean=obs.mean(axis=0), obs_std=np.maximum(scale, OBS_STD_FLOOR),
            act_mean=targets.mean(axis=0), act_std=np.maximum(targets.std(axis=0), ACTION_STD_FLOOR),
        )

    def to_dict(self) -> dict[str, list[float]]:
        return {k: np.asarray(v, dtype=np.float64).tolist() for k, v in self.__dict__.items()}

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> Normalization:
        return cls(**{k: np.asarray(d[k], dtype=np.float64) for k in ("obs_mean", "obs_std", "act_mean", "act_std")})


def input_columns(cfg: PolicyConfig, spec: Spec) -> NDArray[np.int64]:
    """Which columns of ``[observation | phase flags]`` (normalised) the network sees: all of
    them, or with ``inputs="relative"`` those of :data:`RELATIVE_FIELDS`, ``ee_pos.z`` and the
    phase flags."""
    n_phase = phase_dim(spec) if cfg.phase else 0
    if cfg.inputs == "all":
        return np.arange(spec.obs_dim + n_phase)
    sl = spec.obs_slices()
    cols = [sl["ee_pos"].start + 2]
    for name in RELATIVE_FIELDS:
        if name in sl:
            cols += list(range(sl[name].start, sl[name].stop))
    cols += list(range(spec.obs_dim, spec.obs_dim + n_phase))
    return np.array(sorted(cols), dtype=np.int64)


def input_dim(cfg: PolicyConfig, spec: Spec) -> int:
    """Width of the network's input (:func:`input_columns`)."""
    return len(input_columns(cfg, spec))


def target_dim(cfg: PolicyConfig) -> int:
    """Target columns per chunk step before the gripper logit: 7 joints, or 3 with ``action_space="ee"``."""
    return EE_TARGET_DIM if cfg.action_space == "ee" else GRIPPER_ACTION


def make_network(cfg: PolicyConfig, obs_dim: int) -> Any:
    """The MLP: obs_dim (:func:`input_dim`) -> hidden... -> chunk * (targets + 1) outputs
    (normalised targets, gripper logit; :func:`target_dim`), or ``bc-gmm``'s mixture
    (:func:`ardemo.learn.gmm.output_dim`)."""
    torch = require_torch()
    layers: list[Any] = []
    width = obs_dim
    for h in cfg.hidden:
        layers += [torch.nn.Linear(width, h), torch.nn.ReLU()]
        width = h
    j = target_dim(cfg)
    out = gmm.output_dim(cfg.modes, cfg.chunk, cfg.shared_gripper, j) if cfg.kind == "bc-gmm" else cfg.chunk * (j + 1)
    layers.append(torch.nn.Linear(width, out))
    return torch.nn.Sequential(*layers)


@dataclass
class PolicyRunner:
    """A trained network acting in closed loop on one episode at a time (numpy in, numpy out).
    ``spec``: the run's spec (needed for phase inputs, relative inputs and grip-point targets)."""

    net: Any
    cfg: PolicyConfig
    norm: Normalization
    spec: Spec | None = None
    _history: list[tuple[int, NDArray[np.float64]]] = field(default_factory=list)
    _plan: NDArray[np.float64] | None = None
    _t: int = 0
    _phase: PhaseTracker | None = None
    _phase_now: NDArray[np.float64] | None = None
    _cols: NDArray[np.int64] | None = None
    _ik: Any = None
    last_ik: Any = None
    """``action_space="ee"``: the :class:`~ardemo.robot.ik.IKResult` of the last step (None before)."""
    last_ee_target: NDArray[np.float64] | None = None
    """``action_space="ee"``: the grip-point target (m, base frame) the last step's IK solved for."""

    def __post_init__(self) -> None:
        needs_spec = self.cfg.phase or self.cfg.inputs != "all" or self.cfg.action_space != "joints"
        if needs_spec and self.spec is None:
            raise LearnError("a policy with phase inputs, relative inputs or grip-point targets needs its spec to act.")
        if self.cfg.phase:
            self._phase = PhaseTracker(self.spec, lifted_m=self.cfg.lift_flag_m)
        if self.spec is not None:
            self._cols = input_columns(self.cfg, self.spec)
        if self.cfg.action_space == "ee":
            from ..robot.ik import FetchIK

            self._ik = FetchIK()

    def reset(self) -> None:
        """Forget the previous episode's chunks (and phase)."""
        self._history.clear()
        self._plan = None
        self._t = 0
        self.last_ik = self.last_ee_target = None
        if self._phase is not None:
            self._phase.reset()

    def predict_chunk(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """(chunk, J + 1) for one observation: absolute targets -- joint targets (rad, J = 7) or,
        with ``action_space="ee"``, grip-point positions (m, base frame, J = 3) -- and the gripper
        logit (``bc-gmm``: the most probable mode's chunk). With phase inputs, :meth:`act`
        supplies the episode's phase; called directly, the phase is that of the current episode
        so far."""
        torch = require_torch()
        obs = np.asarray(obs, dtype=np.float64)
        x = obs if self._phase is None else np.concatenate([obs, self._phase_now if self._phase_now is not None else self._phase.features(obs)])
        x = (x - self.norm.obs_mean) / self.norm.obs_std
        if self._cols is not None:
            x = x[self._cols]
        with torch.no_grad():
            out = self.net(torch.as_tensor(x, dtype=torch.float32)[None]).numpy().astype(np.float64)[0]
        j = target_dim(self.cfg)
        if self.cfg.kind == "bc-gmm":
            mu, grip, _ = gmm.decode(out, self.cfg.modes, self.cfg.chunk, self.cfg.shared_gripper, j)
            y = np.concatenate([mu, grip[:, None]], axis=1)
        else:
            y = out.reshape(self.cfg.chunk, j + 1)
        here = self.spec.obs_field(obs, "ee_pos") if self.cfg.action_space == "ee" else obs[:GRIPPER_ACTION]
        y[:, :j] = here + y[:, :j] * self.norm.act_std + self.norm.act_mean
        return y

    def _joint_target(self, y: NDArray[np.float64], obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The joint target (rad) for this step's ensembled prediction ``y[:J]``: itself, or with
        grip-point targets the IK's answer for that position (top-down), one stream step of one
        control period from the measured joints (velocity box and joint limits kept)."""
        if self.cfg.action_space == "joints":
            return y[:GRIPPER_ACTION]
        from ..robot.fetch import TOP_DOWN_QUAT

        assert self.spec is not None
        self.last_ee_target = y[:EE_TARGET_DIM].copy()
        self._ik.reset(obs[:GRIPPER_ACTION])
        self.last_ik = self._ik.track(self.last_ee_target, TOP_DOWN_QUAT, dt=self.spec.control_dt)
        return self.last_ik.joints

    def act(self, obs: NDArray[np.float64], target: NDArray[np.float64]) -> NDArray[np.float64]:
        """The spec action (8,) for this control step: the change of the commanded joint target
        ``target`` (rad; the env's ``sim.target``) and the gripper command (+1 close / -1 open).
        ``obs`` starts with the measured joints (the spec's first field)."""
        t = self._t
        self._t += 1
        obs = np.asarray(obs, dtype=np.float64)
        if self._phase is not None:
            self._phase_now = self._phase.features(obs)
        if self.cfg.chunk == 1:
            y = self.predict_chunk(obs)[0]
        elif self.cfg.execution == "receding":
            k = t % self.cfg.receding_steps
            if k == 0 or self._plan is None:
                self._plan = self.predict_chunk(obs)
            y = self._plan[k].copy()
        else:
            self._history.append((t, self.predict_chunk(obs)))
            self._history = [(s, c) for s, c in self._history if t - s < self.cfg.chunk]
            preds = np.array([c[t - s] for s, c in self._history])  # oldest first
            w = np.exp(-self.cfg.ensemble_decay * np.arange(len(preds)))
            y = (w[:, None] * preds).sum(axis=0) / w.sum()
        a = np.empty(ACTION_DIM)
        a[:GRIPPER_ACTION] = self._joint_target(y, obs) - np.asarray(target, dtype=np.float64)
        a[GRIPPER_ACTION] = 1.0 if y[-1] > 0 else -1.0
        if self._phase is not None:
            self._phase.commanded(a[GRIPPER_ACTION])
            self._phase_now = None
        return a
