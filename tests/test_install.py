"""A regular (not editable) ``pip install .`` into a fresh virtual environment loads the robot:
a smoke run and an eval of the shipped policy, from outside the source tree.

The fresh environment sees this one's packages through a ``.pth`` file (jax and the rest are
not downloaded again; ``--system-site-packages`` would show the base interpreter's, not this
virtual environment's), and the scripts run with ``python -P``, so that the repository is not
on ``sys.path``: ``locust_mjx`` and its MJCF come from the installed copy or not at all.
"""

import importlib.metadata
import json
import os
import shutil
import site
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.run.config import SMOKE

ROOT = Path(__file__).resolve().parents[1]
SHIPPED = ROOT / "results" / "gpu_fast_c51_s1_h200" / "policy"
# what setuptools reads to build the package (setup.py maps xml/ onto locust_mjx._xml)
BUILD_INPUTS = ("pyproject.toml", "setup.py", "README.md", "locust_mjx", "xml")
# one epoch after the prefill: the smoke run's programs (shared with tests/test_train.py's
# through the compilation cache) at a fraction of its steps
ONE_EPOCH = SMOKE.loop.num_envs * (SMOKE.loop.prefill_steps + SMOKE.loop.steps_per_epoch)


def wheel_capable_setuptools() -> bool:
    """setuptools 70.1 and later build wheels without the ``wheel`` package, as an install
    without build isolation (nothing downloaded) needs."""
    try:
        major, minor = (int(x) for x in importlib.metadata.version("setuptools").split(".")[:2])
    except importlib.metadata.PackageNotFoundError:
        return False
    return (major, minor) >= (70, 1)


def run(cmd, cwd: Path, timeout: int = 600) -> subprocess.CompletedProcess:
    env = {k: v for k, v in os.environ.items() if k != "PYTHONPATH"}
    proc = subprocess.run([str(c) for c in cmd], cwd=cwd, env=env, capture_output=True,
                          text=True, timeout=timeout)
    assert proc.returncode == 0, f"{cmd}\n{proc.stdout[-2000:]}\n{proc.stderr[-3000:]}"
    return proc


def fresh_install(tmp: Path) -> Path:
    """The python of a new virtual environment holding ``pip install .`` of a copy of the
    source (so that the build's own files stay out of the checkout)."""
    src = tmp / "src"
    src.mkdir()
    for name in BUILD_INPUTS:
        if (ROOT / name).is_dir():
            shutil.copytree(ROOT / name, src / name,
                            ignore=shutil.ignore_patterns("__pycache__", "*.egg-info"))
        else:
            shutil.copy2(ROOT / name, src / name)
    run([sys.executable, "-m", "venv", "--without-pip", tmp / "venv"], cwd=tmp)
    python = tmp / "venv" / ("Scripts/python.exe" if os.name == "nt" else "bin/python")
    purelib = run([python, "-c", "import sysconfig; print(sysconfig.get_path('purelib'))"],
                  cwd=tmp).stdout.strip()
    Path(purelib, "_outer_env.pth").write_text("\n".join(site.getsitepackages()) + "\n")
    run([sys.executable, "-m", "pip", "--python", python, "install", "-q", "--no-deps",
         "--no-build-isolation", "--no-index", src], cwd=tmp)
    return python


@pytest.mark.timeout(900)
@pytest.mark.skipif(not wheel_capable_setuptools(),
                    reason="needs setuptools >= 70.1 here: pip install -e '.[dev]'")
def test_a_regular_install_trains_and_evaluates_outside_the_source_tree(tmp_path):
    python = fresh_install(tmp_path)
    venv = python.parents[1]
    where = run([python, "-P", "-c", "import locust_mjx.constants as C; print(C.__file__); "
                 "print(C.XML_DIR)"], cwd=tmp_path).stdout.split()
    assert all(Path(p).is_relative_to(venv) for p in where), where
    run([python, "-P", ROOT / "train.py", "smoke", "--run-dir", tmp_path / "run", "--no-progress",
         "--total-env-steps", ONE_EPOCH], cwd=tmp_path)
    assert (tmp_path / "run" / "policy" / "policy.msgpack").is_file()
    run([python, "-P", ROOT / "eval.py", SHIPPED, "--seeds", "1", "--json", tmp_path / "eval.json"],
        cwd=tmp_path)
    episodes = json.loads((tmp_path / "eval.json").read_text())["episodes"]
    assert len(episodes) == 1 and episodes[0]["task"]["kind"] == "over"
