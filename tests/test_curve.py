"""python -m locust_mjx.run.curve: a run's wall-clock snapshots replayed in CPU MuJoCo."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "gpu_hold20_300m" / "policy-best"


def curve(*args):
    return subprocess.run([sys.executable, "-m", "locust_mjx.run.curve", *map(str, args)], cwd=ROOT,
                          capture_output=True, text=True, timeout=600)


def test_each_snapshot_is_a_point_in_time_order(tmp_path):
    run = tmp_path / "run"
    for name in ("00120.0-2000", "00060.5-1000"):
        shutil.copytree(POLICY, run / "policy-time" / name)
    proc = curve(run, "--types", "over", "--distances", "0.5", "--seeds", "1", "--out",
                 tmp_path / "c")
    assert proc.returncode == 0, proc.stderr[-3000:]
    points = json.loads((tmp_path / "c" / "curve.json").read_text())["points"]
    assert [(p["wall_s"], p["env_steps"]) for p in points] == [(60.5, 1000), (120.0, 2000)]
    # the same policy twice: the same episode, measured on the first reporting seed
    assert points[0]["mean_error_cm"] == points[1]["mean_error_cm"]
    assert points[0]["rows"][0]["episodes"] == 1
    assert (tmp_path / "c" / "curve.png").stat().st_size > 10_000


def test_a_run_without_snapshots_is_named(tmp_path):
    proc = curve(tmp_path, "--out", tmp_path / "c")
    assert proc.returncode == 2 and "--snapshot-every-s" in proc.stderr
    assert "Traceback" not in proc.stderr
