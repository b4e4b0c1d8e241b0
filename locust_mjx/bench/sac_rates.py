"""(c) our SAC's training throughput through :class:`locust_mjx.learn.training.Trainer`, and (e) the
compile time of its init, prefill and epoch.

Each jitted function is compiled ahead of time (``lower().compile()``), so compile time and run
time are separate numbers; an untimed epoch runs before the timed ones.
"""

from __future__ import annotations

import dataclasses

import jax

from locust_mjx.bench.common import aot_compile, best_seconds, cache_hits
from locust_mjx.bench.config import SacBench
from locust_mjx.env.config import PhysicsRanges
from locust_mjx.env.locust_env import LocustEnv
from locust_mjx.learn.agents.sac import SAC
from locust_mjx.learn.networks import NetworkConfig
from locust_mjx.learn.training import Trainer
from locust_mjx.run.config import PRESETS, TrainConfig

LOOP_FIELDS = ("num_envs", "steps_per_epoch", "updates_per_step", "prefill_steps", "replay_capacity")


def resolve(cfg: SacBench) -> TrainConfig:
    """The preset with the benchmark's overrides."""
    if cfg.preset not in PRESETS:
        raise ValueError(f"unknown preset {cfg.preset!r}; one of {sorted(PRESETS)}")
    base = PRESETS[cfg.preset][1]
    loop = dataclasses.replace(base.loop, **{k: getattr(cfg, k) for k in LOOP_FIELDS
                                             if getattr(cfg, k) is not None})
    sac = base.sac if cfg.batch_size is None else dataclasses.replace(base.sac, batch_size=cfg.batch_size)
    hidden = {} if cfg.hidden is None else {"actor_hidden": cfg.hidden, "critic_hidden": cfg.hidden}
    # the model as compiled, whatever the preset randomises in training: like for like with
    # the benchmark's earlier rows, which were all measured so
    env = dataclasses.replace(base.env, physics=PhysicsRanges())
    return dataclasses.replace(base, env=env, loop=loop, sac=sac, **hidden)


def make_trainer(train: TrainConfig) -> Trainer:
    env = LocustEnv(train.env)
    net = NetworkConfig(env.observation_size, env.action_size, train.actor_hidden, train.critic_hidden)
    return Trainer(env, train.env.episode_steps(), SAC(net, train.sac), train.loop)


def sac_section(train: TrainConfig, repeats: int) -> dict:
    trainer, loop = make_trainer(train), train.loop
    key = jax.random.PRNGKey(0)
    hits = cache_hits()
    init, init_s = aot_compile(trainer.init, key)
    carry = init(key)
    prefill, prefill_s = aot_compile(trainer.prefill, carry)
    carry = prefill(carry)
    epoch, epoch_s = aot_compile(trainer.epoch, carry)
    hits = cache_hits() - hits
    holder = {"carry": epoch(carry)[0]}  # untimed first epoch
    jax.block_until_ready(holder["carry"])

    def call():
        holder["carry"], metrics = epoch(holder["carry"])
        return metrics

    best = best_seconds(call, repeats)
    return {"preset": train_name(train), "num_envs": loop.num_envs,
            "steps_per_epoch": loop.steps_per_epoch, "updates_per_step": loop.updates_per_step,
            "batch_size": train.sac.batch_size, "hidden": list(train.critic_hidden),
            "epoch_s": best, "env_steps_per_s": loop.num_envs * loop.steps_per_epoch / best,
            "grad_steps_per_s": loop.steps_per_epoch * loop.updates_per_step / best,
            "init_compile_s": init_s, "prefill_compile_s": prefill_s, "epoch_compile_s": epoch_s,
            # of the three: how many the persistent compilation cache gave (--compile-cache)
            "compile_cache_hits": hits}


def train_name(train: TrainConfig) -> str:
    for name, (_, preset) in PRESETS.items():
        if preset == train:
            return name
    return "custom"
