"""Data-parallel training on 4 virtual CPU devices (issue: scale-out).

The device count must be set before JAX starts, so the checks run in their own processes:
tests/multidevice_checks.py for the algorithmic checks, and train.py itself end to end.
"""

import json
import os
import subprocess
import sys

import numpy as np
import pytest
from conftest import ROOT

FOUR_DEVICES = {**os.environ, "XLA_FLAGS": (os.environ.get("XLA_FLAGS", "")
                                            + " --xla_force_host_platform_device_count=4").strip()}


@pytest.fixture(scope="module")
def checks(tmp_path_factory):
    out = tmp_path_factory.mktemp("multidevice")
    proc = subprocess.run([sys.executable, "tests/multidevice_checks.py", str(out)], cwd=ROOT,
                          env=FOUR_DEVICES, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    return json.loads(proc.stdout.strip().splitlines()[-1])


@pytest.mark.timeout(900)
def test_sharded_update_equals_the_single_device_update_on_the_same_global_batch(checks):
    assert checks["devices"] == 4
    # parameters move by ~1e-3 in three Adam steps; 4 x 8 rows and 1 x 32 rows agree to float
    # rounding, because gradients are averaged and every shard gets its rows of the same noise
    assert checks["update_moved"] > 1e-4
    assert checks["update_max_diff"] < 1e-5
    assert checks["normalizer_max_diff"] < 1e-5


def test_replay_shards_fill_the_single_device_ring_slots(checks):
    # 20 prefill steps x 16 envs = 320 transitions, one ring of 20000 split 4 x 5000; in the
    # single-device order they occupy exactly slots 0..319, as one ring's inserts would
    assert checks["replay_shards"] == [5000] * 4
    assert checks["prefill_size"] == 320 and checks["canonical_rows_used"] == [0, 319]


def test_sharded_run_learns_the_point_mass(checks):
    learned, best = np.array(checks["learned"]), np.array(checks["optimal"])
    assert np.all(np.array(checks["final_distance"]) < 0.05), checks["final_distance"]
    # standing still from x = -1 returns -30; the optimum is -10.5 (25 epochs, half the
    # single-device test's budget, hence a looser margin than its 15%)
    assert np.all(learned >= 1.25 * best - 0.4), (learned, best)
    assert checks["epoch_metrics_finite"]


def test_a_checkpoint_from_four_devices_resumes_on_two_and_on_one(checks):
    for n in (2, 1):
        assert checks[f"resume_on_{n}_max_diff"] == 0.0  # replay and parameters, exactly
        assert checks[f"resume_on_{n}_env_steps"] == 320 + 26 * 16 * 20
        assert np.isfinite(checks[f"resume_on_{n}_loss_q"])


def test_train_py_refuses_more_devices_than_there_are(tmp_path):
    # (train.py --devices 2 then --resume --devices 1 was run by hand, docs/scaling.md: the
    # sharded MJX epoch alone compiles for minutes on CI's 2 cores, too long for every push)
    too_many = subprocess.run([sys.executable, "train.py", "smoke", "--devices", "8", "--run-dir",
                               str(tmp_path / "x"), "--no-progress"], cwd=ROOT, env=FOUR_DEVICES,
                              capture_output=True, text=True, timeout=300)
    assert too_many.returncode != 0 and "--devices 8: this runtime has 4" in too_many.stderr
