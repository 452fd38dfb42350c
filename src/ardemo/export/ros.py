"""One episode as a time-ordered stream of serialized ROS1 messages (shared by .bag and MCAP).

Topics (ROS1 type names; every stamp is the recorded sample's wall-clock time, ``created`` +
``/time``, and the bag/MCAP log time equals the header stamp):

=====================  ==========================  ===============================================
topic                  type                        content
=====================  ==========================  ===============================================
``/ardemo/episode``    ``std_msgs/String``         latched, once at the start: the episode's
                                                   attributes and scene as JSON (see
                                                   :func:`episode_info`), base frame, w-first
                                                   quaternions (ardemo's convention, stated in it)
``/joint_states``      ``sensor_msgs/JointState``  per sample: the 7 arm joints (rad, the Fetch
                                                   ``*_joint`` names) then the joints held still
                                                   (``torso_lift_joint`` m, head rad)
``/ardemo/ee_pose``    ``geometry_msgs/            per sample: the grip point in ``base_link``
                       PoseStamped``               (m); orientation x, y, z, w (ROS order)
``/ardemo/gripper``    ``std_msgs/Bool``           per sample: True = closed (grasping)
``/ardemo/pinch``      ``std_msgs/Float32``        per sample where known: thumb–index distance (m)
``/ardemo/key``        ``std_msgs/UInt8``          at each key data point of processed or
                                                   annotated episodes (``/keys``): its kind, 1
                                                   sharp turn ∩ dense, 2 grasp, 3 release, 4
                                                   start/end (``/key_kind``)
``/ardemo/hand``       ``geometry_msgs/PoseArray`` per tracked sample of episodes that kept the
                                                   raw hand: one pose per tracked joint (the
                                                   ``/hand`` order: WebXR's 25 joints, or
                                                   OpenXR's 26 with the palm first) in the
                                                   ``headset`` frame; ``calibration`` in
                                                   ``/ardemo/episode`` maps it to ``base_link``
=====================  ==========================  ===============================================

Quaternions are w, x, y, z inside ardemo and x, y, z, w in ROS messages: converted here, at the
boundary, with :func:`ardemo.transforms.quat_to_xyzw`.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from functools import cache
from typing import Any

import numpy as np

from ..dataset import Episode
from ..transforms import quat_to_xyzw
from .common import episode_start_ns

BASE_FRAME = "base_link"
HEADSET_FRAME = "headset"

TOPIC_EPISODE = "/ardemo/episode"
TOPIC_JOINT_STATES = "/joint_states"
TOPIC_EE_POSE = "/ardemo/ee_pose"
TOPIC_GRIPPER = "/ardemo/gripper"
TOPIC_PINCH = "/ardemo/pinch"
TOPIC_KEY = "/ardemo/key"
TOPIC_HAND = "/ardemo/hand"

TOPIC_TYPES: dict[str, str] = {
    TOPIC_EPISODE: "std_msgs/String",
    TOPIC_JOINT_STATES: "sensor_msgs/JointState",
    TOPIC_EE_POSE: "geometry_msgs/PoseStamped",
    TOPIC_GRIPPER: "std_msgs/Bool",
    TOPIC_PINCH: "std_msgs/Float32",
    TOPIC_KEY: "std_msgs/UInt8",
    TOPIC_HAND: "geometry_msgs/PoseArray",
}
"""Every topic an exported bag can hold, with its ROS1 type."""

LATCHED = frozenset({TOPIC_EPISODE})


@dataclass(frozen=True)
class RosMessage:
    """One serialized ROS1 message: topic, ROS1 type (``pkg/Type``), log time (ns), bytes."""

    topic: str
    msgtype: str
    time_ns: int
    data: bytes


@cache
def typestore() -> Any:
    """rosbags' ROS1 Noetic type store (message classes, serializer, definitions with MD5 sums)."""
    from rosbags.typesys import Stores, get_typestore

    return get_typestore(Stores.ROS1_NOETIC)


def rosbags_type(msgtype: str) -> str:
    """``sensor_msgs/JointState`` -> ``sensor_msgs/msg/JointState`` (rosbags' names)."""
    pkg, name = msgtype.split("/")
    return f"{pkg}/msg/{name}"


def message_definition(msgtype: str) -> tuple[str, str]:
    """The full ROS1 message definition (dependencies appended, as in a bag) and its MD5 sum."""
    return typestore().generate_msgdef(rosbags_type(msgtype))


def episode_info(ep: Episode) -> dict[str, Any]:
    """The JSON of ``/ardemo/episode``: what a ROS consumer needs to interpret the other topics."""
    m = ep.meta
    return {
        "schema": "ardemo.episode/1",
        "id": m.id, "task": m.task, "robot": m.robot, "source": m.source, "device": m.device,
        "operator": m.operator, "created": m.created, "complete": bool(m.complete),
        "parent": m.parent, "processing": m.processing,
        "verdict": m.verdict, "verdict_reason": m.verdict_reason, "generation": m.generation,
        "joint_names": list(m.joint_names), "fixed_joints": dict(m.fixed_joints),
        "frames": {"poses": BASE_FRAME, "hand": HEADSET_FRAME},
        "quaternion_order_in_this_json": "w,x,y,z",
        "calibration_headset_to_base": np.asarray(m.calibration, dtype=float).tolist(),
        "scene": {k: np.asarray(v, dtype=float).tolist() for k, v in ep.scene.items()},
        "n_samples": len(ep),
        "hand_joints": None if ep.hand is None else int(ep.hand.shape[1]),
    }


def episode_messages(ep: Episode) -> list[RosMessage]:
    """Every message of one episode, serialized to ROS1 bytes, ordered by time (then topic)."""
    ts = typestore()
    T = ts.types
    Header, Time = T["std_msgs/msg/Header"], T["builtin_interfaces/msg/Time"]
    Point, Quaternion, Pose = T["geometry_msgs/msg/Point"], T["geometry_msgs/msg/Quaternion"], T["geometry_msgs/msg/Pose"]
    t0 = episode_start_ns(ep)
    stamps = t0 + np.round(np.asarray(ep.time, dtype=np.float64) * 1e9).astype(np.int64)
    out: list[tuple[int, int, RosMessage]] = []
    order = {topic: k for k, topic in enumerate(TOPIC_TYPES)}

    def emit(topic: str, t_ns: int, msg: Any) -> None:
        msgtype = TOPIC_TYPES[topic]
        data = bytes(ts.serialize_ros1(msg, rosbags_type(msgtype)))
        out.append((t_ns, order[topic], RosMessage(topic, msgtype, int(t_ns), data)))

    def header(i: int, frame: str) -> Any:
        t = int(stamps[i])
        return Header(seq=i, stamp=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000), frame_id=frame)

    def pose(p: np.ndarray, q_wxyz: np.ndarray) -> Any:
        x, y, z, w = (float(v) for v in quat_to_xyzw(q_wxyz))  # ardemo w,x,y,z -> ROS x,y,z,w
        return Pose(position=Point(x=float(p[0]), y=float(p[1]), z=float(p[2])), orientation=Quaternion(x=x, y=y, z=z, w=w))

    emit(TOPIC_EPISODE, int(stamps[0]), T["std_msgs/msg/String"](data=json.dumps(episode_info(ep))))

    names = list(ep.meta.joint_names) + list(ep.meta.fixed_joints)
    fixed = np.array([float(v) for v in ep.meta.fixed_joints.values()], dtype=np.float64)
    empty = np.zeros(0, dtype=np.float64)
    JointState, PoseStamped = T["sensor_msgs/msg/JointState"], T["geometry_msgs/msg/PoseStamped"]
    Bool, Float32, PoseArray = T["std_msgs/msg/Bool"], T["std_msgs/msg/Float32"], T["geometry_msgs/msg/PoseArray"]
    for i in range(len(ep)):
        t = int(stamps[i])
        emit(TOPIC_JOINT_STATES, t, JointState(
            header=header(i, ""), name=names, position=np.concatenate([ep.joints[i], fixed]), velocity=empty, effort=empty))
        emit(TOPIC_EE_POSE, t, PoseStamped(header=header(i, BASE_FRAME), pose=pose(ep.ee_pos[i], ep.ee_quat[i])))
        emit(TOPIC_GRIPPER, t, Bool(data=bool(ep.gripper[i])))
        if np.isfinite(ep.pinch[i]):
            emit(TOPIC_PINCH, t, Float32(data=float(ep.pinch[i])))
        if ep.hand is not None and bool(ep.tracked[i]) and np.all(np.isfinite(ep.hand[i])):
            joints = ep.hand[i].astype(np.float64)
            emit(TOPIC_HAND, t, PoseArray(header=header(i, HEADSET_FRAME), poses=[pose(j[:3], j[3:7]) for j in joints]))
    if ep.keys is not None and ep.key_kind is not None:
        for k, kind in zip(ep.keys, ep.key_kind):
            emit(TOPIC_KEY, int(stamps[int(k)]), T["std_msgs/msg/UInt8"](data=int(kind)))
    out.sort(key=lambda e: (e[0], e[1]))
    return [m for _, _, m in out]
