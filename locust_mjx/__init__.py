"""locust-mjx: a locust-inspired jumping robot trained with MJX and an on-device SAC."""

import os

# MuJoCo picks its OpenGL backend when it is first imported: offscreen EGL unless the user chose
# one or a display exists, so pictures and videos work on headless CPU and GPU machines.
if "MUJOCO_GL" not in os.environ and not os.environ.get("DISPLAY"):
    os.environ["MUJOCO_GL"] = "egl"

__version__ = "0.1.0"


def _import_mjx_quietly() -> None:
    """Import mujoco.mjx once, without the two lines it prints where warp-lang is not installed
    ("Failed to import warp: ...", "Failed to import mujoco_warp: ..."): Warp is an optional
    back end (the ``warp`` extra), and its absence is no error. Anything else it prints passes."""
    import contextlib
    import importlib.util
    import io

    if importlib.util.find_spec("warp") is not None:
        return
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        import mujoco.mjx  # noqa: F401
    rest = [line for line in out.getvalue().splitlines()
            if not line.startswith(("Failed to import warp:", "Failed to import mujoco_warp:"))]
    if rest:
        print("\n".join(rest))


_import_mjx_quietly()
