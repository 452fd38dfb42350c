"""The three tasks of the paper (Yang et al., VAM-HRI 2024) on the stock Fetch table.

* ``reach3``: visit three waypoints in order (success: the grip point comes within 2 cm of each,
  in order).
* ``push``: push the block on the table from its start to a goal (success: the block's centre
  ends within 5 cm of the goal, the stock threshold). The gripper is closed throughout, as in the
  stock FetchPush (its fingers are blocked shut): the closed fingers form a paddle.
* ``pick_place``: grasp the block, carry it and release it at a goal on or above the table
  (success: within 5 cm).

Scenes are drawn like the stock envs' ``_reset_sim`` / ``_sample_goal`` (see :mod:`.table`),
expressed in the robot base frame, then redrawn until every plan target converges in IK with
the top-down grasp and the torso at :data:`~ardemo.robot.fetch.TORSO_LIFT`.
"""

from __future__ import annotations

from dataclasses import dataclass, replace
from typing import ClassVar

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import TaskError
from ..robot.fetch import TOP_DOWN_QUAT
from .base import MAX_SAMPLE_TRIES, KIND_ARRIVAL, KIND_GRASP, KIND_RELEASE, Keyframe, Task, WaypointDetail, as_point, as_points
from .table import (
    BLOCK_HALF,
    BLOCK_QUAT,
    BLOCK_Z,
    DISTANCE_THRESHOLD,
    INITIAL_GRIP_BASE,
    INITIAL_GRIP_PUSH_BASE,
    MIN_BLOCK_FROM_GRIP,
    OBJ_RANGE,
    PADDLE_HALF_X,
    PADDLE_HALF_Y,
    START_GRIP_POS,
    TABLE_TOP_Z,
    TARGET_OFFSET,
    TARGET_RANGE,
    on_table,
    paddle_half_extent,
)

REACH_RADIUS = 0.02
"""m: reach3 counts a waypoint reached when the grip point comes this close."""
REACH_MIN_CLEARANCE = 0.05
"""m: reach3 waypoints lie at least this far above the table top (the stock FetchReach draws goals
down to 1.5 cm below it, where the fingers would hit the table)."""
MIN_WAYPOINT_SPACING = 0.08
"""m: consecutive reach3 waypoints (and the first from the start pose) are at least this far apart."""
MIN_GOAL_DISTANCE = 0.08
"""m: push goals at least this far (xy) from the block's start, pick_place goals this far (3-D)."""
MIN_PUSH_LEG = 0.02
"""m: a push leg shorter than this is left out (the block ends within the 5 cm criterion anyway)."""
APPROACH_HEIGHT = 0.08
"""m: above-block / lift / above-goal poses are this far above the grasp (grip-point) height; the
finger tips then clear the block's top by 3.7 cm."""
PUSH_APPROACH_GAP = 0.05
"""m: the pusher lowers this far behind the block's face before pushing."""
AIR_GOAL_MAX_HEIGHT = 0.30
"""m: pick_place air goals are drawn up to this far above the block's resting height (the stock
env goes to 0.45 m, but with the torso held at 0.0 the top-down grip reaches only about
z = 0.85 m at x = 0.65 m and z = 0.70 m at x = 0.75 m, and the plan needs 8 cm above the goal;
draws that are still out of reach are redrawn)."""
TABLE_MARGIN = 0.03
"""m: block, goal and pusher poses stay this far inside the table's edges."""
PUSH_STYLES: tuple[str, ...] = ("faces", "line")
"""How the push plan moves the block: ``faces`` (the default) one or two face-on legs along x/y,
``line`` one leg along the block->goal line from behind (see :class:`PushTask`)."""
LINE_OVERSHOOT = 0.0
"""m: the line push's grip point stops this far past the pose that puts the block's centre on the
goal (0: exactly there)."""


def _block_xy(rng: np.random.Generator, grip: NDArray[np.float64]) -> NDArray[np.float64]:
    """Stock ``_reset_sim``: redraw until at least MIN_BLOCK_FROM_GRIP from the initial grip."""
    xy = grip[:2].copy()
    while np.linalg.norm(xy - grip[:2]) < MIN_BLOCK_FROM_GRIP:
        xy = grip[:2] + rng.uniform(-OBJ_RANGE, OBJ_RANGE, size=2)
    return xy


@dataclass
class Reach3Task(Task):
    """Visit three waypoints in order with the grip point.

    Waypoints are drawn like the stock FetchReach goal (initial grip + U(-0.15, 0.15) m per axis,
    around (0.650, 0.005, 0.535) in the base frame), at least :data:`REACH_MIN_CLEARANCE` above
    the table and :data:`MIN_WAYPOINT_SPACING` apart.
    """

    name: ClassVar[str] = "reach3"
    description: ClassVar[str] = "visit three waypoints in order"
    scene_keys: ClassVar[tuple[str, ...]] = ("waypoints",)
    radius: float = REACH_RADIUS

    def _draw(self, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
        wps = INITIAL_GRIP_BASE + rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=(3, 3))
        return {"waypoints": wps}

    def _plausible(self, scene: dict[str, NDArray[np.float64]]) -> bool:
        w = scene["waypoints"]
        if np.any(w[:, 2] < TABLE_TOP_Z + REACH_MIN_CLEARANCE):
            return False
        pts = np.vstack([START_GRIP_POS, w])
        return bool(np.all(np.linalg.norm(np.diff(pts, axis=0), axis=1) >= MIN_WAYPOINT_SPACING))

    def plan(self, scene: dict) -> list[Keyframe]:
        """start -> waypoint_1 -> waypoint_2 -> waypoint_3 (arrival + dwell at each), gripper open."""
        w = self.validate_scene(scene)["waypoints"]
        return [self._start()] + [Keyframe(p, TOP_DOWN_QUAT, 0, KIND_ARRIVAL, f"waypoint_{i + 1}") for i, p in enumerate(w)]

    def waypoint_detail(self, ee_pos: ArrayLike, scene: dict) -> WaypointDetail:
        p = as_points(ee_pos)
        w = self.validate_scene(scene)["waypoints"]
        start = 0
        reached, index, dmin = [], [], []
        eligible = True
        for wp in w:
            if not eligible or start >= len(p):
                reached.append(False)
                index.append(-1)
                dmin.append(float("inf"))
                eligible = False
                continue
            d = np.linalg.norm(p[start:] - wp, axis=1)
            finite = np.isfinite(d)
            dmin.append(float(d[finite].min()) if finite.any() else float("inf"))
            hits = np.flatnonzero(finite & (d <= self.radius))
            if hits.size:
                start = start + int(hits[0])
                reached.append(True)
                index.append(start)
            else:
                reached.append(False)
                index.append(-1)
                eligible = False
        return WaypointDetail(tuple(reached), tuple(index), tuple(dmin), float(self.radius))

    def success_from_ee_path(self, ee_pos: ArrayLike, scene: dict) -> bool:
        """Whether the grip point (N, 3), base frame, comes within :attr:`radius` of each
        waypoint, in order."""
        return self.waypoint_detail(ee_pos, scene).success


@dataclass
class _BlockTask(Task):
    """Shared by push and pick_place: a 5 cm block and a goal for its centre."""

    scene_keys: ClassVar[tuple[str, ...]] = ("block_pos", "block_quat", "goal_pos")
    threshold: float = DISTANCE_THRESHOLD

    def final_distance(self, block_final_pos: ArrayLike, scene: dict) -> float:
        """Distance (m) from the block's final centre (base frame) to the goal."""
        b = as_point(block_final_pos, "final block position")
        return float(np.linalg.norm(b - self.validate_scene(scene)["goal_pos"]))

    def success_from_block(self, block_final_pos: ArrayLike, scene: dict) -> bool:
        """Whether the block's final centre is within :attr:`threshold` (5 cm) of the goal (the
        stock ``_is_success``: ``d < distance_threshold``)."""
        return self.final_distance(block_final_pos, scene) < self.threshold


@dataclass
class PushTask(_BlockTask):
    """Push the block along the table to the goal with the closed fingers.

    Scene: block xy = stock FetchPush initial grip xy (0.671, 0.005) + U(-0.15, 0.15) m, at least
    0.1 m from it; goal xy likewise (``target_range`` 0.15), at least :data:`MIN_GOAL_DISTANCE`
    from the block; both at the block's resting height :data:`~.table.BLOCK_Z`.

    Plan: start -> pinch at the start (grasp: the gripper closes and stays closed) -> one or two
    straight pushes along the block's faces (the block is axis-aligned): for each leg, above the
    pre-push pose -> down to block height behind the block -> push until the block's centre is at
    the leg's target (the grip point stops at ``target - (block half + paddle half) * direction``)
    -> lift; the last lift releases.

    Why legs along the faces: a flat pusher that meets a square block diagonally touches it near a
    corner, turns it and lets it slide off sideways (replays ended 5-6.5 cm from the goal in about
    one push in ten); pushing face-on keeps the contact a line and the block straight. The longer
    leg goes first; a leg shorter than :data:`MIN_PUSH_LEG` is skipped (the 5 cm criterion absorbs
    it).

    ``push_style="line"`` (opt-in): ONE leg along the block->goal line, as a person and the classic
    scripted FetchPush expert push: above the pre-push pose -> down behind the block on the line
    through its centre -> push until the block's centre is on the goal (plus
    :attr:`line_overshoot`) -> lift, release. The plan has the same keyframe names and kinds as
    a one-leg ``faces`` plan; the gripper's yaw stays the stock top-down one (the closed fingers
    are a near-square 2.7 x 2.9 cm paddle, so the contact is close to a point on the centre
    line). Scenes are the ``faces`` scenes (the same draws from the same generator), redrawn
    only where the line plan itself leaves the table or is out of reach: evaluation scenes and
    training scenes do not depend on the style. Line demonstrations replay less reliably (22 of
    25 paper-processed ones succeed, 25 of 25 with ``faces``: the diagonal contact turns the
    block) and teach no better policy (bc-gmm 51 % vs 56 % with 25 demonstrations; docs/learning.md,
    "Line pushes").

    The plan is open-loop (every leg from the initial scene). The synthetic demonstrator's opt-in
    closed loop (:mod:`ardemo.demonstrator.reaim`) keeps the first leg of :meth:`push_legs` and
    plans the later ones from the block it sees in a replay, along the block's own faces.
    """

    name: ClassVar[str] = "push"
    description: ClassVar[str] = "push the block on the table to the goal"
    push_style: str = "faces"
    """``faces`` (default) or ``line``; see the class docstring."""
    line_overshoot: float = LINE_OVERSHOOT
    """m: ``line`` only: how far past the goal pose the grip point pushes."""

    def __post_init__(self) -> None:
        if self.push_style not in PUSH_STYLES:
            raise TaskError(f"Unknown push style {self.push_style!r}; valid styles are {', '.join(PUSH_STYLES)}.")

    def sample_scene(self, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
        """A scene drawn by the ``faces`` sampler (see the class docstring); for ``line``, faces
        scenes are drawn from the same ``rng`` until the line plan is on the table and reachable
        too (nearly always the first)."""
        if self.push_style == "faces":
            return super().sample_scene(rng)
        faces = replace(self, push_style="faces")
        for _ in range(MAX_SAMPLE_TRIES):
            scene = faces.sample_scene(rng)
            if self._plausible(scene) and self.is_reachable(scene):
                return scene
        raise TaskError(f"Could not sample a reachable push scene for the line plan in {MAX_SAMPLE_TRIES} draws.")

    def _draw(self, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
        grip = INITIAL_GRIP_PUSH_BASE
        bxy = _block_xy(rng, grip)
        goal = grip + rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=3) + TARGET_OFFSET
        goal[2] = BLOCK_Z
        return {"block_pos": np.array([bxy[0], bxy[1], BLOCK_Z]), "block_quat": BLOCK_QUAT.copy(), "goal_pos": goal}

    def _plausible(self, scene: dict[str, NDArray[np.float64]]) -> bool:
        b, g = scene["block_pos"], scene["goal_pos"]
        if np.linalg.norm(g[:2] - b[:2]) < MIN_GOAL_DISTANCE:
            return False
        pts = np.array([kf.pos for kf in self.plan(scene)])
        return on_table(pts, TABLE_MARGIN) and on_table(np.array([b, g]), TABLE_MARGIN)

    def push_legs(self, scene: dict) -> list[tuple[NDArray[np.float64], NDArray[np.float64], float]]:
        """The straight pushes: (block centre at the start of the leg, unit direction (3,), contact
        offset m). ``faces``: directions along x or y, offset = block half + paddle half along
        it, longer leg first. ``line``: the one leg of :meth:`push_geometry`."""
        sc = self.validate_scene(scene)
        b, g = sc["block_pos"].copy(), sc["goal_pos"]
        d = g[:2] - b[:2]
        if float(np.linalg.norm(d)) < 1e-6:
            raise TaskError("The push goal coincides with the block's start; there is no push direction.")
        if self.push_style == "line":
            u, contact = self.push_geometry(sc)
            return [(b, u, contact)]
        legs = []
        for axis in sorted((0, 1), key=lambda a: -abs(d[a])):
            if abs(d[axis]) < MIN_PUSH_LEG and legs:
                continue
            u = np.zeros(3)
            u[axis] = np.sign(d[axis]) if d[axis] != 0 else 1.0
            legs.append((b.copy(), u, BLOCK_HALF + paddle_half_extent(u)))
            b[axis] = g[axis]
        return legs

    def push_geometry(self, scene: dict) -> tuple[NDArray[np.float64], float]:
        """The straight block->goal push: (unit direction in xy as (3,) with z = 0, contact offset
        m). The offset is how far behind the block's centre, along the line through it, the grip
        point is when the paddle first touches the block: both are axis-aligned boxes (the block
        at rest, the top-down fingers), so they touch at ``min_i (block half + paddle half_i) /
        |u_i|`` (block half + paddle half for a push along an axis)."""
        sc = self.validate_scene(scene)
        d = sc["goal_pos"][:2] - sc["block_pos"][:2]
        n = float(np.linalg.norm(d))
        if n < 1e-6:
            raise TaskError("The push goal coincides with the block's start; there is no push direction.")
        u = np.array([d[0] / n, d[1] / n, 0.0])
        reach = [(BLOCK_HALF + h) / abs(c) for h, c in ((PADDLE_HALF_X, u[0]), (PADDLE_HALF_Y, u[1])) if abs(c) > 1e-12]
        return u, float(min(reach))

    def plan(self, scene: dict) -> list[Keyframe]:
        sc = self.validate_scene(scene)
        g = sc["goal_pos"]
        up = np.array([0.0, 0.0, APPROACH_HEIGHT])
        start = self._start()
        plan = [start, Keyframe(start.pos, TOP_DOWN_QUAT, 1, KIND_GRASP, "pinch")]
        legs = self.push_legs(sc)
        for i, (b, u, contact) in enumerate(legs):
            if self.push_style == "line":
                target = g + self.line_overshoot * u
            else:
                target = b.copy()
                axis = int(np.argmax(np.abs(u)))
                target[axis] = g[axis]
            pre = b - (contact + PUSH_APPROACH_GAP) * u
            end = target - contact * u
            pre[2] = end[2] = b[2]
            tag = "" if len(legs) == 1 else f"_{i + 1}"
            plan += [
                Keyframe(pre + up, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"above_pre_push{tag}"),
                Keyframe(pre, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"pre_push{tag}"),
                Keyframe(end, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, f"push_end{tag}", straight=True),
            ]
            last = i == len(legs) - 1
            plan.append(Keyframe(end + up, TOP_DOWN_QUAT, 0 if last else 1, KIND_RELEASE if last else KIND_ARRIVAL, "lift_release" if last else f"lift{tag}"))
        return plan


@dataclass
class PickPlaceTask(_BlockTask):
    """Grasp the block at its centre, carry it and release it at the goal.

    Scene: block as in the stock FetchPickAndPlace (initial grip xy (0.650, 0.005) + U(-0.15,
    0.15), at least 0.1 m away); goal xy = initial grip xy + U(-0.15, 0.15), at the block's
    resting height (on the table: the paper's task); at least :data:`MIN_GOAL_DISTANCE` from
    the block. Air goals are an option: with ``air_goal_probability`` > 0 (the stock env uses
    :data:`~.table.AIR_GOAL_PROBABILITY` = 0.5) a goal is raised by U(0,
    :data:`AIR_GOAL_MAX_HEIGHT`) with that probability.

    Plan: start -> above block -> down to the block's centre, grasp -> lift -> above goal ->
    goal, release -> up.
    """

    name: ClassVar[str] = "pick_place"
    description: ClassVar[str] = "grasp the block, carry it and release it at the goal"
    air_goal_max_height: float = AIR_GOAL_MAX_HEIGHT
    air_goal_probability: float = 0.0
    """Probability of a goal in the air (0: always on the table, the paper's task)."""

    def _draw(self, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
        grip = INITIAL_GRIP_BASE
        bxy = _block_xy(rng, grip)
        goal = grip + rng.uniform(-TARGET_RANGE, TARGET_RANGE, size=3) + TARGET_OFFSET
        goal[2] = BLOCK_Z
        if rng.uniform() < self.air_goal_probability:
            goal[2] += rng.uniform(0.0, self.air_goal_max_height)
        return {"block_pos": np.array([bxy[0], bxy[1], BLOCK_Z]), "block_quat": BLOCK_QUAT.copy(), "goal_pos": goal}

    def _plausible(self, scene: dict[str, NDArray[np.float64]]) -> bool:
        b, g = scene["block_pos"], scene["goal_pos"]
        if np.linalg.norm(g - b) < MIN_GOAL_DISTANCE:
            return False
        return on_table(np.array([b, g]), TABLE_MARGIN)

    def plan(self, scene: dict) -> list[Keyframe]:
        sc = self.validate_scene(scene)
        b, g = sc["block_pos"], sc["goal_pos"]
        up = np.array([0.0, 0.0, APPROACH_HEIGHT])
        return [
            self._start(),
            Keyframe(b + up, TOP_DOWN_QUAT, 0, KIND_ARRIVAL, "above_block"),
            Keyframe(b, TOP_DOWN_QUAT, 1, KIND_GRASP, "grasp"),
            Keyframe(b + up, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, "lift"),
            Keyframe(g + up, TOP_DOWN_QUAT, 1, KIND_ARRIVAL, "above_goal"),
            Keyframe(g, TOP_DOWN_QUAT, 0, KIND_RELEASE, "release"),
            Keyframe(g + up, TOP_DOWN_QUAT, 0, KIND_ARRIVAL, "retreat"),
        ]
