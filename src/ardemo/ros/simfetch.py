"""sim-fetch: a ROS1 node that stands in for a Fetch's arm and gripper controllers, backed by
ardemo's MuJoCo Fetch (:class:`~ardemo.sim.scene.FetchSim`).

It serves what the robot serves, under the same names, following robot_controllers' rules
(:mod:`ardemo.ros.controller`):

* ``arm_controller/follow_joint_trajectory`` (``control_msgs/FollowJointTrajectoryAction``),
* ``gripper_controller/gripper_action`` (``control_msgs/GripperCommandAction``),
* ``/joint_states`` (``sensor_msgs/JointState``) every tick (100 Hz of simulated time), the arm
  (and the held torso / head joints) in one message and the gripper fingers in another, as the
  robot's drivers do; continuous joints reported wrapped to [-π, π].

It sets the parameter ``/ardemo/simulated_robot`` = true (the interlock ``ardemo robot replay``
checks) and ``/use_sim_time`` = true, and publishes ``/clock``: the simulation's own clock is ROS
time, so ``--time-scale K`` runs it K times faster than the wall clock (``0``: as fast as the CPU
allows) and every ROS node that uses ROS time (rospy, actionlib, ardemo's client) sees the same
physics at the same timing. At K = 1 it runs in real time.

Simulator-only extras, under the node's namespace: ``/sim_fetch/load_scene`` (``std_msgs/String``,
the path of an episode file: place its block / goal / waypoints, put the arm at home, open the
gripper) and ``/sim_fetch/task`` (``std_msgs/String``, JSON, 10 Hz: the task's own success verdict
on what happened since the scene was loaded, :class:`~ardemo.sim.criteria.Tracker`).
``trace`` writes one CSV row per tick: sim and wall time, desired and measured joints (rad, as
simulated: roll joints not wrapped), gripper opening (m), whether an arm goal is active, scene id.
"""

from __future__ import annotations

import csv
import json
import os
import queue
import signal
import time as _time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from ..robot.fetch import FIXED_JOINTS, HOME_JOINTS
from . import limits as L
from ._import import require_ros
from .controller import GoalSpec, GripperController, TrajectoryController
from .errors import RosError
from .msgs import INVALID_GOAL, control_msgs

TICK = 0.01
"""s of simulated time per control tick (the controllers' and /joint_states' 100 Hz)."""
CLOCK_START = 1.0
"""s: the simulated ROS time at start (0 would read as "unset")."""
NODE = "sim_fetch"


@dataclass
class SimFetchOptions:
    task: str = "pick_place"
    scene: str | None = None
    """episode file whose scene to place at start"""
    time_scale: float = 1.0
    trace: str | None = None
    seed: int = 0


def _goal_spec(goal: Any) -> GoalSpec | None:
    """A FollowJointTrajectory goal message -> GoalSpec (None if its points are malformed)."""
    tr = goal.trajectory
    names = list(tr.joint_names)
    n = len(names)
    pts = list(tr.points)
    if any(len(p.positions) != n for p in pts):
        return None
    vel = [list(p.velocities) for p in pts] if pts and all(len(p.velocities) == n for p in pts) else []
    acc = [list(p.accelerations) for p in pts] if vel and all(len(p.accelerations) == n for p in pts) else []
    return GoalSpec(
        joint_names=names, times=[p.time_from_start.to_sec() for p in pts], positions=[list(p.positions) for p in pts],
        velocities=vel, accelerations=acc, start=tr.header.stamp.to_sec(),
        path_tolerance={t.name: t.position for t in goal.path_tolerance},
        goal_tolerance={t.name: t.position for t in goal.goal_tolerance},
        goal_time_tolerance=goal.goal_time_tolerance.to_sec(),
    )


class SimFetch:
    """The node. ``run()`` blocks until SIGINT / SIGTERM or ROS shutdown."""

    def __init__(self, options: SimFetchOptions) -> None:
        from ..sim.criteria import Tracker, sample_scene
        from ..sim.scene import FINGER_OPEN, FetchSim

        self.rospy, self.actionlib = require_ros()
        import rosgraph
        from rosgraph_msgs.msg import Clock
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        self.opts = options
        self._FetchSim, self._Tracker, self._finger_open = FetchSim, Tracker, FINGER_OPEN
        master = rosgraph.Master("/" + NODE)
        if not master.is_online():
            raise RosError(f"no ROS master at {rosgraph.get_master_uri()}; start one (roscore / rosmaster --core) first.")
        master.setParam("/use_sim_time", True)  # before init_node, so this node runs on its own clock too
        master.setParam(L.SIMULATED_PARAM, True)
        self.Clock, self.JointState, self.String = Clock, JointState, String
        self.msgs = control_msgs()
        self.events: queue.Queue = queue.Queue()
        self.now = CLOCK_START
        self.scene_id = ""
        self.sim = None
        self._load(options.task, None if options.scene is None else Path(options.scene),
                   sample=lambda task: sample_scene(task, np.random.default_rng(options.seed)))
        rospy = self.rospy
        rospy.init_node(NODE, disable_signals=True)
        # queue_size=None: synchronous writes (a queued publisher yields the CPU on every message)
        self.pub_clock = rospy.Publisher("/clock", Clock, queue_size=None)
        self.pub_joints = rospy.Publisher(L.JOINT_STATES, JointState, queue_size=None)
        self.pub_task = rospy.Publisher(f"/{NODE}/task", String, queue_size=1, latch=True)
        rospy.Subscriber(f"/{NODE}/load_scene", String, lambda m: self.events.put(("scene", m.data)))
        self.arm_server = self.actionlib.ActionServer(
            L.ARM_ACTION, self.msgs.FollowJointTrajectoryAction, lambda gh: self.events.put(("arm", gh)),
            lambda gh: self.events.put(("arm_cancel", gh)), auto_start=False)
        self.grip_server = self.actionlib.ActionServer(
            L.GRIPPER_ACTION, self.msgs.GripperCommandAction, lambda gh: self.events.put(("grip", gh)),
            lambda gh: self.events.put(("grip_cancel", gh)), auto_start=False)
        self.arm_gh = None
        self.grip_gh = None
        self.arm_server.start()
        self.grip_server.start()
        self._stop = False
        self._trace = None
        if options.trace:
            f = open(options.trace, "w", newline="")
            w = csv.writer(f)
            w.writerow(["t", "wall"] + [f"desired_{n}" for n in L.JOINT_NAMES] + [f"measured_{n}" for n in L.JOINT_NAMES] + ["opening", "goal_active", "scene"])
            f.flush()
            self._trace = (f, w)

    # -- scenes ---------------------------------------------------------------------------------
    def _load(self, task: str, episode: Path | None, sample=None) -> None:
        scene: dict[str, Any]
        if episode is not None:
            from ..dataset import read_episode

            ep = read_episode(episode)
            task, scene, self.scene_id = ep.task, dict(ep.scene), ep.id
        else:
            scene, self.scene_id = sample(task), f"sampled-{task}"
        if self.sim is None or self.sim.task != task:
            self.sim = self._FetchSim(task)
            self.tracker = self._Tracker(task)
        self.sim.reset(HOME_JOINTS, scene)
        self.tracker.reset(self.sim.scene)
        self.tracker.gripper_command(self.sim, False)
        self.tracker.update(self.sim)
        self.arm = TrajectoryController(self.sim.joints())
        self.gripper = GripperController()
        self._gripper_pos = L.GRIPPER_OPEN

    # -- events (taken on the simulation thread between ticks) ----------------------------------
    def _handle(self, kind: str, item: Any) -> None:
        m = self.msgs
        if kind == "scene":
            for gh, what in ((self.arm_gh, "arm"), (self.grip_gh, "gripper")):
                if gh is not None:
                    gh.set_aborted(None, "the scene was reloaded")
            self.arm_gh = self.grip_gh = None
            try:
                self._load(self.sim.task, Path(item))
            except Exception as exc:  # a bad path must not kill the stand-in robot
                self.rospy.logerr(f"sim_fetch: cannot load scene {item}: {exc}")
            self._publish_task()
        elif kind == "arm":
            spec = _goal_spec(item.get_goal())
            item.set_accepted()
            if spec is None:
                item.set_aborted(m.FollowJointTrajectoryResult(error_code=INVALID_GOAL, error_string="point sizes do not match the joint names"))
                return
            new, old = self.arm.accept(spec, self.now, self.sim.joints())
            if old is not None and self.arm_gh is not None:
                self.arm_gh.set_canceled(m.FollowJointTrajectoryResult(), "preempted by a new goal")
                self.arm_gh = None
            if new is None:
                self.arm_gh = item
            elif new.status == "succeeded":
                item.set_succeeded(m.FollowJointTrajectoryResult(error_code=new.error_code, error_string=new.text))
            else:
                item.set_aborted(m.FollowJointTrajectoryResult(error_code=new.error_code, error_string=new.text), new.text)
        elif kind == "arm_cancel":
            if self.arm_gh is not None and item.get_goal_id().id == self.arm_gh.get_goal_id().id:
                self.arm.accept(GoalSpec(list(L.JOINT_NAMES), [], []), self.now, self.sim.joints())
                self.arm_gh.set_canceled(m.FollowJointTrajectoryResult(), "canceled")
                self.arm_gh = None
        elif kind == "grip":
            goal = item.get_goal()
            item.set_accepted()
            if self.gripper.accept(goal.command.position, goal.command.max_effort, self.now, self._opening()) and self.grip_gh is not None:
                self.grip_gh.set_canceled(self._grip_result(), "preempted by a new goal")
            self.grip_gh = item
            closing = self.gripper.target < self._finger_open  # what the task tracker calls closed
            self.tracker.gripper_command(self.sim, closing)
            self._apply_gripper()
        elif kind == "grip_cancel":
            if self.grip_gh is not None and item.get_goal_id().id == self.grip_gh.get_goal_id().id:
                self.gripper.active = False
                self.grip_gh.set_canceled(self._grip_result(), "canceled")
                self.grip_gh = None

    def _opening(self) -> float:
        return float(self.sim.fingers().sum())

    def _grip_result(self, stalled: bool = False, reached: bool = False) -> Any:
        return self.msgs.GripperCommandResult(position=self._opening(), effort=0.0, stalled=stalled, reached_goal=reached)

    def _apply_gripper(self) -> None:
        s = self.sim
        s.data.ctrl[s.act_finger] = self.gripper.target / 2
        s.model.actuator_forcerange[s.act_finger] = np.array([-1.0, 1.0]) * min(self.gripper.effort / 2, s.params.finger_force)

    # -- publishing -----------------------------------------------------------------------------
    def _publish_task(self) -> None:
        tr = self.tracker
        state = {"scene": self.scene_id, "task": self.sim.task, "time": self.now, "success": bool(tr.episode_success()),
                 "success_now": bool(tr.success_now()), "distance": float(tr.episode_distance())}
        self.pub_task.publish(self.String(data=json.dumps(state)))

    def _publish_state(self, stamp: Any, q: np.ndarray, qd: np.ndarray) -> None:
        js = self.JointState()
        js.header.stamp = stamp
        js.name = list(L.JOINT_NAMES) + list(FIXED_JOINTS)
        js.position = list(L.normalize_reported(q)) + list(FIXED_JOINTS.values())
        js.velocity = list(qd) + [0.0] * len(FIXED_JOINTS)
        self.pub_joints.publish(js)
        g = self.JointState()
        g.header.stamp = stamp
        g.name = list(L.GRIPPER_JOINTS)
        f = self.sim.fingers()
        g.position = [float(f[1]), float(f[0])]
        self.pub_joints.publish(g)

    def _feedback(self, stamp: Any, q: np.ndarray) -> None:
        m = self.msgs
        fb = m.FollowJointTrajectoryFeedback()
        fb.header.stamp = stamp
        fb.joint_names = list(L.JOINT_NAMES)
        traj = self.arm.traj
        t_from = self.rospy.Duration.from_sec(max(0.0, self.now - float(traj.times[0]))) if traj is not None else self.rospy.Duration(0)
        fb.desired = m.JointTrajectoryPoint(positions=list(self.arm.desired), velocities=list(self.arm.desired_vel), time_from_start=t_from)
        fb.actual = m.JointTrajectoryPoint(positions=list(q), time_from_start=t_from)
        fb.error = m.JointTrajectoryPoint(positions=list(self.arm.desired - q), time_from_start=t_from)
        self.arm_gh.publish_feedback(fb)

    # -- the loop -------------------------------------------------------------------------------
    def run(self) -> None:
        rospy, m = self.rospy, self.msgs
        # SIGINT and SIGTERM end the loop cleanly (explicitly: a shell's background job inherits SIGINT ignored)
        for sig in (signal.SIGINT, signal.SIGTERM):
            signal.signal(sig, lambda *_: setattr(self, "_stop", True))
        wall0, sim0 = _time.monotonic(), self.now
        k = 0
        try:
            while not self._stop and not rospy.is_shutdown():
                while True:
                    try:
                        self._handle(*self.events.get_nowait())
                    except queue.Empty:
                        break
                q = self.sim.joints()
                cmd, outcome = self.arm.step(self.now, TICK, q)
                self.sim.advance(TICK, cmd, on_step=self.tracker.observe)
                self.tracker.update(self.sim)
                self.now += TICK
                k += 1
                q = self.sim.joints()
                stamp = rospy.Time.from_sec(self.now)
                try:
                    self.pub_clock.publish(self.Clock(clock=stamp))
                except rospy.ROSException:  # shut down from outside (e.g. the master started another sim_fetch)
                    break
                self._publish_state(stamp, q, self.sim.joint_velocities())
                if outcome is not None and self.arm_gh is not None:
                    res = m.FollowJointTrajectoryResult(error_code=outcome.error_code, error_string=outcome.text)
                    (self.arm_gh.set_succeeded if outcome.status == "succeeded" else self.arm_gh.set_aborted)(res, outcome.text)
                    self.arm_gh = None
                elif self.arm_gh is not None and k % 5 == 0:
                    self._feedback(stamp, q)
                g = self.gripper.step(self.now, self._opening())
                if g is not None and self.grip_gh is not None:
                    self.grip_gh.set_succeeded(m.GripperCommandResult(position=g.position, effort=g.effort, stalled=g.stalled, reached_goal=g.reached_goal))
                    self.grip_gh = None
                if k % 10 == 0:
                    self._publish_task()
                if self._trace is not None:
                    self._trace[1].writerow([f"{self.now:.4f}", f"{_time.time():.4f}"] + [f"{v:.5f}" for v in self.arm.desired]
                                            + [f"{v:.5f}" for v in q] + [f"{self._opening():.4f}", int(self.arm.active), self.scene_id])
                    if k % 20 == 0:
                        self._trace[0].flush()
                if self.opts.time_scale > 0:
                    ahead = (self.now - sim0) / self.opts.time_scale - (_time.monotonic() - wall0)
                    if ahead > 0:
                        _time.sleep(ahead)
        finally:
            if self._trace is not None:
                self._trace[0].close()
            rospy.signal_shutdown("sim_fetch stopped")


def run_sim_fetch(options: SimFetchOptions) -> None:
    """Start the node and run until interrupted (see the module docstring)."""
    if options.time_scale < 0:
        raise RosError("the time scale must be >= 0 (0 = as fast as possible).")
    SimFetch(options).run()
