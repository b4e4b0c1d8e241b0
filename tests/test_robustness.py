"""The robustness grid (python -m locust_mjx.evaluate.robustness) at a tiny size, and its conditions."""

import json
import subprocess
import sys
from pathlib import Path

from locust_mjx.env.config import PhysicsRanges
from locust_mjx.evaluate import robustness

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "gpu_hold20_300m" / "policy-best"


def test_conditions_set_one_factor_at_each_end():
    conds = robustness.conditions()
    assert conds[0].physics() == PhysicsRanges()
    assert len(conds) == 1 + 2 * 5 + 1  # nominal, two ends of five factors, latency 1
    for cond in conds[1:]:
        changed = {f for f in PhysicsRanges.__dataclass_fields__
                   if getattr(cond.physics(), f) != getattr(PhysicsRanges(), f)}
        assert changed == {cond.factor}
        assert getattr(cond.physics(), cond.factor) == (cond.value, cond.value)


def test_the_grid_writes_its_table_plot_and_json(tmp_path):
    out = tmp_path / "rob"
    args = [sys.executable, "-m", "locust_mjx.evaluate.robustness", str(POLICY), "--types", "over",
            "--distances", "0.5", "--seeds", "1", "--out", str(out)]
    proc = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    report = json.loads((out / "robustness.json").read_text())
    names = [c.name for c in robustness.conditions()]
    assert list(report["conditions"]) == names
    table = (out / "robustness.md").read_text()
    assert all(f"| {name} |" in table for name in names) and "cells miss the target" in table
    assert (out / "robustness.png").stat().st_size > 10_000
    # the nominal cell is eval.py's own episode
    again = subprocess.run(args, cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--overwrite" in again.stderr
    ev = tmp_path / "eval.json"
    subprocess.run([sys.executable, "eval.py", str(POLICY), "--types", "over", "--distances",
                    "0.5", "--seeds", "1", "--first-seed", "10000", "--json", str(ev)], cwd=ROOT,
                   check=True, capture_output=True, timeout=600)
    nominal = report["conditions"]["nominal"][0]["mean_error_cm"]
    assert nominal == json.loads(ev.read_text())["summary"][0]["mean_error_cm"]
