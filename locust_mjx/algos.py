"""One entry point for every learner: ``make_run(cfg)`` gives the run that ``cfg.algo`` names.

sac and jca-star are :class:`run.Run` itself (jca-star is SAC on an env with ``sim=False``, set
by :class:`TrainConfig`). ddpg and a2c are ``Run`` with another agent and loop swapped in, so
their run directories hold the same config.json, metrics.jsonl, tb/, checkpoints (with exact
resume) and exported policy. ppo hands the loop to brax: its rows are written at brax's
``num_evals`` points, with our own evaluation; it writes no checkpoints (brax keeps its
training state to itself) and so cannot resume.
"""

from __future__ import annotations

import json
import time
from pathlib import Path
from typing import get_args, get_type_hints

import jax
from flax import struct
from tensorboardX import SummaryWriter

from locust_mjx.agents import ppo
from locust_mjx.agents.a2c import A2C
from locust_mjx.agents.ddpg import DDPG
from locust_mjx.onpolicy import OnPolicyTrainer
from locust_mjx.run import CONFIG_NAME, METRICS_NAME, Run
from locust_mjx.train_config import TrainConfig
from locust_mjx.training import Trainer

ALGOS: tuple[str, ...] = get_args(get_type_hints(TrainConfig)["algo"])


def run_algo(cfg: TrainConfig) -> str:
    """The algorithm of the run that ``cfg`` starts or (with ``resume``) continues."""
    if cfg.resume is not None:
        path = Path(cfg.resume) / CONFIG_NAME
        if path.is_file():  # a missing one is reported by Run, with its own message
            return json.loads(path.read_text()).get("algo", "sac")
    return cfg.algo


def make_run(cfg: TrainConfig, preset: str = "custom") -> Run:
    algo = run_algo(cfg)
    if algo == "ppo":
        return PPORun(cfg, preset)
    if algo in ("ddpg", "a2c"):
        return BaselineRun(cfg, preset)
    return Run(cfg, preset)


class BaselineRun(Run):
    """Run's loop, logs, evaluation, checkpoints and export, with DDPG or A2C as the learner."""

    def __init__(self, cfg: TrainConfig, preset: str = "custom"):
        # Run builds the SAC agent and trainer; nothing is compiled until used, so swapping in
        # another pair here costs nothing. Run reads the agent as ``self.sac``.
        super().__init__(cfg, preset)
        cfg, steps = self.cfg, self.cfg.env.episode_steps()
        if cfg.algo == "ddpg":
            self.sac = DDPG(self.net, cfg.ddpg)
            self.trainer = Trainer(self.env, steps, self.sac, cfg.loop)
        else:
            self.sac = A2C(self.net, cfg.a2c)
            self.trainer = OnPolicyTrainer(self.env, steps, self.sac, cfg.onpolicy)


@struct.dataclass
class PolicyCarry:
    """A PPO policy where Run's evaluate and export look for an agent state."""

    sac: ppo.PolicyState


class PPORun(Run):
    def __init__(self, cfg: TrainConfig, preset: str = "custom"):
        super().__init__(cfg, preset)
        self.sac = ppo.PPOPolicy(self.net)  # what Run's evaluation calls act() on

    def train(self) -> Path:
        cfg, t_start = self.cfg, time.perf_counter()
        if cfg.resume is not None:
            raise ValueError(f"--resume {cfg.resume}: PPO runs cannot resume (brax's PPO keeps "
                             "its training state to itself); start a new run")
        writer = SummaryWriter(str(self.run_dir / "tb"))
        log = (self.run_dir / METRICS_NAME).open("a")
        pending: dict[int, dict] = {}  # brax hands over the policy first, its metrics second

        def on_policy(step: int, state: ppo.PolicyState) -> None:
            row = {"env_steps": step, **self.evaluate(PolicyCarry(state))}
            row["wall_s"] = time.perf_counter() - t_start
            if step == 0:  # brax reports no training metrics before the first update
                self._log(writer, log, row)
            else:
                pending[step] = row

        def on_metrics(step: int, metrics: dict) -> None:
            row = pending.pop(step, {"env_steps": step})
            row.update(metrics)
            row["env_steps_per_s"] = metrics.get("training/sps", float("nan"))
            row["wall_s"] = time.perf_counter() - t_start
            self._log(writer, log, row)

        try:
            final = ppo.train(self.env, cfg.ppo, self.net, cfg.env.episode_steps(),
                              cfg.total_env_steps, cfg.seed, on_policy, on_metrics)
            for row in pending.values():
                self._log(writer, log, row)
            self.export(PolicyCarry(jax.device_get(final)))
        finally:
            log.close()
            writer.close()
            self.checkpoints.close()
        return self.run_dir
