"""locust-mjx: a locust-inspired jumping robot trained with MJX and an on-device SAC.

The subpackages, each importing only those before it (tests/test_layers.py checks it):

- :mod:`locust_mjx.constants`: every path and MJCF name, in one place;
- :mod:`locust_mjx.core`: serialisation, runtime settings, compatibility, command-line help;
- :mod:`locust_mjx.robot`: the robot apart from any task;
- :mod:`locust_mjx.env`: the jumping environment in MJX and CPU MuJoCo;
- :mod:`locust_mjx.learn`: networks, learners, training loops, exported policies;
- :mod:`locust_mjx.evaluate`: measuring a policy (eval.py);
- :mod:`locust_mjx.run`: training runs (train.py) and the tools that work on them;
- :mod:`locust_mjx.bench`: the side-by-side benchmark.
"""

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
