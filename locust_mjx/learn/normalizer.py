"""Running observation normalisation (mean and variance over everything seen so far)."""

from __future__ import annotations

import jax
import jax.numpy as jnp
from flax import struct


@struct.dataclass
class Normalizer:
    mean: jax.Array
    var: jax.Array
    count: jax.Array

    @classmethod
    def create(cls, size: int) -> Normalizer:
        return cls(jnp.zeros(size), jnp.ones(size), jnp.zeros(()))

    def update(self, batch: jax.Array, axis_name: str | None = None) -> Normalizer:
        """Merge a batch (n, size) with the running statistics (Chan et al.'s parallel update).

        With ``axis_name`` the batch is one device's equal share of a global batch, and the
        global batch's mean and variance are merged, so every device keeps the same statistics.
        """
        n = batch.shape[0]
        b_mean = jnp.mean(batch, axis=0)
        if axis_name is None:
            b_var = jnp.var(batch, axis=0)
        else:
            b_mean = jax.lax.pmean(b_mean, axis_name)
            b_var = jax.lax.pmean(jnp.mean((batch - b_mean) ** 2, axis=0), axis_name)
            n = n * jax.lax.axis_size(axis_name)
        total = self.count + n
        delta = b_mean - self.mean
        mean = self.mean + delta * n / total
        m2 = self.var * self.count + b_var * n + delta**2 * self.count * n / total
        return Normalizer(mean, m2 / total, total)

    def __call__(self, obs: jax.Array) -> jax.Array:
        return jnp.clip((obs - self.mean) / jnp.sqrt(self.var + 1e-6), -10.0, 10.0)
