"""Topic names the endpoint serves and reads, and the frames goal poses are expressed in."""

from __future__ import annotations

from dataclasses import dataclass

from .messages import BOOL, EE_POSE_GOALS, JOINT_STATE


@dataclass(frozen=True)
class RosTcpTopics:
    """Topic names and the frames goal poses are read in.

    Attributes:
        goals: EEPoseGoals topic the app publishes (``relaxed_ik_ros1/EEPoseGoals``).
        solutions: JointState topic answered per goal (``sensor_msgs/JointState``).
        gripper: ardemo extra, ``std_msgs/Bool`` True = closed; None disables it.
        record: ardemo extra, ``std_msgs/Bool`` True = start a take, False = stop it; None disables it.
        goal_frame: the frame goal poses are expressed in: an MJCF body of the Fetch model that the
            arm joints do not move (``torso_lift_link`` as RelaxedIK's Fetch config, or ``base_link``).
        goal_link: what a goal pose places: a body rigidly attached to the gripper (``gripper_link``
            as RelaxedIK, ``wrist_roll_link``) or ``grip`` (ardemo's grip site, 2 cm ahead).
    """

    goals: str = "/relaxed_ik/ee_pose_goals"
    solutions: str = "/relaxed_ik/joint_angle_solutions"
    gripper: str | None = "/ardemo/gripper"
    record: str | None = "/ardemo/record"
    goal_frame: str = "torso_lift_link"
    goal_link: str = "gripper_link"

    def advertised(self) -> dict[str, str]:
        """Topic -> ROS1 type of the topics this endpoint serves (the ``__topic_list`` answer)."""
        out = {self.goals: EE_POSE_GOALS, self.solutions: JOINT_STATE}
        if self.gripper:
            out[self.gripper] = BOOL
        if self.record:
            out[self.record] = BOOL
        return out

    def consumed(self) -> dict[str, str]:
        """Topic -> ROS1 type of the topics this endpoint reads from clients."""
        out = {self.goals: EE_POSE_GOALS}
        if self.gripper:
            out[self.gripper] = BOOL
        if self.record:
            out[self.record] = BOOL
        return out
