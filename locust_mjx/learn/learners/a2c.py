"""A2C, a baseline: the on-policy rollout loop, one update per rollout, on one device."""

from __future__ import annotations

from locust_mjx.learn.agents.a2c import A2C
from locust_mjx.learn.learners import loops
from locust_mjx.learn.learners.base import Learner

LEARNER = Learner(name="a2c", settings="a2c", make_agent=A2C,
                  make_trainer=loops.on_policy_trainer,
                  env_steps_per_epoch=loops.on_policy_env_steps,
                  grad_steps_per_epoch=loops.on_policy_grad_steps, devices=False)
