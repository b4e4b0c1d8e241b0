"""PPO: brax's implementation (``brax.training.agents.ppo.train``) on our env and wrappers.

brax runs its own loop, so this module only configures it and translates what comes out: its
tanh-Gaussian policy network is an MLP of the same widths and activation as
:class:`networks.Actor` with the output split the same way (mean, then scale), so its
parameters map one to one onto an ``Actor`` and its observation statistics onto a
:class:`Normalizer`. A PPO policy therefore evaluates with
:func:`locust_mjx.evaluate.mjx.greedy_episode_ends` and exports and loads in the one policy
format. (Our normaliser clips at 10 standard deviations, brax's does not: the exported policy
differs from brax's only on observations that far out.)
"""

from __future__ import annotations

import functools
from collections.abc import Callable
from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from locust_mjx.env.wrappers import wrap_for_training
from locust_mjx.learn.networks import Actor, NetworkConfig, deterministic_action
from locust_mjx.learn.normalizer import Normalizer


@dataclass(frozen=True)
class PPOConfig:
    """brax PPO's settings (the names are brax's where they exist)."""

    unroll_length: int = 16
    """env steps per unroll; the loss is computed over unrolls of this length"""
    batch_size: int = 16
    """unrolls per minibatch"""
    num_minibatches: int = 4
    """minibatches per update; batch_size * num_minibatches unrolls are collected per update
    (a multiple of loop.num_envs)"""
    num_updates_per_batch: int = 2
    """passes over the collected unrolls per update"""
    learning_rate: float = 3e-4
    """Adam step size"""
    entropy_cost: float = 1e-3
    """weight of the entropy bonus"""
    discounting: float = 0.99
    """gamma"""
    gae_lambda: float = 0.95
    """lambda of GAE"""
    clipping_epsilon: float = 0.2
    """PPO's ratio clipping"""
    reward_scaling: float = 1.0
    """rewards are multiplied by this"""
    max_grad_norm: float = 1.0
    """global-norm gradient clipping"""
    normalize_obs: bool = True
    """running mean/variance normalisation of observations (saved with the policy)"""
    num_evals: int = 10
    """points at which brax hands the parameters back (each an evaluation and a metrics row),
    after the one at step 0"""

    def __post_init__(self):
        for name in ("unroll_length", "batch_size", "num_minibatches",
                     "num_updates_per_batch", "num_evals"):
            if getattr(self, name) < 1:
                raise ValueError(f"PPOConfig.{name} = {getattr(self, name)} must be >= 1")
        for name in ("learning_rate", "max_grad_norm", "clipping_epsilon"):
            if getattr(self, name) <= 0:
                raise ValueError(f"PPOConfig.{name} = {getattr(self, name)} must be positive")
        if not 0.0 < self.discounting <= 1.0:
            raise ValueError(f"PPOConfig.discounting = {self.discounting} must lie in (0, 1]")

    def env_steps_per_update(self) -> int:
        return self.batch_size * self.num_minibatches * self.unroll_length


def check_num_envs(cfg: PPOConfig, num_envs: int) -> None:
    if (cfg.batch_size * cfg.num_minibatches) % num_envs:
        raise ValueError(f"PPOConfig: batch_size * num_minibatches = "
                         f"{cfg.batch_size * cfg.num_minibatches} must be a multiple of "
                         f"loop.num_envs = {num_envs} (brax's rule)")


@struct.dataclass
class ActorParams:
    actor: dict


@struct.dataclass
class PolicyState:
    """What evaluation and export read from an agent state: ``params.actor`` and ``normalizer``."""

    params: ActorParams
    normalizer: Normalizer


class PPOPolicy:
    """The agent side of a PPO policy: ``act`` on a :class:`PolicyState` (training is brax's)."""

    def __init__(self, net: NetworkConfig):
        self.net = net
        self.actor = Actor(net.actor_hidden, net.action_size)

    def act(self, state: PolicyState, obs, key, deterministic: bool = False):
        if deterministic:
            return deterministic_action(self.actor, state.params.actor, state.normalizer(obs))
        mean, log_std = self.actor.apply(state.params.actor, state.normalizer(obs))
        return jnp.tanh(mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape))


def policy_state(brax_params, normalize_obs: bool) -> PolicyState:
    """brax's (normaliser, policy, value) parameters as an Actor's parameters and a Normalizer."""
    norm, policy, _ = brax_params
    layers = policy["params"]
    actor = {"params": {"MLP_0": {f"Dense_{i}": layers[f"hidden_{i}"] for i in range(len(layers))}}}
    size = jnp.shape(norm.mean)[-1]
    if not normalize_obs:  # brax keeps (unused) statistics; an identity normaliser is exact
        return PolicyState(ActorParams(actor), Normalizer.create(size))
    std = jnp.asarray(norm.std, jnp.float32)
    # our normaliser divides by sqrt(var + 1e-6): this var makes that brax's std exactly
    return PolicyState(ActorParams(actor), Normalizer(jnp.asarray(norm.mean, jnp.float32),
                                                      std**2 - 1e-6, jnp.float32(1)))


def train(env, cfg: PPOConfig, net: NetworkConfig, episode_length: int, total_env_steps: int,
          seed: int, on_policy: Callable[[int, PolicyState], None],
          on_metrics: Callable[[int, dict], None] = lambda step, metrics: None, *,
          num_envs: int) -> PolicyState:
    """brax PPO for ``total_env_steps`` on ``num_envs`` envs; ``on_policy(env_steps, state)``
    sees the policy at step 0
    and at each of ``cfg.num_evals`` points, ``on_metrics(env_steps, metrics)`` brax's training
    metrics (losses, steps per second) at the same points. Returns the final policy."""
    from brax.training.agents.ppo import networks as ppo_networks
    from brax.training.agents.ppo import train as brax_ppo

    check_num_envs(cfg, num_envs)
    factory = functools.partial(ppo_networks.make_ppo_networks,
                                policy_hidden_layer_sizes=tuple(net.actor_hidden),
                                value_hidden_layer_sizes=tuple(net.critic_hidden))
    _, params, _ = brax_ppo.train(
        environment=env, num_timesteps=total_env_steps, episode_length=episode_length,
        num_envs=num_envs, unroll_length=cfg.unroll_length, batch_size=cfg.batch_size,
        num_minibatches=cfg.num_minibatches, num_updates_per_batch=cfg.num_updates_per_batch,
        learning_rate=cfg.learning_rate, entropy_cost=cfg.entropy_cost,
        discounting=cfg.discounting, gae_lambda=cfg.gae_lambda,
        clipping_epsilon=cfg.clipping_epsilon, reward_scaling=cfg.reward_scaling,
        max_grad_norm=cfg.max_grad_norm, normalize_observations=cfg.normalize_obs,
        network_factory=factory, wrap_env_fn=wrap_for_training, seed=seed,
        # our own evaluation runs in on_policy; brax still builds its evaluator, so keep it tiny
        num_evals=cfg.num_evals + 1, run_evals=False, num_eval_envs=1,
        policy_params_fn=lambda step, _, p: on_policy(int(step), policy_state(p, cfg.normalize_obs)),
        progress_fn=lambda step, m: on_metrics(int(step), {k: float(v) for k, v in m.items()}))
    return policy_state(params, cfg.normalize_obs)
