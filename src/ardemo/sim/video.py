"""MP4 videos of replayed episodes.

A video shows the scene (rendered by :class:`~ardemo.sim.render.SceneRenderer`) from a fixed
camera looking at the table, the robot, the planned end-effector path (FK of ``/joints``: a blue
line, red where the gripper is closed) and the path the simulated grip actually took so far (a
thin yellow line).
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..dataset.schema import Episode
from ..robot.kinematics import FetchKinematics
from .render import TABLE_CAMERA, CameraSpec, SceneRenderer
from .replay import replay_episode
from .scene import FetchSim, base_to_world

__all__ = ["TABLE_CAMERA", "CameraSpec", "SceneRenderer", "render_episode_video"]


def render_episode_video(
    ep: Episode,
    path: str | os.PathLike[str],
    fps: int = 25,
    size: tuple[int, int] = (480, 480),
    camera: CameraSpec = TABLE_CAMERA,
    path_segments: int = 60,
) -> Path:
    """Replay ``ep`` in our simulator and write an MP4 (H.264) to ``path``; returns the path
    (``.mp4`` appended if missing; folders created).

    The replay is :func:`~ardemo.sim.replay.replay_episode` (delta joints at the episode's timing,
    then 0.5 s of settling); one frame of ``size`` (width, height) every ``1/fps`` s of simulated
    time, from ``camera``, with the planned path and the simulated grip's trail drawn in.
    """
    import imageio.v2 as imageio  # imageio-ffmpeg takes a moment to import: only for videos

    out = Path(path)
    if out.suffix.lower() != ".mp4":
        out = out.with_name(out.name + ".mp4")
    out.parent.mkdir(parents=True, exist_ok=True)
    planned = FetchKinematics().fk_many(np.asarray(ep.joints))[0]
    closed = np.asarray(ep.gripper).astype(bool)
    colours = np.where(closed[:, None], [[0.9, 0.15, 0.15, 0.9]], [[0.15, 0.45, 0.95, 0.9]]).astype(np.float32)
    renderer: SceneRenderer | None = None
    writer = imageio.get_writer(str(out), fps=fps, codec="libx264", quality=7, macro_block_size=8, ffmpeg_log_level="error")
    trail: list[NDArray[np.float64]] = []
    next_t = 0.0

    def frame(sim: FetchSim) -> None:
        nonlocal renderer, next_t
        if renderer is None:
            renderer = SceneRenderer(sim.model, *size, camera=camera)
            renderer.add_polyline(base_to_world(planned), 0.003, colours, max_segments=path_segments)
        if sim.time + 1e-9 < next_t:
            return
        next_t += 1.0 / fps
        trail.append(sim.data.site_xpos[sim.grip_site].copy())
        writer.append_data(renderer.render(sim.data, trail, trail_segments=path_segments))

    try:
        replay_episode(ep, on_physics_step=frame)
    finally:
        writer.close()
        if renderer is not None:
            renderer.close()
    return out
