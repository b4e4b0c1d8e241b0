"""A training run whose envs step in CPU MuJoCo (``EnvConfig.impl='mujoco'``): :class:`Run` on
the loop of :class:`locust_mjx.learn.host_loop.HostTrainer`, with its in-training evaluation in
CPU MuJoCo too (:func:`locust_mjx.env.host_env.episode_ends`), as eval.py measures."""

from __future__ import annotations

import dataclasses

import jax

from locust_mjx.env.config import PhysicsRanges
from locust_mjx.env.host_env import HostBatchEnv, episode_ends
from locust_mjx.learn.agents.common import policy_state
from locust_mjx.learn.host_loop import HostTrainer
from locust_mjx.run.run import Run


class HostRun(Run):
    """A training run whose envs step in CPU MuJoCo (for a learner whose registry entry says
    ``host_env``: its agent on the off-policy loop), and whose in-training evaluations do too."""

    def make_trainer(self, devices):
        cfg = self.cfg
        return HostTrainer(HostBatchEnv(cfg.env, cfg.loop.num_envs, cfg.threads), self.agent,
                           cfg.loop)

    def __init__(self, cfg, preset: str = "custom"):
        super().__init__(cfg, preset)
        cfg = self.cfg
        # Run.evaluate's episodes, here in CPU MuJoCo: the model as compiled, as Run evaluates
        env = HostBatchEnv(dataclasses.replace(cfg.env, physics=PhysicsRanges()),
                           len(cfg.eval_tasks) * cfg.eval_seeds, cfg.threads)
        greedy = jax.jit(lambda state, obs: self.agent.act(state, obs, None, deterministic=True))

        def evaluate(state, key):
            state = policy_state(state)
            return episode_ends(env, lambda obs: greedy(state, obs), self.eval_tasks, key,
                                cfg.env.episode_steps())

        self._evaluate = evaluate
