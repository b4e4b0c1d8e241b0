"""tools/compile_ahead_bench.py: the timings it reads off a metrics log (checked on a hand-made
log), the train.py arguments it passes, and its one-line errors."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

from locust_mjx.run.config import PRESETS

ROOT = Path(__file__).resolve().parents[1]
_spec = importlib.util.spec_from_file_location("compile_ahead_bench",
                                               ROOT / "tools" / "compile_ahead_bench.py")
bench = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(bench)


def test_the_timings_of_a_hand_made_log(tmp_path):
    # epochs end at 30, 40, 50 (the evaluation at epoch 3), 75, 85 s: steady epochs of 10 s, the
    # epoch after the evaluation 25 s, so the evaluation held training up 15 s
    log = tmp_path / "metrics.jsonl"
    log.write_text("".join(json.dumps({"epoch": i + 1, "wall_s": w}) + "\n"
                           for i, w in enumerate((30.0, 40.0, 50.0, 75.0, 85.0))))
    assert bench.timings(log, eval_every=3) == {
        "first_epoch_s": 30.0, "first_evaluation_hold_s": 15.0, "last_epoch_s": 85.0}


def test_the_runs_train_the_epochs_asked_for():
    args = bench.train_args("smoke", 3, 2)
    cfg = PRESETS["smoke"][1]
    steps = int(args[args.index("--total-env-steps") + 1])
    # as train.py counts them: the prefill's steps, then whole epochs
    assert (steps - cfg.loop.num_envs * cfg.loop.prefill_steps) == 3 * cfg.env_steps_per_epoch()
    assert args[args.index("--checkpoint-every") + 1] == "0"


@pytest.mark.parametrize("argv, message", [
    (["--epochs", "3", "--eval-every", "3"], "--eval-every 3 must be at least 1 and below"),
    (["--json", "EXISTS"], "exists: give a new file"),
])
def test_bad_arguments_get_one_line(tmp_path, argv, message):
    (tmp_path / "EXISTS").write_text("mine")
    proc = subprocess.run([sys.executable, str(ROOT / "tools" / "compile_ahead_bench.py"), *argv],
                          cwd=tmp_path, capture_output=True, text=True)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr
    assert (tmp_path / "EXISTS").read_text() == "mine"


def test_the_performance_docs_table_is_the_benchmarks_json():
    data = json.loads((ROOT / "docs" / "bench" / "cpu_compile_ahead.json").read_text())
    off, on = data["mean"]["off"], data["mean"]["on"]
    docs = (ROOT / "docs" / "performance.md").read_text()
    for label, key in (("first epoch ends", "first_epoch_s"), ("last epoch ends", "last_epoch_s")):
        assert (f"| {label} | {off[key]:.1f} s | {on[key]:.1f} s | "
                f"{off[key] / on[key]:.2f} |") in docs
    assert (f"| the first evaluation holds training up | {off['first_evaluation_hold_s']:.1f} s "
            f"| {on['first_evaluation_hold_s']:.1f} s | |") in docs
    assert data["args"]["preset"] == "smoke" and [r["mode"] for r in data["runs"]] == ["off", "on"]
