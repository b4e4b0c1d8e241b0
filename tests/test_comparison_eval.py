"""The comparison's final table and flip study (``python -m locust_mjx.evaluate.comparison``) on
two learners of one seed each (the smoke run's policy under two names), one task, two starts:
each run's report is eval.py's, the learners' lines add up by hand, and nothing is replaced
without --overwrite."""

import json
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from locust_mjx.evaluate import comparison

ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "smoke" / "run" / "policy"
ARGS = ["--types", "over", "--distances", "0.5", "--seeds", "2", "--first-seed", "10000"]


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    cmp_dir = tmp_path_factory.mktemp("cmp")
    algos = {}
    for algo in ("sac", "ddpg"):
        run = cmp_dir / algo / "seed0"
        shutil.copytree(POLICY, run / "policy")
        algos[algo] = {"runs": [str(run)]}
    (cmp_dir / "summary.json").write_text(json.dumps({"algos": algos}))
    final = comparison.evaluate(cmp_dir, ["over"], [0.5], 2, 10000, cmp_dir)
    return cmp_dir, final


def test_each_run_is_replayed_as_eval_py_replays_it(compared, tmp_path):
    cmp_dir, final = compared
    ours = json.loads((cmp_dir / "sac" / "seed0" / "eval" / "report_10000.json").read_text())
    proc = subprocess.run([sys.executable, "eval.py", str(POLICY), *ARGS, "--json",
                           str(tmp_path / "e.json")], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    theirs = json.loads((tmp_path / "e.json").read_text())
    for key in ("summary", "landings_over", "episodes", "physics", "noise", "hold_steps"):
        assert ours[key] == theirs[key], key


def test_the_learner_lines_add_up(compared):
    cmp_dir, final = compared
    rep = json.loads((cmp_dir / "ddpg" / "seed0" / "eval" / "report_10000.json").read_text())
    eps = rep["episodes"]
    line = final["learners"]["ddpg"]
    assert line["jumps"] == len(eps) == 2 and line["seeds"] == 1 and line["rows"] == 1
    assert line["flips"] == sum(e["flipped"] for e in eps)
    assert line["flips_per_100"] == pytest.approx(100 * line["flips"] / 2)
    lo, hi = line["flips_per_100_ci95"]
    assert 0 <= lo <= line["flips_per_100"] <= hi <= 100
    assert line["grid_mean_cm_mean"] == pytest.approx(np.mean([e["error_cm"] for e in eps]))
    assert line["grid_mean_cm_std"] == 0.0  # one seed
    assert line["max_roll_deg"] == pytest.approx(max(e["max_roll_deg"] for e in eps))
    curves = final["posture"]["ddpg"]
    assert len(curves["t_s"]) == len(curves["roll"]["median"]) == len(curves["pitch"]["high"])
    # the episodes' largest |roll| bounds the band's top at every step
    assert np.nanmax(curves["roll"]["high"]) <= line["max_roll_deg"] + 1e-6
    assert (cmp_dir / "flips.png").stat().st_size > 10_000
    table = (cmp_dir / "final.md").read_text()
    assert table.count("\n") == 4 and "| ddpg | 1 |" in table


def test_nothing_is_replaced_without_overwrite(compared):
    cmp_dir, _ = compared
    before = (cmp_dir / "final.json").read_bytes()
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.comparison", str(cmp_dir),
                           *ARGS], cwd=ROOT, capture_output=True, text=True, timeout=300)
    assert proc.returncode == 2 and "--overwrite" in proc.stderr
    assert len(proc.stderr.strip().splitlines()) == 1
    assert (cmp_dir / "final.json").read_bytes() == before
    missing = subprocess.run([sys.executable, "-m", "locust_mjx.evaluate.comparison",
                              str(cmp_dir / "nope")], cwd=ROOT, capture_output=True, text=True,
                             timeout=300)
    assert missing.returncode == 2 and "summary.json is missing" in missing.stderr
