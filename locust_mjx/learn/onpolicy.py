"""The on-policy training loop (A2C): one jitted epoch = ``lax.scan`` over rollouts, each a
``lax.scan`` of ``unroll_length`` vectorised env steps followed by one update on the whole
rollout. Python is re-entered once per epoch; the metrics are the off-policy loop's
(:func:`training.summarize`: ``episode/return``, ``episode/distance``, ...).

The trainer offers what :class:`run.Run` calls on :class:`training.Trainer` (``init``,
``prefill``, ``epoch``, ``to_saved``/``from_saved``, ``n_devices``), so a run directory,
evaluation, checkpoints and the policy export work the same way. One device only.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

import jax
import jax.numpy as jnp
from flax import struct

from locust_mjx.env.wrappers import wrap_for_training
from locust_mjx.learn.agents.a2c import A2C, Rollout
from locust_mjx.learn.training import LoopBase, summarize


@dataclass(frozen=True)
class OnPolicyConfig:
    """How on-policy experience is gathered (the envs: ``loop.num_envs``)."""

    unroll_length: int = 16
    """vectorised env steps per rollout (the n of the n-step returns)"""
    rollouts_per_epoch: int = 4
    """rollouts (each followed by one update) per jitted epoch"""

    def __post_init__(self):
        for name in ("unroll_length", "rollouts_per_epoch"):
            if getattr(self, name) < 1:
                raise ValueError(f"OnPolicyConfig.{name} = {getattr(self, name)} must be >= 1")


@struct.dataclass
class OnPolicyCarry:
    """Everything a run needs to continue exactly: the unit of checkpointing."""

    agent: Any
    env_state: Any
    key: jax.Array
    env_steps: jax.Array  # transitions collected so far


class OnPolicyTrainer(LoopBase):  # one device (LoopBase.n_devices): no sharded on-policy loop

    def __init__(self, env, episode_length: int, agent: A2C, cfg: OnPolicyConfig, num_envs: int):
        if num_envs < 1:
            raise ValueError(f"OnPolicyTrainer: num_envs = {num_envs} must be >= 1")
        self.env = wrap_for_training(env, episode_length)
        self.agent, self.cfg, self.num_envs = agent, cfg, num_envs
        self.init = jax.jit(self._init)
        self.epoch = jax.jit(self._epoch, donate_argnums=0)

    def _init(self, key) -> OnPolicyCarry:
        k_agent, k_env, k_run = jax.random.split(key, 3)
        env_state = self.env.reset(jax.random.split(k_env, self.num_envs))
        return OnPolicyCarry(self.agent.init(k_agent), env_state, k_run, jnp.int32(0))

    # nothing to prefill: kept so that Run drives this trainer like the other
    def prefill(self, carry: OnPolicyCarry) -> OnPolicyCarry:
        return carry

    def _step(self, carry: OnPolicyCarry, _):
        key, k_act = jax.random.split(carry.key)
        state = carry.env_state
        action, pre = self.agent.sample(carry.agent, state.obs, k_act)
        nstate = self.env.step(state, action)
        trunc = nstate.info["truncation"]
        row = Rollout(obs=state.obs, pre_action=pre, reward=nstate.reward,
                      next_obs=nstate.info["last_obs"], terminated=nstate.done * (1.0 - trunc),
                      done=nstate.done)
        stats = {"done": nstate.done, "return": nstate.info["episode_metrics"]["sum_reward"],
                 "reward": nstate.reward}
        for name in ("distance", "flipped", "settled"):
            if name in nstate.metrics:
                stats[name] = nstate.metrics[name]
        carry = carry.replace(env_state=nstate, key=key,
                              env_steps=carry.env_steps + self.num_envs)
        return carry, (row, stats)

    def _rollout_and_update(self, carry: OnPolicyCarry, _):
        carry, (rollout, stats) = jax.lax.scan(self._step, carry, None,
                                               length=self.cfg.unroll_length)
        agent = carry.agent
        if self.agent.cfg.normalize_obs:
            agent = agent.replace(normalizer=agent.normalizer.update(
                rollout.obs.reshape(-1, rollout.obs.shape[-1])))
        key, k_update = jax.random.split(carry.key)
        agent, losses = self.agent.update(agent, rollout, k_update)
        return carry.replace(agent=agent, key=key), (stats, losses)

    def _epoch(self, carry: OnPolicyCarry):
        carry, (stats, losses) = jax.lax.scan(self._rollout_and_update, carry, None,
                                              length=self.cfg.rollouts_per_epoch)
        return carry, summarize(stats, losses)
