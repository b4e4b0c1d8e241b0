"""The jumping control algorithm (JCA): Soft Actor-Critic with twin Q networks, a V network with
a target V network, and entropy regularisation with a learned temperature.

Losses are pure functions of (params, batch, key); :func:`update` applies one gradient step to
every network through the one helper :func:`agents.common.apply_gradients`; built with
``axis_name`` the same update runs data-parallel inside ``shard_map``. ``distributional``
makes the critics categorical (C51-style, off by default): ``SAC``'s section "the categorical
critic" says how.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import jax
import jax.numpy as jnp
import optax
from flax import struct

from locust_mjx.learn.agents.common import apply_gradients, check_fields, clipped_adam, pmean
from locust_mjx.learn.networks import Actor, NetworkConfig, TwinQ, VNet, deterministic_action, sample_action
from locust_mjx.learn.normalizer import Normalizer
from locust_mjx.learn.replay import Transition


@dataclass(frozen=True)
class SACConfig:
    """Hyper-parameters of the update."""

    discount: float = 0.99
    """gamma (0: a myopic learner, which the Chain probe's test shows failing)"""
    tau: float = 0.005
    """Polyak rate of the target V network (used when hard_update_every is 0; 0 freezes the
    target at its initialisation, which the Chain probe's test shows failing)"""
    hard_update_every: int = 0
    """copy V into the target V every this many gradient steps instead of Polyak (0: off)"""
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    alpha_lr: float = 3e-4
    init_alpha: float = 0.1
    """initial temperature"""
    learn_alpha: bool = True
    """learn the temperature toward the target entropy; False keeps init_alpha"""
    target_entropy: float | None = None
    """target policy entropy; None: -action_size"""
    reward_scale: float = 1.0
    batch_size: int = 256
    max_grad_norm: float = 10.0
    normalize_obs: bool = True
    """running mean/variance normalisation of observations (saved with the policy)"""
    critic_layer_norm: bool = False
    """a LayerNorm after each hidden layer of the Q and V networks (:class:`networks.MLP`);
    the actor, and so the exported policy's format, is unchanged. A learner snapshot made with
    the other setting cannot be warm-started from"""
    ema_decay: float = 0.0
    """keep an exponential moving average of the actor's parameters, ``ema <- ema_decay * ema +
    (1 - ema_decay) * actor`` after every actor step (from the initial actor), and evaluate and
    export it instead of the actor itself; the actor that explores and learns is unchanged.
    0: off (no average is kept); must be < 1. A learner snapshot warm-starts only a run with
    the average kept as its own was (on or off)"""
    distributional: bool = False
    """a categorical (C51-style) critic: the twin Q and the V network (so the target V too)
    output logits over ``num_atoms`` atoms evenly spaced on [v_min, v_max] and learn by
    cross-entropy to a target distribution projected onto those atoms; a Q's value is its
    distribution's mean, which the actor and the temperature use as before. Off: the scalar
    critics of every earlier run. A learner snapshot made with the other setting (or another
    num_atoms) cannot be warm-started from"""
    num_atoms: int = 101
    """atoms of the categorical critic (with distributional; >= 2). A value is resolved to
    about the spacing (v_max - v_min) / (num_atoms - 1)"""
    v_min: float = -100.0
    """lowest atom (with distributional): the most negative soft value the critics may meet, in
    reward units times reward_scale. A target beyond either end is moved onto that end, so the
    range must hold every discounted return (about the extreme per-step reward / (1 - discount)
    plus terminal terms) and the entropy bonus (about alpha * action_size per step, over the same
    horizon); wider costs resolution. The jumping task at discount 0.99: per step tracking in
    [0, 1] less penalties, settling +50, a flip -20, so returns lie in about [-40, 150]; the
    defaults leave a margin for the entropy term"""
    v_max: float = 200.0
    """highest atom (with distributional): the largest soft value the critics may meet; see
    v_min"""

    def __post_init__(self):
        check_fields(self, closed_unit=("discount", "tau"), positive=(
            "actor_lr", "critic_lr", "alpha_lr", "init_alpha", "batch_size", "max_grad_norm"))
        if not 0.0 <= self.ema_decay < 1.0:
            raise ValueError(f"SACConfig.ema_decay = {self.ema_decay} must lie in [0, 1)")
        if self.num_atoms < 2:
            raise ValueError(f"SACConfig.num_atoms = {self.num_atoms} must be >= 2")
        for name in ("v_min", "v_max"):
            if not math.isfinite(getattr(self, name)):
                raise ValueError(f"SACConfig.{name} = {getattr(self, name)} must be finite")
        if not self.v_min < self.v_max:
            raise ValueError(f"SACConfig.v_min = {self.v_min} must be below v_max = {self.v_max}")


def categorical_projection(locations, probs, v_min: float, v_max: float, num_atoms: int):
    """The distribution over ``num_atoms`` atoms evenly spaced on [v_min, v_max] nearest to the
    masses ``probs[..., j]`` at ``locations[..., j]`` (the C51 projection): each mass is moved
    into [v_min, v_max], then split between the two atoms beside it in proportion to its
    nearness to each, one on an atom going to it whole. Mass is conserved, and so is the mean
    of the masses once moved into the range. Returns shape (..., num_atoms)."""
    support = jnp.linspace(v_min, v_max, num_atoms)
    delta = (v_max - v_min) / (num_atoms - 1)
    loc = jnp.clip(locations, v_min, v_max)
    # A triangle of half-width delta around each atom gives both neighbours' shares at once and
    # needs neither a scatter nor the floor == ceil special case of an index-based split. The
    # (..., atoms, atoms) weights feed straight into the sum, which XLA fuses with them.
    weight = jnp.clip(1.0 - jnp.abs(loc[..., None, :] - support[:, None]) / delta, 0.0, 1.0)
    return jnp.sum(weight * probs[..., None, :], axis=-1)


def cross_entropy(logits, target):
    """Mean over the batch of ``-sum target log softmax(logits)``, summed over any axes between
    the batch and the atoms (the twin heads)."""
    ce = -jnp.sum(target * jax.nn.log_softmax(logits), axis=-1)
    return jnp.mean(jnp.sum(ce.reshape(ce.shape[0], -1), axis=-1))


@struct.dataclass
class SACParams:
    actor: dict
    q: dict
    v: dict
    v_target: dict
    log_alpha: jax.Array


@struct.dataclass
class SACParamsEMA(SACParams):
    """SACParams with the moving average of the actor (SACConfig.ema_decay > 0). A subclass,
    not an optional field, so that without it states, checkpoints and learner snapshots keep
    exactly their earlier layout."""

    actor_ema: dict


@struct.dataclass
class SACState:
    params: SACParams
    opt: dict  # optimiser state per network: actor, q, v, alpha
    normalizer: Normalizer
    grad_steps: jax.Array


class SAC:
    """The networks, optimisers and update of one configuration (not a pytree: closed over)."""

    def __init__(self, net: NetworkConfig, cfg: SACConfig, axis_name: str | None = None):
        self.net, self.cfg, self.axis_name = net, cfg, axis_name
        self.actor = Actor(net.actor_hidden, net.action_size)
        atoms = cfg.num_atoms if cfg.distributional else None
        self.q = TwinQ(net.critic_hidden, cfg.critic_layer_norm, atoms)
        self.v = VNet(net.critic_hidden, cfg.critic_layer_norm, atoms)
        self.tx = {"actor": clipped_adam(cfg.actor_lr, cfg.max_grad_norm),
                   "q": clipped_adam(cfg.critic_lr, cfg.max_grad_norm),
                   "v": clipped_adam(cfg.critic_lr, cfg.max_grad_norm),
                   "alpha": optax.adam(cfg.alpha_lr)}
        self.target_entropy = (-float(net.action_size) if cfg.target_entropy is None
                               else cfg.target_entropy)

    def init(self, key) -> SACState:
        obs = jnp.zeros((1, self.net.obs_size))
        act = jnp.zeros((1, self.net.action_size))
        k_a, k_q, k_v = jax.random.split(key, 3)
        v, actor = self.v.init(k_v, obs), self.actor.init(k_a, obs)
        nets = {"actor": actor, "q": self.q.init(k_q, obs, act), "v": v, "v_target": v,
                "log_alpha": jnp.log(jnp.float32(self.cfg.init_alpha))}
        params = (SACParamsEMA(**nets, actor_ema=actor) if self.cfg.ema_decay > 0
                  else SACParams(**nets))
        opt = {"actor": self.tx["actor"].init(params.actor), "q": self.tx["q"].init(params.q),
               "v": self.tx["v"].init(params.v), "alpha": self.tx["alpha"].init(params.log_alpha)}
        return SACState(params, opt, Normalizer.create(self.net.obs_size), jnp.int32(0))

    # --- losses: pure functions of parameters, a (normalised) batch and a key ------------------
    def v_loss(self, v_params, batch: Transition, soft_q):
        """V regresses on the soft value ``min Q(s, a) - alpha log pi(a|s)`` at an action drawn
        from the policy: the actor loss's own draw (``actor_loss``'s aux), which spares a second
        actor and twin-Q forward pass per update. With the categorical critic ``soft_q`` is that
        soft value's distribution, which V learns by cross-entropy."""
        target = jax.lax.stop_gradient(soft_q)
        if self.cfg.distributional:
            return cross_entropy(self.v.apply(v_params, batch.obs), target)
        return 0.5 * jnp.mean((self.v.apply(v_params, batch.obs) - target) ** 2)

    def q_loss(self, q_params, params: SACParams, batch: Transition):
        """Twin Q regress on ``r + discount (1 - terminated) V_target(s')``; an n-step batch
        (LoopConfig.n_step > 1) brings its discounted reward sum and its own ``discount**m``.
        With the categorical critic each head's logits learn by cross-entropy the distribution
        of that target (:meth:`q_target_probs`)."""
        if self.cfg.distributional:
            target = jax.lax.stop_gradient(self.q_target_probs(params, batch))
            return cross_entropy(self.q.apply(q_params, batch.obs, batch.action),
                                 target[:, None, :])
        v_next = self.v.apply(params.v_target, batch.next_obs)
        discount = self.cfg.discount if batch.discount is None else batch.discount
        target = jax.lax.stop_gradient(self.cfg.reward_scale * batch.reward
                                       + discount * (1.0 - batch.terminated) * v_next)
        q = self.q.apply(q_params, batch.obs, batch.action)
        return 0.5 * jnp.mean(jnp.sum((q - target[:, None]) ** 2, axis=-1))

    def actor_loss(self, actor_params, params: SACParams, batch: Transition, key):
        """The policy loss, with aux (log pi, soft value) at the sampled actions; with the
        categorical critic the Q values are the heads' means and the soft value of the aux is
        a distribution (:meth:`soft_value_probs`)."""
        mean, log_std = self.actor.apply(actor_params, batch.obs)
        action, logp = sample_action(mean, log_std, key, self.axis_name)
        if self.cfg.distributional:
            probs = jax.nn.softmax(self.q.apply(params.q, batch.obs, action))
            q_heads = probs @ self.support
            soft_q = jnp.min(q_heads, axis=-1) - jnp.exp(params.log_alpha) * logp
            return -jnp.mean(soft_q), (logp, self.soft_value_probs(probs, q_heads, logp,
                                                                   params.log_alpha))
        q = jnp.min(self.q.apply(params.q, batch.obs, action), axis=-1)
        soft_q = q - jnp.exp(params.log_alpha) * logp
        return -jnp.mean(soft_q), (logp, soft_q)

    # --- the categorical critic (SACConfig.distributional) ---------------------------------------
    # V is categorical too, on the same atoms, and the target V stays its Polyak (or hard) copy.
    # A scalar V would collapse the return's distribution to its mean at every bootstrap: Q's
    # target would be a single mass at r + gamma V_target(s'), so the critic would learn only how
    # one-step targets spread over the replay (a classification-style regression of the mean),
    # not the return's distribution. With V categorical every target is the projection of a
    # shifted and scaled support: Q's is r + gamma z under V_target(s')'s probabilities, as C51
    # bootstraps from its target network, and V's is z - alpha log pi(a|s) under the twin head
    # with the lower mean at the actor's draw (the min of two distributions is none, so the
    # clipped double Q picks by the means, which is the scalar path's min). The actor and the
    # temperature see only means, so their losses keep their form.
    @property
    def support(self):
        """The atoms' values, shape (num_atoms,)."""
        return jnp.linspace(self.cfg.v_min, self.cfg.v_max, self.cfg.num_atoms)

    def project(self, locations, probs):
        return categorical_projection(locations, probs, self.cfg.v_min, self.cfg.v_max,
                                      self.cfg.num_atoms)

    def q_target_probs(self, params: SACParams, batch: Transition):
        """The distribution of ``reward_scale r + discount (1 - terminated) Z`` with Z distributed
        as V_target(s'), projected onto the atoms; shape (batch, num_atoms). A terminal row (or a
        discount of 0) is a single mass at its reward."""
        next_probs = jax.nn.softmax(self.v.apply(params.v_target, batch.next_obs))
        discount = self.cfg.discount if batch.discount is None else batch.discount
        scale = discount * (1.0 - batch.terminated)
        locations = (self.cfg.reward_scale * batch.reward[:, None]
                     + scale[:, None] * self.support[None, :])
        return self.project(locations, next_probs)

    def soft_value_probs(self, q_probs, q_heads, logp, log_alpha):
        """V's target: the distribution of ``Z_Q(s, a) - alpha log pi(a|s)`` for the head whose
        mean is lower, projected onto the atoms; shape (batch, num_atoms)."""
        low = q_heads[:, :1] <= q_heads[:, 1:]
        probs = jnp.where(low, q_probs[:, 0], q_probs[:, 1])
        locations = self.support[None, :] - (jnp.exp(log_alpha) * logp)[:, None]
        return self.project(locations, probs)

    def q_values(self, q_params, obs, action):
        """Both heads' Q values, shape (..., 2): the means of the categorical critic's heads, else
        the scalar heads themselves."""
        out = self.q.apply(q_params, obs, action)
        return jax.nn.softmax(out) @ self.support if self.cfg.distributional else out

    def v_value(self, v_params, obs):
        """V(s), shape (...): the categorical V's mean, else the scalar V."""
        out = self.v.apply(v_params, obs)
        return jax.nn.softmax(out) @ self.support if self.cfg.distributional else out

    def alpha_loss(self, log_alpha, logp):
        return -jnp.mean(log_alpha * jax.lax.stop_gradient(logp + self.target_entropy))

    # --- the update ------------------------------------------------------------------------------
    def update(self, state: SACState, batch: Transition, key) -> tuple[SACState, dict]:
        """One gradient step of Q, V, actor and temperature on a raw batch."""
        norm = state.normalizer
        batch = batch.replace(obs=norm(batch.obs), next_obs=norm(batch.next_obs))
        p, opt = state.params, dict(state.opt)
        # every loss sees the parameters from before this step, so the order below is free
        q_loss, g = jax.value_and_grad(self.q_loss)(p.q, p, batch)
        q, opt["q"] = apply_gradients(self.tx["q"], p.q, opt["q"], g, self.axis_name)
        (a_loss, (logp, soft_q)), g = jax.value_and_grad(self.actor_loss, has_aux=True)(
            p.actor, p, batch, key)
        actor, opt["actor"] = apply_gradients(self.tx["actor"], p.actor, opt["actor"], g,
                                               self.axis_name)
        v_loss, g = jax.value_and_grad(self.v_loss)(p.v, batch, soft_q)
        v, opt["v"] = apply_gradients(self.tx["v"], p.v, opt["v"], g, self.axis_name)
        log_alpha = p.log_alpha
        alpha_loss, g = jax.value_and_grad(self.alpha_loss)(log_alpha, logp)
        if self.cfg.learn_alpha:
            log_alpha, opt["alpha"] = apply_gradients(self.tx["alpha"], log_alpha, opt["alpha"], g,
                                                        self.axis_name)
        steps = state.grad_steps + 1
        v_target = self.next_target(p.v_target, v, steps)
        params = p.replace(actor=actor, q=q, v=v, v_target=v_target, log_alpha=log_alpha)
        if self.cfg.ema_decay > 0:
            params = params.replace(actor_ema=self.next_ema(p.actor_ema, actor))
        metrics = {"loss/q": q_loss, "loss/v": v_loss, "loss/actor": a_loss,
                   "loss/alpha": alpha_loss, "alpha": jnp.exp(log_alpha),
                   "entropy": -jnp.mean(logp)}
        return state.replace(params=params, opt=opt, grad_steps=steps), pmean(metrics, self.axis_name)

    def next_ema(self, ema, actor):
        """One step of the actor's moving average: ``ema_decay * ema + (1 - ema_decay) * actor``."""
        return optax.incremental_update(actor, ema, 1.0 - self.cfg.ema_decay)

    def next_target(self, target, v, steps):
        if self.cfg.hard_update_every > 0:
            copy = steps % self.cfg.hard_update_every == 0
            return jax.tree.map(lambda t, s: jnp.where(copy, s, t), target, v)
        return optax.incremental_update(v, target, self.cfg.tau)

    def act(self, state: SACState, obs, key, deterministic: bool = False):
        if deterministic:
            return deterministic_action(self.actor, state.params.actor, state.normalizer(obs))
        mean, log_std = self.actor.apply(state.params.actor, state.normalizer(obs))
        return sample_action(mean, log_std, key)[0]
