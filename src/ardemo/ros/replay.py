"""Replay an episode on a Fetch over ROS1, safely (``ardemo robot replay``).

Steps (each a reason to stop before or while the arm moves):

1. interlock: without ``real=True`` the robot must declare itself simulated
   (``/ardemo/simulated_robot``, set by sim-fetch), as Fetch's own simulation scripts refuse to
   run on a real robot;
2. wait for ``/joint_states`` and run the safety check (:func:`~ardemo.ros.plan.plan_episode`)
   against the measured start; refuse if it fails;
3. set the gripper's initial state and wait for it;
4. move to the start as its own goal (one point at ``time_from_start`` > 0, zero velocity, at most
   0.25 × the limits);
5. send the whole timed trajectory as one goal (positions + velocities, explicit goal tolerances),
   and the gripper goals at their planned times along it (the controller's feedback says how far
   the arm is; the robot's clock since sending is the fallback until the first feedback);
6. a result other than SUCCEEDED raises :class:`~ardemo.ros.errors.GoalFailed` with its error code;
   Ctrl-C (KeyboardInterrupt) at any point sends an empty trajectory (stop) and raises
   :class:`~ardemo.ros.errors.Interrupted`.
"""

from __future__ import annotations

import time as _time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from typing import Any

import numpy as np

from ..dataset.schema import Episode
from . import limits as L
from .client import STATES, FetchClient
from .errors import CheckFailed, GoalFailed, InterlockError, Interrupted
from .plan import CheckOptions, Plan, plan_episode

SETTLE = 0.5
"""s (ROS time) of holding still after the trajectory before the task verdict is read (sim-fetch)."""
RESULT_MARGIN = 5.0
ACCEPT_MARGIN = 10.0
"""Robot seconds a goal may take to reach the controller and start (network latency; a simulator
that runs faster than real time turns a wall-clock delay into many robot seconds)."""
"""s beyond a goal's own duration the client waits for its result before giving up."""


@dataclass
class RobotReplayResult:
    """One replay on the robot. Times are ROS time (s)."""

    episode: str
    task: str
    duration: float
    """planned duration of the main goal"""
    move_to_start: float
    arm_state: str
    error_code: int
    gripper: list[dict[str, Any]] = field(default_factory=list)
    """per gripper event: time, command, state, stalled, reached_goal"""
    final_error: float = float("nan")
    """max |measured - last point| over joints at the end (rad, roll joints modulo 2π)"""
    success: bool | None = None
    """sim-fetch only: the task's verdict"""
    distance: float | None = None
    wall_s: float = 0.0

    def to_dict(self) -> dict[str, Any]:
        d = asdict(self)
        if not np.isfinite(self.final_error):
            d["final_error"] = None
        return d


def _wait_arm(client: FetchClient, timeout: float) -> str:
    end = client.now() + timeout + ACCEPT_MARGIN
    wall_end = _time.monotonic() + timeout * 50 + 30  # the robot's clock may run faster or slower than the wall's
    while client.arm_state() in (0, 1, 6, 7):
        if client.now() > end or _time.monotonic() > wall_end:
            client.stop()
            return "TIMEOUT"
        _time.sleep(0.002)
    return STATES.get(client.arm_state(), "?")


def _check_result(client: FetchClient, what: str, state: str) -> int:
    res = client.arm_result()
    code = None if res is None else int(res.error_code)
    if state != "SUCCEEDED" or (code not in (None, 0)):
        raise GoalFailed(what, state, code, "" if res is None else str(res.error_string))
    return 0 if code is None else code


def replay_on_robot(
    client: FetchClient,
    ep: Episode,
    options: CheckOptions = CheckOptions(),
    real: bool = False,
    gripper_effort: float = 0.0,
    progress: Callable[[float], None] | None = None,
    judge: bool = False,
    plan_out: list[Plan] | None = None,
) -> RobotReplayResult:
    """Replay ``ep`` (see the module docstring). ``progress`` gets the fraction done (0 … 1) from the
    action feedback; ``judge`` reads sim-fetch's task verdict after ``SETTLE`` s; ``plan_out``
    receives the plan that was checked (also when the check refuses)."""
    wall0 = _time.perf_counter()
    if not real and not client.is_simulated():
        raise InterlockError(
            f"the robot at {client.master} does not declare itself simulated ({L.SIMULATED_PARAM}); pass --real to move a real robot.")
    start = client.wait_for_joints()
    plan = plan_episode(ep, start, options)
    if plan_out is not None:
        plan_out.append(plan)
    if not plan.ok:
        raise CheckFailed(plan.reasons)
    events = list(plan.gripper_events)
    grip_log: list[dict[str, Any]] = []

    def note(entry: dict[str, Any], state: str, res: Any) -> None:
        entry.update(state=state, stalled=bool(res.stalled) if res else None, reached_goal=bool(res.reached_goal) if res else None)

    def gripper(t: float, command: str, wait: bool) -> None:
        if grip_log and grip_log[-1]["state"] == "SENT":  # the previous goal's outcome, before this one replaces it
            note(grip_log[-1], STATES.get(client.gripper.get_state(), "?"), client.gripper.get_result())
        client.send_gripper(L.GRIPPER_CLOSED if command == "close" else L.GRIPPER_OPEN, gripper_effort)
        entry = {"time": t, "command": command, "state": "SENT"}
        grip_log.append(entry)
        if wait:
            note(entry, *client.wait_gripper(L.GRIPPER_STALL_TIME + 3.0))

    try:
        t0, c0 = events.pop(0)
        gripper(t0, c0, wait=True)
        client.send_arm(client.trajectory_goal(plan.move_to_start))
        state = _wait_arm(client, plan.move_to_start.duration + RESULT_MARGIN)
        _check_result(client, "move-to-start", state)

        duration = plan.duration

        # where the arm is along the trajectory comes from the controller's feedback (robot
        # seconds since the trajectory started), so the gripper goals keep their place on the
        # arm's path whatever the goal's latency; the robot's clock is the fallback until then
        along: list[float] = []
        started: list[float] = []

        def on_feedback(fb: Any) -> None:
            t_from = fb.desired.time_from_start.to_sec()
            along.append(t_from)
            if not started:
                started.append(fb.header.stamp.to_sec() - t_from)
            if progress is not None:
                progress(min(1.0, t_from / duration))

        client.send_arm(client.trajectory_goal(plan.trajectory), feedback=on_feedback)
        t_sent = client.now()
        wall_end = _time.monotonic() + (duration + RESULT_MARGIN + ACCEPT_MARGIN) * 50 + 30
        while client.arm_state() in (0, 1, 6, 7):
            now = along[-1] if along else client.now() - t_sent
            while events and events[0][0] <= now:
                t, c = events.pop(0)
                gripper(t, c, wait=False)
            end = (started[0] if started else t_sent + ACCEPT_MARGIN) + duration + RESULT_MARGIN
            if client.now() > end or _time.monotonic() > wall_end:
                client.stop()
                raise GoalFailed("trajectory", "TIMEOUT")
            _time.sleep(0.002)
        state = STATES.get(client.arm_state(), "?")
        code = _check_result(client, "trajectory", state)
        for t, c in events:  # events at the very end
            gripper(t, c, wait=False)
        if grip_log and grip_log[-1]["state"] == "SENT":
            note(grip_log[-1], *client.wait_gripper(L.GRIPPER_STALL_TIME + 3.0))
        if progress is not None:
            progress(1.0)
        result = RobotReplayResult(ep.id, ep.task, duration, plan.move_to_start.duration, state, code, grip_log)
        q = client.wait_for_joints()
        err = np.abs(q - plan.trajectory.positions[-1])
        err[L.CONTINUOUS_MASK] = np.abs(L.wrap_to_pi(q - plan.trajectory.positions[-1])[L.CONTINUOUS_MASK])
        result.final_error = float(err.max())
        if judge:
            client.sleep(SETTLE)
            task = client.task_state() or {}
            result.success = task.get("success")
            result.distance = task.get("distance")
        result.wall_s = _time.perf_counter() - wall0
        return result
    except KeyboardInterrupt:
        client.stop()
        raise Interrupted("interrupted: the arm was sent a stop (an empty trajectory).") from None
