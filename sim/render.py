"""Headless pictures of the MuJoCo rig: the ``top`` and ``chase`` cameras.

``MUJOCO_GL`` defaults to ``egl`` (``sim.headless``), which renders on the
CPU-only machines this project runs on. Usage::

    frames = render_views(rig.physics)           # {"top": HxWx3 uint8, "chase": ...}
    camera = Camera(rig.physics, "top")          # for many frames: one GL context
    image = camera.frame(640, 480)
"""

from __future__ import annotations

import sim.headless  # noqa: F401  (before mujoco picks a GL backend)

import mujoco
import numpy as np

from sim.truck_physics import TruckPhysics

CAMERAS = ("top", "chase")


def render_views(physics: TruckPhysics, width: int = 320, height: int = 240,
                 cameras: tuple[str, ...] = CAMERAS) -> dict[str, np.ndarray]:
    """One RGB frame per named camera of the current state."""
    m, d = physics.model.ptr, physics.data.ptr
    for name in cameras:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise ValueError(f"model has no camera named {name!r}")
    frames = {}
    with mujoco.Renderer(m, height=height, width=width) as renderer:
        for name in cameras:
            renderer.update_scene(d, camera=name)
            frames[name] = renderer.render().copy()
    return frames


class Camera:
    """One camera filmed frame after frame, keeping its renderer (a GL
    context) between frames instead of making one per frame."""

    def __init__(self, physics: TruckPhysics, name: str = "top") -> None:
        if mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise ValueError(f"model has no camera named {name!r}")
        self.physics = physics
        self.name = name
        self._renderer: mujoco.Renderer | None = None

    def frame(self, width: int, height: int) -> np.ndarray:
        """An RGB uint8 image (height, width, 3) of the current state."""
        r = self._renderer
        if r is None or (r.width, r.height) != (width, height):
            self.close()
            r = self._renderer = mujoco.Renderer(self.physics.model.ptr, height=height, width=width)
        r.update_scene(self.physics.data.ptr, camera=self.name)
        return r.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
