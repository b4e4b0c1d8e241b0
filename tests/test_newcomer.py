"""The README's newcomer commands, as a newcomer runs them (the install is CI's own): the smoke
run, an eval of the shipped policy on one row, and what they print: no traceback, no spurious
warning, and the words a user needs to go on."""

import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
NOISE = ("Traceback", "Failed to import", "Metadata file does not exist")


def test_the_smoke_run_says_where_it_writes_and_what_it_does(smoke_run):
    out = (smoke_run.parent / "train_output.txt").read_text()
    assert not any(n in out for n in NOISE), [n for n in NOISE if n in out]
    assert f"run directory: {smoke_run}" in out.splitlines()[0]  # at the start, not only the end
    assert "compiling the training programs" in out
    assert f"exported policy: {smoke_run / 'policy'}" in out


def test_eval_of_the_shipped_policy_on_one_row_prints_the_table_and_its_files(tmp_path):
    out = tmp_path / "eval.json"
    proc = subprocess.run([sys.executable, "eval.py", "results/gpu_fast_c51_s1_h200/policy",
                           "--types", "over", "--distances", "0.5", "--seeds", "2",
                           "--json", str(out)], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    text = proc.stdout + proc.stderr
    assert not any(n in text for n in NOISE), [n for n in NOISE if n in text]
    head = proc.stdout.splitlines()[0]
    for column in ("mean error", "95% interval", "max error", "at target"):
        assert column in head, column
    assert f"wrote every episode and the summary: {out}" in proc.stdout


def test_the_readme_notebook_command_runs_quietly(tmp_path):
    readme = (ROOT / "README.md").read_text()
    assert "papermill --cwd notebooks notebooks/jumps.ipynb runs/jumps.ipynb" in readme
    out = tmp_path / "jumps.ipynb"
    proc = subprocess.run([sys.executable, "-m", "papermill", "--cwd", "notebooks",
                           "notebooks/jumps.ipynb", str(out), "-p", "eval_dir",
                           "../results/smoke/eval"], cwd=ROOT, capture_output=True, text=True,
                          timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    assert out.is_file() and "Failed to import" not in out.read_text()
    assert not any(n in proc.stdout + proc.stderr for n in NOISE)
