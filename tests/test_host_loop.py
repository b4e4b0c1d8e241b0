"""Training on the CPU MuJoCo back end (env.impl 'mujoco'): the CI smoke run through train.py,
exact resume (the envs' float64 MuJoCo state travels in the checkpoint), and which back end
the cpu presets' 'auto' picks."""

import dataclasses
import json
import subprocess
import sys

import pytest

from locust_mjx.run.algos import make_run, resolve_impl
from locust_mjx.run.config import PRESETS, TrainConfig
from locust_mjx.run.host_run import HostRun

ROOT = __import__("pathlib").Path(__file__).resolve().parents[1]


@pytest.mark.timeout(900)
def test_a_smoke_run_trains_and_resumes_exactly(tmp_path):
    """``train.py smoke --env.impl mujoco`` (8 envs): logs, evaluates in CPU MuJoCo and exports;
    the same run stopped after its first epoch and resumed ends with the same learner, bit for
    bit."""
    straight = tmp_path / "straight"
    proc = subprocess.run([sys.executable, "train.py", "smoke", "--env.impl", "mujoco",
                           "--threads", "2", "--total-env-steps", "1200", "--checkpoint-every", "1",
                           "--run-dir", str(straight), "--no-progress"],
                          cwd=ROOT, capture_output=True, text=True, timeout=900)
    assert proc.returncode == 0, proc.stderr[-3000:]
    rows = [json.loads(line) for line in (straight / "metrics.jsonl").read_text().splitlines()]
    assert [r["env_steps"] for r in rows] == [800, 1200]  # a prefill of 400, two epochs of 400
    assert rows[-1]["env_steps_per_s"] > 0 and "eval/landing_error_cm" in rows[-1]
    assert json.loads((straight / "config.json").read_text())["env"]["impl"] == "mujoco"
    assert (straight / "policy" / "policy.json").is_file()

    base = dataclasses.replace(PRESETS["smoke"][1], progress=False, checkpoint_every=1, threads=2)
    base = dataclasses.replace(base, env=dataclasses.replace(base.env, impl="mujoco"))
    stopped = tmp_path / "stopped"
    run = make_run(dataclasses.replace(base, run_dir=stopped, total_env_steps=800), "smoke")
    assert isinstance(run, HostRun)
    run.train()
    make_run(dataclasses.replace(base, resume=stopped, total_env_steps=1200), "smoke").train()
    for name in ("agent/agent.msgpack", "policy/policy.msgpack"):
        assert (stopped / name).read_bytes() == (straight / name).read_bytes(), name


def test_the_cpu_presets_train_in_cpu_mujoco_on_a_cpu_and_in_mjx_otherwise(monkeypatch):
    cpu = PRESETS["cpu"][1]
    assert cpu.env.impl == "auto" and PRESETS["cpu-walk"][1].env.impl == "auto"
    assert resolve_impl(cpu).env.impl == "mujoco"  # the tests run on a CPU
    assert resolve_impl(dataclasses.replace(cpu, algo="ppo")).env.impl == "jax"
    assert resolve_impl(PRESETS["gpu"][1]).env.impl == "jax"
    monkeypatch.setattr("jax.default_backend", lambda: "gpu")
    assert resolve_impl(cpu).env.impl == "jax"


@pytest.mark.parametrize("change, message", [
    ({"algo": "ppo"}, "off-policy learners"), ({"devices": 2}, "--devices > 1"),
    ({"threads": 0}, "threads = 0")])
def test_what_the_cpu_back_end_cannot_do_is_a_one_line_error(change, message):
    env = dataclasses.replace(PRESETS["smoke"][1].env, impl="mujoco")
    with pytest.raises(ValueError, match=message):
        TrainConfig(env=env, **change)


@pytest.mark.timeout(600)
def test_the_bench_section_trains_in_a_child_pinned_to_its_cores(tmp_path):
    out = tmp_path / "bench.json"
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.bench", "--sections", "host_train",
                           "--host-impls", "mujoco", "--host-cores", "1", "--host-preset", "smoke",
                           "--sac.repeats", "1", "--host-collect-seconds", "0.2", "--compile-cache",
                           "--json", str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    row, = json.loads(out.read_text())["host_train"]
    assert row["impl"] == "mujoco" and row["cores"] == 1 and row["cores_seen"] == 1
    assert row["envs"] == 8 and row["device"] == "cpu"
    for key in ("env_steps_per_s", "grad_steps_per_s", "collect_env_steps_per_s", "epoch_s"):
        assert row[key] > 0, key
    assert "training back end" in proc.stdout
