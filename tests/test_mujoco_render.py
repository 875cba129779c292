"""Headless rendering (EGL, chosen by the code when ``MUJOCO_GL`` is unset):
the top and chase cameras show the rig."""

from __future__ import annotations

import os
import subprocess
import sys

import numpy as np

# Any sim import picks EGL before mujoco is imported.
SCRIPT = """
import sys
from sim import kinematic
import mujoco
import numpy as np
from icarl.robot import InitialConditions
from icarl.task import Task
from sim.mujoco_config import MujocoConfig
from sim.mujoco_rig import MujocoRig
from sim.render import render_views
with MujocoRig(Task.for_case(1), MujocoConfig()) as rig:
    rig.reset(InitialConditions(0.2, 0.3))
    frames = render_views(rig.physics)
    rig.physics.data.qpos[1] += 0.5  # truck and trailer 0.5 m sideways
    mujoco.mj_forward(rig.physics.model.ptr, rig.physics.data.ptr)
    moved = render_views(rig.physics, cameras=("top",))["top"]
np.savez(sys.argv[1], moved=moved, **frames)
"""


def test_frames_render_headless_and_show_the_rig(tmp_path):
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY")}
    path = tmp_path / "frames.npz"
    subprocess.run([sys.executable, "-c", SCRIPT, str(path)], check=True, env=env, cwd=tmp_path, capture_output=True)
    frames = np.load(path)
    for name in ("top", "chase"):
        frame = frames[name]
        assert frame.shape == (240, 320, 3) and frame.dtype == np.uint8
        assert frame.std() > 5.0  # not blank
    chase = frames["chase"].astype(int)
    red = (chase[..., 0] > 150) & (chase[..., 1] < 100) & (chase[..., 2] < 100)  # the truck body
    assert red.mean() > 0.01
    changed = np.abs(frames["moved"].astype(int) - frames["top"].astype(int)).sum(axis=2) > 60
    assert 20 < changed.sum() < 0.2 * changed.size  # the rig, and only the rig, moved
