"""On-device replay: a ring buffer with modular indexing and an explicit capacity, and the
window of the last n steps of every env from which n-step transitions are formed."""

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
    # n-step transitions only (LoopConfig.n_step > 1; None, no leaves, otherwise): the factor of
    # the bootstrap, discount ** (steps summed into reward); the loss uses its config's discount
    # where this is None
    discount: jax.Array | None = None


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

    def insert(self, batch: Transition, valid: jax.Array | None = None) -> ReplayBuffer:
        """Write a batch (n, ...) at ``insert_at``, wrapping round the end (n <= capacity).

        ``valid`` (a boolean scalar): False writes nothing and leaves the counters as they are
        (the rows go to an index past the end, which the scatter drops: no copy of the buffer)."""
        n = batch.reward.shape[0]
        idx = (self.insert_at + jnp.arange(n)) % self.capacity
        if valid is None:
            data = jax.tree.map(lambda buf, x: buf.at[idx].set(x), self.data, batch)
        else:
            idx = jnp.where(valid, idx, self.capacity)
            data = jax.tree.map(lambda buf, x: buf.at[idx].set(x, mode="drop"), self.data, batch)
            n = n * jnp.asarray(valid, jnp.int32)
        return ReplayBuffer(data, (self.insert_at + n) % self.capacity,
                            jnp.minimum(self.size + n, self.capacity))

    def sample(self, key: jax.Array, batch_size: int) -> Transition:
        """Uniform over the filled slots."""
        idx = jax.random.randint(key, (batch_size,), 0, jnp.maximum(self.size, 1))
        return jax.tree.map(lambda buf: buf[idx], self.data)


def nstep_transition(steps: Transition, discount: float) -> Transition:
    """The n-step transition from the first of ``n`` consecutive one-step transitions of each
    env (every leaf ``(n, envs, ...)``, oldest first, one-step: ``discount`` None).

    The window is cut at the first step that ends an episode (terminated or truncated): its
    ``m <= n`` steps give ``reward = sum_k discount**k r_k``, the bootstrap ``next_obs`` and the
    ``terminated`` / ``truncated`` flags of step ``m - 1`` (the true last observation of an
    episode the auto-reset ended: a transition's ``next_obs``), and ``discount**m``. Steps after
    the cut belong to the next episode and are not used, so no window crosses an auto-reset; a
    truncation still bootstraps, from its own last observation."""
    n = steps.reward.shape[0]
    ended = jnp.maximum(steps.terminated, steps.truncated)
    # alive[k] = 1 while no step before k ended the first step's episode
    alive = jnp.cumprod(jnp.concatenate([jnp.ones_like(ended[:1]), 1.0 - ended[:-1]]), axis=0)
    powers = jnp.asarray(discount, jnp.float32) ** jnp.arange(n, dtype=jnp.float32)
    used = jnp.sum(alive, axis=0)
    last = (used - 1).astype(jnp.int32)

    def at_last(x):
        index = jnp.reshape(last, (1, -1) + (1,) * (x.ndim - 2))
        return jnp.take_along_axis(x, index, axis=0)[0]

    return Transition(obs=steps.obs[0], action=steps.action[0],
                      reward=jnp.sum(alive * powers[:, None] * steps.reward, axis=0),
                      next_obs=at_last(steps.next_obs), terminated=at_last(steps.terminated),
                      truncated=at_last(steps.truncated),
                      discount=jnp.asarray(discount, jnp.float32) ** used)


@struct.dataclass
class NStepWindow:
    """The last n one-step transitions of every env (LoopConfig.n_step = n > 1), kept in the
    training carry.

    Each vectorised env step pushes its one-step transitions and gives one n-step transition
    per env, the one that starts n - 1 steps earlier (:func:`nstep_transition`): every step
    starts exactly one replay row, written n - 1 steps after it happened. The first n - 1 steps
    of a run (``filled < n``) have no complete window and write nothing; a window that spans an
    episode's end is cut there. The starts of a run's last n - 1 steps wait in the carry (and
    its checkpoint) for the steps that complete their windows."""

    steps: Transition  # every leaf (n, envs, ...), oldest first
    filled: jax.Array  # how many of the n are real steps (saturates at n)

    @classmethod
    def create(cls, n: int, example: Transition) -> NStepWindow:
        """Empty, for a batch like ``example`` (one-step: every leaf (envs, ...))."""
        steps = jax.tree.map(lambda x: jnp.zeros((n, *jnp.shape(x)), jnp.asarray(x).dtype),
                             example)
        return cls(steps, jnp.int32(0))

    def push(self, tr: Transition, discount: float) -> tuple[NStepWindow, Transition, jax.Array]:
        """Append this step's transitions ``tr``; return the new window, the n-step transitions
        that start at its oldest step, and whether they are real (a full window)."""
        n = self.steps.reward.shape[0]
        steps = jax.tree.map(lambda w, x: jnp.concatenate([w[1:], x[None]]), self.steps, tr)
        filled = jnp.minimum(self.filled + 1, n)
        return NStepWindow(steps, filled), nstep_transition(steps, discount), filled == n
