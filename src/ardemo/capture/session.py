"""CaptureSession: one pipeline HandFrame -> retarget -> IK track -> sample, for every source.

The synthetic demonstrator, the WebXR server and the ROS-TCP endpoint all feed this class, so the
embedded default exercises the live code path. Each call returns :class:`Feedback` (the twin's
joints and whether the target is feasible) that a headset shows to its wearer; while a take is
recording, each call also appends one sample to the episode (streamed to the dataset's writer, or
kept in memory when the session has no dataset).

A sample is *reachable* when the IK residual position error is at most ``REACHABLE_POS_TOL``
(2 mm) and the orientation error at most ``REACHABLE_ROT_TOL``; the episode stores the residual in
``/ik_error``, so ``ik_error <= 2 mm`` is the recorded form of that flag.
"""

from __future__ import annotations

import threading
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..dataset import Dataset, Episode, EpisodeMeta
from ..dataset.schema import new_episode_id
from ..errors import ArdemoError
from ..hands.calibration import Calibration
from ..hands.frame import HandFrame
from ..hands.joints import WEBXR_JOINTS
from ..hands.retarget import EECommand, RetargetConfig, Retargeter
from ..robot.fetch import ARM_JOINTS, FIXED_JOINTS, MJCF_PREFIX
from ..robot.ik import FetchIK
from ..transforms import quat_normalize

REACHABLE_POS_TOL = 0.002
"""m: a sample whose IK residual is within this is marked reachable."""
REACHABLE_ROT_TOL = np.deg2rad(2.0)
"""rad: orientation residual allowed for a reachable sample."""
WARN_POS_ERROR = 0.01
"""m: above this IK residual the headset shows a warning."""


@dataclass(frozen=True)
class Feedback:
    """What one frame produced, for the headset and the console (robot base frame, SI units)."""

    t: float
    joints: NDArray[np.float64]
    target_pos: NDArray[np.float64]
    target_quat: NDArray[np.float64]
    achieved_pos: NDArray[np.float64]
    achieved_quat: NDArray[np.float64]
    gripper: int
    pinch: float
    tracked: bool
    reachable: bool
    pos_error: float
    rot_error: float
    at_limit: bool
    reason: str
    """"" when fine, else one of "untracked", "out of reach", "joint limit", "ik error"."""
    recording: bool
    sample_index: int | None
    """Index of the sample appended to the open take, None when not recording (or dropped)."""

    def to_json(self) -> dict:
        """JSON-able dict (lists of floats; quaternions stay w-first)."""
        out = {}
        for k, v in self.__dict__.items():
            out[k] = v.tolist() if isinstance(v, np.ndarray) else v
        return out


@dataclass
class _Take:
    episode_id: str
    t0: float | None = None
    last_t: float = -np.inf
    n: int = 0
    dropped: int = 0
    rows: dict[str, list] = field(default_factory=lambda: {k: [] for k in ("t", "ee_pos", "ee_quat", "joints", "gripper", "pinch", "tracked", "ik_error", "hand")})


class CaptureSession:
    """Turn a stream of hand frames (or EE poses) into IK joints, feedback and recorded episodes.

    Args:
        task: task name recorded with each take (``reach3``, ``push``, ``pick_place``, ...).
        source: ``synthetic``, ``webxr``, ``ros-tcp`` or ``import`` (the episode's ``source``).
        device, operator: recorded as episode attributes.
        dataset: where takes are written (incrementally, crash-safe); None keeps them in memory
            (:attr:`last_episode`).
        calibration: headset world -> robot base; identity if None.
        scene: the task scene (schema ``/scene`` keys, base frame) stored with each take.
        retarget: retargeting options (grasp point, orientation mode, pinch thresholds, filter).
        ik: an IK solver to use (one per session: it keeps the stream's warm start).
        record_hand: store the raw 25 joints in ``/hand`` when the source provides them.
        flush_interval_s: the longest time (s) a recorded sample waits in memory before it is in
            the take's fsynced journal (what a crash or SIGKILL can lose at most, plus one fsync).
        live_view_interval_s: how often (s) the take's SWMR live view is updated (None: at every
            flush; ``math.inf``: no live view, as the live server records, see ``dataset/writer.py``).
    """

    def __init__(
        self,
        task: str,
        source: str = "synthetic",
        device: str = "",
        operator: str = "",
        dataset: Dataset | None = None,
        calibration: Calibration | None = None,
        scene: dict | None = None,
        retarget: RetargetConfig | None = None,
        ik: FetchIK | None = None,
        record_hand: bool = True,
        flush_interval_s: float = 1.0,
        live_view_interval_s: float | None = None,
    ) -> None:
        self.task = task
        self.source = source
        self.device = device
        self.operator = operator
        self.dataset = dataset
        self.calibration = calibration if calibration is not None else Calibration.identity()
        self.scene = {k: np.asarray(v, dtype=np.float64) for k, v in (scene or {}).items()}
        self.retarget_config = retarget if retarget is not None else RetargetConfig()
        self.retargeter = Retargeter(self.retarget_config, self.calibration)
        self.ik = ik if ik is not None else FetchIK()
        self.record_hand = record_hand
        self.flush_interval_s = float(flush_interval_s)
        self.live_view_interval_s = live_view_interval_s
        self._lock = threading.RLock()
        self._take: _Take | None = None
        self._writer = None
        self._last_t: float | None = None
        self.last_episode: Episode | None = None
        self.last_feedback: Feedback | None = None
        self.frames_in = 0
        self.takes: list[str] = []

    # -- configuration -------------------------------------------------------------------------
    def set_calibration(self, calibration: Calibration) -> None:
        """Use a new headset -> base calibration from the next frame on (not inside a take)."""
        with self._lock:
            if self.recording:
                raise ArdemoError("cannot change the calibration while a take is recording; stop it first.")
            retargeter = Retargeter(self.retarget_config, calibration)  # first: a bad one changes nothing
            self.calibration = calibration
            self.retargeter = retargeter

    @property
    def recording(self) -> bool:
        return self._take is not None

    @property
    def current_episode_id(self) -> str | None:
        return None if self._take is None else self._take.episode_id

    # -- the pipeline ----------------------------------------------------------------------------
    def step(self, frame: HandFrame) -> Feedback:
        """Retarget one hand frame, solve IK, and record a sample if a take is open."""
        with self._lock:
            cmd = self.retargeter.step(frame)
            hand = frame.as_array() if (self.record_hand and frame.tracked) else None
            return self._process(cmd, hand)

    def step_ee(self, t: float, pos: ArrayLike, quat: ArrayLike, gripper: int | None = None, tracked: bool = True) -> Feedback:
        """Feed an EE target directly (base frame; ROS-TCP goals). ``gripper`` None holds the last state."""
        with self._lock:
            pos = np.asarray(pos, dtype=np.float64)
            quat = quat_normalize(np.asarray(quat, dtype=np.float64))
            last = self.last_feedback
            if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
                raise ArdemoError("EE target has NaN or infinite values.")
            g = int(gripper) if gripper is not None else (last.gripper if last is not None else 0)
            cmd = EECommand(t=float(t), pos=pos, quat=quat, gripper=g, pinch=float("nan"), tracked=bool(tracked), hand_pos=np.full(3, np.nan))
            return self._process(cmd, None)

    def _beyond_reach(self, pos: NDArray[np.float64]) -> bool:
        """Whether a grip target (base frame, m) is farther from the shoulder than the stretched
        arm reaches (the sphere of the grip point around the shoulder pan joint at zero angles)."""
        if self._reach is None:
            kin = self.ik.kin
            q = np.zeros(len(ARM_JOINTS))
            shoulder = kin.body_pose(MJCF_PREFIX + "shoulder_pan_link", q)[:3, 3]
            CaptureSession._reach = (shoulder, float(np.linalg.norm(kin.fk(q).pos - shoulder)))
        shoulder, reach = self._reach
        return bool(np.linalg.norm(np.asarray(pos) - shoulder) > reach)

    _reach: tuple[NDArray[np.float64], float] | None = None

    def _process(self, cmd: EECommand, hand: NDArray[np.float32] | None) -> Feedback:
        self.frames_in += 1
        dt = None if self._last_t is None else cmd.t - self._last_t
        if dt is not None and dt <= 0:
            dt = None
        self._last_t = cmd.t
        res = self.ik.track(cmd.pos, cmd.quat, dt=dt)
        # the IK already has the pose of the joints it answered (no second FK)
        achieved_pose = getattr(self.ik, "achieved_pose", None)
        achieved = achieved_pose(res) if achieved_pose is not None else self.ik.kin.fk(res.joints)
        reachable = bool(res.pos_error <= REACHABLE_POS_TOL and res.rot_error <= REACHABLE_ROT_TOL)
        if not cmd.tracked:
            reason = "untracked"
        elif res.pos_error > WARN_POS_ERROR and self._beyond_reach(cmd.pos):
            reason = "out of reach"  # no arm pose gets there, whatever the joints are doing
        elif res.pos_error > WARN_POS_ERROR and not res.velocity_limited:
            reason = "joint limit" if res.at_limit else "out of reach"
        elif res.at_limit and not reachable:
            reason = "joint limit"
        elif res.pos_error > WARN_POS_ERROR:
            reason = "ik error"  # still converging (velocity limited) towards a target within reach
        else:
            reason = ""
        index = self._record(cmd, res.joints, float(res.pos_error), hand) if self._take is not None else None
        fb = Feedback(
            t=cmd.t,
            joints=res.joints.copy(),
            target_pos=np.asarray(cmd.pos, dtype=np.float64).copy(),
            target_quat=np.asarray(cmd.quat, dtype=np.float64).copy(),
            achieved_pos=achieved.pos,
            achieved_quat=achieved.quat,
            gripper=int(cmd.gripper),
            pinch=float(cmd.pinch),
            tracked=bool(cmd.tracked),
            reachable=reachable,
            pos_error=float(res.pos_error),
            rot_error=float(res.rot_error),
            at_limit=bool(res.at_limit),
            reason=reason,
            recording=self._take is not None,
            sample_index=index,
        )
        self.last_feedback = fb
        return fb

    def _record(self, cmd: EECommand, joints: NDArray[np.float64], ik_error: float, hand) -> int | None:
        take = self._take
        assert take is not None
        if take.t0 is None:
            take.t0 = cmd.t
        t = cmd.t - take.t0
        if t <= take.last_t:  # duplicate or out-of-order timestamp: time must strictly increase
            take.dropped += 1
            return None
        if hand is None and self.record_hand and self._hand_joints is not None:
            hand = np.full((self._hand_joints, 7), np.nan, dtype=np.float32)
        row = dict(
            t=t,
            ee_pos=np.asarray(cmd.pos, dtype=np.float64),
            ee_quat=np.asarray(cmd.quat, dtype=np.float64),
            joints=joints,
            gripper=int(cmd.gripper),
            pinch=float(cmd.pinch),
            tracked=bool(cmd.tracked),
            ik_error=ik_error,
            hand=hand if self._hand_joints is not None else None,
        )
        if self._writer is not None:
            self._writer.append(**row)
        else:
            for k, v in row.items():
                take.rows[k].append(v)
        take.last_t = t
        take.n += 1
        return take.n - 1

    # -- takes ---------------------------------------------------------------------------------
    def _meta(self, episode_id: str) -> EpisodeMeta:
        return EpisodeMeta(
            id=episode_id,
            task=self.task,
            robot="fetch",
            joint_names=list(ARM_JOINTS),
            source=self.source,
            device=self.device,
            operator=self.operator,
            calibration=np.asarray(self.calibration.T_base_headset, dtype=np.float64),
            fixed_joints=dict(FIXED_JOINTS),
            complete=False,
        )

    def start_recording(self, hand_joints: int | None = None) -> str:
        """Open a take; returns its episode id. ``hand_joints`` (default 25 for hand sources, none
        for ``ros-tcp``) sizes ``/hand``."""
        with self._lock:
            if self._take is not None:
                raise ArdemoError(f"a take is already recording ({self._take.episode_id}); stop it first.")
            if hand_joints is None and self.record_hand and self.source != "ros-tcp":
                hand_joints = len(WEBXR_JOINTS)
            self._hand_joints = hand_joints if self.record_hand else None
            episode_id = new_episode_id(self.task)
            self._take = _Take(episode_id)
            if self.dataset is not None:
                self._writer = self.dataset.begin_episode(
                    self._meta(episode_id), hand_joints=self._hand_joints, scene=self.scene or None, flush_interval_s=self.flush_interval_s,
                    live_view_interval_s=self.live_view_interval_s,
                )
            return episode_id

    def set_truth(self, ee_pos=None, event_time=None, event_kind=None) -> None:
        """Attach ground truth (synthetic sources) to the open take; times in take seconds."""
        with self._lock:
            if self._take is None:
                raise ArdemoError("no take is recording.")
            self._truth = (ee_pos, event_time, event_kind)
            if self._writer is not None:
                self._writer.set_truth(ee_pos=ee_pos, event_time=event_time, event_kind=event_kind)

    @property
    def take_start_time(self) -> float | None:
        """Source time of the open take's first sample (to convert source times to take times)."""
        return None if self._take is None else self._take.t0

    def stop_recording(self, complete: bool = True) -> str | None:
        """Close the open take (an empty take is discarded). Returns its id, or None."""
        with self._lock:
            take = self._take
            if take is None:
                return None
            self._take = None
            truth = getattr(self, "_truth", None)
            self._truth = None
            if take.n == 0:  # an empty take: nothing to keep, so nothing stays (file or catalog row)
                if self._writer is not None:
                    writer, self._writer = self._writer, None
                    eid = writer.finalize(complete=False)
                    self.dataset.drop_empty(eid)
                return None
            if self._writer is not None:
                writer, self._writer = self._writer, None
                episode_id = writer.finalize(complete=complete)
            else:
                episode_id = take.episode_id
                self.last_episode = self._episode_from_rows(take, complete, truth)
            self.takes.append(episode_id)
            return episode_id

    def _episode_from_rows(self, take: _Take, complete: bool, truth) -> Episode:
        r = take.rows
        meta = self._meta(take.episode_id)
        meta.complete = complete
        hand = None
        if self._hand_joints is not None:
            hand = np.stack(r["hand"]).astype(np.float32)
        ep = Episode(
            meta=meta,
            time=np.asarray(r["t"], dtype=np.float64),
            ee_pos=np.asarray(r["ee_pos"], dtype=np.float64),
            ee_quat=np.asarray(r["ee_quat"], dtype=np.float64),
            joints=np.asarray(r["joints"], dtype=np.float64),
            gripper=np.asarray(r["gripper"], dtype=np.uint8),
            pinch=np.asarray(r["pinch"], dtype=np.float32),
            tracked=np.asarray(r["tracked"], dtype=bool),
            ik_error=np.asarray(r["ik_error"], dtype=np.float32),
            hand=hand,
            scene={k: v.copy() for k, v in self.scene.items()},
        )
        if truth is not None:
            ee, et, ek = truth
            ep.truth_ee_pos = None if ee is None else np.asarray(ee, dtype=np.float64)
            ep.truth_event_time = None if et is None else np.asarray(et, dtype=np.float64)
            ep.truth_event_kind = None if ek is None else np.asarray(ek, dtype=np.uint8)
        return ep

    def discard(self) -> str | None:
        """End the open take without accepting it: in a dataset it is finalized marked incomplete
        (the operator's discard never deletes recorded data silently). Returns the id or None."""
        with self._lock:
            take = self._take
            if take is None:
                return None
            self._take = None
            self._truth = None
            if self._writer is not None:
                writer, self._writer = self._writer, None
                writer.finalize(complete=False)
                if take.n == 0 and self.dataset.drop_empty(take.episode_id):
                    return None  # nothing was recorded: nothing stays
            elif take.n == 0:
                return None
            return take.episode_id

    def close(self) -> None:
        """End the session; an open take is kept, marked incomplete (nothing recorded is lost)."""
        with self._lock:
            if self._take is not None:
                self.stop_recording(complete=False)

    _hand_joints: int | None = None
    _truth = None
