"""One entry point for every learner: ``make_run(cfg)`` gives the run that ``cfg.algo`` names.

sac and jca-star are :class:`run.Run` itself (jca-star is SAC on an env with ``sim=False``, set
by :class:`TrainConfig`). ddpg and a2c are ``Run`` with another agent and loop swapped in, so
their run directories hold the same config.json, metrics.jsonl, tb/, checkpoints (with exact
resume) and exported policy. ppo hands the loop to brax: its rows are written at brax's
``num_evals`` points, with our own evaluation; it writes no checkpoints (brax keeps its
training state to itself) and so cannot resume. A run whose envs step in CPU MuJoCo
(``env.impl='mujoco'``, or ``'auto'`` on a machine without an accelerator) is
:class:`locust_mjx.host_loop.HostRun`.
"""

from __future__ import annotations

import dataclasses
import json
import time
import warnings
from pathlib import Path
from typing import get_args, get_type_hints

import jax
from flax import struct
from tensorboardX import SummaryWriter

from locust_mjx.agents import ppo
from locust_mjx.agents.a2c import A2C
from locust_mjx.agents.ddpg import DDPG
from locust_mjx.config import AUTO_IMPL, CPU_IMPL
from locust_mjx.host_loop import HostRun
from locust_mjx.onpolicy import OnPolicyTrainer
from locust_mjx.run import CONFIG_NAME, METRICS_NAME, Run
from locust_mjx.train_config import TrainConfig
from locust_mjx.training import Trainer

ALGOS: tuple[str, ...] = get_args(get_type_hints(TrainConfig)["algo"])
OFF_POLICY = ("sac", "jca-star", "ddpg")  # the learners whose envs may step in CPU MuJoCo


def _saved(cfg: TrainConfig) -> dict:
    """The config.json of the run that ``cfg`` resumes ({} for a new run, or where it is
    missing: Run reports that, with its own message)."""
    if cfg.resume is not None:
        path = Path(cfg.resume) / CONFIG_NAME
        if path.is_file():
            return json.loads(path.read_text())
    return {}


def run_algo(cfg: TrainConfig) -> str:
    """The algorithm of the run that ``cfg`` starts or (with ``resume``) continues."""
    return _saved(cfg).get("algo", "sac") if cfg.resume is not None else cfg.algo


def run_impl(cfg: TrainConfig) -> str:
    """The physics back end of the run that ``cfg`` starts or continues."""
    if cfg.resume is not None:
        return _saved(cfg).get("env", {}).get("impl", "jax")
    return cfg.env.impl


def resolve_impl(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with ``env.impl='auto'`` (the cpu presets) made concrete, for config.json to
    record: CPU MuJoCo where JAX sees only the CPU and the learner is off-policy, else MJX."""
    if cfg.env.impl != AUTO_IMPL:
        return cfg
    cpu = jax.default_backend() == "cpu" and cfg.algo in OFF_POLICY
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, impl=CPU_IMPL if cpu else "jax"))


def make_run(cfg: TrainConfig, preset: str = "custom") -> Run:
    cfg = resolve_impl(cfg)
    algo = run_algo(cfg)
    if run_impl(cfg) == CPU_IMPL:
        return HostRun(cfg, preset)
    if algo == "ppo":
        return PPORun(cfg, preset)
    if algo in ("ddpg", "a2c"):
        return BaselineRun(cfg, preset)
    return Run(cfg, preset)


class BaselineRun(Run):
    """Run's loop, logs, evaluation, checkpoints and export, with DDPG or A2C as the learner."""

    def make_agent(self):
        if self.cfg.algo == "ddpg":
            return DDPG(self.net, self.cfg.ddpg)
        return A2C(self.net, self.cfg.a2c)

    def make_trainer(self, devices):
        steps = self.cfg.env.episode_steps()
        if self.cfg.algo == "ddpg":  # the off-policy loop, data-parallel like SAC's
            return Trainer(self.env, steps, self.sac, self.cfg.loop, devices=devices)
        if devices is not None:
            warnings.warn(f"--algo a2c trains on one device (of the {len(devices)} asked for)",
                          stacklevel=2)
        return OnPolicyTrainer(self.env, steps, self.sac, self.cfg.onpolicy)


@struct.dataclass
class PolicyCarry:
    """A PPO policy where Run's evaluate and export look for an agent state."""

    sac: ppo.PolicyState


class PPORun(Run):
    def make_agent(self):
        return ppo.PPOPolicy(self.net)  # what Run's evaluation calls act() on

    def make_trainer(self, devices):
        return None  # brax's PPO runs its own loop (over every local device)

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
