"""One entry point for every learner: ``make_run(cfg)`` gives the run of ``cfg.algo``.

Every learner is :class:`run.Run` with the agent and loop of its registry entry
(:mod:`locust_mjx.learn.learners`), so its run directory holds the same config.json, metrics.jsonl,
tb/, checkpoints (with exact resume where the entry allows it) and exported policy. A run whose
envs step in CPU MuJoCo (``env.impl='mujoco'``, or ``'auto'`` on a machine without an
accelerator) is :class:`locust_mjx.run.host_run.HostRun`.
"""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import jax

from locust_mjx.constants import CONFIG_NAME
from locust_mjx.env.config import AUTO_IMPL, CPU_IMPL
from locust_mjx.learn.learners import learner
from locust_mjx.run.config import TrainConfig
from locust_mjx.run.host_run import HostRun
from locust_mjx.run.run import Run


def _saved(cfg: TrainConfig) -> dict:
    """The config.json of the run that ``cfg`` resumes ({} for a new run, or where it is
    missing: Run reports that, with its own message)."""
    if cfg.resume is not None:
        path = Path(cfg.resume) / CONFIG_NAME
        if path.is_file():
            return json.loads(path.read_text())
    return {}


def run_impl(cfg: TrainConfig) -> str:
    """The physics back end of the run that ``cfg`` starts or continues."""
    if cfg.resume is not None:
        return _saved(cfg).get("env", {}).get("impl", "jax")
    return cfg.env.impl


def resolve_impl(cfg: TrainConfig) -> TrainConfig:
    """``cfg`` with ``env.impl='auto'`` (the cpu presets) made concrete, for config.json to
    record: CPU MuJoCo where JAX sees only the CPU and the learner can step its envs there, else
    MJX."""
    if cfg.env.impl != AUTO_IMPL:
        return cfg
    cpu = jax.default_backend() == "cpu" and learner(cfg.algo).host_env
    return dataclasses.replace(cfg, env=dataclasses.replace(cfg.env, impl=CPU_IMPL if cpu else "jax"))


def make_run(cfg: TrainConfig, preset: str = "custom") -> Run:
    cfg = resolve_impl(cfg)
    return HostRun(cfg, preset) if run_impl(cfg) == CPU_IMPL else Run(cfg, preset)
