"""DDPG, a baseline: SAC's replay loop with a deterministic actor."""

from __future__ import annotations

from locust_mjx.agents.ddpg import DDPG
from locust_mjx.learners import loops
from locust_mjx.learners.base import Learner

LEARNER = Learner(name="ddpg", settings="ddpg", make_agent=DDPG,
                  make_trainer=loops.off_policy_trainer,
                  env_steps_per_epoch=loops.off_policy_env_steps,
                  grad_steps_per_epoch=loops.off_policy_grad_steps, snapshot="ddpg", host_env=True)
