"""The two shared loops, as learner entries build them, and their epoch sizes."""

from __future__ import annotations

from locust_mjx.learn.onpolicy import OnPolicyTrainer
from locust_mjx.learn.training import Trainer


def off_policy_trainer(env, episode_steps: int, agent, cfg, devices, settings: str = "sac"):
    """The replay loop (sac, jca-star, ddpg), data-parallel over ``devices``; ``settings`` the
    TrainConfig field of the agent's settings."""
    return Trainer(env, episode_steps, agent, cfg.loop, devices=devices, settings=settings)


def off_policy_env_steps(cfg) -> int:
    return cfg.loop.num_envs * cfg.loop.steps_per_epoch


def off_policy_grad_steps(cfg) -> int:
    return cfg.loop.steps_per_epoch * cfg.loop.updates_per_step


def on_policy_trainer(env, episode_steps: int, agent, cfg, devices):
    """The rollout loop (a2c), on one device."""
    return OnPolicyTrainer(env, episode_steps, agent, cfg.onpolicy, cfg.loop.num_envs)


def on_policy_env_steps(cfg) -> int:
    return cfg.loop.num_envs * cfg.onpolicy.unroll_length * cfg.onpolicy.rollouts_per_epoch


def on_policy_grad_steps(cfg) -> int:
    return cfg.onpolicy.rollouts_per_epoch
