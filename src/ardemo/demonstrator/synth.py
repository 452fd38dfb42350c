"""synthesize(): the hand frames a headset would stream while a person demonstrates a task.

The chain, per frame time ``t_k = k / rate_hz`` (s, from 0):

1. The person's intended grasp point ``g(t)`` and pinch distance follow the task plan
   (:mod:`.motion`): minimum-jerk reaches, dwells, sigmoid pinches. ``truth_ee_pos = g(t_k)``
   (robot base frame): the noise-free EE path.
2. Latency: the frame at ``t_k`` shows the hand as it was at ``s_k = t_k - latency_s``.
3. The hand skeleton (:mod:`.hand`, palm down over the table, fingers pointing the way the user
   faces) is placed so its pinch midpoint is at ``g(s_k)``, then mapped into the headset frame
   with the *true* calibration ``T_base_headset`` (the hands room's default alignment).
4. Physiological tremor moves the real hand (uncorrected: too fast to compensate).
5. Tracking bias (slow drift) is added to every joint; the person, who aims the virtual gripper
   drawn at the tracked hand, cancels the bias of the grasp point: their real hand moves to
   ``target - bias`` so the tracked grasp point lands on the target.
6. White tracking jitter (positions and orientations) is added per frame; tracking dropouts
   replace whole frames by untracked ones.
7. The recording believes a calibration with a per-episode rigid error (``calibration``): the
   retargeted grasp point is ``calibration @ tracked``, so that error passes into the recording.

With every noise term off, ``calibration == true_calibration`` and the tracked pinch midpoint
mapped through it equals ``truth_ee_pos`` to float precision.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..hands.calibration import default_headset_calibration
from ..hands.frame import HandFrame
from ..hands.joints import INDEX_TIP, THUMB_TIP
from ..tasks import Keyframe, Task, get_task
from ..transforms import pose_inverse, quat_mul, quat_normalize, transform_points
from .config import DemonstratorConfig
from .hand import N_JOINTS, PINCH_CENTER, RADII, hand_points, joint_frames
from .motion import Timeline, build_timeline
from .noise import Tremor, calibration_error, dropout_intervals, dropout_mask, interp_rows, ou_process, small_rotations

_STREAMS = ("motion", "tremor", "bias", "jitter", "rot_jitter", "dropouts", "calibration", "scene")


def _streams(seed: int) -> dict[str, np.random.Generator]:
    """Independent generators per purpose, so switching one noise term never changes the others
    (nor the motion)."""
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed must be a non-negative integer, got {seed!r}")
    children = np.random.SeedSequence(int(seed)).spawn(len(_STREAMS))
    return {name: np.random.default_rng(ss) for name, ss in zip(_STREAMS, children)}


def _mats_to_quats(R: NDArray[np.float64]) -> NDArray[np.float64]:
    """Vectorised rotation matrices (..., 3, 3) -> w-first unit quaternions with w >= 0."""
    shape = R.shape[:-2]
    m = R.reshape(-1, 3, 3)
    tr = m[:, 0, 0] + m[:, 1, 1] + m[:, 2, 2]
    q = np.empty((m.shape[0], 4))
    c0 = tr > 0
    c1 = ~c0 & (m[:, 0, 0] >= m[:, 1, 1]) & (m[:, 0, 0] >= m[:, 2, 2])
    c2 = ~c0 & ~c1 & (m[:, 1, 1] >= m[:, 2, 2])
    c3 = ~c0 & ~c1 & ~c2
    if c0.any():
        a = m[c0]
        s = 2.0 * np.sqrt(tr[c0] + 1.0)
        q[c0] = np.stack([0.25 * s, (a[:, 2, 1] - a[:, 1, 2]) / s, (a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 1, 0] - a[:, 0, 1]) / s], -1)
    if c1.any():
        a = m[c1]
        s = 2.0 * np.sqrt(1.0 + a[:, 0, 0] - a[:, 1, 1] - a[:, 2, 2])
        q[c1] = np.stack([(a[:, 2, 1] - a[:, 1, 2]) / s, 0.25 * s, (a[:, 0, 1] + a[:, 1, 0]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s], -1)
    if c2.any():
        a = m[c2]
        s = 2.0 * np.sqrt(1.0 + a[:, 1, 1] - a[:, 0, 0] - a[:, 2, 2])
        q[c2] = np.stack([(a[:, 0, 2] - a[:, 2, 0]) / s, (a[:, 0, 1] + a[:, 1, 0]) / s, 0.25 * s, (a[:, 1, 2] + a[:, 2, 1]) / s], -1)
    if c3.any():
        a = m[c3]
        s = 2.0 * np.sqrt(1.0 + a[:, 2, 2] - a[:, 0, 0] - a[:, 1, 1])
        q[c3] = np.stack([(a[:, 1, 0] - a[:, 0, 1]) / s, (a[:, 0, 2] + a[:, 2, 0]) / s, (a[:, 1, 2] + a[:, 2, 1]) / s, 0.25 * s], -1)
    return quat_normalize(q).reshape(*shape, 4)


def hand_rotation_in_base(T_base_headset: NDArray[np.float64], pitch_deg: float = 0.0) -> NDArray[np.float64]:
    """(3, 3) rotation of the hand frame in the robot base frame: palm down, fingers along the
    user's horizontal forward direction (headset -z at the session start, through the
    calibration), tilted ``pitch_deg`` fingers-down; the thumb side is the user's left for a
    right hand."""
    fwd = np.asarray(T_base_headset, dtype=np.float64)[:3, :3] @ np.array([0.0, 0.0, -1.0])
    fwd[2] = 0.0
    n = float(np.linalg.norm(fwd))
    fwd = fwd / n if n > 1e-6 else np.array([-1.0, 0.0, 0.0])
    up = np.array([0.0, 0.0, 1.0])
    phi = np.deg2rad(pitch_deg)
    x = np.cos(phi) * fwd - np.sin(phi) * up
    z = np.sin(phi) * fwd + np.cos(phi) * up
    y = np.cross(z, x)
    return np.column_stack([x, y, z])


@dataclass(eq=False)
class SyntheticDemo:
    """One synthetic demonstration: the frames a headset would emit, and the truth behind them.

    Attributes:
        frames: (N) HandFrames at ``truth_time`` (25 WebXR joints, headset frame; untracked
            frames during dropouts).
        truth_time: (N,) s, the frame times ``k / rate_hz``.
        truth_ee_pos: (N, 3) m, the noise-free EE (grasp point) path, robot base frame.
        event_time: (E,) s, true key events (same clock as the frames).
        event_kind: (E,) uint8, 2 grasp, 3 release, 5 arrival (dataset schema).
        calibration: (4, 4) the T_base_headset the recording believes (with the error).
        true_calibration: (4, 4) the real T_base_headset.
        device: the episode's ``device`` attribute.
        scene: the task scene (base frame).
        task, seed, config, plan: what made it.
        event_keyframe: (E,) index into ``plan`` of each event.
        truth_pinch: (N,) m, the intended thumb-index distance at the frame times.
        truth_gripper: (N,) uint8, the intended gripper state (1 closed).
        truth_ee_quat: (N, 4) the plan's EE orientation (w, x, y, z), base frame.
        tracked: (N,) bool, the frames the headset tracked.
        timeline: the intended motion (for analytic speeds etc.).
    """

    frames: list[HandFrame]
    truth_time: NDArray[np.float64]
    truth_ee_pos: NDArray[np.float64]
    event_time: NDArray[np.float64]
    event_kind: NDArray[np.uint8]
    calibration: NDArray[np.float64]
    true_calibration: NDArray[np.float64]
    device: str
    scene: dict[str, NDArray[np.float64]]
    task: str = ""
    seed: int = 0
    config: DemonstratorConfig = field(default_factory=DemonstratorConfig)
    plan: list[Keyframe] = field(default_factory=list)
    event_keyframe: NDArray[np.int64] = field(default_factory=lambda: np.zeros(0, dtype=np.int64))
    truth_pinch: NDArray[np.float64] = field(default_factory=lambda: np.zeros(0))
    truth_gripper: NDArray[np.uint8] = field(default_factory=lambda: np.zeros(0, dtype=np.uint8))
    truth_ee_quat: NDArray[np.float64] = field(default_factory=lambda: np.zeros((0, 4)))
    tracked: NDArray[np.bool_] = field(default_factory=lambda: np.zeros(0, dtype=bool))
    timeline: Timeline | None = None

    def __len__(self) -> int:
        return len(self.frames)

    @property
    def duration(self) -> float:
        """s from the first to the last frame."""
        return float(self.truth_time[-1] - self.truth_time[0]) if len(self.truth_time) > 1 else 0.0

    def hand_positions(self) -> NDArray[np.float64]:
        """(N, 25, 3) tracked joint positions, headset frame, m (NaN in untracked frames)."""
        return np.stack([f.positions for f in self.frames])

    def grasp_points(self) -> NDArray[np.float64]:
        """(N, 3) tracked pinch midpoints in the headset frame, m (NaN where untracked)."""
        P = self.hand_positions()
        return 0.5 * (P[:, THUMB_TIP] + P[:, INDEX_TIP])

    def recorded_grasp_points(self) -> NDArray[np.float64]:
        """(N, 3) tracked pinch midpoints mapped through the believed ``calibration``: the EE
        target a capture session computes (robot base frame, m; NaN where untracked)."""
        return transform_points(self.calibration, self.grasp_points())

    def pinch_distances(self) -> NDArray[np.float64]:
        """(N,) tracked thumb-tip–index-tip distances, m (NaN where untracked)."""
        return np.array([f.pinch_distance for f in self.frames])


def synthesize(
    task: str | Task, scene: dict, config: DemonstratorConfig | None = None, seed: int = 0, plan: list[Keyframe] | None = None
) -> SyntheticDemo:
    """Synthesize one demonstration of ``task`` in ``scene`` (base frame, schema keys).

    Deterministic: the same (task, scene, config, seed) gives identical frames. Each noise term
    and the motion draw from their own random stream, so toggling a term leaves the rest as is.
    ``plan``: the keyframes to follow instead of ``task.plan(scene)`` (the re-aiming push
    demonstrator, :mod:`.reaim`, passes the legs it chose after watching the block). Raises
    TaskError for an unknown task or an invalid scene.
    """
    cfg = config if config is not None else DemonstratorConfig()
    task_obj = get_task(task) if isinstance(task, str) else task
    scene = task_obj.validate_scene(scene)
    plan = task_obj.plan(scene) if plan is None else list(plan)
    rng = _streams(seed)

    min_durations = task_obj.min_segment_durations(plan, cfg.robot_speed_fraction) if cfg.adapt_to_robot else None
    timeline = build_timeline(plan, cfg, rng["motion"], min_durations)
    n = int(np.floor(timeline.duration * cfg.rate_hz + 1e-9)) + 1
    t = np.arange(n, dtype=np.float64) / cfg.rate_hz
    dt = 1.0 / cfg.rate_hz

    true_cal = np.array(default_headset_calibration().T_base_headset, dtype=np.float64)
    if cfg.on("calibration_error"):
        E = calibration_error(rng["calibration"], cfg.calib_offset_range_m, cfg.calib_rotation_range_deg, plan[0].pos)
    else:
        E = np.eye(4)
    believed = E @ true_cal
    T_headset_base = pose_inverse(true_cal)

    # what the hand does at the time each frame shows (latency)
    s = np.maximum(t - cfg.latency_s, 0.0) if cfg.on("latency") else t
    g = timeline.position(s)
    pinch = timeline.pinch(s)

    # the skeleton, placed with its pinch midpoint on g, in the headset frame
    local = hand_points(pinch, cfg.handedness)
    center = PINCH_CENTER * (np.array([1.0, -1.0, 1.0]) if cfg.handedness == "left" else 1.0)
    R_bh = hand_rotation_in_base(true_cal, cfg.hand_pitch_deg)
    world = g[:, None, :] + (local - center) @ R_bh.T
    pos = transform_points(T_headset_base, world)
    R_hh = T_headset_base[:3, :3] @ R_bh  # hand frame in the headset frame
    quat = _mats_to_quats(np.einsum("ij,nkjl->nkil", R_hh, joint_frames(local, cfg.handedness)))

    if cfg.on("tremor"):
        pos = pos + Tremor.sample(rng["tremor"], cfg.tremor_rms_m, cfg.tremor_band_hz)(s)[:, None, :]
    if cfg.on("tracking_bias"):
        common = ou_process(n, dt, cfg.bias_time_constant_s, cfg.bias_common_std_m, rng["bias"], (3,))
        joint = ou_process(n, dt, cfg.bias_time_constant_s, cfg.bias_joint_std_m, rng["bias"], (N_JOINTS, 3))
        bias = interp_rows(t, common[:, None, :] + joint, s)
        pos = pos + bias
        if cfg.compensate_bias:  # the person aims the tracked (virtual) gripper at the target
            pos = pos - 0.5 * (bias[:, THUMB_TIP] + bias[:, INDEX_TIP])[:, None, :]
    if cfg.on("jitter"):
        pos = pos + rng["jitter"].normal(scale=cfg.jitter_std_m, size=pos.shape)
        if cfg.jitter_rot_std_deg > 0.0:
            quat = quat_normalize(quat_mul(quat, small_rotations(rng["rot_jitter"], np.deg2rad(cfg.jitter_rot_std_deg), quat.shape[:-1])))
    if cfg.on("dropouts"):
        intervals = dropout_intervals(timeline.duration, cfg.dropout_rate_hz, cfg.dropout_duration_range, rng["dropouts"], cfg.dropout_start_after_s)
        lost = dropout_mask(t, intervals)
    else:
        lost = np.zeros(n, dtype=bool)

    frames = []
    for k in range(n):
        if lost[k]:
            frames.append(HandFrame.untracked(float(t[k]), cfg.handedness))
        else:
            frames.append(HandFrame(float(t[k]), cfg.handedness, pos[k], quat[k], tracked=True, radii=RADII.copy()))

    return SyntheticDemo(
        frames=frames,
        truth_time=t,
        truth_ee_pos=timeline.position(t),
        event_time=timeline.event_time.copy(),
        event_kind=timeline.event_kind.copy(),
        calibration=believed,
        true_calibration=true_cal,
        device=cfg.device,
        scene={k: v.copy() for k, v in scene.items()},
        task=task_obj.name,
        seed=int(seed),
        config=cfg,
        plan=plan,
        event_keyframe=timeline.event_keyframe.copy(),
        truth_pinch=timeline.pinch(t),
        truth_gripper=timeline.gripper(t),
        truth_ee_quat=np.tile(plan[0].quat, (n, 1)),
        tracked=~lost,
        timeline=timeline,
    )


def scene_stream(seed: int) -> np.random.Generator:
    """The generator a demonstration of episode seed ``seed`` draws its scene from."""
    return _streams(seed)["scene"]


def sample_and_synthesize(task: str | Task, seed: int = 0, config: DemonstratorConfig | None = None) -> SyntheticDemo:
    """Sample a scene of ``task`` from ``seed`` (its own stream) and synthesize a demonstration in
    it with the same seed. Deterministic in (task, seed, config)."""
    task_obj = get_task(task) if isinstance(task, str) else task
    scene = task_obj.sample_scene(scene_stream(seed))
    return synthesize(task_obj, scene, config, seed)
