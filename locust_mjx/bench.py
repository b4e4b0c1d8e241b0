"""Side-by-side throughput benchmark: the MJX env (batched, as training steps it) beside the CPU
MuJoCo twin, measured in one run on one machine.

    python -m locust_mjx.bench --envs 8 64 512 --json bench.json

Prints a table (env steps/s, physics steps/s, compile time, and the ratio to the CPU twin) and
optionally writes it as JSON. An env step is one control step (``control_dt``, 10 physics steps
by default); the MJX env runs with the training wrappers (time limit, fresh-task auto-reset).
"""

from __future__ import annotations

import json
import os
import platform
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import numpy as np
import tyro

from locust_mjx.config import EnvConfig
from locust_mjx.cpu_env import CpuLocustEnv
from locust_mjx.env import LocustEnv
from locust_mjx.runtime import configure_cpu_runtime
from locust_mjx.wrappers import wrap_for_training


@dataclass
class BenchConfig:
    envs: list[int] = field(default_factory=lambda: [8, 64, 512])
    """batch sizes of the MJX env"""
    steps: int = 20
    """control steps per timed call (one jitted scan)"""
    repeats: int = 3
    """timed calls per batch size (after the compiling one); the best is reported"""
    cpu_seconds: float = 5.0
    """how long to step the CPU twin"""
    json: Path | None = None
    """write the results here"""


def mjx_rate(env: LocustEnv, n_envs: int, steps: int, repeats: int) -> dict:
    wrapped = wrap_for_training(env, episode_length=env.cfg.episode_steps())

    @jax.jit
    def rollout(state, key):
        def body(carry, k):
            action = 0.3 * jax.random.uniform(k, (n_envs, env.action_size), minval=-1, maxval=1)
            return wrapped.step(carry, action), ()

        state, _ = jax.lax.scan(body, state, jax.random.split(key, steps))
        return state

    t0 = time.perf_counter()
    state = jax.jit(wrapped.reset)(jax.random.split(jax.random.PRNGKey(0), n_envs))
    state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(1)))
    compile_s = time.perf_counter() - t0
    best = np.inf
    for i in range(repeats):
        t0 = time.perf_counter()
        state = jax.block_until_ready(rollout(state, jax.random.PRNGKey(2 + i)))
        best = min(best, time.perf_counter() - t0)
    assert np.all(np.isfinite(np.asarray(state.obs)))
    rate = n_envs * steps / best
    return {"envs": n_envs, "env_steps_per_s": rate, "physics_steps_per_s": rate * env.n_substeps,
            "first_call_s": compile_s}


def cpu_twin_rate(seconds: float) -> dict:
    twin = CpuLocustEnv(EnvConfig())
    rng = np.random.default_rng(0)
    twin.reset(jax.random.PRNGKey(0))
    n, t0 = 0, time.perf_counter()
    while time.perf_counter() - t0 < seconds:
        _, _, terminated, truncated, _ = twin.step(0.3 * rng.uniform(-1, 1, twin.model.nu))
        n += 1
        if terminated or truncated:
            twin.reset(jax.random.PRNGKey(n))
    rate = n / (time.perf_counter() - t0)
    return {"env_steps_per_s": rate, "physics_steps_per_s": rate * twin.n_substeps}


def cpu_name() -> str:
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                return f"{line.split(':', 1)[1].strip()} x {os.cpu_count()}"
    except OSError:
        pass
    return f"{platform.processor() or platform.machine()} x {os.cpu_count()}"


def main(cfg: BenchConfig) -> dict:
    env = LocustEnv(EnvConfig())
    device = jax.devices()[0]
    result = {"device": f"{device.platform}: {device.device_kind}", "cpu": cpu_name(),
              "jax": jax.__version__, "cpu_twin": cpu_twin_rate(cfg.cpu_seconds),
              "mjx": [mjx_rate(env, n, cfg.steps, cfg.repeats) for n in cfg.envs]}
    twin = result["cpu_twin"]["env_steps_per_s"]
    print(f"device {result['device']}, CPU {result['cpu']}, jax {result['jax']}")
    print(f"CPU MuJoCo twin (1 thread): {twin:10.0f} env steps/s "
          f"({result['cpu_twin']['physics_steps_per_s']:.0f} physics steps/s)")
    print(f"{'envs':>7} {'env steps/s':>12} {'physics/s':>12} {'x twin':>8} {'1st call s':>10}")
    for row in result["mjx"]:
        print(f"{row['envs']:>7} {row['env_steps_per_s']:>12.0f} {row['physics_steps_per_s']:>12.0f} "
              f"{row['env_steps_per_s'] / twin:>8.2f} {row['first_call_s']:>10.1f}")
    if cfg.json:
        cfg.json.write_text(json.dumps(result, indent=2))
    return result


if __name__ == "__main__":
    configure_cpu_runtime()
    main(tyro.cli(BenchConfig))
