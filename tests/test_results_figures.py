"""tools/results_figures.py eval-table on the shipped evaluation: its closing line gives the rows
at the target and the mean landing error over the rows that docs/results.md reports for it."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def test_eval_table_closes_with_rows_and_mean_error():
    proc = subprocess.run([sys.executable, "tools/results_figures.py", "eval-table",
                           "results/gpu_hold20_300m/eval/eval.json"],
                          cwd=ROOT, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr[-2000:]
    last = proc.stdout.strip().splitlines()[-1]
    # docs/results.md: "10 of 12 rows", "1.39 cm over the grid"
    assert last == "10 of 12 rows at the target, 1.39 cm mean landing error over the rows"
