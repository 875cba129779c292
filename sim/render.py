"""Headless pictures of the MuJoCo rig: the ``top`` and ``chase`` cameras.

``MUJOCO_GL`` defaults to ``egl`` (``sim.headless``), which renders on the
CPU-only machines this project runs on. Usage::

    frames = render_views(rig.physics)           # {"top": HxWx3 uint8, "chase": ...}
    camera = Camera(rig.physics, "top")          # for many frames: one GL context
    image = camera.frame(640, 480)
    camera.aim((36.0, 0.0), (60.0, 30.0))        # from straight above a ground rectangle
    image = camera.frame(640, 480)

Frames may be any size: the model's offscreen buffer (``<global offwidth
offheight>``, 640 x 480 in the packaged model) is enlarged to fit.
"""

from __future__ import annotations

from sim.headless import backend_advice, require_mujoco

require_mujoco()  # before mujoco and dm_control: MUJOCO_GL=egl unless set

import math
import os
import warnings

import mujoco
import numpy as np

from icarl.errors import UserError
from sim.truck_physics import METRE_PER_INCH, TruckPhysics

CAMERAS = ("top", "chase")


def render_views(physics: TruckPhysics, width: int = 320, height: int = 240,
                 cameras: tuple[str, ...] = CAMERAS) -> dict[str, np.ndarray]:
    """One RGB frame per named camera of the current state."""
    m, d = physics.model.ptr, physics.data.ptr
    for name in cameras:
        if mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise ValueError(f"model has no camera named {name!r}")
    frames = {}
    bring_cameras_up_to_date(physics)
    with renderer(m, width, height) as renderer_:
        for name in cameras:
            renderer_.update_scene(d, camera=name)
            frames[name] = renderer_.render().copy()
    return frames


def bring_cameras_up_to_date(physics: TruckPhysics) -> None:
    """Place the model's cameras and lights for the current state: the rig's
    refresh after a step (``TruckPhysics.step``) runs kinematics alone, which
    leaves a tracking camera where it was one physics step before."""
    m, d = physics.model.ptr, physics.data.ptr
    mujoco.mj_comPos(m, d)  # the centres of mass that "trackcom" cameras and lights follow
    mujoco.mj_camlight(m, d)


def renderer(model: mujoco.MjModel, width: int, height: int) -> mujoco.Renderer:
    """A ``mujoco.Renderer`` of ``width`` x ``height``, first enlarging the
    model's offscreen buffer if it is smaller (the Renderer refuses a frame
    larger than the buffer)."""
    g = model.vis.global_
    g.offwidth, g.offheight = max(int(g.offwidth), width), max(int(g.offheight), height)
    try:
        with warnings.catch_warnings():  # glfw warns of a missing display, then fails: the error says it all
            warnings.simplefilter("ignore")
            return mujoco.Renderer(model, height=height, width=width)
    except Exception as err:  # no GL context: AttributeError (disable), mujoco.FatalError (glfw, no display)
        raise UserError(f"MuJoCo cannot render with MUJOCO_GL={os.environ.get('MUJOCO_GL', '')!r} "
                        f"({type(err).__name__}: {err}); {backend_advice(rendering=True)}") from None


class Camera:
    """One camera filmed frame after frame, keeping its renderer (a GL
    context) between frames instead of making one per frame: the model's
    camera ``name``, or, after :meth:`aim`, a free camera straight above a
    ground rectangle."""

    def __init__(self, physics: TruckPhysics, name: str = "top") -> None:
        if mujoco.mj_name2id(physics.model.ptr, mujoco.mjtObj.mjOBJ_CAMERA, name) < 0:
            raise ValueError(f"model has no camera named {name!r}")
        self.physics = physics
        self.name = name
        self._renderer: mujoco.Renderer | None = None
        self._ground: tuple[tuple[float, float], tuple[float, float]] | None = None

    def aim(self, centre: tuple[float, float], half: tuple[float, float]) -> None:
        """Film from straight above the ground rectangle ``centre`` +- ``half``
        (inches; x to the right and y up in the frame, as the top camera),
        fitted inside the frame, instead of the named camera."""
        self._ground = ((float(centre[0]), float(centre[1])), (float(half[0]), float(half[1])))

    def _free_camera(self, width: int, height: int) -> mujoco.MjvCamera:
        (cx, cy), (hx, hy) = self._ground
        camera = mujoco.MjvCamera()
        camera.type = mujoco.mjtCamera.mjCAMERA_FREE
        camera.lookat[:] = (cx * METRE_PER_INCH, cy * METRE_PER_INCH, 0.0)
        camera.azimuth, camera.elevation = 90.0, -90.0  # looking down, +y at the top of the frame
        # A free camera's vertical field of view is the model's visual fovy.
        tan_half = math.tan(math.radians(self.physics.model.ptr.vis.global_.fovy) / 2.0)
        camera.distance = max(hy, hx * height / width) * METRE_PER_INCH / tan_half
        return camera

    def frame(self, width: int, height: int) -> np.ndarray:
        """An RGB uint8 image (height, width, 3) of the current state."""
        r = self._renderer
        if r is None or (r.width, r.height) != (width, height):
            self.close()
            r = self._renderer = renderer(self.physics.model.ptr, width, height)
        camera = self.name if self._ground is None else self._free_camera(width, height)
        bring_cameras_up_to_date(self.physics)
        r.update_scene(self.physics.data.ptr, camera=camera)
        return r.render().copy()

    def close(self) -> None:
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
