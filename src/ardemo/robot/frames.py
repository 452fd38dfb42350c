"""Constant frames of the Fetch model that a client's goal convention may use, and the conversion
of goal poses between that convention and ardemo's (the grip site in ``base_link``).

The paper's HoloLens app sends RelaxedIK goals: the pose of ``gripper_link`` in
``torso_lift_link``. ardemo's capture pipeline works with the grip site (2 cm ahead of the
fingers' base) in ``base_link``. :class:`GoalConverter` converts at the boundary:
``T_base_grip = T_base_frame · T_frame_link · T_link_grip``; both constant transforms come from
the model's kinematics (the torso lift is held fixed). Positions in metres, quaternions w-first.
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np
from numpy.typing import ArrayLike, NDArray

from ..errors import ArdemoError
from ..transforms import mat_to_quat, pose_inverse, pose_matrix
from .fetch import GRIP_SITE, HOME_JOINTS, MJCF_PREFIX

if TYPE_CHECKING:  # pragma: no cover
    from .kinematics import FetchKinematics


class FrameError(ArdemoError):
    """A goal frame or link that is not a fixed body of the model, or not rigid with the gripper."""


def _mjcf_name(name: str) -> str:
    return name if name.startswith(MJCF_PREFIX) else MJCF_PREFIX + name


class GoalConverter:
    """Convert goal poses between a client's convention and ardemo's (grip site in ``base_link``).

    ``T_base_grip = T_base_frame · T_frame_link · T_link_grip``, with the two constant transforms
    taken from :class:`~ardemo.robot.kinematics.FetchKinematics` (the torso is fixed, the link is
    rigid with the gripper). Positions in metres, quaternions w-first.

    Raises:
        FrameError: an unknown body, a frame the arm moves, or a link not rigid with the gripper.
    """

    def __init__(self, frame: str = "torso_lift_link", link: str = "gripper_link", kin: FetchKinematics | None = None) -> None:
        from .kinematics import FetchKinematics

        self.kin = kin if kin is not None else FetchKinematics()
        self.frame, self.link = frame, link
        m = self.kin.model
        rng = np.random.default_rng(0)
        configs = [HOME_JOINTS] + [
            np.clip(rng.uniform(-1.5, 1.5, 7), self.kin.lower, self.kin.upper) for _ in range(2)
        ]
        frame_b = _mjcf_name(frame)
        try:
            m.body(frame_b)
        except KeyError:
            raise FrameError(f"goal frame '{frame}' is not a body of the Fetch model (try torso_lift_link or base_link).") from None
        grip_site = link in ("grip", GRIP_SITE)
        if not grip_site:
            try:
                m.body(_mjcf_name(link))
            except KeyError:
                raise FrameError(f"goal link '{link}' is not a body of the Fetch model (try gripper_link or grip).") from None
        T_bf, T_lg = [], []
        for q in configs:
            T_bf.append(self.kin.body_pose(frame_b, q))
            T_base_grip = self.kin.fk(q).matrix()
            T_base_link = T_base_grip if grip_site else self.kin.body_pose(_mjcf_name(link), q)
            T_lg.append(pose_inverse(T_base_link) @ T_base_grip)
        if not all(np.allclose(T, T_bf[0], atol=1e-9) for T in T_bf):
            raise FrameError(f"goal frame '{frame}' moves with the arm joints; use a fixed frame such as torso_lift_link or base_link.")
        if not all(np.allclose(T, T_lg[0], atol=1e-9) for T in T_lg):
            raise FrameError(f"goal link '{link}' is not rigidly attached to the gripper; use gripper_link or grip.")
        self.T_base_frame: NDArray[np.float64] = T_bf[0]
        """Constant pose of the goal frame in ``base_link`` (4x4, m)."""
        self.T_link_grip: NDArray[np.float64] = T_lg[0]
        """Constant pose of the grip site in the goal link's frame (4x4, m)."""
        self._T_frame_base = pose_inverse(self.T_base_frame)
        self._T_grip_link = pose_inverse(self.T_link_grip)

    def to_base(self, pos: ArrayLike, quat: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Goal (link in frame) -> grip site in ``base_link``: ``(pos (3,), quat (4,) wxyz)``."""
        T = self.T_base_frame @ pose_matrix(pos, quat) @ self.T_link_grip
        return T[:3, 3].copy(), mat_to_quat(T[:3, :3])

    def from_base(self, pos: ArrayLike, quat: ArrayLike) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
        """Grip site in ``base_link`` -> goal (link in frame): the inverse of :meth:`to_base`."""
        T = self._T_frame_base @ pose_matrix(pos, quat) @ self._T_grip_link
        return T[:3, 3].copy(), mat_to_quat(T[:3, :3])
