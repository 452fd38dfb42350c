"""The episode schema (``ardemo.episode/1``): the contract between rooms. See DESIGN.md.

An :class:`Episode` is the in-memory form of one episode file. All per-sample arrays share the
first axis N; positions are metres in the robot base frame (``base_link``); quaternions are
**w, x, y, z**; joints are radians in the order of ``meta.joint_names``.
"""

from __future__ import annotations

import datetime as _dt
import uuid
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import NDArray

SCHEMA = "ardemo.episode/1"
DATASET_SCHEMA = "ardemo.dataset/1"
SOURCES = ("synthetic", "webxr", "ros-tcp", "import", "generated", "policy")
VERDICTS = ("accepted", "rejected")
"""Review verdicts; an episode without one is unreviewed."""

# /key_kind values
KEY_TURN_DENSE = 1
KEY_GRASP = 2
KEY_RELEASE = 3
KEY_ENDPOINT = 4
# /truth/event_kind values (2 and 3 as above)
EVENT_GRASP = 2
EVENT_RELEASE = 3
EVENT_ARRIVAL = 5

SCENE_KEYS = ("block_pos", "block_quat", "goal_pos", "waypoints")

N_ARM_JOINTS = 7
"""Columns of /joints (the Fetch arm: shoulder_pan ... wrist_roll)."""
HAND_WIDTH = 7
"""Columns of one /hand joint: x, y, z, qw, qx, qy, qz (headset frame)."""

SAMPLE_ARRAYS: dict[str, tuple[np.dtype, tuple[int, ...]]] = {
    "time": (np.dtype(np.float64), ()),
    "ee_pos": (np.dtype(np.float64), (3,)),
    "ee_quat": (np.dtype(np.float64), (4,)),
    "joints": (np.dtype(np.float64), (N_ARM_JOINTS,)),
    "gripper": (np.dtype(np.uint8), ()),
    "pinch": (np.dtype(np.float32), ()),
    "tracked": (np.dtype(np.bool_), ()),
    "ik_error": (np.dtype(np.float32), ()),
}
"""The required per-sample datasets: name -> (dtype, shape of one sample). All share axis 0 (N)."""

SCENE_SHAPES: dict[str, tuple[int, ...]] = {
    "block_pos": (3,),
    "block_quat": (4,),
    "goal_pos": (3,),
    "waypoints": (-1, 3),
}
"""Shapes of the /scene datasets (float64); -1 is any length."""


def new_episode_id(task: str) -> str:
    """A unique, sortable, filename-safe episode id, e.g. ``push-20261213T083000-1a2b3c4d``."""
    stamp = _dt.datetime.now(_dt.timezone.utc).strftime("%Y%m%dT%H%M%S")
    return f"{task}-{stamp}-{uuid.uuid4().hex[:8]}"


def now_iso() -> str:
    """The current UTC time, ISO 8601."""
    return _dt.datetime.now(_dt.timezone.utc).isoformat(timespec="seconds")


@dataclass
class EpisodeMeta:
    """The root attributes of an episode file."""

    id: str
    task: str
    robot: str = "fetch"
    joint_names: list[str] = field(default_factory=list)
    source: str = "synthetic"
    device: str = ""
    operator: str = ""
    created: str = field(default_factory=now_iso)
    calibration: NDArray[np.float64] = field(default_factory=lambda: np.eye(4))
    """4x4 headset world -> robot base transform used while recording."""
    fixed_joints: dict[str, float] = field(default_factory=dict)
    """Positions of joints held still (e.g. ``torso_lift_joint``) so FK from /joints is reproducible."""
    complete: bool = True
    processing: dict[str, Any] | None = None
    parent: str | None = None
    verdict: str | None = None
    """Review verdict: ``"accepted"``, ``"rejected"`` or None (unreviewed). The file is the truth."""
    verdict_reason: str = ""
    verdict_by: str = ""
    verdict_at: str = ""
    """ISO 8601 time of the verdict ("" when unreviewed)."""
    generation: dict[str, Any] | None = None
    """Generated episodes: method, parameters and validation results (JSON attribute)."""


@dataclass
class Episode:
    """One demonstration D = {(p_i, j_i, g_i)} plus what was measured alongside it."""

    meta: EpisodeMeta
    time: NDArray[np.float64]
    ee_pos: NDArray[np.float64]
    ee_quat: NDArray[np.float64]
    joints: NDArray[np.float64]
    gripper: NDArray[np.uint8]
    pinch: NDArray[np.float32]
    tracked: NDArray[np.bool_]
    ik_error: NDArray[np.float32]
    hand: NDArray[np.float32] | None = None
    keys: NDArray[np.int64] | None = None
    key_kind: NDArray[np.uint8] | None = None
    truth_ee_pos: NDArray[np.float64] | None = None
    truth_event_time: NDArray[np.float64] | None = None
    truth_event_kind: NDArray[np.uint8] | None = None
    scene: dict[str, NDArray[np.float64]] = field(default_factory=dict)

    @property
    def id(self) -> str:
        return self.meta.id

    @property
    def task(self) -> str:
        return self.meta.task

    def __len__(self) -> int:
        return int(self.time.shape[0])

    @property
    def duration(self) -> float:
        """Seconds from the first to the last sample (0 for fewer than two samples)."""
        return float(self.time[-1] - self.time[0]) if len(self) > 1 else 0.0

    def select(self, idx: NDArray[np.int64]) -> "Episode":
        """A copy holding only the samples ``idx`` (sorted, unique); truth and scene kept whole
        except ``truth_ee_pos``, which is per-sample and selected too. Keys are dropped."""
        idx = np.asarray(idx, dtype=np.int64)
        pick = lambda a: None if a is None else np.asarray(a)[idx].copy()  # noqa: E731
        return Episode(
            meta=EpisodeMeta(**{**self.meta.__dict__}),
            time=self.time[idx].copy(),
            ee_pos=self.ee_pos[idx].copy(),
            ee_quat=self.ee_quat[idx].copy(),
            joints=self.joints[idx].copy(),
            gripper=self.gripper[idx].copy(),
            pinch=self.pinch[idx].copy(),
            tracked=self.tracked[idx].copy(),
            ik_error=self.ik_error[idx].copy(),
            hand=pick(self.hand),
            truth_ee_pos=pick(self.truth_ee_pos),
            truth_event_time=None if self.truth_event_time is None else self.truth_event_time.copy(),
            truth_event_kind=None if self.truth_event_kind is None else self.truth_event_kind.copy(),
            scene={k: v.copy() for k, v in self.scene.items()},
        )
