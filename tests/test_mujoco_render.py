"""Headless rendering (EGL, chosen by the code when ``MUJOCO_GL`` is unset):
the top and chase cameras show the rig."""

from __future__ import annotations

import math
import os
import subprocess
import sys

import numpy as np
import pytest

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


def goal_pixels(frame: np.ndarray) -> np.ndarray:
    """(row, col) of the goal marker's green in a frame."""
    f = frame.astype(int)
    return np.argwhere((f[..., 1] - f[..., 0] > 80) & (f[..., 1] - f[..., 2] > 60))


def test_the_chase_camera_films_from_where_the_truck_is_now():
    """After a step the rig refreshes kinematics alone, which does not move
    the tracking camera: filming places it for the current state first."""
    import copy

    from icarl.robot import InitialConditions
    from icarl.task import Task
    from sim.mujoco_config import MujocoConfig, NoiseConfig
    from sim.mujoco_rig import MujocoRig
    from sim.render import Camera, render_views

    import mujoco  # after sim, which picks the rendering backend (EGL) before mujoco is imported

    with MujocoRig(Task.for_case(1), MujocoConfig(noise=NoiseConfig(enabled=False))) as rig:
        rig.reset(InitialConditions(0.2, 0.3))
        physics = rig.physics
        camera = Camera(physics, "chase")
        for film in (lambda: render_views(physics, 32, 24, cameras=("chase",)), lambda: camera.frame(32, 24)):
            rig.step(0.5)
            before = physics.data.cam_xpos.copy()
            film()
            full = copy.copy(physics.data.ptr)
            mujoco.mj_forward(physics.model.ptr, full)
            assert not np.array_equal(before, full.cam_xpos)  # the step left it behind
            assert np.array_equal(physics.data.cam_xpos, full.cam_xpos)
        camera.close()


def test_the_rig_films_its_goal_marker_at_the_task_s_goal_radius():
    """The model's marker is a 3 in disc; the rig draws it at the task's
    success radius, as the kinematic drawing does."""
    from icarl.outline import BodyGeometry
    from icarl.render import TopDownView
    from icarl.robot import InitialConditions
    from icarl.task import Task, TaskConfig
    from sim.mujoco_config import MujocoConfig, NoiseConfig
    from sim.mujoco_rig import MujocoRig

    width, height = 640, 480
    areas = {}
    for radius in (3.0, 12.0):
        with MujocoRig(Task.for_case(1, TaskConfig(goal_radius=radius)), MujocoConfig(noise=NoiseConfig(enabled=False))) \
                as rig:
            rig.reset(InitialConditions(0.0, 0.0))
            view = TopDownView(width, height, BodyGeometry(), radius)
            view.fit(rig.pose())
            rig.aim(tuple(view.centre), tuple(view.half))
            areas[radius] = len(goal_pixels(rig.render_frame(width, height))) / (math.pi * (radius * view.scale) ** 2)
    assert 0.8 < areas[3.0] < 1.2 and 0.8 < areas[12.0] < 1.2, areas


def test_camera_aimed_at_the_episode_frames_the_goal_where_the_drawing_does():
    # Case 2 puts the goal anywhere around the trailer; the model's fixed top
    # camera misses most of them. Aimed as icarl render's drawing is framed,
    # the camera puts the goal on the drawing's pixel, at a size larger than
    # the model's 640 x 480 offscreen buffer.
    from icarl.outline import BodyGeometry
    from icarl.render import TopDownView
    from icarl.robot import InitialConditions
    from icarl.task import Task
    from sim.mujoco_config import MujocoConfig, NoiseConfig
    from sim.mujoco_rig import MujocoRig
    from sim.render import Camera

    width, height = 800, 600
    with MujocoRig(Task.for_case(2), MujocoConfig(noise=NoiseConfig(enabled=False))) as rig:
        rig.reset(InitialConditions(0.0, 2.5))
        camera = Camera(rig.physics, "top")
        assert len(goal_pixels(camera.frame(width, height))) == 0  # out of the fixed camera's view
        view = TopDownView(width, height, BodyGeometry(), 3.0)
        pose = rig.pose()
        view.fit(pose)
        camera.aim(tuple(view.centre), tuple(view.half))
        frame = camera.frame(width, height)
        camera.close()
    assert frame.shape == (height, width, 3)
    found = goal_pixels(frame)
    assert len(found) > 50
    expected_col, expected_row = view.pixels([pose.goal_x, pose.goal_y])
    row, col = found.mean(axis=0)
    assert abs(row - expected_row) < 4 and abs(col - expected_col) < 4


@pytest.mark.parametrize("backend", ["no-such-backend", "EGL"])  # MuJoCo takes EGL, dm_control does not
def test_a_rendering_backend_mujoco_cannot_use_is_a_one_line_error(tmp_path, backend):
    # MuJoCo starts the backend as it is imported, so this needs a fresh process.
    env = dict(os.environ, MUJOCO_GL=backend)
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--rig", "mujoco", "--trials", "1",
                           "--out", str(tmp_path / "run"), "--no-progress"],
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    assert f"MUJOCO_GL={backend!r}" in done.stderr and "unset MUJOCO_GL" in done.stderr
    assert not (tmp_path / "run").exists()


def test_a_backend_that_loads_but_cannot_render_is_a_one_line_error(tmp_path):
    run = tmp_path / "run"
    train = [sys.executable, "-m", "icarl.cli", "train", "--trials", "2", "--out", str(run), "--no-progress"]
    subprocess.run(train, check=True, capture_output=True)
    env = dict(os.environ, MUJOCO_GL="disable")  # the rig runs without rendering, but render cannot
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "render", str(run), "--rig", "mujoco", "--episodes", "1",
                           "--out", str(tmp_path / "ep.mp4"), "--no-progress"],
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1 and "Traceback" not in done.stderr, done.stderr
    assert "cannot render with MUJOCO_GL='disable'" in done.stderr and "unset MUJOCO_GL" in done.stderr


def test_an_egl_that_cannot_start_points_elsewhere_than_egl(tmp_path):
    env = dict(os.environ, MUJOCO_GL="egl", __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"))  # no EGL
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--rig", "mujoco", "--trials", "1",
                           "--out", str(tmp_path / "run"), "--no-progress"],
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert "MUJOCO_GL='egl'" in done.stderr and "set MUJOCO_GL=osmesa" in done.stderr and "unset" not in done.stderr


def test_render_s_advice_for_an_egl_that_cannot_start_keeps_rendering_on(tmp_path):
    """For ``icarl render`` on the MuJoCo rig, turning rendering off is no
    way out: its advice names another backend only."""
    run = tmp_path / "run"
    subprocess.run([sys.executable, "-m", "icarl.cli", "train", "--trials", "1", "--out", str(run), "--no-progress"],
                   check=True, capture_output=True)
    env = dict(os.environ, MUJOCO_GL="egl", __EGL_VENDOR_LIBRARY_FILENAMES=str(tmp_path / "none.json"))  # no EGL
    done = subprocess.run([sys.executable, "-m", "icarl.cli", "render", str(run), "--rig", "mujoco", "--no-progress"],
                          env=env, cwd=tmp_path, capture_output=True, text=True)
    assert done.returncode == 2, done.stderr
    assert done.stderr.count("\n") == 1, done.stderr
    assert "MUJOCO_GL='egl'" in done.stderr and "set MUJOCO_GL=osmesa" in done.stderr
    assert "disable" not in done.stderr
