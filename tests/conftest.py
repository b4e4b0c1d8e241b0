"""Test configuration: the XLA:CPU scheduler flag and a persistent compilation cache.

Both must be in place before JAX is imported anywhere, so they live at the top of conftest.
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")
os.environ.setdefault("MPLBACKEND", "Agg")
# Tests compile many small programs and run each briefly: skipping LLVM's optimisations cuts a
# fresh smoke run's time from 3.4 to 2.0 min on the 2-core CI machine. Subprocesses inherit it.
if "--xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "")
                               + " --xla_backend_optimization_level=0").strip()

from locust_mjx.core.runtime import configure_cpu_runtime  # noqa: E402

configure_cpu_runtime()


import subprocess  # noqa: E402
import sys  # noqa: E402
from pathlib import Path  # noqa: E402

import pytest  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="session")
def smoke_run(tmp_path_factory):
    """One ``python train.py smoke`` run (CI's smoke run), shared by the tests that need a
    trained policy or a run directory."""
    run_dir = tmp_path_factory.mktemp("smoke") / "run"
    proc = subprocess.run([sys.executable, "train.py", "smoke", "--run-dir", str(run_dir),
                           "--no-progress"], cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # what a newcomer saw, for tests/test_newcomer.py
    (run_dir.parent / "train_output.txt").write_text(proc.stdout + "\n--- stderr ---\n" + proc.stderr)
    return run_dir
