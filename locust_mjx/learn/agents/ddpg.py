"""DDPG: a deterministic tanh actor and one Q critic, both with Polyak-averaged target networks;
exploration adds Gaussian noise to the actor's action.

The actor is :class:`networks.Actor` with its log-std half unused: its deterministic action,
tanh of the mean, is what exported policies compute, so a DDPG policy exports and loads in the
one policy format (:mod:`locust_mjx.learn.policy`). It plugs into :class:`training.Trainer` like SAC
(the contract is in :mod:`agents.common`); built with ``axis_name`` the update runs
data-parallel inside ``shard_map``.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from locust_mjx.learn.agents.common import apply_gradients, check_fields, clipped_adam, pmean
from locust_mjx.learn.networks import Actor, NetworkConfig, QNet, deterministic_action
from locust_mjx.learn.normalizer import Normalizer
from locust_mjx.learn.replay import Transition


@dataclass(frozen=True)
class DDPGConfig:
    """Hyper-parameters of the update and of exploration."""

    discount: float = 0.99
    """gamma (0: a myopic learner, which the Chain probe's test shows failing)"""
    tau: float = 0.005
    """Polyak rate of the target actor and target Q"""
    actor_lr: float = 3e-4
    """Adam step size of the actor"""
    critic_lr: float = 3e-4
    """Adam step size of Q"""
    exploration_noise: float = 0.1
    """standard deviation of the Gaussian noise added to training actions (then clipped to
    [-1, 1])"""
    reward_scale: float = 1.0
    """rewards are multiplied by this in the Q target"""
    batch_size: int = 256
    """transitions per gradient step"""
    max_grad_norm: float = 10.0
    """global-norm gradient clipping of each network"""
    normalize_obs: bool = True
    """running mean/variance normalisation of observations (saved with the policy)"""

    def __post_init__(self):
        check_fields(self, unit=("tau",), closed_unit=("discount",), positive=(
            "actor_lr", "critic_lr", "batch_size", "max_grad_norm"),
            nonnegative=("exploration_noise",))


@struct.dataclass
class DDPGParams:
    actor: dict
    q: dict
    actor_target: dict
    q_target: dict


@struct.dataclass
class DDPGState:
    params: DDPGParams
    opt: dict  # optimiser state per network: actor, q
    normalizer: Normalizer
    grad_steps: jax.Array


class DDPG:
    """The networks, optimisers and update of one configuration (not a pytree: closed over)."""

    def __init__(self, net: NetworkConfig, cfg: DDPGConfig, axis_name: str | None = None):
        self.net, self.cfg, self.axis_name = net, cfg, axis_name
        self.actor = Actor(net.actor_hidden, net.action_size)
        self.q = QNet(net.critic_hidden)
        self.tx = {"actor": clipped_adam(cfg.actor_lr, cfg.max_grad_norm),
                   "q": clipped_adam(cfg.critic_lr, cfg.max_grad_norm)}

    def init(self, key) -> DDPGState:
        obs = jnp.zeros((1, self.net.obs_size))
        act = jnp.zeros((1, self.net.action_size))
        k_a, k_q = jax.random.split(key)
        actor, q = self.actor.init(k_a, obs), self.q.init(k_q, obs, act)
        params = DDPGParams(actor=actor, q=q, actor_target=actor, q_target=q)
        opt = {"actor": self.tx["actor"].init(actor), "q": self.tx["q"].init(q)}
        return DDPGState(params, opt, Normalizer.create(self.net.obs_size), jnp.int32(0))

    def policy(self, actor_params, obs):
        """The deterministic action of (normalised) observations."""
        return deterministic_action(self.actor, actor_params, obs)

    # --- losses: pure functions of parameters and a (normalised) batch ---------------------------
    def q_loss(self, q_params, params: DDPGParams, batch: Transition):
        next_action = self.policy(params.actor_target, batch.next_obs)
        q_next = self.q.apply(params.q_target, batch.next_obs, next_action)
        # an n-step batch (LoopConfig.n_step > 1) brings its own discount ** steps
        discount = self.cfg.discount if batch.discount is None else batch.discount
        target = jax.lax.stop_gradient(self.cfg.reward_scale * batch.reward
                                       + discount * (1.0 - batch.terminated) * q_next)
        return 0.5 * jnp.mean((self.q.apply(q_params, batch.obs, batch.action) - target) ** 2)

    def actor_loss(self, actor_params, params: DDPGParams, batch: Transition):
        return -jnp.mean(self.q.apply(params.q, batch.obs, self.policy(actor_params, batch.obs)))

    # --- the update ------------------------------------------------------------------------------
    def update(self, state: DDPGState, batch: Transition, key) -> tuple[DDPGState, dict]:
        """One gradient step of Q, then of the actor on the new Q, then both targets. ``key`` is
        unused (the update is deterministic); it is part of the agent contract."""
        del key
        norm = state.normalizer
        batch = batch.replace(obs=norm(batch.obs), next_obs=norm(batch.next_obs))
        p, opt = state.params, dict(state.opt)
        q_loss, g = jax.value_and_grad(self.q_loss)(p.q, p, batch)
        q, opt["q"] = apply_gradients(self.tx["q"], p.q, opt["q"], g, self.axis_name)
        a_loss, g = jax.value_and_grad(self.actor_loss)(p.actor, p.replace(q=q), batch)
        actor, opt["actor"] = apply_gradients(self.tx["actor"], p.actor, opt["actor"], g,
                                               self.axis_name)
        params = DDPGParams(actor=actor, q=q,
                            actor_target=optax.incremental_update(actor, p.actor_target, self.cfg.tau),
                            q_target=optax.incremental_update(q, p.q_target, self.cfg.tau))
        metrics = {"loss/q": q_loss, "loss/actor": a_loss}
        return (state.replace(params=params, opt=opt, grad_steps=state.grad_steps + 1),
                pmean(metrics, self.axis_name))

    def act(self, state: DDPGState, obs, key, deterministic: bool = False):
        action = self.policy(state.params.actor, state.normalizer(obs))
        if deterministic:
            return action
        noise = self.cfg.exploration_noise * jax.random.normal(key, action.shape)
        return jnp.clip(action + noise, -1.0, 1.0)
