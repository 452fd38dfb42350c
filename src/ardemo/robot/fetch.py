"""The Fetch 7-DoF arm: joint names, limits, the fixed torso height and an MJCF builder.

The model is gymnasium-robotics' Fetch MJCF (``fetch/robot.xml``), rebuilt so that the mobile base
is fixed (no slide joints, no mocap weld), the torso lift and head are held still, and only the
seven arm joints (and optionally the two finger joints) move.

Frames:
    * robot base frame = ``base_link`` (x forward, y left, z up, origin on the floor). Every pose
      ardemo exchanges is expressed in it.
    * end effector = the MJCF site ``robot0:grip``, 2 cm ahead of ``gripper_link`` between the
      fingers (the grip point). Its orientation is ``gripper_link``'s: x along the fingers,
      y across the fingers.
"""

from __future__ import annotations

import copy
import xml.etree.ElementTree as ET
from dataclasses import dataclass

import numpy as np

from .assets import fetch_mesh_dir, fetch_texture_dir, fetch_xml_dir

ARM_JOINTS: tuple[str, ...] = (
    "shoulder_pan_joint",
    "shoulder_lift_joint",
    "upperarm_roll_joint",
    "elbow_flex_joint",
    "forearm_roll_joint",
    "wrist_flex_joint",
    "wrist_roll_joint",
)
"""The seven arm joints in the real Fetch order (the order of ``/joints``)."""

MJCF_PREFIX = "robot0:"

# Position limits (rad) and velocity limits (rad/s) from the real Fetch URDF (fetch_description).
# upperarm_roll, forearm_roll and wrist_roll are continuous joints on the real robot.
POSITION_LIMITS: dict[str, tuple[float, float]] = {
    "shoulder_pan_joint": (-1.6056, 1.6056),
    "shoulder_lift_joint": (-1.221, 1.518),
    "upperarm_roll_joint": (-np.inf, np.inf),
    "elbow_flex_joint": (-2.251, 2.251),
    "forearm_roll_joint": (-np.inf, np.inf),
    "wrist_flex_joint": (-2.16, 2.16),
    "wrist_roll_joint": (-np.inf, np.inf),
}
VELOCITY_LIMITS: dict[str, float] = {
    "shoulder_pan_joint": 1.256,
    "shoulder_lift_joint": 1.454,
    "upperarm_roll_joint": 1.571,
    "elbow_flex_joint": 1.521,
    "forearm_roll_joint": 1.571,
    "wrist_flex_joint": 2.268,
    "wrist_roll_joint": 2.268,
}

LIMIT_MARGIN = 0.02
"""rad the IK keeps every revolute joint inside its URDF position limits. ``ardemo robot check``
refuses a trajectory that comes within 0.01 rad of a limit (a real arm's controllers and safety
stops sit there), so anything the capture records must stay farther inside."""

TORSO_LIFT = 0.0
"""Torso lift (m) held during every episode: the height the stock gymnasium-robotics Fetch envs
settle at (their reset leaves ``torso_lift_joint`` at about 0.001 m), so that the stock envs can
reproduce every scene."""

FIXED_JOINTS: dict[str, float] = {"torso_lift_joint": TORSO_LIFT, "head_pan_joint": 0.0, "head_tilt_joint": 0.0}
"""Joints held still, as recorded in the episode attribute ``fixed_joints``."""

HOME_JOINTS = np.array([0.0097, -0.8256, -0.0031, 1.4438, 0.0026, 0.9533, 0.0059])
"""The arm configuration of the stock Fetch envs after reset: grip point at about
(0.650, 0.005, 0.535) m in the base frame, fingers pointing down."""

TOP_DOWN_QUAT = np.array([np.sqrt(0.5), 0.0, np.sqrt(0.5), 0.0])
"""Gripper pointing straight down (gripper x axis = base -z), w-first: the stock envs' grip."""

GRIP_SITE = MJCF_PREFIX + "grip"
GRIPPER_LINK = MJCF_PREFIX + "gripper_link"
TORSO_LIFT_LINK = MJCF_PREFIX + "torso_lift_link"
BASE_LINK = MJCF_PREFIX + "base_link"
FINGER_JOINTS = (MJCF_PREFIX + "r_gripper_finger_joint", MJCF_PREFIX + "l_gripper_finger_joint")

BASE_POS_IN_STOCK_WORLD = np.array([0.6919, 0.7441, 0.0])
"""Where ``base_link`` stands in the world of the stock Fetch scenes after reset (the base's
origin 0.2869, 0.2641 plus the reset slide offsets 0.405, 0.48). The base is not rotated, so the
robot base frame is this translation of the stock world frame."""


@dataclass(frozen=True)
class FetchModelOptions:
    """What the rebuilt MJCF keeps.

    Attributes:
        torso_lift: fixed torso height in metres.
        fingers: keep the two finger slide joints (simulation) or drop them (kinematics).
        base_pos: where ``base_link`` is placed in the MJCF world (m). (0, 0, 0) makes the world the
            robot base frame.
    """

    torso_lift: float = TORSO_LIFT
    fingers: bool = False
    base_pos: tuple[float, float, float] = (0.0, 0.0, 0.0)


def _strip_prefix(name: str) -> str:
    return name[len(MJCF_PREFIX):] if name.startswith(MJCF_PREFIX) else name


def mjcf_joint(name: str) -> str:
    """``shoulder_pan_joint`` -> ``robot0:shoulder_pan_joint`` (the MJCF name)."""
    return name if name.startswith(MJCF_PREFIX) else MJCF_PREFIX + name


def fetch_robot_elements(options: FetchModelOptions = FetchModelOptions()) -> dict[str, list[ET.Element]]:
    """The pieces of an MJCF document for the fixed-base Fetch, to embed in a scene.

    Returns a dict with lists of elements for the sections ``default``, ``asset``, ``worldbody``,
    ``contact`` (children to append to those sections). Mesh and texture ``file`` attributes are
    absolute paths into the gymnasium-robotics package, so any ``meshdir`` works.
    """
    fetch_dir = fetch_xml_dir()
    shared = ET.parse(fetch_dir / "shared.xml").getroot()
    robot = ET.parse(fetch_dir / "robot.xml").getroot()

    assets: list[ET.Element] = []
    for el in shared.find("asset"):
        el = copy.deepcopy(el)
        if el.tag == "mesh":
            el.set("file", str(fetch_mesh_dir() / el.get("file")))
        elif el.tag == "texture" and el.get("file"):
            el.set("file", str(fetch_texture_dir() / el.get("file")))
        elif el.tag == "texture":
            continue  # the skybox belongs to a scene, not to the robot
        assets.append(el)
    defaults = [copy.deepcopy(el) for el in shared.find("default")]
    contacts = [copy.deepcopy(el) for el in shared.find("contact")]

    base = robot.find("./body[@name='robot0:base_link']")
    base = copy.deepcopy(base)
    base.set("pos", " ".join(f"{v:.6g}" for v in options.base_pos))
    for j in base.findall("joint"):  # the mobile base's slide joints
        base.remove(j)
    for parent in base.iter("body"):
        for j in list(parent.findall("joint")):
            jname = _strip_prefix(j.get("name", ""))
            if jname == "torso_lift_joint":
                x, y, z = (float(v) for v in parent.get("pos").split())
                parent.set("pos", f"{x:.6g} {y:.6g} {z + options.torso_lift:.6g}")
                parent.remove(j)
            elif jname in ("head_pan_joint", "head_tilt_joint"):
                parent.remove(j)
            elif not options.fingers and jname in ("r_gripper_finger_joint", "l_gripper_finger_joint"):
                parent.remove(j)
    # The stock camera body at the base origin is of no use here.
    for cam in list(base.findall("./body[@name='robot0:external_camera_body_0']")):
        base.remove(cam)
    return {"default": defaults, "asset": assets, "worldbody": [base], "contact": contacts}


def fetch_arm_xml(options: FetchModelOptions = FetchModelOptions()) -> str:
    """A standalone MJCF document of the fixed-base Fetch (for kinematics and IK)."""
    parts = fetch_robot_elements(options)
    root = ET.Element("mujoco", model="ardemo_fetch_arm")
    ET.SubElement(root, "compiler", angle="radian", coordinate="local")
    ET.SubElement(root, "option", timestep="0.002")
    for section in ("default", "asset", "worldbody", "contact"):
        el = ET.SubElement(root, section)
        el.extend(parts[section])
    return ET.tostring(root, encoding="unicode")


def joint_limits_array() -> tuple[np.ndarray, np.ndarray]:
    """(lower, upper) position limits of the arm joints in ``ARM_JOINTS`` order (rad; ±inf = continuous)."""
    lo = np.array([POSITION_LIMITS[n][0] for n in ARM_JOINTS])
    hi = np.array([POSITION_LIMITS[n][1] for n in ARM_JOINTS])
    return lo, hi


def velocity_limits_array() -> np.ndarray:
    """Velocity limits of the arm joints in ``ARM_JOINTS`` order (rad/s)."""
    return np.array([VELOCITY_LIMITS[n] for n in ARM_JOINTS])
