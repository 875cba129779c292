"""Rigs in simulation: the kinematic rig and the MuJoCo rig."""

import sim.headless  # noqa: F401  (MUJOCO_GL=egl unless set, before anyone imports mujoco)
