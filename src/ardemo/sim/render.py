"""Offscreen rendering of the simulator's scene into RGB arrays (the renderer of videos and of
the envs' ``render_mode="rgb_array"``).

Rendering uses EGL (``MUJOCO_GL=egl``; Mesa's software EGL works on CPU-only machines, about
60 frames/s at 480 x 480). ``MUJOCO_GL`` is set to ``egl`` when unset, and the GL context is
created here directly (``mujoco.egl.GLContext``), so it does not matter whether ``mujoco`` was
imported before (``mujoco`` picks its default context at import time).

Extra geoms (spheres, polylines of capsules) are added to the scene's geoms (``MjvScene.geoms``
after ``mjv_updateScene``), thinned to at most 60 segments each: every extra geom costs about
0.4 ms a frame on software GL.
"""

from __future__ import annotations

import os
from dataclasses import dataclass
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")

import mujoco  # noqa: E402
import numpy as np  # noqa: E402
from numpy.typing import ArrayLike, NDArray  # noqa: E402

from ..errors import ArdemoError  # noqa: E402


@dataclass(frozen=True)
class CameraSpec:
    """A free camera (world frame): what it looks at (m), distance (m), azimuth/elevation (deg)."""

    lookat: tuple[float, float, float] = (1.30, 0.75, 0.45)
    distance: float = 1.15
    azimuth: float = 165.0
    elevation: float = -62.0


TABLE_CAMERA = CameraSpec()
"""The default camera: above the table's far side, looking down (62 deg) and back at the robot,
which reaches in from the top of the frame; base +y is to the right."""


def _segments(p: NDArray[np.float64], rgba: NDArray[np.float32], max_segments: int) -> list[tuple[NDArray, NDArray, NDArray]]:
    """Segments between at most ``max_segments + 1`` evenly picked points, each with the colour
    of its start point; zero-length ones dropped."""
    if len(p) < 2:
        return []
    idx = np.unique(np.linspace(0, len(p) - 1, min(len(p), max_segments + 1)).round().astype(int))
    return [(p[i], p[j], rgba[i]) for i, j in zip(idx[:-1], idx[1:]) if np.linalg.norm(p[j] - p[i]) > 1e-6]


def _gl_context(width: int, height: int) -> Any:
    backend = os.environ.get("MUJOCO_GL", "egl").lower().strip()
    if backend in ("", "egl"):
        from mujoco.egl import GLContext
    elif backend == "osmesa":
        from mujoco.osmesa import GLContext
    else:
        from mujoco.glfw import GLContext
    try:
        return GLContext(width, height)
    except Exception as exc:  # noqa: BLE001 - any GL failure is one sentence for the user
        raise ArdemoError(f"offscreen rendering is not available (MUJOCO_GL={backend}): {exc}") from exc


class SceneRenderer:
    """Renders ``model``'s scene offscreen into RGB arrays, with extra spheres and lines.

    Owns a GL context; call :meth:`close` (or use it as a context manager) to free it.
    """

    def __init__(
        self, model: mujoco.MjModel, width: int = 480, height: int = 480, camera: CameraSpec = TABLE_CAMERA,
        max_extra: int = 500, shadows: bool = False,
    ) -> None:
        self.model = model
        self.width, self.height = int(width), int(height)
        if not (16 <= self.width <= 4096 and 16 <= self.height <= 4096):
            raise ArdemoError(f"frame size {width}x{height} is out of range (16..4096 pixels).")
        # the offscreen buffer is exactly the frame: a larger one costs fill time on software GL
        model.vis.global_.offwidth, model.vis.global_.offheight = self.width, self.height
        self._ctx = _gl_context(self.width, self.height)
        self._ctx.make_current()
        self.scene = mujoco.MjvScene(model, maxgeom=model.ngeom + model.nsite + 100 + max_extra)
        self.scene.flags[mujoco.mjtRndFlag.mjRND_SHADOW] = shadows  # shadows halve the frame rate on software GL
        self.context = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self.context)
        self.option = mujoco.MjvOption()
        self.camera = mujoco.MjvCamera()
        self.camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        self.camera.lookat[:] = camera.lookat
        self.camera.distance = camera.distance
        self.camera.azimuth = camera.azimuth
        self.camera.elevation = camera.elevation
        self.viewport = mujoco.MjrRect(0, 0, self.width, self.height)
        self._rgb = np.empty((self.height, self.width, 3), dtype=np.uint8)
        self.spheres: list[tuple[NDArray[np.float64], float, NDArray[np.float32]]] = []
        self.segments: list[tuple[NDArray[np.float64], NDArray[np.float64], float, NDArray[np.float32]]] = []

    def add_sphere(self, pos_world: ArrayLike, radius: float, rgba: ArrayLike) -> None:
        """Draw a sphere (world frame, m) in every following frame."""
        self.spheres.append((np.asarray(pos_world, dtype=np.float64), float(radius), np.asarray(rgba, dtype=np.float32)))

    def add_polyline(self, points_world: ArrayLike, radius: float, rgba: ArrayLike, max_segments: int = 60) -> None:
        """Draw a path (M, 3 world points, m) as at most ``max_segments`` capsules in every
        following frame; ``rgba`` is one colour (4,) or one per point (M, 4)."""
        p = np.asarray(points_world, dtype=np.float64)
        c = np.broadcast_to(np.asarray(rgba, dtype=np.float32), (len(p), 4))
        for a, b, col in _segments(p, c, max_segments):
            self.segments.append((a, b, float(radius), col))

    def _add(self, kind: int, size: NDArray, pos: NDArray, rgba: NDArray, to: NDArray | None = None, width: float = 0.0) -> None:
        if self.scene.ngeom >= self.scene.maxgeom:
            return
        g = self.scene.geoms[self.scene.ngeom]
        mujoco.mjv_initGeom(g, kind, size, pos, np.eye(3).ravel(), rgba)
        if to is not None:
            mujoco.mjv_connector(g, kind, width, pos, to)
        self.scene.ngeom += 1

    def render(self, data: mujoco.MjData, trail: ArrayLike | None = None, trail_segments: int = 60) -> NDArray[np.uint8]:
        """One RGB frame (H, W, 3) of ``data``; ``trail`` (M, 3 world points) is drawn as a thin
        yellow line of at most ``trail_segments`` capsules."""
        self._ctx.make_current()
        mujoco.mjv_updateScene(self.model, data, self.option, None, self.camera, mujoco.mjtCatBit.mjCAT_ALL, self.scene)
        for pos, r, rgba in self.spheres:
            self._add(mujoco.mjtGeom.mjGEOM_SPHERE, np.array([r, r, r]), pos, rgba)
        for a, b, r, rgba in self.segments:
            self._add(mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), a, rgba, to=b, width=r)
        if trail is not None and len(trail) > 1:
            tr = np.asarray(trail, dtype=np.float64)
            yellow = np.broadcast_to(np.array([1.0, 0.85, 0.1, 1.0], dtype=np.float32), (len(tr), 4))
            for a, b, col in _segments(tr, yellow, trail_segments):
                self._add(mujoco.mjtGeom.mjGEOM_CAPSULE, np.zeros(3), a, col, to=b, width=0.002)
        mujoco.mjr_render(self.viewport, self.scene, self.context)
        mujoco.mjr_readPixels(self._rgb, None, self.viewport, self.context)
        return np.flipud(self._rgb).copy()

    def close(self) -> None:
        """Free the GL resources (idempotent)."""
        if self._ctx is not None:
            self._ctx.make_current()
            self.context.free()
            self._ctx.free()
            self._ctx = None

    def __enter__(self) -> "SceneRenderer":
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
