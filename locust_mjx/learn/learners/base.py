"""What a learner is to the rest of the pipeline: one :class:`Learner` entry per ``--algo`` name,
held by the registry of :mod:`locust_mjx.learn.learners`. train.py, the run, its snapshots, sweeps,
comparisons and the presets ask an entry what they need instead of comparing names.

This module imports nothing of the pipeline, so that any module may read the registry."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

REGISTRY: dict[str, Learner] = {}


@dataclass(frozen=True)
class Learner:
    """A learner: how to build it and what it can do."""

    name: str
    """its ``--algo`` name"""
    settings: str
    """the TrainConfig field that holds the settings of its update (e.g. ``"sac"``)"""
    make_agent: Callable[[Any, Any], Any]
    """(network config, its settings) -> the agent, which acts on (and updates) an agent state"""
    env_steps_per_epoch: Callable[[Any], int]
    """(TrainConfig) -> the transitions one logged epoch collects"""
    grad_steps_per_epoch: Callable[[Any], int]
    """(TrainConfig) -> the gradient steps of one logged epoch"""
    make_trainer: Callable[..., Any] | None = None
    """(env, episode steps, agent, TrainConfig, devices) -> the training loop that
    :meth:`run.Run.train` drives (``init``, ``prefill``, ``epoch``, ...); None with ``own_loop``"""
    own_loop: Callable[[Any], Any] | None = None
    """(run) -> run directory: a learner that trains in a loop of its own (brax's PPO)"""
    snapshot: str | None = None
    """the family of agent states it writes as learner snapshots and can warm start from (a
    learner continues any snapshot of its family); None: no snapshots, no warm start"""
    resume: bool = True
    """a stopped run can continue from its checkpoints"""
    sweep: bool = True
    """variants can train side by side in one program (``--sweep``)"""
    devices: bool = True
    """trains data-parallel on several devices (else on the first, with a warning)"""
    host_env: bool = False
    """its envs can step in CPU MuJoCo (``env.impl='mujoco'``)"""
    warp: bool = True
    """its envs can step in MuJoCo Warp (one batch on one device)"""
    sim: bool = True
    """False: the learner is defined by an env without the stage incentive mechanism (jca-star),
    and TrainConfig turns ``env.sim`` off"""
    check: Callable[[Any], None] | None = None
    """(TrainConfig) -> None, raising ValueError where its settings do not fit the run's"""


def register(entry: Learner) -> Learner:
    if entry.name in REGISTRY:
        raise ValueError(f"learner {entry.name!r} is registered already: give the new one "
                         "another name")
    if (entry.make_trainer is None) == (entry.own_loop is None):
        raise ValueError(f"learner {entry.name!r}: give it make_trainer or own_loop (one)")
    REGISTRY[entry.name] = entry
    return entry


def learner(name: str) -> Learner:
    try:
        return REGISTRY[name]
    except KeyError:
        raise ValueError(f"unknown algo {name!r}: choose from {', '.join(REGISTRY)}") from None


def names(**capabilities: bool) -> tuple[str, ...]:
    """The registered names, in order; e.g. ``names(sweep=True)``: those that can be swept."""
    return tuple(n for n, e in REGISTRY.items()
                 if all(getattr(e, k) == v for k, v in capabilities.items()))
