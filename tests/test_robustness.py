"""The robustness grid (python -m locust_mjx.evaluate.robustness) at a tiny size, and its conditions."""

import json
import subprocess
import sys
from pathlib import Path

import pytest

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


def test_comparison_by_hand_and_its_refusal():
    def row(err, at, flips, kind="over"):
        return {"mean_error_cm": err, "at_target": at, "flips": flips, "type": kind,
                "distance_m": 0.5}

    a = {"nominal": [row(1.0, True, 0), row(3.0, False, 2)], "friction 0.5": [row(10.0, False, 5)] * 2}
    b = {"nominal": [row(2.0, False, 0)] * 2, "friction 0.5": [row(4.0, True, 1)] * 2}
    table = robustness.comparison_markdown({"A": a, "B": b})
    assert "| nominal | 2.00 cm, 1 / 2, 2 flips | 2.00 cm, 0 / 2, 0 flips |" in table
    assert "| friction 0.5 | 10.00 cm, 0 / 2, 10 flips | 4.00 cm, 2 / 2, 2 flips |" in table
    assert table.endswith("Cells that miss the target: A: 3 of 4; B: 2 of 4.")
    with pytest.raises(ValueError, match="different conditions"):
        robustness.comparison_markdown({"A": a, "C": {"nominal": a["nominal"]}})
    other_rows = {cond: [row(1.0, True, 0, "up")] * 2 for cond in a}
    with pytest.raises(ValueError, match="different rows"):
        robustness.comparison_markdown({"A": a, "D": other_rows})


def test_docs_show_the_comparison_of_the_shipped_files():
    runs = {"shipped before (gpu_hold20_300m)": "gpu_hold20_300m", "gpu_dr_340m": "gpu_dr_340m",
            "gpu_fast_h100": "gpu_fast_h100", "gpu_fast_landing_h100": "gpu_fast_landing_h100",
            "gpu_fast_c51_h100": "gpu_fast_c51_h100", "gpu_fast_c51_s1_h200": "gpu_fast_c51_s1_h200",
            "gpu_fast_c51_trac10_h100": "gpu_fast_c51_trac10_h100"}
    named = {name: json.loads((ROOT / "results" / run / "robustness" / "robustness.json")
                              .read_text())["conditions"] for name, run in runs.items()}
    assert robustness.comparison_markdown(named) in (ROOT / "docs" / "robustness.md").read_text()
    for run in ("gpu_dr_340m", "gpu_fast_h100", "gpu_fast_landing_h100", "gpu_fast_c51_h100",
                "gpu_fast_c51_s1_h200", "gpu_fast_c51_trac10_h100"):
        table = (ROOT / "results" / run / "robustness" / "robustness.md").read_text().strip()
        assert table in (ROOT / "results" / run / "README.md").read_text(), run
    proc = subprocess.run([sys.executable, "tools/robustness_compare.py", "x=nope.json"], cwd=ROOT,
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "nope.json" in proc.stderr


@pytest.mark.timeout(600)
@pytest.mark.parametrize("run", ("gpu_dr_340m", "gpu_fast_landing_h100"))
def test_a_shipped_grid_is_its_policys(run, tmp_path):
    """The nominal over-50 cm row of a randomised run's robustness.json, replayed afresh by
    eval.py on its 10 starts: the grid belongs to the policy beside it."""
    report = json.loads((ROOT / "results" / run / "robustness" / "robustness.json").read_text())
    assert report["policy"] == f"results/{run}/policy"
    (row,) = [r for r in report["conditions"]["nominal"]
              if (r["type"], r["distance_m"]) == ("over", 0.5)]
    first, last = report["seeds"]
    out = tmp_path / "eval.json"
    proc = subprocess.run([sys.executable, "eval.py", report["policy"], "--types", "over",
                           "--distances", "0.5", "--first-seed", str(first), "--seeds",
                           str(last - first + 1), "--json", str(out)],
                          cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    (fresh,) = json.loads(out.read_text())["summary"]
    assert fresh["mean_error_cm"] == pytest.approx(row["mean_error_cm"], abs=0.5)
    assert fresh["flips"] == row["flips"]
