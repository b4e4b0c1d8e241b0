"""On-device replay: a ring buffer with modular indexing and an explicit capacity."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Transition:
    obs: jax.Array
    action: jax.Array
    reward: jax.Array
    next_obs: jax.Array
    terminated: jax.Array  # 1: a true end, no bootstrapping
    truncated: jax.Array  # 1: the time limit; the target still bootstraps from next_obs


@struct.dataclass
class ReplayBuffer:
    data: Transition  # every leaf has a leading axis of ``capacity``
    insert_at: jax.Array  # next slot to write
    size: jax.Array  # filled slots, <= capacity

    @classmethod
    def create(cls, capacity: int, example: Transition) -> ReplayBuffer:
        data = jax.tree.map(lambda x: jnp.zeros((capacity, *jnp.shape(x)), jnp.asarray(x).dtype),
                            example)
        return cls(data, jnp.int32(0), jnp.int32(0))

    @property
    def capacity(self) -> int:
        return self.data.reward.shape[0]

    def insert(self, batch: Transition) -> ReplayBuffer:
        """Write a batch (n, ...) at ``insert_at``, wrapping round the end (n <= capacity)."""
        n = batch.reward.shape[0]
        idx = (self.insert_at + jnp.arange(n)) % self.capacity
        data = jax.tree.map(lambda buf, x: buf.at[idx].set(x), self.data, batch)
        return ReplayBuffer(data, (self.insert_at + n) % self.capacity,
                            jnp.minimum(self.size + n, self.capacity))

    def sample(self, key: jax.Array, batch_size: int) -> Transition:
        """Uniform over the filled slots."""
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(self.size, 1))
        return jax.tree.map(lambda buf: buf[idx], self.data)
