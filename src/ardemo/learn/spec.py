"""The observation/action spec shared by training, evaluation and every export (versioned).

One :class:`Spec` per task. It names what a policy sees and commands, in what units and frames,
and in which columns of the flat vectors, so that a robomimic, LeRobot or ROS consumer and our
own policies read the same thing.

Observation (float64 vector, robot base frame ``base_link``, metres, radians, quaternions
**w, x, y, z** with w >= 0): what a real Fetch would know at that instant.

    ===================  ====  =================================================================
    field                size  meaning
    ===================  ====  =================================================================
    ``joints``           7     arm joint positions (rad, ``ARM_JOINTS`` order): joint encoders
    ``gripper``          1     finger opening: sum of the two finger joints (m; 0 closed, 0.1
                               open): the gripper's encoder
    ``ee_pos``           3     grip point ``robot0:grip`` (m): forward kinematics
    ``ee_quat``          4     gripper orientation (w, x, y, z): forward kinematics
    ``block_pos``        3     push, pick_place: block centre (m): perception (here the
                               simulator's ground truth; a real Fetch's head camera)
    ``block_quat``       4     push, pick_place: block orientation (w, x, y, z): perception
    ``goal``             3     push, pick_place: the block's goal (m); reach3: the **current**
                               waypoint (the next one not yet reached, the last one once all are)
    ``goal_from_ee``     3     ``goal - ee_pos`` (m): derived, so small MLPs need not learn a
                               subtraction
    ``block_from_ee``    3     push, pick_place: ``block_pos - ee_pos`` (m): derived
    ``goal_from_block``  3     push, pick_place: ``goal - block_pos`` (m): derived
    ``progress``         3     reach3: waypoints reached so far, in order (0/1 each)
    ===================  ====  =================================================================

Action (float64 vector, one per control step of ``control_dt`` seconds):

    ===============  ====  =====================================================================
    ``joint_delta``  7     change of the arm joint target over this step (rad): the env's
                           ``a[:7]`` (``q*_{k+1} = q*_k + a``), as in the paper's delta-joint replay
    ``gripper``      1     +1 close (``/gripper`` = 1), -1 open: the env's ``a[7]``
    ===============  ====  =====================================================================

Control rate: policies act every ``control_dt`` = 0.04 s (25 Hz, the gymnasium-robotics Fetch
envs' rate and :data:`ardemo.sim.env.CONTROL_DT`). How recorded episodes, raw (about 60 Hz) or
processed (key-preserving downsampled, irregular), become steps at that rate is
:mod:`ardemo.learn.data`'s business.

Versioning: :data:`SPEC_VERSION` changes whenever a field, its order, unit or meaning changes; a
run directory or an export records the version (and the full :meth:`Spec.to_dict`) and consumers
refuse a mismatch (:meth:`Spec.check_same`).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import mujoco
import numpy as np
from numpy.typing import NDArray

from ..robot.fetch import ARM_JOINTS
from ..sim.env import CONTROL_DT
from ..sim.scene import N_WAYPOINTS, FetchSim, check_task
from .errors import LearnError

SPEC_VERSION = "ardemo.learn.spec/1"
"""Bump on any change of fields, order, units or meaning."""

INTERP_LINEAR = "linear"
INTERP_QUAT = "quat"
INTERP_HOLD = "hold"


@dataclass(frozen=True)
class Field:
    """One named block of columns of an observation or action vector.

    Attributes:
        name: the field's name (``joints``, ``ee_pos``, ...).
        size: number of columns.
        unit: SI unit of the values (``rad``, ``m``, ``1`` for flags and quaternions).
        frame: the frame positions and orientations are expressed in (``base_link``) or ``""``.
        doc: one line on what it is and where a real robot gets it.
        components: the name of each column (``x``, ``shoulder_pan_joint``, ``qw``, ...).
        interp: how to resample it in time: ``linear``, ``quat`` (linear then renormalised) or
            ``hold`` (the previous value: flags, gripper commands).
    """

    name: str
    size: int
    unit: str
    frame: str
    doc: str
    components: tuple[str, ...]
    interp: str = INTERP_LINEAR

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "size": self.size, "unit": self.unit, "frame": self.frame, "doc": self.doc,
                "components": list(self.components), "interp": self.interp}


_XYZ = ("x", "y", "z")
_WXYZ = ("qw", "qx", "qy", "qz")
_BASE = "base_link"


def _obs_fields(task: str) -> tuple[Field, ...]:
    common = (
        Field("joints", 7, "rad", "", "arm joint positions (encoders), ARM_JOINTS order", tuple(ARM_JOINTS)),
        Field("gripper", 1, "m", "", "finger opening, sum of both finger joints (0 closed, 0.1 open)", ("opening",)),
        Field("ee_pos", 3, "m", _BASE, "grip point robot0:grip (forward kinematics)", _XYZ),
        Field("ee_quat", 4, "1", _BASE, "gripper orientation w, x, y, z with w >= 0 (forward kinematics)", _WXYZ, INTERP_QUAT),
    )
    if task == "reach3":
        return common + (
            Field("goal", 3, "m", _BASE, "the current waypoint: the next not yet reached (the last once all are)", _XYZ),
            Field("goal_from_ee", 3, "m", _BASE, "goal - ee_pos", _XYZ),
            Field("progress", N_WAYPOINTS, "1", "", "waypoints reached so far, in order (0/1)",
                  tuple(f"reached_{i + 1}" for i in range(N_WAYPOINTS)), INTERP_HOLD),
        )
    return common + (
        Field("block_pos", 3, "m", _BASE, "block centre (perception; the simulator's truth here)", _XYZ),
        Field("block_quat", 4, "1", _BASE, "block orientation w, x, y, z with w >= 0 (perception)", _WXYZ, INTERP_QUAT),
        Field("goal", 3, "m", _BASE, "the block's goal position", _XYZ),
        Field("goal_from_ee", 3, "m", _BASE, "goal - ee_pos", _XYZ),
        Field("block_from_ee", 3, "m", _BASE, "block_pos - ee_pos", _XYZ),
        Field("goal_from_block", 3, "m", _BASE, "goal - block_pos", _XYZ),
    )


ACTION_FIELDS: tuple[Field, ...] = (
    Field("joint_delta", 7, "rad", "", "change of the arm joint target over one control step, ARM_JOINTS order", tuple(ARM_JOINTS)),
    Field("gripper", 1, "1", "", "gripper command: +1 close, -1 open", ("command",), INTERP_HOLD),
)
MIRROR_Y_JOINTS = np.array([-1.0, 1.0, -1.0, 1.0, -1.0, 1.0, -1.0])
"""Sign of each arm joint (``ARM_JOINTS`` order) in the mirror image y -> -y: the joints about
vertical or forward axes (pan, the three rolls) turn the other way, those about sideways axes
(lift, elbow, wrist flex) do not."""
ACTION_DIM = 8
GRIPPER_ACTION = 7
"""Column of the gripper command in an action vector."""


def _canonical_quat(q: NDArray[np.float64]) -> NDArray[np.float64]:
    q = np.asarray(q, dtype=np.float64)
    q = q / np.linalg.norm(q)
    return -q if q[0] < 0 else q


def grip_quat(sim: FetchSim) -> NDArray[np.float64]:
    """Orientation of the grip site (w, x, y, z, w >= 0) in the base frame (= world: not rotated)."""
    q = np.empty(4)
    mujoco.mju_mat2Quat(q, sim.data.site_xmat[sim.grip_site])
    return _canonical_quat(q)


@dataclass(frozen=True)
class Spec:
    """Observation and action layout of one task (see the module docstring).

    Attributes:
        task: ``reach3``, ``push`` or ``pick_place``.
        version: :data:`SPEC_VERSION`.
        control_dt: seconds per policy step (one action).
        obs_fields, action_fields: the column blocks, in order.
    """

    task: str
    version: str
    control_dt: float
    obs_fields: tuple[Field, ...]
    action_fields: tuple[Field, ...] = ACTION_FIELDS

    @property
    def obs_dim(self) -> int:
        return sum(f.size for f in self.obs_fields)

    @property
    def action_dim(self) -> int:
        return sum(f.size for f in self.action_fields)

    @staticmethod
    def _slices(fields: tuple[Field, ...]) -> dict[str, slice]:
        out, i = {}, 0
        for f in fields:
            out[f.name] = slice(i, i + f.size)
            i += f.size
        return out

    def obs_slices(self) -> dict[str, slice]:
        """Field name -> columns of the observation vector."""
        return self._slices(self.obs_fields)

    def action_slices(self) -> dict[str, slice]:
        """Field name -> columns of the action vector."""
        return self._slices(self.action_fields)

    def obs_names(self) -> list[str]:
        """One name per observation column, ``field.component`` (e.g. ``ee_pos.x``)."""
        return [f"{f.name}.{c}" for f in self.obs_fields for c in f.components]

    def action_names(self) -> list[str]:
        """One name per action column (e.g. ``joint_delta.shoulder_pan_joint``, ``gripper.command``)."""
        return [f"{f.name}.{c}" for f in self.action_fields for c in f.components]

    def obs_field(self, obs: NDArray, name: str) -> NDArray:
        """The columns of field ``name`` of one observation or a (T, D) batch."""
        return np.asarray(obs)[..., self.obs_slices()[name]]

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready description (stored with runs and exports)."""
        return {"version": self.version, "task": self.task, "control_dt": self.control_dt, "obs_dim": self.obs_dim,
                "action_dim": self.action_dim, "obs": [f.to_dict() for f in self.obs_fields],
                "action": [f.to_dict() for f in self.action_fields]}

    def check_same(self, other: dict[str, Any], where: str = "the run") -> None:
        """LearnError unless ``other`` (a :meth:`to_dict`) describes this very spec."""
        version = other.get("version")
        if version != self.version:
            raise LearnError(f"{where} was made with observation/action spec {version!r}; this ardemo uses {self.version!r}, so retrain it.")
        if other != self.to_dict():
            raise LearnError(f"{where} was made with a different {self.task} observation/action layout of spec {version}; retrain it.")

    def with_arm(self, obs: NDArray, joints: NDArray, ee_pos: NDArray, ee_quat: NDArray) -> NDArray[np.float64]:
        """Observations ``obs`` (T, D) with the arm in another state: ``joints``, ``ee_pos`` and
        ``ee_quat`` (FK of those joints) replaced and the fields derived from them recomputed
        (``goal_from_ee``, ``block_from_ee``); the gripper, block and goal stay."""
        out = np.array(obs, dtype=np.float64, copy=True)
        sl = self.obs_slices()
        q = np.asarray(ee_quat, dtype=np.float64)
        q = q / np.linalg.norm(q, axis=-1, keepdims=True)
        q = np.where(q[..., :1] < 0, -q, q)
        out[..., sl["joints"]] = joints
        out[..., sl["ee_pos"]] = ee_pos
        out[..., sl["ee_quat"]] = q
        out[..., sl["goal_from_ee"]] = out[..., sl["goal"]] - ee_pos
        if "block_from_ee" in sl:
            out[..., sl["block_from_ee"]] = out[..., sl["block_pos"]] - ee_pos
        return out

    def mirror_y(self, obs: NDArray) -> NDArray[np.float64]:
        """Observations ``obs`` (..., D; extra columns past D, e.g. phase flags, are kept) of
        the **mirror image** of the scene in the base frame's x-z plane (y -> -y): every
        position's y negated, every quaternion (w, x, y, z) -> (w, -x, y, -z) (the reflected
        rotation, still w >= 0), the arm joints mirrored with :data:`MIRROR_Y_JOINTS` (the
        Fetch arm is mirror-symmetric: FK of the mirrored joints is the mirrored grip pose,
        exactly), flags and the finger opening unchanged. Training uses it to double the
        demonstrations of tasks whose scenes and plans are symmetric in y (push, pick_place,
        reach3 here)."""
        out = np.array(obs, dtype=np.float64, copy=True)
        for f, sl in zip(self.obs_fields, self.obs_slices().values()):
            if f.name == "joints":
                out[..., sl] *= MIRROR_Y_JOINTS
            elif f.components == _XYZ:
                out[..., sl.start + 1] *= -1.0
            elif f.components == _WXYZ:
                out[..., sl.start + 1] *= -1.0
                out[..., sl.start + 3] *= -1.0
        return out

    # -- observing the simulator -----------------------------------------------------------
    def observe(self, sim: FetchSim, n_reached: int = 0) -> NDArray[np.float64]:
        """The observation of the simulator's current state (``n_reached``: reach3's waypoints
        reached so far, :attr:`ardemo.sim.criteria.Tracker.n_reached`)."""
        if sim.task != self.task:
            raise LearnError(f"a {self.task} spec cannot observe a {sim.task} scene.")
        ee = sim.grip_pos()
        parts = [sim.joints(), [float(sim.fingers().sum())], ee, grip_quat(sim)]
        if self.task == "reach3":
            wps = sim.scene["waypoints"]
            goal = wps[min(int(n_reached), N_WAYPOINTS - 1)]
            parts += [goal, goal - ee, (np.arange(N_WAYPOINTS) < n_reached).astype(np.float64)]
        else:
            block = sim.block_pos()
            goal = sim.scene["goal_pos"]
            parts += [block, _canonical_quat(sim.block_quat()), goal, goal - ee, block - ee, goal - block]
        return np.concatenate([np.asarray(p, dtype=np.float64).reshape(-1) for p in parts])


def spec_for(task: str, control_dt: float = CONTROL_DT) -> Spec:
    """The spec of ``task`` at ``control_dt`` seconds per step (TaskError for an unknown task)."""
    check_task(task)
    if not control_dt > 0:
        raise LearnError("the control period must be positive.")
    return Spec(task=task, version=SPEC_VERSION, control_dt=float(control_dt), obs_fields=_obs_fields(task))


def spec_from_dict(d: dict[str, Any]) -> Spec:
    """The spec a stored :meth:`Spec.to_dict` describes (LearnError if this ardemo has another)."""
    try:
        spec = spec_for(str(d["task"]), float(d["control_dt"]))
    except (KeyError, TypeError, ValueError):
        raise LearnError("the stored observation/action spec is malformed (it needs version, task and control_dt).") from None
    spec.check_same(d)
    return spec
