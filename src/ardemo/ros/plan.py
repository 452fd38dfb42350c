"""The safety check: the trajectory that would be sent to a real Fetch, and why it may be refused.

:func:`plan_episode` turns an episode's ``/joints`` (rad, Fetch order) into what
``ardemo robot replay`` sends, and lists every reason a real arm must not get it:

1. **Unwrap and shift the roll joints.** upperarm_roll, forearm_roll and wrist_roll are continuous;
   a whole turn in a recording is a representation artefact, so each roll column is unwrapped
   (every step becomes the shortest one, as the controller will take it) and shifted by 2πk so the
   trajectory starts nearest the robot's measured start (MoveIt's ``RobotTrajectory::unwind``).
2. **Refuse** a roll joint that travels more than 2π in total (a wound wrist tangles the cables),
   any step larger than π between consecutive points (its direction is ambiguous to the
   controller), any revolute joint closer than ``margin`` to its URDF limit, and a measured start
   outside the limits.
3. **Time it.** Points keep the episode's timing where it is slow enough; a segment whose motion
   would exceed ``speed`` × the MoveIt velocity or acceleration limit of any joint is stretched
   (iteratively, on the cubic Hermite curve the controller interpolates through the points with the
   velocities sent), so every joint stays within those fractions.
4. **Move to the start** as its own goal: from the measured start to the first point with zero end
   velocities (a cubic), at most ``start_speed`` (≤ 0.25) × the limits.

Gripper events (close / open, with their planned times) come along. Everything is numpy: no ROS.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..dataset.schema import Episode
from ..errors import ArdemoError
from . import limits as L

TWO_PI = 2 * np.pi
LEAD_TIME = 0.1
"""s: time of the first point of the main goal (> 0, so the controller starts from where the arm is)."""
MIN_START_DURATION = 0.5
"""s: the move-to-start goal never takes less (also when the arm is already there)."""


@dataclass(frozen=True)
class CheckOptions:
    """Parameters of the check.

    Attributes:
        speed: fraction of the MoveIt velocity and acceleration limits the trajectory may use (0, 1].
        start_speed: the same for the move-to-start segment; capped at 0.25.
        margin: rad a revolute joint must stay away from its URDF limits.
        max_roll_travel: rad a roll joint may travel in total (2π).
    """

    speed: float = 0.5
    start_speed: float = 0.25
    margin: float = 0.01
    max_roll_travel: float = TWO_PI

    def validated(self) -> "CheckOptions":
        if not 0 < self.speed <= 1:
            raise ArdemoError(f"speed must be in (0, 1] (a fraction of the MoveIt limits), not {self.speed}.")
        if not 0 < self.start_speed:
            raise ArdemoError("start speed must be positive.")
        if not 0 <= self.margin < 0.5:
            raise ArdemoError("the limit margin must be in [0, 0.5) rad.")
        return CheckOptions(self.speed, min(self.start_speed, 0.25), self.margin, self.max_roll_travel)


@dataclass
class Segment:
    """Points of one goal: ``times`` (M,) s from the goal's start, ``positions`` / ``velocities`` (M, 7)."""

    times: NDArray[np.float64]
    positions: NDArray[np.float64]
    velocities: NDArray[np.float64]

    @property
    def duration(self) -> float:
        return float(self.times[-1])


@dataclass
class Plan:
    """What would be sent, and the check's verdict. Joints in ``joint_names`` order (rad)."""

    episode: str
    task: str
    joint_names: tuple[str, ...]
    start: NDArray[np.float64]
    move_to_start: Segment
    trajectory: Segment
    sample_index: NDArray[np.int64]
    """episode sample of each trajectory point"""
    turns_shifted: NDArray[np.int64]
    """per joint: whole turns added to the recording (roll joints only)"""
    roll_travel: NDArray[np.float64]
    """per joint: total travel (rad)"""
    position_min: NDArray[np.float64]
    position_max: NDArray[np.float64]
    peak_velocity: NDArray[np.float64]
    """per joint: peak |velocity| of the timed trajectory / MoveIt limit"""
    peak_acceleration: NDArray[np.float64]
    """per joint: the same for acceleration"""
    start_peak_velocity: NDArray[np.float64]
    start_peak_acceleration: NDArray[np.float64]
    episode_duration: float
    gripper_events: list[tuple[float, str]] = field(default_factory=list)
    """(time in the main goal, ``close`` / ``open``); an event at 0 sets the initial state"""
    options: CheckOptions = CheckOptions()
    reasons: list[str] = field(default_factory=list)

    @property
    def ok(self) -> bool:
        return not self.reasons

    @property
    def duration(self) -> float:
        return self.trajectory.duration

    def to_dict(self) -> dict[str, Any]:
        """The numbers the table shows, JSON-ready."""
        joints = []
        lo, hi = L.position_limits()
        for j, name in enumerate(self.joint_names):
            joints.append({
                "joint": name, "continuous": bool(L.CONTINUOUS_MASK[j]), "turns_shifted": int(self.turns_shifted[j]),
                "travel": float(self.roll_travel[j]), "min": float(self.position_min[j]), "max": float(self.position_max[j]),
                "lower_limit": None if not np.isfinite(lo[j]) else float(lo[j]),
                "upper_limit": None if not np.isfinite(hi[j]) else float(hi[j]),
                "peak_velocity_fraction": float(self.peak_velocity[j]), "peak_acceleration_fraction": float(self.peak_acceleration[j]),
                "velocity_limit": float(L.MOVEIT_VELOCITY[name]), "acceleration_limit": float(L.MOVEIT_ACCELERATION[name]),
                "start_peak_velocity_fraction": float(self.start_peak_velocity[j]),
                "start_peak_acceleration_fraction": float(self.start_peak_acceleration[j]),
            })
        return {
            "episode": self.episode, "task": self.task, "ok": self.ok, "reasons": list(self.reasons),
            "speed": self.options.speed, "start_speed": self.options.start_speed, "margin": self.options.margin,
            "start": self.start.tolist(), "episode_duration": self.episode_duration, "duration": self.duration,
            "stretch": self.duration / self.episode_duration if self.episode_duration > 0 else None,
            "move_to_start_duration": self.move_to_start.duration, "n_points": int(len(self.trajectory.times)),
            "gripper_events": [{"time": t, "command": c} for t, c in self.gripper_events], "joints": joints,
        }


# -- timing -------------------------------------------------------------------------------------
def point_velocities(q: NDArray[np.float64], h: NDArray[np.float64]) -> NDArray[np.float64]:
    """Velocities at the points for a smooth pass through them: the mean of the neighbouring
    slopes where they agree in sign, 0 where the joint turns back (no overshoot), 0 at the ends."""
    slope = np.diff(q, axis=0) / h[:, None]
    v = np.zeros_like(q)
    if len(q) > 2:
        a, b = slope[:-1], slope[1:]
        w0, w1 = h[1:, None], h[:-1, None]  # weight each slope by the other interval (smoother for uneven h)
        mean = (w0 * a + w1 * b) / (w0 + w1)
        same = np.sign(a) == np.sign(b)
        lim = np.minimum(np.abs(a), np.abs(b)) * 3.0  # Fritsch–Carlson bound keeps the curve monotone
        v[1:-1] = np.where(same, np.clip(mean, -lim, lim), 0.0)
    return v


def hermite_peaks(q: NDArray[np.float64], v: NDArray[np.float64], h: NDArray[np.float64], n: int = 9) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per segment and joint: peak |velocity| and |acceleration| of the cubic Hermite curve through
    the points with velocities ``v`` (the controller's cubic interpolation), sampled at ``n`` points."""
    d = np.diff(q, axis=0)
    v0, v1 = v[:-1], v[1:]
    hh = h[:, None]
    s = np.linspace(0.0, 1.0, n)[:, None, None]
    # p(s) = h00 q0 + h10 h v0 + h01 q1 + h11 h v1 ; derivatives w.r.t. time = d/ds / h
    dp = (6 * s - 6 * s**2) * d + (1 - 4 * s + 3 * s**2) * hh * v0 + (3 * s**2 - 2 * s) * hh * v1
    ddp = (6 - 12 * s) * d + (6 * s - 4) * hh * v0 + (6 * s - 2) * hh * v1
    vel = np.max(np.abs(dp), axis=0) / hh
    acc = np.max(np.abs(ddp), axis=0) / hh**2
    return vel, acc


def time_trajectory(q: NDArray[np.float64], t: NDArray[np.float64], vmax: NDArray[np.float64], amax: NDArray[np.float64], iterations: int = 200) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """New point times (from 0) and velocities so the cubic through ``q`` stays within ``vmax`` and
    ``amax`` (per joint); each interval keeps its recorded length unless it must be stretched."""
    h = np.diff(t).astype(np.float64)
    h = np.maximum(h, 1e-3)
    # velocity-feasible lower bound for every interval (mean slope within the limit)
    need = np.max(np.abs(np.diff(q, axis=0)) / vmax, axis=1)
    h = np.maximum(h, need)
    for _ in range(iterations):
        v = point_velocities(q, h)
        vel, acc = hermite_peaks(q, v, h)
        rv = np.max(vel / vmax, axis=1)
        ra = np.max(acc / amax, axis=1)
        over = np.maximum(rv, np.sqrt(ra))
        if np.all(over <= 1.0 + 1e-9):
            break
        grow = np.where(over > 1.0, np.minimum(over, 1.5) * 1.01, 1.0)
        h = h * grow
    else:
        v = point_velocities(q, h)
    times = np.concatenate([[0.0], np.cumsum(h)])
    return times, v


def cubic_to_rest(delta: NDArray[np.float64], vmax: NDArray[np.float64], amax: NDArray[np.float64]) -> float:
    """Duration (s) of a rest-to-rest cubic over ``delta`` (rad) within ``vmax`` / ``amax``:
    its peak velocity is 1.5 |delta| / T and peak acceleration 6 |delta| / T^2."""
    d = np.abs(delta)
    return float(max(MIN_START_DURATION, np.max(1.5 * d / vmax), np.max(np.sqrt(6 * d / amax))))


# -- the check ----------------------------------------------------------------------------------
def parse_joints(text: str) -> NDArray[np.float64]:
    """``"q1,q2,...,q7"`` (rad) -> array; an ArdemoError if it is not 7 finite numbers."""
    try:
        q = np.array([float(x) for x in text.replace(" ", ",").split(",") if x], dtype=np.float64)
    except ValueError:
        raise ArdemoError(f"--start must be 7 comma-separated numbers (rad), not {text!r}.") from None
    if q.shape != (7,) or not np.all(np.isfinite(q)):
        raise ArdemoError(f"--start must be 7 finite numbers (rad, {', '.join(L.JOINT_NAMES)}), got {q.size}.")
    return q


def plan_episode(ep: Episode, start: ArrayLike | None = None, options: CheckOptions = CheckOptions()) -> Plan:
    """Plan and check the replay of ``ep`` from the measured ``start`` (rad, 7; default: the
    episode's first sample as the robot would report it, rolls wrapped to [-π, π]). Never raises
    for a trajectory that is merely unsafe: the reasons are in ``Plan.reasons``."""
    opts = options.validated()
    if len(ep) < 2:
        raise ArdemoError(f"episode {ep.id} has fewer than two samples; nothing to replay.")
    q = np.array(ep.joints, dtype=np.float64)
    if q.ndim != 2 or q.shape[1] != 7 or not np.all(np.isfinite(q)):
        raise ArdemoError(f"episode {ep.id} has no finite (N, 7) /joints.")
    names = tuple(ep.meta.joint_names) or L.JOINT_NAMES
    if names != L.JOINT_NAMES:
        raise ArdemoError(f"episode {ep.id} has joints {list(names)}; the Fetch arm's are {list(L.JOINT_NAMES)}.")
    t = np.asarray(ep.time, dtype=np.float64) - float(ep.time[0])
    start_q = L.normalize_reported(q[0]) if start is None else np.asarray(start, dtype=np.float64).reshape(7)
    reasons: list[str] = []
    lo, hi = L.position_limits()
    roll = L.CONTINUOUS_MASK

    # 1. unwrap and shift the rolls to the measured start
    q[:, roll] = np.unwrap(q[:, roll], axis=0)
    turns = np.zeros(7, dtype=np.int64)
    turns[roll] = np.round((start_q[roll] - q[0, roll]) / TWO_PI).astype(np.int64)
    q += turns * TWO_PI

    # 2. refusals
    steps = np.abs(np.diff(q, axis=0))
    travel = steps.sum(axis=0)
    for j, name in enumerate(L.JOINT_NAMES):
        if roll[j] and travel[j] > opts.max_roll_travel:
            reasons.append(f"{name} travels {travel[j]:.2f} rad in total ({travel[j] / TWO_PI:.1f} turns), more than {opts.max_roll_travel:.2f} rad.")
        big = np.flatnonzero(steps[:, j] > np.pi)
        if big.size:
            reasons.append(f"{name} steps {steps[big[0], j]:.2f} rad (> π) between samples {big[0]} and {big[0] + 1}"
                           + (f" and {big.size - 1} more times." if big.size > 1 else "."))
        if not roll[j]:
            a, b = lo[j] + opts.margin, hi[j] - opts.margin
            if q[:, j].min() < a or q[:, j].max() > b:
                reasons.append(f"{name} reaches [{q[:, j].min():.3f}, {q[:, j].max():.3f}] rad, within {opts.margin:g} rad of its limits [{lo[j]:.3f}, {hi[j]:.3f}].")
            if not lo[j] <= start_q[j] <= hi[j]:
                reasons.append(f"the measured start of {name} ({start_q[j]:.3f} rad) is outside its limits [{lo[j]:.3f}, {hi[j]:.3f}].")

    # 3. timing within speed x the MoveIt limits
    vmax, amax = opts.speed * L.moveit_velocity(), opts.speed * L.moveit_acceleration()
    keep = np.concatenate([[True], np.any(np.diff(q, axis=0) != 0, axis=1) | np.diff(np.asarray(ep.gripper, dtype=np.int64)).astype(bool)])
    keep[-1] = True
    idx = np.flatnonzero(keep)
    qk, tk = q[idx], t[idx]
    times, vel = time_trajectory(qk, tk, vmax, amax)
    pv, pa = hermite_peaks(qk, vel, np.diff(times))
    peak_v = pv.max(axis=0) / L.moveit_velocity()
    peak_a = pa.max(axis=0) / L.moveit_acceleration()
    if np.any(peak_v > opts.speed * 1.001) or np.any(peak_a > opts.speed * 1.001):
        reasons.append(f"the trajectory could not be timed within {opts.speed:g} x the MoveIt limits.")
    trajectory = Segment(times + LEAD_TIME, qk, vel)

    # 4. move to the start, slowly
    fs = opts.start_speed
    T = cubic_to_rest(qk[0] - start_q, fs * L.moveit_velocity(), fs * L.moveit_acceleration())
    d0 = np.abs(qk[0] - start_q)
    move = Segment(np.array([T]), qk[:1].copy(), np.zeros((1, 7)))

    g = np.asarray(ep.gripper, dtype=np.int64)[idx]
    events = [(float(trajectory.times[0]), "close" if g[0] else "open")]
    for i in np.flatnonzero(np.diff(g)) + 1:
        events.append((float(trajectory.times[i]), "close" if g[i] else "open"))

    return Plan(
        episode=ep.id, task=ep.task, joint_names=L.JOINT_NAMES, start=start_q, move_to_start=move, trajectory=trajectory,
        sample_index=idx, turns_shifted=turns, roll_travel=travel, position_min=q.min(axis=0), position_max=q.max(axis=0),
        peak_velocity=peak_v, peak_acceleration=peak_a,
        start_peak_velocity=1.5 * d0 / T / L.moveit_velocity(), start_peak_acceleration=6 * d0 / T**2 / L.moveit_acceleration(),
        episode_duration=float(t[-1]), gripper_events=events, options=opts, reasons=reasons,
    )
