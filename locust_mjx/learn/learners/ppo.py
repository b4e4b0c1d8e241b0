"""PPO, a baseline: brax's PPO trains in its own loop, over every local device. Its rows are
written at brax's ``num_evals`` points, with our own evaluation; it writes no checkpoints (brax
keeps its training state to itself) and so cannot resume. ``time_limit_min`` ends it at the
first of those points past the limit, with the policy handed over there: brax's loop has no
other place to stop, so ``ppo.num_evals`` sets how closely it keeps to the limit."""

from __future__ import annotations

import math
import time
from pathlib import Path

import jax
from flax import struct
from tensorboardX import SummaryWriter

from locust_mjx.constants import METRICS_NAME
from locust_mjx.learn.agents import ppo
from locust_mjx.learn.learners.base import Learner


class OutOfTime(Exception):
    """Raised from brax's callback to end its loop at the time limit, with the last policy."""

    def __init__(self, state: ppo.PolicyState):
        super().__init__("time limit")
        self.state = state


@struct.dataclass
class PolicyCarry:
    """A PPO policy where the run's evaluate and export look for an agent state."""

    agent: ppo.PolicyState


def make_agent(net, settings: ppo.PPOConfig) -> ppo.PPOPolicy:
    return ppo.PPOPolicy(net)  # what the run's evaluation calls act() on; training is brax's


def updates_per_epoch(cfg) -> int:
    """brax's training steps between two of its ``num_evals`` points."""
    return math.ceil(cfg.total_env_steps / (cfg.ppo.num_evals * cfg.ppo.env_steps_per_update()))


def env_steps_per_epoch(cfg) -> int:
    return updates_per_epoch(cfg) * cfg.ppo.env_steps_per_update()


def grad_steps_per_epoch(cfg) -> int:
    return updates_per_epoch(cfg) * cfg.ppo.num_minibatches * cfg.ppo.num_updates_per_batch


def check(cfg) -> None:
    ppo.check_num_envs(cfg.ppo, cfg.loop.num_envs)


def train(run) -> Path:
    cfg, t_start = run.cfg, time.perf_counter()
    if cfg.resume is not None:
        raise ValueError(f"--resume {cfg.resume}: PPO runs cannot resume (brax's PPO keeps "
                         "its training state to itself); start a new run")
    writer = SummaryWriter(str(run.run_dir / "tb"))
    log = (run.run_dir / METRICS_NAME).open("a")
    pending: dict[int, dict] = {}  # brax hands over the policy first, its metrics second
    last: list[ppo.PolicyState] = []
    limit_s = None if cfg.time_limit_min is None else 60 * cfg.time_limit_min

    def on_policy(step: int, state: ppo.PolicyState) -> None:
        row = {"env_steps": step, **run.evaluate(PolicyCarry(state))}
        row["wall_s"] = time.perf_counter() - t_start
        last[:] = [state]
        if step == 0:  # brax reports no training metrics before the first update
            run._log(writer, log, row)
        else:
            pending[step] = row

    def on_metrics(step: int, metrics: dict) -> None:
        row = pending.pop(step, {"env_steps": step})
        row.update(metrics)
        row["env_steps_per_s"] = metrics.get("training/sps", float("nan"))
        row["wall_s"] = time.perf_counter() - t_start
        run._log(writer, log, row)
        if limit_s is not None and row["wall_s"] > limit_s and last:
            raise OutOfTime(last[0])

    try:
        try:
            final = ppo.train(run.env, cfg.ppo, run.net, cfg.env.episode_steps(),
                              cfg.total_env_steps, cfg.seed, on_policy, on_metrics,
                              num_envs=cfg.loop.num_envs)
        except OutOfTime as stop:
            final = stop.state
            print(f"{run.run_dir}: stopped at the time limit of {cfg.time_limit_min} min",
                  flush=True)
        for row in pending.values():
            run._log(writer, log, row)
        run.export(PolicyCarry(jax.device_get(final)))
    finally:
        log.close()
        writer.close()
        run.checkpoints.close()
    return run.run_dir


LEARNER = Learner(name="ppo", settings="ppo", make_agent=make_agent, own_loop=train,
                  env_steps_per_epoch=env_steps_per_epoch,
                  grad_steps_per_epoch=grad_steps_per_epoch, resume=False, sweep=False,
                  warp=False, check=check)
