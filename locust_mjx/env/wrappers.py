"""Training wrappers: batch, time limit (truncation) and an auto-reset that draws a NEW task.

brax's own ``AutoResetWrapper`` restores the first state it cached, so every episode of an env
would repeat one task; here a finished env is reset with a fresh key, so it starts a fresh random
task and initial state. ``wrap_for_training`` has the signature brax's trainers expect for
``wrap_env_fn``.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env, Wrapper
from brax.envs.wrappers.training import EpisodeWrapper, VmapWrapper

from locust_mjx.core.compat import ensure_device_put_replicated
from locust_mjx.env import batch as B

ensure_device_put_replicated()  # brax's trainers, which take these wrappers, need it on JAX 0.10


EPISODE_KEYS = ("steps", "truncation", "episode_done", "episode_metrics")  # EpisodeWrapper's


class BatchWrapper(Wrapper):
    """A batch of envs through the env's own ``batch_reset`` / ``batch_step`` (which step MJX's
    Warp back end as well as its JAX one); an env without them is vmapped as brax does."""

    def reset(self, rng):
        return self.env.batch_reset(rng)

    def step(self, state, action):
        return self.env.batch_step(state, action)


class FreshResetWrapper(Wrapper):
    """Resets finished envs with a new random key (a batch of envs under the hood).

    The env's ``info['rng']`` carries each env's key. ``info['last_obs']`` keeps the observation
    the step really ended in, before a reset replaced ``obs``: the bootstrap target of a
    truncated transition needs it.
    """

    def reset(self, rng):
        state = self.env.reset(rng)
        state.info["last_obs"] = state.obs
        return state

    def step(self, state, action):
        if "steps" in state.info:  # the episode counter restarts after a done, as in brax
            state.info["steps"] = jnp.where(state.done, 0, state.info["steps"])
        state = state.replace(done=jnp.zeros_like(state.done))
        state = self.env.step(state, action)
        keys = jax.vmap(jax.random.split)(state.info["rng"])
        fresh = self.env.reset(keys[:, 1])
        done = state.done

        def pick(new, old):
            mask = jnp.reshape(done, done.shape + (1,) * (new.ndim - done.ndim))
            return jnp.where(mask, new, old)

        info = dict(state.info)
        for key in state.info:
            if key not in EPISODE_KEYS and key != "last_obs":
                info[key] = jax.tree.map(pick, fresh.info[key], state.info[key])
        info["rng"] = jnp.where(done[:, None], fresh.info["rng"], keys[:, 0])
        info["last_obs"] = state.obs
        return state.replace(data=B.select(done > 0, fresh.data, state.data),
                             obs=pick(fresh.obs, state.obs), info=info)


def wrap_for_training(env: Env, episode_length: int, action_repeat: int = 1,
                      randomization_fn=None) -> Wrapper:
    """Vmap, time limit as truncation (``info['truncation']``), fresh-task auto-reset."""
    if randomization_fn is not None:
        raise ValueError("locust_mjx samples tasks itself; randomization_fn is not supported")
    env = BatchWrapper(env) if hasattr(env, "batch_step") else VmapWrapper(env)
    env = EpisodeWrapper(env, episode_length, action_repeat)
    return FreshResetWrapper(env)
