"""Move a segmented source demonstration into a new scene (MimicGen-style object-centric transfer).

For each plan keyframe k the new scene's plan gives its new pose; the source's key point keeps
its offset from its own planned pose (the human's small variability: where exactly they grasped,
how high they lifted), rotated with the keyframe's frame::

    key'_k = plan'_k + R_k (key_k - plan_k)

``R_k`` is the rotation about z of the keyframe's object frame: identity for block, goal and
waypoint keyframes (the tasks' plans are translations of them: the block's yaw is part of
``/scene/block_quat`` and plans grasp it top-down), and for a push keyframe the turn from the
source's push direction to the new one (a push leg is an object frame too).

A segment between key points A -> B becomes, point by point (``s`` = arc-length progress 0..1)::

    p' = A' + R (p - A) + s (B' - A' - R (B - A))

When the new scene keeps the two ends' relative pose (``B' - A' = R (B - A)``, both ends belong to
one object: approach-grasp-lift, place-release-retreat, the dwell at a waypoint) the last term
vanishes and the segment moves rigidly with its object: **object-centric**. Otherwise it is
**free space** and is interpolated between its new ends, keeping the human's deviation from the
straight line; its duration scales with its length, so the source's speed profile is kept.

Optional ``noise`` (m) adds a smooth random bump to free-space segments (zero at their ends).
The result is resampled at the source's rate and turned into joints with the same streaming IK
as capture (:meth:`ardemo.robot.ik.FetchIK.track`).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..robot.ik import FetchIK
from ..robot.kinematics import FetchKinematics
from ..tasks.base import Keyframe
from .segments import Segmentation

OBJECT_TOL = 0.002
"""m: a segment whose ends move apart by less than this in the new scene is object-centric."""
SCALE_RANGE = (0.6, 2.0)
"""Bounds of a free-space segment's duration scale (new length / source length)."""
MIN_SCALED_LENGTH = 0.02
"""m: shorter source segments keep their duration."""


@dataclass(frozen=True)
class Transferred:
    """A source demonstration moved into a new scene (base frame, SI units).

    Attributes:
        time, pos, quat, gripper: the new EE target path at the source's rate.
        kinds: per segment, ``object`` or ``free``.
        key_times: (K,) the new times of the key points (s).
        duration_scale: per segment, new duration / source duration.
    """

    time: NDArray[np.float64]
    pos: NDArray[np.float64]
    quat: NDArray[np.float64]
    gripper: NDArray[np.uint8]
    kinds: tuple[str, ...]
    key_times: NDArray[np.float64]
    duration_scale: tuple[float, ...]


def _rot_z(angle: float) -> NDArray[np.float64]:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def keyframe_rotations(src_plan: tuple[Keyframe, ...], new_plan: list[Keyframe]) -> list[NDArray[np.float64]]:
    """``R_k`` per keyframe: the turn about z of the move into keyframe k for a straight (contact)
    move and the keyframes of its leg, identity elsewhere (see the module docstring)."""
    rots = [np.eye(3) for _ in src_plan]
    for k in range(1, len(src_plan)):
        if not new_plan[k].straight:
            continue
        a = src_plan[k].pos[:2] - src_plan[k - 1].pos[:2]
        b = new_plan[k].pos[:2] - new_plan[k - 1].pos[:2]
        if np.linalg.norm(a) < 1e-6 or np.linalg.norm(b) < 1e-6:
            continue
        r = _rot_z(float(np.arctan2(b[1], b[0]) - np.arctan2(a[1], a[0])))
        for j in (k - 2, k - 1, k, k + 1):  # above the pre-push pose, pre-push, end, lift
            if 0 < j < len(rots):
                rots[j] = r
    return rots


def _progress(p: NDArray[np.float64], t: NDArray[np.float64]) -> NDArray[np.float64]:
    """0..1 along a segment: by arc length, or by time where it barely moves."""
    d = np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p, axis=0), axis=1))])
    if d[-1] > 1e-4:
        return d / d[-1]
    span = t[-1] - t[0]
    return (t - t[0]) / span if span > 0 else np.zeros(len(t))


def _bump(rng: np.random.Generator, s: NDArray[np.float64], amplitude: float) -> NDArray[np.float64]:
    """A smooth random offset (N, 3) along progress ``s``, zero at both ends."""
    out = np.zeros((len(s), 3))
    for h in (1, 2):
        out += rng.normal(0.0, amplitude / h, size=3)[None, :] * np.sin(np.pi * h * s)[:, None]
    return out


def transfer(
    time: NDArray[np.float64],
    pos: NDArray[np.float64],
    quat: NDArray[np.float64],
    gripper: NDArray[np.uint8],
    seg: Segmentation,
    new_plan: list[Keyframe],
    noise: float = 0.0,
    rng: np.random.Generator | None = None,
) -> Transferred:
    """The source path (``time``, ``pos``, ``quat``, ``gripper``: its samples) moved into the scene
    of ``new_plan`` (which must have the structure of ``seg``)."""
    rng = rng or np.random.default_rng(0)
    keys = seg.keys
    rots = keyframe_rotations(seg.plan, new_plan)
    new_keys = [new_plan[k].pos + rots[k] @ (pos[keys[k]] - seg.plan[k].pos) for k in range(len(keys))]
    bounds = [*keys.tolist(), len(pos) - 1]
    out_t: list[NDArray[np.float64]] = []
    out_p: list[NDArray[np.float64]] = []
    kinds: list[str] = []
    scales: list[float] = []
    key_times = [0.0]
    t_now = 0.0
    for k in range(len(bounds) - 1):
        i0, i1 = bounds[k], bounds[k + 1]
        if i1 <= i0:
            kinds.append("object")
            scales.append(1.0)
            if k + 1 < len(keys):
                key_times.append(t_now)
            continue
        last = k + 1 >= len(keys)  # the rest after the last key point moves with it
        r = rots[k + 1] if not last else rots[k]
        a, b = pos[i0], pos[i1]
        a2 = new_keys[k]
        b2 = a2 + r @ (b - a) if last else new_keys[k + 1]
        p = pos[i0 : i1 + 1]
        s = _progress(p, time[i0 : i1 + 1])
        stretch = b2 - a2 - r @ (b - a)
        warped = a2 + (p - a) @ r.T + s[:, None] * stretch[None, :]
        free = float(np.linalg.norm(stretch)) >= OBJECT_TOL
        scale = 1.0
        if free:
            src_len, new_len = float(np.linalg.norm(b - a)), float(np.linalg.norm(b2 - a2))
            if src_len > MIN_SCALED_LENGTH:
                scale = float(np.clip(new_len / src_len, *SCALE_RANGE))
            if noise > 0:
                warped = warped + _bump(rng, s, noise)
        kinds.append("free" if free else "object")
        scales.append(scale)
        dt = (time[i0 + 1 : i1 + 1] - time[i0]) * scale
        out_t.append(t_now + dt)
        out_p.append(warped[1:])
        t_now = float(t_now + dt[-1])
        if not last:
            key_times.append(t_now)
    t_all = np.concatenate([[0.0], *out_t])
    p_all = np.concatenate([new_keys[0][None, :], *out_p])
    src_idx = np.concatenate([[0], *[np.arange(bounds[k] + 1, bounds[k + 1] + 1) for k in range(len(bounds) - 1) if bounds[k + 1] > bounds[k]]])
    # resample at the source's rate; gripper and orientation from the sample at or before
    rate_dt = float(np.median(np.diff(time)))
    tu = np.arange(0.0, t_all[-1] + 1e-9, rate_dt)
    pu = np.stack([np.interp(tu, t_all, p_all[:, j]) for j in range(3)], axis=1)
    prev = np.clip(np.searchsorted(t_all, tu + 1e-9, side="right") - 1, 0, len(t_all) - 1)
    return Transferred(
        time=tu, pos=pu, quat=np.asarray(quat, dtype=np.float64)[src_idx][prev], gripper=np.asarray(gripper, dtype=np.uint8)[src_idx][prev],
        kinds=tuple(kinds), key_times=np.asarray(key_times[: len(keys)]), duration_scale=tuple(scales),
    )


def solve_joints(path: Transferred, start_joints: NDArray[np.float64], ik: FetchIK | None = None) -> tuple[NDArray[np.float64], NDArray[np.float32], NDArray[np.float64], NDArray[np.float64]]:
    """Joints for the path with the capture's streaming IK (warm start, Fetch velocity limits),
    seeded at the source's first joints. Returns joints (N, 7), IK position error (N,) m, and FK
    of the joints: ee_pos (N, 3), ee_quat (N, 4)."""
    ik = ik or FetchIK()
    ik.reset(ik.solve(path.pos[0], path.quat[0], seed=start_joints).joints)
    joints = np.empty((len(path.time), 7))
    err = np.empty(len(path.time), dtype=np.float32)
    prev = path.time[0]
    for i, (t, p, q) in enumerate(zip(path.time, path.pos, path.quat)):
        r = ik.track(p, q, dt=max(t - prev, 1e-3))
        prev = t
        joints[i] = r.joints
        err[i] = r.pos_error
    ee_pos, ee_quat = FetchKinematics().fk_many(joints)
    return joints, err, ee_pos, ee_quat
