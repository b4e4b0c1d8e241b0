"""Flax MLPs of the agents: a tanh-squashed Gaussian actor, twin Q, a single Q, and V (SAC's
twin Q and V optionally categorical: logits over a fixed support).

Loaded by training and by exported-policy code alike, so it imports nothing from training.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import asdict, dataclass

import flax.linen as nn
import jax
import jax.numpy as jnp

LOG_STD_MIN, LOG_STD_MAX = -5.0, 2.0


@dataclass(frozen=True)
class NetworkConfig:
    """Network shapes; saved with every exported policy."""

    obs_size: int
    action_size: int
    actor_hidden: tuple[int, ...] = (256, 256)
    """actor MLP widths"""
    critic_hidden: tuple[int, ...] = (256, 256)
    """Q and V MLP widths"""

    def to_json(self) -> dict:
        return asdict(self)

    @classmethod
    def from_json(cls, d: dict) -> NetworkConfig:
        return cls(obs_size=int(d["obs_size"]), action_size=int(d["action_size"]),
                   actor_hidden=tuple(d["actor_hidden"]), critic_hidden=tuple(d["critic_hidden"]))


class MLP(nn.Module):
    """Dense layers with swish between them; ``layer_norm`` puts a LayerNorm (flax's: learned
    scale and bias, epsilon 1e-6) after each hidden Dense, before its swish. Off, the
    parameters are exactly ``Dense_0 .. Dense_k``, as every earlier checkpoint holds them."""

    hidden: Sequence[int]
    out: int
    layer_norm: bool = False

    @nn.compact
    def __call__(self, x):
        for width in self.hidden:
            x = nn.Dense(width)(x)
            if self.layer_norm:
                x = nn.LayerNorm()(x)
            x = nn.swish(x)
        return nn.Dense(self.out)(x)


class Actor(nn.Module):
    """Mean and log-std of a Gaussian whose sample is squashed by tanh into [-1, 1]."""

    hidden: Sequence[int]
    action_size: int

    @nn.compact
    def __call__(self, obs):
        out = MLP(self.hidden, 2 * self.action_size)(obs)
        mean, log_std = jnp.split(out, 2, axis=-1)
        return mean, jnp.clip(log_std, LOG_STD_MIN, LOG_STD_MAX)


class TwinQ(nn.Module):
    """Two independent Q networks; returns shape (..., 2), or with ``atoms`` the logits of each
    over that many atoms of a categorical critic, shape (..., 2, atoms)."""

    hidden: Sequence[int]
    layer_norm: bool = False
    """a LayerNorm after each hidden layer (:class:`MLP`)"""
    atoms: int | None = None
    """None: scalar heads (the parameters of every earlier run); else logits over this many atoms"""

    @nn.compact
    def __call__(self, obs, action):
        x = jnp.concatenate([obs, action], axis=-1)
        if self.atoms is not None:
            return jnp.stack([MLP(self.hidden, self.atoms, self.layer_norm)(x),
                              MLP(self.hidden, self.atoms, self.layer_norm)(x)], axis=-2)
        return jnp.concatenate([MLP(self.hidden, 1, self.layer_norm)(x),
                                MLP(self.hidden, 1, self.layer_norm)(x)], axis=-1)


class QNet(nn.Module):
    """One Q network (DDPG's critic); returns shape (...)."""

    hidden: Sequence[int]

    @nn.compact
    def __call__(self, obs, action):
        return MLP(self.hidden, 1)(jnp.concatenate([obs, action], axis=-1))[..., 0]


class VNet(nn.Module):
    """V(s), shape (...); with ``atoms`` the logits of a categorical V, shape (..., atoms)."""

    hidden: Sequence[int]
    layer_norm: bool = False
    """a LayerNorm after each hidden layer (:class:`MLP`)"""
    atoms: int | None = None
    """None: a scalar V (the parameters of every earlier run); else logits over this many atoms"""

    @nn.compact
    def __call__(self, obs):
        if self.atoms is not None:
            return MLP(self.hidden, self.atoms, self.layer_norm)(obs)
        return MLP(self.hidden, 1, self.layer_norm)(obs)[..., 0]


def shard_normal(key, shape, axis_name: str | None):
    """Standard normal noise for this shard's rows of a global batch.

    Every device draws the global batch's noise from the same key and keeps its own rows, so a
    sharded update sees exactly the noise the single-device update would on the whole batch.
    The extra draws cost little: actions are 9-dimensional.
    """
    if axis_name is None:
        return jax.random.normal(key, shape)
    n_dev = jax.lax.axis_size(axis_name)
    full = jax.random.normal(key, (shape[0] * n_dev, *shape[1:]))
    start = jax.lax.axis_index(axis_name) * shape[0]
    return jax.lax.dynamic_slice_in_dim(full, start, shape[0], axis=0)


def sample_action(mean, log_std, key, axis_name: str | None = None):
    """A tanh-squashed Gaussian sample and its log-probability (with the tanh correction).

    With ``axis_name`` (inside a data-parallel ``shard_map``) the rows are this device's shard of
    a global batch and get that batch's noise rows (:func:`shard_normal`)."""
    std = jnp.exp(log_std)
    pre = mean + std * shard_normal(key, mean.shape, axis_name)
    action = jnp.tanh(pre)
    gauss = -0.5 * (((pre - mean) / std) ** 2 + 2 * log_std + jnp.log(2 * jnp.pi))
    # log|d tanh(u)/du| = log(1 - tanh(u)^2), written stably
    correction = 2.0 * (jnp.log(2.0) - pre - jax.nn.softplus(-2.0 * pre))
    return action, jnp.sum(gauss - correction, axis=-1)


def deterministic_action(actor: Actor, params, obs):
    """The squashed mean of ``actor`` on (normalised) ``obs``: the action every learner
    evaluates, exports and replays (each learner's greedy act, and an exported policy's)."""
    return jnp.tanh(actor.apply(params, obs)[0])
