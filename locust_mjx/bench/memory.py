"""(f) device memory per env and per replay transition.

Estimates come from array shapes (``jax.eval_shape``, nothing is allocated): the batched env
state the training wrappers carry, one :class:`~locust_mjx.learn.replay.Transition`, and the SAC state.
Where the backend reports ``memory_stats()`` (GPU; not XLA:CPU) a replay buffer of the preset's
capacity is allocated and measured too; the env state is measured in the mjx section, around its
reset.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp

from locust_mjx.bench.common import bytes_in_use, tree_bytes
from locust_mjx.bench.sac_rates import make_trainer
from locust_mjx.learn.replay import ReplayBuffer, Transition
from locust_mjx.run.config import TrainConfig


def env_state_bytes(trainer, n_envs: int) -> int:
    keys = jax.ShapeDtypeStruct((n_envs, 2), jnp.uint32)
    return tree_bytes(jax.eval_shape(trainer.env.reset, keys))


def example_transition(obs_size: int, action_size: int) -> Transition:
    scalar = jnp.float32(0)
    return Transition(obs=jnp.zeros(obs_size), action=jnp.zeros(action_size), reward=scalar,
                      next_obs=jnp.zeros(obs_size), terminated=scalar, truncated=scalar)


def measured_transition_bytes(example: Transition, capacity: int) -> float | None:
    before = bytes_in_use()
    if before is None:
        return None
    buffer = jax.block_until_ready(jax.jit(lambda ex: ReplayBuffer.create(capacity, ex))(example))
    delta = bytes_in_use() - before
    del buffer
    return delta / capacity


def memory_section(train: TrainConfig) -> dict:
    trainer = make_trainer(train)
    per_env = env_state_bytes(trainer, 2) - env_state_bytes(trainer, 1)
    example = example_transition(trainer.agent.net.obs_size, trainer.agent.net.action_size)
    per_transition = tree_bytes(example)
    sac_bytes = tree_bytes(jax.eval_shape(trainer.agent.init, jax.random.PRNGKey(0)))
    loop = train.loop
    return {"env_state_bytes_per_env": per_env, "transition_bytes": per_transition,
            "sac_state_bytes": sac_bytes, "num_envs": loop.num_envs,
            "replay_capacity": loop.replay_capacity,
            "training_state_bytes": per_env * loop.num_envs + per_transition * loop.replay_capacity
            + sac_bytes,
            "transition_bytes_measured": measured_transition_bytes(example, loop.replay_capacity)}
