"""The real Fetch's limits and interface names, as its ROS1 software declares them.

Sources: fetch_description's URDF (position limits, and the velocity limits the controllers
clamp to), fetch_moveit_config's ``joint_limits.yaml`` (the velocity / acceleration limits a
planned trajectory should respect), robot_controllers' defaults (tolerances, deadlines) and
fetch_bringup's controller names. Radians, seconds, metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..robot.fetch import ARM_JOINTS, POSITION_LIMITS, VELOCITY_LIMITS

JOINT_NAMES: tuple[str, ...] = ARM_JOINTS
"""The arm joints in the Fetch order, with their ROS names (``..._joint``)."""
CONTINUOUS: tuple[str, ...] = ("upperarm_roll_joint", "forearm_roll_joint", "wrist_roll_joint")
"""The roll joints: continuous (no position limit) on the real robot."""
CONTINUOUS_MASK: NDArray[np.bool_] = np.array([n in CONTINUOUS for n in JOINT_NAMES])

MOVEIT_VELOCITY: dict[str, float] = {
    "shoulder_pan_joint": 1.256, "shoulder_lift_joint": 1.0, "upperarm_roll_joint": 1.57, "elbow_flex_joint": 1.5,
    "forearm_roll_joint": 1.57, "wrist_flex_joint": 2.26, "wrist_roll_joint": 2.26,
}
"""rad/s, fetch_moveit_config joint_limits.yaml."""
MOVEIT_ACCELERATION: dict[str, float] = {
    "shoulder_pan_joint": 1.5, "shoulder_lift_joint": 1.0, "upperarm_roll_joint": 1.5, "elbow_flex_joint": 1.5,
    "forearm_roll_joint": 1.5, "wrist_flex_joint": 2.5, "wrist_roll_joint": 2.5,
}
"""rad/s^2, fetch_moveit_config joint_limits.yaml."""

ARM_ACTION = "arm_controller/follow_joint_trajectory"
GRIPPER_ACTION = "gripper_controller/gripper_action"
JOINT_STATES = "/joint_states"
GRIPPER_JOINTS: tuple[str, ...] = ("l_gripper_finger_joint", "r_gripper_finger_joint")
GRIPPER_OPEN = 0.1
"""m: total finger opening of the open gripper (the command's upper bound)."""
GRIPPER_CLOSED = 0.0
GOAL_TOLERANCE = 0.02
"""rad: robot_controllers' default goal tolerance per joint."""
GOAL_TIME_TOLERANCE = 0.6
"""s: robot_controllers aborts a goal not reached by end + goal_time_tolerance + this."""
GRIPPER_TOLERANCE = 0.002
"""m: the gripper goal succeeds within this of the command."""
GRIPPER_STALL_TIME = 2.0
GRIPPER_STALL_MOTION = 0.005
"""The gripper goal ends "stalled" after GRIPPER_STALL_TIME s without this much motion (m)."""

SIMULATED_PARAM = "/ardemo/simulated_robot"
"""The ROS parameter sim-fetch sets to true; ``ardemo robot replay`` without ``--real`` refuses a
robot that does not set it."""


def position_limits() -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """(lower, upper) URDF position limits, ``JOINT_NAMES`` order (±inf for continuous joints)."""
    lo = np.array([POSITION_LIMITS[n][0] for n in JOINT_NAMES])
    hi = np.array([POSITION_LIMITS[n][1] for n in JOINT_NAMES])
    return lo, hi


def moveit_velocity() -> NDArray[np.float64]:
    return np.array([MOVEIT_VELOCITY[n] for n in JOINT_NAMES])


def moveit_acceleration() -> NDArray[np.float64]:
    return np.array([MOVEIT_ACCELERATION[n] for n in JOINT_NAMES])


def urdf_velocity() -> NDArray[np.float64]:
    """URDF velocity limits (rad/s): what the robot's controllers clamp a joint's speed to."""
    return np.array([VELOCITY_LIMITS[n] for n in JOINT_NAMES])


def wrap_to_pi(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """Angles wrapped to [-pi, pi) (how the robot reports its continuous joints)."""
    return (np.asarray(q, dtype=np.float64) + np.pi) % (2 * np.pi) - np.pi


def normalize_reported(q: NDArray[np.float64]) -> NDArray[np.float64]:
    """A joint vector as the robot reports it: continuous joints wrapped to [-pi, pi)."""
    q = np.array(q, dtype=np.float64)
    q[..., CONTINUOUS_MASK] = wrap_to_pi(q[..., CONTINUOUS_MASK])
    return q
