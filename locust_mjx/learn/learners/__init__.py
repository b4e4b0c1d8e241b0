"""The learners, one module each, and their registry: ``learner(name)`` is the entry of
``--algo name`` (:class:`base.Learner`). Adding a learner = a module that builds its entry, and
one ``register`` line here (the names registered here are the choices of ``train.py --algo``).
"""

from locust_mjx.learn.learners import a2c, ddpg, ppo, sac
from locust_mjx.learn.learners.base import REGISTRY, Learner, learner, names, register

register(sac.LEARNER)
register(sac.JCA_STAR)
register(ddpg.LEARNER)
register(a2c.LEARNER)
register(ppo.LEARNER)

__all__ = ["REGISTRY", "Learner", "learner", "names", "register"]
