"""tools/remote_train.sh, the real script at the smoke preset's size on the CPU: a chunk of
training, a second chunk that resumes it, the run's small files packed where asked; and the
refusals, each before any work (docs/training.md, "Training in time-limited chunks")."""

import json
import os
import subprocess
import sys
import tarfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
# the smoke preset's epochs (8 envs x 50 steps after 50 of prefill), so that the chunks load the
# smoke run's compiled programs from the persistent cache
ONE_EPOCH, TWO_EPOCHS = 8 * (50 + 50), 8 * (50 + 2 * 50)


def remote_train(*args, timeout=60):
    return subprocess.run(["bash", str(ROOT / "tools" / "remote_train.sh"), *map(str, args)],
                          cwd=ROOT, capture_output=True, text=True, timeout=timeout,
                          env={**os.environ, "PYTHON": sys.executable})


def members(tarball: Path) -> set[str]:
    with tarfile.open(tarball) as t:
        return {name.split("/")[0] for name in t.getnames()}


@pytest.mark.timeout(900)
def test_two_chunks_train_resume_and_pack_the_small_files(tmp_path):
    run_dir, first, second = tmp_path / "run", tmp_path / "out" / "a.tgz", tmp_path / "out" / "b.tgz"
    proc = remote_train(run_dir, 5, first, "smoke", "--total-env-steps", ONE_EPOCH,
                        "--checkpoint-every", 1, "--no-progress", timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    assert f"into {first}" in proc.stdout
    packed = members(first)
    assert {"policy", "policy-best", "agent", "metrics.jsonl", "config.json", "train.log.tail",
            "card.txt"} <= packed
    assert "checkpoints" not in packed and "tb" not in packed  # the large files stay
    assert (run_dir / "train.log").is_file()

    proc = remote_train(run_dir, 5, second, "--total-env-steps", TWO_EPOCHS, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    with tarfile.open(second) as t:
        rows = [json.loads(line) for line in t.extractfile("metrics.jsonl").read().splitlines()]
    assert rows[0]["env_steps"] <= ONE_EPOCH and rows[-1]["env_steps"] >= TWO_EPOCHS
    # both chunks' output is in the run's log, each under a line that names its command
    heads = [line for line in (run_dir / "train.log").read_text().splitlines()
             if line.startswith("== remote_train.sh ")]
    assert len(heads) == 2 and f"--resume {run_dir}" in heads[1], heads


def test_refusals_name_what_is_wrong_before_any_work(tmp_path):
    usage = remote_train(tmp_path / "run", 5)
    assert usage.returncode == 2 and "usage: bash tools/remote_train.sh" in usage.stderr
    minutes = remote_train(tmp_path / "run", "five", tmp_path / "a.tgz")
    assert minutes.returncode == 2 and "MINUTES must be a number, not 'five'" in minutes.stderr
    (tmp_path / "wheels").mkdir()
    wheels = remote_train("--wheels", tmp_path / "wheels", tmp_path / "run", 5, tmp_path / "a.tgz")
    assert wheels.returncode == 2 and f"no *.whl in {tmp_path / 'wheels'}" in wheels.stderr
    assert not (tmp_path / "run").exists() and not (tmp_path / "a.tgz").exists()
