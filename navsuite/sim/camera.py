"""Offscreen rendering: the egocentric camera and a top-down view for videos.

Renderers (GL contexts) are created lazily on first use, in the process that renders, and are
dropped when the owner is pickled: a vector env forks or pickles envs before they render, and a GL
context does not survive either.
"""
from __future__ import annotations

import atexit
import math
import weakref

import mujoco
import numpy as np

# ITU-R BT.601 luma weights in 8-bit fixed point (77, 150, 29)/256. They are dyadic, so a float32
# product is exact and truncation equals the integer formula; float32 goes through BLAS (several times faster than the integer matmul).
_LUMA = np.array([77, 150, 29], dtype=np.float32) / 256


def luminance(rgb: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 RGB -> (H, W, 1) uint8 luminance (BT.601)."""
    height, width, _ = rgb.shape
    return (rgb.reshape(-1, 3).astype(np.float32) @ _LUMA).astype(np.uint8).reshape(height, width, 1)


_LIVE: weakref.WeakSet[LazyRenderer] = weakref.WeakSet()


@atexit.register
def _close_all() -> None:
    """Free GL contexts before interpreter teardown; OSMesa's free fails once PyOpenGL is gone."""
    for renderer in list(_LIVE):
        renderer.close()


class LazyRenderer:
    """A ``mujoco.Renderer`` of a fixed size that exists only once something is rendered."""

    def __init__(self, model: mujoco.MjModel, height: int, width: int) -> None:
        self.model = model
        self.height = height
        self.width = width
        self._renderer: mujoco.Renderer | None = None

    def render(
        self,
        data: mujoco.MjData,
        camera: int | str | mujoco.MjvCamera,
        scene_option: mujoco.MjvOption | None = None,
    ) -> np.ndarray:
        if self._renderer is None:
            self._renderer = self._create()
            _LIVE.add(self)
        self._renderer.update_scene(data, camera=camera, scene_option=scene_option)
        return self._renderer.render()

    def _create(self) -> mujoco.Renderer:
        """A renderer whose offscreen buffer is exactly the frame size: llvmpipe renders a 120x90
        frame about 20 % faster in a 120x90 buffer than in the model's default 640x480."""
        visual = self.model.vis.global_
        saved = (visual.offwidth, visual.offheight)
        visual.offwidth, visual.offheight = self.width, self.height
        try:
            return mujoco.Renderer(self.model, self.height, self.width)
        finally:
            visual.offwidth, visual.offheight = saved

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __getstate__(self) -> dict:
        state = self.__dict__.copy()
        state["_renderer"] = None
        return state


def top_down_camera(center: tuple[float, float], extent: float, fovy: float = 45.0) -> mujoco.MjvCamera:
    """A free camera looking straight down at ``center`` that frames a square of side ``extent``."""
    camera = mujoco.MjvCamera()
    camera.type = mujoco.mjtCamera.mjCAMERA_FREE
    camera.lookat[:] = (center[0], center[1], 0.0)
    camera.distance = (extent / 2) / math.tan(math.radians(fovy) / 2)
    camera.elevation = -90.0
    camera.azimuth = 90.0
    return camera


def top_down_option(hidden_groups: tuple[int, ...] = (2,)) -> mujoco.MjvOption:
    """Scene options that hide the ceiling (geom group 2) so the room is seen from above."""
    option = mujoco.MjvOption()
    for group in hidden_groups:
        option.geomgroup[group] = 0
    return option
