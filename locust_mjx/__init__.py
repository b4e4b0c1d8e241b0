"""locust-mjx: a locust-inspired jumping robot trained with MJX and an on-device SAC."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: offscreen EGL unless the user chose
# one or a display exists, so pictures and videos work on headless CPU and GPU machines.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"
