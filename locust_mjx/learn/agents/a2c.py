"""A2C: synchronous advantage actor-critic on rollouts of every env (:mod:`locust_mjx.learn.onpolicy`).

The actor is SAC's tanh-squashed Gaussian (:class:`networks.Actor`), so an A2C policy exports
and loads like any other; the critic is a V network. Advantages are GAE(lambda) over each
rollout: a termination stops bootstrapping, a time limit (truncation) bootstraps from the true
last observation, and either cuts the recursion, since the next row belongs to a new episode.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
from flax import struct

from locust_mjx.learn.agents.common import apply_gradients, check_fields, clipped_adam, pmean
from locust_mjx.learn.networks import Actor, NetworkConfig, VNet, deterministic_action
from locust_mjx.learn.normalizer import Normalizer


@dataclass(frozen=True)
class A2CConfig:
    """Hyper-parameters of the update."""

    discount: float = 0.99
    """gamma"""
    gae_lambda: float = 0.95
    """lambda of GAE (1: Monte-Carlo returns bootstrapped at the rollout's end, 0: one-step TD)"""
    actor_lr: float = 3e-4
    """Adam step size of the actor"""
    critic_lr: float = 1e-3
    """Adam step size of V"""
    entropy_cost: float = 1e-3
    """weight of the entropy bonus (of the Gaussian before tanh) in the actor loss"""
    normalize_advantage: bool = True
    """scale the rollout's advantages to zero mean and unit variance"""
    reward_scale: float = 1.0
    """rewards are multiplied by this in the returns"""
    max_grad_norm: float = 1.0
    """global-norm gradient clipping of each network"""
    normalize_obs: bool = True
    """running mean/variance normalisation of observations (saved with the policy)"""

    def __post_init__(self):
        check_fields(self, unit=("discount",), closed_unit=("gae_lambda",), positive=(
            "actor_lr", "critic_lr", "max_grad_norm"), nonnegative=("entropy_cost",))


@struct.dataclass
class Rollout:
    """Every env's steps of one rollout; leaves have leading axes (steps, envs)."""

    obs: jax.Array
    pre_action: jax.Array  # the Gaussian sample before tanh (the log-probability is of this)
    reward: jax.Array
    next_obs: jax.Array  # the true next observation, before an auto-reset replaced it
    terminated: jax.Array  # 1: a true end, no bootstrapping
    done: jax.Array  # 1: the episode ended here (terminated or truncated)


@struct.dataclass
class A2CParams:
    actor: dict
    v: dict


@struct.dataclass
class A2CState:
    params: A2CParams
    opt: dict  # optimiser state per network: actor, v
    normalizer: Normalizer
    grad_steps: jax.Array


def gaussian_log_prob(mean, log_std, x):
    """Log-density of a diagonal Gaussian, summed over the last axis. The tanh correction of
    the squashed action is left out: it does not depend on the parameters."""
    z = (x - mean) * jnp.exp(-log_std)
    return jnp.sum(-0.5 * z**2 - log_std - 0.5 * jnp.log(2 * jnp.pi), axis=-1)


def gae(delta, discount_lambda, done):
    """A_t = delta_t + gamma * lambda * (1 - done_t) * A_{t+1}, over axis 0, A_T = 0."""
    def body(next_adv, x):
        d, cut = x
        adv = d + discount_lambda * (1.0 - cut) * next_adv
        return adv, adv

    return jax.lax.scan(body, jnp.zeros_like(delta[0]), (delta, done), reverse=True)[1]


class A2C:
    """The networks, optimisers and update of one configuration (not a pytree: closed over)."""

    def __init__(self, net: NetworkConfig, cfg: A2CConfig, axis_name: str | None = None):
        self.net, self.cfg, self.axis_name = net, cfg, axis_name
        self.actor = Actor(net.actor_hidden, net.action_size)
        self.v = VNet(net.critic_hidden)
        self.tx = {"actor": clipped_adam(cfg.actor_lr, cfg.max_grad_norm),
                   "v": clipped_adam(cfg.critic_lr, cfg.max_grad_norm)}

    def init(self, key) -> A2CState:
        obs = jnp.zeros((1, self.net.obs_size))
        k_a, k_v = jax.random.split(key)
        params = A2CParams(actor=self.actor.init(k_a, obs), v=self.v.init(k_v, obs))
        opt = {"actor": self.tx["actor"].init(params.actor), "v": self.tx["v"].init(params.v)}
        return A2CState(params, opt, Normalizer.create(self.net.obs_size), jnp.int32(0))

    def sample(self, state: A2CState, obs, key):
        """A training action and the pre-tanh sample it came from."""
        mean, log_std = self.actor.apply(state.params.actor, state.normalizer(obs))
        pre = mean + jnp.exp(log_std) * jax.random.normal(key, mean.shape)
        return jnp.tanh(pre), pre

    def act(self, state: A2CState, obs, key, deterministic: bool = False):
        if deterministic:
            return deterministic_action(self.actor, state.params.actor, state.normalizer(obs))
        return self.sample(state, obs, key)[0]

    # --- losses: pure functions of parameters and a (normalised) rollout ------------------------
    def advantages(self, v_params, ro: Rollout):
        """GAE advantages and the value targets (advantage + V), both without gradient."""
        v = self.v.apply(v_params, ro.obs)
        v_next = self.v.apply(v_params, ro.next_obs)
        delta = (self.cfg.reward_scale * ro.reward
                 + self.cfg.discount * (1.0 - ro.terminated) * v_next - v)
        adv = gae(delta, self.cfg.discount * self.cfg.gae_lambda, ro.done)
        return jax.lax.stop_gradient(adv), jax.lax.stop_gradient(adv + v)

    def v_loss(self, v_params, ro: Rollout, returns):
        return 0.5 * jnp.mean((self.v.apply(v_params, ro.obs) - returns) ** 2)

    def actor_loss(self, actor_params, ro: Rollout, adv):
        mean, log_std = self.actor.apply(actor_params, ro.obs)
        logp = gaussian_log_prob(mean, log_std, ro.pre_action)
        entropy = jnp.mean(jnp.sum(log_std + 0.5 * jnp.log(2 * jnp.pi * jnp.e), axis=-1))
        return -jnp.mean(logp * adv) - self.cfg.entropy_cost * entropy, entropy

    # --- the update ------------------------------------------------------------------------------
    def update(self, state: A2CState, rollout: Rollout, key) -> tuple[A2CState, dict]:
        """One gradient step of the actor and of V on a raw rollout. ``key`` is unused (the
        update is deterministic); it keeps the agent contract's signature."""
        del key
        norm = state.normalizer
        ro = rollout.replace(obs=norm(rollout.obs), next_obs=norm(rollout.next_obs))
        p, opt = state.params, dict(state.opt)
        adv, returns = self.advantages(p.v, ro)
        if self.cfg.normalize_advantage:
            mean, var = pmean((jnp.mean(adv), jnp.mean(adv**2)), self.axis_name)
            adv = (adv - mean) / jnp.sqrt(jnp.maximum(var - mean**2, 0.0) + 1e-8)
        v_loss, g = jax.value_and_grad(self.v_loss)(p.v, ro, returns)
        v, opt["v"] = apply_gradients(self.tx["v"], p.v, opt["v"], g, self.axis_name)
        (a_loss, entropy), g = jax.value_and_grad(self.actor_loss, has_aux=True)(p.actor, ro, adv)
        actor, opt["actor"] = apply_gradients(self.tx["actor"], p.actor, opt["actor"], g,
                                               self.axis_name)
        metrics = {"loss/v": v_loss, "loss/actor": a_loss, "entropy": entropy,
                   "value_target": jnp.mean(returns)}
        return (state.replace(params=A2CParams(actor=actor, v=v), opt=opt,
                              grad_steps=state.grad_steps + 1), pmean(metrics, self.axis_name))
