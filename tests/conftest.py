"""The test session's setup."""

import signal

# Tests of Ctrl-C send SIGINT to this process and to the commands it starts.
# A suite started as a background job of a non-interactive shell (a CI
# runner's script) inherits SIGINT ignored, which the commands honour, as a
# user asked: take Ctrl-C back, so that they meet it as a terminal sends it.
# (The commands it starts get the default, which an exec resets a handler to.)
signal.signal(signal.SIGINT, signal.default_int_handler)

# MuJoCo picks its rendering backend as it is first imported: pick it as the
# code does for a user (sim.headless: EGL unless MUJOCO_GL is set) before any
# test file imports mujoco itself, whatever order the files run in. (A file
# that imported mujoco first left every later in-process render failing.)
import sim.headless  # noqa: E402,F401
