"""Phase inputs: what the robot has done so far in an episode, from its own commands and state.

A Markov policy on the spec's observation cannot tell "before the grasp" from "after a failed
grasp", or "first push leg" from "second leg": the instantaneous state is alike. reach3 has its
``progress`` field for that; push and pick_place do not. The ``bc-gmm`` policy can append four
flags (0/1, not normalised) to its input, derived only from what a real Fetch knows:

    ===============  =============================================================================
    ``closed``       the gripper has been commanded closed at some earlier step of this episode
    ``released``     it has been commanded open again after that (pick_place: the place is done)
    ``moved``        the block is, or has been, more than :data:`MOVED_M` from its start position
    ``lifted``       the block is, or has been, more than ``lifted_m`` above its start height
                     (:data:`LIFTED_M` unless the policy says otherwise)
    ===============  =============================================================================

The flags are latched (once set they stay set), so they count phases, not the current state.
Training computes them from each episode's observation sequence and executed gripper commands
(:func:`phase_features`); closed-loop evaluation tracks the same quantities step by step
(:class:`PhaseTracker`), so training and evaluation see the same definition. reach3 gets none
(its ``progress`` field already is one).
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from .spec import Spec

PHASE_NAMES: tuple[str, ...] = ("closed", "released", "moved", "lifted")
MOVED_M = 0.01
"""m: block displacement from its start that counts as "moved" (push: a leg has begun)."""
LIFTED_M = 0.02
"""m: default block height above its start that counts as "lifted" (pick_place); runs store
their own (``PolicyConfig.lift_flag_m``; old runs: this)."""


def phase_dim(spec: Spec) -> int:
    """Number of phase columns for ``spec``'s task (0 for tasks without a block)."""
    return len(PHASE_NAMES) if "block_pos" in spec.obs_slices() else 0


def phase_features(spec: Spec, obs: NDArray[np.float64], gripper_cmd: NDArray[np.float64], lifted_m: float = LIFTED_M) -> NDArray[np.float64]:
    """(T, phase_dim) latched flags for one episode: observations ``obs`` (T, D) and the gripper
    command executed at each step ``gripper_cmd`` (T,; +1 close, -1 open). Step ``k``'s flags use
    the commands of steps ``< k`` and the observations ``<= k``; ``lifted_m``: m, the block
    height above its start that sets ``lifted``."""
    n = len(obs)
    if phase_dim(spec) == 0:
        return np.zeros((n, 0))
    closed_cmd = np.concatenate([[False], np.asarray(gripper_cmd[:-1]) > 0]) if n else np.zeros(0, dtype=bool)
    closed = np.maximum.accumulate(closed_cmd)
    opened_after = closed & ~closed_cmd
    released = np.maximum.accumulate(opened_after)
    block = spec.obs_field(obs, "block_pos")
    start = block[0]
    moved = np.maximum.accumulate(np.linalg.norm(block - start, axis=1) > MOVED_M)
    lifted = np.maximum.accumulate(block[:, 2] - start[2] > lifted_m)
    return np.stack([closed, released, moved, lifted], axis=1).astype(np.float64)


@dataclass
class PhaseTracker:
    """The flags of :func:`phase_features`, kept step by step in closed loop (one episode)."""

    spec: Spec
    lifted_m: float = LIFTED_M
    _start: NDArray[np.float64] | None = None
    _flags: NDArray[np.float64] = field(default_factory=lambda: np.zeros(len(PHASE_NAMES)))
    _last_cmd: float = -1.0

    def reset(self) -> None:
        self._start = None
        self._flags = np.zeros(len(PHASE_NAMES))
        self._last_cmd = -1.0

    def features(self, obs: NDArray[np.float64]) -> NDArray[np.float64]:
        """The flags for this step's observation (call once per step, then :meth:`commanded`)."""
        if phase_dim(self.spec) == 0:
            return np.zeros(0)
        block = self.spec.obs_field(obs, "block_pos")
        if self._start is None:
            self._start = block.copy()
        f = self._flags
        if self._last_cmd > 0:
            f[0] = 1.0
        elif f[0]:
            f[1] = 1.0
        if np.linalg.norm(block - self._start) > MOVED_M:
            f[2] = 1.0
        if block[2] - self._start[2] > self.lifted_m:
            f[3] = 1.0
        return f.copy()

    def commanded(self, gripper_cmd: float) -> None:
        """The gripper command this step executed (+1 close, -1 open)."""
        self._last_cmd = float(gripper_cmd)
