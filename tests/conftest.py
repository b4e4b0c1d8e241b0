"""Test configuration: the XLA:CPU scheduler flag and a persistent compilation cache.

Both must be in place before JAX is imported anywhere, so they live at the top of conftest.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")

from locust_mjx.runtime import configure_cpu_runtime  # noqa: E402

configure_cpu_runtime()
