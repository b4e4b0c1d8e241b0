"""Test configuration: the XLA:CPU scheduler flag and a persistent compilation cache.

Both must be in place before JAX is imported anywhere, so they live at the top of conftest.
"""

import os

from locust_mjx.runtime import configure_cpu_runtime

configure_cpu_runtime()
os.environ.setdefault("MPLBACKEND", "Agg")
