"""robot: the Fetch arm model (gymnasium-robotics MJCF), joint names and limits, FK and IK
(box-constrained damped least squares on MuJoCo's kinematics).

``FetchIK``/``IKResult`` and ``FetchKinematics``/``Pose`` load on first use (MuJoCo and DAQP take
a moment to import), so that constants such as ``ARM_JOINTS`` are cheap to import.
"""

from .fetch import ARM_JOINTS, FIXED_JOINTS, HOME_JOINTS, TOP_DOWN_QUAT, TORSO_LIFT

__all__ = ["ARM_JOINTS", "FIXED_JOINTS", "HOME_JOINTS", "TOP_DOWN_QUAT", "TORSO_LIFT", "FetchIK", "IKResult", "FetchKinematics", "Pose"]


def __getattr__(name: str):
    if name in ("FetchIK", "IKResult"):
        from . import ik

        return getattr(ik, name)
    if name in ("FetchKinematics", "Pose"):
        from . import kinematics

        return getattr(kinematics, name)
    raise AttributeError(name)
