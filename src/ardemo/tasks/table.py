"""The table-top workspace of the stock gymnasium-robotics Fetch scenes, in both frames.

Every constant here is read off gymnasium-robotics 1.4.2 (``envs/assets/fetch/pick_and_place.xml``
and ``envs/fetch/{fetch_env,push,pick_and_place,reach}.py``) or measured in the stock
``Fetch*-v4`` envs after ``reset``, so that the stock envs can reproduce every ardemo scene.

Frames:
    * stock world frame: the MJCF world of the stock scenes (``*_WORLD`` constants).
    * robot base frame: Fetch ``base_link`` (x forward, y left, z up, origin on the floor). After
      the stock reset the base stands at :data:`~ardemo.robot.fetch.BASE_POS_IN_STOCK_WORLD`
      = (0.6919, 0.7441, 0) and is not rotated, so ``p_base = p_world - BASE_POS_IN_STOCK_WORLD``
      (``*_BASE`` constants and everything the tasks exchange). Heights are the same in both.

The torso lift is held at :data:`~ardemo.robot.fetch.TORSO_LIFT` (0.0 m) in every task: the stock
envs settle at 0.0013 m, so the arm's reachable region is theirs. All lengths in metres.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..robot.fetch import BASE_POS_IN_STOCK_WORLD

# --- the table (pick_and_place.xml: body table0 pos="1.3 0.75 0.2", box size="0.25 0.35 0.2") ---
TABLE_POS_WORLD = np.array([1.3, 0.75, 0.2])
"""Centre of the table box, stock world frame."""
TABLE_HALF_SIZE = np.array([0.25, 0.35, 0.2])
"""Half-extents of the table box (x, y, z); the same in both frames (no rotation)."""
TABLE_TOP_Z = float(TABLE_POS_WORLD[2] + TABLE_HALF_SIZE[2])
"""Height of the table top, 0.4 m, in both frames."""
TABLE_POS_BASE = TABLE_POS_WORLD - BASE_POS_IN_STOCK_WORLD
"""Centre of the table box in the robot base frame: (0.6081, 0.0059, 0.2)."""
TABLE_X_RANGE_BASE = (float(TABLE_POS_BASE[0] - TABLE_HALF_SIZE[0]), float(TABLE_POS_BASE[0] + TABLE_HALF_SIZE[0]))
"""Table top x extent in the base frame: (0.3581, 0.8581)."""
TABLE_Y_RANGE_BASE = (float(TABLE_POS_BASE[1] - TABLE_HALF_SIZE[1]), float(TABLE_POS_BASE[1] + TABLE_HALF_SIZE[1]))
"""Table top y extent in the base frame: (-0.3441, 0.3559)."""

# --- the block (body object0: free joint, box half-size 0.025, mass 2 kg) ---
BLOCK_HALF = 0.025
"""Half the block's edge: a 5 cm cube."""
BLOCK_MASS = 2.0
"""kg."""
BLOCK_Z = 0.4248922
"""Height of the block's centre resting on the table (the stock envs' ``height_offset``, measured
after reset: 0.4 + 0.025 less 0.1 mm of contact penetration). Same in both frames."""
BLOCK_QUAT = np.array([1.0, 0.0, 0.0, 0.0])
"""The block's start orientation (w, x, y, z): the stock envs never rotate it."""

# --- the stock envs' initial grip point and sampling ranges (fetch_env.py) ---
INITIAL_GRIP_WORLD = np.array([1.34183, 0.74910, 0.53473])
"""Stock ``initial_gripper_xpos`` of FetchReach and FetchPickAndPlace (gripper_extra_height 0.2),
world frame; the centre of their goal and block sampling."""
INITIAL_GRIP_PUSH_WORLD = np.array([1.36313, 0.74910, 0.41601])
"""Stock ``initial_gripper_xpos`` of FetchPush (gripper_extra_height 0), world frame."""
INITIAL_GRIP_BASE = INITIAL_GRIP_WORLD - BASE_POS_IN_STOCK_WORLD
"""(0.6499, 0.0050, 0.5347) in the base frame."""
INITIAL_GRIP_PUSH_BASE = INITIAL_GRIP_PUSH_WORLD - BASE_POS_IN_STOCK_WORLD
"""(0.6712, 0.0050, 0.4160) in the base frame."""
OBJ_RANGE = 0.15
"""Stock ``obj_range``: block xy ~ initial grip xy + U(-0.15, 0.15)."""
TARGET_RANGE = 0.15
"""Stock ``target_range``: goal ~ initial grip + U(-0.15, 0.15) (x, y; and z for FetchReach)."""
TARGET_OFFSET = 0.0
"""Stock ``target_offset`` (0 for Push and PickAndPlace)."""
MIN_BLOCK_FROM_GRIP = 0.1
"""Stock reset: the block starts at least 0.1 m (xy) from the initial grip."""
AIR_GOAL_PROBABILITY = 0.5
"""FetchPickAndPlace puts the goal in the air half of the time (ardemo's pick_place keeps its
goals on the table unless asked: ``PickPlaceTask(air_goal_probability=...)``) ..."""
STOCK_AIR_GOAL_MAX_HEIGHT = 0.45
"""... up to 0.45 m above the block's resting height."""
DISTANCE_THRESHOLD = 0.05
"""Stock success threshold: block centre (or grip) within 5 cm of the goal."""

START_GRIP_POS = np.array([0.65005, 0.00501, 0.53347])
"""Grip point at :data:`~ardemo.robot.fetch.HOME_JOINTS` with the torso at 0.0 (FK of the model),
base frame: where every ardemo plan starts (the stock reset pose, 1.3 mm lower than the stock
envs' because their torso settles at 0.0013 m)."""

# --- the closed Fetch fingers as a paddle (robot.xml: finger boxes size 0.0385 0.007 0.0135 at
# y = +-(0.0159 - 0.008) in gripper_link; with TOP_DOWN_QUAT gripper y = base y, gripper z = base x).
PADDLE_HALF_X = 0.0135
"""Half-extent (base x) of the two closed fingers with the gripper pointing down."""
PADDLE_HALF_Y = 0.0159 - 0.008 + 0.007
"""Half-extent (base y) of the two closed fingers with the gripper pointing down (0.0149)."""
FINGER_TIP_BELOW_GRIP = 0.0385 - 0.02
"""How far the finger tips reach below the grip point when pointing down (0.0185)."""

SHOULDER_XY_BASE = np.array([0.0326, 0.0])
"""xy of the shoulder pan axis in the base frame (torso 0): the centre of the arm's reach."""


def world_to_base(p: ArrayLike) -> NDArray[np.float64]:
    """Stock world frame -> robot base frame (points (..., 3), m): a pure translation."""
    return np.asarray(p, dtype=np.float64) - BASE_POS_IN_STOCK_WORLD


def base_to_world(p: ArrayLike) -> NDArray[np.float64]:
    """Robot base frame -> stock world frame (points (..., 3), m): a pure translation."""
    return np.asarray(p, dtype=np.float64) + BASE_POS_IN_STOCK_WORLD


def on_table(xy: ArrayLike, margin: float = 0.0) -> bool:
    """Whether base-frame point(s) ``xy`` (..., >=2) lie over the table top, ``margin`` m inside its edges."""
    p = np.asarray(xy, dtype=np.float64)
    x, y = p[..., 0], p[..., 1]
    return bool(
        np.all(
            (x >= TABLE_X_RANGE_BASE[0] + margin)
            & (x <= TABLE_X_RANGE_BASE[1] - margin)
            & (y >= TABLE_Y_RANGE_BASE[0] + margin)
            & (y <= TABLE_Y_RANGE_BASE[1] - margin)
        )
    )


def paddle_half_extent(direction_xy: ArrayLike) -> float:
    """Half-width (m) of the closed top-down fingers along a horizontal direction (support function of the box)."""
    d = np.asarray(direction_xy, dtype=np.float64)[:2]
    n = float(np.linalg.norm(d))
    if n == 0.0:
        raise ValueError("direction must be non-zero")
    d = d / n
    return float(abs(d[0]) * PADDLE_HALF_X + abs(d[1]) * PADDLE_HALF_Y)
