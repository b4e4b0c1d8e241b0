"""Tiny probe environments with known answers, to prove that a learner learns.

They follow the same brax ``Env`` contract as :class:`locust_mjx.env.LocustEnv` (State with
``data, obs, reward, done, metrics, info`` and ``info['rng']``), so the same wrappers and
training loop run on them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env

from locust_mjx.env import State


class Bandit(Env):
    """One step, one action in [-1, 1], reward -(a - optimum)^2, then the episode ends.

    Known answer: the best action is ``optimum`` and Q(s, optimum) = 0.
    """

    def __init__(self, optimum: float = 0.5):
        self.optimum = optimum

    observation_size = property(lambda self: 1)
    action_size = property(lambda self: 1)
    backend = property(lambda self: "probe")

    def reset(self, rng):
        zero = jnp.float32(0)
        return State(data=jnp.zeros(1), obs=jnp.ones(1), reward=zero, done=zero, metrics={},
                     info={"rng": rng})

    def step(self, state, action):
        reward = -((action[0] - self.optimum) ** 2)
        return state.replace(reward=reward, done=jnp.float32(1))


class PointMass(Env):
    """A 1-D point that moves 0.1 * action per step toward a goal at 0.5, from a random start in
    [-1, 1]; reward -|x - goal| per step, 20 steps (a truncation). Known answer: go to the goal
    at full speed and stay; the learned policy must end within a few cm of it."""

    goal = 0.5
    observation_size = property(lambda self: 2)
    action_size = property(lambda self: 1)
    backend = property(lambda self: "probe")

    def reset(self, rng):
        k_x, k_next = jax.random.split(rng)
        x = jax.random.uniform(k_x, (), minval=-1.0, maxval=1.0)
        zero = jnp.float32(0)
        return State(data=x, obs=self._obs(x), reward=zero, done=zero, metrics={"distance": zero},
                     info={"rng": k_next})

    def _obs(self, x):
        return jnp.stack([x, self.goal - x])

    def step(self, state, action):
        x = jnp.clip(state.data + 0.1 * action[0], -1.5, 1.5)
        dist = jnp.abs(x - self.goal)
        return state.replace(data=x, obs=self._obs(x), reward=-dist, metrics={"distance": dist})

    def optimal_return(self, x0, steps: int = 20):
        """The return of the best policy from x0 (move at full speed, then stay)."""
        x, total = x0, 0.0
        for _ in range(steps):
            x = x + max(-0.1, min(0.1, self.goal - x))
            total -= abs(x - self.goal)
        return total
