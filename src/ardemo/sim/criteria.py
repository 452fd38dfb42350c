"""Task success bookkeeping for a running simulation (the criteria are ``tasks/``'s).

* reach3: the grip point must come within the task's radius (2 cm) of each waypoint in order
  (:meth:`Reach3Task.waypoint_detail` on the simulated grip path, sampled every physics step).
* push: the block's centre within the task's threshold (5 cm) of the goal at the end.
* pick_place: within the threshold at the **last release** (the gripper command going from closed
  to open) and, for a goal resting on the table, also at the end. The task releases the block *at*
  the goal, which may be up to 30 cm in the air, where a released block falls: its final
  position would fail every air goal by construction, so for those the release is what is judged.
  Without a release (block still held) the end is judged, like the stock env.
"""

from __future__ import annotations

from typing import Mapping

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..tasks import get_task
from ..tasks.table import BLOCK_Z
from .scene import FetchSim, check_task

ON_TABLE_TOLERANCE = 0.01
"""m: a goal within this of the block's resting height counts as on the table."""


def sample_scene(task: str, rng: np.random.Generator) -> dict[str, NDArray[np.float64]]:
    """A random reachable scene of ``task`` (base frame), drawn by the task's own sampler."""
    return get_task(check_task(task)).sample_scene(rng)


def goal_on_table(goal: ArrayLike) -> bool:
    """Whether a block goal rests on the table (not in the air)."""
    return bool(abs(float(np.asarray(goal)[2]) - BLOCK_Z) <= ON_TABLE_TOLERANCE)


def waypoint_arrivals(path: ArrayLike, waypoints: ArrayLike) -> tuple[NDArray[np.int64], NDArray[np.float64]]:
    """The ordered closest approaches of a path to waypoints.

    Returns sample indices ``a_0 <= a_1 <= ...`` (one per waypoint) minimising the sum of the
    distances ``|path[a_i] - w_i|`` (dynamic programming), and those distances (m).
    """
    p = np.asarray(path, dtype=np.float64)
    w = np.asarray(waypoints, dtype=np.float64)
    d = np.linalg.norm(p[None, :, :] - w[:, None, :], axis=2)  # (W, N)
    n_w, n = d.shape
    if n == 0:
        raise ValueError("the path is empty")
    cost = d[0].copy()
    back = np.zeros((n_w, n), dtype=np.int64)
    back[0] = np.arange(n)
    for i in range(1, n_w):
        # best previous index <= j: running argmin of cost (ties to the earliest)
        run_min = np.minimum.accumulate(cost)
        is_new = np.concatenate([[True], cost[1:] < run_min[:-1]])
        best_idx = np.maximum.accumulate(np.where(is_new, np.arange(n), 0))
        back[i] = best_idx
        cost = run_min + d[i]
    idx = np.empty(n_w, dtype=np.int64)
    idx[-1] = int(np.argmin(cost))
    for i in range(n_w - 1, 0, -1):
        idx[i - 1] = back[i][idx[i]]
    return idx, d[np.arange(n_w), idx]


class Tracker:
    """Follows one simulated episode and says whether (and how well) the task is done."""

    def __init__(self, task: str) -> None:
        self.task = check_task(task)
        self.definition = get_task(task)
        self.scene: dict[str, NDArray[np.float64]] = {}
        self.reset_state()

    def reset_state(self) -> None:
        self.n_reached = 0
        self._path: list[NDArray[np.float64]] = []
        self._distance = np.inf
        self.release_distance: float | None = None
        self._closed = False

    def reset(self, scene: Mapping[str, ArrayLike]) -> None:
        self.scene = self.definition.validate_scene(dict(scene))
        self.reset_state()

    @property
    def radius(self) -> float:
        """Success distance (m): reach3's waypoint radius, else the block threshold."""
        return float(getattr(self.definition, "radius", getattr(self.definition, "threshold", 0.05)))

    # -- observation ---------------------------------------------------------------------------
    def observe(self, sim: FetchSim) -> None:
        """Called every physics step (reach3 follows the grip path)."""
        if self.task != "reach3":
            return
        grip = sim.grip_pos()
        self._path.append(grip)
        wps = self.scene["waypoints"]
        while self.n_reached < len(wps) and np.linalg.norm(grip - wps[self.n_reached]) <= self.radius:
            self.n_reached += 1

    def gripper_command(self, sim: FetchSim, closed: bool) -> None:
        """Called before a new gripper command takes effect: records releases."""
        if self.task == "pick_place" and self._closed and not closed:
            self.release_distance = float(np.linalg.norm(sim.block_pos() - self.scene["goal_pos"]))
        self._closed = closed

    def update(self, sim: FetchSim) -> None:
        """Called after every env step."""
        if self.task == "reach3":
            if not self._path:
                self.observe(sim)
            i = min(self.n_reached, len(self.scene["waypoints"]) - 1)
            self._distance = float(np.linalg.norm(sim.grip_pos() - self.scene["waypoints"][i]))
        else:
            self._distance = self.definition.final_distance(sim.block_pos(), self.scene)

    # -- verdicts ------------------------------------------------------------------------------
    def success_now(self) -> bool:
        """The task's criterion on the current state (the env's ``info["is_success"]``):
        reach3: all waypoints reached in order so far; push/pick_place: block within the
        threshold now."""
        if self.task == "reach3":
            return self.n_reached >= len(self.scene["waypoints"])
        return self._distance < self.radius

    def distance(self) -> float:
        """Now: block to goal, or grip to the next waypoint (m)."""
        return self._distance

    def episode_success(self) -> bool:
        """The verdict on a finished episode (see the module docstring)."""
        if self.task == "reach3":
            return self.waypoint_detail().success
        if self.task == "push" or self._closed or self.release_distance is None:
            return self.success_now()  # push; or pick_place still held / never released
        ok = self.release_distance < self.radius
        if goal_on_table(self.scene["goal_pos"]):
            ok = ok and self.success_now()
        return ok

    def grip_path(self) -> NDArray[np.float64]:
        """reach3: the simulated grip path so far (M, 3), one point per physics step."""
        return np.array(self._path) if self._path else np.zeros((0, 3))

    def episode_distance(self) -> float:
        """push: final block-goal distance; pick_place: at the last release if judged there (air
        goal), else final; reach3: the largest over the waypoints of the grip's closest approach,
        taken in order (:func:`waypoint_arrivals`; finite even for waypoints
        the task never counted as eligible) (m)."""
        if self.task == "reach3":
            path = self.grip_path()
            if len(path) == 0:
                return float("inf")
            return float(np.max(waypoint_arrivals(path, self.scene["waypoints"])[1]))
        if self.task == "pick_place" and not self._closed and self.release_distance is not None and not goal_on_table(self.scene["goal_pos"]):
            return float(self.release_distance)
        return self._distance

    def waypoint_detail(self):
        """reach3: the task's :class:`~ardemo.tasks.WaypointDetail` of the simulated grip path."""
        path = np.array(self._path) if self._path else np.full((1, 3), np.inf)
        return self.definition.waypoint_detail(path, self.scene)
