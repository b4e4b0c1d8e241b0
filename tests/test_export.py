"""The ONNX export of a policy (python -m locust_mjx.learn.export): onnxruntime gives the JAX policy's
actions on 1,000 observations recorded from CPU MuJoCo episodes."""

import subprocess
import sys
from pathlib import Path

import jax
import numpy as np
import pytest

from locust_mjx.env.cpu_env import CpuLocustEnv
from locust_mjx.env.tasks import FixedTask
from locust_mjx.evaluate.evaluation import env_config_of
from locust_mjx.learn.policy import Policy

ort = pytest.importorskip("onnxruntime")
ROOT = Path(__file__).resolve().parents[1]
POLICY = ROOT / "results" / "gpu_fast_c51_s1_h200" / "policy"  # the shipped policy
# float32 on both sides, the same operations in another order (XLA fuses and reorders the sums
# of the 256-wide layers): a pre-tanh mean of size ~5 summed from 256 products carries ~1e-5 of
# rounding, and tanh's slope is at most 1; measured 5.3e-6 at most on these observations
# (1.6e-5 for results/gpu_hold20_300m/policy-best).
# 1e-4 is 0.005% of the action range [-1, 1], far below a motor's resolution
ATOL = 1e-4


def recorded_observations(policy, n=1000):
    """Observations of the policy's own jumps over the grid's types and distances."""
    twin, obs_seen = CpuLocustEnv(env_config_of(policy)), []
    tasks = [FixedTask(k, d, obstacle_x=0.3 if k == "up" else 0.2)
             for k in ("over", "down", "up") for d in (0.4, 0.7)]
    seed = 0
    while len(obs_seen) < n:
        obs = twin.reset(jax.random.PRNGKey(seed), tasks[seed % len(tasks)].to_task())
        for _ in range(twin.cfg.episode_steps()):
            obs_seen.append(obs)
            obs, _, terminated, truncated, _ = twin.step(policy(obs))
            if terminated or truncated:
                break
        seed += 1
    return np.array(obs_seen[:n], np.float32)


def test_onnx_actions_match_the_jax_policy(tmp_path):
    out = tmp_path / "policy.onnx"
    # the short name (python -m locust_mjx.export); the overwrite refusal below goes through the
    # module that does the work
    proc = subprocess.run([sys.executable, "-m", "locust_mjx.export", str(POLICY), "--onnx",
                           str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:]
    import onnx

    props = {p.key: p.value for p in onnx.load(out).metadata_props}
    assert props == {"locust_mjx_policy_format": "locust-mjx-policy/1"}  # fixes the obs layout
    policy = Policy(POLICY)
    obs = recorded_observations(policy)
    session = ort.InferenceSession(str(out), providers=["CPUExecutionProvider"])
    onnx_actions = session.run(["action"], {"obs": obs})[0]
    jax_actions = policy(obs)
    assert onnx_actions.shape == (1000, 9)
    assert np.max(np.abs(onnx_actions - jax_actions)) < ATOL
    assert np.std(jax_actions) > 0.1  # real, varied actions, not a constant
    again = subprocess.run([sys.executable, "-m", "locust_mjx.learn.export", str(POLICY), "--onnx",
                            str(out)], cwd=ROOT, capture_output=True, text=True, timeout=600)
    assert again.returncode == 2 and "--overwrite" in again.stderr
