"""ROS1 messages of the ROS-TCP endpoint, (de)serialized with ``rosbags`` (no ROS install needed).

Types on the wire (ROS1 names, ``pkg/Type``):

* ``relaxed_ik_ros1/EEPoseGoals`` (bryceikeda/relaxed_ik_ros1, branch ranged-ik): what the paper's
  HoloLens app publishes; defined here because it is not a stock ROS message.
* ``sensor_msgs/JointState``: the IK answer sent back to Unity.
* ``std_msgs/Bool``: ardemo's extra gripper and record topics.

rosbags names types ``pkg/msg/Type``; :func:`rosbags_name` converts. ROS quaternions are
x, y, z, w; every value this module returns or takes is w, x, y, z (converted here, at the
boundary).
"""

from __future__ import annotations

import time
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ...errors import ProtocolError
from ...transforms import quat_from_xyzw, quat_to_xyzw

EE_POSE_GOALS = "relaxed_ik_ros1/EEPoseGoals"
JOINT_STATE = "sensor_msgs/JointState"
BOOL = "std_msgs/Bool"

EE_POSE_GOALS_MSG = """\
std_msgs/Header header
geometry_msgs/Pose[] ee_poses
geometry_msgs/Twist[] tolerances
"""
"""The message text of ``relaxed_ik_ros1/EEPoseGoals`` (MD5 53bcbdf6cd22e9cc87da1de741a651ce)."""

EE_POSE_GOALS_MD5 = "53bcbdf6cd22e9cc87da1de741a651ce"
JOINT_STATE_MD5 = "3066dcd76a6cfaef579bd0f34173e9fd"


def rosbags_name(ros_type: str) -> str:
    """``sensor_msgs/JointState`` (ROS1, as Unity names it) -> ``sensor_msgs/msg/JointState`` (rosbags)."""
    parts = ros_type.strip().split("/")
    if len(parts) == 2 and all(parts):
        return f"{parts[0]}/msg/{parts[1]}"
    if len(parts) == 3 and parts[1] == "msg" and parts[0] and parts[2]:
        return ros_type.strip()
    raise ProtocolError(f"'{ros_type}' is not a ROS message type name (expected package/Type).")


def ros1_name(ros_type: str) -> str:
    """``sensor_msgs/msg/JointState`` -> ``sensor_msgs/JointState`` (the inverse of :func:`rosbags_name`)."""
    pkg, _, name = rosbags_name(ros_type).split("/")
    return f"{pkg}/{name}"


def ros_stamp(t: float) -> tuple[int, int]:
    """Seconds since the Unix epoch -> ROS1 time ``(secs, nsecs)``."""
    ns = int(round(t * 1e9))
    return ns // 1_000_000_000, ns % 1_000_000_000


@dataclass(frozen=True)
class PoseGoal:
    """One pose of an EEPoseGoals message: position (m) and orientation (w, x, y, z), in the
    message's frame (by the RelaxedIK convention: ``gripper_link`` in ``torso_lift_link``)."""

    pos: NDArray[np.float64]
    quat: NDArray[np.float64]


@dataclass(frozen=True)
class EEPoseGoalsMsg:
    """A decoded ``relaxed_ik_ros1/EEPoseGoals``: header fields and the poses (tolerances dropped)."""

    seq: int
    stamp: float
    frame_id: str
    poses: list[PoseGoal]
    n_tolerances: int


class RosMessages:
    """A ROS1 (Noetic) rosbags typestore with ``relaxed_ik_ros1/EEPoseGoals`` registered, and the
    few encoders/decoders the endpoint needs. One per server (building it takes ~0.1 s)."""

    def __init__(self) -> None:
        from rosbags.typesys import Stores, get_types_from_msg, get_typestore

        self.store = get_typestore(Stores.ROS1_NOETIC)
        self.store.register(get_types_from_msg(EE_POSE_GOALS_MSG, rosbags_name(EE_POSE_GOALS)))
        self._t = self.store.types

    # -- generic ---------------------------------------------------------------------------------
    def knows(self, ros_type: str) -> bool:
        """Whether the typestore can (de)serialize ``ros_type`` (either naming style)."""
        try:
            return rosbags_name(ros_type) in self._t
        except ProtocolError:
            return False

    def md5(self, ros_type: str) -> str:
        """The ROS1 MD5 sum of a message type."""
        return self.store.generate_msgdef(rosbags_name(ros_type), ros_version=1)[1]

    def deserialize(self, raw: bytes | bytearray | memoryview, ros_type: str):
        """ROS1 bytes -> rosbags message object; raises :class:`ProtocolError` on bad bytes."""
        name = rosbags_name(ros_type)
        try:
            return self.store.deserialize_ros1(bytes(raw), name)
        except Exception as exc:  # rosbags raises SerdeError, struct.error, UnicodeDecodeError, ...
            raise ProtocolError(f"could not deserialize a {ros1_name(name)} message of {len(raw)} bytes ({exc}).") from None

    def serialize(self, msg, ros_type: str) -> bytes:
        """rosbags message object -> ROS1 bytes."""
        return bytes(self.store.serialize_ros1(msg, rosbags_name(ros_type)))

    def _header(self, seq: int, stamp: float, frame_id: str):
        secs, nsecs = ros_stamp(stamp)
        return self._t["std_msgs/msg/Header"](
            seq=int(seq) & 0xFFFFFFFF, stamp=self._t["builtin_interfaces/msg/Time"](sec=secs, nanosec=nsecs), frame_id=frame_id
        )

    # -- relaxed_ik_ros1/EEPoseGoals --------------------------------------------------------------
    def decode_ee_pose_goals(self, raw: bytes | bytearray | memoryview) -> EEPoseGoalsMsg:
        """Decode EEPoseGoals; quaternions come back w-first (ROS sends x, y, z, w)."""
        msg = self.deserialize(raw, EE_POSE_GOALS)
        poses = []
        for p in msg.ee_poses:
            pos = np.array([p.position.x, p.position.y, p.position.z], dtype=np.float64)
            # ROS geometry_msgs/Quaternion is x, y, z, w; ardemo is w, x, y, z.
            quat = quat_from_xyzw([p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w])
            poses.append(PoseGoal(pos, quat))
        st = msg.header.stamp
        return EEPoseGoalsMsg(
            seq=int(msg.header.seq),
            stamp=st.sec + st.nanosec * 1e-9,
            frame_id=str(msg.header.frame_id),
            poses=poses,
            n_tolerances=len(msg.tolerances),
        )

    def encode_ee_pose_goals(
        self, poses: Sequence[tuple[ArrayLike, ArrayLike]], seq: int = 0, stamp: float = 0.0, frame_id: str = ""
    ) -> bytes:
        """Encode EEPoseGoals from ``[(pos (3,) m, quat (4,) w-first), ...]`` with no tolerances
        (what the HoloLens app sends: default header, one pose)."""
        T = self._t
        ros_poses = []
        for pos, quat in poses:
            x, y, z = (float(v) for v in np.asarray(pos, dtype=np.float64))
            qx, qy, qz, qw = (float(v) for v in quat_to_xyzw(quat))  # ROS order x, y, z, w
            ros_poses.append(
                T["geometry_msgs/msg/Pose"](
                    position=T["geometry_msgs/msg/Point"](x=x, y=y, z=z),
                    orientation=T["geometry_msgs/msg/Quaternion"](x=qx, y=qy, z=qz, w=qw),
                )
            )
        msg = T[rosbags_name(EE_POSE_GOALS)](header=self._header(seq, stamp, frame_id), ee_poses=ros_poses, tolerances=[])
        return self.serialize(msg, EE_POSE_GOALS)

    # -- sensor_msgs/JointState ---------------------------------------------------------------------
    def encode_joint_state(
        self, names: Sequence[str], positions: ArrayLike, seq: int = 0, stamp: float | None = None, frame_id: str = ""
    ) -> bytes:
        """Encode a JointState with names and positions (rad); velocity and effort empty.
        ``stamp`` is Unix seconds (None = now)."""
        pos = np.asarray(positions, dtype=np.float64).reshape(-1)
        if len(pos) != len(names):
            raise ValueError(f"{len(names)} joint names but {len(pos)} positions")
        msg = self._t["sensor_msgs/msg/JointState"](
            header=self._header(seq, time.time() if stamp is None else stamp, frame_id),
            name=[str(n) for n in names],
            position=pos.copy(),
            velocity=np.zeros(0, dtype=np.float64),
            effort=np.zeros(0, dtype=np.float64),
        )
        return self.serialize(msg, JOINT_STATE)

    def decode_joint_state(self, raw: bytes | bytearray | memoryview) -> tuple[list[str], NDArray[np.float64], float]:
        """Decode a JointState -> (names, positions rad, stamp Unix s)."""
        msg = self.deserialize(raw, JOINT_STATE)
        st = msg.header.stamp
        return list(msg.name), np.asarray(msg.position, dtype=np.float64).copy(), st.sec + st.nanosec * 1e-9

    # -- std_msgs/Bool --------------------------------------------------------------------------------
    def decode_bool(self, raw: bytes | bytearray | memoryview) -> bool:
        """Decode std_msgs/Bool (one byte)."""
        return bool(self.deserialize(raw, BOOL).data)

    def encode_bool(self, value: bool) -> bytes:
        """Encode std_msgs/Bool."""
        return self.serialize(self._t["std_msgs/msg/Bool"](data=bool(value)), BOOL)
