"""The robot side of a replay: a rospy node talking to a Fetch's standard controllers.

:class:`FetchClient` connects to a ROS master (``--master`` or ``ROS_MASTER_URI``), waits for the
two action servers, and follows ``/joint_states`` (messages may carry subsets of the joints: the
arm's are taken by name from messages that carry all seven, the gripper's opening from the finger
joints). All timing uses ROS time, so it is the simulator's clock when the robot is sim-fetch.
"""

from __future__ import annotations

import json
import os
import threading
import time as _time
from typing import Any, Callable

import numpy as np
from numpy.typing import NDArray

from . import limits as L
from ._import import require_ros
from .errors import RosError
from .msgs import control_msgs
from .plan import Segment

STATES = {0: "PENDING", 1: "ACTIVE", 2: "PREEMPTED", 3: "SUCCEEDED", 4: "ABORTED", 5: "REJECTED", 6: "PREEMPTING",
          7: "RECALLING", 8: "RECALLED", 9: "LOST"}


def connect_master(master: str | None, timeout: float = 5.0) -> str:
    """Point this process at ``master`` (or ``ROS_MASTER_URI``) and check it answers; returns its URI."""
    require_ros()
    import rosgraph

    if master:
        os.environ["ROS_MASTER_URI"] = master
    uri = os.environ.get("ROS_MASTER_URI", "http://localhost:11311")
    os.environ["ROS_MASTER_URI"] = uri
    deadline = _time.monotonic() + timeout
    while not rosgraph.Master("/ardemo_probe", master_uri=uri).is_online():
        if _time.monotonic() > deadline:
            raise RosError(f"no ROS master answers at {uri}; check ROS_MASTER_URI / --master and ROS_IP.")
        _time.sleep(0.1)
    return uri


class FetchClient:
    """A node with the arm and gripper action clients and a /joint_states follower."""

    def __init__(self, master: str | None = None, name: str = "ardemo_replay", timeout: float = 10.0) -> None:
        self.master = connect_master(master)
        self.rospy, self.actionlib = require_ros()
        from sensor_msgs.msg import JointState
        from std_msgs.msg import String

        rospy = self.rospy
        rospy.init_node(name, anonymous=True, disable_signals=True)
        self.msgs = control_msgs()
        self._lock = threading.Lock()
        self._joints: NDArray[np.float64] | None = None
        self._opening: float | None = None
        self._task: dict[str, Any] | None = None
        self._index: list[int] | None = None
        rospy.Subscriber(L.JOINT_STATES, JointState, self._on_joints, queue_size=50)
        rospy.Subscriber("/sim_fetch/task", String, self._on_task, queue_size=5)
        self.pub_scene = rospy.Publisher("/sim_fetch/load_scene", String, queue_size=1, latch=True)
        self.String = String
        self.arm = self.actionlib.SimpleActionClient(L.ARM_ACTION, self.msgs.FollowJointTrajectoryAction)
        self.gripper = self.actionlib.SimpleActionClient(L.GRIPPER_ACTION, self.msgs.GripperCommandAction)
        for what, client in (("arm", self.arm), ("gripper", self.gripper)):
            if not client.wait_for_server(rospy.Duration(timeout)) and not self._wait_wall(client, timeout):
                raise RosError(f"no {what} controller answers on {client.action_client.ns} within {timeout:g} s.")

    def _wait_wall(self, client: Any, timeout: float) -> bool:
        # under /use_sim_time a stalled clock would make wait_for_server wait forever: also poll by wall time
        deadline = _time.monotonic() + timeout
        while _time.monotonic() < deadline:
            if client.wait_for_server(self.rospy.Duration(0.05)):
                return True
        return False

    # -- state ----------------------------------------------------------------------------------
    def _on_joints(self, msg: Any) -> None:
        names = list(msg.name)
        if all(n in names for n in L.JOINT_NAMES):
            q = np.array([msg.position[names.index(n)] for n in L.JOINT_NAMES])
            with self._lock:
                self._joints = q
        if all(n in names for n in L.GRIPPER_JOINTS):
            with self._lock:
                self._opening = float(sum(msg.position[names.index(n)] for n in L.GRIPPER_JOINTS))

    def _on_task(self, msg: Any) -> None:
        with self._lock:
            self._task = json.loads(msg.data)

    def joints(self) -> NDArray[np.float64] | None:
        with self._lock:
            return None if self._joints is None else self._joints.copy()

    def wait_for_joints(self, timeout: float = 5.0) -> NDArray[np.float64]:
        """The measured arm joints (rad, Fetch order) from /joint_states."""
        deadline = _time.monotonic() + timeout
        while (q := self.joints()) is None:
            if _time.monotonic() > deadline:
                raise RosError(f"no {L.JOINT_STATES} with all seven arm joints within {timeout:g} s.")
            _time.sleep(0.01)
        return q

    def is_simulated(self) -> bool:
        """Whether the robot declares itself simulated (``/ardemo/simulated_robot``)."""
        return bool(self.rospy.get_param(L.SIMULATED_PARAM, False))

    def now(self) -> float:
        return self.rospy.get_time()

    def sleep(self, seconds: float) -> None:
        """Sleep in ROS time (the robot's clock), in small wall-clock slices so Ctrl-C is prompt."""
        end = self.now() + seconds
        while self.now() < end and not self.rospy.is_shutdown():
            _time.sleep(0.002)

    # -- goals ----------------------------------------------------------------------------------
    def trajectory_goal(self, seg: Segment, tolerance: float = L.GOAL_TOLERANCE, time_tolerance: float = 1.0) -> Any:
        m, rospy = self.msgs, self.rospy
        goal = m.FollowJointTrajectoryGoal()
        goal.trajectory.joint_names = list(L.JOINT_NAMES)
        for t, p, v in zip(seg.times, seg.positions, seg.velocities):
            goal.trajectory.points.append(m.JointTrajectoryPoint(positions=list(p), velocities=list(v), time_from_start=rospy.Duration.from_sec(float(t))))
        goal.goal_tolerance = [m.JointTolerance(name=n, position=tolerance) for n in L.JOINT_NAMES]
        goal.goal_time_tolerance = rospy.Duration.from_sec(time_tolerance)
        return goal

    def send_arm(self, goal: Any, feedback: Callable[[Any], None] | None = None) -> None:
        self.arm.send_goal(goal, feedback_cb=feedback)

    def stop(self) -> None:
        """Stop the arm where it is: an empty trajectory preempts the running goal."""
        goal = self.msgs.FollowJointTrajectoryGoal()
        goal.trajectory.joint_names = list(L.JOINT_NAMES)
        self.arm.send_goal(goal)

    def arm_state(self) -> int:
        return int(self.arm.get_state())

    def arm_result(self) -> Any:
        return self.arm.get_result()

    def send_gripper(self, position: float, effort: float) -> None:
        goal = self.msgs.GripperCommandGoal()
        goal.command.position = float(position)
        goal.command.max_effort = float(effort)
        self.gripper.send_goal(goal)

    def wait_gripper(self, timeout: float) -> tuple[str, Any]:
        """Wait (ROS time) for the gripper goal; (state name, result)."""
        end = self.now() + timeout
        while self.now() < end and self.gripper.get_state() in (0, 1, 6, 7):
            _time.sleep(0.002)
        return STATES.get(int(self.gripper.get_state()), "?"), self.gripper.get_result()

    # -- sim-fetch extras -----------------------------------------------------------------------
    def load_scene(self, episode_file: str, episode_id: str, timeout: float = 10.0) -> None:
        """Ask sim-fetch to place an episode's scene; waits until it reports that scene."""
        t_sent = self.now()
        self.pub_scene.publish(self.String(data=str(episode_file)))
        deadline = _time.monotonic() + timeout
        while (s := self.task_state() or {}).get("scene") != episode_id or s.get("time", 0.0) <= t_sent:
            if _time.monotonic() > deadline:
                raise RosError(f"sim-fetch did not load the scene of {episode_id} within {timeout:g} s.")
            _time.sleep(0.01)

    def task_state(self) -> dict[str, Any] | None:
        with self._lock:
            return None if self._task is None else dict(self._task)
