"""The env and our SAC's training under each MJX back end (``EnvConfig.impl``): what the physics
ratio of :mod:`locust_mjx.bench.backend` buys end to end.

Per implementation, in one process: the env's control steps/s with the training wrappers
(:func:`locust_mjx.bench.env_rates.mjx_row`) and our SAC's training epoch
(:func:`locust_mjx.bench.sac_rates.sac_section`), both at the ``--sac`` preset's size, with
their compile times. A back end other than the first (the reference of the ratios) that fails,
e.g. Warp without warp-lang, is a row that says why.
"""

from __future__ import annotations

import dataclasses

from locust_mjx.bench.common import impl_rows
from locust_mjx.bench.env_rates import mjx_row
from locust_mjx.bench.sac_rates import sac_section
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.run.config import TrainConfig


def impl_row(train: TrainConfig, impl: str, env_steps: int, repeats: int, sac_repeats: int) -> dict:
    # the model as compiled (sac_rates.resolve), on both back ends alike
    train = dataclasses.replace(train, env=dataclasses.replace(train.env, impl=impl))
    env = mjx_row(LocustEnv(train.env), train.loop.num_envs, env_steps, repeats)
    sac = sac_section(train, sac_repeats)
    return {"impl": impl, "envs": train.loop.num_envs,
            "env_steps_per_s": env["env_steps_per_s"],
            "physics_steps_per_s": env["physics_steps_per_s"],
            "step_compile_s": env["step_compile_s"],
            "train_env_steps_per_s": sac["env_steps_per_s"],
            "grad_steps_per_s": sac["grad_steps_per_s"], "epoch_s": sac["epoch_s"],
            "epoch_compile_s": sac["epoch_compile_s"],
            "train_compile_cache_hits": sac["compile_cache_hits"]}


def print_row(r: dict) -> None:
    print(f"  backend_train {r['impl']:<6} " + (f"failed: {r['failed']}" if "failed" in r else
          f"env {r['env_steps_per_s']:>12,.0f} steps/s, training {r['train_env_steps_per_s']:>10,.0f} "
          f"env steps/s, epoch compile {r['epoch_compile_s']:.1f} s"), flush=True)


def backend_train_section(train: TrainConfig, impls: list[str], env_steps: int, repeats: int,
                          sac_repeats: int) -> list[dict]:
    return impl_rows(impls, lambda impl: impl_row(train, impl, env_steps, repeats, sac_repeats),
                     print_row, {"env_speed_vs_first": "env_steps_per_s",
                                 "train_speed_vs_first": "train_env_steps_per_s"})
