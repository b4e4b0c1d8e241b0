"""Tiny probe environments with known answers, to prove that a learner learns.

They follow the same brax ``Env`` contract as :class:`locust_mjx.env.locust_env.LocustEnv` (State with
``data, obs, reward, done, metrics, info`` and ``info['rng']``), so the same wrappers and
training loop run on them.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
from brax.envs.base import Env

from locust_mjx.env.locust_env import State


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


class Chain(Env):
    """A 1-D chain whose only reward lies ``length`` = 10 full steps away, behind a toll.

    ``x`` starts uniformly in [0, length) and moves by the action, ``x <- max(x + a, 0)``
    (a in [-1, 1]); the observation is ``x / length``. Each step toward the goal costs
    ``toll * max(a, 0)``; reaching ``x >= length`` pays ``prize`` and ends the episode (a
    termination). Moving left or standing is free, so short of the goal's last step the one-step
    optimum is to pay nothing: a learner with discount 0 never leaves. A frozen target network
    credits the prize to the step before it and no further, and the toll (0.4 per unit of x)
    outweighs the discounted slope of a freshly initialised value network (0.9 times at most
    0.41 per unit of x, over 30 seeds of a 32-32 network on normalised observations): a learner
    whose target never moves stays too. Only a learner that bootstraps the prize back over
    ``length`` steps finds the optimum. The random start puts every distance to the goal in the
    replay from the first episodes, so no exploration trick is needed to see the prize.

    Known answer, for a discount ``gamma`` at which :meth:`optimal_return` from 0 is positive
    (0.9 at the defaults: 5.14): move right at full speed, a = 1. From x = 0 that reaches the
    goal in exactly ``length`` steps, the fewest possible, with the discounted return
    ``-toll * (1 - gamma^length) / (1 - gamma) + gamma^(length - 1) * prize``; standing still
    returns 0.
    """

    observation_size = property(lambda self: 1)
    action_size = property(lambda self: 1)
    backend = property(lambda self: "probe")

    def __init__(self, length: int = 10, toll: float = 0.4, prize: float = 20.0):
        self.length, self.toll, self.prize = length, toll, prize

    def reset(self, rng):
        k_x, k_next = jax.random.split(rng)
        x = jax.random.uniform(k_x, (), minval=0.0, maxval=float(self.length))
        zero = jnp.float32(0)
        return State(data=x, obs=self.obs(x), reward=zero, done=zero,
                     metrics={"distance": self.length - x}, info={"rng": k_next})

    def obs(self, x):
        return jnp.reshape(x / self.length, (1,))

    def step(self, state, action):
        a = jnp.clip(action[0], -1.0, 1.0)
        x = jnp.maximum(state.data + a, 0.0)
        reached = (x >= self.length).astype(jnp.float32)
        reward = reached * self.prize - self.toll * jnp.maximum(a, 0.0)
        return state.replace(data=x, obs=self.obs(x), reward=reward, done=reached,
                             metrics={"distance": jnp.maximum(self.length - x, 0.0)})

    def optimal_return(self, x0: float, gamma: float) -> float:
        """The discounted return of full speed (a = 1) from x0, step by step: the optimum from an
        integer x0 (elsewhere a shorter first step would save a little toll)."""
        x, total, scale = x0, 0.0, 1.0
        while x < self.length:
            x += 1.0
            total += scale * (-self.toll + (self.prize if x >= self.length else 0.0))
            scale *= gamma
        return total
