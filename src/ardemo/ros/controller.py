"""A joint trajectory controller that follows the rules of Fetch's robot_controllers (no ROS here).

sim-fetch runs one :class:`TrajectoryController` per tick of its simulation; the rules, as the
real robot's ``FollowJointTrajectoryController`` applies them:

* joints are matched by name; a goal whose names are not exactly the controller's (missing,
  extra, repeated or unknown) is refused with ``INVALID_JOINTS`` (-2);
* a header stamp of 0 means "start now"; when the first point's ``time_from_start`` is > 0 the
  current state (the desired point of the trajectory being executed, else the measured position) is
  inserted first, so a far first point at t = 0 makes the arm jump;
* continuous joints: the first point is taken the shortest way from the current position, and each
  later point the shortest way from the one before (a step > π goes the wrong way round);
* interpolation by what the points carry: quintic (positions, velocities, accelerations), cubic
  (positions, velocities) or linear (positions only);
* a new goal preempts the running one and is spliced in at the current time; an empty trajectory
  stops (holds the measured position);
* goal tolerance 0.02 rad per joint unless the goal gives one; a goal not within it by
  end + goal_time_tolerance + 0.6 s is aborted (``GOAL_TOLERANCE_VIOLATED``); path tolerance only
  when the goal gives one for every joint (``PATH_TOLERANCE_VIOLATED``);
* the commanded position may move at most the URDF velocity limit per second, so a too-fast
  trajectory lags and fails its tolerance, as the motors would (sim-fetch's addition: the real
  controller does not check velocities at all and its breakers trip instead).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from . import limits as L
from .msgs import GOAL_TOLERANCE_VIOLATED, INVALID_JOINTS, PATH_TOLERANCE_VIOLATED, SUCCESSFUL


def shortest(delta: NDArray[np.float64]) -> NDArray[np.float64]:
    """The shortest signed angle equal to ``delta`` modulo 2π (in [-π, π))."""
    return L.wrap_to_pi(delta)


@dataclass
class Trajectory:
    """Points at absolute times (s); ``vel`` / ``acc`` None when the points do not carry them."""

    times: NDArray[np.float64]
    pos: NDArray[np.float64]
    vel: NDArray[np.float64] | None
    acc: NDArray[np.float64] | None

    @property
    def end(self) -> float:
        return float(self.times[-1])

    def sample(self, t: float) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """(position, velocity) at time ``t`` (held at the ends)."""
        ts = self.times
        if t <= ts[0]:
            return self.pos[0].copy(), np.zeros(self.pos.shape[1]) if self.vel is None else self.vel[0].copy()
        if t >= ts[-1]:
            return self.pos[-1].copy(), np.zeros(self.pos.shape[1])
        i = int(np.searchsorted(ts, t, side="right")) - 1
        h = ts[i + 1] - ts[i]
        s = t - ts[i]
        p0, p1 = self.pos[i], self.pos[i + 1]
        if self.vel is None or h <= 0:
            return p0 + (p1 - p0) * (s / h), (p1 - p0) / h
        v0, v1 = self.vel[i], self.vel[i + 1]
        if self.acc is None:  # cubic
            c2 = (3 * (p1 - p0) - (2 * v0 + v1) * h) / h**2
            c3 = (2 * (p0 - p1) + (v0 + v1) * h) / h**3
            return p0 + v0 * s + c2 * s**2 + c3 * s**3, v0 + 2 * c2 * s + 3 * c3 * s**2
        a0, a1 = self.acc[i], self.acc[i + 1]  # quintic
        c3 = (20 * (p1 - p0) - (8 * v1 + 12 * v0) * h - (3 * a0 - a1) * h**2) / (2 * h**3)
        c4 = (30 * (p0 - p1) + (14 * v1 + 16 * v0) * h + (3 * a0 - 2 * a1) * h**2) / (2 * h**4)
        c5 = (12 * (p1 - p0) - 6 * (v1 + v0) * h - (a0 - a1) * h**2) / (2 * h**5)
        pos = p0 + v0 * s + a0 / 2 * s**2 + c3 * s**3 + c4 * s**4 + c5 * s**5
        vel = v0 + a0 * s + 3 * c3 * s**2 + 4 * c4 * s**3 + 5 * c5 * s**4
        return pos, vel


@dataclass
class GoalSpec:
    """A FollowJointTrajectory goal as plain numbers (times relative to ``start``, s)."""

    joint_names: list[str]
    times: list[float]
    positions: list[list[float]]
    velocities: list[list[float]] = field(default_factory=list)
    accelerations: list[list[float]] = field(default_factory=list)
    start: float = 0.0
    """absolute start time (the header stamp; 0 = now)"""
    path_tolerance: dict[str, float] = field(default_factory=dict)
    goal_tolerance: dict[str, float] = field(default_factory=dict)
    goal_time_tolerance: float = 0.0


@dataclass
class Outcome:
    """How the active goal ended: ``succeeded`` or ``aborted`` (with ``error_code``) or ``preempted``."""

    status: str
    error_code: int = SUCCESSFUL
    text: str = ""


class TrajectoryController:
    """One arm controller's state (positions in ``JOINT_NAMES`` order, rad; times in s)."""

    def __init__(self, q0: NDArray[np.float64], joint_names: tuple[str, ...] = L.JOINT_NAMES) -> None:
        self.names = tuple(joint_names)
        self.continuous = np.array([n in L.CONTINUOUS for n in self.names])
        self.vmax = L.urdf_velocity()
        self.traj: Trajectory | None = None
        self.hold = np.array(q0, dtype=np.float64)
        self.command = self.hold.copy()
        self.desired = self.hold.copy()
        self.desired_vel = np.zeros(len(self.names))
        self.active = False
        self.path_tol: NDArray[np.float64] | None = None
        self.goal_tol = np.full(len(self.names), L.GOAL_TOLERANCE)
        self.deadline = 0.0

    def reset(self, q: NDArray[np.float64]) -> None:
        """Forget any trajectory; hold ``q``."""
        self.__init__(q, self.names)

    def accept(self, goal: GoalSpec, now: float, measured: NDArray[np.float64]) -> tuple[Outcome | None, Outcome | None]:
        """Take a new goal at time ``now``. Returns (outcome of the new goal if it ends at once,
        outcome of the preempted goal if one was running)."""
        if len(goal.joint_names) != len(self.names) or set(goal.joint_names) != set(self.names):
            missing = sorted(set(self.names) - set(goal.joint_names))
            extra = sorted(set(goal.joint_names) - set(self.names))
            text = "joint names do not match the controller's" + (f"; missing {missing}" if missing else "") + (f"; unknown {extra}" if extra else "")
            return Outcome("aborted", INVALID_JOINTS, text), None
        preempted = Outcome("preempted") if self.active else None
        if not goal.times:  # an empty trajectory: stop where the arm is
            self.traj, self.active = None, False
            self.hold = np.array(measured, dtype=np.float64)
            self.command = self.hold.copy()
            self.desired, self.desired_vel = self.hold.copy(), np.zeros(len(self.names))
            return Outcome("succeeded", SUCCESSFUL, "stopped"), preempted
        order = [goal.joint_names.index(n) for n in self.names]
        pos = np.asarray(goal.positions, dtype=np.float64)[:, order]
        n = len(goal.times)
        vel = np.asarray(goal.velocities, dtype=np.float64)[:, order] if len(goal.velocities) == n else None
        acc = np.asarray(goal.accelerations, dtype=np.float64)[:, order] if vel is not None and len(goal.accelerations) == n else None
        start = now if goal.start <= 0 else goal.start
        times = start + np.asarray(goal.times, dtype=np.float64)
        cur, cur_vel = (self.desired.copy(), self.desired_vel.copy()) if self.active else (np.array(measured, dtype=np.float64), np.zeros(len(self.names)))
        # continuous joints: shortest way from the current position, then from point to point
        c = self.continuous
        pos[0, c] = cur[c] + shortest(pos[0, c] - cur[c])
        for i in range(1, n):
            pos[i, c] = pos[i - 1, c] + shortest(pos[i, c] - pos[i - 1, c])
        if goal.times[0] > 0:  # insert the current point
            times = np.concatenate([[now], times])
            pos = np.vstack([cur, pos])
            vel = None if vel is None else np.vstack([cur_vel, vel])
            acc = None if acc is None else np.vstack([np.zeros(len(self.names)), acc])
        self.traj = Trajectory(times, pos, vel, acc)
        self.active = True
        self.goal_tol = np.array([goal.goal_tolerance.get(nm, 0.0) or L.GOAL_TOLERANCE for nm in self.names])
        given = [goal.path_tolerance.get(nm, 0.0) for nm in self.names]
        self.path_tol = np.array(given) if all(v > 0 for v in given) else None
        self.deadline = self.traj.end + max(goal.goal_time_tolerance, 0.0) + L.GOAL_TIME_TOLERANCE
        return None, preempted

    def step(self, now: float, dt: float, measured: NDArray[np.float64]) -> tuple[NDArray[np.float64], Outcome | None]:
        """The commanded position for the next ``dt`` seconds, and how the active goal ended (if it did)."""
        outcome = None
        if self.traj is not None:
            self.desired, self.desired_vel = self.traj.sample(now + dt)
        else:
            self.desired, self.desired_vel = self.hold.copy(), np.zeros(len(self.names))
        step = np.clip(self.desired - self.command, -self.vmax * dt, self.vmax * dt)
        self.command = self.command + step
        if self.active and self.traj is not None:
            err = np.abs(measured - self.traj.sample(now)[0])
            if self.path_tol is not None and now < self.traj.end and np.any(err > self.path_tol):
                outcome = self._finish(measured, Outcome("aborted", PATH_TOLERANCE_VIOLATED, "path tolerance violated"))
            elif now >= self.traj.end:
                final_err = np.abs(measured - self.traj.pos[-1])
                if np.all(final_err <= self.goal_tol):
                    outcome = Outcome("succeeded", SUCCESSFUL)
                    self.active = False
                elif now > self.deadline:
                    worst = int(np.argmax(final_err / self.goal_tol))
                    outcome = self._finish(measured, Outcome("aborted", GOAL_TOLERANCE_VIOLATED,
                                                             f"{self.names[worst]} is {final_err[worst]:.3f} rad from the goal"))
        return self.command.copy(), outcome

    def _finish(self, measured: NDArray[np.float64], outcome: Outcome) -> Outcome:
        """Abort: hold the measured position."""
        self.traj, self.active = None, False
        self.hold = np.array(measured, dtype=np.float64)
        self.command = self.hold.copy()
        return outcome


MAX_GRIPPER_EFFORT = 200.0
"""N: the stand-in gripper's strongest squeeze (both fingers); ``max_effort`` <= 0 or above means this."""


@dataclass
class GripperOutcome:
    position: float
    effort: float
    stalled: bool
    reached_goal: bool


class GripperController:
    """robot_controllers' gripper rules: the command (total opening, m) is clamped to 0 … 0.1;
    ``max_effort`` <= 0 or too large means the maximum; a goal succeeds within 2 mm, or ends
    "stalled" (also succeeded, with ``stalled``) after 2 s without 5 mm of motion (a grasp)."""

    def __init__(self) -> None:
        self.active = False
        self.target = L.GRIPPER_OPEN
        self.effort = MAX_GRIPPER_EFFORT
        self._ref_pos = 0.0
        self._ref_time = 0.0

    def accept(self, position: float, max_effort: float, now: float, opening: float) -> bool:
        """Take a goal; returns whether a running goal was preempted."""
        preempted = self.active
        self.target = float(np.clip(position, L.GRIPPER_CLOSED, L.GRIPPER_OPEN))
        self.effort = MAX_GRIPPER_EFFORT if not 0 < max_effort <= MAX_GRIPPER_EFFORT else float(max_effort)
        self.active = True
        self._ref_pos, self._ref_time = opening, now
        return preempted

    def step(self, now: float, opening: float) -> GripperOutcome | None:
        if not self.active:
            return None
        if abs(opening - self.target) <= L.GRIPPER_TOLERANCE:
            self.active = False
            return GripperOutcome(opening, 0.0, False, True)
        if abs(opening - self._ref_pos) >= L.GRIPPER_STALL_MOTION:
            self._ref_pos, self._ref_time = opening, now
        elif now - self._ref_time >= L.GRIPPER_STALL_TIME:
            self.active = False
            return GripperOutcome(opening, self.effort, True, False)
        return None
