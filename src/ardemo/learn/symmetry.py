"""Symmetry augmentation: the training samples' images under the symmetry group of the square.

With relative inputs (``PolicyConfig(inputs="relative")``) and grip-point targets
(``action_space="ee"``) a push or pick-and-place policy no longer models the arm: it maps the
block and goal *relative to the grip point* (base frame, m) to the grip point's next positions
relative to itself. On a table with an axis-aligned cube, a near-square top-down paddle (2.7 x 2.9
cm, its yaw fixed) and isotropic friction, the demonstrator's plans (the ``faces`` push: axis-aligned
legs, the longer first; the pick-and-place's straight moves) are then equivariant under **D4**, the
8 symmetries of the square acting on the horizontal plane about the vertical: rotations by 0, 90,
180, 270 deg and the reflections x -> -x, y -> -y, x <-> y, x <-> -y. (The x <-> y reflection maps
``|dx| > |dy|`` to ``|dy| > |dx|``: the longer leg still goes first, so only exact ties break the
equivariance.) Every training sample then stands for 8 demonstrated configurations; the
subgroups ``c4`` (the rotations) and ``mirror`` (y -> -y, :meth:`~ardemo.learn.spec.Spec.mirror_y`,
which also mirrors the arm's joints) are the smaller options.

How an element ``g`` (a 2 x 2 orthogonal matrix on x, y; z is kept) acts on what training reads:

* difference vectors (``goal_from_ee``, ``block_from_ee``, ``goal_from_block``) and the
  grip-point target labels: ``xy -> g xy``;
* positions (``ee_pos``, ``block_pos``, ``goal``; the network does not read their x, y): about a
  pivot (the training grip points' mean xy), so the difference fields stay the differences;
* ``block_quat``: the cube's orientation conjugated, ``R -> G R G^-1`` (``G`` = ``g`` extended by
  z): the quaternion's vector part ``v -> det(G) G v``, ``w`` kept. For a cube this *is* the
  transformed block (each ``G`` of D4 maps the axis-aligned cube onto itself);
* ``ee_quat``: the gripper's yaw is fixed (the IK holds ``TOP_DOWN_QUAT``, the paddle is
  near-square), so only its deviation from top-down is transformed: ``q = d * q_top -> g(d) * q_top``
  (for the y -> -y mirror this equals the mirror's own map, since ``q_top`` is mirror-symmetric);
* arm joints: kept. A 90 deg rotation has no image in joint space (the arm is not rotation
  symmetric), which is why d4 and c4 need relative inputs and grip-point targets
  (:func:`check_symmetry`); the joints are not read then.
* the finger opening, heights, reach3's progress and the phase flags: invariant.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..robot.fetch import TOP_DOWN_QUAT
from ..transforms import quat_conj, quat_mul
from .errors import SymmetryError
from .spec import Spec

SYMMETRIES: tuple[str, ...] = ("none", "mirror", "c4", "d4")
"""``TrainConfig.symmetry`` values: no copies, the y -> -y mirror, the 4 rotations, all 8 of D4."""
NORM_ON: tuple[str, ...] = ("augmented", "data")
"""``TrainConfig.symmetry_norm``: normalisation statistics of the augmented set or of the data."""
POSITION_FIELDS: tuple[str, ...] = ("ee_pos", "block_pos", "goal")
"""Spec fields that are points (transformed about the pivot); the other x, y, z fields are
differences of points (transformed linearly)."""
_XYZ = ("x", "y", "z")
_WXYZ = ("qw", "qx", "qy", "qz")

_R90 = np.array([[0.0, -1.0], [1.0, 0.0]])
D4: tuple[NDArray[np.float64], ...] = (
    np.eye(2), _R90, _R90 @ _R90, _R90 @ _R90 @ _R90,  # rotations by 0, 90, 180, 270 deg
    np.diag([-1.0, 1.0]), np.diag([1.0, -1.0]),  # x -> -x, y -> -y
    np.array([[0.0, 1.0], [1.0, 0.0]]), np.array([[0.0, -1.0], [-1.0, 0.0]]),  # x <-> y, x <-> -y
)
"""The 8 elements of the square's symmetry group acting on (x, y), identity first."""


def group(name: str) -> tuple[NDArray[np.float64], ...]:
    """The elements (2 x 2) of ``d4`` (8), ``c4`` (4 rotations), ``mirror`` (identity, y -> -y)
    or ``none`` (identity); SymmetryError for another name."""
    if name == "d4":
        return D4
    if name == "c4":
        return D4[:4]
    if name == "mirror":
        return (D4[0], D4[5])
    if name == "none":
        return (D4[0],)
    raise SymmetryError(f"unknown symmetry {name!r}; use {' or '.join(SYMMETRIES)}.")


def check_symmetry(name: str, inputs: str, action_space: str) -> None:
    """SymmetryError unless symmetry ``name`` can augment a policy with these inputs and action
    space: ``c4`` and ``d4`` need ``inputs="relative"`` and ``action_space="ee"`` (joint targets
    and absolute inputs have no 90 deg rotation); ``mirror`` and ``none`` work with any."""
    group(name)
    if name in ("c4", "d4") and (inputs != "relative" or action_space != "ee"):
        raise SymmetryError(f"the {name} symmetry needs relative inputs and grip-point targets (--inputs relative --action-space ee): "
                            "joint targets and absolute positions have no 90 degree rotation.")


def _extend(g: NDArray[np.float64]) -> NDArray[np.float64]:
    """g on (x, y) as a 3 x 3 matrix keeping z."""
    G = np.eye(3)
    G[:2, :2] = g
    return G


def rotate_quat(q: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Orientations ``q`` (..., 4; w, x, y, z) conjugated by ``g``: ``R -> G R G^-1``, i.e. the
    vector part ``v -> det(G) G v`` (a reflection maps a rotation axis as a pseudo-vector), w kept."""
    G = _extend(g)
    out = np.array(q, dtype=np.float64, copy=True)
    out[..., 1:] = np.linalg.det(G) * (out[..., 1:] @ G.T)
    return out


def transform_obs(spec: Spec, obs: NDArray[np.float64], g: NDArray[np.float64], pivot: NDArray[np.float64]) -> NDArray[np.float64]:
    """Observations ``obs`` (..., D; extra columns past the spec's, e.g. phase flags, kept) of the
    scene transformed by ``g`` (module notes): points about ``pivot`` (x, y in m), differences
    linearly, the block's orientation conjugated, the gripper's deviation from top-down
    conjugated, joints and flags kept."""
    out = np.array(obs, dtype=np.float64, copy=True)
    pivot = np.asarray(pivot, dtype=np.float64)[:2]
    for f, sl in zip(spec.obs_fields, spec.obs_slices().values()):
        if f.components == _XYZ:
            xy = out[..., sl.start:sl.start + 2]
            if f.name in POSITION_FIELDS:
                out[..., sl.start:sl.start + 2] = (xy - pivot) @ g.T + pivot
            else:
                out[..., sl.start:sl.start + 2] = xy @ g.T
        elif f.components == _WXYZ and f.name == "ee_quat":
            dev = quat_mul(out[..., sl], quat_conj(TOP_DOWN_QUAT))
            q = quat_mul(rotate_quat(dev, g), TOP_DOWN_QUAT)
            out[..., sl] = np.where(q[..., :1] < 0, -q, q)
        elif f.components == _WXYZ:
            out[..., sl] = rotate_quat(out[..., sl], g)
    return out


def transform_targets(targets: NDArray[np.float64], g: NDArray[np.float64]) -> NDArray[np.float64]:
    """Grip-point target offsets (..., 3; m, relative to the measured grip point) transformed by ``g``."""
    out = np.array(targets, dtype=np.float64, copy=True)
    out[..., :2] = out[..., :2] @ g.T
    return out


def augment(spec: Spec, obs_c: NDArray[np.float64], rel: NDArray[np.float64], name: str) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """The training copies ``obs_c`` (C, M, D') and their grip-point labels ``rel`` (C, M, H, 3)
    with their images under every element of group ``name`` (c4, d4) appended as further copies:
    (C * |G|, M, D'), (C * |G|, M, H, 3), image-major (copies ``k*C .. k*C + C-1`` are element
    ``k``'s, element 0 the identity). The pivot is the data's mean grip-point xy."""
    pivot = spec.obs_field(obs_c[0], "ee_pos")[:, :2].mean(axis=0)
    elements = group(name)
    obs_out = np.concatenate([transform_obs(spec, obs_c, g, pivot) for g in elements])
    rel_out = np.concatenate([transform_targets(rel, g) for g in elements])
    return obs_out, rel_out
