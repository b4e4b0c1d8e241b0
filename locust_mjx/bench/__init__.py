"""Side-by-side benchmark, in one run on one machine: the batched MJX env, CPU MuJoCo
(``mujoco.rollout`` on one thread and on every core, and the CPU twin env), our SAC's training
throughput, brax's SAC on our env and Stable-Baselines3's SAC on the twin, compile times and
memory. Every ratio is between numbers of the same run.

    python -m locust_mjx.bench --envs 8 64 512 --json bench.json
    python -m locust_mjx.bench --sections mjx cpu --envs 1024 4096
    python -m locust_mjx.bench --skip sb3 --sac.preset cpu

docs/performance.md describes each measurement.
"""

from locust_mjx.bench.config import BenchConfig
from locust_mjx.bench.suite import main

__all__ = ["BenchConfig", "main"]
