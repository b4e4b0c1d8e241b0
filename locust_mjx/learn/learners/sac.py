"""SAC with the stage incentive mechanism (the jumping control algorithm), and JCA*: the same SAC
on an env without the mechanism."""

from __future__ import annotations

from locust_mjx.learn.agents.sac import SAC
from locust_mjx.learn.learners import loops
from locust_mjx.learn.learners.base import Learner

_SAC = dict(settings="sac", make_agent=SAC, make_trainer=loops.off_policy_trainer,
            env_steps_per_epoch=loops.off_policy_env_steps,
            grad_steps_per_epoch=loops.off_policy_grad_steps, snapshot="sac", host_env=True)

LEARNER = Learner(name="sac", **_SAC)
JCA_STAR = Learner(name="jca-star", sim=False, **_SAC)
