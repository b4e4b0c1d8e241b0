"""DDPG, a baseline: SAC's replay loop with a deterministic actor."""

from __future__ import annotations

from functools import partial

from locust_mjx.learn.agents.ddpg import DDPG
from locust_mjx.learn.learners import loops
from locust_mjx.learn.learners.base import Learner

LEARNER = Learner(name="ddpg", settings="ddpg", make_agent=DDPG,
                  make_trainer=partial(loops.off_policy_trainer, settings="ddpg"),
                  env_steps_per_epoch=loops.off_policy_env_steps,
                  grad_steps_per_epoch=loops.off_policy_grad_steps, snapshot="ddpg", host_env=True)
