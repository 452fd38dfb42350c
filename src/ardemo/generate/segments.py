"""Segment a source demonstration at its key points and say which segments belong to an object.

The task's plan (:meth:`ardemo.tasks.Task.plan`) names the poses a demonstration of that task
passes through (start, above the block, grasp, lift, ..., or the waypoints). The source's key
points are those poses as the human actually hit them:

- grasp and release keyframes: the samples where the gripper closes and opens;
- the other keyframes (arrivals): the ordered closest approach of the source's EE path to each
  planned pose (dynamic programming, :func:`ardemo.sim.waypoint_arrivals`), moved to the nearest
  Algorithm-1 key point (sharp turn ∩ dense region) within :data:`SNAP_S` when there is one: the
  paper's own detector says where the hand stopped.

Consecutive key points bound a segment. Whether it is object-centric (approach, grasp, carry,
place, a push at contact) or free space is decided per new scene by
:mod:`ardemo.generate.transfer`: a segment whose two ends keep their relative pose in the new
scene moves rigidly with its object; one whose ends move apart is free space.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..processing import detect_key_points
from ..processing.methods import KeyPoseDownsampler
from ..sim import waypoint_arrivals
from ..tasks import get_task
from ..tasks.base import KIND_GRASP, KIND_RELEASE, Keyframe
from .errors import GenerationError

SNAP_S = 0.25
"""s: an arrival moves to an Algorithm-1 key point at most this far away in time."""


@dataclass(frozen=True)
class Segmentation:
    """Where a source episode passes its task's keyframes.

    Attributes:
        keys: (K,) sample indices, non-decreasing, one per plan keyframe (``keys[0]`` = 0 is the start).
        names: (K,) the keyframes' names (``above_block``, ``grasp``, ``waypoint_2``, ...).
        plan: the task's plan in the source's scene (base frame).
        snapped: how many arrivals were moved to an Algorithm-1 key point.
    """

    keys: NDArray[np.int64]
    names: tuple[str, ...]
    plan: tuple[Keyframe, ...]
    snapped: int

    @property
    def structure(self) -> tuple[str, ...]:
        """The names of the plan's keyframes: two scenes with the same structure can trade segments."""
        return self.names


def plan_structure(plan: list[Keyframe] | tuple[Keyframe, ...]) -> tuple[str, ...]:
    """The keyframe names of a plan, in order."""
    return tuple(kf.name for kf in plan)


def segment_episode(ep: Episode) -> Segmentation:
    """Find the source's key points (see the module docstring); GenerationError when its gripper
    events do not match its task's plan (e.g. a take that never grasped)."""
    task = get_task(ep.task)
    try:
        plan = task.plan(ep.scene)
    except Exception as e:  # noqa: BLE001 - a scene the task rejects
        raise GenerationError(f"episode {ep.id} has no usable {ep.task} scene ({e})") from None
    p = np.asarray(ep.ee_pos, dtype=np.float64)
    t = np.asarray(ep.time, dtype=np.float64)
    g = np.asarray(ep.gripper).astype(np.int64)
    if len(p) < 2 * len(plan):
        raise GenerationError(f"episode {ep.id} has {len(p)} samples, too few for the {len(plan)} keyframes of {ep.task}")
    closes = np.flatnonzero(np.diff(g) > 0) + 1
    opens = np.flatnonzero(np.diff(g) < 0) + 1
    n_grasp = sum(kf.kind == KIND_GRASP for kf in plan)
    n_release = sum(kf.kind == KIND_RELEASE for kf in plan)
    if len(closes) != n_grasp or len(opens) != n_release:
        raise GenerationError(
            f"episode {ep.id} closes the gripper {len(closes)}x and opens it {len(opens)}x; "
            f"a {ep.task} demonstration does so {n_grasp}x and {n_release}x"
        )
    keys = np.asarray(waypoint_arrivals(p, np.array([kf.pos for kf in plan]))[0], dtype=np.int64)
    keys[0] = 0
    d = KeyPoseDownsampler()
    kp = detect_key_points(p, d.window, d.sharp_turn, d.dense, gripper=None, time=t)
    turns = kp.index[kp.kind == 1]
    snapped = 0
    ci = oi = 0
    for k, kf in enumerate(plan):
        if kf.kind == KIND_GRASP:
            keys[k] = closes[ci]
            ci += 1
        elif kf.kind == KIND_RELEASE:
            keys[k] = opens[oi]
            oi += 1
        elif k > 0 and len(turns):
            j = turns[np.argmin(np.abs(t[turns] - t[keys[k]]))]
            if abs(t[j] - t[keys[k]]) <= SNAP_S:
                snapped += int(j != keys[k])
                keys[k] = j
    for k in range(1, len(keys)):  # keep them ordered around the gripper events
        keys[k] = max(keys[k], keys[k - 1])
    if keys[-1] >= len(p) - 1:
        keys[-1] = len(p) - 1
    return Segmentation(keys=keys, names=plan_structure(plan), plan=tuple(plan), snapped=snapped)
