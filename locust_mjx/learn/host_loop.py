"""The off-policy training loop with the envs in CPU MuJoCo (``EnvConfig.impl='mujoco'``).

The loop of :class:`locust_mjx.learn.training.Trainer`, with the env step taken out of JAX: per
vectorised step, one jitted call draws the actions, the batch of envs steps on the host
(:class:`locust_mjx.env.host_env.HostBatchEnv`, threads over CPU MuJoCo), and one jitted,
buffer-donating call puts the transitions into the replay (with the observation normaliser and
the n-step window) and makes K gradient steps. The replay stays where JAX keeps its arrays (host
memory on a CPU). The random keys are split in the Trainer's order (a step's action draw, then
its updates' batch and update keys); the carry is the Trainer's
:class:`~locust_mjx.learn.training.Carry` with a :class:`~locust_mjx.env.host_env.HostState` as its env
state, so checkpoints, exact resume, warm starts and the learner snapshot work as there.
:class:`locust_mjx.run.host_run.HostRun` is the training run on this loop.
"""

from __future__ import annotations

import jax
import jax.numpy as jnp
import numpy as np

from locust_mjx.env.host_env import HostBatchEnv, HostState
from locust_mjx.learn.replay import Transition
from locust_mjx.learn.training import Carry, LoopBase, LoopConfig, fresh_carry, summarize

STAT_METRICS = ("distance", "flipped", "settled")  # per-episode ends in the epoch's summary


class HostTrainer(LoopBase):
    """``init`` / ``prefill`` / ``prefill_policy`` / ``epoch`` of the Trainer, over host envs."""

    def __init__(self, env: HostBatchEnv, agent, loop: LoopConfig):
        if env.num_envs != loop.num_envs:
            raise ValueError(f"HostTrainer: the env has {env.num_envs} envs, loop.num_envs is "
                             f"{loop.num_envs}")
        self.env, self.agent, self.loop = env, agent, loop
        self._learner_init = jax.jit(self._learner_init_fn)
        self._act = jax.jit(self._act_fn, static_argnames="uniform")
        self._store = jax.jit(self._store_fn, donate_argnums=0)
        self._store_learn = jax.jit(self._store_learn_fn, donate_argnums=0)

    # --- the JAX side: everything of the carry but the env state ----------------------------
    def _learner_init_fn(self, key, obs0) -> Carry:
        k_agent, _, k_run = jax.random.split(key, 3)  # the middle key resets the envs (init)
        return fresh_carry(self.agent, self.loop, k_agent, k_run, obs0, None)

    def _act_fn(self, agent_state, key, obs, uniform: bool):
        key, k_act = jax.random.split(key)
        if uniform:
            return key, jax.random.uniform(k_act, (obs.shape[0], self.agent.net.action_size),
                                           minval=-1.0, maxval=1.0)
        return key, self.agent.act(agent_state, obs, k_act)

    def _store_fn(self, learner: Carry, tr: Transition) -> Carry:
        agent = learner.agent
        if self.agent.cfg.normalize_obs:
            agent = agent.replace(normalizer=agent.normalizer.update(tr.obs))
        window, valid = learner.nstep, None
        if window is not None:  # the n-step transitions that start n - 1 steps back
            window, tr, valid = window.push(tr, self.agent.cfg.discount)
        return learner.replace(agent=agent, buffer=learner.buffer.insert(tr, valid), nstep=window,
                               env_steps=learner.env_steps + self.loop.num_envs)

    def _store_learn_fn(self, learner: Carry, tr: Transition):
        learner = self._store_fn(learner, tr)
        buffer, batch_size = learner.buffer, self.agent.cfg.batch_size

        def body(state, key):
            k_batch, k_update = jax.random.split(key)
            return self.agent.update(state, buffer.sample(k_batch, batch_size), k_update)

        key, *keys = jax.random.split(learner.key, self.loop.updates_per_step + 1)
        state, losses = jax.lax.scan(body, learner.agent, jnp.stack(keys))
        return learner.replace(agent=state, key=key), jax.tree.map(jnp.mean, losses)

    # --- one vectorised step: actions (JAX), envs (host), replay and learning (JAX) ----------
    def _collect(self, carry: Carry, uniform: bool, learn: bool):
        state: HostState = carry.env_state
        key, action = self._act(carry.agent, carry.key, state.obs, uniform=uniform)
        # read before the step: the step may reuse the state's arrays
        stored = self.env.stored_action(state, action) if self.loop.store_held_action else action
        nstate = self.env.step(state, np.asarray(action))
        trunc = nstate.truncation
        tr = Transition(obs=state.obs, action=stored, reward=nstate.reward.astype(np.float32),
                        next_obs=nstate.last_obs, terminated=nstate.done * (1.0 - trunc),
                        truncated=trunc)
        learner = carry.replace(env_state=None, key=key)
        if learn:
            learner, losses = self._store_learn(learner, tr)
        else:
            learner, losses = self._store(learner, tr), None
        stats = {"done": nstate.done, "return": nstate.episode_return, "reward": nstate.reward,
                 **{k: nstate.metrics[k] for k in STAT_METRICS if k in nstate.metrics}}
        return learner.replace(env_state=nstate), stats, losses

    # --- what Run calls ----------------------------------------------------------------------
    def init(self, key) -> Carry:
        """As Trainer.init: the agent, an empty replay and a reset of every env."""
        _, k_env, _ = jax.random.split(key, 3)
        env_state = self.env.reset(jax.random.split(k_env, self.loop.num_envs))
        return self._learner_init(key, jnp.asarray(env_state.obs[0])).replace(env_state=env_state)

    def prefill(self, carry: Carry, uniform: bool = True) -> Carry:
        carry = carry.replace(env_state=self.env.load(carry.env_state))
        for _ in range(self.loop.prefill_steps):
            carry = self._collect(carry, uniform, learn=False)[0]
        return carry

    def prefill_policy(self, carry: Carry) -> Carry:
        """A warm-started run refills its empty replay with the policy it continues."""
        return self.prefill(carry, uniform=False)

    def epoch(self, carry: Carry):
        carry = carry.replace(env_state=self.env.load(carry.env_state))
        stats, losses = [], []
        for _ in range(self.loop.steps_per_epoch):
            carry, s, loss = self._collect(carry, uniform=False, learn=True)
            stats.append(s)
            losses.append(loss)
        stack = lambda rows: jax.tree.map(lambda *x: np.stack(x), *rows)  # noqa: E731
        return carry, summarize(stack(stats), stack(jax.device_get(losses)))

    def from_saved(self, carry: Carry) -> Carry:
        return carry.replace(env_state=self.env.load(carry.env_state))
