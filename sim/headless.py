"""Import first in any module that may load dm_control or render: choose
MuJoCo's headless EGL backend unless the user picked one (``MUJOCO_GL``),
since dm_control and ``mujoco.Renderer`` read it when first imported."""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
