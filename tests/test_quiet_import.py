"""Importing the package prints nothing where the optional warp-lang is absent (mujoco-mjx would
print two 'Failed to import' lines on every command)."""

import importlib.util
import subprocess
import sys

import pytest


@pytest.mark.skipif(importlib.util.find_spec("warp") is not None, reason="warp-lang is installed")
def test_no_warp_import_message():
    proc = subprocess.run([sys.executable, "-c", "import locust_mjx.env.locust_env, locust_mjx.env.cpu_env"],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert "Failed to import" not in proc.stdout + proc.stderr
    # and mujoco-mjx does print them on its own: the test would see a regression
    bare = subprocess.run([sys.executable, "-c", "import mujoco.mjx"], capture_output=True,
                          text=True, timeout=300)
    assert "Failed to import warp" in bare.stdout
